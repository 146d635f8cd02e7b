"""The suite under the real ROS 2 command-line tools (issue 12): ``ros2 pkg executables``,
``ros2 run`` seen by ``ros2 node list`` / ``ros2 param get`` / ``ros2 topic echo --once``, and
Ctrl-C of ``ros2 run`` (one SIGINT, two in quick succession) with the recorder finishing its bag.

The tools come from ``make setup`` (built from ../shared/vendor/ros2-jazzy-tools or
ROS2_TOOLS_SRC) or a stock Jazzy install; without them these tests skip.  Every ``ros2`` call
uses ``--no-daemon`` where it has the option, so that no daemon outlives the tests.
"""

import os
import shutil
import signal
import subprocess
import time

import pytest
from rosutil import spin_until
import yaml

PACKAGE = 'bev_energy_model'
EXECUTABLES = (
    'arrival_node',
    'bag_player_node',
    'bev',
    'cycle_player_node',
    'ekf_node',
    'model_node',
    'pack_sim_node',
    'pipeline',
    'recorder_node',
)

pytestmark = pytest.mark.skipif(
    shutil.which('ros2') is None,
    reason='the ros2 command line tools are not installed (make setup builds them from '
    '../shared/vendor/ros2-jazzy-tools or ROS2_TOOLS_SRC; a stock Jazzy install has them)',
)


def ros2(*args, timeout=60):
    return subprocess.run(['ros2', *args], capture_output=True, text=True, timeout=timeout)


def ros2_until(ok, *args, total_s=60.0):
    """Repeat a ``ros2 ... --no-daemon`` call until ``ok(result)``: without a daemon every
    call discovers the graph anew, which takes a while on a loaded machine."""
    end = time.monotonic() + total_s
    while True:
        r = ros2(*args)
        if ok(r) or time.monotonic() > end:
            return r


def test_ros2_pkg_executables_lists_every_executable():
    r = ros2('pkg', 'executables', PACKAGE)
    assert r.returncode == 0, r.stderr
    assert sorted(r.stdout.split()) == sorted([PACKAGE] * len(EXECUTABLES) + list(EXECUTABLES)), (
        r.stdout
    )


def _start(argv, **kw):
    # a session of its own: a Ctrl-C in a terminal reaches the whole foreground process group
    return subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
        **kw,
    )


def _stop(proc, signals=(signal.SIGINT,), timeout=30):
    for s in signals:
        os.killpg(proc.pid, s)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        pytest.fail(f'still running {timeout} s after {signals}:\n{out}')
    return out


def test_ros2_run_model_node_seen_by_node_list_param_get_and_topic_echo(ros_context):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from bev_energy_model.nodes.common import data_qos, s_to_stamp
    from bev_msgs.msg import DriveSample

    name = f'cli_model_{os.getpid()}'
    proc = _start(
        [
            'ros2',
            'run',
            PACKAGE,
            'model_node',
            '--ros-args',
            '-r',
            f'__node:={name}',
            '-p',
            'vehicle:=bmw_i3_2014',
            '-p',
            'soc0:=0.8',
        ]
    )
    probe = rclpy.create_node('cli_probe', context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(probe)
    pub = probe.create_publisher(DriveSample, 'drive_sample', data_qos())
    echo = None
    try:
        assert spin_until(ex, lambda: pub.get_subscription_count() >= 1, 30.0), 'no model node'
        r = ros2_until(
            lambda r: f'/{name}' in r.stdout.split(), 'node', 'list', '--no-daemon', '-a'
        )
        assert f'/{name}' in r.stdout.split(), r.stdout + r.stderr
        r = ros2_until(
            lambda r: r.returncode == 0, 'param', 'get', '--no-daemon', f'/{name}', 'soc0'
        )
        assert r.returncode == 0 and 'Double value is: 0.8' in r.stdout, r.stdout + r.stderr
        r = ros2_until(
            lambda r: r.returncode == 0, 'param', 'get', '--no-daemon', f'/{name}', 'vehicle'
        )
        assert 'String value is: bmw_i3_2014' in r.stdout, r.stdout + r.stderr
        echo = _start(
            [
                'ros2',
                'topic',
                'echo',
                '--no-daemon',
                '--once',
                '/powertrain_state',
                'bev_msgs/msg/PowertrainState',
            ],
        )
        # publish until the echo has its message (it subscribes some time after it started)
        k = 0
        end = time.monotonic() + 30.0
        while echo.poll() is None and time.monotonic() < end:
            msg = DriveSample(sequence=k, speed_mps=min(0.5 * k, 10.0))
            msg.header.stamp = s_to_stamp(100.0 + 0.1 * k)
            pub.publish(msg)
            k += 1
            spin_until(ex, lambda: False, 0.1)
        out, _ = echo.communicate(timeout=10)
        assert echo.returncode == 0, out
        msg = next(d for d in yaml.safe_load_all(out) if d)
        # the model's output for one of our samples, stamped with the sample's time
        k_echo = msg['sequence']
        assert 0 <= k_echo < k, out
        assert msg['header']['stamp']['sec'] == int(100.0 + 0.1 * k_echo + 1e-9), out
        assert msg['speed_mps'] == pytest.approx(min(0.5 * k_echo, 10.0)), out
        assert msg['battery_power_w'] > 0 and 0.0 < msg['soc'] <= 0.8, out
    finally:
        if echo is not None and echo.poll() is None:
            os.killpg(echo.pid, signal.SIGKILL)
            echo.communicate()
        log = _stop(proc)
        probe.destroy_node()
        ex.shutdown()
    assert proc.returncode == 0, log
    assert 'Traceback' not in log and 'shut down: SIGINT' in log, log


@pytest.mark.parametrize(
    'signals', [(signal.SIGINT,), (signal.SIGINT, signal.SIGINT)], ids=['ctrl-c', 'ctrl-c-twice']
)
def test_ctrl_c_of_ros2_run_finishes_the_bag(ros_context, tmp_path, signals):
    """Ctrl-C in a terminal sends SIGINT to ros2 run and the node (one process group); twice
    in quick succession used to leave the bag without footer and metadata.yaml."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from bev_energy_model.bag import BagReader
    from bev_energy_model.nodes.common import data_qos, s_to_stamp
    from bev_msgs.msg import DriveSample

    out = tmp_path / 'bag'
    proc = _start(
        [
            'ros2',
            'run',
            PACKAGE,
            'recorder_node',
            '--ros-args',
            '-p',
            f'output:={out}',
            '-p',
            'topics:=drive_sample:bev_msgs/msg/DriveSample',
        ]
    )
    probe = rclpy.create_node('cli_talker', context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(probe)
    n = 500
    pub = probe.create_publisher(DriveSample, 'drive_sample', data_qos(n))
    try:
        assert spin_until(ex, lambda: pub.get_subscription_count() >= 1, 30.0), 'no recorder'
        for k in range(n):
            msg = DriveSample(sequence=k)
            msg.header.stamp = s_to_stamp(100.0 + 0.1 * k)
            pub.publish(msg)
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=20))
    finally:
        log = _stop(proc, signals)
        probe.destroy_node()
        ex.shutdown()
    assert proc.returncode == 0, log
    assert 'Traceback' not in log and 'KeyboardInterrupt' not in log, log
    assert 'Failed to publish log message to rosout' not in log, log
    assert f'closed: {n} messages' in log and 'shut down: SIGINT' in log, log
    assert (out / 'metadata.yaml').is_file(), log
    with BagReader(out) as r:
        assert r.has_summary and r.topics['/drive_sample'].count == n
