"""The streaming model's step compiled (numba): :func:`~.streaming._scalar_step`'s arithmetic in
its operand order, on arrays (no fast-math: the same numbers to the last bit,
tests/core/test_model_kernel.py compares every field over drives through every branch).

:class:`~.streaming.StreamingModel` uses it when numba can be imported and ``BEV_MODEL_JIT`` is
not ``0``; :func:`~.streaming._scalar_step` stays the reference (and the vectorized path's
loop).  Cached beside this module like :mod:`..ekf.kernel`.

Arguments (:func:`pack`): ``fp`` the :class:`~.prep._Prep` constants (``P_*`` below), ``gt``
the battery tables on their union SOC grid (rows: grid, 1 / segment width, OCV, R0 discharge,
R0 charge), ``mx``/``my``/``mz`` the motor map's axes (rows: breakpoints, 1 / widths) and values
(the loss map, else the efficiency map), ``cv`` the efficiency curve (rows: breakpoints,
1 / widths, values); the step's inputs as :func:`~.streaming._scalar_step` takes them; ``cum``
the running totals (updated in place); ``out`` the step's values in SIM_FIELDS order and the
running totals (a StepResult's fields), then soc, v_rc, charge, distance.
"""

from __future__ import annotations

import hashlib
import math
import os
import threading

import numpy as np

from .fields import (
    CUMULATIVE_FIELDS,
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
)
from .prep import MIN_MOVING_SPEED_MPS

__all__ = ['load_kernel', 'load_gain', 'pack', 'pack_gain', 'N_VALS', 'N_OUT']

(
    P_ROAD, P_A, P_B, P_C, P_FRMG, P_KAERO, P_MG, P_M, P_R, P_J4, P_U, P_EGB, P_JEM, P_WMAX,
    P_TMAX, P_PMAX, P_TREG, P_USE_LOSS, P_USE_MAP, P_IDMAX, P_VMIN, P_SOC_MIN, P_QAS, P_ICMAX,
    P_VMAX, P_SOC_MAX, P_TAU, P_R1, N_FP,
) = range(29)  # fmt: skip

N_VALS = len(SIM_FIELDS)
N_CUM = len(CUMULATIVE_FIELDS)
#: out: the step's values (SIM_FIELDS), the running totals (CUMULATIVE_FIELDS) - a StepResult's
#: fields in order - then the state: soc, v_rc, charge, distance
N_ROW = N_VALS + N_CUM
N_OUT = N_ROW + 4
MODE_INDEX = SIM_FIELDS.index('mode')
LIMITS_INDEX = SIM_FIELDS.index('limits')

_CUM = {name: i for i, name in enumerate(CUMULATIVE_FIELDS)}
C_BATTERY_ENERGY = _CUM['battery_energy_wh']
C_BATTERY_INTERNAL = _CUM['battery_internal_energy_wh']
C_REGEN = _CUM['regen_wh']
C_WHEEL_TRACTION = _CUM['wheel_traction_wh']
C_WHEEL_BRAKING = _CUM['wheel_braking_wh']
C_GEARBOX_LOSS = _CUM['gearbox_loss_wh']
C_MOTOR_LOSS = _CUM['motor_loss_wh']
C_BATTERY_LOSS = _CUM['battery_loss_wh']
C_FRICTION_BRAKE = _CUM['friction_brake_wh']
C_ROTOR_KE = _CUM['rotor_ke_wh']
C_AUX = _CUM['aux_wh']
C_SHORTFALL = _CUM['shortfall_wh']
del _CUM
REGEN_OVERSPEED = LIMIT_REGEN | LIMIT_MOTOR_SPEED

#: The constants above are compiled into the step, but numba's cache is keyed on this file's own
#: source only: a change of them in fields.py / prep.py alone would run a stale compiled copy
#: (in a source tree; an install is rebuilt with its cache).  So their fingerprint is written
#: here and checked when the kernel loads: on a mismatch it is not used (NOT_USED_BECAUSE says
#: so) until this line is updated - which changes this file and so recompiles.
CONSTANTS_FINGERPRINT = 'fe440ae4c20dc574'


