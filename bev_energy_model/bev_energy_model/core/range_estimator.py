"""Remaining-range estimate from a SOC estimate and the recent consumption (pure Python, no ROS).

Remaining usable energy (Wh) from the SOC estimate down to ``min_soc``::

    E(soc) = eta * Q_ah * integral_{min_soc}^{soc} OCV(s) ds        (0 below min_soc)

integrated exactly over the piecewise-linear OCV table (trapezoids on the breakpoints, not a
constant voltage).  ``eta`` (``RangeConfig.discharge_efficiency``; default 1.0) converts OCV
energy to terminal energy, the basis the consumption is measured in; ``eta=None`` takes the
ratio terminal/internal battery energy of the reference-cycle simulation (~0.98 for UDDS).

Consumption (Wh/km, terminal battery energy per distance): the history of the drive (from the
cumulative battery energy and distance the caller passes; see "long-horizon" below) blended with
a model's consumption::

    c = w * c_history + (1 - w) * c_model

``c_model``: a calibrated model's consumption on its reference drive when the caller passes one
(``update(model=(Wh/km, std, cycle))``: bev_msgs/ModelCalibration, core.calibration.
ReferenceConsumption), else the preset's on ``reference_cycle`` (``simulate`` of e.g. UDDS,
cached per vehicle and cycle).  ``blend='inverse_variance'`` (default): ``w = var_m / (var_m +
var_h)``, each side's variance as a forecast of the driving ahead: the model's its calibration
std^2 + ``(model_rel_std c_model)^2`` (the preset's: ``(ref_rel_std c_ref)^2``), the history's
the batch-means error of its mean + ``(history_rel_std c_history)^2 L / (L + history)``
(``L = history_length_m``); both relative terms measured on the fit trips of the TUM data
(validate/validate_online.py --part range: the first part of a trip costs 1.6x its rest per km
on average, so a short history is a poor forecast).  ``blend='distance'`` (the estimator before
the calibration): ``w = history distance / window_m``, 1 once the window is full.
The window is tapered (weight ``1 - taper*age/window_m``, ``taper=0`` = flat) and, by default,
leaves out driving at SOC above ``vehicle.soc_max`` (regen limited there, not representative).
``consumption_source`` is REFERENCE_CYCLE below ``min_window_m`` of history, WINDOW after a
detected change of driving (the history alone: the model's reference is no prior then) or, with
``blend='distance'``, once the window is full, BLENDED otherwise.

Charging: a car at a standstill only discharges (its aux draw), so a battery energy increment at a
standstill whose mean power is below ``-RangeConfig.charging_power_w`` is a charger's (AC or DC,
the CAN bridge running through a charging stop).  It is not driving: the consumption history and
the loss moment leave it out (``RangeOutput.charged_wh`` counts it), and the empirical capacity
takes its SOC reference anew after it; the SOC and so the remaining energy follow the charge.

Bounds (``confidence``, e.g. 0.9, with ``k = Phi^-1((1 + confidence) / 2)``):

* energy: SOC +- k * sigma_soc (and the capacity's sigma when given), i.e.
  ``E(soc -+ k sigma)`` with the capacity at ``Q -+ k sigma_Q``;
* consumption: ``c +- k * sigma_c`` with ``sigma_c^2 = w^2 * (sigma_km^2 / n_eff + var_h) +
  (1 - w)^2 var_m`` where ``sigma_km`` is the std of the per-km consumption in the
  window and ``n_eff = max(1, remaining_km / decorrelation_km)`` (the future mean over the
  remaining distance varies less than single kilometres do), floored at ``min_rel_spread * c``;
* range: ``lower = E_lower / c_upper``, ``upper = E_upper / c_lower``.

Fields of :class:`RangeOutput` are those of bev_msgs/RangeEstimate (same names and units).
The OCV / loss integrals and the reference-cycle consumption are in :mod:`.range_energy`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
from typing import Dict, Optional, Tuple

import numpy as np

from .range_energy import (
    _LossIntegral,
    _OcvIntegral,
    reference_consumption,
    reference_pace_s_per_km,
    usable_energy_wh,
)
from .tables import Table1D
from .vehicle import VehicleParams

__all__ = [
    'RangeConfig',
    'RangeOutput',
    'RangeEstimator',
    'usable_energy_wh',
    'reference_consumption',
    'SOURCE_REFERENCE_CYCLE',
    'SOURCE_WINDOW',
    'SOURCE_BLENDED',
    'RANGE_ESTIMATE_FIELDS',
]

SOURCE_REFERENCE_CYCLE = 0
SOURCE_WINDOW = 1
SOURCE_BLENDED = 2

RANGE_ESTIMATE_FIELDS = (
    'range_m',
    'range_lower_m',
    'range_upper_m',
    'confidence',
    'remaining_energy_wh',
    'remaining_energy_lower_wh',
    'remaining_energy_upper_wh',
    'min_soc',
    'consumption_wh_per_km',
    'consumption_lower_wh_per_km',
    'consumption_upper_wh_per_km',
    'consumption_source',
    'window_distance_m',
    'reference_cycle',
)


@dataclass(frozen=True)
class RangeConfig:
    """Range estimator settings (units in the names)."""

    min_soc: Optional[float] = None  # SOC treated as empty [1]; None = vehicle.soc_min
    capacity_ah: Optional[float] = None  # capacity for the energy [Ah]; None = vehicle's
    #                                        (update(..., capacity_ah=) overrides per call)
    discharge_efficiency: Optional[float] = (
        1.0  # eta (see module doc); None = from the reference sim
    )
    window_m: float = 15000.0  # recent-consumption window [m]
    min_window_m: float = 1000.0  # below this window distance: reference cycle only [m]
    bin_m: float = 1000.0  # per-km consumption bins for the spread [m]
    sample_m: float = 100.0  # distance resolution of the stored history [m]
    reference_cycle: str = 'udds'  # shipped cycle simulated for the reference consumption
    ref_rel_std: float = 0.15  # relative 1-sigma uncertainty of the reference consumption
    model_rel_std: float = 0.29  # the same for the calibrated model's (on top of the std from
    #                                        its calibration): how the rest of a drive differs
    #                                        from its reference prediction (rms on the fit trips
    #                                        at 20/40/60 %: validate_online.py --part range;
    #                                        measured 0.29 with the drive's own pace, 0.23 since
    #                                        the pace has its 10 km prior: kept, not re-tuned)
    blend: str = 'inverse_variance'  # history vs model: 'inverse_variance' (weights 1/var) or
    #                                        'distance' (weight window distance / window_m)
    history_rel_std: float = 1.14  # inverse variance: relative 1-sigma error of the history
    #                                        as a forecast of the driving ahead beyond its
    #                                        statistical error, over a history of ~0 km; it falls
    #                                        as L / (L + history) with L = history_length_m
    #                                        (validate_online.py --part range: fit trips, at
    #                                        histories of 1.5-27 km, median 5.7 km: the first
    #                                        part of a trip costs 1.6x the rest per km on average)
    history_length_m: float = 15000.0  # L: a history this long is half as unrepresentative
    #                                        (ASSUMED: the trips are too short to measure it)
    decorrelation_km: float = 5.0  # see n_eff in the module doc [km]
    measured_aux: bool = True  # before the first calibrated model: the preset's reference
    #                                        consumption with the drive's measured aux power
    #                                        (update(..., aux_power_w=)) in place of the preset's
    min_rel_spread: float = 0.02  # floor of sigma_c / c [1]
    confidence: float = 0.9  # coverage the bounds aim at [1]
    min_consumption_wh_per_km: float = (
        20.0  # floor (a downhill window must not give infinite range)
    )
    taper: float = 1.0  # window weight 1 - taper * age / window_m (0 = flat
    #                                        window; 1 = triangular, damps periodic driving
    #                                        patterns)
    exclude_regen_limited: bool = True  # keep driving at SOC > vehicle.soc_max (regen limited by
    #                                        the BMS, so consumption is higher) out of the window
    # --- long-horizon consumption (see "Consumption" in the module doc) ----------------------
    forgetting_m: float = 80000.0  # exponential forgetting distance of the history
    #                                        average [m]; 0 = window only (the old estimator).
    #                                        Abrupt changes restart the history (change_sigma),
    #                                        so this only has to follow slow drift; a shorter one
    #                                        lets a periodic pattern through (repeated UDDS, within
    #                                        5 %: 40 km 89.6 %, 80 km 90.9 %, 150 km 91.4 %)
    change_sigma: float = 3.0  # |recent window - history| above this many sigma =
    #                                        a change of driving: history restarted at the change
    # --- energy basis (see "Remaining energy" in the module doc) ----------------------------
    battery_loss_model: bool = True  # subtract the battery's R*I^2 losses, growing at low
    #                                        SOC, from the remaining energy
    empirical_capacity: bool = True  # also measure the capacity in the consumption's basis:
    #                                        measured energy / modelled energy over the SOC drop
    capacity_prior_rel_std: float = 0.03  # 1-sigma of the given capacity in that basis [1]
    capacity_ref_soc_std: float = 0.002  # SOC reference taken once sqrt(soc_var) is below [1]
    # --- external charging (see "Charging" in the module doc) ---------------------------------
    charging_power_w: float = 500.0  # at a standstill, terminal power below -this = a charger
    #                                        (a parked car only discharges: aux draw); 0 = off

    def __post_init__(self):
        if not 0.0 < self.confidence < 1.0:
            raise ValueError('RangeConfig.confidence must be in (0, 1)')
        for n in (
            'window_m',
            'bin_m',
            'sample_m',
            'min_consumption_wh_per_km',
            'change_sigma',
            'capacity_prior_rel_std',
            'capacity_ref_soc_std',
        ):
            if not getattr(self, n) > 0:
                raise ValueError(f'RangeConfig.{n} must be > 0')
        if not self.forgetting_m >= 0:
            raise ValueError('RangeConfig.forgetting_m must be >= 0')
        if self.blend not in ('inverse_variance', 'distance'):
            raise ValueError("RangeConfig.blend must be 'inverse_variance' or 'distance'")
        if not (self.model_rel_std >= 0 and self.ref_rel_std > 0 and self.history_rel_std >= 0):
            raise ValueError('RangeConfig: model_rel_std, history_rel_std >= 0, ref_rel_std > 0')
        if not self.history_length_m > 0:
            raise ValueError('RangeConfig.history_length_m must be > 0')
        if not self.charging_power_w >= 0:
            raise ValueError('RangeConfig.charging_power_w must be >= 0')


#: below this mean speed [m/s] a step is a standstill for the charging rule (RangeConfig /
#: core.forecast.history_forecast_wh): a parked car can only discharge
CHARGING_STANDSTILL_MPS = 0.3


@dataclass
class RangeOutput:
    """One range estimate: the bev_msgs/RangeEstimate fields plus diagnostic extras."""

    range_m: float
    range_lower_m: float
    range_upper_m: float
    confidence: float
    remaining_energy_wh: float
    remaining_energy_lower_wh: float
    remaining_energy_upper_wh: float
    min_soc: float
    consumption_wh_per_km: float
    consumption_lower_wh_per_km: float
    consumption_upper_wh_per_km: float
    consumption_source: int
    window_distance_m: float
    reference_cycle: str
    # extras (not in the message)
    window_consumption_wh_per_km: float = 0.0
    reference_consumption_wh_per_km: float = 0.0
    window_weight: float = 0.0  # weight of the history average vs the reference cycle
    history_consumption_wh_per_km: float = 0.0  # long-horizon (forgetting) average
    history_distance_m: float = 0.0  # its effective (forgotten) distance
    capacity_used_ah: float = 0.0  # capacity in the energy's basis (see _capacity)
    loss_moment_w: float = 0.0  # sum P^2 dt / sum P dt of the history
    change_count: int = 0  # detected changes of driving (history restarts)
    charged_wh: float = 0.0  # energy put in by a charger at a standstill (kept out) [Wh]
    model_consumption_wh_per_km: float = 0.0  # the model's consumption blended with the history
    model_consumption_std_wh_per_km: float = 0.0  # its 1 sigma (calibration + model_rel_std)

    def msg_fields(self) -> Dict[str, object]:
        return {k: getattr(self, k) for k in RANGE_ESTIMATE_FIELDS}


def _norm_ppf(p: float) -> float:
    from scipy.stats import norm

    return float(norm.ppf(p))


class RangeEstimator:
    """Streaming range estimator: ``update(time_s, distance_m, battery_energy_wh, soc, soc_var)``.

    ``distance_m`` and ``battery_energy_wh`` are cumulative (odometer and terminal battery energy,
    + = discharged) since any fixed origin; a decrease of the distance is treated as a restart
    of the history.  The battery power for the loss model is taken from consecutive calls
    (``d energy / d time``), so calls about once a second or faster are assumed.
    """

    def __init__(self, vehicle: VehicleParams, config: RangeConfig = RangeConfig()):
        self.vehicle = vehicle
        self.cfg = config
        self.min_soc = float(vehicle.soc_min if config.min_soc is None else config.min_soc)
        self._g = _OcvIntegral(vehicle.ocv_soc, vehicle.ocv_v)
        self._g_min = self._g(self.min_soc)
        self._ocv = Table1D(vehicle.ocv_soc, vehicle.ocv_v)
        self._h = _LossIntegral(vehicle)
        self.c_ref, ratio = reference_consumption(vehicle, config.reference_cycle)
        self._ref_s_per_km = reference_pace_s_per_km(config.reference_cycle)
        self.eta = (
            ratio if config.discharge_efficiency is None else float(config.discharge_efficiency)
        )
        self._k = _norm_ppf(0.5 * (1.0 + config.confidence))
        self.reset()

    def reset(self) -> None:
        self._segs: deque = deque()  # (end distance_m, segment m, segment Wh), >= sample_m each
        self._seg_sum_d = 0.0
        self._seg_start: Optional[Tuple[float, float]] = None
        self._bins: deque = deque()  # closed per-bin consumptions [Wh/km], (end_m, value)
        self._bin_start: Optional[Tuple[float, float]] = None
        self._last: Optional[RangeOutput] = None
        self._last_d = -math.inf
        # long-horizon history (exponential forgetting in distance)
        self._hist_e = 0.0  # forgotten sum of segment energy [Wh]
        self._hist_d = 0.0  # forgotten sum of segment distance [m]
        self._hist_bins: deque = deque()  # per-bin consumptions since the last restart
        self._bins_version = 0  # counts every change of _bins / _hist_bins (the memo's key)
        self._vd_memo: dict = {}  # _var_density of unchanged bins: {use: (key, value)}
        self.change_count = 0
        # battery power moment for the loss model
        self._p_prev: Optional[Tuple[float, float, float]] = None  # (time, energy, distance)
        self._m_p2 = 0.0  # forgotten sum of P^2 dt [W^2 s]
        self._m_p1 = 0.0  # forgotten sum of P dt [W s]
        # empirical capacity: SOC/energy reference
        self._ref: Optional[Tuple[float, float, float]] = None  # (soc, soc_var, energy_wh)
        # external charging: the energy a charger put in [Wh], kept out of the history
        self.charged_wh = 0.0
        self.charging_s = 0.0
        self._chg_prev: Optional[Tuple[float, float, float]] = None  # (time, distance, energy)

    # ------------------------------------------------------------------------------------
    def _basis(self, soc: float, r0_scale: float, moment_w: float) -> float:
        """Terminal energy per Ah of capacity from ``soc`` down to 0 in the loss model [Wh/Ah]:
        G(soc) - M * H(soc) (M = moment_w; H with the R0 table scaled by r0_scale)."""
        return self._g(soc) - moment_w * self._h(soc, r0_scale)

    def loss_moment_w(self) -> float:
        """M = sum P^2 dt / sum P dt of the (forgotten) history [W]; the battery losses per Ah
        are ~ R * M / OCV, so the terminal energy of an Ah falls with R(SOC) rising at low SOC."""
        if not self.cfg.battery_loss_model or self._m_p1 <= 0.0:
            return 0.0
        return self._m_p2 / self._m_p1

    def energy_wh(
        self, soc: float, capacity_ah: Optional[float] = None, r0_scale: float = 1.0
    ) -> float:
        """Remaining terminal energy [Wh] from ``soc`` to min_soc with the capacity given (or the
        configured / vehicle one) and the present loss moment (0 before any history)."""
        q = self.vehicle.capacity_ah if capacity_ah is None else capacity_ah
        if self.cfg.capacity_ah is not None and capacity_ah is None:
            q = self.cfg.capacity_ah
        m = self.loss_moment_w()
        return max(
            0.0,
            self.eta
            * q
            * (self._basis(soc, r0_scale, m) - self._basis(self.min_soc, r0_scale, m)),
        )

    def _forget(self, dd: float) -> float:
        L = self.cfg.forgetting_m
        return math.exp(-dd / L) if L > 0 else 1.0

    def _driving_energy(self, t: float, d: float, e: float) -> float:
        """The cumulative battery energy without what a charger put in (see "Charging" in the
        module doc): an increment at a standstill (below CHARGING_STANDSTILL_MPS on average)
        whose mean power is below ``-charging_power_w`` is a charger's; it is kept out, and the
        capacity's SOC reference is taken anew after it (the SOC rose without driving energy)."""
        prev = self._chg_prev
        self._chg_prev = (t, d, e)
        thr = self.cfg.charging_power_w
        if prev is not None and thr > 0.0:
            t0, d0, e0 = prev
            dt = t - t0
            still = 0.0 <= d - d0 < CHARGING_STANDSTILL_MPS * dt
            if dt > 0.0 and still and (e - e0) * 3600.0 / dt < -thr:
                self.charged_wh += e0 - e
                self.charging_s += dt
                self._ref = None
        return e + self.charged_wh

    def _history(self, d: float, e: float, use: bool, t: float) -> None:
        """Store the consumption history in segments of >= sample_m.  ``use=False`` (SOC in the
        regen-limited zone above vehicle.soc_max, when so configured) keeps the sample out of the
        window: consumption there is not representative of the rest of the discharge."""
        cfg = self.cfg
        if d < self._last_d:  # odometer went back: restart the history
            self.reset()
        self._last_d = d
        # power moment (every call, all SOC)
        if self._p_prev is not None:
            t0, e0, d0 = self._p_prev
            dt = t - t0
            if dt > 0.0:
                p = (e - e0) * 3600.0 / dt
                f = self._forget(max(0.0, d - d0))
                self._m_p2 = self._m_p2 * f + p * p * dt
                self._m_p1 = self._m_p1 * f + p * dt
        self._p_prev = (t, e, d)
        if not use:
            self._seg_start = None
            self._bin_start = None
            return
        if self._seg_start is None:
            self._seg_start = (d, e)
            self._bin_start = (d, e)
            return
        d0, e0 = self._seg_start
        if d - d0 >= cfg.sample_m:
            self._segs.append((d, d - d0, e - e0))
            self._seg_sum_d += d - d0
            self._seg_start = (d, e)
            f = self._forget(d - d0)
            self._hist_e = self._hist_e * f + (e - e0)
            self._hist_d = self._hist_d * f + (d - d0)
        while self._segs and d - self._segs[0][0] >= cfg.window_m:
            _, dd, _ = self._segs.popleft()
            self._seg_sum_d -= dd
        if self._bin_start is None:
            self._bin_start = (d, e)
        elif d - self._bin_start[0] >= cfg.bin_m:
            b0, f0 = self._bin_start
            b = (d, (e - f0) / ((d - b0) / 1000.0))
            self._bins.append(b)
            self._hist_bins.append(b)
            self._bin_start = (d, e)
            self._bins_version += 1
        while self._bins and d - self._bins[0][0] > cfg.window_m:
            self._bins.popleft()
            self._bins_version += 1
        keep = max(cfg.window_m, 3.0 * cfg.forgetting_m)
        while self._hist_bins and d - self._hist_bins[0][0] > keep:
            self._hist_bins.popleft()
            self._bins_version += 1

    def _window(self, d: float):
        """(window distance [m], tapered-window consumption [Wh/km] or None)."""
        segs = self._segs
        if not segs:
            return 0.0, None
        L = self.cfg.window_m
        sw_e = 0.0
        sw_d = 0.0
        taper = self.cfg.taper
        for de_end, dd, de in segs:
            age = d - de_end + 0.5 * dd
            w = 1.0 - taper * age / L
            if w < 0.0:
                w = 0.0
            sw_e += w * de
            sw_d += w * dd
        if sw_d <= 0.0:
            return self._seg_sum_d, None
        return self._seg_sum_d, sw_e / (sw_d / 1000.0)

    def _var_density(self, bins) -> Optional[float]:
        """Variance density of the per-distance consumption [(Wh/km)^2 km] by (overlapping)
        batch means: batches of decorrelation_km of consecutive bins; the mean over X km then
        has variance ``density / X``.  Batch means capture the correlation of the per-km values
        (e.g. the anti-correlation of a repeated cycle), which a per-km std would not.  None with
        too few bins."""
        cfg = self.cfg
        nb = max(1, int(round(cfg.decorrelation_km * 1000.0 / cfg.bin_m)))
        n = len(bins)
        if n < nb + 2:
            return None
        a = np.asarray(bins, dtype=float)
        cs = np.concatenate(([0.0], np.cumsum(a)))
        means = (cs[nb:] - cs[:-nb]) / nb
        return float(np.var(means, ddof=1)) * nb * cfg.bin_m / 1000.0

    def _var_density_of(self, use: str, bins, count: int = -1) -> Optional[float]:
        """:meth:`_var_density` of the bins ``bins()`` gives, computed again only when the bins
        changed since the last call for the same ``use`` (the bins change every ``bin_m``, an
        update comes every few metres).  ``count``: how many bins ``bins()`` selects, part of
        the key (the history bins up to a distance: sets cut by a threshold from the same bins
        are equal when their sizes are)."""
        key = (self._bins_version, count)
        hit = self._vd_memo.get(use)
        if hit is not None and hit[0] == key:
            return hit[1]
        vd = self._var_density(bins())
        self._vd_memo[use] = (key, vd)
        return vd

    def _detect_change(self, d: float) -> None:
        """Restart the long history at a change of driving: the flat mean of the recent window
        differs from the history average by more than ``change_sigma`` sigma of that difference
        under "no change" (batch-means variance of the history before the window).  The history
        restarts from the window's segments after the most likely change point (two-mean
        split)."""
        cfg = self.cfg
        segs = self._segs
        wd = self._seg_sum_d
        if cfg.forgetting_m <= 0 or wd < 0.5 * cfg.window_m or self._hist_d <= wd:
            return
        L = cfg.forgetting_m  # the history before the window: remove the window's share
        # one pass for three sums, each from 0 left to right (what sum() did on Python 3.11;
        # 3.12's sum() compensates)
        tot_e = we = wdd = 0.0
        exp = math.exp
        for end, dd, de in segs:
            tot_e += de
            f = exp(-(d - end) / L)
            we += de * f
            wdd += dd * f
        c_w = tot_e / (wd / 1000.0)
        h_d = self._hist_d - wdd
        if h_d < cfg.min_window_m:
            return
        c_h = (self._hist_e - we) / (h_d / 1000.0)
        # noise under "no change": the variability of the history before the window
        lim = d - wd
        n_pre = 0
        for e_, _b in self._hist_bins:
            if e_ <= lim:
                n_pre += 1
        if n_pre * cfg.bin_m < 3.0 * cfg.decorrelation_km * 1000.0:  # >= 3 batches
            return
        vd = self._var_density_of(
            'pre', lambda: [b for e_, b in self._hist_bins if e_ <= lim], n_pre
        )
        if vd is None:
            return
        sig = max(math.sqrt(vd / (wd / 1000.0) + vd / (h_d / 1000.0)), cfg.min_rel_spread * c_h)
        if abs(c_w - c_h) <= cfg.change_sigma * sig:
            return
        # most likely change point inside the window (keep >= min_window_m after it)
        best, best_j = -1.0, 0
        ce = cd = 0.0
        for j, (_, dd, de) in enumerate(segs):
            ce += de
            cd += dd
            rd = wd - cd
            if rd < cfg.min_window_m or cd < cfg.sample_m:
                continue
            diff = abs((tot_e - ce) / rd - ce / cd)
            score = diff * math.sqrt(cd * rd / wd)
            if score > best:
                best, best_j = score, j + 1
        self._hist_e = 0.0
        self._hist_d = 0.0
        for _de_end, dd, de in list(segs)[best_j:]:
            f = self._forget(dd)
            self._hist_e = self._hist_e * f + de
            self._hist_d = self._hist_d * f + dd
        d_start = d - self._hist_d
        self._hist_bins = deque(b for b in self._hist_bins if b[0] - cfg.bin_m >= d_start)
        self._bins_version += 1
        self.change_count += 1

    def _capacity(
        self,
        soc: float,
        soc_var: float,
        e: float,
        q0: float,
        q0_var: float,
        r0_scale: float,
        m: float,
    ) -> Tuple[float, float]:
        """Capacity in the basis of the measured energy [Ah] and its variance: the given capacity
        (prior, capacity_prior_rel_std) combined (inverse variance) with measured energy /
        modelled energy per Ah over the SOC drop since the reference."""
        cfg = self.cfg
        var0 = q0_var + (cfg.capacity_prior_rel_std * q0) ** 2
        if not cfg.empirical_capacity:
            return q0, q0_var
        if self._ref is None:
            if soc_var <= cfg.capacity_ref_soc_std**2:
                self._ref = (soc, soc_var, e)
            return q0, var0
        s_r, v_r, e_r = self._ref
        db = self._basis(s_r, r0_scale, m) - self._basis(soc, r0_scale, m)
        if s_r - soc < 0.02 or db <= 0.0 or e - e_r <= 0.0:
            return q0, var0
        qh = (e - e_r) / (self.eta * db)
        o_r = self._ocv(s_r)
        o_n = self._ocv(soc)
        var_h = qh * qh * (o_r * o_r * v_r + o_n * o_n * soc_var) / (db * db)
        if not var_h > 0.0:
            return qh, 0.0
        wq = var_h / (var0 + var_h)
        q = wq * q0 + (1.0 - wq) * qh
        return q, var0 * var_h / (var0 + var_h)

    def _model(self, model, aux_power_w=None) -> Tuple[float, float, str]:
        """(consumption [Wh/km], its variance, cycle) of the model side of the blend."""
        cfg = self.cfg
        if model is not None:
            c, sd, cycle = model
            if math.isfinite(c) and c > 0.0 and math.isfinite(sd) and sd >= 0.0:
                return c, sd * sd + (cfg.model_rel_std * c) ** 2, str(cycle or cfg.reference_cycle)
        c = self.c_ref
        if (
            cfg.measured_aux
            and aux_power_w is not None
            and math.isfinite(aux_power_w)
            and aux_power_w >= 0.0
        ):
            # the aux load is a constant power at the battery: over the reference cycle it adds
            # its energy per km of the cycle's pace (the calibration's pace prior does the same)
            c = self.c_ref + (aux_power_w - self.vehicle.aux_power_w) * self._ref_s_per_km / 3600.0
            if not c > 0.0:
                c = self.c_ref
        return c, (cfg.ref_rel_std * c) ** 2, cfg.reference_cycle

    def update(
        self,
        time_s: float,
        distance_m: float,
        battery_energy_wh: float,
        soc: float,
        soc_var: float,
        capacity_ah: Optional[float] = None,
        capacity_var_ah2: float = 0.0,
        r0_scale: Optional[float] = None,
        model: Optional[Tuple[float, float, str]] = None,
        aux_power_w: Optional[float] = None,
    ) -> RangeOutput:
        """``r0_scale``: the EKF's R0 table scale (SocEstimate.r0_ohm / table value) for the loss
        model; None = 1.  ``model``: the calibrated model's consumption on its reference drive
        ``(Wh/km, 1 sigma Wh/km, cycle name)`` (bev_msgs/ModelCalibration's
        ``consumption_*``; core.calibration.ReferenceConsumption) instead of the preset's on
        ``reference_cycle``; None = the preset's, with ``aux_power_w`` (the drive's mean
        measured auxiliary power so far [W], None = not measured) in place of the preset's aux
        power over the reference cycle's time per km (``measured_aux``)."""
        cfg = self.cfg
        c_mod, var_mod, cycle = self._model(model, aux_power_w)
        vals = (time_s, distance_m, battery_energy_wh, soc, soc_var)
        if (
            not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals)
            or soc_var < 0
            or (capacity_ah is not None and not (math.isfinite(capacity_ah) and capacity_ah > 0))
            or not (math.isfinite(capacity_var_ah2) and capacity_var_ah2 >= 0)
        ):
            if self._last is not None:
                return self._last
            soc, soc_var, distance_m, battery_energy_wh = 0.0, 0.0, 0.0, 0.0
            capacity_ah, capacity_var_ah2 = None, 0.0
        rs = (
            1.0
            if r0_scale is None or not (math.isfinite(r0_scale) and r0_scale > 0)
            else float(r0_scale)
        )
        d = float(distance_m)
        en = self._driving_energy(float(time_s), d, float(battery_energy_wh))
        use = not (cfg.exclude_regen_limited and soc > self.vehicle.soc_max)
        self._history(d, en, use, float(time_s))
        self._detect_change(d)
        # ---- consumption: long-horizon history average (window only when forgetting_m = 0)
        wd, c_win = self._window(d)
        if c_win is None:
            c_win = c_mod
        if cfg.forgetting_m > 0:
            hd = self._hist_d
            c_hist = self._hist_e / (hd / 1000.0) if hd > 0 else c_mod
            full = min(cfg.window_m, cfg.forgetting_m)
            vd_data = self._var_density_of('hist', lambda: [b for _, b in self._hist_bins])
        else:
            hd, c_hist, full = wd, c_win, cfg.window_m
            vd_data = self._var_density_of('window', lambda: [b for _, b in self._bins])
        # too little history for its own spread: the model's relative spread (see the module doc)
        vd_h = vd_data if vd_data is not None else var_mod * cfg.decorrelation_km
        var_h = vd_h / (hd / 1000.0) if hd > 0 else math.inf  # the history mean's error
        L = cfg.history_length_m  # + how far the history is from the road ahead (see the doc)
        var_h += (cfg.history_rel_std * c_hist) ** 2 * L / (L + hd)
        if hd < cfg.min_window_m:
            w = 0.0
            src = SOURCE_REFERENCE_CYCLE
        elif self.change_count > 0:
            w = 1.0  # (after a detected change the model's reference drive is no prior)
            src = SOURCE_WINDOW
        elif cfg.blend == 'distance':
            w = 1.0 if hd >= full - 2.0 * cfg.sample_m else hd / full
            src = SOURCE_WINDOW if w == 1.0 else SOURCE_BLENDED
        else:  # inverse variance
            w = var_mod / (var_mod + var_h)
            src = SOURCE_BLENDED
        c = w * c_hist + (1.0 - w) * c_mod
        c = max(c, cfg.min_consumption_wh_per_km)
        # ---- energy
        q = self.vehicle.capacity_ah if capacity_ah is None else float(capacity_ah)
        if capacity_ah is None and cfg.capacity_ah is not None:
            q = cfg.capacity_ah
        m = self.loss_moment_w()
        q, q_var = self._capacity(soc, soc_var, en, q, capacity_var_ah2, rs, m)
        k = self._k
        sd = math.sqrt(soc_var)
        sq = math.sqrt(q_var)
        bm = self._basis(self.min_soc, rs, m)
        eta = self.eta

        def en_at(s, qq):
            if s <= self.min_soc:
                return 0.0
            return max(0.0, eta * qq * (self._basis(s, rs, m) - bm))

        e = en_at(soc, q)
        e_lo = en_at(soc - k * sd, max(q - k * sq, 0.0))
        e_hi = en_at(soc + k * sd, q + k * sq)
        rng = e / c * 1000.0
        # ---- consumption spread: error of the history mean + variation of the future mean
        vd = vd_data
        if vd is None:  # too little history: the reference cycle's relative spread
            vd = (cfg.ref_rel_std * c) ** 2 * cfg.decorrelation_km
        x_fut = max(rng / 1000.0, cfg.decorrelation_km)
        x_hist = max(hd / 1000.0, cfg.decorrelation_km)
        if cfg.blend == 'distance':
            var_hist = vd / x_hist if cfg.forgetting_m > 0 else 0.0
            var_c = w * w * (vd / x_fut + var_hist) + (1.0 - w) ** 2 * var_mod
        else:  # the blend's own error + how the future's mean varies
            var_hist = var_h if (cfg.forgetting_m > 0 and w > 0.0) else 0.0
            var_c = w * w * (vd / x_fut + var_hist) + (1.0 - w) ** 2 * var_mod
        s_c = max(math.sqrt(var_c), cfg.min_rel_spread * c)
        c_lo = max(c - k * s_c, cfg.min_consumption_wh_per_km)
        c_hi = c + k * s_c
        out = RangeOutput(
            range_m=rng,
            range_lower_m=e_lo / c_hi * 1000.0,
            range_upper_m=e_hi / c_lo * 1000.0,
            confidence=cfg.confidence,
            remaining_energy_wh=e,
            remaining_energy_lower_wh=e_lo,
            remaining_energy_upper_wh=e_hi,
            min_soc=self.min_soc,
            consumption_wh_per_km=c,
            consumption_lower_wh_per_km=c_lo,
            consumption_upper_wh_per_km=c_hi,
            consumption_source=src,
            window_distance_m=wd,
            reference_cycle=cycle,
            window_consumption_wh_per_km=c_win,
            reference_consumption_wh_per_km=self.c_ref,
            model_consumption_wh_per_km=c_mod,
            model_consumption_std_wh_per_km=math.sqrt(var_mod),
            window_weight=w,
            history_consumption_wh_per_km=c_hist,
            history_distance_m=hd,
            capacity_used_ah=q,
            loss_moment_w=m,
            change_count=self.change_count,
            charged_wh=self.charged_wh,
        )
        self._last = out
        return out
