"""Drive cycles: loading (shipped EPA schedules or a CSV file), validation, resampling.

CSV format: a header line, then ``time_s,speed_mps[,grade]`` rows.  The optional third
column is the road grade **in radians** (positive = uphill); its header may be ``grade_rad``
or ``grade``.  An optional column ``aux_power_w`` (auxiliary load in W) is also accepted.
Blank lines and lines starting with ``#`` are ignored; a UTF-8 byte-order mark is skipped.
Cells are ASCII decimal numbers (``12``, ``-0.5``, ``1e3``; not ``1_0``, non-ASCII digits or
hex).  The rows must obey the model's input rules (``core/inputs.py``, the same the model node
applies: finite values, strictly increasing time with steps of at least 1 us, speed in
[0, 70] m/s, |grade| <= 0.35 rad, aux power in [0, 100] kW, |dv/dt| <= 15 m/s^2) and there must
be at least 2 of them; otherwise :class:`CycleError` names the file and the line.  A path that
is a directory or a FIFO is refused as such (never opened); a file above
:data:`MAX_CSV_BYTES` or with more than ``MAX_SAMPLES`` rows is refused before it is parsed.
:func:`resample` and :func:`repeat` estimate the size first and refuse a result above
``MAX_SAMPLES`` (core.inputs) before allocating it.

Shipped cycles (1 Hz, US EPA, 40 CFR 86 App. I, as distributed with NREL FASTSim):
``udds``, ``hwfet``, ``us06``.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
import hashlib
import math
from pathlib import Path
import threading
from typing import List, Optional, Union

import numpy as np

from .files import read_input_bytes
from .inputs import (
    DEFAULT_LIMITS,
    MAX_SAMPLES,
    InputError,
    check_arrays,
    check_size,
    estimate_samples,
    parse_number,
)

__all__ = [
    'DriveCycle',
    'CycleError',
    'load_cycle',
    'list_cycles',
    'resample',
    'repeat',
    'prepare',
    'CYCLE_DIR',
]

CYCLE_DIR = Path(__file__).resolve().parent.parent / 'data' / 'cycles'


class CycleError(ValueError):
    """A drive cycle file or array is invalid."""


@dataclass(frozen=True, eq=False)
class DriveCycle:
    """A speed trace (time [s], speed [m/s], optional grade [rad] and auxiliary power [W])."""

    name: str
    time_s: np.ndarray
    speed_mps: np.ndarray
    grade_rad: Optional[np.ndarray] = None
    aux_power_w: Optional[np.ndarray] = None

    def __len__(self) -> int:
        return int(self.time_s.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def distance_m(self) -> float:
        v = self.speed_mps
        return float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(self.time_s)))


def list_cycles() -> List[str]:
    return sorted(p.stem for p in CYCLE_DIR.glob('*.csv'))


#: a CSV cycle file larger than this is refused before it is read [bytes] (MAX_SAMPLES rows of
#: ~100 characters)
MAX_CSV_BYTES = 100 * MAX_SAMPLES

_HINTS = {
    'speed_too_high': ' (the speed column is in m/s, not km/h)',
    'grade_too_large': ' (the grade column is in radians)',
}


def _validate_arrays(where: str, t, v, g=None, a=None, lines=None) -> None:
    """The model's input rules (core.inputs, DEFAULT_LIMITS) on a whole cycle; CycleError naming
    the line (or row) of the first sample that breaks one."""
    n = len(t)
    if n < 2:
        raise CycleError(f'{where}: a drive cycle needs at least 2 rows, got {n}')
    try:
        check_arrays(DEFAULT_LIMITS, t, v, g, a)
    except InputError as exc:
        k = exc.index
        loc = f'{where}: line {lines[k]}' if lines is not None else f'{where}: row {k}'
        detail = exc.detail
        if exc.reason == 'stamp_not_increasing':
            detail = f'time_s must be strictly increasing ({t[k]!r} after {t[k - 1]!r})'
        elif exc.reason in ('accel_too_large', 'dt_too_small'):
            prev = f'line {lines[k - 1]}' if lines is not None else f'row {k - 1}'
            detail = f'{detail} (from {prev})'
        raise CycleError(f'{loc}: {detail}{_HINTS.get(exc.reason, "")}') from None


def make_cycle(name: str, time_s, speed_mps, grade_rad=None, aux_power_w=None) -> DriveCycle:
    """Validated :class:`DriveCycle` from arrays (the rules of core.inputs)."""
    t = np.asarray(time_s, dtype=float)
    v = np.asarray(speed_mps, dtype=float)
    g = (
        None
        if grade_rad is None
        else np.broadcast_to(np.asarray(grade_rad, float), t.shape).copy()
    )
    a = (
        None
        if aux_power_w is None
        else np.broadcast_to(np.asarray(aux_power_w, float), t.shape).copy()
    )
    if t.ndim != 1 or v.shape != t.shape:
        raise CycleError(f'{name}: time_s and speed_mps must be 1-D arrays of equal length')
    _validate_arrays(name, t, v, g, a)
    return DriveCycle(name, t, v, g, a)


_COLUMNS = {
    'time_s': 't',
    'speed_mps': 'v',
    'grade_rad': 'g',
    'grade': 'g',
    'aux_power_w': 'a',
}


def _parse(p: Path, data: bytes):
    """(columns, values per column, line numbers) of a cycle CSV's bytes."""
    if data.startswith(b'\xef\xbb\xbf'):  # a UTF-8 byte-order mark (Excel's 'CSV UTF-8')
        data = data[3:]
    header = None
    cols = {}
    vals: List[List[float]] = []
    lines: List[int] = []
    number = parse_number
    for lineno, braw in enumerate(data.splitlines(), start=1):
        try:
            raw = braw.decode('utf-8')
        except UnicodeDecodeError as exc:
            raise CycleError(
                f'{p}: line {lineno}: not UTF-8 text (byte {exc.start} of the line): '
                'not a CSV file'
            ) from None
        line = raw.strip()
        if not line or line.startswith('#'):
            continue
        parts = [x.strip() for x in line.split(',')]
        if header is None:
            header = [h.lower() for h in parts]
            for i, h in enumerate(header):
                key = _COLUMNS.get(h)
                if key is None:
                    raise CycleError(
                        f'{p}: line {lineno}: unknown column {parts[i]!r} (expected '
                        f'time_s, speed_mps and optionally grade_rad (or grade, in rad), '
                        f'aux_power_w)'
                    )
                if key in cols:
                    raise CycleError(f"{p}: line {lineno}: duplicate column '{parts[i]}'")
                cols[key] = i
            if 't' not in cols or 'v' not in cols:
                raise CycleError(
                    f"{p}: line {lineno}: header must contain time_s and speed_mps, got '{line}'"
                )
            vals = [[] for _ in header]
            continue
        if len(parts) != len(header):
            raise CycleError(
                f'{p}: line {lineno}: expected {len(header)} values, got {len(parts)}'
            )
        for i, x in enumerate(parts):
            y = number(x)
            if y is None:
                raise CycleError(
                    f'{p}: line {lineno}: not a number in {line[:80]!r} (cell {x[:40]!r}: '
                    'ASCII digits with an optional sign, point and exponent)'
                )
            vals[i].append(y)
        lines.append(lineno)
        if len(lines) > MAX_SAMPLES:
            raise CycleError(
                f'{p}: line {lineno}: more than {MAX_SAMPLES:,} rows (the limit of one run)'
            )
    if header is None:
        raise CycleError(f'{p}: empty file (expected a header time_s,speed_mps[,grade_rad])')
    return cols, vals, lines


