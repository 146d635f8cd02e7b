"""The SOC EKF's step compiled (numba): the arithmetic of :class:`~.soc_ekf.SocEkf`'s float
back-end from the prediction to the Cholesky test, in one call on arrays.

Why: an offline chain (``bev fleet``) spends most of its time in this step, and a step of the
float back-end is ~100 Python-level operations on a few states (~33 us).  The same arithmetic
compiled costs ~1 us; what remains in Python are the rules around it (input checks, at-rest
readings, divergence, repair, outputs).  The kernel does the float back-end's operations in the
float back-end's order (no fast-math, so every sum and product is rounded as in Python and the
numbers are the same to the last bit: tests/core/test_ekf_kernel.py compares every output of
both paths over drives with every optional state).

Used by ``EkfConfig.backend='fast'`` when numba can be imported, the configuration is one the
kernel covers (no consider states, smoothed tables, no adaptive R) and ``BEV_EKF_JIT`` is not
``0``; otherwise the float back-end runs as before (``backend='lists'`` forces it).  Compiled
code is cached beside this module (numba's ``cache=True``; a user cache directory when that is
not writable), so a process after the first loads it in a fraction of a second.

Layout of the arguments (built by :func:`pack_tables` / :func:`pack_params`):

* ``tab``: rows 0 grid, 1 segment widths (padded), 2-4 the three tables' values (OCV, R0
  discharge, R0 charge), 5-7 their slopes (:class:`~.tables.SmoothedTables`);
* ``ip``: state indices ``n, ir, ic, i2, ih, ib`` (-1: state absent);
* ``fp``: the constants, see the ``F_*`` indices below (temperature factors refreshed by
  :meth:`SocEkf._set_temperature`);
* ``out``: what the step gives back, see the ``O_*`` indices.
"""

from __future__ import annotations

import math
import os
import threading

import numpy as np

__all__ = ['load_kernel', 'pack_tables', 'pack_params']

# fp indices
(
    F_TAU,
    F_R1,
    F_QNOM,
    F_TF,
    F_TRC,
    F_TRC2,
    F_OCV_DT,
    F_HV,
    F_SB,
    F_SC,
    F_VAR_I,
    F_VAR_MODEL_I,
    F_BIAS_STD,
    F_BIAS_T,
    F_Q_SOC,
    F_Q_VRC,
    F_Q_R0,
    F_Q_CAP,
    F_RC2_TAU,
    F_RC2_R,
    F_HYST_RATE,
    F_Q_HYST,
    F_B_TAU,
    F_RV0,
    F_CORR_T,
    F_MODEL_I_STD,
    F_GATE,
    F_RATE_SIGMA,
    F_RATE,
    F_RATE_ALWAYS,
    F_CONV_STD,
    F_SOC_MIN,
    F_SOC_MAX,
    F_S_MIN,
    F_S_MAX,
    F_C_MIN,
    F_C_MAX,
    F_EIG_FLOOR,
    F_SLOPE_MIN,
    N_FP,
) = range(40)

# out indices
(
    O_Y,
    O_S,
    O_NIS,
    O_ACCEPTED,
    O_WEIGHT,
    O_CHOL_FAILED,
    O_NONFINITE,
    O_R0T,
    # the final state's values an EkfOutput carries (0 where a state is absent)
    O_SOC,
    O_P_SOC,
    O_V1,
    O_P_V1,
    O_S_R0,
    O_P_S_R0,
    O_C,
    O_P_C,
    O_V2,
    O_H,
    O_P_B,
    N_OUT,
) = range(20)


def pack_tables(tab) -> np.ndarray:
    """The :class:`~.tables.SmoothedTables` of OCV, R0 discharge, R0 charge as one array."""
    n = tab.n
    a = np.zeros((8, n))
    a[0] = tab.grid
    dx = list(tab.dx) + [0.0] * (n - len(tab.dx))
    a[1] = dx[:n]
    for k in range(3):
        a[2 + k] = tab.val[k]
        a[5 + k] = tab.der[k]
    return a


