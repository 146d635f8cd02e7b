# BMW i3 (2014, 60 Ah / 22 kWh gross pack, 125 kW hybrid-synchronous motor), backward model.
#
# Format: a YAML mapping; every key carries its SI unit in its name (mass_kg, ..._w, ..._radps).
# Unknown keys, missing keys, wrong types and out-of-range values are rejected by
# bev_energy_model.core.load_vehicle() with a message naming this file and the key.
# Another preset may inherit this one with "extends: bmw_i3_2014" (or a relative path) and
# override top-level keys; a nested table is replaced as a whole.
#
# Sources.  The reference paper ("Modelling of energy consumption of the battery electric
# vehicle", BMW i3 2014, backward model) could not be retrieved here, so its Table 1 is NOT
# reproduced; values below come from public BMW i3 specifications (BMW press kit, July 2013:
# 1195 kg DIN kerb weight, Cd 0.29, 125 kW / 250 N m, 11,400 rpm, 9.665:1 single speed,
# 155/70 R19 tyres, 96 cells / 8 modules, 60 Ah, 22 kWh gross), the US EPA test-car list
# (../shared/data/epa, N/V ratio) and the TUM i3 real-driving data set
# (doi:10.21227/6jr9-5235, ../shared/data/tum_i3).  Every value that is an assumption says so.

name: bmw_i3_2014
description: "BMW i3 (2014) 60 Ah, physics road load (rolling + aero), public specs + stated assumptions"

# ---- vehicle body and road -----------------------------------------------------------
# Test mass [kg]: EU kerb weight 1270 kg (= 1195 kg DIN + 75 kg driver, BMW press kit).
# The TUM test car was heavier: validate/validate_tum.py runs the TUM trips with
# TEST_CAR_MASS_KG = 1370 (1195 DIN + 2 x 75 kg occupants + ~25 kg logging equipment,
# ASSUMED), a test condition, not a property of the car. (tests/core pins 1270 here.)
mass_kg: 1270.0
# Dynamic rolling radius [m] of 155/70 R19 (geometric 0.350 m). Derived from the EPA N/V
# ratio 121.6 rpm/mph with the 9.665 gear ratio: r = 9.665 / (121.6*2*pi/60/0.44704) = 0.3393 m.
wheel_radius_m: 0.3393
# Frontal area [m^2]: 2.38 m^2, commonly published figure for the i3 (assumption: not a BMW datum).
frontal_area_m2: 2.38
# Aerodynamic drag coefficient [-]: 0.29 (BMW).
drag_coefficient: 0.29
# Rolling resistance coefficient [-]: 0.0116, the ONE global energy parameter FITTED by
# validate/validate_tum.py (least squares on the relative battery-energy error of the
# declared FIT subset = odd-numbered TUM A trips except TripA13, at the TUM test mass 1370 kg,
# with per-trip air density from measured temperature/altitude and the ISO 28580 tyre
# temperature correction to 25 degC, with the identified motor_loss_map below; held-out
# trips reported separately). It is an
# effective on-road value: tyre (155/70 R19 low-RR, ~0.007-0.008 on a drum) + real road
# surface + driveline spin/brake drag not in the efficiencies. Cross-check: the EPA coast-down
# (A + B*v + C*v^2) projected onto crr*M*g + k*v^2 over 15-130 km/h gives 0.0094 at 1417.5 kg.
# Was 0.008 (assumed tyre value).
rolling_resistance: 0.0116
# Air density [kg/m^3]: ASSUMED 1.20 (about 20 degC, sea level).
air_density_kgpm3: 1.20
# Gravitational acceleration [m/s^2] (optional, default 9.80665).
gravity_mps2: 9.80665
# Rotational inertia of ONE wheel incl. tyre, brake disc, hub and half-shaft [kg m^2]:
# ASSUMED 0.8 (19-inch light-alloy wheel + narrow tyre). Four wheels are modelled:
# T_w = F_t*R + 4*J_w*dw/dt, i.e. an equivalent mass of 4*J_w/R^2 = 27.8 kg.
wheel_inertia_kgm2: 0.8
# EPA-style road load A + B*v + C*v^2 [N, N/(m/s), N/(m/s)^2]: not used here (null =
# rolling resistance + aero drag); see bmw_i3_2014_epa.yaml.
road_load_a_n: null
road_load_b_npmps: null
road_load_c_npmps2: null

