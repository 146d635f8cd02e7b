"""`bev bag repair` keeps every intact chunk: a corruption matrix (flipped bytes in chunk k,
damaged length fields and opcodes, truncation at many offsets, damaged summary, footer and
header, missing metadata.yaml) against the original, message by message.

The reference is independent of the repair code: the original file's chunks are read with the
mcap library (each chunk record by its chunk index), the repaired bag with rosbags' AnyReader.
What must be kept is every message of every chunk the damage did not touch; nothing may appear
that was not in the original (hypothesis over random damage)."""

import io
import struct

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import pytest

pytest.importorskip('rosbags')

from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import BatteryState  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from bev_energy_model.bag import BagWriter  # noqa: E402
from bev_energy_model.bag.repair import RepairReport, repair_bag  # noqa: E402
from bev_msgs.msg import DriveSample  # noqa: E402

N = 1200  # drive samples; with battery states and a 1-in-4 float: ~2700 messages, ~60 chunks
T0 = 1_700_000_000_000_000_000


def _write(bag, compression='zstd', n=N):
    with BagWriter(bag, chunk_size=3 * 1024, compression=compression) as w:
        w.add_topic('/drive_sample', 'bev_msgs/msg/DriveSample')
        w.add_topic('/battery/state', 'sensor_msgs/msg/BatteryState')
        w.add_topic('/vehicle/hvac_power', 'std_msgs/msg/Float64')
        for i in range(n):
            ns = T0 + i * 100_000_000
            d = DriveSample(sequence=i, speed_mps=i * 0.01)
            d.header.stamp.sec, d.header.stamp.nanosec = divmod(ns, 10**9)
            w.write('/drive_sample', serialize_message(d), ns)
            b = BatteryState(voltage=350.0 + i * 1e-3, current=-float(i % 50))
            b.header.stamp = d.header.stamp
            w.write('/battery/state', serialize_message(b), ns + 1)
            if i % 4 == 0:
                w.write('/vehicle/hvac_power', serialize_message(Float64(data=i * 1.0)), ns + 2)


def _chunks(data: bytes):
    """[(offset, length, [(topic, log_time, bytes), ...])] of the original file, read with the
    mcap library (summary chunk indexes, each chunk record decoded on its own)."""
    from mcap.reader import make_reader
    from mcap.records import Message
    from mcap.stream_reader import StreamReader, breakup_chunk

    summary = make_reader(io.BytesIO(data)).get_summary()
    topic = {cid: ch.topic for cid, ch in summary.channels.items()}
    out = []
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        raw = data[ci.chunk_start_offset : ci.chunk_start_offset + ci.chunk_length]
        chunk = next(StreamReader(io.BytesIO(raw), skip_magic=True, emit_chunks=True).records)
        msgs = [
            (topic[r.channel_id], r.log_time, bytes(r.data))
            for r in breakup_chunk(chunk, validate_crc=True)
            if isinstance(r, Message)
        ]
        out.append((ci.chunk_start_offset, ci.chunk_length, msgs))
    return out, summary


@pytest.fixture(scope='module')
def original(tmp_path_factory):
    root = tmp_path_factory.mktemp('orig')
    bag = root / 'orig'
    _write(bag)
    data = (bag / 'orig_0.mcap').read_bytes()
    chunks, summary = _chunks(data)
    assert len(chunks) > 40
    return bag, data, chunks, summary


def _repaired_messages(bag):
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as r:
        return sorted((c.topic, t, bytes(raw)) for c, t, raw in r.messages())


def _damaged(tmp_path, original, data: bytes, name='dmg', metadata=True):
    bag = tmp_path / name
    bag.mkdir()
    (bag / f'{name}_0.mcap').write_bytes(data)
    if metadata:
        meta = (original[0] / 'metadata.yaml').read_text().replace('orig_0.mcap', f'{name}_0.mcap')
        (bag / 'metadata.yaml').write_text(meta)
    return bag


def _repair(bag, tmp_path):
    rep = RepairReport()
    kept, out = repair_bag(bag, tmp_path / (bag.name + '_fixed'), report=rep)
    assert kept == rep.kept
    return rep, _repaired_messages(out)


