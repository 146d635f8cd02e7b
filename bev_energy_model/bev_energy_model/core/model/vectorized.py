"""The vectorized path: :func:`simulate` (whole arrays with numpy) and its pieces.

:func:`simulate` validates the inputs and runs :func:`_simulate_v`: the wheel -> motor chain in
array operations, then the battery (whose state couples consecutive steps) by a fixed-point
iteration over whole arrays - SOC and V_rc of the previous iteration give every step's OCV, R0
and E, the current follows in closed form, SOC by a cumulative sum and V_rc by
:class:`_RCFilter`'s closed-form exponential filter - until the states change by < 1e-13 (SOC)
/ 1e-11 V.  When it cannot converge or a SOC-window limit binds (sequential by nature),
:func:`_simulate_loop` runs the streaming step (:func:`~.streaming._scalar_step`) sample by
sample instead - after a vectorized prefix up to where the window binds (the model is causal:
:func:`_simulate_split`): both give the same numbers (tests/core/test_streaming.py).  The loop
stores its rows in one flat float buffer (8 bytes per value; a million samples ~0.6 GB peak,
where a list of tuples took 2 GB).

:func:`_window_tables3` evaluates the OCV and both resistance tables (one union SOC grid) over
the SOC window of an iteration with shared work and the results of ``Table1D.eval_window``.
"""

from __future__ import annotations

from array import array
import math
from typing import Optional, Union

import numpy as np

from ..inputs import DEFAULT_LIMITS, InputLimits, check_arrays, check_size
from ..vehicle import VehicleParams
from .fields import (
    INT_FIELDS,
    LIMIT_BATTERY_CURRENT,
    LIMIT_BATTERY_POWER,
    LIMIT_MOTOR_POWER,
    LIMIT_MOTOR_SPEED,
    LIMIT_MOTOR_TORQUE,
    LIMIT_REGEN,
    LIMIT_SOC,
    MODE_BRAKING,
    MODE_STANDSTILL,
    MODE_TRACTION,
    SIM_FIELDS,
    SimResult,
)
from .prep import MIN_MOVING_SPEED_MPS, _Prep, _prep
from .streaming import _REGEN_OVERSPEED, _scalar_step

__all__ = ['simulate']


def _as_array(x, n: int, name: str, default: float, finite: bool = True) -> np.ndarray:
    """``x`` as n floats (a scalar broadcast, None: ``default``); ``finite``: refuse NaN / inf
    here (grade and aux power are checked by the input rules instead, which name the sample)."""
    if x is None:
        return np.full(n, default)
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        return np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f'{name} must be a scalar or have the same length as time_s ({n})')
    if finite and not np.all(np.isfinite(a)):
        raise ValueError(f'{name} must be finite')
    return a


def simulate(
    vehicle: VehicleParams,
    time_s,
    speed_mps,
    grade_rad=None,
    aux_power_w=None,
    soc0: Optional[float] = None,
    battery_temperature_c=None,
    limits: InputLimits = DEFAULT_LIMITS,
) -> SimResult:
    """Vectorized whole-cycle simulation (see module docstring for conventions).

    The inputs must obey the rules of ``limits`` (core.inputs; the same the streaming step and
    the model node apply): :class:`~bev_energy_model.core.inputs.InputError` (a ValueError)
    names the first sample that does not; more than ``MAX_SAMPLES`` samples are refused.

    ``battery_temperature_c`` (optional, scalar or one value per sample; the value of
    sample k applies to step k) applies the preset's regen power limit vs battery
    temperature (``regen_power_limit_vs_temperature``); None = no change."""
    t = np.asarray(time_s, dtype=float)
    v = np.asarray(speed_mps, dtype=float)
    if t.ndim != 1 or v.shape != t.shape or t.shape[0] < 1:
        raise ValueError('time_s and speed_mps must be 1-D arrays of the same non-zero length')
    n = t.shape[0]
    check_size(n, 'the cycle')
    P = _prep(vehicle)
    th = _as_array(grade_rad, n, 'grade_rad', 0.0, finite=False)
    aux = _as_array(aux_power_w, n, 'aux_power_w', P.aux, finite=False)
    # the input rules of core.inputs (InputError names the sample and the rule)
    check_arrays(limits, t, v, th, None if aux_power_w is None else aux)
    dt = np.empty(n)
    dt[0] = 0.0
    np.subtract(t[1:], t[:-1], out=dt[1:])
    s0 = P.soc0 if soc0 is None else float(soc0)
    if not 0.0 <= s0 <= 1.0:
        raise ValueError(f'soc0 must be in [0, 1], got {soc0!r}')
    if battery_temperature_c is not None and P.rlim is not None:
        tb = _as_array(battery_temperature_c, n, 'battery_temperature_c', 25.0)
        preg = np.minimum(P.rlim.eval_v(tb), P.Preg)
    else:
        preg = None
    out = _simulate_v(P, t, v, dt, th, aux, s0, preg)
    if not isinstance(out, SimResult):
        out = _simulate_split(P, t, v, dt, th, aux, s0, preg, out)
    out.vehicle_name = vehicle.name
    return out


