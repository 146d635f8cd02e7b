"""Route plans and the speed profile the model drives along them.

A :class:`RoutePlan` is what a navigation system knows about the road ahead: an ordered list of
:class:`RouteSegment` (length, start/end elevation or a grade, the expected speed, the number of
stops), the typical wait per stop, and the auxiliary-power assumption ("as now" or a power).  The
same plan travels as ``bev_msgs/RoutePlan`` (``RoutePlan.msg`` documents every field) and as a CSV
file (:func:`read_plan_csv` / :func:`write_plan_csv`: ``# key: value`` plan lines, then one
segment a row under a header whose names carry the units).

Expected speed (``speed_mps``) = the segment's length / the time expected on it, stops and waits
included (what a navigation ETA gives, and what ``bev route from-trip`` measures): the profile
keeps every segment's time, so the energy of everything that runs on time (HVAC, the LV network,
the unlogged draw) is the plan's.

From a logged drive (:func:`plan_from_trace`, ``bev route from-trip``): cut into segments of
``segment_m`` of distance; per segment its length, the elevation at both ends (the conditioned
grade of ``core.tum`` integrated along the distance, anchored at the logged start elevation), the
mean speed (length / the time between the two boundary crossings; the first segment starts at
the first sample, the last ends at the last one) and the stops counted in it (the speed falling
below ``stop_speed_mps`` after having exceeded ``go_speed_mps``; the standstill at the end of
the drive is the arrival, not a stop).  Nothing else of the trace: not its speed over time.

The speed profile the model drives along a plan is :mod:`.route_profile` (re-exported here).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
import os
from pathlib import Path
from typing import List, Optional, Sequence, Tuple, Union

import numpy as np

from .route_profile import MAX_SPEED_MPS, ProfileConfig, SpeedProfile, speed_profile

__all__ = [
    'PlanError',
    'RouteSegment',
    'RoutePlan',
    'ProfileConfig',
    'SpeedProfile',
    'plan_from_trace',
    'speed_profile',
    'read_plan_csv',
    'write_plan_csv',
    'plan_to_csv_text',
    'PLAN_CSV_COLUMNS',
    'MAX_SEGMENTS',
    'MAX_SPEED_MPS',
]

PathLike = Union[str, 'os.PathLike[str]']

#: a plan holds at most this many segments (a 2000 km route at 50 m segments)
MAX_SEGMENTS = 40000
#: a segment longer than this is not a segment [m]
MAX_SEGMENT_M = 1.0e6
#: elevations outside this range are not on the earth's roads [m]
ELEVATION_RANGE_M = (-500.0, 9000.0)
#: |grade| above this is not a road [rad] (~ 35 %)
MAX_GRADE_RAD = 0.34

PLAN_CSV_COLUMNS = ('length_m', 'start_elevation_m', 'end_elevation_m', 'speed_mps', 'stops')


class PlanError(ValueError):
    """A plan that cannot be driven as given (the message names the segment and the field)."""


@dataclass(frozen=True)
class RouteSegment:
    """One piece of road.  ``speed_mps``: the expected mean speed over it (length / time on it,
    stops and waits included); ``start_elevation_m``/``end_elevation_m``: the height at both ends
    (NaN both: the height change is ``length_m * sin(grade_rad)``); ``stops``: how many times the
    car comes to a standstill in it (lights, junctions; not the arrival)."""

    length_m: float
    speed_mps: float
    start_elevation_m: float = math.nan
    end_elevation_m: float = math.nan
    grade_rad: float = 0.0
    stops: int = 0

    @property
    def has_elevation(self) -> bool:
        return math.isfinite(self.start_elevation_m) and math.isfinite(self.end_elevation_m)

    @property
    def elevation_change_m(self) -> float:
        if self.has_elevation:
            return self.end_elevation_m - self.start_elevation_m
        return self.length_m * math.sin(self.grade_rad)

    @property
    def grade(self) -> float:
        """The segment's mean road angle [rad] (from the elevations when they are given)."""
        if self.has_elevation:
            s = self.elevation_change_m / self.length_m
            return math.asin(max(-1.0, min(1.0, s)))
        return self.grade_rad

    @property
    def time_s(self) -> float:
        return self.length_m / self.speed_mps

    def problem(self) -> Optional[str]:
        """Why this segment cannot be driven, or None."""
        L, v = self.length_m, self.speed_mps
        if not isinstance(L, (int, float)) or not math.isfinite(L) or L <= 0:
            return f'length_m {L!r} is not a finite length > 0'
        if L > MAX_SEGMENT_M:
            return f'length_m {L:g} is longer than {MAX_SEGMENT_M:g} m'
        if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            return f'speed_mps {v!r} is not a finite speed > 0'
        if v > MAX_SPEED_MPS:
            return f'speed_mps {v:g} is above {MAX_SPEED_MPS:g} m/s'
        if not isinstance(self.stops, int) or isinstance(self.stops, bool) or self.stops < 0:
            return f'stops {self.stops!r} is not a whole number >= 0'
        if self.stops > L / 5.0:
            return f'stops {self.stops} in {L:g} m: more than one stop per 5 m'
        e0, e1 = self.start_elevation_m, self.end_elevation_m
        if math.isfinite(e0) != math.isfinite(e1):
            return 'start_elevation_m and end_elevation_m must be given both or neither'
        if self.has_elevation:
            lo, hi = ELEVATION_RANGE_M
            for name, e in (('start_elevation_m', e0), ('end_elevation_m', e1)):
                if not lo <= e <= hi:
                    return f'{name} {e:g} is outside [{lo:g}, {hi:g}] m'
            if abs(e1 - e0) > L * math.sin(MAX_GRADE_RAD):
                return (
                    f'elevation change {e1 - e0:+g} m over {L:g} m is steeper than '
                    f'{MAX_GRADE_RAD:g} rad'
                )
        elif not (math.isfinite(self.grade_rad) and abs(self.grade_rad) <= MAX_GRADE_RAD):
            return f'grade_rad {self.grade_rad!r} is not finite within +-{MAX_GRADE_RAD:g} rad'
        return None


