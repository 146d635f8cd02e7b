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


class _WaitingModel:
    """A model process with start_when_matched:=powertrain_state:1, a probe node that reads its
    /rosout, publishes drive samples to it and (``listen``) subscribes to its output."""

    def __init__(self, ros_context):
        from rcl_interfaces.msg import Log
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from bev_msgs.msg import DriveSample

        lib = Path(get_package_prefix('bev_energy_model')) / 'lib' / 'bev_energy_model'
        self.proc = subprocess.Popen(
            [
                str(lib / 'model_node'),
                '--ros-args',
                '-p',
                'start_when_matched:=powertrain_state:1',
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.probe = rclpy.create_node('matched_probe', context=ros_context)
        self.ex = SingleThreadedExecutor(context=ros_context)
        self.ex.add_node(self.probe)
        self.logs = []
        self.got = []
        self.probe.create_subscription(
            Log,
            '/rosout',
            lambda m: self.logs.append(m.msg) if m.name == 'energy_model' else None,
            QoSProfile(
                depth=1000,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL,
            ),
        )
        self.pub = self.probe.create_publisher(DriveSample, 'drive_sample', data_qos())

    def publish(self, n):
        import rclpy

        from bev_msgs.msg import DriveSample

        assert spin_until(self.ex, lambda: self.pub.get_subscription_count() >= 1, 30.0)
        for k in range(n):
            m = DriveSample(sequence=k, speed_mps=min(0.5 * k, 10.0))
            m.header.stamp = s_to_stamp(10.0 + 0.1 * k)
            self.pub.publish(m)
        assert self.pub.wait_for_all_acked(rclpy.duration.Duration(seconds=20))

    def logged(self, text, timeout=30.0):
        return spin_until(self.ex, lambda: any(text in x for x in self.logs), timeout)

    def listen(self):
        from bev_msgs.msg import PowertrainState

        self.probe.create_subscription(
            PowertrainState, 'powertrain_state', self.got.append, data_qos()
        )

    def end(self, timeout=30.0):
        """Wait for the process to exit (SIGKILL after ``timeout``); its output."""
        try:
            out, _ = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        self.probe.destroy_node()
        self.ex.shutdown()
        return out


def test_input_waits_until_the_output_is_matched(ros_context):
    """Samples published to a model process before anything listens to its powertrain_state
    are all modelled once a subscriber comes, none lost."""
    w = _WaitingModel(ros_context)
    try:
        w.publish(50)
        # subscribe only once the process waits (its constructor may still run when its input
        # is matched: loading the compiled model step takes ~0.5 s), read from its /rosout
        assert w.logged('waiting for subscribers')
        w.listen()
        assert spin_until(w.ex, lambda: len(w.got) >= 50, 30.0), len(w.got)
        assert [s.sequence for s in w.got] == list(range(50))
    finally:
        w.proc.send_signal(signal.SIGINT)
        out = w.end()
    assert w.proc.returncode == 0, out
    assert 'waiting for subscribers before taking input: /powertrain_state (0 of 1)' in out, out
    assert 'outputs matched after' in out, out


@pytest.mark.parametrize('signals', [1, 2], ids=['SIGINT', 'SIGINT-forwarded-by-launch'])
def test_a_stop_while_waiting_with_input_queued_waits_for_the_outputs(ros_context, signals):
    """The launch stops a stage that still waits for its outputs (its player published the
    whole drive and ended first): its queued input is modelled once the output is matched and
    reaches the subscriber, all of it, in order (before: processed at once into an output
    nobody had matched - a CI launch's bag lacked the first 25 of 800 pack samples).  Also with
    a second SIGINT right after the first (Ctrl-C in a terminal: launch forwards one more)."""
    w = _WaitingModel(ros_context)
    try:
        w.publish(50)
        assert w.logged('waiting for subscribers')
        for _ in range(signals):
            w.proc.send_signal(signal.SIGINT)
        assert w.logged('while waiting for subscribers, with input queued: waiting up to')
        w.listen()
        assert spin_until(w.ex, lambda: len(w.got) >= 50, 30.0), len(w.got)
        out = w.end()
    finally:
        if w.proc.poll() is None:
            w.proc.kill()
    assert w.proc.returncode == 0, out
    assert [s.sequence for s in w.got] == list(range(50)), out
    assert 'outputs matched after' in out and 'processing the queued input' in out, out
    assert 'processed the 50 messages still queued' in out, out


@pytest.mark.parametrize('again', [signal.SIGTERM], ids=['SIGTERM'])
def test_an_insisting_signal_stops_the_wait(ros_context, again):
    """SIGTERM during that wait (launch escalates to it 5 s after its SIGINT; a SIGINT more
    than 0.3 s after the first does the same, see test_process_signals.py) ends it: the process
    exits 0 at once and says what its unmatched output lost."""
    w = _WaitingModel(ros_context)
    try:
        w.publish(20)
        assert w.logged('waiting for subscribers')
        w.proc.send_signal(signal.SIGINT)
        assert w.logged('waiting up to')
        w.proc.send_signal(again)
        out = w.end(timeout=8.0)  # well before the wait's own budget (10 s) would end it
    finally:
        if w.proc.poll() is None:
            w.proc.kill()
    assert w.proc.returncode == 0, out
    assert (
        f'{again.name} received: processing the queued input with /powertrain_state (0 of 1) '
        'unmatched' in out
    ), out
    assert 'shut down: SIGINT (2 signals' in out, out


def test_a_stop_while_waiting_with_nothing_queued_stops_at_once(ros_context):
    w = _WaitingModel(ros_context)
    try:
        assert w.logged('waiting for subscribers')
        w.proc.send_signal(signal.SIGINT)
        out = w.end(timeout=8.0)
    finally:
        if w.proc.poll() is None:
            w.proc.kill()
    assert w.proc.returncode == 0, out
    assert 'waiting up to' not in out and 'shut down: SIGINT' in out, out