def constants_fingerprint() -> str:
    """sha256 (16 hex) of every constant the step takes from other modules."""
    parts = (
        SIM_FIELDS, CUMULATIVE_FIELDS, LIMIT_BATTERY_CURRENT, LIMIT_BATTERY_POWER,
        LIMIT_MOTOR_POWER, LIMIT_MOTOR_SPEED, LIMIT_MOTOR_TORQUE, LIMIT_REGEN, LIMIT_SOC,
        MODE_BRAKING, MODE_STANDSTILL, MODE_TRACTION, MIN_MOVING_SPEED_MPS,
    )  # fmt: skip
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:16]


def _rows(t, with_y: bool) -> np.ndarray:
    """A Table1D as rows: breakpoints, 1 / widths (padded with 0), values."""
    n = len(t.x)
    a = np.zeros((3 if with_y else 2, n))
    a[0] = t.x
    a[1, : n - 1] = t._invdx[: n - 1] if n > 1 else []
    if with_y:
        a[2] = t.y
    return a


def pack(P):
    """(fp, gt, mx, my, mz, cv) of a :class:`~.prep._Prep` (see the module doc)."""
    fp = np.zeros(N_FP)
    vals = {
        P_ROAD: 1.0 if P.road else 0.0, P_A: P.A, P_B: P.B, P_C: P.C, P_FRMG: P.frMg,
        P_KAERO: P.kaero, P_MG: P.Mg, P_M: P.M, P_R: P.R, P_J4: P.J4, P_U: P.U, P_EGB: P.egb,
        P_JEM: P.Jem, P_WMAX: P.wmax, P_TMAX: P.Tmax, P_PMAX: P.Pmax, P_TREG: P.Treg,
        P_USE_LOSS: 1.0 if P.use_loss else 0.0, P_USE_MAP: 1.0 if P.use_map else 0.0,
        P_IDMAX: P.Idmax, P_VMIN: P.Vmin, P_SOC_MIN: P.soc_min, P_QAS: P.QAs,
        P_ICMAX: P.Icmax, P_VMAX: P.Vmax, P_SOC_MAX: P.soc_max, P_TAU: P.tau, P_R1: P.R1,
    }  # fmt: skip
    for k, v in vals.items():
        fp[k] = v
    g = _rows(P.grid, False)
    gt = np.zeros((5, g.shape[1]))
    gt[:2] = g
    gt[2], gt[3], gt[4] = P.ocv.y, P.rd.y, P.rc.y
    m = P.lmap if P.use_loss else (P.emap if P.use_map else None)
    if m is not None:
        mx, my, mz = _rows(m.tx, False), _rows(m.ty, False), np.array(m.z, dtype=float)
    else:
        mx, my, mz = np.zeros((2, 1)), np.zeros((2, 1)), np.zeros((1, 1))
    cv = _rows(P.ecurve, True) if (P.ecurve is not None) else np.zeros((3, 1))
    return fp, gt, mx, my, mz, cv


# ---- the step, as plain Python (compiled by load_kernel) -----------------------------------


def _index(t, x):
    """Table1D.index on rows (breakpoints, 1 / widths)."""
    xs = t[0]
    n = xs.shape[0]
    if n == 1:
        return 0, 0.0
    lo = 0
    hi = n
    while lo < hi:  # bisect_right
        mid = (lo + hi) // 2
        if x < xs[mid]:
            hi = mid
        else:
            lo = mid + 1
    i = lo - 1
    if i < 0:
        i = 0
    elif i > n - 2:
        i = n - 2
    w = (x - xs[i]) * t[1, i]
    if w < 0.0:
        w = 0.0
    elif w > 1.0:
        w = 1.0
    return i, w