def pack_params(ekf, fp: np.ndarray) -> None:
    """Fill ``fp`` with the constants of ``ekf`` (a :class:`~.soc_ekf.SocEkf`) as they are now
    (its temperature factors included)."""
    cfg = ekf.cfg
    fp[F_TAU] = ekf._tau
    fp[F_R1] = ekf._r1
    fp[F_QNOM] = ekf._q_nom
    fp[F_TF] = ekf._tf
    fp[F_TRC] = ekf._trc
    fp[F_TRC2] = ekf._trc2
    fp[F_OCV_DT] = ekf._ocv_dt
    fp[F_HV] = ekf._hv
    fp[F_SB] = ekf._sb
    fp[F_SC] = ekf._sc
    fp[F_VAR_I] = cfg.current_noise_std_a**2
    fp[F_VAR_MODEL_I] = cfg.model_current_std_a**2
    fp[F_BIAS_STD] = cfg.current_bias_std_a
    fp[F_BIAS_T] = cfg.current_bias_corr_time_s
    fp[F_Q_SOC] = cfg.q_soc_per_s
    fp[F_Q_VRC] = cfg.q_vrc_per_s
    fp[F_Q_R0] = cfg.q_r0_scale_per_s
    fp[F_Q_CAP] = cfg.q_capacity_scale_per_s
    fp[F_RC2_TAU] = cfg.rc2_tau_s
    fp[F_RC2_R] = cfg.rc2_r_ohm
    fp[F_HYST_RATE] = cfg.hysteresis_rate_per_ah
    fp[F_Q_HYST] = cfg.q_hysteresis_per_s
    fp[F_B_TAU] = cfg.model_error_tau_s
    fp[F_RV0] = cfg.voltage_noise_std_v**2 + cfg.voltage_model_std_v**2
    fp[F_CORR_T] = cfg.voltage_corr_time_s
    fp[F_MODEL_I_STD] = cfg.model_current_std_a
    fp[F_GATE] = ekf._gate
    fp[F_RATE_SIGMA] = cfg.max_soc_rate_sigma_per_s
    fp[F_RATE] = cfg.max_soc_rate_per_s
    fp[F_RATE_ALWAYS] = 1.0 if cfg.max_soc_rate_always else 0.0
    fp[F_CONV_STD] = cfg.convergence_soc_std
    fp[F_SOC_MIN] = cfg.soc_min
    fp[F_SOC_MAX] = cfg.soc_max
    fp[F_S_MIN] = cfg.r0_scale_min
    fp[F_S_MAX] = cfg.r0_scale_max
    fp[F_C_MIN] = cfg.capacity_scale_min
    fp[F_C_MAX] = cfg.capacity_scale_max
    fp[F_EIG_FLOOR] = cfg.p_eig_floor
    fp[F_SLOPE_MIN] = cfg.ocv_slope_min_v


# ---- the step, as plain Python (compiled by load_kernel) -----------------------------------
# Every expression keeps the float back-end's operand order (soc_ekf.py: _process,
# _predict_lists, _clamp, _measurement, _r_meas, _gain, _bound, _apply, _repair's test).


def _index(tab, s):
    g = tab[0]
    n = g.shape[0]
    if n == 1:
        return 0, 0.0
    lo = 0
    hi = n
    while lo < hi:  # bisect_right
        mid = (lo + hi) // 2
        if s < g[mid]:
            hi = mid
        else:
            lo = mid + 1
    i = lo - 1
    if i < 0:
        return 0, 0.0
    if i > n - 2:
        return n - 2, 1.0
    return i, (s - g[i]) / tab[1, i]


def _value(tab, k, i, w):
    v = tab[2 + k]
    if tab.shape[1] == 1:
        return v[0]
    d = tab[5 + k]
    d0 = d[i]
    return v[i] + tab[1, i] * w * (d0 + 0.5 * (d[i + 1] - d0) * w)


def _slope(tab, k, i, w):
    d = tab[5 + k]
    if tab.shape[1] == 1:
        return d[0]
    return d[i] + w * (d[i + 1] - d[i])


def _pymax(a, b):
    # Python's max(a, b): a unless b > a (NaN: a)
    return b if b > a else a


def _pymin(a, b):
    return b if b < a else a