# ---- driveline ------------------------------------------------------------------------
# Single-speed reduction + differential, overall ratio [-]: 9.665 (BMW; EPA lists 9.7).
gear_ratio: 9.665
# Gearbox efficiency [-], in (0, 1]: ASSUMED 0.97, constant, applied in the direction of the
# power flow (traction: P_in = P_out/eta; braking: P_out = P_in*eta).
gearbox_efficiency: 0.97

# ---- electric machine (+ inverter) ----------------------------------------------------
# Rotor inertia [kg m^2]: ASSUMED 0.035 (50 kg, 125 kW PMSM). Motor torque includes J_em*dw_em/dt.
motor_inertia_kgm2: 0.035
# Peak torque [N m]: 250 (BMW). Constant up to base speed = P_max/T_max = 500 rad/s (4775 rpm).
motor_max_torque_nm: 250.0
# Peak power [W]: 125 kW (BMW). Constant power above base speed.
motor_max_power_w: 125000.0
# Maximum speed [rad/s]: 11,400 rpm = 1193.8 rad/s (BMW; = 151 km/h). Zero torque above.
motor_max_speed_radps: 1193.8
# Regenerative torque limit at the motor shaft [N m]: 87 N m = the floor of the logged
# 'Motor Torque [Nm]' in every TUM trip (min -86.4 ... -87.5 N m, hundreds of samples at
# < -80 N m per trip, summer and winter alike; ~1.9 m/s^2 at the wheels at 1370 kg).
# Was 100 (ASSUMED).
regen_max_torque_nm: 87.0
# Regenerative (mechanical) power limit [W]: ASSUMED 50 kW. The TUM data shows charge power
# peaks of 50-56 kW (99.9th percentile 50 kW) at the battery during driving.
regen_max_power_w: 50000.0
# Efficiency model: 'map' = 2-D eta(speed, |torque|), bilinear, edge values held outside
# the grid; 'power_fraction' = 1-D eta(|P_mech|/P_max) in key motor_efficiency_curve.
motor_efficiency_model: map
# Combined motor + inverter efficiency map: ASSUMED, NOT measured BMW data.  A plausible
# PMSM map built from a loss model P_loss = 150 W + 0.08*T^2 + 1.0*w + 4e-7*w^3 (inverter
# base, copper, iron, windage; W with T in N m, w in rad/s) and an inverter factor 0.975:
# eta = 0.975 * P/(P + P_loss), evaluated at max(w, 10 rad/s) and max(T, 2 N m), floored at
# 0.30; peak ~0.95.  (A first, lossier map - 250 W + 0.11*T^2 + 2.0*w + 6e-7*w^3 -
# gave a mean traction efficiency of only 0.835 on UDDS and 112 Wh/km DC with the EPA preset,
# above even the EPA wall-plug figure, so the no-load losses were lowered to these values.)  The same map is used for generating (P_el = P_mech*eta).
# Rows = speed_radps, columns = torque_nm (|torque|).
motor_efficiency_map:
  speed_radps: [0, 25, 50, 100, 150, 200, 300, 400, 500, 600, 700, 800, 1000, 1200]
  torque_nm: [0, 5, 10, 20, 40, 60, 80, 100, 150, 200, 250]
  efficiency:
    - [0.300, 0.300, 0.364, 0.497, 0.567, 0.558, 0.530, 0.497, 0.423, 0.364, 0.318]   # 0 rad/s
    - [0.300, 0.404, 0.563, 0.690, 0.748, 0.745, 0.726, 0.701, 0.639, 0.582, 0.533]   # 25 rad/s
    - [0.325, 0.539, 0.689, 0.791, 0.838, 0.839, 0.828, 0.812, 0.770, 0.728, 0.689]   # 50 rad/s
    - [0.433, 0.648, 0.775, 0.854, 0.891, 0.895, 0.890, 0.882, 0.858, 0.832, 0.806]   # 100 rad/s
    - [0.486, 0.694, 0.808, 0.877, 0.910, 0.915, 0.913, 0.908, 0.892, 0.873, 0.854]   # 150 rad/s
    - [0.518, 0.719, 0.826, 0.889, 0.920, 0.926, 0.925, 0.922, 0.910, 0.895, 0.881]   # 200 rad/s
    - [0.551, 0.745, 0.843, 0.901, 0.929, 0.936, 0.937, 0.936, 0.928, 0.919, 0.909]   # 300 rad/s
    - [0.567, 0.757, 0.851, 0.906, 0.934, 0.941, 0.943, 0.943, 0.938, 0.931, 0.924]   # 400 rad/s
    - [0.573, 0.761, 0.854, 0.908, 0.936, 0.944, 0.946, 0.947, 0.944, 0.938, 0.932]   # 500 rad/s
    - [0.574, 0.762, 0.855, 0.909, 0.937, 0.945, 0.948, 0.949, 0.947, 0.943, 0.938]   # 600 rad/s
    - [0.572, 0.760, 0.854, 0.909, 0.938, 0.946, 0.950, 0.951, 0.950, 0.947, 0.943]   # 700 rad/s
    - [0.566, 0.756, 0.851, 0.908, 0.937, 0.947, 0.950, 0.952, 0.952, 0.949, 0.946]   # 800 rad/s
    - [0.549, 0.744, 0.844, 0.904, 0.936, 0.946, 0.951, 0.953, 0.954, 0.952, 0.950]   # 1000 rad/s
    - [0.527, 0.727, 0.833, 0.897, 0.933, 0.944, 0.950, 0.952, 0.955, 0.954, 0.953]   # 1200 rad/s