def _at(ys, n, i, w):
    if n == 1:
        return ys[0]
    y0 = ys[i]
    return y0 + w * (ys[i + 1] - y0)


def _map(mx, my, mz, x, y):
    """Map2D.__call__."""
    i, wx = _index(mx, x)
    j, wy = _index(my, y)
    nx = mx.shape[1]
    ny = my.shape[1]
    i1 = i + 1 if nx > 1 else i
    j1 = j + 1 if ny > 1 else j
    a = mz[i, j] + wy * (mz[i, j1] - mz[i, j])
    b = mz[i1, j] + wy * (mz[i1, j1] - mz[i1, j])
    return a + wx * (b - a)


def _eta(fp, mx, my, mz, cv, w, T):
    """_Prep.eta."""
    if fp[P_USE_MAP] != 0.0:
        return _map(mx, my, mz, w, abs(T))
    i, u = _index(cv, abs(T * w) / fp[P_PMAX])
    return _at(cv[2], cv.shape[1], i, u)


def _step(fp, gt, mx, my, mz, cv, v0, v1, dt, th, aux, soc_prev, vrc, q, t, dist, soc0, preg,
          cum, out):  # fmt: skip
    lim = 0
    vm = 0.5 * (v0 + v1)
    use_loss = fp[P_USE_LOSS] != 0.0
    f_roll = f_aero = f_grade = f_in = f_t = tw = ww = pwd = 0.0
    wm = awm = Jaw = T = pm = pe = tgb_d = pgb_d = 0.0
    eta = 0.0
    if dt > 0.0 and vm > MIN_MOVING_SPEED_MPS:
        moving = True
        v2 = (v0 * v0 + v0 * v1 + v1 * v1) / 3.0
        a = (v1 - v0) / dt
        if fp[P_ROAD] != 0.0:
            f_roll = fp[P_A]
            f_aero = fp[P_B] * vm + fp[P_C] * v2
        else:
            f_roll = fp[P_FRMG] * math.cos(th)
            f_aero = fp[P_KAERO] * v2
        f_grade = fp[P_MG] * math.sin(th)
        f_in = fp[P_M] * a
        f_t = f_roll + f_aero + f_grade + f_in
        R = fp[P_R]
        ww = vm / R
        aw = a / R
        tw = f_t * R + fp[P_J4] * aw
        pwd = tw * ww
        wm = fp[P_U] * ww
        awm = fp[P_U] * aw
        egb = fp[P_EGB]
        pgb_d = pwd / egb if pwd >= 0.0 else pwd * egb
        tgb_d = pgb_d / wm
        Jaw = fp[P_JEM] * awm
        tdem = tgb_d + Jaw
        pbind = False
        if wm > fp[P_WMAX]:
            tup = 0.0
            tlo = 0.0
            over = True
        else:
            over = False
            tup = fp[P_TMAX]
            x = fp[P_PMAX] / wm
            if x < tup:
                tup = x
                pbind = True
            tlo = tup
            if fp[P_TREG] < tlo:
                tlo = fp[P_TREG]
            x = preg / wm
            if x < tlo:
                tlo = x
        if tdem > tup:
            T = tup
            clamped = True
            if over:
                lim |= LIMIT_MOTOR_SPEED
            elif pbind:
                lim |= LIMIT_MOTOR_POWER
            else:
                lim |= LIMIT_MOTOR_TORQUE
        elif tdem < -tlo:
            T = -tlo
            clamped = True
            lim |= REGEN_OVERSPEED if over else LIMIT_REGEN
        else:
            T = tdem
            clamped = False
        pm = T * wm
        if use_loss:
            pe = pm + _map(mx, my, mz, wm, abs(T))
            if pm > 0.0:
                eta = pm / pe
            elif pm < 0.0 and pe < 0.0:
                eta = pe / pm
            else:
                eta = 0.0
        else:
            eta = _eta(fp, mx, my, mz, cv, wm, T)
            pe = pm / eta if pm >= 0.0 else pm * eta
        mode = MODE_TRACTION if pwd >= 0.0 else MODE_BRAKING
    else:
        moving = False
        a = (v1 - v0) / dt if dt > 0.0 else 0.0
        eta = 0.0 if use_loss else _eta(fp, mx, my, mz, cv, 0.0, 0.0)
        clamped = False
        mode = MODE_STANDSTILL
    if dt <= 0.0:
        aux = 0.0
    pbd = pe + aux
    # ---- battery ----
    ng = gt.shape[1]
    i, w = _index(gt, soc_prev)
    ocv = _at(gt[2], ng, i, w)
    E = ocv - vrc
    blim = 0
    if dt <= 0.0:
        R0 = _at(gt[3], ng, i, w)
        I = 0.0
        pb = 0.0
        limited = 0
    else:
        R0 = _at(gt[3], ng, i, w) if pbd >= 0.0 else _at(gt[4], ng, i, w)
        r = E * E - 4.0 * R0 * pbd
        if 0.0 > r:  # Python's max(r, 0.0) (r kept when NaN)
            r = 0.0
        den = E + math.sqrt(r)
        Ir = 2.0 * pbd / den if den > 0.0 else 0.0
        pb = pbd
        I = Ir
        limited = 0
        if pbd >= 0.0:
            icap = fp[P_IDMAX]
            code = LIMIT_BATTERY_CURRENT
            x = (E - fp[P_VMIN]) / R0
            if x < icap:
                icap = x
                code = LIMIT_BATTERY_POWER
            x = E / (2.0 * R0)
            if x < icap:
                icap = x
                code = LIMIT_BATTERY_POWER
            x = (soc_prev - fp[P_SOC_MIN]) * fp[P_QAS] / dt
            if x < icap:
                icap = x
                code = LIMIT_SOC
            if icap < 0.0:
                icap = 0.0
            if Ir > icap:
                I = icap
                pb = icap * E - icap * icap * R0
                limited = 1
                blim = code
        else:
            icap = fp[P_ICMAX]
            code = LIMIT_BATTERY_CURRENT
            x = (fp[P_VMAX] - E) / R0
            if x < icap:
                icap = x
                code = LIMIT_BATTERY_POWER
            x = (fp[P_SOC_MAX] - soc_prev) * fp[P_QAS] / dt
            if x < icap:
                icap = x
                code = LIMIT_SOC
            if icap < 0.0:
                icap = 0.0
            if Ir < -icap:
                I = -icap
                pb = -(icap * E + icap * icap * R0)
                limited = 2
                blim = code | LIMIT_REGEN
    lim |= blim
    if limited == 1:
        if pe <= 0.0:
            aux_d = pb - pe
        else:
            pe_new = pb - aux
            if pe_new < 0.0:
                pe_new = 0.0
            aux_d = pb - pe_new
            pe = pe_new
            pm = pe * eta
            T = pm / wm
            clamped = True
    elif limited == 2:
        aux_d = aux
        pe = pb - aux
        pm = pe / eta if eta > 0.0 else pe
        T = pm / wm
        clamped = True
    else:
        aux_d = aux
    # ---- back to the wheels ----
    if moving:
        rotor = Jaw * wm
        if clamped:
            pgb = (T - Jaw) * wm
            pwdel = pgb * fp[P_EGB] if pgb >= 0.0 else pgb / fp[P_EGB]
        else:
            pgb = pgb_d
            pwdel = pwd
        gbl = pgb - pwdel
        diff = pwdel - pwd
        if diff > 0.0:
            fric = diff
            short = 0.0
            pwr = pwd
        else:
            fric = 0.0
            short = 0.0 - diff
            pwr = pwdel
    else:
        rotor = gbl = fric = short = pwr = 0.0
    mloss = pe - pm
    vt = E - I * R0
    pint = ocv * I
    bloss = I * I * R0 + vrc * I
    resid = pint - (pwr + fric + rotor + gbl + mloss + aux_d + bloss)
    # ---- state update ----
    if dt > 0.0:
        k = dt / 3600.0
        cum[C_BATTERY_ENERGY] += pb * k
        cum[C_BATTERY_INTERNAL] += pint * k
        if pb < 0.0:
            cum[C_REGEN] -= pb * k
        if pwr > 0.0:
            cum[C_WHEEL_TRACTION] += pwr * k
        else:
            cum[C_WHEEL_BRAKING] -= pwr * k
        cum[C_GEARBOX_LOSS] += gbl * k
        cum[C_MOTOR_LOSS] += mloss * k
        cum[C_BATTERY_LOSS] += bloss * k
        cum[C_FRICTION_BRAKE] += fric * k
        cum[C_ROTOR_KE] += rotor * k
        cum[C_AUX] += aux_d * k
        cum[C_SHORTFALL] += short * k
        x = dt / fp[P_TAU]
        vrc_new = vrc * math.exp(-x) - fp[P_R1] * math.expm1(-x) * I
        q = q + I * dt
        soc = soc0 - q / fp[P_QAS]
        dist = dist + vm * dt
    else:
        vrc_new = vrc
        soc = soc_prev
    if soc < 0.0:
        if soc < -1e-12:
            lim |= LIMIT_SOC
        soc = 0.0
    elif soc > 1.0:
        if soc > 1.0 + 1e-12:
            lim |= LIMIT_SOC
        soc = 1.0
    vals = (
        t, dt, v1, a, dist, th, f_roll, f_aero, f_grade, f_in, f_t, tw, ww, pwd, pwr, gbl, wm,
        T, eta, pm, pe, mloss, rotor, fric, short, aux_d, pb, I, vt, ocv, vrc_new, pint, bloss,
        soc, float(mode), float(lim), resid,
    )  # fmt: skip
    for j in range(len(vals)):
        out[j] = vals[j]
    for j in range(N_CUM):
        out[N_VALS + j] = cum[j]
    out[N_ROW] = soc
    out[N_ROW + 1] = vrc_new
    out[N_ROW + 2] = q
    out[N_ROW + 3] = dist


