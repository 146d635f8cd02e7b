"""The estimator: :class:`LoadCalibrator` (streaming) and :func:`run_calibration` (whole
arrays); see the package doc."""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..vehicle import VehicleParams
from .chain import BATTERY_LIMIT_BITS, ChainGain
from .config import CalibrationConfig
from .snapshot import Calibration


class LoadCalibrator:
    """Streaming estimator (see the module doc).  ``step(row, measured_power_w)`` per sample with
    the *reference* (uncalibrated preset) model's row of that sample - a ``StepResult`` or any
    object with its attributes - and the measured terminal power ``V*I`` [W, + = discharge;
    None/NaN = no measurement].  Returns True when a window closed (the estimate was updated)."""

    def __init__(self, vehicle: VehicleParams, config: Optional[CalibrationConfig] = None):
        config = CalibrationConfig() if config is None else config
        self.vehicle = vehicle
        self.cfg = config
        self.gain = ChainGain(vehicle)
        c = config
        names = ['rolling', 'aero', 'aux_w']
        if c.estimate_mass:
            names.append('mass')
        if c.cold_length_m > 0:
            names.append('rolling_cold')
        if c.start_time_s > 0:
            names.append('aux_start_w')
        if c.height_std_m > 0:
            names += ['height_m', 'height_slope', 'height_prev_m']
        self.names = tuple(names)
        self.n = len(names)
        ix = {k: i for i, k in enumerate(names)}
        self._ix = ix
        self.iM = ix.get('mass', -1)
        self.iC = ix.get('rolling_cold', -1)
        self.iA = ix.get('aux_start_w', -1)
        self.iH = ix.get('height_m', -1)
        self._road = [i for i in (0, 1, self.iM) if i >= 0]
        self._level = [0, 1, 2] + ([self.iM] if self.iM >= 0 else [])
        self.Mg = vehicle.mass_kg * vehicle.gravity_mps2
        self._R = vehicle.wheel_radius_m
        n = self.n
        prior = np.zeros(n)
        ref = np.zeros(n)  # the reference model's values (the innovation is taken against it)
        sd = np.zeros(n)
        lo = np.full(n, -np.inf)
        hi = np.full(n, np.inf)
        ref[0] = ref[1] = 1.0
        prior[0], prior[1], prior[2] = c.rolling_prior_mean, c.aero_prior_mean, c.aux_prior_mean_w
        sd[0], lo[0], hi[0] = c.rolling_prior_std, c.rolling_min, c.rolling_max
        sd[1], lo[1], hi[1] = c.aero_prior_std, c.aero_min, c.aero_max
        sd[2], lo[2], hi[2] = c.aux_prior_std_w, c.aux_min_w, c.aux_max_w
        if self.iM >= 0:
            i = self.iM
            ref[i] = 1.0
            prior[i] = c.mass_prior_mean
            sd[i], lo[i], hi[i] = c.mass_prior_std, c.mass_min, c.mass_max
        if self.iC >= 0:
            i = self.iC
            prior[i] = c.cold_prior_mean
            sd[i], lo[i], hi[i] = c.cold_prior_std, 0.0, c.cold_max
        if self.iA >= 0:
            i = self.iA
            prior[i] = c.start_prior_mean_w
            sd[i], lo[i], hi[i] = c.start_prior_std_w, -c.start_max_w, c.start_max_w
        if self.iH >= 0:
            i = self.iH
            sd[i] = sd[i + 2] = c.height_std_m
            sd[i + 1] = c.height_std_m / c.height_corr_length_m
        self.prior, self.ref, self.prior_sd, self.lo, self.hi = prior, ref, sd, lo, hi
        self.reset()

    # ------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the prior (a new drive)."""
        self.x = self.prior.copy()
        P = np.diag(self.prior_sd**2)
        if self.iH >= 0:
            i = self.iH
            P[i, i + 2] = P[i + 2, i] = self.cfg.height_std_m**2  # h_prev = h at the start
        self.P = P
        self.distance_m = 0.0  # learned over (closed windows)
        self.time_s = 0.0
        self.dist_total = 0.0  # since the start (the transients' clocks)
        self.time_total = 0.0
        self.updates = 0
        self.rejected = 0
        self.changes = 0
        self.invalid = 0
        self.charging = 0
        self.noise_scale = 1.0
        self.nis = 0.0
        self.last_innovation_j = 0.0
        self.last_innovation_var_j2 = 0.0
        self._zbuf: List[tuple] = []
        self._no_gate = 0
        self.last_change = ''
        self._pprev: Optional[float] = None
        self._acc_reset()

    def _acc_reset(self) -> None:
        self.aY = 0.0  # sum (P_meas - P_model) dt [J]
        self.aR = 0.0  # rolling regressor [J]
        self.aA = 0.0  # aero regressor [J]
        self.aM = 0.0  # inertia + grade regressor [J]
        self.aC = 0.0  # cold-start regressor [J]
        self.aS0 = 0.0  # start-up aux regressor [s]
        self.aX = 0.0  # aux regressor: time the battery power follows the aux draw [s]
        self.aT = 0.0  # valid time [s]
        self.aD = 0.0  # distance [m]
        self.aG = 0.0  # sum g dt over moving samples
        self.aGt = 0.0  # moving time [s]
        self.aE2 = 0.0  # sum P_model^2 dt [W^2 s]

    # ---- per sample ---------------------------------------------------------------------
    def step(self, row, measured_power_w: Optional[float]) -> bool:
        """Add one sample (see the class doc)."""
        dt = row.dt_s
        vm = row.wheel_speed_radps * self._R
        if dt > 0.0 and vm >= 0.0:
            self.dist_total += vm * dt
            self.time_total += dt
        p = measured_power_w
        ok = p is not None and math.isfinite(p) and abs(p) <= self.cfg.max_abs_power_w
        if not ok and p is not None and not math.isnan(p):
            self.invalid += 1  # present but unusable (inf, absurd); None/NaN = no measurement
        if ok and self.is_charging(row, p):
            ok = False  # not a load
            self.charging += 1
        prev = self._pprev
        self._pprev = float(p) if ok else None
        if self.cfg.step_mean_measurement:
            prev = self._pprev  # the sample is the mean over its step: no trapezoid
        if prev is None or not ok or not dt > 0.0:
            return False
        g = self.gain(
            row.motor_speed_radps,
            row.motor_torque_nm,
            row.wheel_power_demand_w,
            row.mode,
            row.limits,
        )
        return self._add(
            dt,
            vm,
            0.5 * (prev + self._pprev),
            row.battery_power_w,
            g,
            row.rolling_force_n,
            row.aero_force_n,
            row.inertia_force_n + row.grade_force_n,
            row.mode != 0,
            0.0 if row.limits & BATTERY_LIMIT_BITS else 1.0,
        )

    def is_charging(self, row, measured_power_w: Optional[float]) -> bool:
        """Whether the measured power at a reference-model row is a charger's: a standstill
        (the row's mode 0) with the power below ``-charging_power_w`` (CalibrationConfig)."""
        thr = self.cfg.charging_power_w
        p = measured_power_w
        return thr > 0.0 and row.mode == 0 and p is not None and p < -thr

    def _add(self, dt, vm, pm, pb, g, fr, fa, fm, moving, free=1.0) -> bool:
        """Accumulate one valid step (the transients' clocks are already at its end)."""
        c = self.cfg
        gv = g * vm * dt
        self.aY += (pm - pb) * dt
        self.aR += gv * fr
        self.aA += gv * fa
        self.aM += gv * fm
        if self.iC >= 0:
            self.aC += gv * fr * math.exp(-self.dist_total / c.cold_length_m)
        if self.iA >= 0:
            self.aS0 += free * dt * math.exp(-self.time_total / c.start_time_s)
        self.aX += free * dt
        self.aT += dt
        self.aD += vm * dt
        if moving:
            self.aG += g * dt
            self.aGt += dt
        self.aE2 += pb * pb * dt
        if self.aT >= c.window_s - 1e-6:  # (robust to float sums of the time steps)
            self._update()
            return True
        return False

    # ---- per window ---------------------------------------------------------------------
    def _update(self) -> None:
        c = self.cfg
        n = self.n
        T, S = self.aT, self.aD
        # -- predict
        F = np.eye(n)
        Q = np.zeros((n, n))
        a = math.exp(-S / (c.prior_length_km * 1000.0)) if c.prior_length_km > 0 else 1.0
        for i in self._road:
            F[i, i] = a
            Q[i, i] = (1.0 - a * a) * self.prior_sd[i] ** 2 + c.road_q_per_km * S / 1000.0
        aa = math.exp(-T / c.aux_prior_time_s) if c.aux_prior_time_s > 0 else 1.0
        F[2, 2] = aa
        Q[2, 2] = (1.0 - aa * aa) * self.prior_sd[2] ** 2 + c.aux_q_w2_per_s * T
        iH = self.iH
        if iH >= 0:
            w = 1.0 / c.height_corr_length_m
            e = math.exp(-w * S)
            ws = w * S
            phi = np.array([[e * (1.0 + ws), e * S], [-e * w * ws, e * (1.0 - ws)]])
            pinf = np.diag([c.height_std_m**2, (c.height_std_m * w) ** 2])
            F[iH : iH + 2, iH : iH + 2] = phi
            F[iH + 2, iH + 2] = 0.0
            F[iH + 2, iH] = 1.0
            Q[iH : iH + 2, iH : iH + 2] = pinf - phi @ pinf @ phi.T
        # the pulls act on the deviation from the prior (heights: prior 0)
        x = self.prior + F @ (self.x - self.prior)
        P = F @ self.P @ F.T + Q
        # -- measurement
        H = np.zeros(n)
        H[0] = self.aR
        H[1] = self.aA
        H[2] = self.aX
        if self.iM >= 0:
            H[self.iM] = self.aM
        if self.iC >= 0:
            H[self.iC] = self.aC
        if self.iA >= 0:
            H[self.iA] = self.aS0
        if iH >= 0:
            gbar = self.aG / self.aGt if self.aGt > 0.0 else 0.0
            H[iH] = gbar * self.Mg
            H[iH + 2] = -gbar * self.Mg
        nu = self.aY - H @ (x - self.ref)
        R0 = c.power_noise_w2s * T + c.power_rel_w2s * self.aE2
        R = R0 * self.noise_scale
        PH = P @ H
        HPH = float(H @ PH)
        S_ = HPH + R
        if c.adapt_windows > 0:
            e2 = min(nu * nu, c.adapt_clip * S_)
            b = 1.0 / c.adapt_windows
            r = (1.0 - b) * self.noise_scale + b * max(e2 - HPH, 0.0) / R0
            self.noise_scale = min(c.adapt_max, max(c.adapt_min, r))
        z = nu / math.sqrt(S_)
        if c.change_threshold > 0:
            buf = self._zbuf
            zc = math.sqrt(c.gate_nis)  # one outlier counts as one gate-sized window at most
            # per level state its regressor; last, that of a grade the GPS height does not show
            # (a slope error of the height states: energy g_bar M g x slope x window distance)
            hill = [H[iH] * S] if iH >= 0 and c.change_hill else []
            buf.append((min(zc, max(-zc, z)), nu, S_, [H[i] for i in self._level] + hill, S))
            if len(buf) > c.change_window:
                buf.pop(0)
            if len(buf) == c.change_window and abs(sum(b[0] for b in buf)) > (
                c.change_threshold * math.sqrt(c.change_window)
            ):
                dx = self._change(buf, x, P)
                nu -= float(H @ dx)
                buf.clear()
                self._no_gate = c.change_window  # a change is not an outlier: let it in
                PH = P @ H
                HPH = float(H @ PH)
                S_ = HPH + R
        nis = nu * nu / S_
        if self._no_gate > 0:
            self._no_gate -= 1
        elif nis > c.gate_nis:
            self.rejected += 1
            S_ = nu * nu / c.gate_nis  # bounded influence: as if R were this much larger
        K = PH / S_
        x = x + K * nu
        IKH = np.eye(n) - np.outer(K, H)
        P = IKH @ P @ IKH.T + np.outer(K, K) * (S_ - HPH)
        P = 0.5 * (P + P.T)
        np.clip(x, self.lo, self.hi, out=x)
        if np.all(np.isfinite(x)) and np.all(np.isfinite(P)):
            self.x = x
            self.P = P
        else:
            self.invalid += 1
        self.nis = nis
        self.last_innovation_j = nu
        self.last_innovation_var_j2 = S_
        self.updates += 1
        self.distance_m += S
        self.time_s += T
        self._acc_reset()

    def _change(self, buf, x, P) -> np.ndarray:
        """A detected change: one level state (rolling, aero, aux, mass) jumped at the most
        likely onset within the buffered windows - or the road climbs or falls where the GPS
        height does not show it (``change_hill``: a slope error of the height states, which
        fades over the height error's correlation length instead of being carried to the end
        of the drive as a heavier car, more rolling resistance or an unlogged heater).  Each
        candidate's jump has the prior ``N(0, (change_max_prior_sd x its prior std)^2)``; the
        one with the largest Bayes factor given the innovations since the onset (the jump's
        marginal likelihood: a jump the windows cannot pin down earns less) jumps by its
        posterior mean, and its variance grows by the jump squared plus ``change_inflation`` x
        its prior variance.  Updates x and P in place, returns the change."""
        c = self.cfg
        # the evidence: the windows since the change began, its onset the one that maximises
        # (sum of z after it)^2 / their number (the windows before it say nothing of the jump)
        zs = [b[0] for b in buf]
        j0 = max(range(len(zs)), key=lambda j: sum(zs[j:]) ** 2 / (len(zs) - j))
        buf = buf[j0:]
        iH = self.iH
        cands = list(self._level) + ([iH + 1] if iH >= 0 and c.change_hill else [])
        best, step, best_j = -math.inf, 0.0, -1
        for j, i in enumerate(cands):
            a = sum(b[3][j] * b[1] / b[2] for b in buf)
            bb = sum(b[3][j] * b[3][j] / b[2] for b in buf)
            if not bb > 0.0:
                continue
            vc = (c.change_max_prior_sd * self.prior_sd[i]) ** 2
            log_bf = 0.5 * a * a / (bb + 1.0 / vc) - 0.5 * math.log1p(bb * vc)
            if log_bf > best:
                best, step, best_j = log_bf, a / (bb + 1.0 / vc), j
        dx = np.zeros(self.n)
        if best_j < 0:
            return dx
        i = cands[best_j]
        if iH >= 0 and i == iH + 1:
            # the slope error since the run began: the height error has grown by slope x the
            # distance (to this window's end; at its start, h_prev, without this window's)
            dist = sum(b[4] for b in buf)
            dx[iH + 1] = step
            dx[iH] = step * dist
            dx[iH + 2] = step * (dist - buf[-1][4])
            x += dx
            P[iH : iH + 3, iH : iH + 3] += np.outer(dx[iH : iH + 3], dx[iH : iH + 3])
            P[iH + 1, iH + 1] += c.change_inflation * self.prior_sd[iH + 1] ** 2
            self.changes += 1
            self.last_change = 'hill'
            return dx
        new = min(self.hi[i], max(self.lo[i], x[i] + step))
        dx[i] = new - x[i]
        x[i] = new
        P[i, i] += dx[i] ** 2 + c.change_inflation * self.prior_sd[i] ** 2
        self.changes += 1
        self.last_change = self.names[i]
        return dx

    # ---- results --------------------------------------------------------------------------
    def calibrated_power_w(self, row) -> float:
        """The calibrated model's battery terminal power [W] for a reference-model row (the
        estimator's own linearisation: the row's power plus the corrections times the row's
        sensitivities and the unlogged draw; the GPS height error is measurement noise, not
        part of the prediction).  Cheap (one chain gain), for a node that publishes a calibrated
        power per sample; for current and SOC run the chain with ``calibration().vehicle()``."""
        x, ref = self.x, self.ref
        p = row.battery_power_w
        if row.dt_s > 0.0:
            g = self.gain(
                row.motor_speed_radps,
                row.motor_torque_nm,
                row.wheel_power_demand_w,
                row.mode,
                row.limits,
            )
            gv = g * row.wheel_speed_radps * self._R
            f = (x[0] - ref[0]) * row.rolling_force_n + (x[1] - ref[1]) * row.aero_force_n
            if self.iM >= 0:
                f += (x[self.iM] - ref[self.iM]) * (row.inertia_force_n + row.grade_force_n)
            if self.iC >= 0:
                f += (
                    x[self.iC]
                    * row.rolling_force_n
                    * math.exp(-self.dist_total / self.cfg.cold_length_m)
                )
            if not row.limits & BATTERY_LIMIT_BITS:  # a battery limit pins the terminal power
                p += x[2]
                if self.iA >= 0:
                    p += x[self.iA] * math.exp(-self.time_total / self.cfg.start_time_s)
            p += gv * f
        return p

    def calibration(self) -> Calibration:
        """Snapshot of the current estimate."""
        var = np.diag(self.P)
        names = self.names
        vals = {k: float(v) for k, v in zip(names, self.x)}
        std = {k: math.sqrt(max(float(v), 0.0)) for k, v in zip(names, var)}
        exc = {}
        for i, k in enumerate(names):
            if k.startswith('height'):
                continue
            exc[k] = min(1.0, max(0.0, 1.0 - float(var[i]) / self.prior_sd[i] ** 2))
        return Calibration(
            names=names,
            values=vals,
            std=std,
            excitation=exc,
            covariance=tuple(tuple(float(v) for v in row) for row in self.P),
            distance_m=self.distance_m,
            time_s=self.time_s,
            distance_since_start_m=self.dist_total,
            time_since_start_s=self.time_total,
            cold_length_m=self.cfg.cold_length_m,
            start_time_s=self.cfg.start_time_s,
            updates=self.updates,
            rejected=self.rejected,
            changes=self.changes,
            invalid=self.invalid,
            noise_scale=self.noise_scale,
            charging_samples=self.charging,
        )


