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

From a plan to a speed profile (:func:`speed_profile`)
----------------------------------------------------
Per segment, in order: a ramp from the speed the segment is entered with to its cruise speed,
cruising, and for each stop a deceleration to standstill, the wait, and an acceleration back to
the cruise speed (the stops evenly spaced); the last segment ends with a deceleration to
standstill (the arrival).  Ramps run at the typical acceleration / deceleration of the speed they
pass through (:class:`ProfileConfig` tables, measured on the fit trips: the median of the 2-s
acceleration over the samples accelerating (> 0.15 m/s^2) or decelerating, per speed band).
The cruise speed is solved per segment so that the segment's moving time (its time minus
``stops x stop_duration_s``) is kept exactly; where the stops and ramps at typical magnitudes
cannot fit the segment's time, the cruise speed is the highest that fits (no cruise left) and the
rest of the time is waiting; where a ramp between two segments is longer than half the next
segment, it is steepened to fit.  The coupling between neighbours (the entry ramp depends on the
previous segment's cruise speed) is solved by ``passes`` sweeps over all segments at once.
Samples: ramps every ``ramp_step_s``, cruise every ``cruise_step_s``, a wait as one standstill
step - the model's step-average discretisation gives the same energy as a 10-Hz trace of the
same profile (tests/core/test_route.py).

What this profile does not know - the driver's own speed fluctuations, the slowdowns without a
stop, the exact stop positions - is the price of not knowing the driver: measured per trip by
``validate/validate_route.py --part profile`` (the synthetic profile against the real trace of the
same segments, through the same model) and carried into the arrival bounds
(``ProfileConfig.plan_rel_std_at``: 4.4 % at 10 km of plan left, falling as 1/sqrt(distance):
the errors of the segments are independent along the road).

Energy cost of the profile itself: 0.3-0.5 % from a 10-Hz trace of the same speed curve (ramps
at 1-s steps; tests/core/test_route.py), far below the price of not knowing the driver.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
import os
from pathlib import Path
from typing import List, Optional, Sequence, Tuple, Union

import numpy as np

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
#: an expected speed above this is not a road speed [m/s] (252 km/h)
MAX_SPEED_MPS = 70.0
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
# the speed profile


@dataclass(frozen=True)
class ProfileConfig:
    """How a plan becomes a speed profile (see the module doc).  Typical magnitudes measured on
    the fit trips (``validate/validate_route.py --part magnitudes``)."""

    # typical acceleration vs speed: the RMS of the 2-s acceleration over the samples
    # accelerating (> 0.15 m/s^2) per speed band (RMS, not median: the drivetrain and battery
    # losses grow with the square of the torque, so the RMS carries the losses of the real
    # accelerations; the median made the profile 3 % cheaper than the traces)
    accel_speed_mps: Tuple[float, ...] = (0.0, 2.75, 7.5, 12.5, 17.5, 22.5, 30.0)
    accel_mps2: Tuple[float, ...] = (0.95, 0.95, 0.83, 0.72, 0.66, 0.63, 0.55)
    # typical deceleration vs speed (magnitude), the same over the decelerating samples
    decel_speed_mps: Tuple[float, ...] = (0.0, 2.75, 7.5, 12.5, 17.5, 22.5, 30.0)
    decel_mps2: Tuple[float, ...] = (0.93, 0.93, 0.90, 0.73, 0.70, 0.60, 0.49)
    stop_duration_s: float = 19.7  # wait per stop [s]: mean standstill of the fit trips' stops
    ramp_step_s: float = 1.0  # sample spacing in ramps [s]
    cruise_step_s: float = 10.0  # longest step while cruising or waiting [s]
    max_wait_step_s: float = 60.0  # a wait longer than this is cut into steps of it [s]
    passes: int = 3  # sweeps of the neighbour coupling (entry ramps)
    # the driver's own speed fluctuations: kinetic energy cycled per metre [J/kg/m = m/s^2] vs
    # the segment's mean speed (distance-weighted over the fit trips' segments), made up by
    # dips of the typical depth (median speed dip of >= 1 m/s that is not a stop)
    fluct_speed_mps: Tuple[float, ...] = (0.0, 8.0, 16.0, 24.0, 32.0)
    fluct_pke_mps2: Tuple[float, ...] = (0.310, 0.258, 0.196, 0.125, 0.141)
    dip_speed_mps: Tuple[float, ...] = (2.5, 6.5, 9.5, 12.5, 15.5, 18.5, 22.5, 32.5)
    dip_depth_mps: Tuple[float, ...] = (2.2, 3.0, 3.8, 4.5, 3.6, 2.9, 2.9, 3.3)
    dip_max_frac: float = 0.6  # a dip goes at most this fraction of the cruise speed down
    # the price of not knowing the driver: 1 sigma of the profile's energy error relative to
    # the energy of driving over a remaining distance D: plan_rel_std x sqrt(plan_ref_length_m
    # / max(D, plan_min_length_m)) - independent errors along the road, so the relative error
    # falls with the distance (maximum likelihood on the fit trips' remainders after 0-80 % and
    # on 20-120 km routes concatenated from the fit trips' traces: 4.4 % at 10 km, no floor
    # told apart from 0; RMS 9.9 % at 2-8 km, 3-4 % at 8-30 km, 1.3 % at 30-130 km;
    # validate_route.py --part profile)
    plan_rel_std: float = 0.044
    plan_ref_length_m: float = 10000.0
    plan_min_length_m: float = 2000.0

    def plan_rel_std_at(self, remaining_m: float) -> float:
        """The plan-to-profile relative 1 sigma over ``remaining_m`` of plan."""
        d = max(float(remaining_m), self.plan_min_length_m)
        return self.plan_rel_std * math.sqrt(self.plan_ref_length_m / d)

    def __post_init__(self):
        for sp, a, what in (
            (self.accel_speed_mps, self.accel_mps2, 'accel'),
            (self.decel_speed_mps, self.decel_mps2, 'decel'),
        ):
            if len(sp) != len(a) or len(sp) < 1:
                raise ValueError(f'ProfileConfig: {what} table lengths differ')
            if any(x <= 0 or not math.isfinite(x) for x in a):
                raise ValueError(f'ProfileConfig: {what} magnitudes must be finite and > 0')
            if any(b <= a_ for a_, b in zip(sp, sp[1:])):
                raise ValueError(f'ProfileConfig: {what} speeds must increase')
        for name in (
            'ramp_step_s',
            'cruise_step_s',
            'max_wait_step_s',
            'plan_ref_length_m',
            'plan_min_length_m',
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f'ProfileConfig.{name} must be > 0')
        if not self.stop_duration_s >= 0:
            raise ValueError('ProfileConfig.stop_duration_s must be >= 0')
        if self.passes < 1:
            raise ValueError('ProfileConfig.passes must be >= 1')


class _Ramps:
    """Time and distance to ramp between two speeds at the typical magnitudes: T(v) = int dv/a,
    D(v) = int v dv / a from 0, on a fine speed grid (exact for the piecewise-linear tables up to
    the trapezoid rule)."""

    def __init__(self, cfg: ProfileConfig):
        self.v = np.linspace(0.0, MAX_SPEED_MPS + 5.0, 1501)
        self.Ta, self.Da = self._tab(cfg.accel_speed_mps, cfg.accel_mps2)
        self.Tb, self.Db = self._tab(cfg.decel_speed_mps, cfg.decel_mps2)

    def _tab(self, sp, a):
        acc = np.interp(self.v, sp, a)
        inv = 1.0 / acc
        dv = np.diff(self.v)
        T = np.concatenate([[0.0], np.cumsum(0.5 * (inv[1:] + inv[:-1]) * dv)])
        w = self.v * inv
        D = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * dv)])
        return T, D

    def ramp(self, u, v):
        """(time, distance) from speed u to v (arrays)."""
        up = v >= u
        Ta_u, Ta_v = np.interp(u, self.v, self.Ta), np.interp(v, self.v, self.Ta)
        Da_u, Da_v = np.interp(u, self.v, self.Da), np.interp(v, self.v, self.Da)
        Tb_u, Tb_v = np.interp(u, self.v, self.Tb), np.interp(v, self.v, self.Tb)
        Db_u, Db_v = np.interp(u, self.v, self.Db), np.interp(v, self.v, self.Db)
        t = np.where(up, Ta_v - Ta_u, Tb_u - Tb_v)
        d = np.where(up, Da_v - Da_u, Db_u - Db_v)
        return t, d

    def stop(self, v):
        """(time, distance) of a decelerate-to-standstill + accelerate-back cycle from v."""
        return (
            np.interp(v, self.v, self.Tb) + np.interp(v, self.v, self.Ta),
            np.interp(v, self.v, self.Db) + np.interp(v, self.v, self.Da),
        )

    def down(self, v):
        return np.interp(v, self.v, self.Tb), np.interp(v, self.v, self.Db)

    def times(self, u: float, v: float) -> Tuple[float, float]:
        """(T(u), T(v)) on the ramp table of the direction u -> v (scalars)."""
        T = self.Ta if v >= u else self.Tb
        return float(np.interp(u, self.v, T)), float(np.interp(v, self.v, T))

    def speeds(self, u: float, v: float, n: int, tu=None, tv=None) -> np.ndarray:
        """n + 1 speeds of a ramp u -> v at equal time steps (the first is u)."""
        T = self.Ta if v >= u else self.Tb
        if tu is None:
            tu, tv = self.times(u, v)
        return np.interp(np.linspace(tu, tv, n + 1), T, self.v)


