"""From a route plan to a speed profile (:func:`speed_profile`, :class:`ProfileConfig`,
:class:`SpeedProfile`); the plans themselves are :mod:`.route`.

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

from dataclasses import dataclass, field
import math
from typing import TYPE_CHECKING, List, Tuple

import numpy as np

if TYPE_CHECKING:  # the plans import this module
    from .route import RoutePlan

#: an expected speed above this is not a road speed [m/s] (252 km/h)
MAX_SPEED_MPS = 70.0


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
