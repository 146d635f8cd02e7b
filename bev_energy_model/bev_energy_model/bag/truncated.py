"""Finish, in place, an MCAP file whose data section was cut at a record boundary.

When writing a bag fails (the disk is full, a quota, an I/O error) the writer truncates its file
back to the end of the last record it wrote completely (see ``BagWriter``): what remains is a
valid MCAP data section (magic, header, chunks with their message indexes).  This module appends
what a finished file has after that: a ``rosbag2`` metadata record, the data end, a summary
(schemas, channels, statistics, chunk indexes, metadata index, summary offsets) and the footer.
It needs only the space of those records (a few KiB), never a copy of the data, and it takes
the chunk indexes and message counts from the file itself, so that they say exactly what the
file holds.

Only the record headers are read: a chunk's compressed records are skipped, the message index
records after it give its messages per channel (16 bytes an entry).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import os
import struct
from typing import Dict, List, Sequence, Tuple
import zlib

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b'\x89MCAP0\r\n'


class TruncatedFileError(Exception):
    """The data section is not what a cut at a record boundary leaves."""


@dataclass
class DataSection:
    """What a scan of the data section found: chunk indexes, messages per channel, log time
    range (ns; None without messages), the offset where the next record goes."""

    chunk_indexes: List[ChunkIndex] = field(default_factory=list)
    counts: Dict[int, int] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    end_offset: int = 0

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


def scan(fd: int, end: int) -> DataSection:
    """Walk the records of the file ``fd`` from its header to ``end`` (a record boundary)."""
    head = os.pread(fd, len(MAGIC), 0)
    if head != MAGIC:
        raise TruncatedFileError('not an MCAP file')
    out = DataSection()
    pos = len(MAGIC)
    last: ChunkIndex | None = None
    while pos < end:
        hdr = os.pread(fd, 9, pos)
        if len(hdr) < 9:
            raise TruncatedFileError(f'record header cut at offset {pos}')
        opcode, length = struct.unpack('<BQ', hdr)
        body = pos + 9
        if body + length > end:
            raise TruncatedFileError(f'record at offset {pos} runs past {end}')
        if opcode == Opcode.CHUNK:
            # start, end, uncompressed size, uncompressed crc, compression, records length
            fixed = os.pread(fd, 8 + 8 + 8 + 4 + 4, body)
            t0, t1, usize, _crc, clen = struct.unpack('<QQQII', fixed)
            comp = os.pread(fd, clen, body + 32).decode('utf-8')
            (rlen,) = struct.unpack('<Q', os.pread(fd, 8, body + 32 + clen))
            last = ChunkIndex(
                message_start_time=t0,
                message_end_time=t1,
                chunk_start_offset=pos,
                chunk_length=9 + length,
                message_index_offsets={},
                message_index_length=0,
                compression=comp,
                compressed_size=rlen,
                uncompressed_size=usize,
            )
            out.chunk_indexes.append(last)
            if not out.chunk_indexes[:-1]:
                out.start_ns, out.end_ns = t0, t1
            else:
                out.start_ns, out.end_ns = min(out.start_ns, t0), max(out.end_ns, t1)
        elif opcode == Opcode.MESSAGE_INDEX:
            if last is None:
                raise TruncatedFileError(f'message index without a chunk at offset {pos}')
            channel_id, nbytes = struct.unpack('<HI', os.pread(fd, 6, body))
            last.message_index_offsets[channel_id] = pos
            last.message_index_length = (
                pos + 9 + length - (last.chunk_start_offset + last.chunk_length)
            )
            out.counts[channel_id] = out.counts.get(channel_id, 0) + nbytes // 16
        elif opcode in (Opcode.DATA_END, Opcode.FOOTER):
            raise TruncatedFileError(f'the file is already finished (record at offset {pos})')
        pos = body + length
    if pos != end:
        raise TruncatedFileError(f'records end at {pos}, not at {end}')
    out.end_offset = pos
    return out


def tail(
    end: int,
    data: DataSection,
    schemas: Sequence[Schema],
    channels: Sequence[Channel],
    metadata: Sequence[Tuple[str, Dict[str, str]]] = (),
) -> bytes:
    """The bytes that finish a data section ending at ``end`` (``data``: its scan): metadata
    records, data end, summary, footer, magic."""
    rb = RecordBuilder()
    meta_indexes = []
    for name, values in metadata:
        off = end + rb.count
        Metadata(name=name, metadata=dict(values)).write(rb)
        meta_indexes.append(MetadataIndex(offset=off, length=end + rb.count - off, name=name))
    DataEnd(0).write(rb)
    summary_start = end + rb.count
    sb = RecordBuilder()
    offsets = []

    def group(opcode, records):
        start = sb.count
        for r in records:
            r.write(sb)
        if sb.count > start:
            offsets.append(SummaryOffset(opcode, summary_start + start, sb.count - start))

    group(Opcode.SCHEMA, schemas)
    group(Opcode.CHANNEL, channels)
    counts = {c.id: data.counts.get(c.id, 0) for c in channels}
    group(
        Opcode.STATISTICS,
        [
            Statistics(
                attachment_count=0,
                channel_count=len(channels),
                channel_message_counts=counts,
                chunk_count=len(data.chunk_indexes),
                message_count=data.message_count,
                message_end_time=data.end_ns,
                message_start_time=data.start_ns,
                metadata_count=len(meta_indexes),
                schema_count=len(schemas),
            )
        ],
    )
    group(Opcode.CHUNK_INDEX, data.chunk_indexes)
    group(Opcode.METADATA_INDEX, meta_indexes)
    summary_offset_start = summary_start + sb.count
    for o in offsets:
        o.write(sb)
    summary = sb.end()
    crc = zlib.crc32(summary)
    crc = zlib.crc32(
        struct.pack('<BQQQ', Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start), crc
    )
    Footer(summary_start, summary_offset_start, crc).write(sb)
    return rb.end() + summary + sb.end() + MAGIC


def finish(fd: int, end: int, records: bytes) -> None:
    """Cut the file at ``end`` and write ``records`` (from :func:`tail`) there.  OSError when
    they do not fit; the file is then cut back to ``end`` (still readable front to back)."""
    os.ftruncate(fd, end)
    try:
        view = memoryview(records)
        off = end
        while view:
            n = os.pwrite(fd, view, off)
            view = view[n:]
            off += n
    except OSError:
        os.ftruncate(fd, end)
        raise