_RAMPS_CACHE: dict = {}


def _ramps(cfg: ProfileConfig) -> _Ramps:
    key = (cfg.accel_speed_mps, cfg.accel_mps2, cfg.decel_speed_mps, cfg.decel_mps2)
    r = _RAMPS_CACHE.get(key)
    if r is None:
        if len(_RAMPS_CACHE) > 16:
            _RAMPS_CACHE.clear()
        r = _RAMPS_CACHE[key] = _Ramps(cfg)
    return r


@dataclass
class SpeedProfile:
    """The synthetic drive of a plan: one row per sample (sample 0 = the start of the plan),
    step k = the interval between samples k-1 and k (``core.model.simulate``'s convention).
    ``segment``: the segment each step belongs to (sample 0: segment 0); ``cruise_mps``,
    ``wait_s`` per segment: the solved cruise speed and the total wait."""

    time_s: np.ndarray
    speed_mps: np.ndarray
    grade_rad: np.ndarray
    distance_m: np.ndarray
    segment: np.ndarray
    cruise_mps: np.ndarray
    wait_s: np.ndarray
    boundaries_m: np.ndarray
    segment_time_s: np.ndarray = field(default=None)  # realised time per segment [s]

    def __len__(self) -> int:
        return int(self.time_s.size)


@dataclass
class _Layout:
    """Each segment's pieces at cruise speed ``v`` (arrays over the segments): the entry ramp
    (time, distance, steepening factor), one stop cycle, the final stop, the dips (count, depth,
    time and distance of one) and the cruise distance left."""

    v: np.ndarray
    tr: np.ndarray
    dr: np.ndarray
    f: np.ndarray
    ts: np.ndarray
    ds: np.ndarray
    tf: np.ndarray
    df: np.ndarray
    nd: np.ndarray
    depth: np.ndarray
    td: np.ndarray
    dd: np.ndarray
    dc: np.ndarray
    room: np.ndarray

    def moving_time(self, n) -> np.ndarray:
        return (
            self.tr
            + n * self.ts
            + self.tf
            + self.nd * self.td
            + np.maximum(self.dc, 0.0) / np.maximum(self.v, 1e-9)
        )


