# cycle_player_node (default node name cycle_player): publishes a drive cycle as DriveSample
# Use: ros2 run bev_energy_model cycle_player_node --ros-args --params-file cycle_player_node.yaml
# Every key: description [unit] (range). The values are the defaults.
# Generated from the node's declarations by scripts/gen_config.py; edit values freely in a copy.

cycle_player:
  ros__parameters:
    # drive cycle: a shipped name (udds, hwfet, us06) or a CSV path time_s,speed_mps[,grade_rad]. Read-only after start.
    cycle: udds
    # publication rate; the cycle is resampled linearly to it; 0 = the file's own samples [Hz] (range 0.0 .. 1000.0). Read-only after start.
    rate_hz: 10.0
    # how many times the cycle is played back to back (time continues) (range 1 .. 100000). Read-only after start.
    repeat: 1
    # playback speed relative to real time (real-time pacing) [x] (range 0.001 .. 1000000.0). Can be changed at run time.
    speed_factor: 1.0
    # publish as fast as the consumers keep up (flow control) instead of pacing by the clock. Can be changed at run time.
    max_speed: false
    # max_speed: samples in flight before waiting for acknowledgements (range 1 .. 10000). Can be changed at run time.
    window: 64
    # max_speed: topic whose messages (one per sample) acknowledge consumption. Read-only after start.
    flow_control_topic: powertrain_state
    # message type of flow_control_topic (one of: powertrain_state, pack_truth, soc_estimate, battery_state, drive_sample). Read-only after start.
    flow_control_type: powertrain_state
    # publish /clock with the sample time so the rest runs on sim time. Read-only after start.
    publish_clock: false
    # stamp of the first sample; 0 = the clock time at start [s] (range 0.0 .. 4000000000.0). Read-only after start.
    start_time_s: 0.0
    # start only once this many subscriptions match drive_sample (range 0 .. 1000). Read-only after start.
    wait_for_subscribers: 1
    # queue depth of drive_sample (range 1 .. 1000000). Read-only after start.
    qos_depth: 1000
    # header.frame_id of the samples. Read-only after start.
    frame_id: base_link
    # period of the /diagnostics report (also sent at once when the level changes) [s] (range 0.1 .. 60.0). Read-only after start.
    diag_period_s: 1.0
    # /diagnostics WARN when rejected / received inputs over the last two periods exceed this [1] (range 0.0 .. 1.0). Can be changed at run time.
    diag_warn_reject_ratio: 0.01
    # /diagnostics ERROR when rejected / received inputs over the last two periods exceed this [1] (range 0.0 .. 1.0). Can be changed at run time.
    diag_error_reject_ratio: 0.5
    # end the process once the cycle has been played and its last sample acknowledged on flow_control_topic (the chain is done). Read-only after start.
    exit_at_end: false
    # exit_at_end: wait at most this long after the last acknowledgement for the rest [s] (range 0.0 .. 3600.0). Read-only after start.
    exit_wait_s: 5.0