@dataclass
class CalibrationRun:
    """Result of :func:`run_calibration`: the snapshot at each requested sample index (after that
    sample) and at the end, and the trace of the estimate at every window close."""

    snapshots: Dict[int, Calibration]
    final: Calibration
    window_end_index: np.ndarray  # sample index at which each window closed
    values: np.ndarray  # (windows, states)
    std: np.ndarray  # (windows, states)
    names: Tuple[str, ...]
    innovation_j: np.ndarray  # per window: measured - predicted energy [J]
    innovation_var_j2: np.ndarray  # its variance (as used, after gating) [J^2]


def run_calibration(
    vehicle: VehicleParams,
    sim,
    measured_power_w,
    config: Optional[CalibrationConfig] = None,
    snapshot_at: Sequence[int] = (),
    calibrator=None,
) -> CalibrationRun:
    """Whole-array path: ``sim`` is the reference model's ``SimResult`` of the drive
    (``simulate(vehicle, ...)``), ``measured_power_w`` the measured ``V*I`` per sample (NaN:
    none).
    The per-sample regressors are computed with numpy, the windows are closed and updated exactly
    as :meth:`LoadCalibrator.step` does.  ``calibrator``: a factory ``(vehicle, config) ->``
    LoadCalibrator subclass (another update rule on the same windows; default LoadCalibrator)."""
    config = CalibrationConfig() if config is None else config
    cal = (calibrator or LoadCalibrator)(vehicle, config)
    n = len(sim)
    p = np.asarray(measured_power_w, dtype=float)
    if p.shape != (n,):
        raise ValueError(f'measured_power_w must have one value per sample ({n})')
    dt = np.asarray(sim.dt_s, dtype=float)
    vm = np.asarray(sim.wheel_speed_radps, dtype=float) * vehicle.wheel_radius_m
    ok = np.isfinite(p) & (np.abs(np.nan_to_num(p, nan=np.inf)) <= config.max_abs_power_w)
    bad = ~ok & ~np.isnan(p)  # present but unusable (counted as invalid)
    charging = np.zeros(n, dtype=bool)
    if config.charging_power_w > 0.0:  # a charger at a standstill: not a load
        charging = ok & (np.asarray(sim.mode) == 0) & (np.nan_to_num(p) < -config.charging_power_w)
        ok &= ~charging
    g = cal.gain.v(
        sim.motor_speed_radps,
        sim.motor_torque_nm,
        sim.wheel_power_demand_w,
        sim.mode,
        sim.limits,
    )
    pm = np.full(n, np.nan)
    valid = np.zeros(n, dtype=bool)
    if config.step_mean_measurement:
        pm[1:] = p[1:]
        valid[1:] = ok[1:] & (dt[1:] > 0.0)
    else:
        pm[1:] = 0.5 * (p[1:] + p[:-1])
        valid[1:] = ok[1:] & ok[:-1] & (dt[1:] > 0.0)
    fm = np.asarray(sim.inertia_force_n) + np.asarray(sim.grade_force_n)
    moving = np.asarray(sim.mode) != 0
    free = np.where((np.asarray(sim.limits) & BATTERY_LIMIT_BITS) != 0, 0.0, 1.0)
    pb = np.asarray(sim.battery_power_w, dtype=float)
    fr = np.asarray(sim.rolling_force_n, dtype=float)
    fa = np.asarray(sim.aero_force_n, dtype=float)
    clock = (dt > 0.0) & (vm >= 0.0)
    snaps = {int(k) for k in snapshot_at}
    out: Dict[int, Calibration] = {}
    ends, vals, sds, nus, ss = [], [], [], [], []
    cal.invalid = int(np.count_nonzero(bad)) if n else 0
    invalid_final = cal.invalid
    cal.invalid = 0
    chg_cum = np.cumsum(charging)
    dtl, vml, pml, pbl, gl = dt.tolist(), vm.tolist(), pm.tolist(), pb.tolist(), g.tolist()
    frl, fal, fml, mvl, vl, cl, frel = (
        fr.tolist(),
        fa.tolist(),
        fm.tolist(),
        moving.tolist(),
        valid.tolist(),
        clock.tolist(),
        free.tolist(),
    )
    add = cal._add
    for k in range(n):
        if cl[k]:
            cal.dist_total += vml[k] * dtl[k]
            cal.time_total += dtl[k]
        if vl[k] and add(
            dtl[k], vml[k], pml[k], pbl[k], gl[k], frl[k], fal[k], fml[k], mvl[k], frel[k]
        ):
            ends.append(k)
            vals.append(cal.x.copy())
            sds.append(np.sqrt(np.maximum(np.diag(cal.P), 0.0)))
            nus.append(cal.last_innovation_j)
            ss.append(cal.last_innovation_var_j2)
        if k in snaps:
            out[k] = replace(
                cal.calibration(),
                invalid=cal.invalid + int(np.count_nonzero(bad[: k + 1])),
                charging_samples=int(chg_cum[k]),
            )
    cal.invalid += invalid_final
    cal.charging = int(chg_cum[-1]) if n else 0
    m = cal.n
    return CalibrationRun(
        snapshots=out,
        final=cal.calibration(),
        window_end_index=np.asarray(ends, dtype=np.int64),
        values=np.asarray(vals).reshape(-1, m),
        std=np.asarray(sds).reshape(-1, m),
        names=cal.names,
        innovation_j=np.asarray(nus, dtype=float),
        innovation_var_j2=np.asarray(ss, dtype=float),
    )