def load_cycle(name_or_path: Union[str, Path]) -> DriveCycle:
    """A shipped cycle by name (``udds``, ``hwfet``, ``us06``) or a CSV file by path."""
    s = str(name_or_path)
    p = Path(s)
    if p.suffix.lower() != '.csv' and '/' not in s and '\\' not in s:
        cand = CYCLE_DIR / f'{s.lower()}.csv'
        if not cand.is_file():
            raise CycleError(
                f"unknown drive cycle '{s}' (shipped: {', '.join(list_cycles())}; "
                f'or give a path to a .csv file)'
            )
        p = cand
        name = s.lower()
    else:
        name = p.stem
    data = read_input_bytes(p, 'drive cycle file', MAX_CSV_BYTES, CycleError)
    key = (str(p.resolve()), name, hashlib.sha256(data).digest())
    with _cache_lock:
        hit = _cache.get(key)
        if hit is not None:
            _cache.move_to_end(key)
            return hit
    cols, vals, lines = _parse(p, data)

    def col(key):
        if key not in cols:
            return None
        x = np.asarray(vals[cols[key]], dtype=float)
        x.flags.writeable = False  # shared through the cache
        return x

    t, v, g, a = col('t'), col('v'), col('g'), col('a')
    _validate_arrays(str(p), t, v, g, a, lines)
    cyc = DriveCycle(name, t, v, g, a)
    with _cache_lock:
        _cache[key] = cyc
        while len(_cache) > _CACHE_SIZE:
            _cache.popitem(last=False)
    return cyc


