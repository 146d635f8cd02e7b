# pack_sim_node (default node name pack_sim): the truth pack and its sensors
# Use: ros2 run bev_energy_model pack_sim_node --ros-args --params-file pack_sim_node.yaml
# Every key: description [unit] (range). The values are the defaults.
# Generated from the node's declarations by scripts/gen_config.py; edit values freely in a copy.

pack_sim:
  ros__parameters:
    # vehicle preset name or YAML path (the truth pack starts from this preset's battery). Read-only after start.
    vehicle: bmw_i3_2014
    # initial truth SOC, applied at start and reset; -1 = the preset's soc_initial [1] (range -1.0 .. 1.0). Can be changed at run time.
    soc0: -1.0
    # truth capacity / model capacity [1] (range 0.3 .. 2.0). Read-only after start.
    capacity_scale: 1.0
    # truth R0 / model R0 [1] (range 0.1 .. 10.0). Read-only after start.
    r0_scale: 1.0
    # offset added to the OCV table [V] (range -50.0 .. 50.0). Read-only after start.
    ocv_offset_v: 0.0
    # truth R1 / model R1 (the model's RC branch) [1] (range 0.0 .. 10.0). Read-only after start.
    rc1_scale: 1.0
    # resistance of the extra RC branch; 0 = none [ohm] (range 0.0 .. 2.0). Read-only after start.
    rc2_r_ohm: 0.0
    # time constant of the extra RC branch [s] (range 1.0 .. 100000.0). Read-only after start.
    rc2_tau_s: 600.0
    # Gaussian noise on the measured voltage, 1 sigma [V] (range 0.0 .. 50.0). Read-only after start.
    voltage_noise_std_v: 0.0
    # Gaussian noise on the measured current, 1 sigma [A] (range 0.0 .. 100.0). Read-only after start.
    current_noise_std_a: 0.0
    # constant offset of the voltage sensor [V] (range -50.0 .. 50.0). Read-only after start.
    voltage_bias_v: 0.0
    # constant offset of the current sensor (+ = reads more discharge) [A] (range -100.0 .. 100.0). Read-only after start.
    current_bias_a: 0.0
    # seed of the sensor noise (range 0 .. 2147483647). Read-only after start.
    seed: 0
    # queue depth of the data topics (range 1 .. 1000000). Read-only after start.
    qos_depth: 1000
    # a stamp this much earlier than the last restarts the time base (the truth state is kept) [s] (range 0.0 .. 1000000.0). Can be changed at run time.
    time_jump_reset_s: 1.0
    # a stamp more than this after the last restarts the time base (the truth state is kept; the gap is not integrated) [s] (range 0.001 .. 1000000000.0). Can be changed at run time.
    max_gap_s: 60.0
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
