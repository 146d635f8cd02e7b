"""What ``bev bag repair`` reports (:class:`RepairReport`, with each :class:`LostChunk`): moved
out of :mod:`.repair` unchanged (that module re-exports both)."""

from __future__ import annotations

from dataclasses import dataclass, field
import datetime as _dt
from pathlib import Path
from typing import Dict, List, Optional

__all__ = ['LostChunk', 'RepairReport']


@dataclass
class LostChunk:
    """A chunk that could not be kept: its number (1-based, file order), offset, why, its
    log-time range [ns] and messages by topic when known (else None)."""

    index: int
    offset: int
    reason: str
    start_ns: Optional[int] = None
    end_ns: Optional[int] = None
    messages: Optional[Dict[str, int]] = None
    after: Optional[int] = field(default=None, repr=False)  # where the records behind it start


@dataclass
class RepairReport:
    """What :func:`repair_bag` did.  ``kept`` messages from ``chunks - bad_chunks`` chunks;
    ``lost`` chunks; ``truncated``: the file ends inside a record (``stop_reason``, the last
    ``tail_start_ns`` log time after which nothing was kept); ``expected``: messages by topic the
    summary statistics (else metadata.yaml) say the bag held (None: unknown)."""

    kept: int = 0
    chunks: int = 0
    bad_chunks: int = 0
    truncated: bool = False
    stop_reason: str = ''
    out_path: Optional[Path] = None
    lost: List[LostChunk] = field(default_factory=list)
    kept_by_topic: Dict[str, int] = field(default_factory=dict)
    expected: Optional[Dict[str, int]] = None
    expected_from: str = ''
    summary: str = ''  # how the summary was used
    data_crc: Optional[bool] = None  # DataEnd CRC: True ok, False mismatch, None not present
    orphans: int = 0  # messages whose channel is named nowhere
    notes: List[str] = field(default_factory=list)
    start_ns: Optional[int] = None
    tail_after_ns: Optional[int] = None
    lost_tail: Optional[LostChunk] = None  # the chunk the file ends in, when its head survived

    @property
    def lost_messages(self) -> Optional[int]:
        if self.expected is None:
            return None
        return max(0, sum(self.expected.values()) - self.kept)

    @property
    def complete(self) -> bool:
        """Everything the file held was kept (no lost chunk, no truncation, counts agree)."""
        return (
            not self.lost
            and not self.truncated
            and not self.orphans
            and (self.lost_messages in (None, 0))
        )

    def _t(self, ns: Optional[int]) -> str:
        if ns is None:
            return '?'
        rel = '' if self.start_ns is None else f'+{(ns - self.start_ns) * 1e-9:.1f} s, '
        when = _dt.datetime.fromtimestamp(ns * 1e-9, _dt.UTC)
        return f'{rel}{when.strftime("%Y-%m-%d %H:%M:%S.%f")[:-3]} UTC'

    def lines(self) -> List[str]:
        """The report as text lines (what ``bev bag repair`` prints)."""
        exp = self.lost_messages
        total = '' if self.expected is None else f' of {sum(self.expected.values())}'
        out = [
            f'kept {self.kept}{total} messages from {self.chunks - self.bad_chunks} of '
            f'{self.chunks} chunks'
            + (f'; {exp} lost' if exp else '')
            + (f' ({self.expected_from})' if self.expected is not None else '')
        ]
        for c in self.lost:
            msgs = (
                ', '.join(f'{t} {n}' for t, n in sorted(c.messages.items()))
                if c.messages
                else 'messages unknown'
            )
            out.append(
                f'  lost chunk {c.index} at byte {c.offset}: {c.reason}; log time '
                f'{self._t(c.start_ns)} .. {self._t(c.end_ns)}; {msgs}'
            )
        if self.truncated:
            out.append(
                f'  the file ends early ({self.stop_reason}); nothing kept after '
                f'{self._t(self.tail_after_ns)}'
            )
        if self.orphans:
            out.append(
                f'  {self.orphans} messages dropped: their channel was in a lost chunk and no '
                'summary names it'
            )
        counted = sum(sum(c.messages.values()) for c in self.lost if c.messages)
        if self.expected is not None and self.lost_messages and counted != self.lost_messages:
            by = {
                t: n - self.kept_by_topic.get(t, 0)
                for t, n in self.expected.items()
                if n > self.kept_by_topic.get(t, 0)
            }
            out.append('  lost by topic: ' + ', '.join(f'{t} {n}' for t, n in sorted(by.items())))
        if self.summary:
            out.append(f'  summary: {self.summary}')
        if self.data_crc is False and not self.lost:
            out.append(
                '  data-section CRC mismatch: damage outside the chunks (message indexes or '
                'other records, not needed to recover the messages)'
            )
        out.extend(f'  {n}' for n in self.notes)
        if self.complete:
            out.append('  nothing was lost: every chunk was intact')
        return out