# Parsed cycles by (resolved path, name, SHA-256 of the bytes): one `bev run` loads its cycle in
# three places (the command's check, the player's parameter check, the player); a 10^6-row file
# parses in ~2 s, hashing it takes ~20 ms.  The arrays of a cached cycle are read-only.
_CACHE_SIZE = 8
_cache: OrderedDict = OrderedDict()
_cache_lock = threading.Lock()


def _check_size(cycle: DriveCycle, n: float, how: str) -> None:
    try:
        check_size(n, f'{cycle.name} ({len(cycle)} rows over {cycle.duration_s:.6g} s) {how}')
    except InputError as exc:
        raise CycleError(str(exc)) from None


def resample(cycle: DriveCycle, rate_hz: float) -> DriveCycle:
    """Linear interpolation onto a uniform grid t0, t0 + 1/rate, ... (<= t_end; t_end kept)."""
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise CycleError(f'{cycle.name}: rate_hz must be > 0, got {rate_hz!r}')
    t0 = float(cycle.time_s[0])
    t1 = float(cycle.time_s[-1])
    _check_size(cycle, estimate_samples(t1 - t0, rate_hz, len(cycle)), f'at {rate_hz:g} Hz')
    n = int(math.floor((t1 - t0) * rate_hz + 1e-9))
    t = t0 + np.arange(n + 1) / rate_hz
    if t1 - t[-1] > 1e-9:
        t = np.append(t, t1)
    else:
        t[-1] = t1
    v = np.interp(t, cycle.time_s, cycle.speed_mps)
    g = None if cycle.grade_rad is None else np.interp(t, cycle.time_s, cycle.grade_rad)
    a = None if cycle.aux_power_w is None else np.interp(t, cycle.time_s, cycle.aux_power_w)
    return DriveCycle(f'{cycle.name}@{rate_hz:g}Hz', t, v, g, a)


def repeat(cycle: DriveCycle, n: int) -> DriveCycle:
    """``n`` back-to-back copies; time continues (each copy's first sample is shifted by the
    previous copy's end time plus the cycle's first sample interval, so times stay strictly
    increasing)."""
    n = int(n)
    if n < 1:
        raise CycleError(f'{cycle.name}: repeat count must be >= 1, got {n}')
    if n == 1:
        return cycle
    _check_size(cycle, float(len(cycle)) * n, f'{n} times')
    t = cycle.time_s - cycle.time_s[0]
    step = float(t[1] - t[0])
    period = float(t[-1]) + step
    ts = np.concatenate([t + k * period for k in range(n)]) + cycle.time_s[0]

    def rep(x):
        return None if x is None else np.tile(x, n)

    return DriveCycle(
        f'{cycle.name}x{n}', ts, rep(cycle.speed_mps), rep(cycle.grade_rad), rep(cycle.aux_power_w)
    )


def prepare(name_or_path: Union[str, Path], rate_hz: float = 0.0, n: int = 1) -> DriveCycle:
    """The cycle as the cycle player plays it: loaded, resampled to ``rate_hz`` (0: the file's
    own samples), ``n`` copies back to back; the size is checked before each step allocates."""
    cyc = load_cycle(name_or_path)
    if rate_hz:
        cyc = resample(cyc, rate_hz)
    return repeat(cyc, n)
