"""The recorder process under any sequence of SIGINT / SIGTERM (issue 12, items 2, 3 and 7).

A requested shutdown, however many signals, finishes the bag (footer, summary, metadata.yaml)
and exits 0, without a KeyboardInterrupt traceback, with a log that says what happened, and
without 'Failed to publish log message to rosout' (the context stays valid until the node has
finished).  The deterministic cases use a recorder whose close() waits for the test, so that
the second signal lands exactly while the bag is being finished.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import textwrap
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from bev_energy_model.bag import BagReader
from bev_energy_model.nodes.common import data_qos
from bev_msgs.msg import DriveSample

REPO = Path(__file__).resolve().parents[2]
ROSOUT_FAILURE = 'Failed to publish log message to rosout'


def _env():
    env = dict(os.environ)
    env['PYTHONPATH'] = str(REPO / 'bev_energy_model') + os.pathsep + env.get('PYTHONPATH', '')
    env['PYTHONUNBUFFERED'] = '1'
    return env


def _recorder(out, *argv, script=None):
    cmd = (
        [sys.executable, str(script)]
        if script
        else [
            sys.executable,
            '-m',
            'bev_energy_model.nodes.recorder_node',
        ]
    )
    return subprocess.Popen(
        cmd
        + [
            '--ros-args',
            '-p',
            f'output:={out}',
            '-p',
            'topics:=drive_sample',
            '-p',
            'discovery_period_s:=0.05',
            '-p',
            'chunk_size_kib:=4',
            *argv,
        ],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _publish(proc, n, timeout=30.0):
    """Publish n DriveSamples once the recorder listens; return when all are acknowledged."""
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        node = Node('talker', context=ctx)
        # keep-last n: nothing published is ever replaced before the recorder has it
        pub = node.create_publisher(DriveSample, 'drive_sample', data_qos(n))
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        end = time.monotonic() + timeout
        while pub.get_subscription_count() < 1:
            assert proc.poll() is None and time.monotonic() < end, 'the recorder never listened'
            ex.spin_once(timeout_sec=0.01)
        for i in range(n):
            m = DriveSample(sequence=i, speed_mps=0.01 * i)
            m.header.stamp.sec = 1_600_000_000 + i // 10
            m.header.stamp.nanosec = (i % 10) * 100_000_000
            pub.publish(m)
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=20))
        node.destroy_node()
        ex.shutdown()
    finally:
        rclpy.shutdown(context=ctx)


def _wait_line(proc, text, lines, timeout=20.0):
    """Read the process output until a line contains ``text`` (kept in ``lines``)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if text in line:
            return True
    return False


def _finish(proc, lines, timeout=20.0):
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return ''.join(lines) + out


def _assert_complete(out, log, n):
    assert (out / 'metadata.yaml').is_file(), log
    with BagReader(out) as r:
        assert r.has_summary, log
        assert r.topics['/drive_sample'].count == n, log
        seqs = [m.msg.sequence for m in r.messages(deserialize=True)]
    assert seqs == list(range(n))
    assert 'Traceback' not in log and 'KeyboardInterrupt' not in log, log
    assert ROSOUT_FAILURE not in log, log
    assert f'closed: {n} messages' in log, log


@pytest.mark.parametrize(
    'signals',
    [
        (signal.SIGINT, signal.SIGINT),
        (signal.SIGTERM, signal.SIGINT),
        (signal.SIGTERM, signal.SIGTERM),
    ],
    ids=['INT-INT', 'TERM-INT', 'TERM-TERM'],
)
def test_two_signals_in_quick_succession_finish_the_bag(tmp_path, signals):
    out = tmp_path / 'bag'
    proc = _recorder(out)
    try:
        _publish(proc, 1200)
        for s in signals:
            proc.send_signal(s)
        log = _finish(proc, [])
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, log
    _assert_complete(out, log, 1200)
    first = signal.Signals(signals[0]).name
    if signals[0] != signals[1]:
        # two different signals sent back to back may both be pending when the process next
        # runs: Linux then delivers the lower-numbered one first (SIGINT before SIGTERM), so
        # either may be the one that starts the shutdown
        names = {signal.Signals(s).name for s in signals}
        (started,) = [n for n in names if f'{n} received: shutting down' in log] or [None]
        assert started is not None, log
        (other,) = names - {started}
        if f'{other} received again (signal 2)' in log:
            assert f'shut down: {started} (2 signals' in log, log
        else:
            # the second came when the shutdown was over: on this loaded 2-core machine the
            # test process was once not scheduled between the two sends while the recorder
            # finished the bag in 9 ms (a clean-clone CI run); the deterministic cases below
            # put a signal inside the shutdown
            assert log.rstrip().endswith(f'shut down: {started}'), log
    else:
        # (two of the same signal sent back to back may reach the process as one: the kernel
        # keeps one pending signal of each kind)
        assert f'{first} received: shutting down' in log, log