def _simulate_split(P: _Prep, t, v, dt, th, aux, s0, preg, bind) -> SimResult:
    """The vectorized path could not solve the whole cycle.  When a SOC-window limit bound at
    sample ``bind`` (an int; None: another reason), the steps before it do not depend on it
    (the model is causal): solve a prefix that stays clear of the window with the vectorized
    path and only the rest with the scalar loop, from the prefix's end state.  Same numbers as
    the loop alone, within the paths' documented tolerance (tests/core/test_streaming.py)."""
    n = t.shape[0]
    for _ in range(3):
        if not isinstance(bind, int) or bind < 2:
            break
        k = bind
        pre = _simulate_v(
            P,
            t[:k],
            v[:k],
            dt[:k],
            th[:k],
            aux[:k],
            s0,
            None if preg is None else preg[:k],
        )
        if isinstance(pre, SimResult):
            soc_end = float(pre.soc[-1])
            state = (
                soc_end,
                float(pre.rc_voltage_v[-1]),
                (s0 - soc_end) * P.QAs,
                float(pre.distance_m[-1]),
                float(v[k - 1]),
            )
            rest = _simulate_loop(
                P,
                t[k:],
                v[k:],
                dt[k:],
                th[k:],
                aux[k:],
                s0,
                None if preg is None else preg[k:],
                state,
            )
            d = {f: np.concatenate((getattr(pre, f), getattr(rest, f))) for f in SIM_FIELDS}
            return SimResult(
                **d, solver=f'{pre.solver} to sample {k}, scalar loop for the {n - k} after'
            )
        bind = pre
    return _simulate_loop(P, t, v, dt, th, aux, s0, preg)


#: the vectorized prefix ends where the failed iteration's SOC came this close to the window
#: (its iterates are not exact: the prefix keeps clear of the limit, and is checked again)
_PREFIX_MARGIN = 2e-3


def _simulate_loop(P: _Prep, t, v, dt, th, aux, s0, preg=None, state=None) -> SimResult:
    """The scalar step over every sample, from ``state`` = (soc, V_rc, charge drawn [As],
    distance, previous speed) (None: the start).  The rows go into one flat float buffer (8
    bytes per value: the step's int fields are exact in a double), then one array per field."""
    tl, vl, dtl, thl, al = t.tolist(), v.tolist(), dt.tolist(), th.tolist(), aux.tolist()
    n = len(tl)
    pl = [None] * n if preg is None else preg.tolist()
    buf = array('d')
    put = buf.extend
    step = _scalar_step
    soc, vrc, q, dist, vprev = state if state is not None else (s0, 0.0, 0.0, 0.0, 0.0)
    for k in range(n):
        vals, soc, vrc, q, dist = step(
            P, vprev, vl[k], dtl[k], thl[k], al[k], soc, vrc, q, tl[k], dist, s0, pl[k]
        )
        vprev = vl[k]
        put(vals)
    nf = len(SIM_FIELDS)
    rows = np.frombuffer(buf, dtype=float).reshape(n, nf) if n else np.empty((0, nf))
    d = {
        f: rows[:, j].astype(np.int64 if f in INT_FIELDS else float)
        for j, f in enumerate(SIM_FIELDS)
    }
    del rows, buf
    return SimResult(**d, solver='scalar loop')


