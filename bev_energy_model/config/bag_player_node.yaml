# bag_player_node (default node name bag_player): plays an MCAP bag back
# Use: ros2 run bev_energy_model bag_player_node --ros-args --params-file bag_player_node.yaml
# Every key: description [unit] (range). The values are the defaults.
# Generated from the node's declarations by scripts/gen_config.py; edit values freely in a copy.

bag_player:
  ros__parameters:
    # bag folder or .mcap file to play. Read-only after start.
    bag: ''
    # playback speed relative to the recorded time [x] (range 0.001 .. 1000000.0). Can be changed at run time.
    rate: 1.0
    # publish as fast as the consumers keep up (flow control). Can be changed at run time.
    max_speed: false
    # max_speed: flow_control_source messages in flight (range 1 .. 100000). Can be changed at run time.
    window: 64
    # max_speed: the (output) topic whose messages need acknowledging. Read-only after start.
    flow_control_source: drive_sample
    # max_speed: topic whose messages acknowledge. Read-only after start.
    flow_control_topic: powertrain_state
    # message type of flow_control_topic (one of: powertrain_state, pack_truth, soc_estimate, battery_state, drive_sample). Read-only after start.
    flow_control_type: powertrain_state
    # publish /clock with the recorded log time. Read-only after start.
    publish_clock: false
    # comma-separated recorded topics to play; '' = all. Read-only after start.
    topics: ''
    # comma-separated recorded topics not to play. Read-only after start.
    exclude_topics: ''
    # comma-separated from:=to topic remappings. Read-only after start.
    remap: ''
    # skip this much of the beginning of the bag [s] (range 0.0 .. 1000000000.0). Read-only after start.
    start_offset_s: 0.0
    # start again at the end. Read-only after start.
    loop: false
    # start once flow_control_source (or, without it, any played topic) has this many subscriptions (range 0 .. 1000). Read-only after start.
    wait_for_subscribers: 0
    # keep-last depth of the publishers (range 1 .. 1000000). Read-only after start.
    qos_depth: 1000
    # period of the /diagnostics report (also sent at once when the level changes) [s] (range 0.1 .. 60.0). Read-only after start.
    diag_period_s: 1.0
    # /diagnostics WARN when rejected / received inputs over the last two periods exceed this [1] (range 0.0 .. 1.0). Can be changed at run time.
    diag_warn_reject_ratio: 0.01
    # /diagnostics ERROR when rejected / received inputs over the last two periods exceed this [1] (range 0.0 .. 1.0). Can be changed at run time.
    diag_error_reject_ratio: 0.5