def test_a_burst_of_signals_until_the_process_is_gone(tmp_path):
    """Signals keep coming (a stuck Ctrl-C, launch escalating): the shutdown still finishes
    the bag and the process exits 0, also when one lands while the interpreter is finalizing
    (its default handler would kill the process with -2 there)."""
    out = tmp_path / 'bag'
    proc = _recorder(out)
    try:
        _publish(proc, 300)
        sent = 0
        while proc.poll() is None and sent < 20000:
            proc.send_signal(signal.SIGINT if sent % 2 else signal.SIGTERM)
            sent += 1
            time.sleep(0.0005)
        log = _finish(proc, [])
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, log
    _assert_complete(out, log, 300)


SLOW_CLOSE = textwrap.dedent(
    """
    import os, sys, time
    from bev_energy_model.nodes.process import (run_node)
    from bev_energy_model.nodes.recorder_node import RecorderNode

    FLAG = sys.argv[1]

    class SlowClose(RecorderNode):
        def close(self):
            print(f'closing: context ok={self.context.ok()}', flush=True)
            end = time.monotonic() + 20.0
            while not os.path.exists(FLAG) and time.monotonic() < end:
                time.sleep(0.01)
            super().close()

    raise SystemExit(run_node(lambda a: SlowClose(), sys.argv[:1] + sys.argv[2:]))
    """
)


@pytest.mark.parametrize('first', [signal.SIGINT, signal.SIGTERM], ids=['INT', 'TERM'])
def test_a_signal_while_the_bag_is_being_finished_is_ignored(tmp_path, first):
    """The second signal arrives inside close(): before, it raised KeyboardInterrupt there (no
    footer, no metadata.yaml, exit -2) and rclpy had already shut the context down from its
    signal thread (the SIGTERM race: the executor's wait set on a dead context; the rosout
    failure).  Now the context is valid until the node has finished, and the signal is noted."""
    script = tmp_path / 'slow_close.py'
    script.write_text(SLOW_CLOSE)
    flag = tmp_path / 'go'
    out = tmp_path / 'bag'
    proc = subprocess.Popen(
        [
            sys.executable,
            str(script),
            str(flag),
            '--ros-args',
            '-p',
            f'output:={out}',
            '-p',
            'topics:=drive_sample',
            '-p',
            'chunk_size_kib:=4',
        ],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines = []
    try:
        _publish(proc, 800)
        proc.send_signal(first)
        assert _wait_line(proc, 'closing:', lines), ''.join(lines)
        proc.send_signal(signal.SIGINT)
        assert _wait_line(proc, 'received again', lines), ''.join(lines)
        flag.touch()
        log = _finish(proc, lines)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert 'closing: context ok=True' in log, log
    assert proc.returncode == 0, log
    _assert_complete(out, log, 800)


def test_close_after_an_outside_context_shutdown_logs_cleanly(ros_context, tmp_path, capfd):
    """In process: rclpy.shutdown() of the context closes the bag (on_shutdown); its summary
    line must not go to the dead context's rosout publisher."""
    from rclpy.parameter import Parameter

    from bev_energy_model.nodes.recorder_node import RecorderNode

    out = tmp_path / 'bag'
    rec = RecorderNode(
        'recorder',
        context=ros_context,
        parameter_overrides=[
            Parameter('output', value=str(out)),
            Parameter('topics', value='drive_sample:bev_msgs/msg/DriveSample'),
        ],
    )
    rclpy.shutdown(context=ros_context)
    assert rec.stats()['closed'] and (out / 'metadata.yaml').is_file()
    rec.destroy_node()
    err = capfd.readouterr()
    assert ROSOUT_FAILURE not in err.out + err.err
    assert 'closed: 0 messages' in err.out + err.err
