"""process.flush_publishers: at the end of a process, wait for the subscribers'
acknowledgements - bounded, cut short by ``stop``, naming the topics left unacknowledged, and
in slices, so that the signal thread runs meanwhile (rclpy holds the GIL for the whole of one
``wait_for_all_acked``).  The subscriber that never acknowledges is a process stopped with
SIGSTOP."""

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

pytestmark = pytest.mark.ros

SUBSCRIBER = textwrap.dedent(
    """
    import rclpy
    from std_msgs.msg import Int64
    from bev_energy_model.nodes.common import data_qos
    rclpy.init()
    n = rclpy.create_node('flush_sub')
    n.create_subscription(Int64, 'flush_topic', lambda m: None, data_qos())
    print('ready', flush=True)
    while True:
        rclpy.spin_once(n, timeout_sec=0.1)
    """
)


@pytest.fixture
def stalled(ros_context):
    """(node, publisher) with one matched reliable subscriber in a process that is stopped."""
    import rclpy
    from std_msgs.msg import Int64
    from waiting import wait_until

    from bev_energy_model.nodes.common import data_qos

    proc = subprocess.Popen([sys.executable, '-c', SUBSCRIBER], stdout=subprocess.PIPE, text=True)
    node = rclpy.create_node('flush_pub', context=ros_context)
    try:
        assert proc.stdout.readline().strip() == 'ready'
        pub = node.create_publisher(Int64, 'flush_topic', data_qos())
        assert wait_until(lambda: pub.get_subscription_count() >= 1, 30.0)
        os.kill(proc.pid, signal.SIGSTOP)
        pub.publish(Int64(data=1))
        yield node, pub
    finally:
        proc.kill()
        proc.wait()
        node.destroy_node()


def test_an_acknowledged_queue_returns_at_once(ros_context):
    import rclpy

    from bev_energy_model.nodes.process import flush_publishers

    node = rclpy.create_node('flush_quiet', context=ros_context)
    try:
        t0 = time.monotonic()
        assert flush_publishers(node, budget_s=5.0) == []
        assert time.monotonic() - t0 < 1.0
    finally:
        node.destroy_node()


def test_an_unacknowledged_topic_is_named_after_the_budget(stalled):
    from bev_energy_model.nodes.process import flush_publishers

    node, _ = stalled
    ticks = []
    done = threading.Event()

    def other_thread():  # as the signal thread: it must run during the wait
        while not done.is_set():
            ticks.append(1)
            time.sleep(0.001)

    th = threading.Thread(target=other_thread)
    th.start()
    t0 = time.monotonic()
    try:
        left = flush_publishers(node, budget_s=1.0)
    finally:
        done.set()
        th.join()
    dt = time.monotonic() - t0
    assert left == ['/flush_topic']
    assert 0.9 < dt < 3.0
    # one wait_for_all_acked of 1 s let such a thread run once; in slices it runs at least
    # once per slice (it gets the GIL between two)
    from bev_energy_model.nodes.process import FLUSH_SLICE_S

    assert len(ticks) >= 0.5 * 1.0 / FLUSH_SLICE_S, len(ticks)


def test_stop_ends_the_wait(stalled):
    from bev_energy_model.nodes.process import flush_publishers

    node, _ = stalled
    t_stop = time.monotonic() + 0.3
    t0 = time.monotonic()
    left = flush_publishers(node, budget_s=20.0, stop=lambda: time.monotonic() > t_stop)
    assert left == ['/flush_topic']
    assert time.monotonic() - t0 < 3.0