# the chain's gain dP_battery / dP_wheel (core.calibration.ChainGain): constants G_*
G_H, G_EGB, G_PMAX, G_USE_LOSS, G_USE_MAP, N_GP = range(6)


def pack_gain(gain):
    """(gp, mx, my, mz, cv) of a :class:`~..calibration.chain.ChainGain`."""
    gp = np.zeros(N_GP)
    gp[G_H] = gain.h
    gp[G_EGB] = gain.egb
    gp[G_PMAX] = gain.pmax
    gp[G_USE_LOSS] = 1.0 if gain.lmap is not None else 0.0
    gp[G_USE_MAP] = 1.0 if gain.emap is not None else 0.0
    m = gain.lmap if gain.lmap is not None else gain.emap
    if m is not None:
        mx, my, mz = _rows(m.tx, False), _rows(m.ty, False), np.array(m.z, dtype=float)
    else:
        mx, my, mz = np.zeros((2, 1)), np.zeros((2, 1)), np.zeros((1, 1))
    cv = _rows(gain.ecurve, True) if gain.ecurve is not None else np.zeros((3, 1))
    return gp, mx, my, mz, cv


def _pe(gp, mx, my, mz, cv, w, T):
    """ChainGain._pe."""
    pm = T * w
    if gp[G_USE_LOSS] != 0.0:
        return pm + _map(mx, my, mz, w, abs(T))
    if gp[G_USE_MAP] != 0.0:
        eta = _map(mx, my, mz, w, abs(T))
    else:
        i, u = _index(cv, abs(pm) / gp[G_PMAX])
        eta = _at(cv[2], cv.shape[1], i, u)
    return pm / eta if pm >= 0.0 else pm * eta


