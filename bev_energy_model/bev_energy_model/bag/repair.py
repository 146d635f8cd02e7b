"""Recover every intact chunk of a damaged bag: a writer that died (SIGKILL, power cut, full
disk: no summary, no footer, half a chunk at the end), flipped bytes, damaged length fields,
a damaged summary or footer, a missing metadata.yaml.

The MCAP file is read as bytes (mmap) by a parser of its own that checks every bound, so no
damaged length makes it read past a record or give up on the rest:

1. **Summary first.**  The footer (last 29 bytes before the closing magic) points to the summary
   section; its schemas, channels, statistics and chunk indexes are read record by record (the
   summary CRC is checked; a summary that fails it is still used for what parses, and said so).
   A damaged footer: the summary is also found right after the data section's ``DataEnd``.
2. **Every chunk on its own.**  The data section is walked record by record.  A chunk is kept
   when it decompresses to its stated size and its uncompressed CRC matches (CRC 0 = not
   computed: then size and a clean parse of its records to the last byte); its records give the
   schemas, channels and messages.  A chunk is located by its own inner fields, so a damaged
   record *length* does not lose it when its content checks out.  The data-section CRC of
   ``DataEnd`` is checked too (it also covers message indexes, which are not needed here).
3. **Resync after damage** at the next chunk the summary's chunk index names, or else by scanning
   forward for the next record that parses as a complete chunk and passes its CRC.  Damage that
   reads as valid is caught too: a record between chunks whose length runs over a chunk the
   index names, a message index that does not hold together, and a record that reads as the end
   of the data (summary record, DataEnd, footer) with intact chunks behind it; and every chunk
   the index names that the walk still did not reach is read at its own offset.
4. Schemas and channels missing from the kept chunks (they were in a lost one) come from the
   summary - from a summary that failed its CRC only when metadata.yaml lists the same topic and
   type; messages whose channel nobody names are counted, not guessed.

What was lost is reported (:class:`RepairReport`): each lost chunk (index, offset, reason, its
log-time range, its messages by topic when the summary or the message indexes after it say so),
a truncated tail, and the messages the summary's statistics or metadata.yaml expected against
those kept.  The kept schemas, channels (QoS, type hash) and messages are written, in file
order with their times and sequences, into a new indexed bag with a fresh metadata.yaml (the old
one's ``custom_data`` carried over).  The output follows :mod:`.paths` (never an input, only a
bag of ours is replaced, staged until complete).  The bounded byte parser is :mod:`.mcap_scan`.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
import logging
import mmap
import os
from pathlib import Path
import re
import struct
from typing import Any, Dict, Iterator, List, Optional, Tuple, Union
import zlib

from bev_energy_model.bag import paths
from bev_energy_model.bag import qos as qosmod
from bev_energy_model.bag.mcap_scan import (
    _SUMMARY_OPS,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_SCHEMA,
    Channel,
    ChunkIndex,
    Schema,
    _Bad,
    _channel,
    _Cursor,
    _parse_summary,
    _read_chunk,
    _read_footer_summary,
    _record_at,
    _scan_for_chunk,
    _schema,
    _Summary,
)
from bev_energy_model.bag.reader import (
    MCAP_MAGIC,
    BagError,
    find_mcap,
    metadata_files,
    read_metadata,
)
from bev_energy_model.bag.repair_report import LostChunk, RepairReport

_log = logging.getLogger('bev_energy_model.bag')


# -- the report ---------------------------------------------------------------------------------
def _default_out(src: Path) -> Path:
    """``<bag>_repaired`` beside the bag folder; for a .mcap file in its bag's folder (a
    metadata.yaml beside it, or named ``<folder>_N.mcap``) beside that folder, else beside the
    file."""
    if src.is_dir():
        base = src
    elif (src.parent / 'metadata.yaml').is_file() or src.stem.startswith(
        Path(os.path.abspath(src)).parent.name + '_'
    ):
        base = src.parent
    else:
        base = src.with_suffix('')
    if base.name in ('', '.', '..'):
        base = Path(os.path.abspath(base))
    return base.with_name(base.name + '_repaired')


def _locate(src: Path, rep: RepairReport) -> Tuple[Path, Dict[str, Any]]:
    """The MCAP file to repair and the bag's metadata ({} when missing or unreadable: the folder's
    only .mcap is used then).  A metadata.yaml naming a file outside the folder is refused."""
    if src.is_dir() and (src / 'metadata.yaml').is_file():
        try:
            info = read_metadata(src)
        except BagError as exc:
            rep.notes.append(f'metadata.yaml not used ({exc})')
            info = {}
        if info:
            files = metadata_files(src, info)  # BagError: names a file outside the folder
            if files and files[0].is_file():
                return files[0], info
            if files:
                rep.notes.append(f'metadata.yaml names {files[0].name}, which is missing')
        mcaps = sorted(q for q in src.glob('*.mcap') if q.is_file())
        if len(mcaps) == 1:
            return mcaps[0], info
    elif src.is_dir():
        rep.notes.append('no metadata.yaml (a writer that was killed): rebuilt from the file')
    return find_mcap(src), {}


def repair_bag(
    path: Union[str, os.PathLike],
    out_path: Union[str, os.PathLike, None] = None,
    overwrite: bool = False,
    report: Optional[RepairReport] = None,
) -> Tuple[int, Path]:
    """Rewrite every intact chunk of ``path`` (bag folder or .mcap) as a new bag at ``out_path``
    (default ``<bag>_repaired``) -> (messages kept, out_path).  BagError if nothing is readable
    (not an MCAP file, empty); paths.OutputError for an output that must not be written."""
    src = Path(path)
    rep = report if report is not None else RepairReport()
    mcap_file, info = _locate(src, rep)
    out = Path(out_path) if out_path is not None else _default_out(src)
    paths.check_bag_output(out, overwrite=overwrite, inputs=[src, mcap_file])
    size = mcap_file.stat().st_size
    if size == 0:
        raise BagError(f'{mcap_file}: empty file, nothing to recover')
    with open(mcap_file, 'rb') as fh:
        if size < len(MCAP_MAGIC):
            raise BagError(f'{mcap_file}: not an MCAP file, nothing to recover')
        buf = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            scan = _scan(buf, size, rep, info)
            expected = _expected(scan, info, rep)
            _write(out, overwrite, buf, scan, info, rep, mcap_file, expected)
        finally:
            buf.close()
    rep.out_path = out
    return rep.kept, out


@dataclass
class _Scan:
    summary: _Summary
    schemas: Dict[int, Schema] = field(default_factory=dict)
    channels: Dict[int, Channel] = field(default_factory=dict)
    #: where the kept messages are, in file order: ('chunk', offset, indexed) or ('msg', record
    #: content start, end); the bytes are read again when the bag is written (memory stays at
    #: one chunk)
    kept: List[Tuple[str, int, Any]] = field(default_factory=list)
    messages: int = 0
    limit: int = 0  # end of the data section as read
    min_ns: Optional[int] = None
    max_ns: Optional[int] = None

    def saw(self, log_ns: int) -> None:
        self.messages += 1
        if self.min_ns is None or log_ns < self.min_ns:
            self.min_ns = log_ns
        if self.max_ns is None or log_ns > self.max_ns:
            self.max_ns = log_ns


def _scan(buf, size: int, rep: RepairReport, info: Optional[Dict[str, Any]] = None) -> _Scan:
    """Walk the file (see the module doc).  ``info``: the bag's metadata.yaml ({} or None when
    there is none), which confirms the channels of a summary that failed its CRC."""
    if bytes(buf[:8]) != MCAP_MAGIC:
        # a damaged header: still an MCAP file when an intact chunk can be found in it
        if _scan_for_chunk(buf, 0, min(size, 1 << 26), size) is None:
            raise BagError('not an MCAP file (no MCAP magic, no intact chunk), nothing to recover')
        rep.notes.append('the file header is damaged')
    summary, footer = _read_footer_summary(buf, size)
    data_limit = summary.start if summary.start is not None else (footer or size)
    sc = _Scan(summary, limit=data_limit)
    index = sorted(
        (ci for ci in summary.chunk_indexes if 8 <= ci.offset < data_limit),
        key=lambda ci: ci.offset,
    )
    if summary.crc_ok is False and index:
        # a damaged summary: its chunk offsets are believed only where a chunk record starts (a
        # flipped byte in one named a place inside a chunk or a message index: the walk then
        # cut that record short and reported an intact chunk lost).  An entry of a damaged chunk
        # stays: it still says where the next one is, and what was lost.
        good = [ci for ci in index if buf[ci.offset] == OP_CHUNK]
        if len(good) < len(index):
            rep.notes.append(
                f"{len(index) - len(good)} of the summary's {len(index)} chunk index entries "
                '(the summary failed its CRC) name no chunk record: not used'
            )
        index = good
    by_offset = {ci.offset: ci for ci in index}
    offsets = [ci.offset for ci in index]
    seen: set = set()  # offsets of the chunks kept or counted lost
    spans: List[Tuple[int, int]] = []  # (start, end) of every record the walk read, in order
    pos = 8
    data_end = False
    while pos < data_limit:
        if buf[pos] == OP_CHUNK or pos in by_offset:
            rep.chunks += 1
            seen.add(pos)
            try:
                h = _take_chunk(buf, pos, data_limit, pos in by_offset, sc, rep)
            except (_Bad, struct.error) as exc:
                nxt = _on_bad_chunk(
                    buf, pos, str(exc), data_limit, footer, index, by_offset, sc, rep
                )
                if nxt is None:
                    break
                pos = nxt
                continue
            spans.append((pos, h.end))
            pos = h.end
            continue
        try:
            rop, cs, ce = _record_at(buf, pos, data_limit)
            # a record between chunks whose length runs over a chunk the index names, or a
            # message index that does not hold together: its length field is damaged (read as
            # it stands, it skipped the chunks behind it)
            k = bisect.bisect_right(offsets, pos)
            if k < len(offsets) and offsets[k] < ce:
                raise _Bad(f'record (opcode 0x{rop:02x}) runs over the chunk at {offsets[k]}')
            if rop == OP_MESSAGE_INDEX:
                _check_message_index(buf, cs, ce)
        except (_Bad, struct.error) as exc:
            nxt = _resync(buf, pos + 1, data_limit, index)
            if nxt is not None:
                rep.notes.append(f'unreadable bytes {pos}..{nxt} skipped ({exc})')
                pos = nxt
                continue
            if footer is None:
                _truncated(rep, sc, f'at byte {pos}: {exc}')
            else:
                rep.notes.append(f'unreadable bytes from byte {pos} to the summary ({exc})')
            break
        if rop in _SUMMARY_OPS or rop == OP_FOOTER or rop == OP_DATA_END:
            # the data section ends here - unless intact chunks follow (a damaged opcode that
            # reads as a summary record or DataEnd stopped the walk and lost them)
            nxt = _resync(buf, ce, data_limit, index)
            if nxt is not None:
                rep.notes.append(
                    f'record 0x{rop:02x} at byte {pos} inside the data section (intact chunks '
                    f'follow at {nxt}): skipped as damaged'
                )
                pos = nxt
                continue
        c = _Cursor(buf, cs, ce)
        try:
            if rop == OP_SCHEMA:
                s = _schema(c)
                sc.schemas.setdefault(s.id, s)
            elif rop == OP_CHANNEL:
                ch = _channel(c)
                sc.channels.setdefault(ch.id, ch)
            elif rop == OP_MESSAGE:
                _cid, _seq, log_t, _pub_t = c.u16(), c.u32(), c.u64(), c.u64()
                sc.saw(log_t)
                sc.kept.append(('msg', cs, ce))
            elif rop == OP_DATA_END:
                data_end = True
                crc = c.u32()
                if crc:
                    rep.data_crc = zlib.crc32(buf[:pos]) == crc
                if summary.start is None and ce < size:
                    _summary_after_data(buf, ce, size, summary)
                break
            elif rop in _SUMMARY_OPS or rop == OP_FOOTER:
                data_end = True  # the summary section without a DataEnd before it
                break
        except (_Bad, struct.error) as exc:
            rep.notes.append(f'record 0x{rop:02x} at byte {pos} unreadable ({exc})')
        spans.append((pos, ce))
        pos = ce
    _index_pass(buf, data_limit, index, seen, spans, sc, rep)
    _confirm_summary_channels(sc, info or {}, rep)
    _confirm_summary_schemas(sc, rep)
    if not data_end and not rep.truncated and summary.start is None:
        _truncated(rep, sc, rep.stop_reason or 'no data end, summary or footer')
    _name_lost(sc, rep)
    return sc


def _confirm_summary_channels(sc: _Scan, info: Dict[str, Any], rep: RepairReport) -> None:
    """A summary that failed its CRC may carry a damaged name: its channels that the kept
    chunks do not define are used only when metadata.yaml lists the same topic with the same
    type; the others are dropped, so their messages are counted (orphans), never written under
    a name the bag did not have (a flipped byte wrote messages to '/dXive_sample', measured by
    tests/bag/test_repair_matrix.py's random damage).  Without metadata.yaml they are used, and
    the report says the summary failed its CRC."""
    s = sc.summary
    if s.crc_ok is not False or not s.channels:
        return
    listed = set()
    for t in info.get('topics_with_message_count') or []:
        try:
            md = t['topic_metadata']
            listed.add((str(md['name']), str(md['type'])))
        except (KeyError, TypeError):
            continue
    if not listed:
        return
    for cid, ch in list(s.channels.items()):
        if cid in sc.channels:
            continue  # a kept chunk defines it
        sch = sc.schemas.get(ch.schema_id) or s.schemas.get(ch.schema_id)
        if sch is None or (ch.topic, sch.name) not in listed:
            del s.channels[cid]
            rep.notes.append(
                f'channel #{cid} {ch.topic!r} of the summary (CRC mismatch) is not in '
                'metadata.yaml: not used (its messages are counted, not named)'
            )


#: a field or constant line of a ``ros2msg`` definition (comments stripped): type, name and,
#: for a constant, ``=`` and a value
_MSGDEF_LINE = re.compile(
    r'^[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*){0,2}(<=\d+)?(\[(<=)?\d*\])?'
    r'\s+[A-Za-z][A-Za-z0-9_]*(\s*=.*|\s+\S.*)?$'
)


def _msgdef_parses(text: str) -> bool:
    """Every non-comment line of every section is a field or a constant."""
    for part in re.split(r'^=+\s*$', text, flags=re.M):
        for ln in part.splitlines():
            ln = ln.split('#', 1)[0].strip()
            if ln and not ln.startswith('MSG:') and not _MSGDEF_LINE.match(ln):
                return False
    return True


def _confirm_summary_schemas(sc: _Scan, rep: RepairReport) -> None:
    """A schema whose only copy is in a summary that failed its CRC may carry a flipped byte in
    its text (measured by tests/bag/test_repair_matrix.py's random damage: ``bool h`s_aux_power``
    made the whole repaired bag unreadable).  Such a schema is written as this installation
    defines the type when the bag's type hash for it is the installed one; kept as it is when
    its fields are the installed ones, or (type not installed) when every line still reads as a
    field; otherwise not used (its messages are counted, never written under a definition that
    does not read)."""
    from bev_energy_model.bag import schema as schemas
    from bev_energy_model.bag.verify import definition_fields

    s = sc.summary
    if s.crc_ok is not False or not s.schemas:
        return
    chans = {ch.schema_id: ch for ch in list(s.channels.values()) + list(sc.channels.values())}
    for sid, sch in list(s.schemas.items()):
        if sid in sc.schemas or sid not in chans or sch.encoding not in ('ros2msg', ''):
            continue  # a kept chunk defines it, no channel uses it, or not a .msg text
        text = sch.data.decode('utf-8', 'replace')
        try:
            installed = schemas.full_text(sch.name)
            ours = schemas.type_hash(sch.name)
        except (schemas.SchemaError, ValueError, OSError):
            installed, ours = None, ''
        bag_hash = chans[sid].metadata.get('topic_type_hash', '')
        if installed is not None and ours and bag_hash == ours:
            if text != installed:
                s.schemas[sid] = Schema(sid, sch.name, 'ros2msg', installed.encode('utf-8'))
                rep.notes.append(
                    f'schema #{sid} {sch.name} of the summary (CRC mismatch) differs from the '
                    "installed definition that has the bag's type hash: the installed one written"
                )
            continue
        if installed is not None and definition_fields(text, sch.name) == definition_fields(
            installed, sch.name
        ):
            continue  # the installed fields; at most a comment differs
        if installed is None and _msgdef_parses(text):
            rep.notes.append(
                f'schema #{sid} {sch.name} of the summary (CRC mismatch): not installed here, '
                'its text reads as a definition; used unverified'
            )
            continue
        del s.schemas[sid]
        rep.notes.append(
            f'schema #{sid} {sch.name} of the summary (CRC mismatch) is not the installed '
            'definition and cannot be verified: not used (its messages are counted, not written)'
        )


def _take_chunk(buf, pos: int, limit: int, indexed: bool, sc: _Scan, rep: RepairReport):
    """Keep the chunk at ``pos`` (its schemas, channels, messages); its head.  _Bad when it is
    not intact."""
    h, recs, note = _read_chunk(buf, pos, limit, indexed=indexed)
    if note:
        rep.notes.append(f'chunk {rep.chunks} at byte {pos}: {note}; kept (its CRC holds)')
    for rop, r in recs:
        if rop == OP_SCHEMA:
            sc.schemas.setdefault(r.id, r)
        elif rop == OP_CHANNEL:
            sc.channels.setdefault(r.id, r)
        else:
            sc.saw(r[2])
    sc.kept.append(('chunk', pos, indexed))
    return h


def _check_message_index(buf, cs: int, ce: int) -> None:
    """A message index record holds together: channel id, then (time, offset) pairs filling
    the record exactly.  _Bad otherwise."""
    c = _Cursor(buf, cs, ce)
    c.u16()
    n = c.u32()
    if n % 16 or cs + 6 + n != ce:
        raise _Bad('message index record does not hold together')


def _index_pass(buf, limit: int, index, seen: set, spans, sc: _Scan, rep: RepairReport) -> None:
    """Every chunk the summary's index names that the walk did not reach (damage it could not
    see through - a length or opcode that read as valid - made it skip or stop) is read at its
    own offset: kept when intact, else counted lost.  An offset inside a record the walk read
    (``spans``) is no chunk's: a damaged index entry, noted and ignored (a summary that failed
    its CRC has had its entries checked already, see _scan; this covers one without a CRC).
    The kept ones go into file order."""
    starts = [a for a, _ in spans]
    missed = []
    for ci in index:
        if ci.offset in seen:
            continue
        k = bisect.bisect_right(starts, ci.offset) - 1
        if k >= 0 and starts[k] < ci.offset < spans[k][1]:
            rep.notes.append(
                f"the summary's chunk index names byte {ci.offset}, inside the record at "
                f'{starts[k]}..{spans[k][1]} read intact: a damaged index entry, ignored'
            )
            continue
        missed.append(ci)
    if not missed:
        return
    for ci in missed:
        rep.chunks += 1
        try:
            _take_chunk(buf, ci.offset, limit, True, sc, rep)
        except (_Bad, struct.error) as exc:
            lost = _lost_chunk(buf, rep.chunks, ci.offset, str(exc), limit, ci)
            rep.bad_chunks += 1
            rep.lost.append(lost)
            _log.info('chunk %d at byte %d lost: %s', lost.index, ci.offset, exc)
    rep.notes.append(
        f'{len(missed)} chunk(s) the walk of the data section did not reach were read at the '
        "offsets the summary's chunk index gives"
    )
    sc.kept.sort(key=lambda k: k[1])  # file order (messages are written in it)
    rep.lost.sort(key=lambda lost: lost.offset)


def _truncated(rep: RepairReport, sc: _Scan, why: str) -> None:
    rep.truncated = True
    rep.stop_reason = why
    rep.tail_after_ns = _last_time(sc)


def _summary_after_data(buf, start: int, size: int, summary: _Summary) -> None:
    """A damaged footer: the summary section starts right after DataEnd."""
    s2 = _Summary()
    _parse_summary(buf, start, size, s2)
    if s2.channels or s2.stats:
        summary.schemas, summary.channels = s2.schemas, s2.channels
        summary.chunk_indexes, summary.stats = s2.chunk_indexes, s2.stats
        summary.start = start
        summary.problem = (summary.problem or 'footer damaged') + (
            '; the summary was found after the data section'
        )


def _on_bad_chunk(buf, pos, reason, limit, footer, index, by_offset, sc, rep) -> Optional[int]:
    """A chunk at ``pos`` that is not intact: count it lost (or, at the cut end of a truncated
    file, note the truncation) and return where reading goes on (None: stop)."""
    lost = _lost_chunk(buf, rep.chunks, pos, reason, limit, by_offset.get(pos))
    nxt = _resync(buf, pos + 1, limit, index)
    cut = footer is None and ('past the end' in reason or 'cut off' in reason)
    if nxt is None and cut:
        rep.chunks -= 1
        _truncated(rep, sc, f'the file ends inside chunk {rep.chunks + 1} (byte {pos})')
        if lost.start_ns is not None:
            rep.lost_tail = lost
        return None
    rep.bad_chunks += 1
    rep.lost.append(lost)
    _log.info('chunk %d at byte %d lost: %s', lost.index, pos, reason)
    if nxt is None and lost.after is not None:
        return lost.after  # go on behind it (message indexes, DataEnd, the summary)
    return nxt


def _resync(buf, start: int, limit: int, index: List[ChunkIndex]) -> Optional[int]:
    """Where reading goes on after damage: the next chunk the index names (checked), or the next
    intact chunk found by scanning up to there."""
    nxt_idx = next((ci.offset for ci in index if ci.offset >= start), None)
    stop = nxt_idx if nxt_idx is not None else limit
    found = _scan_for_chunk(buf, start, stop, limit)
    return found if found is not None else nxt_idx


def _lost_chunk(buf, no, pos, reason, limit, ci: Optional[ChunkIndex]) -> LostChunk:
    """What is known of a lost chunk: its time range (chunk index, else its own header) and its
    messages by channel (the message index records after it, found by the index or, when its
    record length is intact, right behind it)."""
    lost = LostChunk(no, pos, reason)
    if ci is not None:
        lost.start_ns, lost.end_ns = ci.start_ns, ci.end_ns
        counts = _message_index_counts(buf, ci, limit)
        if counts is not None:
            lost.messages = {f'#{k}': v for k, v in counts.items()}
        return lost
    try:
        c = _Cursor(buf, pos + 9, min(pos + 25, limit))
        t0, t1 = c.u64(), c.u64()
        if t0 <= t1:
            lost.start_ns, lost.end_ns = t0, t1
        (length,) = struct.unpack_from('<Q', buf, pos + 1)
    except (_Bad, struct.error):
        return lost
    p = pos + 9 + length
    if p > limit:
        return lost
    counts: Dict[str, int] = {}
    while p < limit and buf[p] == OP_MESSAGE_INDEX:
        try:
            op, cs, ce = _record_at(buf, p, limit)
            c = _Cursor(buf, cs, ce)
            cid, n = c.u16(), c.u32()
        except (_Bad, struct.error):
            break
        if n % 16 or cs + 6 + n != ce:
            break
        counts[f'#{cid}'] = n // 16
        p = ce
    if counts or (p < limit and buf[p] in (OP_CHUNK, OP_DATA_END)):
        lost.after = p  # the length field held: reading may go on here
    if counts:
        lost.messages = counts
    return lost


def _message_index_counts(buf, ci: ChunkIndex, limit: int) -> Optional[Dict[int, int]]:
    out = {}
    for cid, off in ci.message_index_offsets.items():
        try:
            op, cs, ce = _record_at(buf, off, limit)
            c = _Cursor(buf, cs, ce)
            if op != OP_MESSAGE_INDEX or c.u16() != cid:
                return None
            n = c.u32()
            if n % 16:
                return None
            out[cid] = n // 16
        except (_Bad, struct.error):
            return None
    return out


def _last_time(sc: _Scan) -> Optional[int]:
    return sc.max_ns


def _kept_messages(buf, sc: _Scan, limit: int) -> Iterator[Tuple[int, int, int, int, bytes]]:
    """(channel id, sequence, log time, publish time, data) of the kept messages, in file
    order, read again from the file (each kept chunk decompressed once more)."""
    for kind, a, b in sc.kept:
        if kind == 'chunk':
            _h, recs, _note = _read_chunk(buf, a, limit, indexed=b)
            for rop, r in recs:
                if rop == OP_MESSAGE:
                    yield r
        else:
            c = _Cursor(buf, a, b)
            cid, seq, log_t, pub_t = c.u16(), c.u32(), c.u64(), c.u64()
            yield cid, seq, log_t, pub_t, bytes(buf[c.pos : b])


def _channels(sc: _Scan) -> Dict[int, Channel]:
    chans = dict(sc.summary.channels)
    chans.update(sc.channels)
    return chans


def _name_lost(sc: _Scan, rep: RepairReport) -> None:
    """Lost chunks' message counts by channel id -> by topic."""
    chans = _channels(sc)
    for lost in rep.lost:
        if lost.messages:
            lost.messages = {
                (chans[int(k[1:])].topic if int(k[1:]) in chans else k): v
                for k, v in lost.messages.items()
            }


