"""process.drain_while_upstream (``stop_after_upstream_s``): at a stop, a stage goes on taking
input until no earlier stage publishes to it - what they send while they finish (a Ctrl-C
reaches every process of a launch at once) still arrives; bounded, ended early by an insisting
signal, at once when nothing upstream publishes.  The launch end to end:
tests/launch/test_ros2_launch_signals.py."""

import signal
import threading
import time

import pytest
from rclpy.parameter import Parameter

pytestmark = pytest.mark.ros


class _Stage:
    def __init__(self, ros_context, budget_s):
        import rclpy
        from std_msgs.msg import Int64

        from bev_energy_model.nodes.common import data_qos

        self.got = []
        self.node = rclpy.create_node(
            'upstream_dst',
            context=ros_context,
            parameter_overrides=[Parameter('stop_after_upstream_s', value=budget_s)],
            automatically_declare_parameters_from_overrides=True,
        )
        sub = self.node.create_subscription(
            Int64, 'upstream_data', lambda m: self.got.append(m.data), data_qos()
        )
        self.node.upstream_subscriptions = [sub]
        self.src = rclpy.create_node('upstream_src', context=ros_context)
        self.pub = self.src.create_publisher(Int64, 'upstream_data', data_qos())
        end = time.monotonic() + 20.0
        while sub.get_publisher_count() < 1 or self.pub.get_subscription_count() < 1:
            assert time.monotonic() < end, 'never matched'
            time.sleep(0.01)

    def finish_upstream_later(self, n, period_s=0.05):
        """An earlier stage that publishes n more messages while it finishes, then leaves."""
        from rclpy.duration import Duration
        from std_msgs.msg import Int64

        def run():
            for i in range(n):
                self.pub.publish(Int64(data=i))
                time.sleep(period_s)
            self.pub.wait_for_all_acked(Duration(seconds=10))
            self.src.destroy_publisher(self.pub)

        th = threading.Thread(target=run)
        th.start()
        return th

    def close(self):
        self.node.destroy_node()
        self.src.destroy_node()


def _signals(*sigs):
    from bev_energy_model.nodes.process import ShutdownSignals

    s = ShutdownSignals()
    for sig in sigs:
        s._note(sig)
    return s


def test_what_the_earlier_stage_sends_while_it_finishes_arrives(ros_context):
    from bev_energy_model.nodes.process import drain_while_upstream

    st = _Stage(ros_context, 10.0)
    try:
        th = st.finish_upstream_later(20)
        taken = drain_while_upstream(st.node, _signals(signal.SIGINT))
        th.join()
        assert taken == 20 and st.got == list(range(20))
    finally:
        st.close()


def test_nothing_upstream_returns_at_once(ros_context):
    from bev_energy_model.nodes.process import drain_while_upstream

    st = _Stage(ros_context, 10.0)
    try:
        st.src.destroy_publisher(st.pub)
        sub = st.node.upstream_subscriptions[0]
        end = time.monotonic() + 10.0
        while sub.get_publisher_count() and time.monotonic() < end:
            time.sleep(0.01)
        t0 = time.monotonic()
        assert drain_while_upstream(st.node, _signals(signal.SIGINT)) == 0
        assert time.monotonic() - t0 < 0.5
    finally:
        st.close()


def test_off_by_default(ros_context):
    from bev_energy_model.nodes.process import drain_while_upstream

    st = _Stage(ros_context, 0.0)
    try:
        t0 = time.monotonic()
        assert drain_while_upstream(st.node, _signals(signal.SIGINT)) == 0
        assert time.monotonic() - t0 < 0.5
    finally:
        st.close()


def test_the_budget_bounds_it(ros_context):
    from bev_energy_model.nodes.process import drain_while_upstream

    st = _Stage(ros_context, 0.5)
    try:
        t0 = time.monotonic()
        assert drain_while_upstream(st.node, _signals(signal.SIGINT)) == 0  # never finishes
        assert 0.45 < time.monotonic() - t0 < 2.0
    finally:
        st.close()


def test_sigterm_ends_it(ros_context):
    from bev_energy_model.nodes.process import drain_while_upstream

    st = _Stage(ros_context, 20.0)
    try:
        s = _signals(signal.SIGINT)
        threading.Timer(0.3, s._note, args=(signal.SIGTERM,)).start()
        t0 = time.monotonic()
        drain_while_upstream(st.node, s)
        assert time.monotonic() - t0 < 3.0
    finally:
        st.close()
