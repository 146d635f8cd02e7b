# Battery tables of the TUM BMW i3 test car IDENTIFIED from measured data, for the SOC EKF
# (core/ekf) on the real trips.  Owner: EKF / range work (not the energy-model presets).
# The EKF's other battery-model numbers for this preset (temperature laws, the slow RC branch,
# the error model) are in core/ekf/battery_calibration.py,
# BATTERY_CALIBRATIONS['tum_i3_battery_identified']: vehicle presets cannot hold them.
#
# Provenance: validate/validate_ekf.py --part identify (prints every number below), linear least
# squares on the declared FIT trips = TripA01, A03, A05, A07, A09, A11, A13, A15 (summer 2019,
# battery 17-32 degC), TripB05, B11 (10-16 degC), TripB18, B32 (3-8 degC); every 5th 10 Hz sample
# with a BMS SoC, the first 60 s of each trip left out:
#   V = OCV(soc_bms) [hat basis on the SOC grid below] + k_T (T - 25 degC)
#       - f0(T) (R0_dchg max(I,0) + R0_chg min(I,0)) - R1 lowpass_tau1(frc(T) I)
#       - R2 lowpass_tau2(frc(T) I)
#   f0(T) = exp(3500 K (1/T - 1/298.15 K)), frc(T) = exp(2000 K (1/T - 1/298.15 K)); the two
#   activation energies and tau1, tau2 scanned ({2500, 3500} x {2000, 3500, 5000} K, tau1 {20, 40}
#   s, tau2 {200, 400, 800} s), the smallest fit-trip residual chosen (0.584 V rms; one RC branch
#   and no temperature terms: 0.98 V).  The fast dV/dI of current steps (0.1 s) gives the same
#   R0 Arrhenius: 59 mOhm at 31 degC, 78 at 22, 120 at 11, 150 at 5 degC (~3000 K).
#   k_T = +0.031 V/K, R2 = 0.0786 ohm, tau2 = 400 s and the Arrhenius factors are EkfConfig fields
#   (battery_calibration.py).  Their use below 3 degC or above 32 degC is an extrapolation (the
#   calibration widens the model error there).
# Data: Steinstraeter, Buberger, Trifonov, "Battery and Heating Data in Real Driving Cycles",
# IEEE DataPort 2020, doi:10.21227/6jr9-5235.  Held-out trips (even A, B03, B06, B13, B21, B30;
# B02 excluded) are reported separately by the script and were not used for any value here.
# SOC is the BMS SoC (gross): coulomb counting gives ~61.8 Ah per 100 % (data README), hence
# capacity_ah 61.8.  OCV points at SOC 0.30-0.90 are identified; 0.0-0.20 and 1.0 are NOT in the
# fit data range and are extrapolated with the slopes of presets/bmw_i3_2014.yaml from the
# identified 0.30 / 0.90 points.  The OCV is the pack's *driving* OCV: it contains the part of the
# polarisation slower than the 400 s branch (hours), which the EKF's model error covers.
# Resistances: one value each at 25 degC (no SOC dependence resolvable over 0.3-0.9).
extends: bmw_i3_2014
name: tum_i3_battery_identified
description: "BMW i3 TUM test car: battery tables identified on the EKF fit trips (EKF use)"
capacity_ah: 61.8
ocv_table:
  soc:       [0.00,   0.10,   0.20,   0.30,   0.35,   0.40,   0.45,   0.50,   0.55,   0.60,   0.65,   0.70,   0.75,   0.80,   0.85,   0.90,   1.00]
  voltage_v: [327.2,  343.6,  352.2,  361.8,  366.2,  370.0,  372.1,  373.8,  375.4,  377.9,  382.2,  385.0,  387.7,  389.1,  391.1,  393.2,  399.9]
r_discharge_table:
  soc:            [0.0, 1.0]
  resistance_ohm: [0.0695, 0.0695]
r_charge_table:
  soc:            [0.0, 1.0]
  resistance_ohm: [0.0743, 0.0743]
rc_r1_ohm: 0.0592
rc_tau_s: 40.0
