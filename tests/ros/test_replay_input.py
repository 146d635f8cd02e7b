"""bev replay checks its input before it starts (issue 18 item 6) and says when it played only a
part of it (item 11).

Item 6: the topics the model and the EKF consume must have their type, our definition and
decodable messages; anything else is one error line, exit 2, before any node exists (no rcutils
dump, no traceback, no stall).  Item 11: a replay that stops at a corrupt chunk (or plays fewer
messages than the bag's index or metadata.yaml say it holds) exits 1 and says what it played."""

import json
from pathlib import Path
import struct
import subprocess
import time

import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import BatteryState
from std_msgs.msg import Float64, String
import yaml

from bev_energy_model.bag import BagWriter, schema
from bev_energy_model.errors import StartupError
from bev_energy_model.pipeline.builders import ReplaySource
from bev_msgs.msg import DriveSample, PowertrainState

T0 = 1_700_000_000 * 10**9


def _drive(i, ns):
    d = DriveSample(sequence=i, speed_mps=5.0 + (i % 50) * 0.2)
    d.header.stamp.sec, d.header.stamp.nanosec = divmod(ns, 10**9)
    return d


def _battery(ns, i):
    b = BatteryState(voltage=370.0 - i * 1e-3, current=-20.0)
    b.header.stamp.sec, b.header.stamp.nanosec = divmod(ns, 10**9)
    return b


def _bag(path, n=300, drive=None, measurement=True, extra=None, chunk=1 << 20):
    """A drive of n samples at 10 Hz with the measured pack; ``drive(w, i, ns)`` replaces the
    drive samples, ``extra(w)`` adds topics."""
    with BagWriter(path, chunk_size=chunk) as w:
        if drive is None:
            w.add_topic('/drive_sample', 'bev_msgs/msg/DriveSample')
        if measurement:
            w.add_topic('/pack/battery_state', 'sensor_msgs/msg/BatteryState')
        if extra:
            extra(w)
        for i in range(n):
            ns = T0 + i * 100_000_000
            if drive is None:
                w.write('/drive_sample', serialize_message(_drive(i, ns)), ns)
            else:
                drive(w, i, ns)
            if measurement:
                w.write('/pack/battery_state', serialize_message(_battery(ns, i)), ns + 1)
    return Path(path)


def _open_error(bag):
    with pytest.raises(StartupError) as ei:
        ReplaySource.open(bag).close()
    assert '\n' not in str(ei.value)
    return str(ei.value)


