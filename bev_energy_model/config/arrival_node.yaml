# arrival_node (default node name arrival): arrival estimate along a route plan
# Use: ros2 run bev_energy_model arrival_node --ros-args --params-file arrival_node.yaml
# Every key: description [unit] (range). The values are the defaults.
# Generated from the node's declarations by scripts/gen_config.py; edit values freely in a copy.

arrival:
  ros__parameters:
    # vehicle preset or YAML path of the energy model the estimate runs (its capacity is the SOC basis, as the EKF's). Read-only after start.
    vehicle: bmw_i3_2014
    # SOC treated as empty for the probability and the margin (a plan's min_arrival_soc overrides it); -1 = the preset's soc_min [1] (range -1.0 .. 0.99). Can be changed at run time.
    min_soc: -1.0
    # period of arrival_estimate in the time of the input stamps [s] (range 0.01 .. 3600.0). Can be changed at run time.
    publish_period_s: 1.0
    # probability the bounds are meant to cover (two-sided) [1] (range 0.5 .. 0.999). Read-only after start.
    confidence: 0.9
    # measured pack (sensor_msgs/BatteryState) whose temperature sets the regen limit; '' = none. Read-only after start.
    battery_state_topic: pack/battery_state
    # the car's BMS SoC (sensor_msgs/BatteryState percentage, 0..1): where a reading is held within bms_max_age_s, the SOC on arrival starts from it (carried by the change of soc_estimate since the reading; core.forecast, SOC basis); '' = from soc_estimate. Read-only after start.
    bms_soc_topic: ''
    # a BMS reading older than this (input time) is none: the SOC on arrival starts from soc_estimate [s] (range 0.0 .. 86400.0). Can be changed at run time.
    bms_max_age_s: 600.0
    # drive samples faster than this are ignored for the distance [m/s] (range 1.0 .. 200.0). Can be changed at run time.
    max_speed_mps: 70.0
    # vehicle mass in place of the preset's mass_kg (as model_node's: the calibration's factors are relative to it; e.g. the TUM test car as driven, 1370 kg, which bev import-tum's bags ask for); -1 = the preset's [kg] (range -1.0 .. 60000.0). Read-only after start.
    mass_kg: -1.0
    # rolling resistance coefficient in place of the preset's rolling_resistance (as model_node's: the calibration's factors are relative to it; a setting to try: bev fleet sweep -p energy_model:c_rr:=0.008,0.010); -1 = the preset's [1] (range -1.0 .. 0.1). Read-only after start.
    c_rr: -1.0
    # aerodynamic drag coefficient in place of the preset's drag_coefficient (as model_node's: the calibration's factors are relative to it); -1 = the preset's [1] (range -1.0 .. 2.0). Read-only after start.
    c_d: -1.0
    # route plan CSV (bev route from-trip) published latched on route_plan at start-up and used as the plan; '' = wait for a plan on route_plan. Read-only after start.
    route_file: ''
    # a stamp this much earlier than the last restarts the distance driven (and an origin-at-stamp plan with it) [s] (range 0.0 .. 1000000.0). Can be changed at run time.
    time_jump_reset_s: 1.0
    # a stamp more than this after the last drive sample restarts the distance integral there (the gap adds no distance; the distance driven so far is kept) [s] (range 0.001 .. 1000000000.0). Can be changed at run time.
    max_gap_s: 60.0
    # queue depth of the data topics (range 1 .. 1000000). Read-only after start.
    qos_depth: 1000
    # period of the /diagnostics report (also sent at once when the level changes) [s] (range 0.1 .. 60.0). Read-only after start.
    diag_period_s: 1.0
    # /diagnostics WARN when rejected / received inputs over the last two periods exceed this [1] (range 0.0 .. 1.0). Can be changed at run time.
    diag_warn_reject_ratio: 0.01
    # /diagnostics ERROR when rejected / received inputs over the last two periods exceed this [1] (range 0.0 .. 1.0). Can be changed at run time.
    diag_error_reject_ratio: 0.5