def _gain(gp, mx, my, mz, cv, w, T, pwd):
    """ChainGain.__call__ after its standstill / clamp test."""
    h = gp[G_H]
    dm = (_pe(gp, mx, my, mz, cv, w, T + h) - _pe(gp, mx, my, mz, cv, w, T - h)) / (2.0 * h * w)
    return dm / gp[G_EGB] if pwd >= 0.0 else dm * gp[G_EGB]


_KERNEL = None
_GAIN = None
_TRIED = False
_LOCK = threading.Lock()
_LOADER = None  # the thread loading it (its _try_once builds a ChainGain, which asks again)
#: why the compiled step is not in use ('' when it is, or before load_kernel ran)
NOT_USED_BECAUSE = ''


def load_gain():
    """The compiled chain gain (:func:`_gain`), or None as :func:`load_kernel`."""
    load_kernel()
    return _GAIN


def load_kernel():
    """The compiled step, or None (numba missing or failing, or ``BEV_MODEL_JIT=0``; the
    reason in :data:`NOT_USED_BECAUSE`)."""
    global _KERNEL, _GAIN, _TRIED, NOT_USED_BECAUSE, _LOADER
    if _TRIED:
        return _KERNEL
    if _LOADER == threading.get_ident():
        return None  # asked again while loading (the self-check's ChainGain): its Python gain
    with _LOCK:  # one compilation; another thread waits for it
        if not _TRIED:
            _LOADER = threading.get_ident()
            try:
                _KERNEL, _GAIN, NOT_USED_BECAUSE = _load()
            finally:
                _LOADER = None
            _TRIED = True
    return _KERNEL