def _layout(R: _Ramps, cfg: ProfileConfig, L, n, u, last, v, pke_target, dips=True):
    tr, dr = R.ramp(u, v)
    f = np.maximum(1.0, dr / (0.5 * L))
    tr, dr = tr / f, dr / f
    ts, ds = R.stop(v)
    tf, df = R.down(v)
    tf, df = np.where(last, tf, 0.0), np.where(last, df, 0.0)
    room = L - dr - n * ds - df
    if dips and cfg.fluct_pke_mps2:
        depth = np.minimum(
            np.interp(v, cfg.dip_speed_mps, cfg.dip_depth_mps), cfg.dip_max_frac * v
        )
        td, dd = _dip(R, v, depth)
        pke_dip = depth * (v - 0.5 * depth)
        # the kinetic energy the ramps and stops already cycle
        fixed = 0.5 * np.maximum(v * v - u * u, 0.0) + n * 0.5 * v * v
        want = np.maximum(pke_target - fixed, 0.0) / np.maximum(pke_dip, 1e-12)
        nd = np.minimum(want, np.maximum(room, 0.0) / np.maximum(dd, 1e-9))
        nd = np.where(depth > 1e-3, np.maximum(nd, 0.0), 0.0)
        # whole dips: ceil(nd) of them, each shallower, cycling the same kinetic energy (a
        # dip's distance and time are nearly proportional to its kinetic energy, so the
        # moving time stays what the fractional count gives)
        k = np.ceil(nd - 1e-9)
        per = np.where(k > 0, nd * pke_dip / np.maximum(k, 1.0), 0.0)
        depth = np.where(k > 0, v - np.sqrt(np.maximum(v * v - 2.0 * per, 0.0)), 0.0)
        td, dd = _dip(R, v, depth)
        nd = k
    else:
        depth = td = dd = nd = np.zeros(L.shape)
    return _Layout(
        v, tr, dr, f, ts, ds, tf, df, nd, depth, td, dd, np.maximum(room - nd * dd, 0.0), room
    )