@dataclass(frozen=True)
class RoutePlan:
    """An ordered route (see the module doc).  ``stop_duration_s``: the wait per stop (None:
    :data:`ProfileConfig.stop_duration_s`); ``aux_power_w``: the auxiliary draw at the battery
    assumed ahead [W] (None: "as now" - what the car draws at the start of the plan, relaxing as
    ``core.forecast.HvacBelief`` says); ``min_arrival_soc``: the SOC the driver wants to arrive
    with at least (None: the estimator's default); ``start_distance_m``: the distance driven
    (since the start of the drive) at which the first segment begins (None: where the car is
    when the plan is stamped)."""

    segments: Tuple[RouteSegment, ...]
    stop_duration_s: Optional[float] = None
    aux_power_w: Optional[float] = None
    min_arrival_soc: Optional[float] = None
    start_distance_m: Optional[float] = None
    plan_id: str = ''

    def __post_init__(self):
        object.__setattr__(self, 'segments', tuple(self.segments))
        # (sums kept: an arrival update asks for the length several times)
        object.__setattr__(self, '_length_m', float(sum(s.length_m for s in self.segments)))

    def __len__(self) -> int:
        return len(self.segments)

    @property
    def length_m(self) -> float:
        return self._length_m

    @property
    def time_s(self) -> float:
        return float(sum(s.time_s for s in self.segments))

    @property
    def stops(self) -> int:
        return int(sum(s.stops for s in self.segments))

    @property
    def elevation_change_m(self) -> float:
        return float(sum(s.elevation_change_m for s in self.segments))

    def boundaries_m(self) -> np.ndarray:
        """Distance along the plan at the start of each segment and at its end (n + 1)."""
        return np.concatenate([[0.0], np.cumsum([s.length_m for s in self.segments])])

    def problems(self) -> List[str]:
        """Every reason the plan cannot be driven (empty: it can)."""
        out = []
        if not self.segments:
            return ['the plan has no segments']
        if len(self.segments) > MAX_SEGMENTS:
            return [f'the plan has {len(self.segments)} segments (at most {MAX_SEGMENTS})']
        for i, s in enumerate(self.segments):
            why = s.problem()
            if why:
                out.append(f'segment {i}: {why}')
                if len(out) >= 5:
                    out.append('...')
                    break
        d = self.stop_duration_s
        if d is not None and not (math.isfinite(d) and 0.0 <= d <= 3600.0):
            out.append(f'stop_duration_s {d!r} is not within [0, 3600] s')
        a = self.aux_power_w
        if a is not None and not (math.isfinite(a) and 0.0 <= a <= 50000.0):
            out.append(f'aux_power_w {a!r} is not within [0, 50000] W')
        m = self.min_arrival_soc
        if m is not None and not (math.isfinite(m) and 0.0 <= m < 1.0):
            out.append(f'min_arrival_soc {m!r} is not within [0, 1)')
        sd = self.start_distance_m
        if sd is not None and not (math.isfinite(sd) and sd >= 0.0):
            out.append(f'start_distance_m {sd!r} is not a finite distance >= 0')
        return out

    def check(self) -> RoutePlan:
        """The plan itself, or :class:`PlanError` with the reasons."""
        p = self.problems()
        if p:
            raise PlanError('; '.join(p))
        return self

    def remaining(self, from_m: float) -> RoutePlan:
        """The part of the plan from ``from_m`` along it to its end (the segment ``from_m`` falls
        in is cut, its stops kept in proportion, rounded)."""
        b = self.boundaries_m()
        if from_m <= 0:
            return self
        i = int(np.searchsorted(b, from_m, side='right')) - 1
        if i >= len(self.segments):
            return replace(self, segments=())
        s = self.segments[i]
        frac = (b[i + 1] - from_m) / s.length_m
        cut = replace(
            s,
            length_m=float(b[i + 1] - from_m),
            start_elevation_m=(
                s.end_elevation_m - frac * s.elevation_change_m if s.has_elevation else math.nan
            ),
            stops=int(round(s.stops * frac)),
        )
        return replace(self, segments=(cut,) + self.segments[i + 1 :], start_distance_m=None)