def _clamp(x, ip, fp):
    s = x[0]
    x[0] = fp[F_SOC_MIN] if s < fp[F_SOC_MIN] else (fp[F_SOC_MAX] if s > fp[F_SOC_MAX] else s)
    ir = ip[1]
    if ir >= 0:
        x[ir] = _pymin(fp[F_S_MAX], _pymax(fp[F_S_MIN], x[ir]))
    ic = ip[2]
    if ic >= 0:
        x[ic] = _pymin(fp[F_C_MAX], _pymax(fp[F_C_MIN], x[ic]))
    ih = ip[4]
    if ih >= 0:
        v = x[ih]
        x[ih] = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)


def _step(x, P, tab, ip, fp, dt, current, z, has_z, measured, H, PHt, K, L, out):
    n = ip[0]
    ir = ip[1]
    ic = ip[2]
    i2 = ip[3]
    ih = ip[4]
    ib = ip[5]
    # ---- process (soc_ekf._process) and prediction (_predict_lists)
    tau = fp[F_TAU]
    r1 = fp[F_R1]
    a = math.exp(-dt / tau) if (tau > 0.0 and r1 > 0.0) else 0.0
    b = r1 * fp[F_TRC] * (1.0 - a)
    k = dt / (3600.0 * fp[F_QNOM])
    var_i = fp[F_VAR_I]
    if not measured:
        var_i += fp[F_VAR_MODEL_I]
    c = 1.0
    f = 0.0
    u0 = 0.0
    if ic >= 0:
        c = x[ic]
        f = -current * k
    else:
        u0 = -k * current
    kc = k * c
    bias_rate = fp[F_BIAS_STD] / (3600.0 * fp[F_QNOM]) * c
    if ic >= 0:  # F = D G, G = I + f e0 e_ic^T
        x[0] = x[0] + f * x[ic]
        for j in range(n):
            P[0, j] = P[0, j] + f * P[ic, j]
        for i in range(n):
            P[i, 0] += f * P[i, ic]
    # D and u per state (D = 1, u = 0 where not set)
    for i in range(n):
        H[i] = 1.0  # H holds D here
        K[i] = 0.0  # K holds u here
    H[1] = a
    K[1] = b * current
    K[0] = u0
    q01 = -kc * b * var_i
    a2 = 0.0
    b2 = 0.0
    if i2 >= 0:
        a2 = math.exp(-dt / fp[F_RC2_TAU])
        b2 = fp[F_RC2_R] * fp[F_TRC2] * (1.0 - a2)
        H[i2] = a2
        K[i2] = b2 * current
    if ih >= 0:
        ah = math.exp(-fp[F_HYST_RATE] * abs(current) * dt / 3600.0)
        H[ih] = ah
        K[ih] = -(1.0 - ah) * (1.0 if current > 0.0 else (-1.0 if current < 0.0 else 0.0))
    phi = 0.0
    if ib >= 0:
        phi = math.exp(-dt / fp[F_B_TAU])
        H[ib] = phi
    for i in range(n):
        x[i] = H[i] * x[i] + K[i]
    # Q in L (scratch until the Cholesky test), then P = d_i d_j p_ij + q_ij entry by entry
    for i in range(n):
        for j in range(n):
            L[i, j] = 0.0
    _fill_q(L, fp, ip, dt, var_i, kc, bias_rate, b, a2, b2, phi, q01)
    for i in range(n):
        di = H[i]
        for j in range(n):
            P[i, j] = di * H[j] * P[i, j] + L[i, j]
    _clamp(x, ip, fp)
    # ---- measurement (soc_ekf._measurement)
    i, w = _index(tab, x[0])
    kt = 1 if current >= 0.0 else 2
    ocv = _value(tab, 0, i, w)
    r0t = _value(tab, kt, i, w) * fp[F_TF]
    d = _slope(tab, 0, i, w)
    if d < fp[F_SLOPE_MIN]:
        d = fp[F_SLOPE_MIN]
    dr0 = _slope(tab, kt, i, w) * fp[F_TF]
    s = x[ir] if ir >= 0 else 1.0
    h = ocv + fp[F_OCV_DT] - x[1] - s * r0t * current
    for j in range(n):
        H[j] = 0.0
    H[0] = d - s * dr0 * current
    H[1] = -1.0
    if ir >= 0:
        H[ir] = -r0t * current
    if i2 >= 0:
        h -= x[i2]
        H[i2] = -1.0
    if ih >= 0:
        h += fp[F_HV] * x[ih]
        H[ih] = fp[F_HV]
    if ib >= 0:
        h += x[ib]
        H[ib] = 1.0
    # ---- R (_r_meas)
    Rv = fp[F_RV0]
    sc = fp[F_SC]
    if sc > 0.0:
        Rv += sc * sc * 2.0 * fp[F_CORR_T] / _pymax(dt, 0.01)
    if not measured:
        v = s * r0t * fp[F_MODEL_I_STD]
        Rv += v * v
    # ---- gain (_gain)
    S = Rv
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += P[i, j] * H[j]
        PHt[i] = acc
        S += H[i] * acc
    accepted = 0.0
    y = 0.0
    nis = 0.0
    weight = 1.0
    if has_z:
        y = z - h
        nis = y * y / S
        if nis <= fp[F_GATE]:
            accepted = 1.0
            Rv0 = Rv
            # evidence bound (_bound)
            p_soc = P[0, 0]
            ph0 = PHt[0]
            sd = math.sqrt(p_soc) if p_soc > 0.0 else 0.0
            dte = _pymax(dt, 0.01)
            have = False
            lim = 0.0
            if fp[F_RATE_SIGMA] > 0.0:
                lim = fp[F_RATE_SIGMA] * sd * dte
                have = True
            if fp[F_RATE] > 0.0 and (sd < fp[F_CONV_STD] or fp[F_RATE_ALWAYS] != 0.0):
                v = fp[F_RATE] * dte
                lim = _pymin(lim, v) if have else v
                have = True
            if have:
                move = abs(ph0 * y) / S
                if not (move <= lim or lim <= 0.0):
                    dR = abs(ph0 * y) / lim - S
                    Rv = Rv + dR
                    S = S + dR
            weight = Rv0 / Rv
            # update (_apply): K = PHt / S, Joseph form on the upper triangle, mirrored
            for i in range(n):
                K[i] = PHt[i] / S
            for i in range(n):
                x[i] = x[i] + K[i] * y
            for i in range(n):
                ki = K[i]
                ui = PHt[i]
                sk = S * ki
                for j in range(i, n):
                    v = P[i, j] - ki * PHt[j] - ui * K[j] + sk * K[j]
                    P[i, j] = v
                    P[j, i] = v
    _clamp(x, ip, fp)
    # ---- Cholesky test (_repair without symmetrising: P is exactly symmetric here)
    floor = fp[F_EIG_FLOOR]
    failed = 0.0
    for i in range(n):
        for j in range(i):
            acc = 0.0
            for q in range(j):
                acc += L[i, q] * L[j, q]
            L[i, j] = (P[i, j] - acc) / L[j, j]
        acc = 0.0
        for q in range(i):
            acc += L[i, q] * L[i, q]
        dd = P[i, i] - acc
        if not dd > floor:
            failed = 1.0
            break
        L[i, i] = math.sqrt(dd)
    nonfinite = 0.0
    for i in range(n):
        if not math.isfinite(x[i]):
            nonfinite = 1.0
    # the output's R0 table value at the final SOC (soc_ekf._r0_table)
    i, w = _index(tab, x[0])
    out[O_R0T] = _value(tab, kt, i, w) * fp[F_TF]
    out[O_Y] = y
    out[O_S] = S
    out[O_NIS] = nis
    out[O_ACCEPTED] = accepted
    out[O_WEIGHT] = weight
    out[O_CHOL_FAILED] = failed
    out[O_NONFINITE] = nonfinite
    out[O_SOC] = x[0]
    out[O_P_SOC] = P[0, 0]
    out[O_V1] = x[1]
    out[O_P_V1] = P[1, 1]
    out[O_S_R0] = x[ir] if ir >= 0 else 0.0
    out[O_P_S_R0] = P[ir, ir] if ir >= 0 else 0.0
    out[O_C] = x[ic] if ic >= 0 else 0.0
    out[O_P_C] = P[ic, ic] if ic >= 0 else 0.0
    out[O_V2] = x[i2] if i2 >= 0 else 0.0
    out[O_H] = x[ih] if ih >= 0 else 0.0
    out[O_P_B] = P[ib, ib] if ib >= 0 else 0.0


