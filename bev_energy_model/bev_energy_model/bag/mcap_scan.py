"""A bounded MCAP byte parser for damaged files (no mcap library: it trusts lengths): records,
chunks (decompression, CRC), the summary and the footer, each read with every bound checked so
that a damaged length can neither read past a record nor stop the walk.  Used by
:mod:`.repair`, which decides what to keep; the repair procedure is described there."""

from __future__ import annotations

from dataclasses import dataclass, field
import struct
from typing import Any, Dict, List, Optional, Tuple
import zlib

from bev_energy_model.bag.reader import MCAP_MAGIC

# MCAP opcodes
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX = 7, 8, 9, 10
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 11, 12, 13, 14, 15
_SUMMARY_OPS = {OP_CHUNK_INDEX, OP_ATTACHMENT_INDEX, OP_STATISTICS, OP_METADATA_INDEX}
_SUMMARY_OPS |= {OP_SUMMARY_OFFSET}
_KNOWN_OPS = set(range(1, 16))
_COMPRESSIONS = ('', 'zstd', 'lz4')
#: a chunk that says it decompresses to more than this is damaged (the writer's are 1 MiB)
MAX_CHUNK_BYTES = 1 << 30
_FOOTER_LEN = 1 + 8 + 20  # opcode, length, (summary_start, summary_offset_start, summary_crc)


class _Bad(Exception):
    """A record that does not parse (reason in the text)."""


# -- records ------------------------------------------------------------------------------------
@dataclass
class Schema:
    """An MCAP schema record."""

    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    """An MCAP channel record."""

    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: Dict[str, str]


@dataclass
class ChunkIndex:
    """An MCAP chunk index record (the fields repair uses)."""

    start_ns: int
    end_ns: int
    offset: int
    length: int
    message_index_offsets: Dict[int, int]
    message_index_length: int


@dataclass
class Statistics:
    """An MCAP statistics record (the fields repair uses)."""

    message_count: int
    chunk_count: int
    start_ns: int
    end_ns: int
    channel_message_counts: Dict[int, int]