# 1-D alternative (used only with motor_efficiency_model: power_fraction): eta(|P|/P_max).
# ASSUMED, roughly the map's envelope at mid speed.
motor_efficiency_curve:
  power_fraction: [0.0, 0.02, 0.05, 0.1, 0.2, 0.4, 0.6, 0.8, 1.0]
  efficiency: [0.60, 0.78, 0.86, 0.90, 0.925, 0.935, 0.935, 0.93, 0.925]

# Motor + inverter LOSS model (the default for this preset): P_el = T*w + P_loss(w, |T|) in
# BOTH directions - motoring draws P_mech + P_loss, generating returns |P_mech| - P_loss -
# and a spinning machine at zero torque still draws P_loss(w, 0) (inverter switching and
# control, iron/windage, field-weakening current). 'efficiency' (the loader's default, for
# presets written before this key existed) = the old semantics: P_el = P_mech/eta or
# P_mech*eta from motor_efficiency_map, zero loss at zero torque.
motor_loss_model: loss_map
# Loss map [W] (rows speed_radps, columns |torque_nm|, bilinear, edges held), IDENTIFIED on
# the declared FIT subset of the TUM trips (odd A trips except A13) by
# validate/validate_tum.py identify_motor_loss() (printed by its main(); checked by
# tests/validation/test_motor_loss_fit.py): per 10 Hz sample with the car moving,
# loss = measured V*I - measured HVAC - 430 W LV base load - logged motor torque x motor
# speed (w = v/wheel_radius*gear_ratio); steady torque only (|dT/dt| over 1 s < 100 N m/s)
# and not at the 87 N m regen floor (friction-brake blending); binned medians (50 rad/s x
# 10 N m signed-torque bins with >= 10 s each: 200 bins, 95k samples) and non-negative
# least squares on
#   P_loss = 339 + 0.159*T^2 + 0*w + 0.00565*|T|*w + 0.0107*max(w - 600, 0)^2
# (W; T in N m, w in rad/s; fit 338.8, 0.1591, 0 (at its bound), 0.00565, 0.01071, rounded
# to 3 significant digits): standing inverter/electronics loss while moving, copper,
# speed-proportional iron/friction (nil here), current x voltage (inverter), field weakening
# above ~600 rad/s (the zero-torque loss rises from 0.34 kW to 1.3 kW at 900 rad/s =
# 114 km/h). The grid below is that formula, rounded to 1 W. The data reach ~1140 rad/s;
# beyond that the field-weakening term is extrapolated. Cross-checks with the same method:
# held-out A trips 372 + 0.144*T^2 + 0*w + 0.00719*|T|*w + 0.0111*max(w-600,0)^2 (similar);
# the winter B trips split the loss differently (0 + 0*T^2 + 0.079*w + 0 + 0.0147*...:
# their logged heater power is large and noisy). Peak motoring efficiency P/(P + P_loss)
# 0.97 (~650 rad/s, ~50 N m). The efficiency map above is kept for
# motor_efficiency_model: map / motor_loss_model: efficiency (and reporting) but is not
# used with loss_map.
motor_loss_map:
  speed_radps: [0, 25, 50, 100, 150, 200, 300, 400, 500, 600, 700, 800, 900, 1000, 1100, 1200]
  torque_nm: [0, 5, 10, 20, 40, 60, 80, 100, 150, 200, 250]
  loss_w:
    - [339, 343, 355, 403, 593, 911, 1357, 1929, 3916, 6699, 10276]   # 0 rad/s
    - [339, 344, 356, 405, 599, 920, 1368, 1943, 3938, 6727, 10312]   # 25 rad/s
    - [339, 344, 358, 408, 605, 928, 1379, 1957, 3959, 6756, 10347]   # 50 rad/s
    - [339, 346, 361, 414, 616, 945, 1402, 1986, 4001, 6812, 10418]   # 100 rad/s
    - [339, 347, 363, 420, 627, 962, 1424, 2014, 4044, 6868, 10488]   # 150 rad/s
    - [339, 349, 366, 425, 639, 979, 1447, 2042, 4086, 6925, 10559]   # 200 rad/s
    - [339, 351, 372, 436, 661, 1013, 1492, 2098, 4171, 7038, 10700]   # 300 rad/s
    - [339, 354, 378, 448, 684, 1047, 1537, 2155, 4256, 7151, 10842]   # 400 rad/s
    - [339, 357, 383, 459, 706, 1081, 1583, 2212, 4340, 7264, 10983]   # 500 rad/s
    - [339, 360, 389, 470, 729, 1115, 1628, 2268, 4425, 7377, 11124]   # 600 rad/s
    - [446, 470, 501, 589, 859, 1256, 1780, 2432, 4617, 7597, 11372]   # 700 rad/s
    - [767, 794, 828, 921, 1202, 1611, 2146, 2809, 5022, 8031, 11834]   # 800 rad/s
    - [1302, 1331, 1369, 1467, 1760, 2180, 2726, 3400, 5642, 8679, 12511]   # 900 rad/s
    - [2051, 2083, 2123, 2228, 2531, 2962, 3521, 4206, 6476, 9541, 13401]   # 1000 rad/s
    - [3014, 3049, 3092, 3202, 3517, 3959, 4529, 5226, 7524, 10617, 14505]   # 1100 rad/s
    - [4191, 4229, 4275, 4390, 4717, 5170, 5751, 6459, 8786, 11907, 15824]   # 1200 rad/s

