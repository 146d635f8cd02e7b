# model_node (default node name energy_model): the backward energy model online
# Use: ros2 run bev_energy_model model_node --ros-args --params-file model_node.yaml
# Every key: description [unit] (range). The values are the defaults.
# Generated from the node's declarations by scripts/gen_config.py; edit values freely in a copy.

energy_model:
  ros__parameters:
    # vehicle preset name (bmw_i3_2014, bmw_i3_2014_epa, tum_i3_battery_identified) or YAML path; a change reloads the vehicle and resets the model. Can be changed at run time.
    vehicle: bmw_i3_2014
    # initial model SOC, applied at start and reset; -1 = the preset's soc_initial [1] (range -1.0 .. 1.0). Can be changed at run time.
    soc0: -1.0
    # vehicle mass in place of the preset's mass_kg (the model; e.g. the TUM test car as driven, 1370 kg, which bev import-tum's bags ask for); -1 = the preset's [kg] (range -1.0 .. 60000.0). Read-only after start.
    mass_kg: -1.0
    # rolling resistance coefficient in place of the preset's rolling_resistance (the model; a setting to try: bev fleet sweep -p energy_model:c_rr:=0.008,0.010); -1 = the preset's [1] (range -1.0 .. 0.1). Read-only after start.
    c_rr: -1.0
    # aerodynamic drag coefficient in place of the preset's drag_coefficient (the model); -1 = the preset's [1] (range -1.0 .. 2.0). Read-only after start.
    c_d: -1.0
    # samples faster than this are rejected [m/s] (range 1.0 .. 200.0). Can be changed at run time.
    max_speed_mps: 70.0
    # samples implying a larger |acceleration| are rejected [m/s^2] (range 0.5 .. 100.0). Can be changed at run time.
    max_accel_mps2: 15.0
    # samples with a larger |grade| are rejected [rad] (range 0.0 .. 1.0). Can be changed at run time.
    max_grade_rad: 0.35
    # a stamp this much earlier than the last resets the model [s] (range 0.0 .. 1000000.0). Can be changed at run time.
    time_jump_reset_s: 1.0
    # a stamp more than this after the last restarts the time base: the gap is not integrated, SOC and totals are kept [s] (range 0.001 .. 1000000000.0). Can be changed at run time.
    max_gap_s: 60.0
    # publish energy_totals every N accepted samples (range 1 .. 1000000). Can be changed at run time.
    totals_every_n: 1
    # online load calibration from the measured pack (pack/battery_state): apply = estimate it and run the chain with it (the open loop on model/open_loop/battery_state); estimate = publish model_calibration only, outputs open loop (when this node drives a simulated pack, as in bev run); off = none (one of: apply, estimate, off). Read-only after start.
    calibration: apply
    # an estimate applies to samples this much stamp time after its window (the measured pack may arrive that much later than the drive samples without changing the result) [s] (range 0.0 .. 3600.0). Read-only after start.
    calibration_delay_s: 20.0
    # the measured power at a sample's stamp is interpolated between measurements at most this far apart (else the sample has none) [s] (range 0.001 .. 60.0). Read-only after start.
    measurement_max_gap_s: 1.0
    # a sample waits at most this much stamp time for the measurement at its stamp [s] (range 0.1 .. 3600.0). Read-only after start.
    measurement_wait_s: 30.0
    # a measured pack sample is the mean over the step that ends at it (a simulated pack driven by this node's step power, as pack_sim_node) instead of an instantaneous sample (a real sensor: the energy between two samples is their trapezoid). Read-only after start.
    measurement_is_step_mean: false
    # shipped cycle of the calibrated consumption in model_calibration (the range's model prediction) (one of: udds, hwfet, us06). Read-only after start.
    reference_cycle: udds
    # queue depth of the data topics (range 1 .. 1000000). Read-only after start.
    qos_depth: 1000
    # period of the /diagnostics report (also sent at once when the level changes) [s] (range 0.1 .. 60.0). Read-only after start.
    diag_period_s: 1.0
    # /diagnostics WARN when rejected / received inputs over the last two periods exceed this [1] (range 0.0 .. 1.0). Can be changed at run time.
    diag_warn_reject_ratio: 0.01
    # /diagnostics ERROR when rejected / received inputs over the last two periods exceed this [1] (range 0.0 .. 1.0). Can be changed at run time.
    diag_error_reject_ratio: 0.5
    # take no input before these outputs have this many matched subscriptions, 'topic:n,...' (separate processes: what is published before a later stage or the recorder is matched is lost); '' = at once. Read-only after start.
    start_when_matched: ''
    # at a stop (SIGINT / SIGTERM), go on taking input for at most this long, until no earlier stage publishes to this one any more: what they send while they finish still reaches it (a Ctrl-C stops every process at once); SIGTERM or Ctrl-C again ends it; 0 = stop at once [s] (range 0.0 .. 60.0). Read-only after start.
    stop_after_upstream_s: 0.0