# ------------------------------------------------------------------------------------------
# from a logged drive


def plan_from_trace(
    time_s,
    speed_mps,
    grade_rad,
    segment_m: float = 500.0,
    start_elevation_m: float = 0.0,
    stop_speed_mps: float = 0.5,
    go_speed_mps: float = 2.0,
    min_last_fraction: float = 0.25,
    plan_id: str = '',
    stop_duration_s: Optional[float] = None,
) -> RoutePlan:
    """The plan a navigation system would give for a logged drive (see the module doc).
    ``grade_rad``: the conditioned grade (``core.tum.condition_grade``); a last piece shorter
    than ``min_last_fraction`` of a segment joins the one before."""
    t = np.asarray(time_s, dtype=float)
    v = np.asarray(speed_mps, dtype=float)
    g = np.nan_to_num(np.asarray(grade_rad, dtype=float))
    if t.ndim != 1 or t.size < 2 or v.shape != t.shape or g.shape != t.shape:
        raise PlanError('a trace needs time, speed and grade of the same length, >= 2 samples')
    if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
        raise PlanError('the trace time must be finite and strictly increasing')
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise PlanError('the trace speed must be finite and >= 0')
    if not (math.isfinite(segment_m) and segment_m > 0):
        raise PlanError(f'segment length {segment_m!r} is not > 0')
    ds = 0.5 * (v[1:] + v[:-1]) * np.diff(t)
    d = np.concatenate([[0.0], np.cumsum(ds)])
    total = float(d[-1])
    if total < 1.0:
        raise PlanError(f'the trace covers {total:.2f} m: nothing to plan')
    dh = 0.5 * (np.sin(g[1:]) + np.sin(g[:-1])) * ds
    h = float(start_elevation_m) + np.concatenate([[0.0], np.cumsum(dh)])
    nseg = max(1, int(math.floor(total / segment_m + 1e-9)))
    b = [k * segment_m for k in range(nseg + 1)]
    if total - b[-1] > 1e-6:
        if total - b[-1] < min_last_fraction * segment_m and nseg >= 1 and len(b) > 1:
            b[-1] = total
        else:
            b.append(total)
    else:
        b[-1] = total
    b = np.asarray(b)
    if b.size < 2:
        b = np.array([0.0, total])
    # the time at each boundary: the first sample at or beyond it (interpolated in the step)
    tb = np.empty(b.size)
    hb = np.empty(b.size)
    for j, x in enumerate(b):
        k = int(np.searchsorted(d, x, side='left'))
        k = min(max(k, 0), d.size - 1)
        if k == 0 or d[k] == d[k - 1]:
            tb[j], hb[j] = t[k], h[k]
        else:
            w = (x - d[k - 1]) / (d[k] - d[k - 1])
            tb[j] = t[k - 1] + w * (t[k] - t[k - 1])
            hb[j] = h[k - 1] + w * (h[k] - h[k - 1])
    tb[0], tb[-1] = t[0], t[-1]
    hb[0], hb[-1] = h[0], h[-1]
    # stops: the speed falls below stop_speed after having exceeded go_speed
    stops_at = []
    moving = False
    vl = v.tolist()
    for k, x in enumerate(vl):
        if not moving and x > go_speed_mps:
            moving = True
        elif moving and x < stop_speed_mps:
            moving = False
            stops_at.append(k)
    # the last standstill is the arrival when the car does not move on afterwards
    if stops_at and not np.any(v[stops_at[-1] :] > go_speed_mps):
        stops_at.pop()
    counts = np.zeros(b.size - 1, dtype=np.int64)
    for k in stops_at:
        j = int(np.searchsorted(b, d[k], side='right')) - 1
        counts[min(max(j, 0), counts.size - 1)] += 1
    segs = []
    for j in range(b.size - 1):
        length = float(b[j + 1] - b[j])
        dt = float(tb[j + 1] - tb[j])
        segs.append(
            RouteSegment(
                length_m=length,
                speed_mps=min(length / max(dt, 1e-3), MAX_SPEED_MPS),
                start_elevation_m=float(hb[j]),
                end_elevation_m=float(hb[j + 1]),
                stops=int(counts[j]),
            )
        )
    return RoutePlan(tuple(segs), stop_duration_s=stop_duration_s, plan_id=plan_id)