def _expected(sc: _Scan, info: Dict[str, Any], rep: RepairReport) -> Optional[Dict[str, int]]:
    s = sc.summary
    chans = _channels(sc)
    if s.stats is not None and s.stats.channel_message_counts:
        exp: Dict[str, int] = {}
        for cid, n in s.stats.channel_message_counts.items():
            t = chans[cid].topic if cid in chans else f'#{cid}'
            exp[t] = exp.get(t, 0) + n
        rep.expected, rep.expected_from = exp, 'the summary statistics'
        rep.start_ns = s.stats.start_ns
    elif info.get('topics_with_message_count'):
        exp = {}
        for t in info['topics_with_message_count']:
            try:
                exp[str(t['topic_metadata']['name'])] = int(t['message_count'])
            except (KeyError, TypeError, ValueError):
                exp = {}
                break
        if exp:
            rep.expected, rep.expected_from = exp, 'metadata.yaml'
    if rep.start_ns is None:
        try:
            rep.start_ns = int(info['starting_time']['nanoseconds_since_epoch'])
        except (KeyError, TypeError, ValueError):
            rep.start_ns = sc.min_ns
    if s.start is not None or s.channels:
        used = []
        if any(cid not in sc.channels for cid in s.channels):
            used.append('schemas/channels of lost chunks')
        if s.chunk_indexes and rep.lost:
            used.append('chunk index to resync')
        rep.summary = ('used: ' + ', '.join(used) if used else 'intact') + (
            f' ({s.problem})' if s.problem else ''
        )
    elif s.problem:
        rep.summary = f'none ({s.problem})'
    return rep.expected