class _RCFilter:
    """V_k = exp(-dt_k/tau)*V_{k-1} - R1*expm1(-dt_k/tau)*I_k for whole arrays.

    Closed form V_k = exp(-L_k) * (V_0 + sum_j exp(L_j) * b_j * I_j), L = cumsum(dt/tau),
    evaluated in chunks so that exp(L) never overflows; everything that does not depend on
    I is precomputed once per simulation.
    """

    def __init__(self, dt: np.ndarray, R1: float, tau: float, chunk: float = 500.0):
        x = dt / tau
        b = -R1 * np.expm1(-x)
        L = np.cumsum(x)
        n = dt.shape[0]
        self.chunks = []
        start = 0
        Lbase = 0.0
        while start < n:
            end = int(np.searchsorted(L, Lbase + chunk, side='right'))
            if end <= start:
                end = start + 1
            e = np.exp(L[start:end] - Lbase)
            self.chunks.append((start, end, e * b[start:end], 1.0 / e))
            Lbase = L[end - 1]
            start = end
        self.n = n

    def apply(self, I: np.ndarray, v0: float = 0.0) -> np.ndarray:
        if len(self.chunks) == 1:
            _, _, eb, ie = self.chunks[0]
            s = np.cumsum(eb * I)
            s += v0
            s *= ie
            return s
        out = np.empty(self.n)
        vprev = v0
        for start, end, eb, ie in self.chunks:
            s = np.cumsum(eb * I[start:end])
            s += vprev
            s *= ie
            out[start:end] = s
            vprev = s[-1]
        return out


def _window_tables3(tabs, x: np.ndarray, lo: float, hi: float):
    """:meth:`Table1D.eval_window` of several tables on the SAME grid (``union_tables``) at
    once: the base offset ``x - xs[s]`` and the hinge terms ``max(x - xs[j], 0)`` are shared,
    every table's own arithmetic is the one eval_window does (identical results)."""
    t0 = tabs[0]
    xs = t0.x
    n = len(xs)
    if n == 1 or lo < xs[0] or hi > xs[-1]:
        return [t.eval_window(x, lo, hi) for t in tabs]
    s, _ = t0.index(lo)
    d = x - xs[s]
    outs = []
    slopes = []
    for t in tabs:
        ys = t.y
        slope = (ys[s + 1] - ys[s]) / (xs[s + 1] - xs[s])
        y = d * slope
        y += ys[s]
        outs.append(y)
        slopes.append(slope)
    j = s + 1
    while j < n - 1 and xs[j] < hi:
        h = np.maximum(x - xs[j], 0.0)
        for k, t in enumerate(tabs):
            ys = t.y
            nslope = (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j])
            outs[k] += (nslope - slopes[k]) * h
            slopes[k] = nslope
        j += 1
    return outs