# ---- auxiliaries ----------------------------------------------------------------------
# Constant auxiliary load at the battery terminals [W] (DC/DC + 12 V consumers + idle
# electronics, no HVAC): 430 W, the median standstill intercept of battery power with
# HVAC = 0 in the TUM i3 data (range 300-570 W; see core/tum.py LV_BASE_LOAD_W).
# A time series (W) passed to simulate()/step() replaces it.
aux_power_w: 430.0

# ---- battery (Thevenin: OCV(SOC) - R0(SOC) - R1||C1) ----------------------------------
# Capacity [A h]: 60 A h nominal (BMW). Coulomb counting on the TUM data gives 61.9 A h per
# 100 % of the BMS SoC (median over the FIT subset); validate/validate_tum.py uses that
# measured value when it compares with the BMS SoC. (tests/core pins 60.0 here.)
capacity_ah: 60.0
# SOC is the BMS (gross) state of charge, a fraction 0..1.
# Default initial SOC: ASSUMED 0.85 (a freshly charged car: displayed 100 % = 85-87 % BMS SoC
# in the TUM data; TripA01 starts at 0.869).
soc_initial: 0.85
# Usable window: soc_min 0.08 = the BMS's own bottom, 'min. SoC [%]' = 8 on every TUM trip
# (TUM data, doi:10.21227/6jr9-5235); the logged 'displayed SoC' extrapolates to 0 % there
# (displayed 39 % at 38.2 %, 100 % at ~86 % BMS SoC): the car's "empty".  No discharge below it
# (the model delivers what the pack has and flags the shortfall); the range estimate counts
# down to it.  soc_max 0.87 (= displayed 100 %, ASSUMED from the same logs): regen that would
# push SOC above it goes to the friction brakes.
soc_min: 0.08
soc_max: 0.87
# Open-circuit voltage of the pack [V] vs SOC (96 cells in series, NMC; per cell x 96).
# 0.30-0.875: fitted on the TUM data (intercept of V = OCV + R*I per 5 % SoC bin, cells
# 3.78 V at 0.325 ... 4.07 V at 0.875; the data spans 338-395 V = 3.52-4.11 V/cell).
# Below 0.30 and above 0.875: ASSUMED typical NMC shape (3.40 V/cell at 0, 4.16 V at 1.0).
# Must be non-decreasing in SOC; SOC strictly increasing.
ocv_table:
  soc:       [0.00,   0.05,   0.10,   0.20,   0.30,   0.40,   0.50,   0.60,   0.70,   0.80,   0.875,  0.95,   1.00]
  voltage_v: [326.40, 336.00, 342.72, 351.36, 360.96, 366.72, 370.56, 376.32, 383.04, 387.84, 391.20, 395.52, 399.36]