def _write(out, overwrite, buf, sc: _Scan, info, rep: RepairReport, src_file, expected) -> None:
    from bev_energy_model.bag.writer import BagWriter

    chans = _channels(sc)
    schemas = dict(sc.summary.schemas)
    schemas.update(sc.schemas)
    custom = info.get('custom_data') if isinstance(info.get('custom_data'), dict) else {}
    custom = {str(k): str(v) for k, v in custom.items()}
    custom['repaired_from'] = str(src_file)
    writer = BagWriter(out, overwrite=overwrite, custom_data=custom)
    topic_of: Dict[int, Optional[str]] = {}
    try:
        for cid, seq, log_t, pub_t, data in _kept_messages(buf, sc, sc.limit):
            name = topic_of.get(cid, '')
            if name == '':
                name = None
                ch = chans.get(cid)
                if ch is not None:
                    s = schemas.get(ch.schema_id)
                    if s is not None:
                        name = ch.topic
                        if name not in writer.topics:
                            writer.add_topic(
                                ch.topic,
                                s.name,
                                qos_profiles=qosmod.parse(ch.metadata.get('offered_qos_profiles')),
                                type_hash=ch.metadata.get('topic_type_hash', ''),
                                msgdef=s.data.decode('utf-8', 'replace'),
                                schema_encoding=s.encoding or 'ros2msg',
                            )
                topic_of[cid] = name
            if name is None:
                rep.orphans += 1
                continue
            writer.write(name, data, log_t, pub_t, sequence=seq)
            rep.kept += 1
            rep.kept_by_topic[name] = rep.kept_by_topic.get(name, 0) + 1
    finally:
        writer.close()
