"""The bev-energy chain as separate processes:

    ros2 launch bev_energy_model pipeline.launch.py cycle:=udds vehicle:=bmw_i3_2014 \
        max_speed:=true record:=bags/run1

cycle_player_node -> model_node -> pack_sim_node -> ekf_node (SOC, range), and recorder_node when
``record`` names a bag folder; each with its documented parameter file from
share/bev_energy_model/config/ and the launch arguments on top.  (Without launch, the same chain
runs in one process: ``ros2 run bev_energy_model pipeline`` or ``bev run``.)

End of the drive (``exit_at_end:=true``, the default: a cycle is finite): the player exits once
the EKF has acknowledged its last sample (or ``exit_wait_s`` after the last acknowledgement);
then the model, the pack simulator and the EKF are stopped one after the other, upstream first
(SIGINT; each processes the input it still has queued, waits until its last messages are
acknowledged, so that the next stage and the recorder have them, and exits; its exit stops the
next).  Once the EKF has exited the launch shuts down, which stops the recorder: it takes what is
still queued, finishes the bag and exits; then the launch ends.  ``exit_at_end:=false`` keeps
the nodes up until Ctrl-C.  A chain node that exits before the end of the drive shuts the launch
down as well (the recorder still finishes its bag), instead of leaving the player stalled.

Ctrl-C (SIGINT, once, twice or a burst) or SIGTERM to the process group: every node finishes
cleanly and exits 0; the recorder finishes the bag (nodes/process.ShutdownSignals), and
``ros2 launch`` exits 0 (nodes/launch_process.quiet_sigint_in_ros2_launch).  The stages and the
recorder take what the stages before them still send while they finish
(``stop_after_upstream_s``), so the bag's last drive samples have their estimates too.

Log time of the bag (``log_time``): ``header`` (the drive's own time) by default with
``max_speed:=true``, where the reception times would squeeze the drive into the seconds it took to
compute; else ``receive``, as rosbag2 (under ``use_sim_time:=true`` that is the /clock time).
"""

import os
import signal

from ament_index_python.packages import get_package_share_directory
import launch
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, RegisterEventHandler
from launch.conditions import IfCondition
from launch.substitutions import IfElseSubstitution, LaunchConfiguration, NotEqualsSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from bev_energy_model.nodes.launch_process import quiet_sigint_in_ros2_launch
from bev_energy_model.pipeline import registry as _registry  # RECORDED: the chain topics

PACKAGE = 'bev_energy_model'


# Start-up in separate processes: a message published before its subscriber is matched is
# lost (volatile QoS).  Measured here: ~100 soc_estimate missing from the bag, 21 samples without
# an estimate, a flow control that waited for acknowledgements lost at the start.  So the
# recorder subscribes to the chain's topics (name:type) at once, not when its discovery finds
# them; each stage takes no input before its outputs are matched at the writer
# (start_when_matched: its input waits in DDS meanwhile); the player starts once drive_sample is
# matched to the model, the EKF and the recorder and its acknowledging soc_estimate publisher to
# it.
def _outputs(*counts):
    """start_when_matched of a stage: (topic, chain subscribers) -> the text without and with
    the recorder (one more subscriber on every output)."""
    without = ','.join(f'{t}:{n}' for t, n in counts if n)
    return without, ','.join(f'{t}:{n + 1}' for t, n in counts)


# The chain subscribers of each output, as the nodes below subscribe with these parameters
# (tests/launch/test_launch_gates.py builds the nodes and counts them): powertrain_state: pack
# simulator, EKF; model_calibration: EKF (use_model_calibration); pack/battery_state: EKF and the
# model (calibration estimate).  (pack/battery_state counted 1 let the pack start before the EKF
# listened: a CI run's EKF got none of the 800 measurements and stepped on the model current.)
_MODEL_OUT = _outputs(
    ('powertrain_state', 2),
    ('model/battery_state', 0),
    ('energy_totals', 0),
    ('model_calibration', 1),
)
_PACK_OUT = _outputs(('pack/battery_state', 2), ('pack/truth', 0))
_EKF_OUT = _outputs(('soc_estimate', 1), ('range_estimate', 0), ('ekf/battery_state', 0))