def _load():
    """(step, gain, '') or (None, None, why not)."""
    if os.environ.get('BEV_MODEL_JIT', '1') == '0':
        return None, None, 'BEV_MODEL_JIT=0'
    fp = constants_fingerprint()
    if fp != CONSTANTS_FINGERPRINT:
        return (
            None,
            None,
            (
                f'the constants of core/model/fields.py or prep.py changed (fingerprint {fp}, '
                f'core/model/kernel.py has {CONSTANTS_FINGERPRINT}): update CONSTANTS_FINGERPRINT '
                'there'
            ),
        )
    try:
        import numba
    except Exception as exc:  # noqa: BLE001 - ImportError, or a broken llvmlite (OSError)
        return None, None, f'numba not importable ({type(exc).__name__}: {exc})'
    try:
        opts = dict(cache=True, nogil=True)
        g = globals()
        for name in ('_index', '_at', '_map', '_eta', '_pe'):
            g[name] = numba.njit(**opts)(g[name])
        kernel = numba.njit(**opts)(_step)
        gain = numba.njit(**opts)(_gain)
        _try_once(kernel, gain)
    except Exception as exc:  # noqa: BLE001 - any failure: the Python step (same numbers)
        return None, None, f'compiling failed: {type(exc).__name__}: {exc}'
    return kernel, gain, ''


def _try_once(kernel, gain) -> None:
    """Compile (or load from the cache) now on the bundled preset: a failure shows here."""
    from ..vehicle import load_vehicle
    from .prep import _Prep

    P = _Prep(load_vehicle('bmw_i3_2014'))
    cum = np.zeros(len(CUMULATIVE_FIELDS))
    out = np.zeros(N_OUT)
    args = pack(P)
    kernel(*args, 10.0, 11.0, 0.1, 0.0, 300.0, 0.8, 0.0, 0.0, 1.0, 0.0, 0.8, P.Preg, cum, out)
    if not (math.isfinite(out[N_ROW]) and out[SIM_FIELDS.index('battery_power_w')] > 0.0):
        raise RuntimeError('the compiled model step failed its self-check')
    from ..calibration.chain import ChainGain

    g = gain(*pack_gain(ChainGain(P.p)), 500.0, 50.0, 10000.0)
    if not (math.isfinite(g) and g > 1.0):
        raise RuntimeError('the compiled chain gain failed its self-check')