def _expect(chunks, lost=()):
    return sorted(m for k, (_o, _n, msgs) in enumerate(chunks) if k not in lost for m in msgs)


def _all(chunks):
    return _expect(chunks)


@pytest.mark.parametrize('which', ['first', 'second', 'middle', 'last'])
def test_flipped_bytes_in_chunk_k_lose_only_chunk_k(tmp_path, original, which):
    bag0, data, chunks, _ = original
    k = {'first': 0, 'second': 1, 'middle': len(chunks) // 2, 'last': len(chunks) - 1}[which]
    off, length, msgs = chunks[k]
    b = bytearray(data)
    mid = off + length // 2
    b[mid : mid + 16] = bytes(x ^ 0xFF for x in b[mid : mid + 16])
    rep, got = _repair(_damaged(tmp_path, original, bytes(b)), tmp_path)
    assert got == _expect(chunks, {k})
    assert rep.bad_chunks == 1 and rep.chunks == len(chunks) and not rep.truncated
    (lost,) = rep.lost
    assert (lost.index, lost.offset) == (k + 1, off)
    topics = {}
    for t, _lt, _d in msgs:
        topics[t] = topics.get(t, 0) + 1
    assert lost.messages == topics  # from the message indexes, named from the summary
    assert (lost.start_ns, lost.end_ns) == (min(m[1] for m in msgs), max(m[1] for m in msgs))
    assert rep.lost_messages == len(msgs) and not rep.complete
    text = '\n'.join(rep.lines())
    assert f'lost chunk {k + 1} at byte {off}' in text and f'{len(msgs)} lost' in text
    assert 'nothing was lost' not in text


def test_two_damaged_chunks_and_the_rest(tmp_path, original):
    _, data, chunks, _ = original
    b = bytearray(data)
    for k in (3, 4, 20):
        off, length, _ = chunks[k]
        b[off + length - 30] ^= 0x55
    rep, got = _repair(_damaged(tmp_path, original, bytes(b)), tmp_path)
    assert got == _expect(chunks, {3, 4, 20})
    assert [c.index for c in rep.lost] == [4, 5, 21]


@pytest.mark.parametrize('field', ['record_length', 'data_length', 'both', 'opcode'])
def test_damaged_length_fields(tmp_path, original, field):
    """A chunk is located by its own fields: a damaged record length (or data length, or
    opcode) alone loses nothing; both lengths damaged lose that chunk only (the chunk index
    says where the next one starts)."""
    _, data, chunks, _ = original
    k = len(chunks) // 2
    off, _length, _ = chunks[k]
    b = bytearray(data)
    if field in ('record_length', 'both'):
        b[off + 1 : off + 9] = struct.pack('<Q', 0x7FFF_FFFF_0000)
    if field in ('data_length', 'both'):
        p = off + 9 + 8 + 8 + 8 + 4
        (n,) = struct.unpack_from('<I', b, p)
        b[p + 4 + n : p + 4 + n + 8] = struct.pack('<Q', 12345)
    if field == 'opcode':
        b[off] = 0x42
    rep, got = _repair(_damaged(tmp_path, original, bytes(b)), tmp_path)
    if field == 'both':
        assert got == _expect(chunks, {k}) and [c.index for c in rep.lost] == [k + 1]
    else:
        assert got == _all(chunks) and not rep.lost
        assert any(f'chunk {k + 1}' in n and 'damaged' in n for n in rep.notes), rep.notes


@given(cut=st.floats(min_value=0.0, max_value=1.0))
@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
def test_truncated_anywhere_keeps_every_complete_chunk(tmp_path_factory, original, cut):
    _, data, chunks, _ = original
    at = 8 + int(cut * (len(data) - 8))
    tmp = tmp_path_factory.mktemp('trunc')
    bag = _damaged(tmp, original, data[:at], metadata=False)  # a killed writer: no metadata
    rep, got = _repair(bag, tmp)
    complete = {k for k, (o, n, _m) in enumerate(chunks) if o + n <= at}
    assert got == _expect(chunks, set(range(len(chunks))) - complete)
    summary_start = struct.unpack_from('<Q', data, len(data) - 8 - 20)[0]
    if at < summary_start:
        assert rep.truncated and 'ends' in '\n'.join(rep.lines())


def test_truncated_with_metadata_reports_the_loss(tmp_path, original):
    _, data, chunks, _ = original
    at = chunks[30][0] + 100  # inside chunk 31
    rep, got = _repair(_damaged(tmp_path, original, data[:at]), tmp_path)
    assert got == _expect(chunks, set(range(30, len(chunks))))
    assert rep.truncated and rep.expected_from == 'metadata.yaml'
    assert rep.lost_messages == sum(len(c[2]) for c in chunks[30:])
    assert 'the file ends early' in '\n'.join(rep.lines())


@given(pos=st.floats(min_value=0.0, max_value=0.999), xor=st.integers(1, 255))
@settings(
    max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
def test_damaged_summary_or_footer_loses_nothing(tmp_path_factory, original, pos, xor):
    _, data, chunks, _ = original
    summary_start = struct.unpack_from('<Q', data, len(data) - 8 - 20)[0]
    at = summary_start + int(pos * (len(data) - summary_start))
    b = bytearray(data)
    b[at] ^= xor
    tmp = tmp_path_factory.mktemp('summ')
    rep, got = _repair(_damaged(tmp, original, bytes(b)), tmp)
    assert got == _all(chunks) and not rep.lost and not rep.truncated


def _chunk_index_offset_fields(data: bytes):
    """Byte positions of the chunk_start_offset field of every chunk index in the summary."""
    pos = struct.unpack_from('<Q', data, len(data) - 8 - 20)[0]
    out = []
    while data[pos] != 0x02:  # until the footer
        op, n = data[pos], struct.unpack_from('<Q', data, pos + 1)[0]
        if op == 0x08:  # chunk index: start time, end time, then the chunk's offset
            out.append(pos + 9 + 16)
        pos += 9 + n
    return out


@pytest.mark.parametrize('where', ['inside a chunk', 'at a message index'])
def test_a_damaged_chunk_offset_in_the_summary_loses_nothing(tmp_path, original, where):
    """A flipped byte in a summary chunk index's offset names no chunk: everything is kept and
    nothing is reported lost (the random damage above once reported an intact chunk lost)."""
    _, data, chunks, _ = original
    fields = _chunk_index_offset_fields(data)
    assert len(fields) == len(chunks)
    k = len(chunks) // 2
    off, length, _ = chunks[k]
    bogus = off + 37 if where == 'inside a chunk' else off + length  # its message index record
    b = bytearray(data)
    struct.pack_into('<Q', b, fields[k], bogus)
    rep, got = _repair(_damaged(tmp_path, original, bytes(b)), tmp_path)
    assert got == _all(chunks) and not rep.lost and not rep.truncated
    assert any('index entr' in n and 'not used' in n or 'ignored' in n for n in rep.notes)


def test_damaged_header_and_missing_metadata(tmp_path, original):
    _, data, chunks, _ = original
    b = bytearray(data)
    b[0:12] = b'\x00' * 12
    rep, got = _repair(_damaged(tmp_path, original, bytes(b), metadata=False), tmp_path)
    assert got == _all(chunks) and not rep.lost
    assert any('header' in n for n in rep.notes) and any('metadata' in n for n in rep.notes)


def test_lost_first_chunk_without_summary_counts_what_it_cannot_name(tmp_path, original):
    """Chunk 1 holds the channel records; without a summary nothing names those channels: the
    messages are counted as dropped, never attributed by guess."""
    _, data, chunks, _ = original
    b = bytearray(data[: chunks[-1][0] + chunks[-1][1]])  # no summary, no footer
    off, length, _ = chunks[0]
    b[off + length // 2] ^= 0xFF
    rep, got = _repair(_damaged(tmp_path, original, bytes(b), metadata=False), tmp_path)
    assert got == []
    assert rep.orphans == sum(len(c[2]) for c in chunks[1:])
    assert 'no summary names it' in '\n'.join(rep.lines())


def _message_index_after(data, chunks, k):
    """Offset of the first message index record behind chunk k."""
    off, length, _ = chunks[k]
    p = off + length
    assert data[p] == 0x07, data[p]
    return p


def test_a_damaged_length_between_chunks_loses_no_chunk(tmp_path, original):
    """A message index record's length that reads as valid but runs over the next chunks: the
    walk went on behind it and lost every chunk it skipped (random damage found it); now the
    record is seen to run over a chunk the summary names, and nothing is lost."""
    _, data, chunks, _ = original
    b = bytearray(data)
    p = _message_index_after(data, chunks, 5)
    struct.pack_into('<Q', b, p + 1, chunks[9][0] - (p + 9))  # lands on chunk 9
    rep, got = _repair(_damaged(tmp_path, original, bytes(b)), tmp_path)
    assert got == _all(chunks) and not rep.lost
    assert any('runs over the chunk' in n for n in rep.notes)


@pytest.mark.parametrize(
    'opcode', [0x08, 0x0B, 0x0F, 0x02], ids=['chunk-index', 'statistics', 'data-end', 'footer']
)
def test_an_opcode_that_reads_as_the_end_of_the_data_loses_no_chunk(tmp_path, original, opcode):
    """A flipped opcode that makes a message index read as a summary record, DataEnd or the
    footer stopped the walk there: every chunk behind it was lost.  Now the chunks that follow
    are found and kept."""
    _, data, chunks, _ = original
    b = bytearray(data)
    b[_message_index_after(data, chunks, 3)] = opcode
    rep, got = _repair(_damaged(tmp_path, original, bytes(b)), tmp_path)
    assert got == _all(chunks) and not rep.lost


def _first_chunk_lost(data, chunks):
    """A copy of the bag with a byte of the first chunk (its schema and channel records)
    flipped, and where the summary section starts (the footer's summary_start)."""
    b = bytearray(data)
    off, length, _ = chunks[0]
    b[off + length // 2] ^= 0xFF
    return b, struct.unpack_from('<Q', data, len(data) - 8 - 20)[0]


def test_a_damaged_summary_name_is_not_written(tmp_path, original):
    """The first chunk (the channel records) lost and a topic name flipped in the summary (its
    CRC then fails): the messages of that channel are counted as dropped, not written under the
    damaged name; metadata.yaml confirms the others."""
    _, data, chunks, summary = original
    b, start = _first_chunk_lost(data, chunks)
    at = data.index(b'/drive_sample', start)
    b[at + 2] ^= 0x20  # '/dRive_sample'
    rep, got = _repair(_damaged(tmp_path, original, bytes(b)), tmp_path)
    topics = {t for t, _, _ in got}
    assert topics == {'/battery/state', '/vehicle/hvac_power'}
    assert set(got) <= set(_all(chunks))
    n_drive = sum(1 for k, c in enumerate(chunks) if k for m in c[2] if m[0] == '/drive_sample')
    assert rep.orphans == n_drive
    assert any('not in metadata.yaml' in n for n in rep.notes)


@pytest.mark.parametrize('hash_intact', [True, False])
def test_a_damaged_summary_schema_is_not_written(tmp_path, original, hash_intact):
    """The first chunk (the schema records) lost and a byte of the DriveSample definition flipped
    in the summary (a clean-clone CI run's random damage: ``bool h`s_aux_power`` made the whole
    repaired bag unreadable).  With the bag's type hash intact the installed definition (that
    hash's) is written and every message of the intact chunks kept; with the hash damaged too
    the definition cannot be verified: its messages are counted, never written with it."""
    _, data, chunks, summary = original
    b, start = _first_chunk_lost(data, chunks)
    at = data.index(b'bool has_aux_power', start)
    b[at + 6] ^= 0x01  # 'h`s_aux_power'
    if not hash_intact:
        h = data.index(b'RIHS01_', start)
        b[h + 10] ^= 0x01
    rep, got = _repair(_damaged(tmp_path, original, bytes(b)), tmp_path)  # readable
    assert set(got) <= set(_all(chunks))
    n_drive = sum(1 for k, c in enumerate(chunks) if k for m in c[2] if m[0] == '/drive_sample')
    topics = {t for t, _, _ in got}
    if hash_intact:
        assert set(got) == set(_expect(chunks, {0})) and rep.orphans == 0
        assert any('the installed one written' in n for n in rep.notes), rep.notes
    else:
        assert '/drive_sample' not in topics and rep.orphans >= n_drive
        assert any('cannot be verified' in n for n in rep.notes), rep.notes


@given(
    flips=st.lists(
        st.tuples(st.floats(min_value=0.0, max_value=0.999), st.integers(1, 255)),
        min_size=1,
        max_size=6,
    )
)
@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
def test_random_damage_never_invents_and_keeps_untouched_chunks(tmp_path_factory, original, flips):
    _, data, chunks, _ = original
    b = bytearray(data)
    hit = set()
    for f, x in flips:
        at = int(f * len(data))
        b[at] ^= x
        hit |= {k for k, (o, n, _m) in enumerate(chunks) if o <= at < o + n}
    tmp = tmp_path_factory.mktemp('fuzz')
    bag = _damaged(tmp, original, bytes(b))
    try:
        rep, got = _repair(bag, tmp)
    except Exception as exc:  # only a one-line BagError is acceptable (e.g. nothing at all)
        from bev_energy_model.bag import BagError

        assert isinstance(exc, BagError) and '\n' not in str(exc)
        return
    allm = set(_all(chunks))
    assert set(got) <= allm  # nothing invented (no message under a damaged name either)
    untouched = set(_expect(chunks, hit))
    # every chunk the damage missed is kept - or, when the damage took every intact definition
    # of its channel (the first chunk and the summary's channel records), its messages are
    # counted as dropped, never guessed
    missing = untouched - set(got)
    assert len(missing) <= rep.orphans, (len(missing), rep.orphans, rep.lines()[:8])


def test_cli_report(tmp_path, original, capsys):
    from bev_energy_model.cli import main

    _, data, chunks, _ = original
    b = bytearray(data)
    off, length, msgs = chunks[1]
    b[off + length // 2] ^= 0x01
    bag = _damaged(tmp_path, original, bytes(b))
    assert main(['bag', 'repair', str(bag)]) == 0
    out = capsys.readouterr().out
    total = sum(len(c[2]) for c in chunks)
    assert f'kept {total - len(msgs)} of {total} messages' in out
    assert f'from {len(chunks) - 1} of {len(chunks)} chunks' in out
    assert 'lost chunk 2' in out and 'the file was complete' not in out


@pytest.mark.parametrize('compression', ['lz4', 'none'])
def test_other_compressions(tmp_path, compression):
    bag = tmp_path / 'c'
    _write(bag, compression, n=300)
    data = (bag / 'c_0.mcap').read_bytes()
    chunks, _ = _chunks(data)
    b = bytearray(data)
    off, length, _ = chunks[2]
    b[off + length - 40] ^= 0x10
    (bag / 'c_0.mcap').write_bytes(bytes(b))
    rep, got = _repair(bag, tmp_path)
    assert got == _expect(chunks, {2}) and [c.index for c in rep.lost] == [3]


def test_damage_outside_chunks_is_noticed_by_the_data_crc(tmp_path, original):
    """A flipped byte in a message index (after chunk 5) loses nothing; DataEnd's data-section
    CRC says that the file was damaged."""
    _, data, chunks, _ = original
    off, length, _ = chunks[5]
    b = bytearray(data)
    b[off + length + 9 + 2 + 4 + 3] ^= 0x01  # inside the first message index's entries
    rep, got = _repair(_damaged(tmp_path, original, bytes(b)), tmp_path)
    assert got == _all(chunks) and not rep.lost and rep.data_crc is False
    assert 'data-section CRC mismatch' in '\n'.join(rep.lines())
    rep2, _ = _repair(_damaged(tmp_path, original, data, name='ok'), tmp_path)
    assert rep2.data_crc is True and rep2.complete
