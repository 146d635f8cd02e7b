# ekf_node (default node name soc_ekf): SOC EKF and remaining range
# Use: ros2 run bev_energy_model ekf_node --ros-args --params-file ekf_node.yaml
# Every key: description [unit] (range). The values are the defaults.
# Generated from the node's declarations by scripts/gen_config.py; edit values freely in a copy.

soc_ekf:
  ros__parameters:
    # vehicle preset or YAML path whose battery (OCV, R0, RC, capacity) the filter uses. Read-only after start.
    vehicle: bmw_i3_2014
    # initial SOC estimate (unless a state file was loaded), applied at start and reset; -1 = cold start: the SOC from the first voltage, read at rest as a BMS reads the pack at wake-up (before that voltage the preset's soc_initial) [1] (range -1.0 .. 1.0). Can be changed at run time.
    soc0: -1.0
    # voltage sensor noise, 1 sigma; -1 = the vehicle's EKF calibration (else 0.5) [V] (range -1.0 .. 50.0). Read-only after start.
    voltage_noise_std_v: -1.0
    # white model error of the terminal voltage, 1 sigma; -1 = the vehicle's EKF calibration (else 0.2) [V] (range -1.0 .. 50.0). Read-only after start.
    voltage_model_std_v: -1.0
    # current sensor white noise, 1 sigma; -1 = the vehicle's EKF calibration (else 1) [A] (range -1.0 .. 100.0). Read-only after start.
    current_noise_std_a: -1.0
    # unknown current sensor bias, 1 sigma; -1 = the vehicle's EKF calibration (else 0.5) [A] (range -1.0 .. 100.0). Read-only after start.
    current_bias_std_a: -1.0
    # error of the model current used when no measurement arrives, 1 sigma; -1 = the vehicle's EKF calibration (else 15) [A] (range -1.0 .. 500.0). Read-only after start.
    model_current_std_a: -1.0
    # SOC random-walk process noise; -1 = the vehicle's EKF calibration (else 1e-09) [1/s] (range -1.0 .. 0.01). Read-only after start.
    q_soc_per_s: -1.0
    # RC-voltage random-walk process noise; -1 = the vehicle's EKF calibration (else 0.0001) [V^2/s] (range -1.0 .. 10.0). Read-only after start.
    q_vrc_per_s: -1.0
    # initial SOC uncertainty with a given soc0, 1 sigma; -1 = the vehicle's EKF calibration (else 0.25) [1] (range -1.0 .. 1.0). Read-only after start.
    p0_soc_std: -1.0
    # augment the state with the R0 scale (follows ageing). Read-only after start.
    estimate_r0: true
    # augment the state with the capacity. Read-only after start.
    estimate_capacity: false
    # Arrhenius E_a/R of R0 (and the RC branches unless the calibration has their own), applied with the measured battery temperature (BatteryState.temperature); 0 = no temperature correction; -1 = the vehicle's EKF calibration (else 0) [K] (range -1.0 .. 20000.0). Read-only after start.
    r_activation_k: -1.0
    # temperature at which the resistance tables hold; -273.15 = the vehicle's EKF calibration (else 25) [degC] (range -273.15 .. 80.0). Read-only after start.
    r_temperature_ref_c: -273.15
    # innovation gate: chi^2(1) probability (0.999 = NIS 10.83); -1 = the vehicle's EKF calibration (else 0.999) [1] (range -1.0 .. 0.999999). Read-only after start.
    gate_probability: -1.0
    # persistent filter state (JSON; core/ekf/state_file.py): loaded at start (a missing, corrupt, future-dated or other-vehicle file is a warning and a cold start), resumed at the first measurement with the rest since it was saved, saved every state_save_period_s of stamp time, at shutdown and at the end of an in-process run; '' = none. Read-only after start.
    state_file: ''
    # save the state file every this much stamp time (atomically: temp file, fsync, rename); 0 = only at shutdown / the end of an in-process run [s] (range 0.0 .. 1000000.0). Can be changed at run time.
    state_save_period_s: 60.0
    # how the input relates to the loaded state: continue = it continues the stream the state was saved from (measurements stamped at or before the saved stamp are already in it and are dropped: a restart after a crash, a replay restarted from its start); new_drive = a new drive (bev run / bev replay): the filter goes on from the state at its first measurement, a start before the saved stamp (logs whose clocks overlap) counting as no rest.  Either way a state saved more than the calibration's future_tolerance_s (1 h) after the first measurement is refused as future-dated (one of: continue, new_drive). Read-only after start.
    state_resume: continue
    # without a measurement this long, the model current drives the prediction [s] (range 0.01 .. 3600.0). Can be changed at run time.
    measurement_timeout_s: 2.0
    # SOC treated as empty for the range; -1 = the preset's soc_min [1] (range -1.0 .. 1.0). Read-only after start.
    min_soc: -1.0
    # distance window of the recent consumption [m] (range 100.0 .. 1000000.0). Read-only after start.
    range_window_m: 15000.0
    # exponential forgetting distance of the long-horizon consumption average; 0 = the recent window only [m] (range 0.0 .. 10000000.0). Read-only after start.
    range_forgetting_m: 80000.0
    # a recent window this many sigma away from the history average is a change of driving (the history restarts there) [1] (range 0.5 .. 100.0). Read-only after start.
    range_change_sigma: 3.0
    # shipped cycle whose simulated consumption seeds the range (one of: udds, hwfet, us06). Read-only after start.
    reference_cycle: udds
    # the range's model consumption from model_calibration (the calibrated model on its reference drive: model_node's load calibration) while a node publishes it; false = the preset's on reference_cycle. Read-only after start.
    use_model_calibration: true
    # a range estimate uses the latest model_calibration from at least this much stamp time before it (it waits until the calibration stream has passed that point, so the result does not depend on which topic arrived first) [s] (range 0.0 .. 3600.0). Read-only after start.
    calibration_delay_s: 20.0
    # relative 1-sigma error of the calibrated model's reference consumption as a forecast of the driving ahead, on top of its calibration std (inverse-variance blend with the history) [1] (range 0.0 .. 10.0). Read-only after start.
    range_model_rel_std: 0.29
    # coverage the range bounds aim at [1] (range 0.5 .. 0.999). Read-only after start.
    range_confidence: 0.9
    # publish range_estimate every N filter steps (range 1 .. 100000). Can be changed at run time.
    range_every_n: 10
    # queue depth of the data topics (range 1 .. 1000000). Read-only after start.
    qos_depth: 1000
    # a measured voltage farther than this outside the vehicle's [min_voltage_v, max_voltage_v] is invalid (predict only) [V] (range 0.0 .. 1000.0). Can be changed at run time.
    voltage_margin_v: 20.0
    # a measured current farther than this outside the vehicle's charge / discharge current limits is invalid (sample rejected) [A] (range 0.0 .. 100000.0). Can be changed at run time.
    current_margin_a: 200.0
    # drive samples faster than this are ignored for the distance [m/s] (range 1.0 .. 200.0). Can be changed at run time.
    max_speed_mps: 70.0
    # a stamp more than this after the last restarts the time base (of the filter: the estimate is kept; of the distance: the gap adds none) [s] (range 0.001 .. 1000000000.0). Can be changed at run time.
    max_gap_s: 60.0
    # /diagnostics WARN when the NIS window mean exceeds this; -1 = what is above normal for the vehicle's EKF calibration (nis_window_warn: 3 with white noise, where a consistent filter reads about 1; far lower for a real pack whose correlated model error is in R) [1] (range -1.0 .. 1000.0). Can be changed at run time.
    diag_warn_nis: -1.0
    # /diagnostics ERROR when the NIS window mean exceeds this; -1 = the calibration's (nis_window_error: 10 with white noise) [1] (range -1.0 .. 1000.0). Can be changed at run time.
    diag_error_nis: -1.0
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
