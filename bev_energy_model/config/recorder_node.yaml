# recorder_node (default node name recorder): records topics to an MCAP bag
# Use: ros2 run bev_energy_model recorder_node --ros-args --params-file recorder_node.yaml
# Every key: description [unit] (range). The values are the defaults.
# Generated from the node's declarations by scripts/gen_config.py; edit values freely in a copy.

recorder:
  ros__parameters:
    # bag folder to create; '' = bags/rosbag2_<date>-<time> under the working directory. Read-only after start.
    output: ''
    # replace an existing bag folder. Read-only after start.
    overwrite: false
    # comma-separated topics to record (name or name:pkg/msg/Type); '' with an empty regex = all topics. Read-only after start.
    topics: ''
    # record topics whose full name matches (in addition to topics). Read-only after start.
    regex: ''
    # never record topics whose full name matches. Read-only after start.
    exclude_regex: ^/(rosout|parameter_events)$
    # graph polling period for new topics [s] (range 0.01 .. 60.0). Can be changed at run time.
    discovery_period_s: 0.5
    # keep-last depth of the subscriptions (range 1 .. 1000000). Read-only after start.
    qos_depth: 10000
    # MCAP chunk size [KiB] (range 1 .. 1048576). Read-only after start.
    chunk_size_kib: 1024
    # chunk compression (one of: zstd, lz4, none). Read-only after start.
    compression: zstd
    # close the open chunk at least this often (what a SIGKILL can lose); 0 = only full chunks [s] (range 0.0 .. 3600.0). Can be changed at run time.
    flush_interval_s: 1.0
    # publish_time = the header stamp when the type has one (else the receive time). Read-only after start.
    use_header_stamp: true
    # period of the /diagnostics report (also sent at once when the level changes) [s] (range 0.1 .. 60.0). Read-only after start.
    diag_period_s: 1.0
    # /diagnostics WARN when rejected / received inputs over the last two periods exceed this [1] (range 0.0 .. 1.0). Can be changed at run time.
    diag_warn_reject_ratio: 0.01
    # /diagnostics ERROR when rejected / received inputs over the last two periods exceed this [1] (range 0.0 .. 1.0). Can be changed at run time.
    diag_error_reject_ratio: 0.5
    # log time of each message: 'receive' = the reception time (system clock, or /clock under use_sim_time), as rosbag2; 'header' = the header stamp (the drive's own time, for runs faster than real time); a message without one takes the latest log time (one of: receive, header). Read-only after start.
    log_time: receive
    # at a stop (SIGINT / SIGTERM), go on taking input for at most this long, until no earlier stage publishes to this one any more: what they send while they finish still reaches it (a Ctrl-C stops every process at once); SIGTERM or Ctrl-C again ends it; 0 = stop at once [s] (range 0.0 .. 60.0). Read-only after start.
    stop_after_upstream_s: 0.0