def _dip(R: _Ramps, v, depth):
    """(time, distance) of one dip: down by ``depth`` at the typical deceleration and back."""
    lo = v - depth
    t1, d1 = R.ramp(v, lo)
    t2, d2 = R.ramp(lo, v)
    return t1 + t2, d1 + d2


def _peak_speed(R: _Ramps, cfg, L, n, u, last, pke):
    """The highest cruise speed whose ramps and stops fit each segment (bisection)."""
    lo = np.zeros(L.shape)
    hi = np.full(L.shape, MAX_SPEED_MPS)
    fits = _layout(R, cfg, L, n, u, last, hi, pke, False).room >= 0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        ok = _layout(R, cfg, L, n, u, last, mid, pke, False).room >= 0
        lo = np.where(ok, mid, lo)
        hi = np.where(ok, hi, mid)
    return np.maximum(np.where(fits, MAX_SPEED_MPS, lo), 1e-3)


def _solve_cruise(R: _Ramps, cfg, L, Tm, n, u, last, vpeak, pke):
    """The cruise speed (<= vpeak) whose moving time is Tm (the moving time falls with the
    speed below vpeak), by bisection on all segments at once."""
    lo = np.minimum(np.full(L.shape, 1e-4), vpeak)
    hi = vpeak.copy()
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        slow = _layout(R, cfg, L, n, u, last, mid, pke).moving_time(n) > Tm
        lo = np.where(slow, mid, lo)
        hi = np.where(slow, hi, mid)
    return 0.5 * (lo + hi)


def speed_profile(
    plan: RoutePlan,
    initial_speed_mps: float = 0.0,
    config: ProfileConfig = ProfileConfig(),
    end_at_standstill: bool = True,
) -> SpeedProfile:
    """The synthetic speed profile of ``plan`` entered at ``initial_speed_mps`` (see the module
    doc).  :class:`PlanError` for a plan that cannot be driven."""
    plan.check()
    cfg = config
    R = _ramps(cfg)
    segs = plan.segments
    L = np.array([s.length_m for s in segs], dtype=float)
    T = np.array([s.time_s for s in segs], dtype=float)
    n = np.array([s.stops for s in segs], dtype=float)
    grade = np.array([s.grade for s in segs], dtype=float)
    dwell = cfg.stop_duration_s if plan.stop_duration_s is None else float(plan.stop_duration_s)
    last = np.zeros(L.size, dtype=bool)
    last[-1] = bool(end_at_standstill)
    u0 = float(initial_speed_mps)
    u0 = min(max(u0, 0.0), MAX_SPEED_MPS) if math.isfinite(u0) else 0.0
    vmean = L / T
    pke = (
        np.interp(vmean, cfg.fluct_speed_mps, cfg.fluct_pke_mps2) * L
        if cfg.fluct_pke_mps2
        else np.zeros(L.shape)
    )
    v = vmean.copy()
    for _ in range(cfg.passes):
        u = np.concatenate([[u0], v[:-1]])
        vpeak = _peak_speed(R, cfg, L, n, u, last, pke)
        # the waits give way where the ramps and stops at typical magnitudes need the time;
        # a segment too short in time even without waits is driven at vpeak (it overruns)
        tmin = _layout(R, cfg, L, n, u, last, vpeak, pke).moving_time(n)
        Tm = np.maximum(T - n * dwell, tmin)
        v = _solve_cruise(R, cfg, L, Tm, n, u, last, vpeak, pke)
    u = np.concatenate([[u0], v[:-1]])
    lay = _layout(R, cfg, L, n, u, last, v, pke)
    return _sample(R, cfg, L, T, n, grade, u, lay, last)


def _ramp_chunk(R, cfg, u, v, f=1.0):
    """(dt, speed) of the samples after u of a ramp to v (steepened by f)."""
    if abs(v - u) < 1e-9:
        return [], []
    tu, tv = R.times(u, v)
    t = abs(tv - tu) / f
    if t <= 0:
        return [], []
    k = max(1, int(math.ceil(t / cfg.ramp_step_s - 1e-9)))
    sp = R.speeds(u, v, k, tu, tv)[1:]
    return [t / k] * k, sp.tolist()


