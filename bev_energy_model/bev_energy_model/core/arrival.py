"""Arrival estimate along a planned route: will the car get there, and with what SOC?

:class:`ArrivalEstimator` holds one :class:`~.route.RoutePlan`.  Setting a plan turns it into the
synthetic speed profile of ``core.route`` and runs the backward chain over it once, with the
calibration of that moment; per profile sample it keeps the cumulative sums every later estimate
needs (chain energy, the energy's sensitivity to each calibration state, the time the battery
power follows the aux draw, the height gain, the chain's SOC) and the exponentially decayed
suffix sums of the transients.  An estimate for a position along the plan is then one binary
search and a few dozen flops (~ 0.1 ms for a 200 km plan; ``bench/bench_route.py``): the energy
from there to the end is the chain's, corrected linearly for how the calibration has moved since
(the linearisation holds to 0.1 % of the energy for 30 % corrections, core.calibration's tests;
beyond ``relinearize_*`` the chain is run again), plus the aux draw ahead and the start-up
transients::

    E = E_chain(p..end) + sum_j J_j(p..end) (x_j - x0_j)              rolling, aero, mass
        + int_free (aux ahead(t) - aux_ref) dt                          HVAC belief / plan aux,
                                                                        LV base, unlogged draw
        + rolling_cold exp(-D0/L) S_cold(p) + aux_start exp(-T0/tau) S_start(p)
        - g_bar M g h_err                                               the height error now

(``core.forecast.predict_energy`` is the same prediction over a logged trace; this is its
cached form over a plan.)  The SOC on arrival is the SOC now minus the energy at the chain's own
SOC-per-Wh over the rest of the plan.

Bounds (``confidence``, default 90 %): the energy's variance is the forecast's (the calibration's
covariance through the sensitivities, the road-load and aux random walks over the distance and
time left, an independent height error at the end, the HVAC belief's error, the model's residual
error) plus the plan-to-profile uncertainty (``ProfileConfig.plan_rel_std_at(distance to go)``
x the energy of driving: the price of not knowing the driver, measured by
``validate/validate_route.py``); the
SOC's adds the SOC estimate's variance.  The probability of arriving above the minimum SOC is
the normal probability of the SOC on arrival exceeding it; the margin is the distance the SOC on
arrival above the minimum would drive at the plan's own consumption ahead (at least the
vehicle's lowest consumption), or, when it is below, minus the distance short of the end (where
the SOC along the plan meets the minimum).

Plans the pack could never drive: a plan longer than ``never_factor`` x the distance a full pack
covers at the vehicle's lowest consumption (flat, 30 km/h, no aux) is not simulated; the answer
is ``unreachable`` with the lowest energy it could take, probability 0 and the distance short of
the end at that consumption.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from statistics import NormalDist
from typing import Optional, Tuple

import numpy as np

from .arrival_types import (  # noqa: I001
    _WH,
    ArrivalConfig,
    ArrivalResult,
    calibration_from_fields,
    lowest_consumption_wh_per_m,
    open_soc_window,
    prior_calibration,
)
from .calibration import (
    BATTERY_LIMIT_BITS,
    Calibration,
    ChainGain,
    calibrated_vehicle,
)
from .model import simulate
from .route import PlanError, RoutePlan, SpeedProfile, speed_profile
from .vehicle import VehicleParams

__all__ = [
    'ArrivalConfig',
    'ArrivalEstimator',
    'ArrivalResult',
    'prior_calibration',
    'calibration_from_fields',
    'lowest_consumption_wh_per_m',
    'open_soc_window',
]


def _decayed_suffix(x: np.ndarray, w: np.ndarray, lam: float) -> np.ndarray:
    """S_j = sum_{k >= j} w_k exp(-(x_k - x_j) / lam) for non-decreasing x, without overflow
    (chunks spanning at most 200 lam)."""
    n = x.size
    out = np.zeros(n)
    if lam <= 0 or n == 0:
        return out
    starts = [0]
    while True:
        nxt = int(np.searchsorted(x, x[starts[-1]] + 200.0 * lam, side='right'))
        if nxt >= n or nxt <= starts[-1]:
            break
        starts.append(nxt)
    carry, x_carry = 0.0, 0.0
    for i in range(len(starts) - 1, -1, -1):
        a = starts[i]
        b = starts[i + 1] if i + 1 < len(starts) else n
        xc = x[a:b] - x[a]
        e = np.exp(-xc / lam)
        rc = np.cumsum((w[a:b] * e)[::-1])[::-1]
        s = rc / e
        if carry:
            s = s + carry * np.exp(-(x_carry - x[a:b]) / lam)
        out[a:b] = s
        carry, x_carry = float(out[a]), float(x[a])
    return out


@dataclass
class _Cache:
    """The per-sample cumulative sums of one chain run over the profile (see the module doc)."""

    d: np.ndarray
    t: np.ndarray
    cE: np.ndarray  # chain battery terminal energy [J]
    cR: np.ndarray  # dE/d rolling factor [J]
    cA: np.ndarray  # dE/d aero factor [J]
    cM: np.ndarray  # dE/d mass factor [J]
    cF: np.ndarray  # time the terminal power follows the aux draw [s]
    cG: np.ndarray  # gain x moving time [s]
    cGt: np.ndarray  # moving time [s]
    cQ: np.ndarray  # the chain's charge drawn [As] (its SOC, unclipped below empty)
    s_cold: np.ndarray  # decayed suffix of the rolling regressor over cold_length_m [J]
    s_start: np.ndarray  # decayed suffix of the free time over start_time_s [s]
    s_hvac: np.ndarray  # decayed suffix of the free time over the HVAC relaxation time [s]
    wR: np.ndarray  # the rolling regressor per step [J] (for S_cold inside a step)
    wF: np.ndarray  # free time per step [s]
    x0: Tuple[float, float, float]  # rolling, aero, mass the chain ran with
    aux_ref_w: float
    charge_ratio: float  # SOC per Wh when the chain's own ratio is not usable [1/Wh]


class ArrivalEstimator:
    """See the module doc.  ``vehicle``: the energy model's preset (its ``capacity_ah`` is the SOC
    basis, as the EKF's)."""

    def __init__(self, vehicle: VehicleParams, config: Optional[ArrivalConfig] = None):
        self.vehicle = vehicle
        self.cfg = ArrivalConfig() if config is None else config
        self.gain = ChainGain(vehicle)
        self.plan: Optional[RoutePlan] = None
        self.profile: Optional[SpeedProfile] = None
        self._cache: Optional[_Cache] = None
        self._tb: Optional[float] = None
        self._soc_ref = 0.8
        self.chain_runs = 0
        self.unreachable = False
        self.last_coef = None
        self.lowest_wh_per_m = lowest_consumption_wh_per_m(vehicle)
        ocv = np.asarray(vehicle.ocv_v, dtype=float)
        self._v_mean = float(np.mean(ocv)) if ocv.size else 350.0

    # -- the plan ------------------------------------------------------------------------------
    @property
    def min_soc(self) -> float:
        m = self.cfg.min_soc
        return float(self.vehicle.soc_min if m is None else m)

    def best_range_m(self) -> float:
        """The distance a full pack covers at the lowest consumption (the 'ever' of a plan)."""
        usable_wh = (1.0 - self.min_soc) * self.vehicle.capacity_ah * self._v_mean
        return usable_wh / self.lowest_wh_per_m

    def clear(self) -> None:
        """Drop the plan."""
        self.plan = None
        self.profile = None
        self._cache = None
        self.unreachable = False

    def set_plan(
        self,
        plan: RoutePlan,
        soc_now: float = 0.8,
        calibration: Optional[Calibration] = None,
        initial_speed_mps: float = 0.0,
        battery_temperature_c: Optional[float] = None,
        calibrated: bool = True,
    ) -> None:
        """Take a new plan (replaces the old one): :class:`~.route.PlanError` when it cannot be
        driven (the old plan is dropped too: a navigation stack sends a new plan because the old
        one no longer holds).  A plan beyond ``never_factor`` x the best range is kept but not
        simulated (estimates say ``unreachable``)."""
        self.clear()
        plan.check()
        self.plan = plan
        self._tb = battery_temperature_c
        self._soc_ref = min(max(float(soc_now), 0.05), 1.0) if math.isfinite(soc_now) else 0.8
        self.unreachable = plan.length_m > self.cfg.never_factor * self.best_range_m()
        if self.unreachable:
            return
        self.profile = speed_profile(plan, initial_speed_mps, self.cfg.profile)
        cal = self._calibration(calibration, calibrated, 0.0)
        self._run_chain(cal if calibrated else None)

    def _calibration(self, cal, calibrated, progress_m) -> Calibration:
        if cal is not None:
            return cal
        return prior_calibration(self.vehicle, self.cfg.forecast.calibration, progress_m)

    def _run_chain(self, cal: Optional[Calibration]) -> None:
        pr = self.profile
        veh = self.vehicle
        x0 = (cal.rolling, cal.aero, cal.mass) if cal is not None else (1.0, 1.0, 1.0)
        veh_c = calibrated_vehicle(veh, *x0) if cal is not None else veh
        veh_c = open_soc_window(veh_c)
        aux_ref = self.cfg.forecast.base_load_w
        res = simulate(
            veh_c,
            pr.time_s,
            pr.speed_mps,
            grade_rad=pr.grade_rad,
            aux_power_w=aux_ref,
            soc0=self._soc_ref,
            battery_temperature_c=self._tb,
        )
        self.chain_runs += 1
        dt = res.dt_s
        g = self.gain.v(
            res.motor_speed_radps,
            res.motor_torque_nm,
            res.wheel_power_demand_w,
            res.mode,
            res.limits,
        )
        vm = res.wheel_speed_radps * veh.wheel_radius_m
        gvd = g * vm * dt
        k_r, k_a, k_m = x0
        fr = res.rolling_force_n / max(k_r, 1e-9)
        fa = res.aero_force_n / max(k_a, 1e-9)
        wR = gvd * fr
        free = ((res.limits & BATTERY_LIMIT_BITS) == 0).astype(float)
        wF = dt * free
        mov = (res.mode != 0).astype(float)
        c = self.cfg.forecast.calibration
        hv = self.cfg.forecast.hvac
        d = np.asarray(pr.distance_m, dtype=float)
        t = np.asarray(pr.time_s, dtype=float)
        ocv0 = float(np.interp(self._soc_ref, veh.ocv_soc, veh.ocv_v))
        self._cache = _Cache(
            d=d,
            t=t,
            cE=np.cumsum(res.battery_power_w * dt),
            cR=np.cumsum(wR),
            cA=np.cumsum(gvd * fa),
            cM=np.cumsum(gvd * (res.inertia_force_n + res.grade_force_n)) / max(k_m, 1e-9),
            cF=np.cumsum(wF),
            cG=np.cumsum(g * dt * mov),
            cGt=np.cumsum(dt * mov),
            cQ=np.cumsum(res.battery_current_a * dt),
            s_cold=_decayed_suffix(d, wR, c.cold_length_m),
            s_start=_decayed_suffix(t, wF, c.start_time_s),
            s_hvac=_decayed_suffix(t, wF, hv.relax_time_s),
            wR=wR,
            wF=wF,
            x0=x0,
            aux_ref_w=aux_ref,
            charge_ratio=1.0 / (ocv0 * veh.capacity_ah),
        )

    # -- estimates -----------------------------------------------------------------------------
    def estimate(
        self,
        progress_m: float,
        soc_now: float,
        soc_var: float = 0.0,
        calibration: Optional[Calibration] = None,
        hvac_now_w: float = 0.0,
        ambient_c: Optional[float] = None,
        calibrated: bool = True,
        aux_given_w: Optional[float] = None,
    ) -> ArrivalResult:
        """The estimate at ``progress_m`` along the plan (distance driven since its start) with
        the SOC now (and its variance), the calibration now (None: the preset prior, at the
        clocks of ``progress_m``) and the HVAC power now with the ambient temperature (used when
        the plan's aux is "as now"; ``aux_given_w``: instead, a constant total aux draw - what
        the model assumes when no aux power is measured).  ``calibrated=False``: the preset as
        it is (open loop)."""
        if self.plan is None:
            raise PlanError('no plan')
        cfg = self.cfg
        fc = cfg.forecast
        soc_now = float(soc_now) if math.isfinite(soc_now) else 0.0
        soc_var = float(soc_var) if math.isfinite(soc_var) and soc_var > 0 else 0.0
        L = self.plan.length_m
        p = min(max(float(progress_m) if math.isfinite(progress_m) else 0.0, 0.0), L)
        min_soc = self.plan.min_arrival_soc
        min_soc = self.min_soc if min_soc is None else float(min_soc)
        zq = NormalDist().inv_cdf(0.5 * (1.0 + fc.confidence))
        cal = self._calibration(calibration, calibrated, p)
        if self.unreachable:
            return self._unreachable(p, soc_now, soc_var, min_soc, zq, calibrated)
        if L - p <= cfg.arrived_m:
            return self._result(
                'arrived',
                'at the end of the plan',
                p,
                0.0,
                0.0,
                0.0,
                soc_now,
                soc_var,
                0.0,
                min_soc,
                zq,
                calibrated,
                0.0,
                {},
            )
        c = self._cache
        if calibrated and self._far(cal):
            self._run_chain(cal)
            c = self._cache
        d = c.d
        j = int(np.searchsorted(d, p, side='right'))
        j = min(max(j, 1), d.size - 1)
        span = d[j] - d[j - 1]
        phi = (p - d[j - 1]) / span if span > 0 else 1.0
        phi = min(max(phi, 0.0), 1.0)

        def rem(a):
            return float(a[-1] - (a[j - 1] + phi * (a[j] - a[j - 1])))

        t_p = float(c.t[j - 1] + phi * (c.t[j] - c.t[j - 1]))
        t_rem = float(c.t[-1]) - t_p
        d_rem = L - p
        e_chain = rem(c.cE)
        J_r, J_a, J_m, F = rem(c.cR), rem(c.cA), rem(c.cM), rem(c.cF)
        gt = rem(c.cGt)
        gbar = rem(c.cG) / gt if gt > 0 else 0.0
        # decayed suffixes at p (inside step j: the rest of that step counts)
        wj_r, wj_f = float(c.wR[j]), float(c.wF[j])
        cfgc = fc.calibration
        s_cold = s_start = 0.0
        if cfgc.cold_length_m > 0:
            s_cold = math.exp(-(float(d[j]) - p) / cfgc.cold_length_m) * (
                float(c.s_cold[j]) - phi * wj_r
            )
        if cfgc.start_time_s > 0:
            s_start = math.exp(-(float(c.t[j]) - t_p) / cfgc.start_time_s) * (
                float(c.s_start[j]) - phi * wj_f
            )
        hv = fc.hvac
        s_hvac = math.exp(-(float(c.t[j]) - t_p) / hv.relax_time_s) * (
            float(c.s_hvac[j]) - phi * wj_f
        )
        vals = cal.values
        k_r, k_a, k_m = (cal.rolling, cal.aero, cal.mass) if calibrated else (1.0, 1.0, 1.0)
        x0 = c.x0
        coef = {'dr': k_r - x0[0], 'da': k_a - x0[1], 'dm': k_m - x0[2]}
        e_road = J_r * coef['dr'] + J_a * coef['da'] + J_m * coef['dm']
        # aux ahead: the plan's, or the HVAC belief from now (+ the LV base load); plus the
        # calibration's unlogged draw
        if self.plan.aux_power_w is not None:
            aux_w, hvac_decay = float(self.plan.aux_power_w), 0.0
        elif aux_given_w is not None and math.isfinite(aux_given_w):
            aux_w, hvac_decay = float(aux_given_w), 0.0
        else:
            amb = hv.default_ambient_c
            if ambient_c is not None and math.isfinite(ambient_c):
                amb = float(ambient_c)
            now = float(hvac_now_w) if math.isfinite(hvac_now_w) else 0.0
            pss = hv.steady_w(amb)
            aux_w, hvac_decay = fc.base_load_w + pss, now - pss
        D0 = cal.distance_since_start_m
        T0 = cal.time_since_start_s
        J_cold = J_start = 0.0
        if 'rolling_cold' in cal.names and cfgc.cold_length_m > 0:
            J_cold = math.exp(-D0 / cfgc.cold_length_m) * s_cold
        if 'aux_start_w' in cal.names and cfgc.start_time_s > 0:
            J_start = math.exp(-T0 / cfgc.start_time_s) * s_start
        Mg = self.vehicle.mass_kg * self.vehicle.gravity_mps2
        J_h = -gbar * Mg
        coef.update(aux_w_per_s=aux_w, hvac_decay_w=hvac_decay, start_w=0.0, cold=0.0)
        coef['height_j'] = 0.0
        if calibrated:
            coef['aux_w_per_s'] += vals.get('aux_w', 0.0)
            if cfgc.start_time_s > 0:
                coef['start_w'] = vals.get('aux_start_w', 0.0) * math.exp(-T0 / cfgc.start_time_s)
            if cfgc.cold_length_m > 0:
                coef['cold'] = vals.get('rolling_cold', 0.0) * math.exp(-D0 / cfgc.cold_length_m)
            coef['height_j'] = J_h * vals.get('height_m', 0.0)
        e_cold = coef['cold'] * s_cold
        aux_total = coef['aux_w_per_s'] * F + hvac_decay * s_hvac + coef['start_w'] * s_start
        e_drive = e_chain - c.aux_ref_w * F + e_road + e_cold + coef['height_j']
        e_total = e_drive + aux_total
        # ---- variance [J^2]
        J = np.zeros(len(cal.names))
        ix = {n: i for i, n in enumerate(cal.names)}
        for name, val in (
            ('rolling', J_r),
            ('aero', J_a),
            ('aux_w', F),
            ('mass', J_m),
            ('rolling_cold', J_cold),
            ('aux_start_w', J_start),
            ('height_m', J_h),
        ):
            if name in ix:
                J[ix[name]] = val
        var_cal = float(J @ cal.cov() @ J)
        var_other = 0.0
        if fc.drift_ahead:
            var_other += cfgc.road_q_per_km * d_rem / 1000.0 / 3.0 * (J_r**2 + J_a**2)
            var_other += cfgc.aux_q_w2_per_s * t_rem**3 / 3.0
        if 'height_m' in ix:
            var_other += (gbar * Mg * cfgc.height_std_m) ** 2
        var_other += (fc.hvac_std_w * t_rem) ** 2
        var_other += (fc.model_rel_std * e_total) ** 2
        var_plan = (cfg.profile.plan_rel_std_at(d_rem) * e_drive) ** 2
        var = max(var_cal + var_other + var_plan, 0.0)
        # ---- SOC on arrival: the chain's SOC per Wh over the rest
        dsoc = rem(c.cQ) / (3600.0 * self.vehicle.capacity_ah)
        e_chain_wh = e_chain * _WH
        ok = abs(e_chain_wh) > 1.0 and dsoc * e_chain_wh > 0
        ratio = dsoc / e_chain_wh if ok else c.charge_ratio
        parts = {
            'calibration': math.sqrt(max(var_cal, 0.0)) * _WH,
            'plan': math.sqrt(var_plan) * _WH,
            'other': math.sqrt(max(var_other, 0.0)) * _WH,
            'soc': math.sqrt(soc_var) / ratio,
        }
        res = self._result(
            'ok',
            '',
            p,
            d_rem,
            t_rem,
            e_total * _WH,
            soc_now,
            soc_var,
            math.sqrt(var) * _WH,
            min_soc,
            zq,
            calibrated,
            aux_total / F if F > 0 else 0.0,
            parts,
            ratio,
        )
        if res.soc_at_arrival < min_soc:
            budget_j = (soc_now - min_soc) / ratio / _WH
            res.margin_m = self._short_by(j, phi, p, t_p, budget_j, coef)
        self.last_coef = (j, phi, p, t_p, coef)
        return res

    def _far(self, cal: Calibration) -> bool:
        x0 = self._cache.x0
        c = self.cfg
        return (
            abs(cal.rolling - x0[0]) > c.relinearize_rolling
            or abs(cal.aero - x0[1]) > c.relinearize_aero
            or abs(cal.mass - x0[2]) > c.relinearize_mass
        )

    def _result(
        self,
        status,
        message,
        p,
        d_rem,
        t_rem,
        e_wh,
        soc_now,
        soc_var,
        sd_wh,
        min_soc,
        zq,
        calibrated,
        aux_mean,
        parts,
        ratio=None,
    ) -> ArrivalResult:
        ratio = self._cache.charge_ratio if ratio is None and self._cache else ratio
        ratio = ratio if ratio is not None else 1.0 / (self._v_mean * self.vehicle.capacity_ah)
        soc_arr = soc_now - ratio * e_wh
        soc_sd = math.sqrt(soc_var + (ratio * sd_wh) ** 2)
        if soc_sd > 0:
            prob = 1.0 - NormalDist().cdf((min_soc - soc_arr) / soc_sd)
        else:
            prob = 1.0 if soc_arr >= min_soc else 0.0
        per_m = max(e_wh / d_rem if d_rem > 0 else 0.0, self.lowest_wh_per_m)
        margin = (soc_arr - min_soc) / (ratio * per_m) if soc_arr >= min_soc else 0.0
        return ArrivalResult(
            status=status,
            message=message,
            progress_m=p,
            plan_length_m=self.plan.length_m,
            distance_to_go_m=d_rem,
            time_to_go_s=t_rem,
            energy_to_go_wh=e_wh,
            energy_to_go_lower_wh=e_wh - zq * sd_wh,
            energy_to_go_upper_wh=e_wh + zq * sd_wh,
            energy_std_wh=sd_wh,
            soc_now=soc_now,
            soc_at_arrival=soc_arr,
            soc_at_arrival_lower=soc_arr - zq * soc_sd,
            soc_at_arrival_upper=soc_arr + zq * soc_sd,
            soc_at_arrival_std=soc_sd,
            min_soc=min_soc,
            probability_arrival=min(max(prob, 0.0), 1.0),
            margin_m=margin,
            confidence=self.cfg.forecast.confidence,
            calibrated=bool(calibrated),
            aux_ahead_mean_w=aux_mean,
            std_parts_wh=parts,
        )

    def _short_by(self, j, phi, p, t_p, budget_j, coef) -> float:
        """Minus the distance short of the end: where the cumulative energy of the estimate
        along the plan (the same terms as :meth:`estimate`, sample by sample) reaches the
        energy the SOC now holds above the minimum."""
        along = self.energy_along(j, phi, p, t_p, coef)
        if budget_j <= 0:
            return -(self.plan.length_m - p)
        k = int(np.searchsorted(along, budget_j, side='left'))
        if k >= along.size:
            return 0.0
        return -(self.plan.length_m - max(float(self._cache.d[j + k]), p))

    def energy_along(self, j, phi, p, t_p, coef) -> np.ndarray:
        """The estimate's cumulative energy [J] from ``p`` to each profile sample j.. (its last
        value is the energy to go of :meth:`estimate`)."""
        c = self._cache
        fc = self.cfg.forecast
        cfgc = fc.calibration

        def cum(a):
            return a[j:] - (a[j - 1] + phi * (a[j] - a[j - 1]))

        # step j counts from p on: its weight scaled by (1 - phi)
        wF = c.wF[j:].copy()
        wR = c.wR[j:].copy()
        wF[0] *= 1.0 - phi
        wR[0] *= 1.0 - phi
        F = cum(c.cF)
        e = cum(c.cE) - c.aux_ref_w * F
        e += coef['dr'] * cum(c.cR) + coef['da'] * cum(c.cA) + coef['dm'] * cum(c.cM)
        e += coef['aux_w_per_s'] * F
        tj = c.t[j:] - t_p
        dj = c.d[j:] - p
        if coef['hvac_decay_w']:
            e += coef['hvac_decay_w'] * np.cumsum(wF * np.exp(-tj / fc.hvac.relax_time_s))
        if coef['start_w'] and cfgc.start_time_s > 0:
            e += coef['start_w'] * np.cumsum(wF * np.exp(-tj / cfgc.start_time_s))
        if coef['cold'] and cfgc.cold_length_m > 0:
            e += coef['cold'] * np.cumsum(wR * np.exp(-dj / cfgc.cold_length_m))
        if coef['height_j']:
            # the height error comes back over the rest in proportion to the moving time
            gt = cum(c.cGt)
            e += coef['height_j'] * (gt / gt[-1] if gt[-1] > 0 else np.zeros(gt.size))
        return e

    def _unreachable(self, p, soc_now, soc_var, min_soc, zq, calibrated) -> ArrivalResult:
        d_rem = self.plan.length_m - p
        e_low = self.lowest_wh_per_m * d_rem
        ratio = 1.0 / (self._v_mean * self.vehicle.capacity_ah)
        budget_m = max(soc_now - min_soc, 0.0) / ratio / self.lowest_wh_per_m
        res = self._result(
            'unreachable',
            f'the plan is {self.plan.length_m / 1000:.0f} km; a full pack drives at most '
            f'{self.best_range_m() / 1000:.0f} km at the lowest consumption '
            f'({1000 * self.lowest_wh_per_m:.0f} Wh/km, flat, 30 km/h, no aux): not simulated',
            p,
            d_rem,
            d_rem / (30.0 / 3.6),
            e_low,
            soc_now,
            soc_var,
            0.0,
            min_soc,
            zq,
            calibrated,
            0.0,
            {},
            ratio,
        )
        res.probability_arrival = 0.0
        res.margin_m = -(d_rem - min(budget_m, d_rem))
        return res