# Ctrl-C reaches every process at once: each stage and the recorder go on taking input until the
# stages before them have finished (their last messages, sent while they finish, still arrive),
# at most this long [s] - below launch's 5 s to its SIGTERM (which ends the wait too)
STOP_AFTER_UPSTREAM_S = 4.0


def generate_launch_description():
    # ros2 launch itself: SIGINT through launch's handler only, never a KeyboardInterrupt at a
    # random place (Ctrl-C twice once made it exit 2 before it had stopped anything; see there)
    quiet_sigint_in_ros2_launch()
    config = os.path.join(get_package_share_directory(PACKAGE), 'config')
    cycle = LaunchConfiguration('cycle')
    vehicle = LaunchConfiguration('vehicle')
    max_speed = LaunchConfiguration('max_speed')
    use_sim_time = LaunchConfiguration('use_sim_time')
    record = LaunchConfiguration('record')
    exit_at_end = LaunchConfiguration('exit_at_end')
    log_time = LaunchConfiguration('log_time')
    exit_wait_s = LaunchConfiguration('exit_wait_s')
    window = LaunchConfiguration('window')
    recording = NotEqualsSubstitution(record, '')

    def matched(outputs):
        return IfElseSubstitution(recording, outputs[1], outputs[0])

    model = Node(
        package=PACKAGE,
        executable='model_node',
        name='energy_model',
        parameters=[
            os.path.join(config, 'model_node.yaml'),
            {
                'vehicle': vehicle,
                'use_sim_time': use_sim_time,
                'start_when_matched': matched(_MODEL_OUT),
                'stop_after_upstream_s': STOP_AFTER_UPSTREAM_S,
            },
            # its own power drives the simulated pack: estimate the calibration, keep the
            # outputs open loop; the pack's samples are step means (as bev run)
            {'calibration': 'estimate', 'measurement_is_step_mean': True},
        ],
    )
    pack = Node(
        package=PACKAGE,
        executable='pack_sim_node',
        name='pack_sim',
        parameters=[
            os.path.join(config, 'pack_sim_node.yaml'),
            {
                'vehicle': vehicle,
                'use_sim_time': use_sim_time,
                'start_when_matched': matched(_PACK_OUT),
                'stop_after_upstream_s': STOP_AFTER_UPSTREAM_S,
            },
        ],
    )
    ekf = Node(
        package=PACKAGE,
        executable='ekf_node',
        name='soc_ekf',
        parameters=[
            os.path.join(config, 'ekf_node.yaml'),
            {
                'vehicle': vehicle,
                'use_sim_time': use_sim_time,
                'start_when_matched': matched(_EKF_OUT),
                'stop_after_upstream_s': STOP_AFTER_UPSTREAM_S,
            },
        ],
    )
    recorder = Node(
        package=PACKAGE,
        executable='recorder_node',
        name='recorder',
        condition=IfCondition(recording),
        parameters=[
            os.path.join(config, 'recorder_node.yaml'),
            {
                'output': record,
                'use_sim_time': use_sim_time,
                'log_time': log_time,
                # the chain's topics at once; every other topic (diagnostics, /clock) when found
                'topics': ','.join(_registry.RECORDED),
                'regex': '.*',
                'stop_after_upstream_s': STOP_AFTER_UPSTREAM_S,
            },
        ],
    )
    # drive_sample is read by the model and the EKF (and the recorder): the player starts once
    # all of them (and the later stages) listen, so that none misses the first samples
    player = Node(
        package=PACKAGE,
        executable='cycle_player_node',
        name='cycle_player',
        parameters=[
            os.path.join(config, 'cycle_player_node.yaml'),
            {
                'cycle': cycle,
                'max_speed': max_speed,
                'publish_clock': use_sim_time,
                'wait_for_subscribers': IfElseSubstitution(recording, '3', '2'),
                # flow control: the EKF's estimate, the last stage, acknowledges
                'flow_control_topic': 'soc_estimate',
                'flow_control_type': 'soc_estimate',
                'window': ParameterValue(window, value_type=int),
                'exit_at_end': exit_at_end,
                'exit_wait_s': ParameterValue(exit_wait_s, value_type=float),
            },
        ],
    )

    chain = {'energy_model': model, 'pack_sim': pack, 'soc_ekf': ekf}  # upstream first
    running = set(chain)
    ended = []  # the player has ended

    def stop_next():
        """After the drive: SIGINT the first stage still running (it processes the input it
        has queued, waits for its outputs' acknowledgements and exits, see process.run_node);
        its exit stops the next one; the last one's ends the launch.  All at once, a stage
        stopped before its upstream had finished lost the input still on its way."""
        for name, n in chain.items():
            if name in running:
                return [
                    EmitEvent(
                        event=launch.events.process.SignalProcess(
                            signal_number=signal.SIGINT,
                            process_matcher=launch.events.matches_action(n),
                        )
                    )
                ]
        return [EmitEvent(event=launch.events.Shutdown(reason='end of the drive'))]

    def on_player_exit(event, context):
        ended.append(event.returncode)
        how = 'ended' if event.returncode == 0 else f'failed (exit code {event.returncode})'
        return [
            LogInfo(
                msg=f'cycle_player {how}: stopping the chain stage by stage, then the recorder'
            ),
            *stop_next(),
        ]

    def on_chain_exit(name):
        def handler(event, context):
            running.discard(name)
            if not ended:
                return [
                    EmitEvent(
                        event=launch.events.Shutdown(
                            reason=f'{name} exited (code {event.returncode}) before the end '
                            'of the drive'
                        )
                    )
                ]
            return stop_next()

        return handler

    return LaunchDescription(
        [
            DeclareLaunchArgument(
                'cycle', default_value='udds', description='cycle name or CSV path'
            ),
            DeclareLaunchArgument(
                'vehicle', default_value='bmw_i3_2014', description='vehicle preset or YAML path'
            ),
            DeclareLaunchArgument(
                'max_speed', default_value='false', description='play as fast as consumers keep up'
            ),
            DeclareLaunchArgument(
                'use_sim_time', default_value='false', description='run the chain on /clock'
            ),
            DeclareLaunchArgument(
                'record',
                default_value='',
                description="bag folder to record every topic to; '' = no recorder",
            ),
            DeclareLaunchArgument(
                'exit_at_end',
                default_value='true',
                description='end the launch after the drive, once the recorder has closed the '
                'bag; false = run until Ctrl-C',
            ),
            DeclareLaunchArgument(
                'window',
                default_value='64',
                description='max_speed: samples in flight before the player waits for the '
                "chain's acknowledgements (below every queue depth, 1000)",
            ),
            DeclareLaunchArgument(
                'exit_wait_s',
                default_value='5.0',
                description='exit_at_end: the player ends at most this long [s] after the last '
                'acknowledgement of the chain (the chain still finishes what it has)',
            ),
            DeclareLaunchArgument(
                'log_time',
                default_value=IfElseSubstitution(max_speed, 'header', 'receive'),
                description="the bag's log time: 'header' (the drive's time; default with "
                "max_speed) or 'receive' (reception time, as rosbag2)",
            ),
            model,
            pack,
            ekf,
            recorder,
            player,
            RegisterEventHandler(
                launch.event_handlers.OnProcessExit(target_action=player, on_exit=on_player_exit),
                condition=IfCondition(exit_at_end),
            ),
            *[
                RegisterEventHandler(
                    launch.event_handlers.OnProcessExit(
                        target_action=n, on_exit=on_chain_exit(name)
                    )
                )
                for name, n in chain.items()
            ],
        ]
    )