def _simulate_v(P: _Prep, t, v, dt, th, aux_req, s0, preg=None) -> Union[SimResult, int, None]:
    """The whole arrays at once, or, when that cannot be done: where the SOC window binds (an
    int: the first sample whose SOC in the failed iteration came within _PREFIX_MARGIN of it),
    None for any other reason (no convergence, a non-physical state).  Called by simulate()
    only: dt[0] == 0 and dt[k] > 0 for k >= 1 (validated there)."""
    n = t.shape[0]
    v0 = np.empty(n)
    v0[0] = v[0]
    v0[1:] = v[:-1]
    vm = 0.5 * (v0 + v)
    moving = vm > MIN_MOVING_SPEED_MPS
    moving[0] = False
    dts = dt.copy()
    dts[0] = 1.0
    a = v - v0
    a /= dts  # row 0: 0/1 = 0
    mv = moving.astype(float)
    v2 = v0 * v0
    v2 += v0 * v
    v2 += v * v
    v2 /= 3.0
    flat = not th.any()
    if P.road:
        f_roll = P.A * mv
        f_aero = (P.B * vm + P.C * v2) * mv
    else:
        f_roll = P.frMg * mv if flat else P.frMg * np.cos(th) * mv
        f_aero = P.kaero * v2 * mv
    f_grade = np.zeros(n) if flat else P.Mg * np.sin(th) * mv
    f_in = P.M * a * mv
    f_t = f_roll + f_aero
    f_t += f_grade
    f_t += f_in
    R = P.R
    ww = vm / R * mv
    aw = a / R * mv
    tw = f_t * R + P.J4 * aw
    pwd = tw * ww
    wm = P.U * ww
    awm = P.U * aw
    egb = P.egb
    pos = pwd >= 0.0
    pgb_d = np.where(pos, pwd / egb, pwd * egb)
    wms = np.where(moving, wm, 1.0)
    tgb_d = pgb_d / wms
    Jaw = P.Jem * awm
    tdem = tgb_d + Jaw
    # torque envelope
    over = wm > P.wmax
    xP = P.Pmax / wms
    pbind = xP < P.Tmax
    tup = np.where(pbind, xP, P.Tmax)
    tlo = np.minimum(np.minimum(tup, P.Treg), (P.Preg if preg is None else preg) / wms)
    if over.any():
        tup[over] = 0.0
        tlo[over] = 0.0
    hi = tdem > tup
    lo = tdem < -tlo
    T0 = np.where(hi, tup, np.where(lo, -tlo, tdem))
    clamped_m = (hi | lo) & moving
    if clamped_m.any():
        lim_m = (
            np.where(
                hi,
                np.where(
                    over,
                    LIMIT_MOTOR_SPEED,
                    np.where(pbind, LIMIT_MOTOR_POWER, LIMIT_MOTOR_TORQUE),
                ),
                np.where(lo, np.where(over, _REGEN_OVERSPEED, LIMIT_REGEN), 0),
            )
            * moving
        )
    else:
        lim_m = np.zeros(n, dtype=np.int64)
    T0 *= mv
    pm0 = T0 * wm
    if P.use_loss:
        pe0 = P.lmap.eval_v(wm, np.abs(T0))
        pe0 *= mv
        pe0 += pm0  # = pm0 + loss*mv (addition commutes: same floats)
        eta = np.zeros(n)
        np.divide(pm0, pe0, out=eta, where=pm0 > 0.0)
        np.divide(pe0, pm0, out=eta, where=(pm0 < 0.0) & (pe0 < 0.0))
    else:
        eta = P.eta_v(wm, T0)
        pe0 = np.where(pm0 >= 0.0, pm0 / eta, pm0 * eta)
    aux = aux_req.copy()
    aux[0] = 0.0
    pbd = pe0 + aux
    mode = np.where(moving, np.where(pos, MODE_TRACTION, MODE_BRAKING), MODE_STANDSTILL)
    # ---- battery: fixed point over whole arrays ----
    QAs = P.QAs
    dis = pbd >= 0.0
    ocvt, rdt, rct = P.ocv, P.rd, P.rc
    tabs = (ocvt, rdt, rct)
    rc = _RCFilter(dt, P.R1, P.tau)
    vmin_cap = P.Vmin
    Vmax, Idmax, Icmax = P.Vmax, P.Idmax, P.Icmax
    inv2 = 0.5
    soc_prev = np.full(n, s0)
    vrc_prev = np.zeros(n)
    lo_s, hi_s = s0, s0
    fourpbd = 4.0 * pbd
    twopbd = 2.0 * pbd
    idt = dt / QAs
    converged = False
    iters = 0
    soc_old = vrc_old = None
    ds_prev = dv_prev = math.inf
    icd = icc = None
    for iters in range(1, 41):
        if iters == 1:  # constant initial states: evaluate the tables once
            ocv = np.full(n, ocvt(s0))
            R0 = np.where(dis, rdt(s0), rct(s0))
            E = ocv - vrc_prev
        else:
            ocv, rdw, rcw = _window_tables3(tabs, soc_prev, lo_s, hi_s)
            R0 = np.where(dis, rdw, rcw)
            E = ocv - vrc_prev
        den = E * E
        den -= fourpbd * R0
        np.maximum(den, 0.0, out=den)
        np.sqrt(den, out=den)
        den += E  # E + sqrt(max(E^2 - 4 P R0, 0))
        if den.min() <= 0.0:
            return None  # non-physical (OCV <= V_rc): let the scalar path handle it
        Ir = twopbd / den
        # Battery current limits.  Scalar lower bounds of the per-sample caps icd >= lb_d
        # and icc >= lb_c (worst E and R0 of the array, shrunk by 1e-12 against rounding):
        # when no current reaches them the clip below is the identity and is skipped.
        e_min = float(E.min())
        e_max = float(E.max())
        r_max = float(R0.max())
        lb_d = min((e_min - vmin_cap) / r_max, (inv2 * e_min) / r_max, Idmax) * (1.0 - 1e-12)
        lb_c = min((Vmax - e_max) / r_max, Icmax) * (1.0 - 1e-12)
        if lb_d > 0.0 and lb_c > 0.0 and float(Ir.max()) <= lb_d and float(Ir.min()) >= -lb_c:
            icd = icc = None
            I = Ir  # row 0: 2*0/den = 0
        else:
            iR0 = 1.0 / R0
            icd = np.minimum(np.minimum((E - vmin_cap) * iR0, (inv2 * E) * iR0), Idmax)
            np.maximum(icd, 0.0, out=icd)
            icc = np.minimum((Vmax - E) * iR0, Icmax)
            np.maximum(icc, 0.0, out=icc)
            I = np.clip(Ir, -icc, icd)
        I[0] = 0.0
        soc = I * idt
        np.cumsum(soc, out=soc)
        np.subtract(s0, soc, out=soc)  # soc = s0 - cumsum(I*dt)/Q
        smin = float(soc.min())
        smax = float(soc.max())
        if smin < P.soc_min or smax > P.soc_max:
            # the SOC window binds: sequential by nature -> the scalar loop from about here
            out = (soc < P.soc_min + _PREFIX_MARGIN) | (soc > P.soc_max - _PREFIX_MARGIN)
            return int(np.argmax(out)) if out.any() else 0
        vrc = rc.apply(I)
        # change of the states since the previous iteration (= input vs output states)
        if soc_old is not None:
            ds_ = float(np.max(np.abs(soc - soc_old)))
            dv_ = float(np.max(np.abs(vrc - vrc_old)))
        else:
            ds_ = dv_ = math.inf
        soc_old = soc
        vrc_old = vrc
        vrc_used = vrc_prev
        # Linear convergence with ratio r (~1e-3 here): the remaining error is about
        # change * r / (1 - r).  Stop when that estimate is below 1e-13 (SOC) / 1e-11 V.
        rs = ds_ / ds_prev if 0.0 < ds_prev < math.inf else 1.0
        rv = dv_ / dv_prev if 0.0 < dv_prev < math.inf else 1.0
        ds_prev, dv_prev = ds_, dv_
        es = ds_ * rs / (1.0 - rs) if rs < 0.5 else ds_
        ev = dv_ * rv / (1.0 - rv) if rv < 0.5 else dv_
        if (es <= 1e-13 and ev <= 1e-11) or (ds_ == 0.0 and dv_ == 0.0):
            converged = True
            break
        soc_prev = np.empty(n)
        soc_prev[0] = s0
        soc_prev[1:] = soc[:-1]
        vrc_prev = np.empty(n)
        vrc_prev[0] = 0.0
        vrc_prev[1:] = vrc[:-1]
        lo_s = min(s0, smin)  # covers soc_prev = [s0, soc[:-1]]
        hi_s = max(s0, smax)
    if not converged:
        return None
    # Final values: those of the last iteration.  Its input states (soc_prev, vrc_prev)
    # differ from the states its current produces by < 1e-13 (SOC) / 1e-11 V, so the rows
    # are consistent to that level; the decisions are the scalar step's.
    pb = pbd.copy()
    pb[0] = 0.0
    lim = lim_m
    if icd is None:  # no current reached its (lower-bounded) cap: nothing limited
        limd = limc = None
        any_lim = False
    else:
        step = dt > 0.0
        limd = dis & (Ir > icd) & step
        limc = (~dis) & (Ir < -icc) & step
        any_lim = bool(limd.any() or limc.any())
    if any_lim:
        xd = np.minimum((E - P.Vmin) / R0, E / (2.0 * R0))
        coded = np.where(xd < P.Idmax, LIMIT_BATTERY_POWER, LIMIT_BATTERY_CURRENT)
        codec = np.where((P.Vmax - E) / R0 < P.Icmax, LIMIT_BATTERY_POWER, LIMIT_BATTERY_CURRENT)
        pb = np.where(
            limd, icd * E - icd * icd * R0, np.where(limc, -(icc * E + icc * icc * R0), pb)
        )
        lim = lim_m | np.where(limd, coded, 0) | np.where(limc, codec | LIMIT_REGEN, 0)
        # reallocation when the battery limits
        pe = pe0.copy()
        pm = pm0.copy()
        T = T0.copy()
        aux_d = aux.copy()
        clamped = clamped_m.copy()
        if np.any(limd):
            m1 = limd & (pe0 <= 0.0)
            aux_d[m1] = pb[m1] - pe0[m1]
            m2 = limd & (pe0 > 0.0)
            pe_new = np.maximum(pb[m2] - aux[m2], 0.0)
            aux_d[m2] = pb[m2] - pe_new
            pe[m2] = pe_new
            pm[m2] = pe_new * eta[m2]
            T[m2] = pm[m2] / wms[m2]
            clamped |= m2
        if np.any(limc):
            pe[limc] = pb[limc] - aux[limc]
            el = eta[limc]
            pm[limc] = np.where(el > 0.0, pe[limc] / np.where(el > 0.0, el, 1.0), pe[limc])
            T[limc] = pm[limc] / wms[limc]
            clamped |= limc
    else:
        pe, pm, T, aux_d, clamped = pe0, pm0, T0, aux, clamped_m
    rotor = Jaw * wm
    if clamped.any():
        pgb_raw = (T - Jaw) * wm
        pgb_c = np.where(pgb_raw >= 0.0, pgb_raw * egb, pgb_raw / egb)
        pgb = np.where(clamped, pgb_raw, pgb_d) * mv
        pwdel = np.where(clamped, pgb_c, pwd) * mv
        gbl = pgb - pwdel
        diff = pwdel - pwd
        dpos = diff > 0.0
        # (not moving: pwd = pwdel = 0, so these are 0 there without a * mv)
        fric = np.where(dpos, diff, 0.0)
        short = np.where(dpos, 0.0, -diff)
        short += 0.0
        pwr = np.where(dpos, pwd, pwdel)
    else:
        # nothing clamped: the wheels get exactly the demand (diff = 0)
        pgb = pgb_d * mv
        pwdel = pwd * mv
        gbl = pgb - pwdel
        fric = np.zeros(n)
        short = np.zeros(n)
        pwr = pwdel
    mloss = pe - pm
    vt = E - I * R0
    pint = ocv * I
    bloss = I * I
    bloss *= R0
    bloss += vrc_used * I
    resid = pwr + fric
    resid += rotor
    resid += gbl
    resid += mloss
    resid += aux_d
    resid += bloss
    np.subtract(pint, resid, out=resid)
    if smin < 0.0 or smax > 1.0:
        lim = lim | np.where((soc < -1e-12) | (soc > 1.0 + 1e-12), LIMIT_SOC, 0)
        soc = np.clip(soc, 0.0, 1.0)
    dist = vm * dt
    np.cumsum(dist, out=dist)
    return SimResult(
        time_s=t.copy(),
        dt_s=dt,
        speed_mps=v.copy(),
        accel_mps2=a,
        distance_m=dist,
        grade_rad=th.copy(),
        rolling_force_n=f_roll,
        aero_force_n=f_aero,
        grade_force_n=f_grade,
        inertia_force_n=f_in,
        wheel_force_n=f_t,
        wheel_torque_nm=tw,
        wheel_speed_radps=ww,
        wheel_power_demand_w=pwd,
        wheel_power_w=pwr,
        gearbox_loss_w=gbl,
        motor_speed_radps=wm,
        motor_torque_nm=T,
        motor_efficiency=eta,
        motor_mech_power_w=pm,
        motor_power_w=pe,
        motor_loss_w=mloss,
        rotor_ke_power_w=rotor,
        friction_brake_power_w=fric,
        shortfall_power_w=short,
        aux_power_w=aux_d,
        battery_power_w=pb,
        battery_current_a=I,
        battery_voltage_v=vt,
        ocv_v=ocv,
        rc_voltage_v=vrc,
        battery_internal_power_w=pint,
        battery_loss_w=bloss,
        soc=soc,
        mode=np.asarray(mode, dtype=np.int64),
        limits=np.asarray(lim, dtype=np.int64),
        balance_residual_w=resid,
        solver=f'fixed-point ({iters} iterations)',
    )
