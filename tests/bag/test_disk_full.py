"""A full disk while recording (issue 18, item 3): stop at the first failed write, keep the bag
readable up to there (summary, metadata.yaml), say so once, exit non-zero with the summary.

Two ways to make writes fail, both measured: a fake file whose writes stop with ENOSPC after a
byte budget (in process, portable, exact control of where the disk fills up: at a record
boundary, in a chunk, and "stays full"), and a real tmpfs of a few KiB in a private mount
namespace (``unshare -rm``: the kernel's own ENOSPC, partial writes included; skipped where user
namespaces are not allowed).
"""

import errno
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import serialize_message

from bev_energy_model.bag import BagReader, repair_bag
from bev_energy_model.bag import writer as writer_mod
from bev_energy_model.bag.writer import BagWriteError, BagWriter
from bev_energy_model.nodes.common import data_qos
from bev_msgs.msg import DriveSample

REPO = Path(__file__).resolve().parents[2]


def _sample(i):
    m = DriveSample(sequence=i, speed_mps=0.01 * i)
    m.header.stamp.sec = 1_600_000_000 + i // 10
    m.header.stamp.nanosec = (i % 10) * 100_000_000
    return m


class Disk:
    """A disk of ``capacity`` bytes for the bag file: a write past it writes what fits and then
    fails with ENOSPC, as the kernel does.  ``taken``: the space the writer frees right after
    the disk filled up (cutting off its failed chunk) is taken by someone else at once."""

    def __init__(self, monkeypatch, capacity, taken=False):
        self.capacity = capacity
        self.taken = taken
        self.full = False
        self.fds = set()
        disk = self
        real_init = writer_mod._Unbuffered.__init__
        real_pwrite, real_ftruncate = os.pwrite, os.ftruncate

        def init(f, path):
            real_init(f, path)
            disk.fds.add(f._fd)

        def write(f, data):
            view = memoryview(data)
            while view:
                room = disk.capacity - max(os.fstat(f._fd).st_size, f._pos)
                if room <= 0:
                    disk.full = True
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                n = os.write(f._fd, view[:room])
                view = view[n:]
                f._pos += n
            return len(data)

        def pwrite(fd, data, offset):
            if fd not in disk.fds:
                return real_pwrite(fd, data, offset)
            room = disk.capacity - max(os.fstat(fd).st_size, offset)
            if room <= 0:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return real_pwrite(fd, memoryview(data)[:room], offset)

        def ftruncate(fd, length):
            real_ftruncate(fd, length)
            if fd in disk.fds and disk.full and disk.taken:
                disk.capacity = length  # the freed tail is gone
                disk.taken = False

        monkeypatch.setattr(writer_mod._Unbuffered, '__init__', init)
        monkeypatch.setattr(writer_mod._Unbuffered, 'write', write)
        monkeypatch.setattr(os, 'pwrite', pwrite)
        monkeypatch.setattr(os, 'ftruncate', ftruncate)


def _fill(path, monkeypatch, n=5000, chunk_size=2048, **disk_kw):
    disk = Disk(monkeypatch, **disk_kw)
    w = BagWriter(path, chunk_size=chunk_size, compression='none')
    w.add_topic('/drive_sample', 'bev_msgs/msg/DriveSample')
    sent = 0
    with pytest.raises(BagWriteError) as first:
        for i in range(n):
            w.write('/drive_sample', serialize_message(_sample(i)), 10**9 * (1000 + i))
            sent += 1
    assert first.value.errno == errno.ENOSPC
    assert 'writing stopped' in str(first.value)
    kept_at_failure = w.message_count
    with pytest.raises(BagWriteError):  # stopped: no half-written bag grows behind the error
        w.write('/drive_sample', serialize_message(_sample(n)), 10**9 * 9999)
    return disk, w, sent + 1, kept_at_failure


def _read(path):
    with BagReader(path) as r:
        assert r.has_summary
        return r.message_count, [m.msg.sequence for m in r.messages(deserialize=True)]