def _fill_q(Q, fp, ip, dt, var_i, kc, bias_rate, b, a2, b2, phi, q01):
    """Q's non-zero entries (soc_ekf._process's Q) into the zeroed Q."""
    ir = ip[1]
    ic = ip[2]
    i2 = ip[3]
    ih = ip[4]
    ib = ip[5]
    Q[0, 0] = fp[F_Q_SOC] * dt + kc * kc * var_i + bias_rate * bias_rate * fp[F_BIAS_T] * dt
    Q[1, 1] = fp[F_Q_VRC] * dt + b * b * var_i
    Q[0, 1] = q01
    Q[1, 0] = q01
    if ir >= 0:
        Q[ir, ir] = fp[F_Q_R0] * dt
    if ic >= 0:
        Q[ic, ic] = fp[F_Q_CAP] * dt
    if i2 >= 0:
        Q[i2, i2] = fp[F_Q_VRC] * dt + b2 * b2 * var_i
        q = -kc * b2 * var_i
        Q[0, i2] = q
        Q[i2, 0] = q
        q = b * b2 * var_i
        Q[1, i2] = q
        Q[i2, 1] = q
    if ih >= 0:
        Q[ih, ih] = fp[F_Q_HYST] * dt
    if ib >= 0:
        sb = fp[F_SB]
        Q[ib, ib] = sb * sb * (1.0 - phi * phi)