# Ohmic resistance R0 [ohm] of the pack when discharging (P > 0), vs SOC.
# ~0.07 ohm from fast current steps in the TUM data (README); ASSUMED rise at low SOC.
r_discharge_table:
  soc:            [0.00,  0.10,  0.20,  0.30,  0.50,  0.90,  1.00]
  resistance_ohm: [0.110, 0.090, 0.080, 0.074, 0.070, 0.070, 0.072]
# Ohmic resistance R0 [ohm] when charging (P < 0): ASSUMED 5 % below discharge.
r_charge_table:
  soc:            [0.00,  0.10,  0.20,  0.30,  0.50,  0.90,  1.00]
  resistance_ohm: [0.105, 0.086, 0.076, 0.070, 0.066, 0.066, 0.068]
# One RC branch (polarisation): R1 [ohm] and either C1 [F] (rc_c1_f) or tau = R1*C1 [s]
# (rc_tau_s). ASSUMED R1 = 0.03 ohm so that R0 + R1 = 0.10 ohm matches the 0.08-0.12 ohm of
# the TUM V-vs-I regression (README); tau ASSUMED 30 s (C1 = 1000 F).
rc_r1_ohm: 0.03
rc_tau_s: 30.0
# Current limits [A] (+ = discharge): discharge 410 A (TUM data peaks at 404 A; 125 kW at
# ~330 V), charge 150 A (TUM regen peaks at 144 A). ASSUMED from the data, not BMW figures.
max_discharge_current_a: 410.0
max_charge_current_a: 150.0
# Terminal voltage window [V]: ASSUMED 3.00-4.15 V per cell x 96.
min_voltage_v: 288.0
max_voltage_v: 398.4