# -- item 6 ------------------------------------------------------------------------------------
def test_string_under_drive_sample_is_one_line_no_rcutils_dump(tmp_path):
    def drive(w, i, ns):
        if i == 0:
            w.add_topic('/drive_sample', 'std_msgs/msg/String')
        w.write('/drive_sample', serialize_message(String(data=f'x{i}')), ns)

    bag = _bag(tmp_path / 'str', drive=drive)
    t0 = time.monotonic()
    proc = subprocess.run(
        ['bev', 'replay', str(bag), '--out', str(tmp_path / 'o')],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert time.monotonic() - t0 < 20
    err = proc.stderr.strip()
    assert err.count('\n') == 0 and 'rcutils' not in err and 'Traceback' not in err, err
    assert 'std_msgs/msg/String' in err and 'bev_msgs/msg/DriveSample' in err
    assert not (tmp_path / 'o').exists()


@pytest.mark.parametrize(
    'payload, words',
    [
        (lambda i, ns: serialize_message(String(data='hello' * i)), 'does not decode'),
        (lambda i, ns: serialize_message(_battery(ns, i)), None),
        (lambda i, ns: serialize_message(PowertrainState(sequence=i)), None),
        (lambda i, ns: serialize_message(_drive(i, ns)) + b'\x00' * 8, 'do not re-encode'),
        (lambda i, ns: serialize_message(_drive(i, ns))[:40], 'does not decode'),
    ],
)
def test_drive_sample_declared_with_other_bytes(tmp_path, payload, words):
    def drive(w, i, ns):
        if i == 0:
            w.add_topic('/drive_sample', 'bev_msgs/msg/DriveSample')
        w.write('/drive_sample', payload(i, ns), ns)

    err = _open_error(_bag(tmp_path / 'b', drive=drive))
    assert '/drive_sample' in err and 'other bytes under that type' in err, err
    assert words is None or words in err, err


def test_bad_bytes_in_the_middle_only(tmp_path):
    """The sample is taken at the start, the middle and the end, not only the first messages."""

    def drive(w, i, ns):
        if i == 0:
            w.add_topic('/drive_sample', 'bev_msgs/msg/DriveSample')
        good = i < 100 or i > 250
        data = serialize_message(_drive(i, ns)) if good else serialize_message(String(data='x'))
        w.write('/drive_sample', data, ns)

    assert 'does not decode' in _open_error(_bag(tmp_path / 'b', drive=drive, chunk=4096))


def _with_definition(text, type_hash):
    def drive(w, i, ns):
        if i == 0:
            w.add_topic(
                '/drive_sample', 'bev_msgs/msg/DriveSample', msgdef=text, type_hash=type_hash
            )
        w.write('/drive_sample', serialize_message(_drive(i, ns)), ns)

    return drive


def test_other_definition_is_refused(tmp_path):
    ours = schema.full_text('bev_msgs/msg/DriveSample')
    swapped = ours.replace('float64 speed_mps', 'float64 tmp_x').replace(
        'float64 grade_rad', 'float64 speed_mps'
    )
    swapped = swapped.replace('float64 tmp_x', 'float64 grade_rad')
    assert swapped != ours
    err = _open_error(_bag(tmp_path / 'a', drive=_with_definition(swapped, '')))
    assert 'definition in the bag differs' in err
    err = _open_error(_bag(tmp_path / 'b', drive=_with_definition(ours, 'RIHS01_' + '0' * 64)))
    assert 'type hash' in err


def test_same_definition_spelled_otherwise_is_accepted(tmp_path):
    """No false alarm: comments, blank lines, spacing and 'Header' vs 'std_msgs/Header' do not
    count (a bag from another writer, without a type hash)."""
    ours = schema.full_text('bev_msgs/msg/DriveSample')
    lines = []
    for ln in ours.splitlines():
        ln = ln.split('#', 1)[0].rstrip()
        if ln:
            lines.append(ln.replace('std_msgs/Header header', 'Header   header'))
    text = '\n'.join(lines) + '\n'
    src = ReplaySource.open(_bag(tmp_path / 'a', drive=_with_definition(text, '')))
    src.close()


def test_measurement_of_another_type(tmp_path):
    def extra(w):
        w.add_topic('/battery/state', 'std_msgs/msg/Float64')
        w.write('/battery/state', serialize_message(Float64(data=1.0)), T0)

    err = _open_error(_bag(tmp_path / 'b', measurement=False, extra=extra))
    assert '/battery/state' in err and 'the EKF needs sensor_msgs/msg/BatteryState' in err


def test_other_topics_with_foreign_definitions_are_not_played(tmp_path):
    def extra(w):
        w.add_topic(
            '/vehicle/hvac_power', 'std_msgs/msg/Float64', msgdef='float32 data\n', type_hash=''
        )
        w.write('/vehicle/hvac_power', b'\x00\x01\x00\x00\x00\x00\x80\x3f', T0)
        w.add_topic('/diagnostics', 'std_msgs/msg/Float64')
        w.write('/diagnostics', serialize_message(Float64(data=2.0)), T0)
        w.add_topic('/ok', 'std_msgs/msg/Float64')
        w.write('/ok', serialize_message(Float64(data=3.0)), T0)

    src = ReplaySource.open(_bag(tmp_path / 'b', extra=extra))
    try:
        assert set(src.unplayable) == {'/vehicle/hvac_power', '/diagnostics'}
        assert 'differs' in src.unplayable['/vehicle/hvac_power']
        assert 'DiagnosticArray' in src.unplayable['/diagnostics']
    finally:
        src.close()


# -- item 11 -----------------------------------------------------------------------------------
def _chunk_offsets(mcap):
    from mcap.reader import make_reader

    with open(mcap, 'rb') as f:
        s = make_reader(f).get_summary()
    return sorted((c.chunk_start_offset, c.chunk_length) for c in s.chunk_indexes)


def _replay(bag, out):
    proc = subprocess.run(
        ['bev', 'replay', str(bag), '--out', str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    return proc


def test_replay_stopped_at_a_corrupt_chunk_exits_1_and_says_so(tmp_path):
    bag = _bag(tmp_path / 'c', n=600, chunk=8 * 1024)
    mcap = bag / 'c_0.mcap'
    chunks = _chunk_offsets(mcap)
    off, length = chunks[len(chunks) // 3]  # not where the up-front sample reads (0, 50, 90 %)
    data = bytearray(mcap.read_bytes())
    data[off + length // 2] ^= 0xFF
    mcap.write_bytes(bytes(data))
    proc = _replay(bag, tmp_path / 'o')
    assert proc.returncode == 1, proc.stderr
    assert 'the input bag was only partly played' in proc.stderr
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith('input'))
    assert 'of 1200 messages' in line and 'stopped' in line
    s = json.loads((tmp_path / 'o' / 'summary.json').read_text())
    inp = s['input']
    assert not inp['complete'] and 'corrupt' in inp['reason']
    assert 0 < inp['messages_played'] < inp['messages_expected'] == 1200
    assert 0 < inp['played_s'] < inp['bag_s']


def test_corrupt_chunk_where_the_sample_reads_is_refused_up_front(tmp_path):
    bag = _bag(tmp_path / 'c', n=600, chunk=8 * 1024)
    mcap = bag / 'c_0.mcap'
    off, length = _chunk_offsets(mcap)[0]
    data = bytearray(mcap.read_bytes())
    data[off + length // 2] ^= 0xFF
    mcap.write_bytes(bytes(data))
    err = _open_error(bag)
    assert 'corrupt' in err and 'bev bag repair' in err


def test_fewer_messages_than_metadata_says_is_partial(tmp_path):
    bag = _bag(tmp_path / 'm', n=200)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
    for t in meta['rosbag2_bagfile_information']['topics_with_message_count']:
        t['message_count'] += 50  # e.g. the .mcap was replaced by a repaired copy
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    proc = _replay(bag, tmp_path / 'o')
    assert proc.returncode == 1, proc.stderr
    s = json.loads((tmp_path / 'o' / 'summary.json').read_text())
    assert s['input']['messages_expected'] == 500 and s['input']['messages_played'] == 400
    assert '400 of the 500 messages' in s['input']['reason']


def test_complete_replay_says_complete(tmp_path):
    bag = _bag(tmp_path / 'g', n=200)
    proc = _replay(bag, tmp_path / 'o')
    assert proc.returncode == 0, proc.stderr
    s = json.loads((tmp_path / 'o' / 'summary.json').read_text())
    assert s['input']['complete'] and s['input']['messages_played'] == 400
    assert 'input            400 of 400 messages' in proc.stdout


def test_player_counts_a_read_error(tmp_path, ros_context):
    """The node itself (not only the command): playback() after a corrupt chunk."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from bev_energy_model.nodes.bag_player_node import BagPlayerNode

    bag = _bag(tmp_path / 'p', n=400, chunk=4 * 1024, measurement=False)
    mcap = bag / 'p_0.mcap'
    off, length = _chunk_offsets(mcap)[3]
    data = bytearray(mcap.read_bytes())
    struct.pack_into('<I', data, off + length - 8, 0xDEADBEEF)
    mcap.write_bytes(bytes(data))
    node = BagPlayerNode(
        'bag_player',
        context=ros_context,
        parameter_overrides=[Parameter('bag', value=str(bag)), Parameter('rate', value=1000.0)],
    )
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    try:
        from waiting import spin_until

        spin_until(ex, lambda: node.finished, timeout_s=30)
        pb = node.playback()
        assert not pb['complete'] and pb['reason'].startswith('stopped:')
        assert pb['played']['/drive_sample'] < pb['expected']['/drive_sample'] == 400
    finally:
        ex.remove_node(node)
        node.destroy_node()
        ex.shutdown()
