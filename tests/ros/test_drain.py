"""process.drain_subscriptions: at the end of a process, the messages already queued on a
node's subscriptions are processed (the launch's end of drive relies on it), timers are not run,
and a failing callback does not stop the rest."""

import pytest

pytestmark = pytest.mark.ros


def _delivered(pub, n_expected_subs=1, timeout_s=10.0):
    from rclpy.duration import Duration

    return pub.get_subscription_count() >= n_expected_subs and pub.wait_for_all_acked(
        Duration(seconds=timeout_s)
    )


def test_drain_runs_every_queued_message_and_no_timer(ros_context):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Int64
    from waiting import wait_until

    from bev_energy_model.nodes.common import data_qos
    from bev_energy_model.nodes.process import drain_subscriptions

    src = rclpy.create_node('drain_src', context=ros_context)
    dst = rclpy.create_node('drain_dst', context=ros_context)
    got_a, got_b, ticks = [], [], []
    dst.create_subscription(Int64, 'drain_a', lambda m: got_a.append(m.data), data_qos())

    def bad_then_good(m):
        if m.data == 3:
            raise RuntimeError('one bad message')
        got_b.append(m.data)

    dst.create_subscription(Int64, 'drain_b', bad_then_good, data_qos())
    dst.create_timer(0.001, lambda: ticks.append(1))
    pa = src.create_publisher(Int64, 'drain_a', data_qos())
    pb = src.create_publisher(Int64, 'drain_b', data_qos())
    try:
        ex = SingleThreadedExecutor(context=ros_context)
        ex.add_node(src)  # only the source spins: dst's queue fills up
        assert wait_until(
            lambda: pa.get_subscription_count() >= 1 and pb.get_subscription_count() >= 1,
            timeout_s=10.0,
            step=lambda: ex.spin_once(timeout_sec=0.01),
        )
        for i in range(300):
            pa.publish(Int64(data=i))
        for i in range(7):
            pb.publish(Int64(data=i))
        assert _delivered(pa) and _delivered(pb)
        taken, empty = drain_subscriptions(dst)
        assert empty
        assert taken == 307
        assert got_a == list(range(300))  # all, in order
        assert got_b == [0, 1, 2, 4, 5, 6]  # the failing one logged, the rest run
        assert ticks == []  # no timer ran
        assert drain_subscriptions(dst) == (0, True)
    finally:
        ex.shutdown()
        src.destroy_node()
        dst.destroy_node()
