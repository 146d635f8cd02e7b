"""SOC EKF on a Thevenin model with model-error, hysteresis and slow-polarisation terms.

Pure Python + numpy + filterpy, no ROS.  Model (same step convention as :mod:`core.pack`: for a
step of length ``dt`` with constant current ``I`` (+ = discharge), the states are advanced to the
end of the step and the terminal voltage is evaluated there)::

    soc_k = soc_{k-1} - c * I * dt / (3600 * Q_nom)          c = Q_nom / Q (1 if not estimated)
    v1_k  = a1 v1_{k-1} + R1 f_rc(T) (1 - a1) I              a1 = exp(-dt / tau1)
    v2_k  = a2 v2_{k-1} + R2 f_rc2(T) (1 - a2) I             a2 = exp(-dt / tau2)   (optional)
    h_k   = ah h_{k-1} - (1 - ah) sign(I)                    ah = exp(-gamma |I| dt / 3600)
    b_k   = phi b_{k-1} + w,  var(w) = sigma_b(T)^2 (1 - phi^2),  phi = exp(-dt / tau_b)
    V_k   = OCV(soc) + k_T (T - T_ocv) + H(T) h - v1 - v2 + b - s R0(soc, sign I) f_r0(T) I

``f_r0``, ``f_rc``, ``f_rc2``, ``H``, ``sigma_b`` are Arrhenius-type factors
``exp(E (1/T - 1/T_ref))`` of the battery temperature given to :meth:`SocEkf.step`.  OCV and R0
are the vehicle preset's tables, box-smoothed over +-``ocv_slope_half_width`` (:mod:`.tables`)
so that the Jacobian (the secant slope) is the exact derivative of what h(x) evaluates.  R1, tau1
and Q_nom come from the preset; everything else from :class:`EkfConfig` (the identified values
of a real pack are in :mod:`.battery_calibration`).  Every extension is off by default:
``EkfConfig()`` is the filter of the simulated pack (state ``[soc, v1, s]``), whose truth has no
model error.

State vector, in this order, each present only when configured: ``soc, v1`` (always), ``s`` (R0
table scale, ``estimate_r0``), ``c`` (inverse capacity scale, ``estimate_capacity``), ``v2``
(``rc2_r_ohm > 0``), ``h`` (``hysteresis_v > 0``), ``b`` (``model_error_std_v > 0``).
:attr:`SocEkf.state_names` lists them.

Honest uncertainty on a real pack (what the TUM i3 logs show, validate/validate_ekf.py):
the voltage model's error there is not white noise.  It is slow - offsets of 0.3-2 V that last a
whole trip - while the sample-to-sample noise is ~0.05 V.  So:

* ``b`` carries the slow model error (sigma_b(T), correlation time tau_b): the SOC cannot become
  more certain than that error allows, and the voltage informs the SOC only as fast as the error
  decorrelates.  At rest the model error is smaller (no overpotential):
  ``rest_model_error_std_v`` is b's prior at a cold start and its level after a long rest.
  ``model_error_consider`` (and ``rc2_consider`` for v2) make it a *consider* state of a
  Schmidt-Kalman filter instead: uncertainty and correlations carried, the state never corrected
  (gain row 0; Joseph form, exact for any gain).  Measured on the TUM trips (validate_ekf.py
  --part designs) both give the same cold-start figures and the estimated b slightly better
  chains, so the calibration estimates it.  What does matter: R must carry the correlated
  wander below (treated as white noise the SOC moves up to 2-6 points against the coulomb count
  in 10 s, and the 3-sigma band misses the BMS on a third of the fit trips), and the Jacobian
  must be the derivative of h(x) (see :mod:`.tables`).
* the faster wander of the model error is correlated over ``voltage_corr_time_s``: it enters R
  as its white-noise equivalent ``sigma_c^2 * 2 tau_c / dt``, so the information per second does
  not depend on the sample rate (10 Hz samples are not 10 independent readings).
* evidence bound: an update may move the SOC at most ``max_soc_rate_sigma_per_s`` prior sigmas
  per second and, once converged (sigma below ``convergence_soc_std``), at most
  ``max_soc_rate_per_s``: an innovation that would move it faster is down-weighted (its R inflated
  until the move equals the bound; ``EkfOutput.update_weight``), so a swing the coulomb count
  does not explain needs many consistent samples.
* outside the temperature range the calibration was identified in, the model errors (sigma_b,
  sigma_c, the at-rest sigma) grow by ``model_error_widen_per_k`` per kelvin.

Cold start (``soc0=None``): the first voltage is read as a BMS reads the pack at wake-up: the SOC
that explains it (h(x) inverted) with the uncertainty of an at-rest reading - the at-rest model
error, the unknown hysteresis, the sensor, and how relaxed the pack can be (RC states' prior:
``cold_start_relax_std_v``, plus ``cold_start_load_fraction x R x (|I| - rest current)`` under
load, whose history is unknown).  The step reports ``STATUS_REINITIALISED`` and ``event =
EVENT_COLD_START``; until then (no voltage yet) the preset's ``soc_initial`` is predicted.

Persistence (:meth:`SocEkf.export_state` / :meth:`SocEkf.resume`, files in :mod:`.state_file`):
the rest (first sample's stamp - saved stamp; negative counts as 0 and is reported, beyond
``future_tolerance_s`` the state is refused) relaxes v1, v2 and h, lets b decorrelate towards its
at-rest level and grows the SOC uncertainty as self-discharge / sensor drift would
(``rest_soc_std_per_day``).  After a rest of at least ``rest_reading_min_s`` (shorter: the filter
simply goes on, e.g. a restart after a crash) the first voltage, when the current is
at-rest-like, is an at-rest reading of the same kind as the cold start applied to that prior
(``EVENT_REST_READING``); if it is inconsistent with the carried SOC beyond
``rest_consistency_nis`` (charged or used while the filter was off) the SOC comes from the voltage
instead (``EVENT_REST_COLD_START``).  Under load (a log that starts mid-drive) there is no at-rest
reading: the RC states get an unknown-polarisation prior and the SOC the variance of unlogged use
over the rest (``unlogged_use_soc_std_per_h``), then the filter goes on normally.

filterpy
--------
A :class:`filterpy.kalman.ExtendedKalmanFilter` (``SocEkf.kf``; :mod:`.list_state`) holds the
state: every step reads ``x``/``P`` from it and writes them back (so they can be inspected or set
between steps; the fast back-end hands them over as lists, made arrays only when read; the
filterpy back-end also leaves ``F, B, Q`` and the last ``S, K, y`` there).  Two back-ends:
``backend='filterpy'`` runs ``kf.predict`` and ``kf.update`` themselves (generic numpy; with
consider states the Schmidt update is written in numpy, since filterpy's gain is the optimal
one); ``backend='fast'`` (default) does the same arithmetic in plain floats (a few tens of us),
compiled by numba where it can (:mod:`.kernel`, :mod:`.compiled_step`: ~1 us, the same numbers
to the last bit, tests/core/test_ekf_kernel.py; ``backend='lists'`` keeps it in Python).
tests/core/test_ekf.py checks that the float and filterpy back-ends agree to 1e-12.

Around the filter: inputs are checked (non-finite ``dt``/current/voltage rejected and counted),
the innovation is gated with its NIS (chi-square 1 dof), ``P`` is symmetrised and repaired
(eigenvalues floored) if a Cholesky test fails, states are clamped to configured ranges, and
divergence is detected from the NIS mean over a sliding window (re-initialisation from the
voltage when the current is small, else P inflated; ``STATUS_REINITIALISED``,
``EVENT_DIVERGENCE``).
Module size: :class:`SocEkf` (~700 lines) stays in one module: :meth:`SocEkf.step` with its
two back-ends (fast floats and filterpy), the evidence bound, the Schmidt update and the guards
are one step's arithmetic, which must be read (and checked against the docstring above)
together; the settings are in :mod:`.config`, the outputs in :mod:`.output`, the at-rest readings
and persistence in :mod:`.rest`, the list-held state in :mod:`.list_state`, the compiled step in
:mod:`.kernel` and :mod:`.compiled_step`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import fields
import math
from typing import Dict, List, Optional

import numpy as np

from ..vehicle import VehicleParams
from . import kernel as _kernel
from .compiled_step import CompiledStep
from .config import EkfConfig, _chi2_ppf, arrhenius
from .list_state import _Kf
from .output import (
    EVENT_DIVERGENCE,
    EVENT_NONE,
    STATUS_CONVERGING,
    STATUS_NO_MEASUREMENT,
    STATUS_OK,
    STATUS_REINITIALISED,
    EkfOutput,
    _finite,
)
from .rest import RestReadings
from .tables import SmoothedTables

__all__ = ['SocEkf', 'run_ekf']


class SocEkf(RestReadings, CompiledStep):
    """Streaming SOC EKF.  ``step(dt_s, current_a, voltage_v=None, current_measured=True,
    temperature_c=None)``; ``soc0=None`` cold-starts from the first voltage."""

    def __init__(
        self,
        vehicle: VehicleParams,
        config: EkfConfig = EkfConfig(),  # noqa: B008 - frozen (immutable)
        soc0: Optional[float] = None,
        v_rc0: float = 0.0,
    ):
        self.vehicle = vehicle
        self.cfg = config
        h = config.ocv_slope_half_width
        if not h > 0:
            raise ValueError('EkfConfig.ocv_slope_half_width must be > 0')
        # OCV, R0 discharge, R0 charge: box-smoothed, exact derivative (see .tables)
        self._tab = SmoothedTables(
            [
                (vehicle.ocv_soc, vehicle.ocv_v),
                (vehicle.r_dchg_soc, vehicle.r_dchg_ohm),
                (vehicle.r_chg_soc, vehicle.r_chg_ohm),
            ],
            h,
        )
        if not config.smoothed_tables:
            from ..tables import Table1D

            self._raw = (
                Table1D(vehicle.ocv_soc, vehicle.ocv_v),
                Table1D(vehicle.r_dchg_soc, vehicle.r_dchg_ohm),
                Table1D(vehicle.r_chg_soc, vehicle.r_chg_ohm),
            )
        self._q_nom = float(vehicle.capacity_ah)
        self._r1 = float(vehicle.rc_r1_ohm)
        self._tau = float(vehicle.rc_tau_s)
        self._gate = config.gate_threshold
        names = config.state_names()
        self.state_names = names
        ix = {k: i for i, k in enumerate(names)}
        self._ix = ix
        self.n = n = len(names)
        self._ir = ix.get('s', -1)
        self._ic = ix.get('c', -1)
        self._i2 = ix.get('v2', -1)
        self._ih = ix.get('h', -1)
        self._ib = ix.get('b', -1)
        cons = []
        if self._ib >= 0 and config.model_error_consider:
            cons.append(self._ib)
        if self._i2 >= 0 and config.rc2_consider:
            cons.append(self._i2)
        self._consider = tuple(sorted(cons))
        N = config.divergence_window
        p = config.divergence_probability
        self._div_hi = _chi2_ppf(p, N) / N
        self._div_lo = _chi2_ppf(1.0 - p, N) / N
        self.kf = _Kf(dim_x=n, dim_z=1, dim_u=1)
        self._setup_compiled()  # .kernel: the compiled step, where it can be used
        self._set_temperature(None)
        self.reset(soc0, v_rc0)

    # ------------------------------------------------------------------------------------
    def _p0(self) -> List[float]:
        cfg = self.cfg
        p0 = [cfg.p0_soc_std**2, cfg.p0_vrc_std_v**2]
        if self._ir >= 0:
            p0.append(cfg.p0_r0_scale_std**2)
        if self._ic >= 0:
            p0.append(cfg.p0_capacity_scale_std**2)
        if self._i2 >= 0:
            p0.append(cfg.p0_vrc_std_v**2)
        if self._ih >= 0:
            p0.append(cfg.p0_hysteresis_std**2)
        if self._ib >= 0:
            p0.append(max(self._sb, 1e-6) ** 2)
        return p0

    def reset(self, soc0: Optional[float] = None, v_rc0: float = 0.0) -> None:
        """Back to the initial state.  ``soc0=None``: the preset's soc_initial until the first
        voltage, which then cold-starts the filter (see the module doc)."""
        cfg = self.cfg
        self._cold_pending = soc0 is None
        s = self.vehicle.soc_initial if soc0 is None else float(soc0)
        if not _finite(s):
            raise ValueError(f'soc0 must be finite, got {soc0!r}')
        s = min(cfg.soc_max, max(cfg.soc_min, s))
        x = [0.0] * self.n
        x[0] = s
        x[1] = float(v_rc0)
        if self._ir >= 0:
            x[self._ir] = 1.0
        if self._ic >= 0:
            x[self._ic] = 1.0
        if self._ih >= 0:
            x[self._ih] = cfg.cold_start_hysteresis
        kf = self.kf
        kf.x = np.array(x, dtype=float).reshape(self.n, 1)
        kf.P = np.diag(self._p0()).astype(float)
        kf.F = np.eye(self.n)
        kf.B = np.zeros((self.n, 1))
        kf.Q = np.zeros((self.n, self.n))
        kf.R = np.eye(1) * (cfg.voltage_noise_std_v**2 + cfg.voltage_model_std_v**2)
        self.update_count = 0
        self.rejected_count = 0
        self.reinit_count = 0
        self.invalid_count = 0
        self._nis_buf: deque = deque()
        self._nis_sum = 0.0
        self._out_count = 0
        self._ar_buf: deque = deque()
        self._ar_sum = 0.0
        self._since_voltage_s = math.inf
        self._last_current = 0.0
        self._last_measured = True
        self._last: Optional[EkfOutput] = None
        self._rest_pending = False
        self._resume_rest_s = 0.0
        self._last_event = EVENT_NONE

    # ---- temperature ------------------------------------------------------------------------
    def _set_temperature(self, temperature_c: Optional[float]) -> None:
        """Cache every temperature-dependent factor (None: no temperature known)."""
        cfg = self.cfg
        self._temp_c = None
        if temperature_c is None or not _finite(temperature_c):
            self._tf = 1.0
            self._trc = 1.0
            self._trc2 = 1.0
            self._ocv_dt = 0.0
            self._hv = cfg.hysteresis_v
            self._h_rest = cfg.rest_hysteresis_v
            widen = 1.0
            fb = 1.0
        else:
            tc = min(cfg.r_temperature_max_c, max(cfg.r_temperature_min_c, float(temperature_c)))
            self._temp_c = tc
            tr = cfg.r_temperature_ref_c
            self._tf = arrhenius(tc, cfg.r_activation_k, tr)
            ea_rc = cfg.r_activation_k if cfg.rc_activation_k is None else cfg.rc_activation_k
            ea_2 = ea_rc if cfg.rc2_activation_k is None else cfg.rc2_activation_k
            self._trc = arrhenius(tc, ea_rc, tr)
            self._trc2 = arrhenius(tc, ea_2, tr)
            self._ocv_dt = cfg.ocv_temperature_coeff_v_per_k * (tc - cfg.ocv_temperature_ref_c)
            self._hv = cfg.hysteresis_v * arrhenius(tc, cfg.hysteresis_activation_k, tr)
            self._h_rest = cfg.rest_hysteresis_v * arrhenius(
                tc, cfg.rest_hysteresis_activation_k, tr
            )
            out = max(0.0, cfg.identified_temperature_min_c - tc) + max(
                0.0, tc - cfg.identified_temperature_max_c
            )
            widen = 1.0 + cfg.model_error_widen_per_k * out
            fb = arrhenius(tc, cfg.model_error_activation_k, tr)
        self._widen = widen
        self._sb = cfg.model_error_std_v * fb * widen
        self._sc = cfg.voltage_corr_std_v * fb * widen
        self._t_raw = temperature_c
        if self._jit is not None:
            _kernel.pack_params(self, self._kfp)

    def temperature_factor(self, temperature_c: Optional[float]) -> float:
        """Arrhenius factor on R0 for a battery temperature [degC] (None / non-finite /
        r_activation_k = 0: 1)."""
        cfg = self.cfg
        if temperature_c is None or cfg.r_activation_k == 0.0 or not _finite(temperature_c):
            return 1.0
        tc = min(cfg.r_temperature_max_c, max(cfg.r_temperature_min_c, float(temperature_c)))
        return arrhenius(tc, cfg.r_activation_k, cfg.r_temperature_ref_c)

    def ocv_temperature_offset(self, temperature_c: Optional[float]) -> float:
        """OCV offset [V] for a battery temperature [degC] (None / non-finite / coeff 0: 0)."""
        cfg = self.cfg
        if (
            temperature_c is None
            or cfg.ocv_temperature_coeff_v_per_k == 0.0
            or not _finite(temperature_c)
        ):
            return 0.0
        tc = min(cfg.r_temperature_max_c, max(cfg.r_temperature_min_c, float(temperature_c)))
        return cfg.ocv_temperature_coeff_v_per_k * (tc - cfg.ocv_temperature_ref_c)

    # ---- model pieces ---------------------------------------------------------------------
    def ocv(self, soc: float) -> float:
        """The (box-smoothed) OCV the filter uses [V]."""
        return self._tab(0, soc)

    def ocv_slope(self, soc: float) -> float:
        """dOCV/dSOC of :meth:`ocv` (= the secant over soc +- h of the table), floored."""
        i, w = self._tab.index(soc)
        d = self._tab.slope(0, i, w)
        return d if d > self.cfg.ocv_slope_min_v else self.cfg.ocv_slope_min_v

    def _r_dchg(self, soc: float) -> float:
        return self._tab(1, soc)

    def _r0_table(self, soc: float, current: float):
        """R0 (box-smoothed table x temperature factor) and its SOC slope."""
        t = self._tab
        i, w = t.index(soc)
        k = 1 if current >= 0.0 else 2
        return t.value(k, i, w) * self._tf, t.slope(k, i, w) * self._tf

    def _measurement(self, x, current: float):
        """h(x), H (list) and the R0 table value at state x for the step current."""
        t = self._tab
        i, w = t.index(x[0])
        k = 1 if current >= 0.0 else 2
        if self.cfg.smoothed_tables:
            ocv = t.value(0, i, w)
            r0t = t.value(k, i, w) * self._tf
        else:
            ocv = self._raw[0](x[0])
            r0t = self._raw[k](x[0]) * self._tf
        d = t.slope(0, i, w)
        if d < self.cfg.ocv_slope_min_v:
            d = self.cfg.ocv_slope_min_v
        dr0 = t.slope(k, i, w) * self._tf
        ir = self._ir
        s = x[ir] if ir >= 0 else 1.0
        h = ocv + self._ocv_dt - x[1] - s * r0t * current
        H = [0.0] * self.n
        H[0] = d - s * dr0 * current
        H[1] = -1.0
        if ir >= 0:
            H[ir] = -r0t * current
        if self._i2 >= 0:
            h -= x[self._i2]
            H[self._i2] = -1.0
        if self._ih >= 0:
            h += self._hv * x[self._ih]
            H[self._ih] = self._hv
        if self._ib >= 0:
            h += x[self._ib]
            H[self._ib] = 1.0
        return h, H, r0t

    def soc_from_ocv(self, ocv_v: float) -> float:
        """SOC whose (smoothed) OCV is ``ocv_v`` (bisection; held at the table's ends)."""
        return self._invert(lambda s: self._tab(0, s), ocv_v)

    def _invert(self, f, target: float) -> float:
        cfg = self.cfg
        lo, hi = cfg.soc_min, cfg.soc_max
        flo, fhi = f(lo), f(hi)
        if target <= flo:
            return lo
        if target >= fhi:
            return hi
        for _ in range(48):
            mid = 0.5 * (lo + hi)
            if f(mid) < target:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    def _soc_explaining(self, z: float, current: float, x) -> float:
        """SOC at which h(x) equals the voltage z, the other states as in x."""
        xx = list(x)

        def f(s):
            xx[0] = s
            return self._measurement(xx, current)[0]

        return self._invert(f, z)

    def _process(self, dt: float, current: float, measured: bool):
        """Diagonal of F (list), the coupling F[0][ic], input vector u (F x + u), Q (lists)."""
        cfg = self.cfg
        n = self.n
        tau = self._tau
        a = math.exp(-dt / tau) if (tau > 0.0 and self._r1 > 0.0) else 0.0
        b = self._r1 * self._trc * (1.0 - a)
        k = dt / (3600.0 * self._q_nom)
        d = [1.0] * n
        d[1] = a
        u = [0.0] * n
        u[1] = b * current
        f = 0.0
        c = 1.0
        ic = self._ic
        if ic >= 0:
            c = float(self.kf.lists()[0][ic])
            f = -current * k
        else:
            u[0] = -k * current
        var_i = cfg.current_noise_std_a**2
        if not measured:
            var_i += cfg.model_current_std_a**2
        kc = k * c
        Q = [[0.0] * n for _ in range(n)]
        bias_rate = cfg.current_bias_std_a / (3600.0 * self._q_nom) * c
        Q[0][0] = (
            cfg.q_soc_per_s * dt
            + kc * kc * var_i
            + bias_rate * bias_rate * cfg.current_bias_corr_time_s * dt
        )
        Q[1][1] = cfg.q_vrc_per_s * dt + b * b * var_i
        Q[0][1] = Q[1][0] = -kc * b * var_i
        if self._ir >= 0:
            Q[self._ir][self._ir] = cfg.q_r0_scale_per_s * dt
        if ic >= 0:
            Q[ic][ic] = cfg.q_capacity_scale_per_s * dt
        i2 = self._i2
        if i2 >= 0:
            a2 = math.exp(-dt / cfg.rc2_tau_s)
            b2 = cfg.rc2_r_ohm * self._trc2 * (1.0 - a2)
            d[i2] = a2
            u[i2] = b2 * current
            Q[i2][i2] = cfg.q_vrc_per_s * dt + b2 * b2 * var_i
            Q[0][i2] = Q[i2][0] = -kc * b2 * var_i
            Q[1][i2] = Q[i2][1] = b * b2 * var_i
        ih = self._ih
        if ih >= 0:
            ah = math.exp(-cfg.hysteresis_rate_per_ah * abs(current) * dt / 3600.0)
            d[ih] = ah
            u[ih] = -(1.0 - ah) * (1.0 if current > 0.0 else (-1.0 if current < 0.0 else 0.0))
            Q[ih][ih] = cfg.q_hysteresis_per_s * dt
        ib = self._ib
        if ib >= 0:
            phi = math.exp(-dt / cfg.model_error_tau_s)
            d[ib] = phi
            Q[ib][ib] = self._sb * self._sb * (1.0 - phi * phi)
        return d, f, u, Q

    # ---- covariance hygiene -------------------------------------------------------------------
    def _repair(self, P, symmetrise=True):
        """Symmetrise (the fast path keeps P exactly symmetric and skips it); floor eigenvalues
        if a Cholesky test fails.  P: list of lists."""
        n = self.n
        if symmetrise:
            for i in range(n):
                Pi = P[i]
                for j in range(i + 1, n):
                    m = 0.5 * (Pi[j] + P[j][i])
                    Pi[j] = m
                    P[j][i] = m
        floor = self.cfg.p_eig_floor
        # Cholesky test.  The inner products as plain loops, summed from 0.0 left to right as
        # sum() did (the same numbers): a generator per entry cost more than the arithmetic
        # for these few states (bench/bench_fleet.py).
        L = []
        ok = True
        sqrt = math.sqrt
        for i in range(n):
            Pi = P[i]
            Li = []
            for j in range(i):
                Lj = L[j]
                acc = 0.0
                for k in range(j):
                    acc += Li[k] * Lj[k]
                Li.append((Pi[j] - acc) / Lj[j])
            acc = 0.0
            for a in Li:
                acc += a * a
            d = Pi[i] - acc
            if not d > floor:
                ok = False
                break
            Li.append(sqrt(d))
            L.append(Li)
        if ok:
            return P, False
        A = np.array(P)
        if not np.all(np.isfinite(A)):
            A = np.diag(self._p0())
        w, V = np.linalg.eigh(A)
        w = np.maximum(w, floor)
        A = (V * w) @ V.T
        A = 0.5 * (A + A.T)
        return A.tolist(), True

    # ---- the Kalman update (scalar measurement) ----------------------------------------------
    def _gain(self, P, H, Rv):
        """P H^T (list) and S = H P H^T + R."""
        PHt = []
        S = Rv
        for Pi, hi in zip(P, H):
            u = 0.0
            for pij, hj in zip(Pi, H):
                u += pij * hj
            PHt.append(u)
            S += hi * u
        return PHt, S

    def _apply(self, x, P, PHt, S, Rv, y, H):
        """x, P after the update with gain K = PHt/S, consider rows zeroed.  Covariance: the
        Joseph form (I-KH) P (I-KH)^T + K R K^T, which holds for any gain, expanded for a scalar
        measurement: P - K u^T - u K^T + S K K^T (u = P H^T); computed on the upper triangle and
        mirrored, so P stays exactly symmetric."""
        n = self.n
        K = [u / S for u in PHt]
        for j in self._consider:
            K[j] = 0.0
        x = [xi + ki * y for xi, ki in zip(x, K)]
        P = [list(Pi) for Pi in P]
        for i in range(n):
            ki = K[i]
            ui = PHt[i]
            Pi = P[i]
            sk = S * ki
            for j in range(i, n):
                v = Pi[j] - ki * PHt[j] - ui * K[j] + sk * K[j]
                Pi[j] = v
                P[j][i] = v
        return x, P, K

    def _r_meas(self, dt: float, r0t: float, s: float, measured: bool) -> float:
        cfg = self.cfg
        Rv = cfg.voltage_noise_std_v**2 + cfg.voltage_model_std_v**2
        if self._sc > 0.0:
            Rv += self._sc * self._sc * 2.0 * cfg.voltage_corr_time_s / max(dt, 0.01)
        if not measured:
            v = s * r0t * cfg.model_current_std_a
            Rv += v * v  # (not ** 2: libm's pow is off by one ulp for ~0.1 % of the values)
        return Rv

    # ---- step ------------------------------------------------------------------------------
    def step(
        self,
        dt_s: float,
        current_a: float,
        voltage_v: Optional[float] = None,
        current_measured: bool = True,
        temperature_c: Optional[float] = None,
    ) -> EkfOutput:
        """Predict over ``dt_s`` with ``current_a`` (+ = discharge; a model current with
        ``current_measured=False`` inflates Q and R), then update with ``voltage_v`` (terminal
        voltage at the end of the step; None = predict only).  Never raises on bad numbers:
        a non-finite or negative ``dt_s`` skips the step, a non-finite current skips the step,
        a non-finite voltage skips the update; each is counted in ``invalid_count``.
        ``temperature_c``: battery temperature [degC] for the temperature terms; None = keep the
        last one given (initially: none, every factor 1).  The first voltage after a cold
        ``reset``/``soc0=None`` or after :meth:`resume` is an at-rest reading (see the module
        doc)."""
        cfg = self.cfg
        kf = self.kf
        if temperature_c is not None and _finite(temperature_c):
            if temperature_c != self._t_raw:
                self._set_temperature(temperature_c)
        if not (_finite(dt_s) and dt_s >= 0.0) or not _finite(current_a):
            self.invalid_count += 1
            return self._output(None, 0.0, 0.0, 0.0, False, EVENT_NONE)
        dt = float(dt_s)
        I = float(current_a)
        measured = bool(current_measured)
        z = None
        if voltage_v is not None:
            if _finite(voltage_v):
                z = float(voltage_v)
            else:
                self.invalid_count += 1
        self._last_current = I
        self._last_measured = measured
        n = self.n
        if z is not None and self._rest_pending and abs(I) > cfg.cold_start_rest_current_a:
            self._in_use_after_rest(I)  # not at rest: no at-rest reading (see resume)
        elif z is not None and (self._cold_pending or self._rest_pending):
            return self._at_rest_reading(dt, I, z, measured)
        if self._jit is not None:
            return self._step_compiled(dt, I, z, measured)
        # ---------------- predict
        d, f, u, Q = self._process(dt, I, measured)
        ic = self._ic
        if cfg.backend == 'filterpy':
            F = np.diag(d)
            if ic >= 0:
                F[0, ic] = f
            kf.F = F
            kf.B = np.array(u).reshape(n, 1)
            kf.Q = np.array(Q)
            kf.predict(u=np.array([[1.0]]))
            x = kf.x[:, 0].tolist()
            P = kf.P.tolist()
        else:
            x, P = self._predict_lists(*kf.lists(), d, f, u, Q)
        x = self._clamp(x)
        # ---------------- update
        h, H, r0t = self._measurement(x, I)
        s = x[self._ir] if self._ir >= 0 else 1.0
        Rv = self._r_meas(dt, r0t, s, measured)
        if cfg.adaptive_r_window > 0 and len(self._ar_buf) >= 20:
            Rv = max(Rv, self._ar_sum / len(self._ar_buf))
        PHt, S = self._gain(P, H, Rv)
        accepted = False
        reinit = False
        y = 0.0
        nis = 0.0
        weight = 1.0
        event = EVENT_NONE
        if z is not None:
            self._since_voltage_s = 0.0
            y = z - h
            nis = y * y / S
            if cfg.adaptive_r_window > 0:
                v = y * y - (S - Rv)
                self._ar_buf.append(v)
                self._ar_sum += v
                if len(self._ar_buf) > cfg.adaptive_r_window:
                    self._ar_sum -= self._ar_buf.popleft()
            if nis <= self._gate:
                accepted = True
                Rv0 = Rv
                Rv, S = self._bound(P[0][0], PHt[0], S, Rv, y, dt)
                weight = Rv0 / Rv
                if cfg.backend == 'filterpy' and not self._consider:
                    kf.x = np.array(x).reshape(n, 1)
                    kf.P = np.array(P)
                    Ha = np.array([H])
                    kf.update(
                        np.array([z]),
                        HJacobian=lambda _x: Ha,
                        Hx=lambda _x: np.array([[h]]),
                        R=np.array([[Rv]]),
                    )
                    x = kf.x[:, 0].tolist()
                    P = kf.P.tolist()
                elif cfg.backend == 'filterpy':
                    x, P = self._schmidt_numpy(x, P, H, Rv, y)
                else:
                    x, P, _ = self._apply(x, P, PHt, S, Rv, y, H)
                self.update_count += 1
            else:
                self.rejected_count += 1
            reinit = self._divergence(nis)
        else:
            self._since_voltage_s += dt
        x = self._clamp(x)
        P, _ = self._repair(P, cfg.backend == 'filterpy')
        if reinit:
            x, P = self._reinit(x, P, z, I)
            event = EVENT_DIVERGENCE
        x, P = self._guard(x, P)
        kf.set_lists(x, P)
        return self._output(x, y if z is not None else 0.0, S, nis, accepted, event, P, weight)

    def _predict_lists(self, x, P, d, f, u, Q):
        """F x + u and F P F^T + Q for F = D G, G = I + f e0 e_ic^T (D[0] = D[ic] = 1)."""
        ic = self._ic
        if ic >= 0:
            x = list(x)
            x[0] = x[0] + f * x[ic]
            Pc = P[ic]
            P = [list(Pi) for Pi in P]
            P[0] = [p0 + f * pc for p0, pc in zip(P[0], Pc)]
            for Pi in P:
                Pi[0] += f * Pi[ic]
        x = [di * xi + ui for di, xi, ui in zip(d, x, u)]
        P = [
            [di * dj * pij + qij for dj, pij, qij in zip(d, Pi, Qi)] for di, Pi, Qi in zip(d, P, Q)
        ]
        return x, P

    def _bound(self, p_soc: float, ph0: float, S: float, Rv: float, y: float, dt: float):
        """Evidence bound: inflate R so that this update moves the SOC at most
        max(rate) * dt (see the module doc).  Returns (R, S)."""
        cfg = self.cfg
        lims = []
        sd = math.sqrt(p_soc) if p_soc > 0.0 else 0.0
        dte = max(dt, 0.01)
        if cfg.max_soc_rate_sigma_per_s > 0.0:
            lims.append(cfg.max_soc_rate_sigma_per_s * sd * dte)
        if cfg.max_soc_rate_per_s > 0.0 and (
            sd < cfg.convergence_soc_std or cfg.max_soc_rate_always
        ):
            lims.append(cfg.max_soc_rate_per_s * dte)
        if not lims:
            return Rv, S
        lim = min(lims)
        move = abs(ph0 * y) / S
        if move <= lim or lim <= 0.0:
            return Rv, S
        dR = abs(ph0 * y) / lim - S
        return Rv + dR, S + dR

    def _schmidt_numpy(self, x, P, H, Rv, y):
        """Schmidt update in numpy (filterpy back-end with consider states)."""
        n = self.n
        Pa = np.array(P)
        Ha = np.array(H).reshape(1, n)
        S = float((Ha @ Pa @ Ha.T)[0, 0]) + Rv
        K = (Pa @ Ha.T) / S
        for j in self._consider:
            K[j, 0] = 0.0
        xa = np.array(x).reshape(n, 1) + K * y
        IKH = np.eye(n) - K @ Ha
        Pa = IKH @ Pa @ IKH.T + K @ K.T * Rv
        self.kf.K = K
        self.kf.y = np.array([[y]])
        self.kf.S = np.array([[S]])
        return xa[:, 0].tolist(), Pa.tolist()

    def _guard(self, x, P):
        """Last-resort guard: never publish NaN."""
        n = self.n
        if all(math.isfinite(v) for v in x):
            return x, P
        self.invalid_count += 1
        y = [0.0] * n
        y[0] = self.vehicle.soc_initial if not math.isfinite(x[0]) else x[0]
        for i in (self._ir, self._ic):
            if i >= 0:
                y[i] = 1.0
        p0 = self._p0()
        return self._clamp(y), [[p0[i] if i == j else 0.0 for j in range(n)] for i in range(n)]

    # ---- at-rest readings: cold start and the first voltage after a rest --------------------
    def _clamp(self, x):
        cfg = self.cfg
        s = x[0]
        x[0] = cfg.soc_min if s < cfg.soc_min else (cfg.soc_max if s > cfg.soc_max else s)
        if self._ir >= 0:
            v = x[self._ir]
            x[self._ir] = min(cfg.r0_scale_max, max(cfg.r0_scale_min, v))
        if self._ic >= 0:
            v = x[self._ic]
            x[self._ic] = min(cfg.capacity_scale_max, max(cfg.capacity_scale_min, v))
        if self._ih >= 0:
            v = x[self._ih]
            x[self._ih] = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
        return x

    def _divergence(self, nis: float) -> bool:
        cfg = self.cfg
        v = nis if nis < cfg.nis_cap else cfg.nis_cap
        buf = self._nis_buf
        buf.append(v)
        self._nis_sum += v
        if len(buf) > cfg.divergence_window:
            self._nis_sum -= buf.popleft()
        if len(buf) < cfg.divergence_window:
            return False
        mean = self._nis_sum / len(buf)
        out = mean > self._div_hi or (cfg.divergence_check_low and mean < self._div_lo)
        self._out_count = self._out_count + 1 if out else 0
        return self._out_count >= cfg.divergence_patience

    def _reinit(self, x, P, z: float, I: float):
        cfg = self.cfg
        n = self.n
        self.reinit_count += 1
        self._nis_buf.clear()
        self._nis_sum = 0.0
        self._out_count = 0
        p0 = self._p0()
        if abs(I) < cfg.reinit_current_max_a:
            x[0] = self._soc_explaining(z, I, x)
            x = self._clamp(x)
            P = [[p0[i] if i == j else 0.0 for j in range(n)] for i in range(n)]
            if self._ir >= 0:  # keep what was learnt about R0 / capacity
                P[self._ir][self._ir] = max(P[self._ir][self._ir], p0[self._ir] * 0.25)
        else:
            f = cfg.reinit_p_inflation
            P = [[P[i][j] + (f * p0[i] if i == j else 0.0) for j in range(n)] for i in range(n)]
        return x, P

    def _output(self, x, y, S, nis, accepted, event, P=None, weight=1.0) -> EkfOutput:
        cfg = self.cfg
        if x is None:  # invalid step: repeat the last estimate (or the initial state)
            x = self.kf.x[:, 0].tolist()
            P = self.kf.P.tolist()
            y = 0.0
            _, H, r0t = self._measurement(x, 0.0)
            S = (
                sum(H[i] * sum(P[i][j] * H[j] for j in range(self.n)) for i in range(self.n))
                + cfg.voltage_noise_std_v**2
                + cfg.voltage_model_std_v**2
            )
            nis = 0.0
        ir, ic, i2, ih, ib = self._ir, self._ic, self._i2, self._ih, self._ib
        soc = x[0]
        r0t, _ = self._r0_table(soc, self._last_current)
        return self._output_from(
            soc,
            P[0][0],
            x[1],
            P[1][1],
            r0t,
            x[ir] if ir >= 0 else None,
            P[ir][ir] if ir >= 0 else 0.0,
            x[ic] if ic >= 0 else None,
            P[ic][ic] if ic >= 0 else 0.0,
            x[i2] if i2 >= 0 else 0.0,
            x[ih] if ih >= 0 else 0.0,
            P[ib][ib] if ib >= 0 else 0.0,
            y,
            S,
            nis,
            accepted,
            event,
            weight,
        )

    def _output_from(
        self, soc, soc_var, x1, p11, r0t, s, p_ss, c, p_cc, x2, xh, p_bb, y, S, nis, accepted,
        event, weight,
    ) -> EkfOutput:  # fmt: skip
        """The EkfOutput of a state: SOC and its variance, v1 and its variance, the R0 table
        value at the SOC, the R0 scale and inverse capacity scale (None: not estimated) with
        their variances, v2, h, var(b) (0 where absent), the update's numbers."""
        cfg = self.cfg
        I = self._last_current
        if s is not None:
            r0 = s * r0t
            r0_var = r0t * r0t * p_ss
        else:
            s = 1.0
            r0 = r0t
            r0_var = 0.0
        if c is not None:
            cap = self._q_nom / c
            dd = self._q_nom / (c * c)
            cap_var = dd * dd * p_cc
        else:
            cap = self._q_nom
            cap_var = 0.0
        reinit = event != EVENT_NONE
        if reinit:
            status = STATUS_REINITIALISED
        elif self._since_voltage_s > cfg.no_measurement_timeout_s:
            status = STATUS_NO_MEASUREMENT
        elif soc_var > cfg.convergence_soc_std**2:
            status = STATUS_CONVERGING
        else:
            status = STATUS_OK
        sq = math.sqrt(S) if S > 0 else 1.0
        buf = self._nis_buf
        out = EkfOutput(
            soc=float(soc),
            soc_variance=float(soc_var),
            rc_voltage_v=float(x1),
            rc_voltage_variance_v2=float(p11),
            capacity_estimated=self._ic >= 0,
            capacity_ah=float(cap),
            capacity_variance_ah2=float(cap_var),
            resistance_estimated=self._ir >= 0,
            r0_ohm=float(r0),
            r0_variance_ohm2=float(r0_var),
            current_a=float(I),
            current_measured=self._last_measured,
            innovation_v=float(y),
            innovation_variance_v2=float(S),
            normalized_innovation=float(y / sq),
            nis=float(nis),
            measurement_accepted=bool(accepted),
            update_count=self.update_count,
            rejected_count=self.rejected_count,
            reinit_count=self.reinit_count,
            status=status,
            r0_scale=float(s),
            invalid_count=self.invalid_count,
            nis_window_mean=float(self._nis_sum / len(buf)) if buf else 0.0,
            event=event,
            rc2_voltage_v=float(x2) if self._i2 >= 0 else 0.0,
            hysteresis_voltage_v=float(self._hv * xh) if self._ih >= 0 else 0.0,
            model_error_std_v=math.sqrt(max(p_bb, 0.0)) if self._ib >= 0 else 0.0,
            update_weight=float(weight),
        )
        self._last = out
        return out


def run_ekf(
    vehicle: VehicleParams,
    config: EkfConfig,
    time_s,
    current_a,
    voltage_v,
    soc0: Optional[float],
    current_measured=None,
    temperature_c=None,
    ekf: Optional[SocEkf] = None,
) -> Dict[str, np.ndarray]:
    """Whole-array helper built on :meth:`SocEkf.step` (identical numbers to streaming).

    Sample k is one step of length ``time_s[k] - time_s[k-1]`` (0 for k = 0) with
    ``current_a[k]`` and ``voltage_v[k]`` (a NaN voltage means no update at that step and is
    counted in ``invalid_count``).  ``soc0=None``: cold start from the first voltage.  ``ekf``:
    continue with this filter (e.g. one that :meth:`SocEkf.resume`\\ d a state; ``soc0`` is then
    ignored).  Returns arrays named as the :class:`EkfOutput` fields, plus ``time_s``.
    """
    t = np.asarray(time_s, dtype=float)
    i = np.asarray(current_a, dtype=float)
    v = np.asarray(voltage_v, dtype=float)
    if not (t.shape == i.shape == v.shape and t.ndim == 1):
        raise ValueError('time_s, current_a and voltage_v must be 1-D arrays of equal length')
    cm = np.ones(t.shape, bool) if current_measured is None else np.asarray(current_measured, bool)
    if temperature_c is None:
        tc = [None] * t.size
    else:
        tc = np.broadcast_to(np.asarray(temperature_c, dtype=float), t.shape).tolist()
    if ekf is None:
        ekf = SocEkf(vehicle, config, soc0=soc0)
    dt = np.empty_like(t)
    if t.size:
        dt[0] = 0.0
        dt[1:] = np.diff(t)
    names = [f.name for f in fields(EkfOutput)]
    cols = {n: [] for n in names}
    step = ekf.step
    for d, c, vv, m, tk in zip(dt.tolist(), i.tolist(), v.tolist(), cm.tolist(), tc):
        o = step(d, c, vv, m, tk)
        od = o.__dict__
        for n in names:
            cols[n].append(od[n])
    out = {n: np.asarray(cols[n]) for n in names}
    out['time_s'] = t
    return out