# ------------------------------------------------------------------------------------------
# CSV form

_HEADER_COMMENT = (
    '# bev route plan: one segment a row (bev_msgs/RoutePlan as CSV). length_m: segment length '
    '[m]; start/end_elevation_m: height at its ends [m] (or a grade_rad column [rad]); speed_mps: '
    'expected mean speed, stops and waits included [m/s]; stops: standstills in it [count]'
)
_PLAN_KEYS = ('plan_id', 'stop_duration_s', 'aux_power_w', 'min_arrival_soc', 'start_distance_m')


def plan_to_csv_text(plan: RoutePlan) -> str:
    lines = [_HEADER_COMMENT]
    lines.append(f'# plan_id: {plan.plan_id}')
    lines.append(
        '# stop_duration_s: '
        + ('default' if plan.stop_duration_s is None else repr(float(plan.stop_duration_s)))
    )
    lines.append(
        '# aux_power_w: '
        + ('as_now' if plan.aux_power_w is None else repr(float(plan.aux_power_w)))
    )
    lines.append(
        '# min_arrival_soc: '
        + ('default' if plan.min_arrival_soc is None else repr(float(plan.min_arrival_soc)))
    )
    lines.append(
        '# start_distance_m: '
        + ('at_stamp' if plan.start_distance_m is None else repr(float(plan.start_distance_m)))
    )
    elev = all(s.has_elevation for s in plan.segments)
    cols = PLAN_CSV_COLUMNS if elev else ('length_m', 'grade_rad', 'speed_mps', 'stops')
    lines.append(','.join(cols))
    for s in plan.segments:
        if elev:
            row = (
                f'{s.length_m:.3f},{s.start_elevation_m:.3f},{s.end_elevation_m:.3f},'
                f'{s.speed_mps:.4f},{s.stops}'
            )
        else:
            row = f'{s.length_m:.3f},{s.grade:.6f},{s.speed_mps:.4f},{s.stops}'
        lines.append(row)
    return '\n'.join(lines) + '\n'