class _Cursor:
    """Bounded little-endian reads over ``buf[pos:end]``; _Bad past ``end``."""

    __slots__ = ('buf', 'pos', 'end')

    def __init__(self, buf, pos: int, end: int):
        self.buf, self.pos, self.end = buf, pos, end

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > self.end:
            raise _Bad(f'field of {n} bytes runs past the record')
        b = self.buf[self.pos : self.pos + n]
        self.pos += n
        return bytes(b)

    def u8(self) -> int:
        return self.take(1)[0]

    def u16(self) -> int:
        return struct.unpack('<H', self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack('<I', self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack('<Q', self.take(8))[0]

    def string(self) -> str:
        n = self.u32()
        try:
            return self.take(n).decode('utf-8')
        except UnicodeDecodeError:
            raise _Bad('string is not UTF-8') from None

    def bytes32(self) -> bytes:
        return self.take(self.u32())

    def str_map(self) -> Dict[str, str]:
        n = self.u32()
        sub = _Cursor(self.buf, self.pos, self.pos + n)
        if sub.end > self.end:
            raise _Bad('map runs past the record')
        out = {}
        while sub.pos < sub.end:
            k = sub.string()
            out[k] = sub.string()
        self.pos = sub.end
        return out

    def int_map(self, kfmt: str, vfmt: str) -> Dict[int, int]:
        n = self.u32()
        size = struct.calcsize('<' + kfmt + vfmt)
        if n % size or self.pos + n > self.end:
            raise _Bad('map of the wrong size')
        raw = self.take(n)
        return {k: v for k, v in struct.iter_unpack('<' + kfmt + vfmt, raw)}


def _schema(c: _Cursor) -> Schema:
    return Schema(c.u16(), c.string(), c.string(), c.bytes32())


def _channel(c: _Cursor) -> Channel:
    return Channel(c.u16(), c.u16(), c.string(), c.string(), c.str_map())


def _record_at(buf, pos: int, limit: int) -> Tuple[int, int, int]:
    """(opcode, content start, content end) of the record at ``pos``; _Bad when its header does
    not fit or its stated length runs past ``limit``."""
    if pos + 9 > limit:
        raise _Bad('record header cut off')
    op = buf[pos]
    (length,) = struct.unpack_from('<Q', buf, pos + 1)
    if op not in _KNOWN_OPS:
        raise _Bad(f'unknown opcode 0x{op:02x}')
    if pos + 9 + length > limit:
        raise _Bad(f'record (opcode 0x{op:02x}) of {length} bytes runs past the end')
    return op, pos + 9, pos + 9 + length


# -- chunks -------------------------------------------------------------------------------------
@dataclass
class _ChunkHead:
    start_ns: int
    end_ns: int
    uncompressed_size: int
    crc: int
    compression: str
    data_start: int
    data_len: int

    @property
    def end(self) -> int:
        return self.data_start + self.data_len


def _chunk_head(buf, content: int, limit: int, check_len: bool = True) -> _ChunkHead:
    c = _Cursor(buf, content, limit)
    start, end, usize, crc = c.u64(), c.u64(), c.u64(), c.u32()
    n = c.u32()
    if n > 16:
        raise _Bad('compression name of a damaged length')
    comp = c.take(n).decode('ascii', 'replace')
    if comp not in _COMPRESSIONS:
        raise _Bad(f'unknown compression {comp!r}')
    dlen = c.u64()
    if check_len and dlen > limit - c.pos:
        raise _Bad('chunk data runs past the end of the file')
    if usize > MAX_CHUNK_BYTES:
        raise _Bad(f'uncompressed size {usize} is not plausible')
    return _ChunkHead(start, end, usize, crc, comp, c.pos, dlen)


def _decompress(h: _ChunkHead, data: bytes) -> bytes:
    """The chunk's records; _Bad unless the data is exactly one complete frame of the stated
    uncompressed size (bytes after the frame mean the extent is wrong)."""
    if h.compression == '':
        out = data
    elif h.compression == 'zstd':
        import zstandard

        try:
            size = zstandard.frame_content_size(data)
            if size >= 0 and size != h.uncompressed_size:
                raise _Bad(f'zstd frame of {size} bytes, not {h.uncompressed_size}')
            if size < 0:  # no size in the frame: bounded, without the trailing-bytes check
                dctx = zstandard.ZstdDecompressor()
                out = dctx.decompress(data, max_output_size=h.uncompressed_size)
                complete, rest = True, b''
            else:
                d = zstandard.ZstdDecompressor().decompressobj()
                out = d.decompress(data)
                complete, rest = d.eof, d.unused_data
        except zstandard.ZstdError as exc:
            raise _Bad(f'zstd: {exc}') from None
        if not complete or rest:
            raise _Bad('zstd frame incomplete or followed by other bytes')
    else:
        import lz4.frame

        try:
            d = lz4.frame.LZ4FrameDecompressor()
            out = d.decompress(data, max_length=h.uncompressed_size + 1)
            complete, rest = d.eof, d.unused_data
        except RuntimeError as exc:
            raise _Bad(f'lz4: {exc}') from None
        if not complete or rest:
            raise _Bad('lz4 frame incomplete or followed by other bytes')
    if len(out) != h.uncompressed_size:
        raise _Bad(f'decompresses to {len(out)} bytes, not {h.uncompressed_size}')
    return out


def _chunk_records(data: bytes) -> List[Tuple[int, Any]]:
    """The schemas, channels and messages of a chunk's uncompressed records, all or _Bad."""
    out: List[Tuple[int, Any]] = []
    pos, end = 0, len(data)
    while pos < end:
        op, cs, ce = _record_at(data, pos, end)
        c = _Cursor(data, cs, ce)
        if op == OP_SCHEMA:
            out.append((op, _schema(c)))
        elif op == OP_CHANNEL:
            out.append((op, _channel(c)))
        elif op == OP_MESSAGE:
            cid, seq, log_t, pub_t = c.u16(), c.u32(), c.u64(), c.u64()
            out.append((op, (cid, seq, log_t, pub_t, bytes(data[c.pos : ce]))))
        else:
            raise _Bad(f'opcode 0x{op:02x} inside a chunk')
        pos = ce
    return out


def _read_chunk(
    buf, pos: int, limit: int, indexed: bool = False
) -> Tuple[_ChunkHead, List[Tuple[int, Any]], str]:
    """Parse and check the chunk record at ``pos`` -> (head, records, note).  The chunk's extent
    comes from its inner fields; when those fail, from the record's length field.  A length (or
    an opcode, for a chunk the index names: ``indexed``) that disagrees is noted, not fatal, when
    the content passes its CRC.  _Bad when the chunk is not intact."""
    if pos + 9 > limit:
        raise _Bad('chunk record cut off')
    if buf[pos] != OP_CHUNK and not indexed:
        raise _Bad('no chunk record here')
    (length,) = struct.unpack_from('<Q', buf, pos + 1)
    try:
        h = _chunk_head(buf, pos + 9, limit)
        tries = [h]
    except _Bad as exc:
        first: Exception = exc
        tries = []
    else:
        first = None
    outer_end = pos + 9 + length
    if outer_end <= limit and (not tries or tries[0].end != outer_end):
        try:  # the inner data length may be the damaged field: take the outer one
            h2 = _chunk_head(buf, pos + 9, outer_end, check_len=False)
            h2.data_len = outer_end - h2.data_start
            if h2.data_len >= 0:
                tries.append(h2)
        except _Bad:
            pass
    if not tries:
        raise first
    for k, h in enumerate(tries):
        try:
            out = _decompress(h, bytes(buf[h.data_start : h.end]))
            if h.crc and zlib.crc32(out) != h.crc:
                raise _Bad(f'CRC mismatch (stored {h.crc:08x}, computed {zlib.crc32(out):08x})')
            recs = _chunk_records(out)  # without a CRC, a clean parse to the last byte
        except (_Bad, struct.error) as exc:
            first = first or exc
            continue
        notes = []
        if buf[pos] != OP_CHUNK:
            notes.append(f'opcode byte damaged (0x{buf[pos]:02x})')
        if outer_end != h.end:
            notes.append(f'record length field damaged ({length}, content says {h.end - pos - 9})')
        elif k:
            notes.append('data length field damaged (the record length holds)')
        return h, recs, '; '.join(notes)
    raise first


def _plausible_chunk_at(buf, pos: int, limit: int) -> bool:
    """A fully intact chunk starts at ``pos`` (used to resync by scanning)."""
    try:
        h, _, note = _read_chunk(buf, pos, limit)
    except (_Bad, struct.error):
        return False
    return not note and (h.crc != 0 or h.compression != '')


def _scan_for_chunk(buf, start: int, stop: int, limit: int) -> Optional[int]:
    """The offset of the next intact chunk in [start, stop), or None."""
    p = start
    while True:
        p = buf.find(bytes([OP_CHUNK]), p, stop)
        if p < 0:
            return None
        if _plausible_chunk_at(buf, p, limit):
            return p
        p += 1


# -- the summary --------------------------------------------------------------------------------
@dataclass
class _Summary:
    schemas: Dict[int, Schema] = field(default_factory=dict)
    channels: Dict[int, Channel] = field(default_factory=dict)
    chunk_indexes: List[ChunkIndex] = field(default_factory=list)
    stats: Optional[Statistics] = None
    start: Optional[int] = None  # offset of the summary section
    crc_ok: Optional[bool] = None
    problem: str = ''


def _parse_summary(buf, start: int, limit: int, s: _Summary) -> int:
    """Summary records from ``start`` until the footer or the first one that does not parse;
    returns where it stopped."""
    pos = start
    while pos < limit:
        try:
            op, cs, ce = _record_at(buf, pos, limit)
        except _Bad as exc:
            s.problem = s.problem or f'summary record at {pos}: {exc}'
            return pos
        if op == OP_FOOTER:
            return pos
        c = _Cursor(buf, cs, ce)
        try:
            if op == OP_SCHEMA:
                sc = _schema(c)
                s.schemas[sc.id] = sc
            elif op == OP_CHANNEL:
                ch = _channel(c)
                s.channels[ch.id] = ch
            elif op == OP_CHUNK_INDEX:
                ci = ChunkIndex(c.u64(), c.u64(), c.u64(), c.u64(), c.int_map('H', 'Q'), c.u64())
                s.chunk_indexes.append(ci)
            elif op == OP_STATISTICS:
                mc = c.u64()
                c.u16(), c.u32(), c.u32(), c.u32()
                cc = c.u32()
                t0, t1 = c.u64(), c.u64()
                s.stats = Statistics(mc, cc, t0, t1, c.int_map('H', 'Q'))
            elif op not in _SUMMARY_OPS | {OP_METADATA}:
                s.problem = s.problem or f'unexpected record 0x{op:02x} in the summary'
                return pos
        except (_Bad, struct.error) as exc:
            s.problem = s.problem or f'summary record 0x{op:02x} at {pos}: {exc}'
        pos = ce
    return pos


def _read_footer_summary(buf, size: int) -> Tuple[_Summary, Optional[int]]:
    """The summary the footer points to -> (summary, offset of the footer or None)."""
    s = _Summary()
    if size < 2 * len(MCAP_MAGIC) + _FOOTER_LEN or buf[size - 8 : size] != MCAP_MAGIC:
        s.problem = 'no footer (the file does not end with the MCAP magic)'
        return s, None
    fpos = size - 8 - _FOOTER_LEN
    if buf[fpos] != OP_FOOTER or struct.unpack_from('<Q', buf, fpos + 1)[0] != 20:
        s.problem = 'footer damaged'
        return s, None
    sstart, _soff, scrc = struct.unpack_from('<QQI', buf, fpos + 9)
    if sstart == 0:
        s.problem = 'the file has no summary'
        return s, fpos
    if not 8 <= sstart < fpos:
        s.problem = f'footer damaged (summary start {sstart})'
        return s, None
    s.start = sstart
    if scrc:
        s.crc_ok = zlib.crc32(buf[sstart : fpos + 9 + 16]) == scrc
        if not s.crc_ok:
            s.problem = 'summary CRC mismatch'
    _parse_summary(buf, sstart, fpos, s)
    return s, fpos
