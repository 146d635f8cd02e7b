"""Ctrl-C of ``ros2 launch ... pipeline.launch.py record:=BAG`` (issue 12, items 2 and 7): one
SIGINT, or two in quick succession (Ctrl-C twice; ``timeout -s INT``, which launch forwards as a
second one), to the whole process group as a terminal sends it.  Every node finishes, exits 0
and says so; the bag is complete (footer, summary, metadata.yaml); no traceback, no rosout
error.  Before: KeyboardInterrupt tracebacks from every node, exit -2, a bag without
metadata.yaml that needed ``bev bag repair``, while the log said 'bag ... closed'.  And ``ros2
launch`` itself exits 0 (nodes/launch_process.py): Ctrl-C twice once made it exit 2 before it
had logged or stopped anything (a KeyboardInterrupt inside its own handling of the first), a
burst hung it."""

import os
import shutil
import signal
import subprocess
import time

import pytest

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        shutil.which('ros2') is None,
        reason='the ros2 command line tools are not installed (make setup builds them from '
        '../shared/vendor/ros2-jazzy-tools or ROS2_TOOLS_SRC; a stock Jazzy install has them)',
    ),
]

NODES = ('energy_model', 'pack_sim', 'soc_ekf', 'recorder', 'cycle_player')
PER_SAMPLE = (
    '/powertrain_state',
    '/model/battery_state',
    '/pack/truth',
    '/pack/battery_state',
    '/soc_estimate',
    '/ekf/battery_state',
)


def _wait_until(pred, timeout):
    end = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > end:
            return False
        time.sleep(0.05)
    return True


@pytest.mark.parametrize(
    'signals',
    [(signal.SIGINT,), (signal.SIGINT, signal.SIGINT), (signal.SIGINT,) * 50],
    ids=['ctrl-c', 'ctrl-c-twice', 'a-burst'],
)
def test_ctrl_c_of_ros2_launch_finishes_every_node_and_the_bag(ros_context, tmp_path, signals):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from bev_energy_model.bag import BagReader
    from bev_energy_model.nodes.common import data_qos
    from bev_msgs.msg import SocEstimate

    probe = rclpy.create_node('launch_probe', context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(probe)
    estimates = []
    probe.create_subscription(SocEstimate, 'soc_estimate', estimates.append, data_qos())

    def running():  # the chain runs end to end: the EKF publishes estimates
        ex.spin_once(timeout_sec=0.05)
        return len(estimates) >= 20

    bag = tmp_path / 'bag'
    log_path = tmp_path / 'launch.log'
    with open(log_path, 'w') as log_file:
        proc = subprocess.Popen(
            [
                'ros2',
                'launch',
                'bev_energy_model',
                'pipeline.launch.py',
                'cycle:=udds',  # real time: still running when interrupted
                f'record:={bag}',
                'exit_at_end:=false',
            ],
            stdout=log_file,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # its own process group, as in a terminal
        )
        try:
            assert _wait_until(running, 90.0), log_path.read_text()
            for s in signals:
                os.killpg(proc.pid, s)
                if len(signals) > 2:
                    time.sleep(0.0002)  # a burst: each one lands somewhere else
            rc = proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
            probe.destroy_node()
            ex.shutdown()
    log = log_path.read_text()
    assert rc == 0, log
    assert 'Traceback' not in log and 'KeyboardInterrupt' not in log, log
    assert 'Failed to publish log message to rosout' not in log, log
    assert log.count('process has finished cleanly') == 5, log
    for n in NODES:
        assert f'[{n}]: shut down: SIGINT' in log, (n, log)
    assert (bag / 'metadata.yaml').is_file(), log
    with BagReader(bag) as r:
        assert r.has_summary
        counts = {t: i.count for t, i in r.topics.items()}
    n = counts['/drive_sample']
    assert n > 0 and f'closed: {sum(counts.values())} messages' in log, (counts, log)
    # every stage and the recorder take what the stages before them send while they finish
    # (stop_after_upstream_s): the last drive samples have their states, pack samples and
    # estimates, and the range estimates the EKF releases at its end are recorded (before: a
    # Ctrl-C 8 s in recorded 0 range estimates of 9 - the recorder had gone before the EKF
    # released them - and the stages trailed the player by a sample or two)
    for t in PER_SAMPLE:
        assert counts[t] == n, counts
    assert counts['/range_estimate'] == 1 + n // 10, counts