def write_plan_csv(plan: RoutePlan, path: PathLike) -> Path:
    p = Path(path)
    if p.parent and not p.parent.exists():
        p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(plan_to_csv_text(plan))
    return p


def _opt_float(text: str, key: str, where: str, none_words: Sequence[str]):
    text = text.strip()
    if text.lower() in none_words or text == '':
        return None
    try:
        x = float(text)
    except ValueError:
        raise PlanError(f'{where}: {key} {text!r} is not a number') from None
    return x


def read_plan_csv(path: PathLike) -> RoutePlan:
    """A plan from its CSV form (see :func:`plan_to_csv_text`); :class:`PlanError` naming the
    file and line for anything malformed or undrivable."""
    p = Path(path)
    try:
        text = p.read_text(encoding='utf-8')
    except UnicodeDecodeError:
        raise PlanError(f'{p}: not a UTF-8 text file') from None
    except OSError as exc:
        raise PlanError(f'{p}: {exc.strerror or exc}') from None
    meta = {}
    header = None
    segs = []
    for ln, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith('#'):
            body = line[1:].strip()
            key, sep, val = body.partition(':')
            if sep and key.strip() in _PLAN_KEYS:
                meta[key.strip()] = (val.strip(), ln)
            continue
        cells = [c.strip() for c in line.split(',')]
        if header is None:
            header = cells
            need = {'length_m', 'speed_mps'}
            if not need <= set(header):
                raise PlanError(
                    f'{p}:{ln}: header must name length_m and speed_mps (got {line!r})'
                )
            unknown = set(header) - set(PLAN_CSV_COLUMNS) - {'grade_rad'}
            if unknown:
                raise PlanError(f'{p}:{ln}: unknown column(s) {", ".join(sorted(unknown))}')
            if ('start_elevation_m' in header) != ('end_elevation_m' in header):
                raise PlanError(f'{p}:{ln}: give both start_elevation_m and end_elevation_m')
            continue
        if len(cells) != len(header):
            raise PlanError(f'{p}:{ln}: {len(cells)} cells, the header has {len(header)}')
        row = dict(zip(header, cells))
        vals = {}
        for k, c in row.items():
            try:
                vals[k] = float(c)
            except ValueError:
                raise PlanError(f'{p}:{ln}: {k} {c!r} is not a number') from None
        stops = vals.get('stops', 0.0)
        if not (math.isfinite(stops) and stops >= 0 and float(stops).is_integer()):
            raise PlanError(f'{p}:{ln}: stops {row.get("stops")!r} is not a whole number >= 0')
        seg = RouteSegment(
            length_m=vals['length_m'],
            speed_mps=vals['speed_mps'],
            start_elevation_m=vals.get('start_elevation_m', math.nan),
            end_elevation_m=vals.get('end_elevation_m', math.nan),
            grade_rad=vals.get('grade_rad', 0.0),
            stops=int(stops),
        )
        why = seg.problem()
        if why:
            raise PlanError(f'{p}:{ln}: {why}')
        segs.append(seg)
    if header is None:
        raise PlanError(f'{p}: no header line (length_m,...,speed_mps,...)')
    if not segs:
        raise PlanError(f'{p}: no segments')

    def get(key, none_words):
        if key not in meta:
            return None
        val, ln = meta[key]
        return _opt_float(val, key, f'{p}:{ln}', none_words)

    plan = RoutePlan(
        tuple(segs),
        stop_duration_s=get('stop_duration_s', ('default', 'none')),
        aux_power_w=get('aux_power_w', ('as_now', 'none', 'default')),
        min_arrival_soc=get('min_arrival_soc', ('default', 'none')),
        start_distance_m=get('start_distance_m', ('at_stamp', 'none', 'default')),
        plan_id=meta.get('plan_id', ('', 0))[0],
    )
    probs = plan.problems()
    if probs:
        raise PlanError(f'{p}: ' + '; '.join(probs))
    return plan