def test_writer_stops_at_the_first_failed_write_and_finishes_in_place(tmp_path, monkeypatch):
    out = tmp_path / 'bag'
    # 16 KiB chunks: the tail of the failed chunk, cut off, leaves room for the summary
    disk, w, attempted, kept = _fill(out, monkeypatch, chunk_size=16384, capacity=100_000)
    w.close()
    monkeypatch.undo()
    assert w.finished_after_failure
    assert 0 < kept < attempted and w.lost_on_failure == attempted - kept
    count, seqs = _read(out)
    assert count == kept and seqs == list(range(kept))  # everything up to the failure, in order
    meta = writer_mod.yaml.safe_load((out / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    assert info['message_count'] == kept
    assert info['topics_with_message_count'][0]['message_count'] == kept
    assert info['duration']['nanoseconds'] == 10**9 * (kept - 1)
    # an independent reader agrees
    from rosbags.rosbag2 import Reader

    with Reader(out) as r:
        assert r.message_count == kept and sum(1 for _ in r.messages()) == kept


def test_a_disk_that_stays_full_costs_the_last_chunks_not_the_bag(tmp_path, monkeypatch):
    """The tail the writer frees by cutting off its failed chunk is taken by someone else: no
    room for the summary.  The writer gives up its last chunk(s) to make room; the bag reads."""
    out = tmp_path / 'bag'
    disk, w, attempted, kept = _fill(out, monkeypatch, capacity=30_000, taken=True)
    w.close()
    monkeypatch.undo()
    assert w.finished_after_failure
    count, seqs = _read(out)
    assert 0 < count < kept and seqs == list(range(count))
    assert w.message_count == count and w.lost_on_failure == attempted - count
    assert (out / 'metadata.yaml').is_file()


def test_no_room_at_all_leaves_the_file_cut_at_a_record_boundary(tmp_path, monkeypatch):
    out = tmp_path / 'bag'
    disk, w, attempted, kept = _fill(out, monkeypatch, capacity=20_000)
    disk.capacity = 0  # whatever is freed is taken at once: not a byte for the summary
    w.close()
    monkeypatch.undo()
    assert w.finished_after_failure is False
    assert not (out / 'metadata.yaml').exists()
    got, fixed = repair_bag(out)  # front to back: every chunk left is complete
    # one attempt gave up the fewest last chunks that would have made room (a few KiB), no more
    assert 0 < got < kept and got == w.message_count
    assert w.lost_on_failure == attempted - got
    count, seqs = _read(fixed)
    assert seqs == list(range(got))


def test_no_room_for_the_last_chunk_and_summary_at_close(tmp_path, monkeypatch, ros_context):
    """Every write fitted, then the disk is full when the bag is closed: the recorder
    finishes what it can, reports it and ends with exit code 1."""
    from rclpy.parameter import Parameter

    from bev_energy_model.nodes.recorder_node import RecorderNode

    disk = Disk(monkeypatch, capacity=10**9)
    out = tmp_path / 'bag'
    rec = RecorderNode(
        'recorder',
        context=ros_context,
        parameter_overrides=[
            Parameter('output', value=str(out)),
            Parameter('topics', value='drive_sample:bev_msgs/msg/DriveSample'),
            Parameter('chunk_size_kib', value=2),
            Parameter('compression', value='none'),
        ],
    )
    for i in range(300):
        rec.writer.write('/drive_sample', serialize_message(_sample(i)), 10**9 * (1000 + i))
    disk.capacity = os.fstat(next(iter(disk.fds))).st_size  # full from now on
    disk.full = True
    rec.close()
    monkeypatch.undo()
    st = rec.stats()
    assert st['write_error'] and 'No space left on device' in st['write_error']
    assert rec.exit_code == 1
    count, seqs = _read(out)
    assert 0 < count < 300 and seqs == list(range(count))
    assert st['not_written'] == 300 - count  # (written through rec.writer: no topic counts)
    rec.destroy_node()


# --- the recorder process on a real, tiny file system ---------------------------------------

INNER = r"""
set -e
mount -t tmpfs -o size={size} tmpfs "$DISK"
rc=0
"$@" || rc=$?
cp -r "$DISK/bag" "$OUT/" 2>/dev/null || true
df -B1 "$DISK" | tail -1 > "$OUT/df.txt"
exit $rc
"""


def _userns_tmpfs_works(tmp_path) -> bool:
    if not shutil.which('unshare'):
        return False
    d = tmp_path / 'probe'
    d.mkdir()
    r = subprocess.run(
        ['unshare', '-rm', 'sh', '-c', f'mount -t tmpfs -o size=64k tmpfs {d} && touch {d}/x'],
        capture_output=True,
        timeout=20,
    )
    return r.returncode == 0


def test_recorder_on_a_full_disk_stops_cleanly_and_exits_1(tmp_path):
    if not _userns_tmpfs_works(tmp_path):
        pytest.skip('cannot mount a tmpfs in a user namespace here (unshare -rm not permitted)')
    disk, out = tmp_path / 'disk', tmp_path / 'out'
    disk.mkdir()
    out.mkdir()
    env = dict(os.environ)
    env['PYTHONPATH'] = str(REPO / 'bev_energy_model') + os.pathsep + env.get('PYTHONPATH', '')
    env.update(PYTHONUNBUFFERED='1', DISK=str(disk), OUT=str(out))
    env['ROS_LOG_DIR'] = str(tmp_path / 'log')  # the log files stay off the tiny disk
    proc = subprocess.Popen(
        [
            'unshare',
            '-rm',
            'sh',
            '-c',
            INNER.format(size='96k'),
            'sh',
            sys.executable,
            '-m',
            'bev_energy_model.nodes.recorder_node',
            '--ros-args',
            '-p',
            f'output:={disk / "bag"}',
            '-p',
            'topics:=drive_sample',
            '-p',
            'chunk_size_kib:=4',
            '-p',
            'compression:=none',
            '-p',
            'flush_interval_s:=0.0',
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,  # a kill reaches the recorder too, not only the shell
    )
    n = 4000  # about 400 KiB of messages for a 96 KiB disk
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        node = Node('talker', context=ctx)
        pub = node.create_publisher(DriveSample, 'drive_sample', data_qos(n))
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        end = time.monotonic() + 30.0
        while pub.get_subscription_count() < 1:
            assert proc.poll() is None and time.monotonic() < end, proc.stdout.read()
            ex.spin_once(timeout_sec=0.01)
        for i in range(n):
            pub.publish(_sample(i))
        try:
            log, _ = proc.communicate(timeout=60)  # it ends by itself
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            log, _ = proc.communicate()
            pytest.fail(f'the recorder did not stop on the full disk:\n{log}')
        node.destroy_node()
        ex.shutdown()
    finally:
        rclpy.shutdown(context=ctx)
    assert proc.returncode == 1, log
    assert log.count('recording stopped at the first failed write') == 1, log
    assert 'No space left on device' in log, log
    assert 'INCOMPLETE' in log and 'Traceback' not in log, log
    bag = out / 'bag'
    assert (bag / 'metadata.yaml').is_file(), log
    count, seqs = _read(bag)
    assert 0 < count < n and seqs == list(range(count)), log
    assert f'closed: {count} messages' in log, log
    assert '[recorder]: shut down: writing the bag failed' in log, log