def _cruise_chunk(cfg, dist, v):
    if dist <= 1e-9 or v <= 0:
        return [], []
    t = dist / v
    k = max(1, int(math.ceil(t / cfg.cruise_step_s - 1e-9)))
    return [t / k] * k, [v] * k


def _sample(R, cfg, L, T, n, grade, u, lay: _Layout, last) -> SpeedProfile:
    dts: List[float] = [0.0]
    sps: List[float] = [float(u[0])]
    seg_of: List[int] = [0]
    waits = np.zeros(L.size)
    tmove = lay.moving_time(n)
    for i in range(L.size):
        vi, ui, ni = float(lay.v[i]), float(u[i]), int(n[i])
        wait = max(T[i] - float(tmove[i]), 0.0) if ni > 0 else 0.0
        waits[i] = wait
        k_dips = int(round(float(lay.nd[i])))
        dc = float(lay.dc[i])
        lo = vi - float(lay.depth[i])
        pieces = [_ramp_chunk(R, cfg, ui, vi, float(lay.f[i]))]
        runs = ni + 1
        per = dc / runs
        dips_in = [k_dips // runs + (1 if r < k_dips % runs else 0) for r in range(runs)]
        for r in range(runs):
            m = dips_in[r]
            sub = per / (m + 1)
            for _ in range(m):
                pieces.append(_cruise_chunk(cfg, sub, vi))
                pieces.append(_ramp_chunk(R, cfg, vi, lo))
                pieces.append(_ramp_chunk(R, cfg, lo, vi))
            pieces.append(_cruise_chunk(cfg, sub, vi))
            if r < ni:
                pieces.append(_ramp_chunk(R, cfg, vi, 0.0))
                if wait > 0:
                    k = max(1, int(math.ceil(wait / ni / cfg.max_wait_step_s - 1e-9)))
                    pieces.append(([wait / ni / k] * k, [0.0] * k))
                pieces.append(_ramp_chunk(R, cfg, 0.0, vi))
        if last[i]:
            pieces.append(_ramp_chunk(R, cfg, vi, 0.0))
        # the trapezoid of the sampled ramps differs from their exact distance by a little:
        # the cruise steps give it back, so that every segment is exactly its length
        prev = sps[-1]
        dist = 0.0
        for a, b in pieces:
            for dt_, v_ in zip(a, b):
                dist += 0.5 * (prev + v_) * dt_
                prev = v_
        gap = L[i] - dist
        cruise = [m for m, (a, b) in enumerate(pieces) if b and b[0] == vi and b[-1] == vi]
        t_cruise = sum(sum(pieces[m][0]) for m in cruise)
        if cruise and t_cruise > 0 and vi > 0:
            scale = max(1.0 + gap / (vi * t_cruise), 0.05)
            for m in cruise:
                pieces[m] = ([x * scale for x in pieces[m][0]], pieces[m][1])
        for a, b in pieces:
            dts.extend(a)
            sps.extend(b)
            seg_of.extend([i] * len(a))
    dt = np.asarray(dts)
    sp = np.asarray(sps)
    sg = np.asarray(seg_of, dtype=np.int64)
    keep = np.ones(dt.size, dtype=bool)
    keep[1:] = dt[1:] > 1e-6  # (a step this short carries nothing; time must increase)
    dt, sp, sg = dt[keep], sp[keep], sg[keep]
    t = np.cumsum(dt)
    sp[np.abs(sp) < 1e-9] = 0.0
    d = np.concatenate([[0.0], np.cumsum(0.5 * (sp[1:] + sp[:-1]) * dt[1:])])
    b = np.concatenate([[0.0], np.cumsum(L)])
    gr = grade[sg]
    gr[1:][(sp[1:] == 0.0) & (sp[:-1] == 0.0)] = 0.0
    seg_t = np.bincount(sg[1:], weights=dt[1:], minlength=L.size)
    return SpeedProfile(
        time_s=t,
        speed_mps=sp,
        grade_rad=gr,
        distance_m=d,
        segment=sg,
        cruise_mps=np.asarray(lay.v, dtype=float),
        wait_s=waits,
        boundaries_m=b,
        segment_time_s=seg_t,
    )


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