_KERNEL = None
_TRIED = False
_LOCK = threading.Lock()
#: why the compiled step is not in use ('' when it is, or before load_kernel ran)
NOT_USED_BECAUSE = ''


def _try_once(kernel) -> None:
    """Compile (or load from the cache) now, on a two-state dummy: a failure shows here, not
    in a filter's first step."""
    n = 2
    tab = np.zeros((8, 3))
    tab[0] = (0.0, 0.5, 1.0)
    tab[1, :2] = 0.5
    tab[2] = (3.0, 3.5, 4.0)
    ip = np.array([n, -1, -1, -1, -1, -1], dtype=np.int64)
    fp = np.zeros(N_FP)
    fp[F_QNOM] = 1.0
    fp[F_SOC_MAX] = 1.0
    fp[F_GATE] = 1e9
    fp[F_RV0] = 1.0
    x = np.array([0.5, 0.0])
    P = np.eye(n)
    w = (np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((n, n)))
    out = np.zeros(N_OUT)
    kernel(x, P, tab, ip, fp, 0.1, 1.0, 3.5, True, True, *w, out)
    if not (math.isfinite(out[O_S]) and out[O_ACCEPTED] == 1.0):
        raise RuntimeError('the compiled EKF step failed its self-check')


def load_kernel():
    """The compiled step, or None (numba missing or failing, or ``BEV_EKF_JIT=0``; the reason
    in :data:`NOT_USED_BECAUSE`)."""
    global _KERNEL, _TRIED, NOT_USED_BECAUSE
    if _TRIED:
        return _KERNEL
    with _LOCK:  # one compilation; another thread waits for it
        if not _TRIED:
            _KERNEL, NOT_USED_BECAUSE = _load()
            _TRIED = True
    return _KERNEL


def _load():
    """(step, '') or (None, why not)."""
    if os.environ.get('BEV_EKF_JIT', '1') == '0':
        return None, 'BEV_EKF_JIT=0'
    try:
        import numba
    except Exception as exc:  # noqa: BLE001 - ImportError, or a broken llvmlite (OSError)
        return None, f'numba not importable ({type(exc).__name__}: {exc})'
    try:
        opts = dict(cache=True, nogil=True)
        g = globals()
        for name in ('_index', '_value', '_slope', '_pymax', '_pymin', '_clamp', '_fill_q'):
            g[name] = numba.njit(**opts)(g[name])
        kernel = numba.njit(**opts)(_step)
        _try_once(kernel)
    except Exception as exc:  # noqa: BLE001 - any failure: the Python step (same numbers)
        return None, f'compiling failed: {type(exc).__name__}: {exc}'
    return kernel, ''


def warm() -> bool:
    """Compile the step now (``make setup`` runs this once through core/jit.py, so that no
    node or test pays the compilation, ~3 s); True when the compiled step is in use."""
    from ..vehicle import load_vehicle
    from .config import EkfConfig
    from .soc_ekf import SocEkf

    ekf = SocEkf(load_vehicle('bmw_i3_2014'), EkfConfig(), soc0=0.5)
    ekf.step(0.1, 10.0, 360.0)
    return ekf._jit is not None
