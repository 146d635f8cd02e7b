"""start_when_matched (process.run_node): a stage in its own process takes no input before its
outputs are matched, so what it would have published to a later stage that is not matched yet
is not lost (measured under ros2 launch: 21 samples without an estimate, ~100 missing from the
bag, a flow control stalled on lost acknowledgements)."""

from pathlib import Path
import signal
import subprocess

from ament_index_python.packages import get_package_prefix
import pytest
from rclpy.parameter import Parameter
from rosutil import spin_until

from bev_energy_model.nodes.common import data_qos, s_to_stamp, unmatched_outputs


def test_unmatched_outputs_counts_matched_subscriptions(rig):
    from bev_energy_model.nodes.model_node import ModelNode
    from bev_msgs.msg import PowertrainState

    node = rig.add(ModelNode, 'energy_model')
    assert unmatched_outputs(node, [('powertrain_state', 1)]) == ['/powertrain_state (0 of 1)']
    rig.probe.create_subscription(PowertrainState, 'powertrain_state', lambda m: None, 10)
    assert rig.spin(lambda: not unmatched_outputs(node, [('powertrain_state', 1)]))


def test_a_malformed_value_is_refused(ros_context):
    from bev_energy_model.nodes.common import StartupError
    from bev_energy_model.nodes.model_node import ModelNode

    with pytest.raises(StartupError, match='start_when_matched'):
        ModelNode(
            'energy_model',
            context=ros_context,
            parameter_overrides=[Parameter('start_when_matched', value='powertrain_state')],
        )


def test_input_waits_until_the_output_is_matched(ros_context):
    """Samples published to a model process before anything listens to its powertrain_state
    are all modelled once a subscriber comes, none lost."""
    from rcl_interfaces.msg import Log
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from bev_msgs.msg import DriveSample, PowertrainState

    exe = Path(get_package_prefix('bev_energy_model')) / 'lib' / 'bev_energy_model' / 'model_node'
    proc = subprocess.Popen(
        [str(exe), '--ros-args', '-p', 'start_when_matched:=powertrain_state:1'],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    probe = rclpy.create_node('matched_probe', context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(probe)
    try:
        logs = []
        probe.create_subscription(
            Log,
            '/rosout',
            lambda m: logs.append(m.msg) if m.name == 'energy_model' else None,
            QoSProfile(
                depth=1000,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL,
            ),
        )
        pub = probe.create_publisher(DriveSample, 'drive_sample', data_qos())
        assert spin_until(ex, lambda: pub.get_subscription_count() >= 1, 30.0)
        for k in range(50):
            m = DriveSample(sequence=k, speed_mps=min(0.5 * k, 10.0))
            m.header.stamp = s_to_stamp(10.0 + 0.1 * k)
            pub.publish(m)
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=20))
        # subscribe only once the process waits (its constructor may still run when its input
        # is matched: loading the compiled model step takes ~0.5 s), read from its /rosout
        assert spin_until(ex, lambda: any('waiting for subscribers' in x for x in logs), 30.0)
        got = []
        probe.create_subscription(PowertrainState, 'powertrain_state', got.append, data_qos())
        assert spin_until(ex, lambda: len(got) >= 50, 30.0), len(got)
        assert [s.sequence for s in got] == list(range(50))
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
        probe.destroy_node()
        ex.shutdown()
    assert proc.returncode == 0, out
    assert 'waiting for subscribers before taking input: /powertrain_state (0 of 1)' in out, out
    assert 'outputs matched after' in out, out
