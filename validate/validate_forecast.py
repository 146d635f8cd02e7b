#!/usr/bin/env python3
"""Accuracy of the online load calibration (core/calibration.py) and the energy forecast
(core/forecast.py, ``bev forecast``).

    PYTHONPATH=bev_energy_model python validate/validate_forecast.py \\
        [--part real|sim|oracle|design|hvac|charging|noise|prior|variants|persistence|all]
        [--data DIR]

(all = sim, real, oracle, design, hvac, charging: what ``make validate`` runs; the others are
slow or separate)

real:   every shared TUM trip of >= 5 km: at the 20/40/60 % checkpoints the calibrated forecast,
        open loop (``--no-calibration``) and history only (Wh/km so far x remaining km) against
        the measured energy from the checkpoint to the end (integral of V*I) and the BMS SoC at
        the last sample; the 90 % bounds (of the energy and of the end SOC); the end SOC as
        ``bev forecast`` gives it (started from the BMS's reported SoC at the checkpoint, core.
        forecast "SOC basis") and, beside it, started from the SOC EKF's estimate instead (and
        how far the EKF's SOC is from the BMS at the checkpoint).  FIT and HELD-OUT trips apart;
        the issue's targets on the held-out ones.
oracle: what the model could do at best: per trip and checkpoint the energy ahead with the
        logged HVAC ahead by open loop, by the calibration at the checkpoint and by an ORACLE -
        the calibration's state at the END of the drive (it saw the rest's measured power), its
        transients' clocks and height error taken at the checkpoint - and by the checkpoint's
        calibration with only the ORACLE's road-load factors, and by the constant corrections
        that explain the part before the checkpoint best (a batch fit in hindsight of it).
        Where the ORACLE misses, the model's structure (or the log) is the limit; where only the
        causal ones do, what the drive so far tells about the rest.
sim:    a truth vehicle that differs from the preset (c_rr x 1.3, C_d A x 0.85, +150 kg, +500 W
        aux, the aged pack of ``bev run`` with its sensor noise and 0.5 A current bias) on
        UDDS/HWFET/US06 x2 with hills, the grade seen through a noisy GPS elevation conditioned as
        core.tum does: convergence of the identifiable combinations, 3 sigma consistency, aux
        steps mid-drive (city and motorway), and a 30 m climb the GPS height does not show (what
        the calibration carries away from it).
design: the Kalman filter against recursive least squares with exponential forgetting, and the
        battery-side regressors against wheel-side ones, on the fit trips and in simulation.
hvac:   the fit of core.forecast.HvacBelief on the fit trips (prints the four constants).
noise:  maximum likelihood of the calibration's noise levels and transient shapes on the fit
        trips (slow: ~70 filter passes over the fit trips; prints the values in
        CalibrationConfig), and the bounds' HVAC and model errors.
prior:  empirical Bayes: the prior means and stds of the corrections (rolling, aero, mass, aux,
        the two start-up transients) by type-II maximum likelihood (the innovation likelihood)
        on the fit trips without A03 (its log lacks a ~50 m descent: its aux estimate is an
        artifact); slow (~300 filter passes over the fit trips).
variants: the second pass at the forecast (issue 13): the calibrated forecast with other
        configurations of the estimator (the empirical-Bayes prior of --part prior, its means
        only, no mass state, one road-load factor, no start-up transients) and the calibrated
        and open-loop forecasts blended by their variances, on the fit trips (where the choice
        is made) and then the held-out ones; slow (~10 min).
charging: a charging stop inside a log (the CAN bridge running through it): each trip with a
        10-minute 40 A charge (~15 kW) inserted at its last standstill between 5 and 58 % of
        the distance (core.trip_data.TripData.with_charging_stop: no trip here has one; two of
        the data set's others do).  The 60 % forecast, after the stop, against the same trip's
        without it (the road ahead is the same: they should agree), and with the charging rule
        off (CalibrationConfig.charging_power_w = 0: the charger taken for an unlogged draw);
        and the end SOC's shift against the charge the stop put in (~15 s).
persistence: does what the calibration learned by a checkpoint hold for the rest of the drive?
        Per trip and checkpoint the calibration's correction D = (calibrated - open loop) /
        measured and the correction the rest needed Y = (measured - open loop) / measured;
        the least-squares forecast weight w* (Y ~ w D through the origin; with an intercept: a
        systematic bias the calibration carries forward), its 5-95 % bootstrap over trips, and
        |error| median/mean/worst of open loop + w D for w = 0, 0.5, 1 (w = 1: the calibrated
        forecast).  FIT (with and without A03, whose log lacks a ~50 m descent) and HELD-OUT
        apart; a forecast weight w < 1 would be chosen on FIT only (~1 min).

Fit set (declared): the odd-numbered trips, A01 ... A15 and B03, B05, B11, B13, B21 (A13 is
excluded as in validate_tum.py: an unlogged HV heater).  Everything fitted for the forecast - the
calibration's noise levels and transient shapes, the HVAC belief, the bounds' error terms - was
fitted on those trips only.  The preset's own c_rr and motor loss map were fitted by
validate_tum.py on the odd A trips (so open loop is in-sample on the A part of the fit set).
Held-out: the even-numbered trips (A02 ... A16, B02, B06, B18, B30, B32).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
import math
from pathlib import Path
import sys
import time
from typing import Dict, List, Optional, Sequence

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'bev_energy_model'))

from bev_energy_model.core import load_cycle, load_vehicle, resample, simulate  # noqa: E402
from bev_energy_model.core.calibration import (  # noqa: E402
    CalibrationConfig,
    LoadCalibrator,
    run_calibration,
)
from bev_energy_model.core.forecast import (  # noqa: E402
    TUM_TEST_MASS_KG,
    ForecastConfig,
    TripData,
    ema,
    forecast_trip,
    history_forecast_wh,
    measured_energy_after_wh,
)
from bev_energy_model.core.pack import PackTruthParams, run_pack  # noqa: E402
from bev_energy_model.core.tum import condition_grade, list_tum_trips, load_tum_trip  # noqa: E402

CMD = 'PYTHONPATH=bev_energy_model python validate/validate_forecast.py --part {}'
DEFAULT_DATA = (REPO / '..' / 'shared' / 'data' / 'tum_i3').resolve()
EXCLUDED = {'TripA13': 'unlogged HV heater (validate_tum.py EXCLUDED)'}
FIT = tuple(
    [f'TripA{i:02d}' for i in range(1, 17, 2) if f'TripA{i:02d}' not in EXCLUDED]
    + ['TripB03', 'TripB05', 'TripB11', 'TripB13', 'TripB21']
)
MIN_KM = 5.0
FRACTIONS = (0.2, 0.4, 0.6)
TARGETS = {
    0.4: dict(
        energy_median_pct=3.0,
        energy_worst_pct=8.0,
        soc_median_pt=0.7,
        soc_worst_pt=2.0,
        coverage=0.8,
    ),
    0.2: dict(energy_median_pct=5.0),
}
# aged scenario of `bev run` (commands/run.py SCENARIOS['aged']['pack_sim'])
AGED = dict(capacity_scale=0.95, r0_scale=1.2, voltage_noise_std_v=0.5, current_bias_a=0.5)


def vehicle() -> object:
    """The forecast's default vehicle (``bev forecast`` without options)."""
    return replace(load_vehicle('tum_i3_battery_identified'), mass_kg=TUM_TEST_MASS_KG)


def load_trips(root: Path) -> Dict[str, TripData]:
    return {p.stem: TripData.from_tum(load_tum_trip(p)) for p in list_tum_trips(root)}


def model_trips(root: Path) -> Dict[str, TripData]:
    """The shared TUM trips as the model node takes them: samples its input rules reject (a
    glitch of the speed signal: TripB02's drops by 3-8 m/s within 0.1 s) left out, as the node
    leaves them (``TripData.model_accepted``; the streaming model would refuse them)."""
    out = {}
    for name, tr in load_trips(root).items():
        out[name], dropped = tr.model_accepted()
        if dropped:
            print(f'   {name}: {dropped} sample(s) the model rejects left out, as the node does')
    return out


def group(name: str) -> str:
    if name in EXCLUDED:
        return 'excl'
    return 'fit' if name in FIT else 'held'


# ------------------------------------------------------------------------------------------
# real trips
@dataclass
class Row:
    trip: str
    group: str
    km: float
    fraction: float
    meas_wh: float
    cal_wh: float
    lo_wh: float
    hi_wh: float
    ol_wh: float
    hist_wh: float
    soc_end_bms: float
    soc_end_pred: float
    soc_end_ekf: float  # the end SOC started from the EKF's SOC at the checkpoint
    soc_k_ekf: float
    soc_k_bms: float
    hvac_err_wh: float  # HVAC belief ahead minus the logged HVAC energy ahead
    values: Dict[str, float]
    soc_basis: str = 'ekf'  # what the end SOC started from (core.forecast, "SOC basis")
    soc_inside: bool = False  # the BMS SoC at the end inside the 90 % end-SOC bounds

    def err(self, which: str) -> float:
        return 100.0 * (getattr(self, which + '_wh') - self.meas_wh) / self.meas_wh

    @property
    def inside(self) -> bool:
        return self.lo_wh <= self.meas_wh <= self.hi_wh


def evaluate_real(
    trips: Dict[str, TripData],
    cfg: Optional[ForecastConfig] = None,
    fractions=FRACTIONS,
    names: Optional[Sequence[str]] = None,
) -> List[Row]:
    cfg = cfg or ForecastConfig()
    veh = vehicle()
    rows = []
    for name, tr in trips.items():
        if names is not None and name not in names:
            continue
        km = tr.distance_m[-1] / 1000.0
        if km < MIN_KM or name in EXCLUDED:
            continue
        cal = forecast_trip(veh, tr, fractions, calibrate=True, config=cfg)
        ol = forecast_trip(veh, tr, fractions, calibrate=False, config=cfg)
        valid = np.flatnonzero(np.isfinite(tr.bms_soc))
        bms_end = float(tr.bms_soc[valid[-1]])
        now = ema(tr.time_s, np.nan_to_num(tr.hvac_power_w), cfg.hvac.now_time_s)
        for c, o in zip(cal.checkpoints, ol.checkpoints):
            k = c.index
            s_ahead = tr.time_s[k:] - tr.time_s[k]
            amb = cfg.hvac.ambient_now(tr.time_s, tr.ambient_temperature_c, k)
            dh = cfg.hvac.ahead_w(now[k], amb, s_ahead) - np.nan_to_num(tr.hvac_power_w[k:])
            hv_err = float(np.sum(0.5 * (dh[1:] + dh[:-1]) * np.diff(s_ahead))) / 3600.0
            kb = valid[valid <= k]
            bms_k = float(tr.bms_soc[kb[-1]]) if kb.size else float('nan')
            drop = c.soc_at_checkpoint - c.predicted_end_soc
            soc_in = c.predicted_end_soc_lower <= bms_end <= c.predicted_end_soc_upper
            rows.append(
                Row(
                    name,
                    group(name),
                    km,
                    c.fraction,
                    measured_energy_after_wh(tr, k),
                    c.predicted_energy_wh,
                    c.predicted_energy_lower_wh,
                    c.predicted_energy_upper_wh,
                    o.predicted_energy_wh,
                    history_forecast_wh(tr, k),
                    bms_end,
                    c.predicted_end_soc,
                    c.ekf_soc_at_checkpoint - drop,
                    c.ekf_soc_at_checkpoint,
                    bms_k,
                    hv_err,
                    dict(c.calibration['values']),
                    c.soc_basis,
                    bool(soc_in),
                )
            )
    return rows


def _ms(x):
    a = np.abs(np.asarray(x, dtype=float))
    return (float(np.median(a)), float(np.max(a))) if a.size else (float('nan'),) * 2


def print_real(rows: List[Row]) -> Dict[str, Dict[float, Dict[str, float]]]:
    out = {}
    for f in sorted({r.fraction for r in rows}):
        rs = [r for r in rows if r.fraction == f]
        print(
            f'-- checkpoint {f:.0%} of the distance (energy from there to the end; end SOC at '
            'the last sample)'
        )
        hdr = (
            f'{"trip":<8} {"set":<4} {"km":>5} {"meas Wh":>7} {"calib %":>8} '
            f'{"90 % bounds Wh":>15} '
            f'{"in":>3} {"open %":>7} {"hist %":>7} {"SOC ekf-bms pt":>14} {"end SOC err pt":>14} '
            f'{"EKF-basis pt":>12}'
        )
        print(hdr)
        print('-' * len(hdr))
        for r in rs:
            flags = []
            if abs(r.err('cal')) >= abs(r.err('ol')):
                flags.append('>=open')
            if abs(r.err('cal')) >= abs(r.err('hist')):
                flags.append('>=hist')
            print(
                f'{r.trip:<8} {r.group:<4} {r.km:5.1f} {r.meas_wh:7.0f} {r.err("cal"):+8.1f} '
                f'[{r.lo_wh:6.0f},{r.hi_wh:6.0f}] {"y" if r.inside else "N":>3} '
                f'{r.err("ol"):+7.1f} {r.err("hist"):+7.1f} '
                f'{100 * (r.soc_k_ekf - r.soc_k_bms):+14.2f} '
                f'{100 * (r.soc_end_pred - r.soc_end_bms):+14.2f} '
                f'{100 * (r.soc_end_ekf - r.soc_end_bms):+12.2f}  {" ".join(flags)}'
            )
        out[f] = {}
        for g in ('fit', 'held'):
            gs = [r for r in rs if r.group == g]
            if not gs:
                continue
            st = dict(
                n=len(gs),
                cal=_ms([r.err('cal') for r in gs]),
                ol=_ms([r.err('ol') for r in gs]),
                hist=_ms([r.err('hist') for r in gs]),
                cover=float(np.mean([r.inside for r in gs])),
                soc=_ms([100 * (r.soc_end_pred - r.soc_end_bms) for r in gs]),
                soc_ekf=_ms([100 * (r.soc_end_ekf - r.soc_end_bms) for r in gs]),
                soc_cover=float(np.mean([r.soc_inside for r in gs])),
                bms_basis=sum(r.soc_basis == 'bms' for r in gs),
                soc_k=_ms([100 * (r.soc_k_ekf - r.soc_k_bms) for r in gs]),
                bias=float(np.median([r.err('cal') for r in gs])),
            )
            out[f][g] = st
            print(
                f'  {g:<4} n={st["n"]:2d}  |energy err| median/worst: calibrated '
                f'{st["cal"][0]:5.2f}/{st["cal"][1]:5.1f} %  open loop {st["ol"][0]:5.2f}/'
                f'{st["ol"][1]:5.1f} %  history {st["hist"][0]:5.2f}/{st["hist"][1]:5.1f} %  '
                f'(calibrated bias {st["bias"]:+.1f} %)'
            )
            print(
                f'       inside 90 % bounds {100 * st["cover"]:3.0f} %;  |end SOC err| '
                'median/worst '
                f'{st["soc"][0]:.2f}/{st["soc"][1]:.2f} pt (start: the BMS SoC on '
                f'{st["bms_basis"]} of {st["n"]} trips), BMS at the end inside the 90 % SOC '
                f'bounds {100 * st["soc_cover"]:.0f} %'
            )
            print(
                f'       started from the EKF SOC instead: |end SOC err| median/worst '
                f'{st["soc_ekf"][0]:.2f}/{st["soc_ekf"][1]:.2f} pt (the EKF SOC at the '
                f'checkpoint off the BMS by {st["soc_k"][0]:.2f}/{st["soc_k"][1]:.2f} pt)'
            )
        print()
    return out


def print_why(rows: List[Row], fraction: float = 0.4) -> None:
    """Where the calibrated forecast is not better than open loop: how much of its error is the
    HVAC belief ahead, and the corrections it carried forward (the rest: road load, unlogged
    loads and hills ahead that the drive so far did not show)."""
    rs = [r for r in rows if r.fraction == fraction and abs(r.err('cal')) >= abs(r.err('ol'))]
    if not rs:
        return
    print(
        f'-- {fraction:.0%}: trips where calibrated is not better than open loop, and why '
        '(% of the measured energy ahead)'
    )  # noqa
    print(
        f'{"trip":<8} {"set":<4} {"calib %":>8} {"open %":>7} {"HVAC belief %":>13} '
        f'{"rest %":>7}   corrections carried forward'
    )  # noqa
    for r in rs:
        hv = 100.0 * r.hvac_err_wh / r.meas_wh
        v = r.values
        print(
            f'{r.trip:<8} {r.group:<4} {r.err("cal"):+8.1f} {r.err("ol"):+7.1f} {hv:+13.1f} '
            f'{r.err("cal") - hv:+7.1f}   rolling {v.get("rolling", 1):.2f} aero '
            f'{v.get("aero", 1):.2f} mass {v.get("mass", 1):.2f} aux {v.get("aux_w", 0):+.0f} W '
            f'cold {v.get("rolling_cold", 0):.2f} height {v.get("height_m", 0):+.1f} m'
        )
    print()


def check_targets(st) -> None:
    print('targets (issue 13), held-out trips:')
    for f, tg in TARGETS.items():
        s = st.get(f, {}).get('held')
        if not s:
            continue
        items = [
            ('energy median', s['cal'][0], tg.get('energy_median_pct'), '%'),
            ('energy worst', s['cal'][1], tg.get('energy_worst_pct'), '%'),
            ('end SOC median', s['soc'][0], tg.get('soc_median_pt'), 'pt'),
            ('end SOC worst', s['soc'][1], tg.get('soc_worst_pt'), 'pt'),
        ]
        for what, val, lim, unit in items:
            if lim is None:
                continue
            print(
                f'  {f:.0%} {what:<15} {val:6.2f} {unit} (target <= {lim}) '
                f'{"met" if val <= lim else "NOT met"}'
            )
        if 'coverage' in tg:
            ok = s['cover'] >= tg['coverage']
            print(
                f'  {f:.0%} inside bounds    {100 * s["cover"]:6.0f} %  (target >= '
                f'{100 * tg["coverage"]:.0f} %) {"met" if ok else "NOT met"}'
            )
        for b in ('ol', 'hist'):
            ok = s['cal'][0] < s[b][0] and s['cal'][1] < s[b][1]
            print(
                f'  {f:.0%} calibrated beats {"open loop" if b == "ol" else "history"} in '
                f'median and worst: {"yes" if ok else "NO"}'
            )


def bms_vs_coulomb_pt(tr: TripData, capacity_ah: float) -> float:
    """Largest |BMS SoC - coulomb count of the measured current from the BMS's first reading|
    over the drive [points]: how well the BMS's SoC is the basis core.forecast carries by a
    coulomb count (its bms_soc_std)."""
    s = np.asarray(tr.bms_soc, dtype=float)
    ok = np.flatnonzero(np.isfinite(s))
    if ok.size < 2:
        return float('nan')
    i = np.nan_to_num(np.asarray(tr.pack_current_a, dtype=float))
    t = np.asarray(tr.time_s, dtype=float)
    q = np.concatenate([[0.0], np.cumsum(0.5 * (i[1:] + i[:-1]) * np.diff(t))])
    j = ok[0]
    cc = s[j] - (q[ok] - q[j]) / (3600.0 * capacity_ah)
    return float(100.0 * np.max(np.abs(s[ok] - cc)))


def print_bms_basis(trips: Dict[str, TripData]) -> None:
    """The BMS SoC against a coulomb count from its first reading, per group (module doc)."""
    cap = vehicle().capacity_ah
    for g in ('fit', 'held'):
        d = [
            bms_vs_coulomb_pt(tr, cap)
            for n, tr in trips.items()
            if group(n) == g and tr.distance_m[-1] / 1000.0 >= MIN_KM
        ]
        d = [x for x in d if math.isfinite(x)]
        if d:
            print(
                f'  {g:<4} BMS SoC vs a coulomb count of the measured current from its first '
                f'reading ({cap:.1f} Ah): largest |difference| over a drive median '
                f'{np.median(d):.2f} / worst {np.max(d):.2f} pt ({len(d)} trips)'
            )
    print()


def part_real(data: Path) -> Dict:
    print(f'== energy forecast on the TUM trips (>= {MIN_KM} km)   [{CMD.format("real")}]')
    print(
        f'   FIT: {", ".join(FIT)}; every other shared trip is HELD-OUT '
        f'({", ".join(f"{k}: {v}" for k, v in EXCLUDED.items())})'
    )
    t0 = time.perf_counter()
    trips = load_trips(data)
    rows = evaluate_real(trips)
    st = print_real(rows)
    print_bms_basis(trips)
    print_why(rows, 0.4)
    check_targets(st)
    print(f'  ({time.perf_counter() - t0:.1f} s)')
    print()
    return st


# ------------------------------------------------------------------------------------------
# what the model could do at best: the calibration of the whole drive as an ORACLE
def _energy_ahead_wh(veh, cfg, tr, k, hvac_ahead_w, soc0, tb_c, cal, calibrated=True) -> float:
    from bev_energy_model.core.forecast import predict_energy

    return predict_energy(
        veh,
        cal,
        tr.time_s[k:],
        tr.speed_mps[k:],
        tr.grade_rad[k:],
        hvac_ahead_w,
        soc0,
        0.0,
        tb_c,
        cfg,
        calibrated,
    ).energy_wh


class _WindowLog(LoadCalibrator):
    """LoadCalibrator that keeps each window's sums (measured - model energy, the rolling, aero,
    aux and mass regressors, its time and sum P_model^2 dt) for the batch fit of oracle_rows."""

    def reset(self) -> None:
        super().reset()
        self.log: List[tuple] = []

    def _update(self) -> None:
        self.log.append((self.aY, self.aR, self.aA, self.aX, self.aM, self.aT, self.aE2))
        super()._update()


def _past_batch_j(log: np.ndarray, ends: np.ndarray, k: int, c: CalibrationConfig, scale: float):
    """The best constant (rolling, aero, aux, mass) corrections for the windows up to sample
    ``k`` in hindsight of them (weighted least squares with the estimator's window variance
    x ``scale`` and its priors as a ridge) and the energy they add to the windows after ``k``
    [J]: the part before's best explanation carried forward (no start-up transients or height
    states, unlike the filter)."""
    Y, H = log[:, 0], log[:, [1, 2, 3, 4]]
    R = (c.power_noise_w2s * log[:, 5] + c.power_rel_w2s * log[:, 6]) * scale
    past = ends <= k
    sd = np.array([c.rolling_prior_std, c.aero_prior_std, c.aux_prior_std_w, c.mass_prior_std])
    w = 1.0 / R[past]
    A = H[past].T @ (H[past] * w[:, None]) + np.diag(1.0 / sd**2)
    th = np.linalg.solve(A, H[past].T @ (Y[past] * w))
    return float(H[~past].sum(axis=0) @ th)


def oracle_rows(trips: Dict[str, TripData], cfg: Optional[ForecastConfig] = None):
    """Per trip and checkpoint: the energy ahead predicted with the logged HVAC ahead (known, so
    only the road load, drivetrain and unlogged loads are left) by open loop, by the calibration
    at the checkpoint (causal, as ``bev forecast``) and by an ORACLE - the calibration's state at
    the END of the drive (it has seen the measured power of the whole rest), its transients'
    clocks and its GPS height error taken at the checkpoint and at the end: what the same model
    with the best corrections the estimator can find for this drive predicts; the causal
    state with only the ORACLE's road-load factors (rolling, aero, mass); and open loop plus the
    constant corrections that explain the part before the checkpoint best, in hindsight of it
    (:func:`_past_batch_j`).  Returns rows
    ``(trip, group, fraction, measured_wh, open_wh, causal_wh, oracle_wh, oracle_road_wh,
    past_batch_wh)``."""
    from bev_energy_model.core.forecast import (
        _ekf_start_soc,
        _ffill,
        _prior_calibration,
        checkpoint_indices,
    )

    cfg = cfg or ForecastConfig()
    veh = vehicle()
    out = []
    for name, tr in trips.items():
        if tr.distance_m[-1] / 1000.0 < MIN_KM or name in EXCLUDED:
            continue
        tr, _ = tr.model_accepted()
        ks = checkpoint_indices(tr.distance_m, FRACTIONS)
        n = tr.time_s.size
        tb = _ffill(tr.battery_temperature_c, 25.0)
        soc0 = _ekf_start_soc(veh, cfg, tr)
        ref = simulate(
            veh,
            tr.time_s,
            tr.speed_mps,
            grade_rad=tr.grade_rad,
            aux_power_w=tr.aux_power_w,
            soc0=soc0,
            battery_temperature_c=tb,
        )
        wl = _WindowLog(veh, cfg.calibration)
        run = run_calibration(
            veh,
            ref,
            tr.battery_power_w,
            cfg.calibration,
            list(ks) + [n - 1],
            calibrator=lambda v, c, w=wl: w,
        )
        log = np.asarray(wl.log, dtype=float)
        end = run.snapshots[n - 1]
        for f, k in zip(FRACTIONS, ks):
            now = run.snapshots[k]
            vals = dict(end.values)
            if 'height_m' in vals:  # the height error's change from here to the end
                vals['height_m'] = now.values['height_m'] - end.values['height_m']
            oracle = replace(
                end,
                values=vals,
                distance_since_start_m=now.distance_since_start_m,
                time_since_start_s=now.time_since_start_s,
            )
            hv = np.nan_to_num(tr.hvac_power_w[k:])
            args = (veh, cfg, tr, k, hv, soc0, float(tb[k]))
            prior = _prior_calibration(veh, cfg, ref, k)
            road = dict(now.values)  # the causal state with the ORACLE's road-load factors
            for n_ in ('rolling', 'aero', 'mass'):
                if n_ in road:
                    road[n_] = end.values[n_]
            open_wh = _energy_ahead_wh(*args, prior, calibrated=False)
            batch_j = _past_batch_j(
                log, run.window_end_index, k, cfg.calibration, run.final.noise_scale
            )
            out.append(
                (
                    name,
                    group(name),
                    float(f),
                    measured_energy_after_wh(tr, k),
                    open_wh,
                    _energy_ahead_wh(*args, now),
                    _energy_ahead_wh(*args, oracle),
                    _energy_ahead_wh(*args, replace(now, values=road)),
                    open_wh + batch_j / 3600.0,
                )
            )
    return out


def part_oracle(data: Path) -> Dict:
    """How close the model can come at all: the ORACLE calibration (see oracle_rows) against the
    causal one and open loop, all three with the logged HVAC ahead.  If the oracle misses a
    target, no causal estimator of these corrections can meet it on these trips."""
    print(f'== what the model could do at best (ORACLE calibration)   [{CMD.format("oracle")}]')
    print(
        '   energy ahead, logged HVAC ahead for all three (so the HVAC belief is out); ORACLE = '
        'the calibration at the END of the drive (it saw the measured power of the rest); '
        '"only its road load": the calibration at the checkpoint with the ORACLE\'s rolling, '
        'aero and mass factors; "best constant corrections of the part before": open loop plus '
        'the (rolling, aero, aux, mass) corrections fitted in hindsight on the windows before '
        'the checkpoint (weighted least squares, the priors as a ridge; no start-up transients '
        'or height states): the corrections that explain the part before best, carried forward'
    )
    t0 = time.perf_counter()
    rows = oracle_rows(load_trips(data))
    res = {}
    for g in ('fit', 'held'):
        for f in FRACTIONS:
            rs = [r for r in rows if r[1] == g and r[2] == f]
            e = {
                lab: [100.0 * (r[i] - r[3]) / r[3] for r in rs]
                for lab, i in (('open', 4), ('causal', 5), ('oracle', 6), ('road', 7), ('past', 8))
            }
            res[(g, f)] = {lab: _ms(x) for lab, x in e.items()}
            print(
                f'  {g:<4} n={len(rs):2d} {f:.0%}: |energy err| median/worst  open loop '
                f'{res[(g, f)]["open"][0]:5.2f}/{res[(g, f)]["open"][1]:5.1f} %  calibrated '
                f'{res[(g, f)]["causal"][0]:5.2f}/{res[(g, f)]["causal"][1]:5.1f} %  ORACLE '
                f'{res[(g, f)]["oracle"][0]:5.2f}/{res[(g, f)]["oracle"][1]:5.1f} %  only its '
                f'road load {res[(g, f)]["road"][0]:5.2f}/{res[(g, f)]["road"][1]:5.1f} %  best '
                f'constant corrections of the part before {res[(g, f)]["past"][0]:5.2f}/'
                f'{res[(g, f)]["past"][1]:5.1f} %;  bias '
                f'calibrated {float(np.mean(e["causal"])):+.1f} %, ORACLE '
                f'{float(np.mean(e["oracle"])):+.1f} %'
            )
    worst = sorted((r for r in rows if r[2] == 0.4), key=lambda r: -abs(r[6] - r[3]) / r[3])[:5]
    print(
        '  40 %, largest ORACLE errors: '
        + ', '.join(f'{r[0]} ({r[1]}) {100.0 * (r[6] - r[3]) / r[3]:+.1f} %' for r in worst)
    )
    print(f'  ({time.perf_counter() - t0:.1f} s)')
    print()
    return res


# ------------------------------------------------------------------------------------------
# simulation
#: truth vs preset: the identifiable combinations
SIM_DM_KG = 150.0
SIM_CRR = 1.3
SIM_CDA = 0.85
SIM_AUX_W = 500.0


@dataclass
class SimDrive:
    time_s: np.ndarray
    speed_mps: np.ndarray
    grade_true: np.ndarray
    grade_gps: np.ndarray
    aux_true_w: np.ndarray
    aux_in_w: np.ndarray
    measured_power_w: np.ndarray
    distance_m: np.ndarray
    truth: Dict[str, np.ndarray]


def _gps_error(d: np.ndarray, sigma_m: float, length_m: float, seed: int) -> np.ndarray:
    """A critically damped 2nd-order Gauss-Markov height error along the distance (the model
    the calibration assumes), on a 10 m grid."""
    rng = np.random.default_rng(seed)
    if sigma_m <= 0:
        return np.zeros(d.shape)
    step = 10.0
    grid = np.arange(0.0, d[-1] + step, step)
    w = 1.0 / length_m
    e = np.exp(-w * step)
    phi = np.array([[e * (1 + w * step), e * step], [-e * w * w * step, e * (1 - w * step)]])
    pinf = np.diag([sigma_m**2, (sigma_m * w) ** 2])
    L = np.linalg.cholesky(pinf - phi @ pinf @ phi.T + 1e-18 * np.eye(2))
    x = np.linalg.cholesky(pinf) @ rng.standard_normal(2)
    h = np.empty(grid.size)
    for i in range(grid.size):
        h[i] = x[0]
        x = phi @ x + L @ rng.standard_normal(2)
    return np.interp(d, grid, h)


def sim_drive(
    base,
    aux_step=None,
    seed=0,
    names=('udds', 'hwfet', 'us06') * 2,
    gps_sigma_m=5.0,
    hidden_hill=None,
) -> SimDrive:
    """``hidden_hill=(d0_m, length_m, height_m)``: the road climbs ``height_m`` over
    ``length_m`` from ``d0_m`` on and the GPS height does not show it."""
    ts, vs, t0 = [], [], 0.0
    for nm in names:
        c = resample(load_cycle(nm), 10.0)
        ts.append(c.time_s - c.time_s[0] + t0)
        vs.append(c.speed_mps)
        t0 = ts[-1][-1] + 0.1
    t = np.concatenate(ts)
    v = np.concatenate(vs)
    d = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    # hills: +-2.5 % over 2.3 km and +-1.5 % over 0.9 km
    g_true = 0.025 * np.sin(2 * np.pi * d / 2300.0) + 0.015 * np.sin(2 * np.pi * d / 900.0 + 1)
    hill = np.zeros(d.size)
    if hidden_hill is not None:
        d0, length, height = hidden_hill
        hill = height * np.clip((d - d0) / length, 0.0, 1.0)
        g_true = g_true + np.where((d >= d0) & (d < d0 + length), math.atan(height / length), 0.0)
    h_true = np.concatenate([[0.0], np.cumsum(np.sin(g_true[1:]) * np.diff(d))])
    h_seen = h_true - hill  # what the GPS would show without its error
    h_gps = np.round(h_seen + _gps_error(d, gps_sigma_m, 700.0, seed))  # integer metres
    g_gps = condition_grade(t, v, h_gps)
    g_true = np.where(v < 0.3, 0.0, g_true)
    truth_v = replace(
        base,
        rolling_resistance=base.rolling_resistance * SIM_CRR,
        drag_coefficient=base.drag_coefficient * SIM_CDA,
        mass_kg=base.mass_kg + SIM_DM_KG,
    )
    aux_true = np.full(t.size, base.aux_power_w + SIM_AUX_W)
    if aux_step is not None:
        aux_true[t >= aux_step[0]] += aux_step[1]
    r = simulate(truth_v, t, v, grade_rad=g_true, aux_power_w=aux_true, soc0=0.9)
    pk = run_pack(base, PackTruthParams(soc0=0.9, seed=seed + 1, **AGED), t, r.battery_power_w)
    pm = pk['measured_voltage_v'] * pk['measured_current_a']
    v_mean = float(np.mean(pk['voltage_v']))
    truth = {
        'rolling': np.full(t.size, SIM_CRR * (base.mass_kg + SIM_DM_KG) / base.mass_kg),
        'aero': np.full(t.size, SIM_CDA),
        # the unlogged draw the battery sees: the extra aux plus the current-sensor bias x V
        'aux_w': aux_true - base.aux_power_w + AGED['current_bias_a'] * v_mean,
        'mass': np.full(t.size, (base.mass_kg + SIM_DM_KG) / base.mass_kg),
    }
    return SimDrive(t, v, g_true, g_gps, aux_true, np.full(t.size, base.aux_power_w), pm, d, truth)


def sim_run(base, dr: SimDrive, cfg: CalibrationConfig):
    """The calibration over a simulated drive; run_pack answers each model step with the pack
    over that step, so its samples are step means (CalibrationConfig.step_mean_measurement)."""
    ref = simulate(
        base, dr.time_s, dr.speed_mps, grade_rad=dr.grade_gps, aux_power_w=dr.aux_in_w, soc0=0.9
    )
    return run_calibration(
        base, ref, dr.measured_power_w, replace(cfg, step_mean_measurement=True)
    )


def sim_metrics(base, dr: SimDrive, run, tol=None, after_m=None) -> Dict[str, Dict[str, float]]:
    """Per identifiable combination: distance after which the estimate stays within the
    tolerance, and the share of windows after that (or after ``after_m``) with the truth inside
    3 sigma."""
    tol = tol or {'rolling': 0.1, 'aero': 0.1, 'aux_w': 100.0, 'mass': 0.05}
    k = run.window_end_index
    d = dr.distance_m[k]
    out = {}
    for j, n in enumerate(run.names):
        if n not in tol:
            continue
        tr = dr.truth[n][k]
        err = run.values[:, j] - tr
        lim = tol[n] * (abs(tr) if n != 'aux_w' else 1.0)
        bad = np.flatnonzero(np.abs(err) > lim)
        conv = (
            float(d[bad[-1] + 1])
            if bad.size and bad[-1] + 1 < d.size
            else (float('inf') if bad.size else 0.0)
        )
        start = conv if after_m is None else after_m
        m = d >= start
        cover = float(np.mean(np.abs(err[m]) <= 3 * run.std[m, j])) if m.any() else float('nan')
        out[n] = dict(
            converged_km=conv / 1000.0,
            cover3=cover,
            final=float(run.values[-1, j]),
            final_std=float(run.std[-1, j]),
            truth=float(tr[-1]),
        )
    return out


def _settle_km(d, d0, bad) -> float:
    if not bad.size:
        return 0.0
    if bad[-1] + 1 >= d.size:
        return float('inf')
    return float(d[bad[-1] + 1] - d0) / 1000.0


def step_follow_km(dr: SimDrive, run, t_step: float, step_w: float, base_run, frac=0.2):
    """(aux state, prediction) settling distances after an aux step [km]: until the aux estimate
    is within ``frac`` x step of the new truth and stays there; until the calibrated model's
    one-window-ahead power error caused by the step (the innovation minus that of the same drive
    without the step, averaged over 6 windows = 1 min) stays within ``frac`` x step - at a
    steady motorway speed a heater and a trailer draw the same power,
    so the prediction can follow before the aux state can."""
    k = run.window_end_index
    j = run.names.index('aux_w')
    d = dr.distance_m[k]
    after = dr.time_s[k] >= t_step
    d0 = dr.distance_m[np.searchsorted(dr.time_s, t_step)]
    err = np.abs(run.values[:, j] - dr.truth['aux_w'][k])
    km_state = _settle_km(d, d0, np.flatnonzero(after & (err > frac * abs(step_w))))
    dt = np.diff(dr.time_s[np.concatenate([[0], k])])
    if base_run.window_end_index.shape != k.shape or np.any(base_run.window_end_index != k):
        raise ValueError('step and base runs must close the same windows')
    nu = run.innovation_j - base_run.innovation_j
    p_err = np.convolve(nu, np.ones(6), 'same') / np.convolve(dt, np.ones(6), 'same')
    km_pred = _settle_km(d, d0, np.flatnonzero(after & (np.abs(p_err) > frac * abs(step_w))))
    return km_state, km_pred


def part_sim(cfg: Optional[CalibrationConfig] = None, quiet=False) -> Dict:
    cfg = cfg or CalibrationConfig()
    if not quiet:
        print(f'== load calibration, simulation   [{CMD.format("sim")}]')
    base = load_vehicle('bmw_i3_2014')
    res = {}
    dr = sim_drive(base)
    run = sim_run(base, dr, cfg)
    m = sim_metrics(base, dr, run)
    res['base'] = m
    if not quiet:
        print(
            f'  truth: c_rr x {SIM_CRR}, C_d A x {SIM_CDA}, +{SIM_DM_KG:.0f} kg, +{SIM_AUX_W:.0f}'
            ' W aux, aged pack (0.5 V noise, 0.5 A current bias), UDDS/HWFET/US06 x2 = '
            f'{dr.distance_m[-1] / 1000:.1f} km, hills +-4 %, GPS height error 5 m '
            '(integer metres), grade conditioned as core.tum does'
        )
        print(
            '  identifiable: rolling force (c_rr M) factor '
            f'{dr.truth["rolling"][0]:.3f}, C_d A factor {SIM_CDA}, unlogged draw '
            f'{dr.truth["aux_w"][0]:.0f} W (aux + current bias x V)'
        )
        for n, s in m.items():
            tol = {'rolling': '10 %', 'aero': '10 %', 'aux_w': '100 W', 'mass': '5 %'}[n]
            print(
                f'  {n:<8} converged (stays within {tol}) after '
                f'{s["converged_km"]:5.1f} km; truth inside 3 sigma after that '
                f'{100 * s["cover3"]:5.1f} % of the windows; end {s["final"]:.3f} +- '
                f'{s["final_std"]:.3f} (truth {s["truth"]:.3f})'
            )
    steps = {}
    for label, t_step, dw in (
        ('city (2nd UDDS)', 3400.0, 1500.0),
        ('city (2nd UDDS)', 3400.0, -500.0),
        ('motorway (2nd HWFET)', 4200.0, 1500.0),
    ):
        drs = sim_drive(base, aux_step=(t_step, dw))
        runs = sim_run(base, drs, cfg)
        km_s, km_p = step_follow_km(drs, runs, t_step, dw, run)
        steps[(label, dw)] = (km_s, km_p)
        if not quiet:
            print(
                f'  aux step {dw:+.0f} W at t = {t_step:.0f} s in the {label}: power prediction '
                f'within 20 % of the step after {km_p:.2f} km, aux state after {km_s:.2f} km; '
                f'changes detected {runs.final.changes}'
            )
    res['steps'] = steps
    res['hill'] = sim_hidden_hill(base, cfg, run, quiet)
    if not quiet:
        print()
    return res


SIM_HILL = (3000.0, 600.0, 30.0)  # from t [s], over [m], climb [m]: 5 % the GPS does not show


def sim_hidden_hill(base, cfg, base_run, quiet=False) -> Dict[str, float]:
    """A climb the GPS height does not show (30 m over 600 m in the 2nd UDDS): what the
    calibration carries away from it - the largest deviation of the road-load and aux states
    from the same drive without the hill over the 5 km after it, and the mean power the
    calibrated model mispredicts there because of it."""
    t0, length, height = SIM_HILL
    dr0 = sim_drive(base)
    d0 = float(dr0.distance_m[np.searchsorted(dr0.time_s, t0)])
    dr = sim_drive(base, hidden_hill=(d0, length, height))
    run = sim_run(base, dr, cfg)
    k = run.window_end_index
    d = dr.distance_m[k]
    m = (d >= d0 + length) & (d <= d0 + length + 5000.0)
    dev = {}
    for n in ('rolling', 'aero', 'aux_w', 'mass'):
        j = run.names.index(n)
        dev[n] = float(np.max(np.abs(run.values[m, j] - base_run.values[m, j])))
    dt = np.diff(dr.time_s[np.concatenate([[0], k])])
    dev['power_err_w'] = float(
        abs(np.sum((run.innovation_j - base_run.innovation_j)[m])) / max(float(np.sum(dt[m])), 1.0)
    )
    dev['changes'] = run.final.changes
    if not quiet:
        print(
            f'  hidden hill +{height:.0f} m over {length:.0f} m (2nd UDDS): over the 5 km after '
            f'it the states differ from the drive without it by rolling {dev["rolling"]:.3f}, '
            f'aero {dev["aero"]:.3f}, aux {dev["aux_w"]:.0f} W, mass {dev["mass"]:.3f}; mean '
            f'power error {dev["power_err_w"]:.0f} W; changes detected {dev["changes"]}'
        )
    return dev


# ------------------------------------------------------------------------------------------
# design comparisons
class RlsCalibrator(LoadCalibrator):
    """Recursive least squares with exponential forgetting on the same windows and battery-side
    regressors (rolling, aero, aux, mass; no transients, no height states): the alternative the
    issue names.  Forgetting factor per window ``exp(-T / forget_s)``; the weights are the
    filter's measurement variances, so ``P`` is comparable to the filter's covariance."""

    def __init__(self, vehicle, config, forget_s: float):
        super().__init__(
            vehicle, replace(config, cold_length_m=0.0, start_time_s=0.0, height_std_m=0.0)
        )
        self.forget_s = float(forget_s)

    def _update(self) -> None:
        c = self.cfg
        T = self.aT
        H = np.zeros(self.n)
        H[0], H[1], H[2] = self.aR, self.aA, T
        if self.iM >= 0:
            H[self.iM] = self.aM
        e = self.aY - H @ (self.x - self.ref)
        R = c.power_noise_w2s * T + c.power_rel_w2s * self.aE2
        PH = self.P @ H
        K = PH / (R + H @ PH)
        x = np.clip(self.x + K * e, self.lo, self.hi)
        P = (self.P - np.outer(K, PH)) / math.exp(-T / self.forget_s)
        self.x, self.P = x, 0.5 * (P + P.T)
        self.last_innovation_j, self.last_innovation_var_j2 = e, R + H @ PH
        self.updates += 1
        self.distance_m += self.aD
        self.time_s += T
        self._acc_reset()


def forecast_errors(trips, names, factory=None, fractions=FRACTIONS, cfg=None):
    """|error| [%] of the calibrated forecast per (trip, fraction) on ``names`` (>= 5 km)."""
    cfg = cfg or ForecastConfig()
    veh = vehicle()
    import bev_energy_model.core.forecast as fcmod

    orig = fcmod.run_calibration
    if factory is not None:  # validation only: core.forecast with another update rule
        fcmod.run_calibration = lambda *a, **k: orig(*a, calibrator=factory, **k)
    try:
        out = []
        for n in names:
            tr = trips[n]
            if tr.distance_m[-1] < MIN_KM * 1000 or n in EXCLUDED:
                continue
            fc = forecast_trip(veh, tr, fractions, config=cfg)
            for c in fc.checkpoints:
                m = measured_energy_after_wh(tr, c.index)
                out.append(100.0 * (c.predicted_energy_wh - m) / m)
        return np.asarray(out)
    finally:
        fcmod.run_calibration = orig


def regressor_forms(base, sim, p, window_s=10.0):
    """Window sums of the battery-side form (residual at the battery, regressors with the chain
    gain g) and the wheel-side form (residual divided by g, regressors at the wheel, aux
    regressor 1/g; only samples with g > 0 - at standstill and where the model clamps there
    is no wheel-side equation)."""
    from bev_energy_model.core.calibration import ChainGain

    g = ChainGain(base).v(
        sim.motor_speed_radps, sim.motor_torque_nm, sim.wheel_power_demand_w, sim.mode, sim.limits
    )
    dt = sim.dt_s
    vm = sim.wheel_speed_radps * base.wheel_radius_m
    pm = np.concatenate([[np.nan], 0.5 * (p[1:] + p[:-1])])
    ok = np.isfinite(pm) & (dt > 0)
    y = np.where(ok, (pm - sim.battery_power_w) * dt, 0.0)
    win = (np.cumsum(np.where(ok, dt, 0.0)) // window_s).astype(np.int64)
    nb = int(win.max()) + 1

    def sums(a):
        return np.bincount(win, weights=np.where(ok, a, 0.0), minlength=nb)

    bat = (
        sums(y),
        np.stack(
            [
                sums(g * sim.rolling_force_n * vm * dt),
                sums(g * sim.aero_force_n * vm * dt),
                sums(dt),
            ],
            1,
        ),
    )
    gw = g > 0.05
    ig = np.where(gw, 1.0 / np.where(gw, g, 1.0), 0.0)
    whl = (
        sums(y * ig),
        np.stack(
            [
                sums(gw * sim.rolling_force_n * vm * dt),
                sums(gw * sim.aero_force_n * vm * dt),
                sums(ig * dt),
            ],
            1,
        ),
    )
    return bat, whl


def _ridge(y, X, prior_sd):
    """Least squares of the (rolling - 1, aero - 1, aux) deviations with the prior as ridge,
    residuals weighted by their own robust scale (two passes)."""
    w = np.ones(y.size)
    for _ in range(2):
        A = np.vstack([X * w[:, None], np.diag(1.0 / prior_sd)])
        b = np.concatenate([y * w, np.zeros(3)])
        th = np.linalg.lstsq(A, b, rcond=None)[0]
        r = y - X @ th
        sc = 1.4826 * np.median(np.abs(r)) + 1e-9
        w = np.full(y.size, 1.0 / sc)
    return th, r


def part_design(data: Path) -> None:
    print(f'== design choices, measured   [{CMD.format("design")}]')
    trips = load_trips(data)
    fit = [n for n in FIT if n in trips]
    kf = forecast_errors(trips, fit)
    print('  1. estimator (fit trips, calibrated forecast |error| at 20/40/60 %, median / mean):')
    print(
        f'     Kalman filter (core)                  {np.median(np.abs(kf)):5.2f} / '
        f'{np.mean(np.abs(kf)):5.2f} %'
    )
    base = load_vehicle('bmw_i3_2014')
    dr = sim_drive(base)
    ref = simulate(
        base, dr.time_s, dr.speed_mps, grade_rad=dr.grade_gps, aux_power_w=dr.aux_in_w, soc0=0.9
    )
    rows = []
    for fs in (300.0, 1800.0, 7200.0):
        e = forecast_errors(trips, fit, lambda v, c, fs=fs: RlsCalibrator(v, c, fs))
        run = run_calibration(
            base, ref, dr.measured_power_w, calibrator=lambda v, c, fs=fs: RlsCalibrator(v, c, fs)
        )
        m = sim_metrics(base, dr, run)
        rows.append((fs, e, m))
        print(
            f'     RLS, forgetting {fs:6.0f} s              {np.median(np.abs(e)):5.2f} / '
            f'{np.mean(np.abs(e)):5.2f} %   sim: '
            + ', '.join(
                f'{n} {s["final"]:.3f}+-{s["final_std"]:.3f} (truth {s["truth"]:.3f}, 3 sigma '
                f'{100 * s["cover3"]:.0f} %)'
                for n, s in m.items()
                if n != 'mass'
            )
        )
    run = sim_run(base, dr, CalibrationConfig())
    m = sim_metrics(base, dr, run)
    print(
        '     Kalman filter, sim:                   '
        + ', '.join(
            f'{n} {s["final"]:.3f}+-{s["final_std"]:.3f} (3 sigma {100 * s["cover3"]:.0f} %)'
            for n, s in m.items()
            if n != 'mass'
        )
    )
    print(
        '     RLS forgets per window whether or not the window told anything about a parameter: '
        'its covariance winds up at standstill and constant speed (P/lambda in every '
        "direction) and its std is not the estimate's unless the forgetting matches the real "
        'drift; the filter keeps drift per km / per s on the state it belongs to, plus the '
        'height and transient states RLS has no place for.'
    )
    print(
        '  2. regressors at the battery (with the chain gain) vs at the wheel (residual / g), '
        'batch least squares per trip with the prior as ridge, 10 s windows:'
    )
    sd = np.array([0.2, 0.15, 500.0])
    for label, run_trips in (('fit trips', fit),):
        stab = {'battery': [], 'wheel': []}
        kurt = {'battery': [], 'wheel': []}
        for n in run_trips:
            tr = trips[n]
            sim = simulate(
                vehicle(),
                tr.time_s,
                tr.speed_mps,
                grade_rad=tr.grade_rad,
                aux_power_w=tr.aux_power_w,
                soc0=0.8,
            )
            for form, (y, X) in zip(
                ('battery', 'wheel'), regressor_forms(vehicle(), sim, tr.battery_power_w)
            ):
                h = y.size // 2
                a, _ = _ridge(y[:h], X[:h], sd)
                b, _ = _ridge(y[h:], X[h:], sd)
                _, r = _ridge(y, X, sd)
                stab[form].append(np.abs(a - b) / sd)
                z = r / (1.4826 * np.median(np.abs(r)) + 1e-9)
                kurt[form].append(float(np.mean(z**4)))
        for form in ('battery', 'wheel'):
            st = np.median(np.array(stab[form]), 0)
            print(
                f'     {label}, {form:<7}: first vs second half of each trip, |difference| / '
                f'prior std median: rolling {st[0]:.2f}, aero {st[1]:.2f}, aux {st[2]:.2f}; '
                f'residual 4th moment (normal = 3) median {np.median(kurt[form]):.0f}'
            )
    for form, (y, X) in zip(('battery', 'wheel'), regressor_forms(base, ref, dr.measured_power_w)):
        th, _ = _ridge(y, X, sd)
        print(
            f'     sim, {form:<7}: rolling {1 + th[0]:.3f} aero {1 + th[1]:.3f} aux {th[2]:.0f} W '
            f'(truth without the mass term {dr.truth["rolling"][0]:.3f} {SIM_CDA} '
            f'{dr.truth["aux_w"][0]:.0f})'
        )
    print()


# ------------------------------------------------------------------------------------------
# fits of the forecast's own constants (fit trips only)
def part_hvac(data: Path) -> None:
    from scipy.optimize import least_squares

    from bev_energy_model.core.forecast import HvacBelief, checkpoint_indices, ema

    print(f'== HVAC belief ahead, fitted on the fit trips   [{CMD.format("hvac")}]')
    trips = load_trips(data)
    cases = []
    for n in FIT:
        tr = trips.get(n)
        if tr is None or tr.distance_m[-1] < MIN_KM * 1000:
            continue
        now = ema(tr.time_s, np.nan_to_num(tr.hvac_power_w), HvacBelief().now_time_s)
        for k in checkpoint_indices(tr.distance_m, FRACTIONS):
            s = tr.time_s[k:] - tr.time_s[k]
            h = np.nan_to_num(tr.hvac_power_w[k:])
            meas = float(np.sum(0.5 * (h[1:] + h[:-1]) * np.diff(s)))
            amb = HvacBelief().ambient_now(tr.time_s, tr.ambient_temperature_c, k)
            cases.append((now[k], amb, s, meas, measured_energy_after_wh(tr, k) * 3600.0))

    def pred(p, c):
        hb = HvacBelief(heat_w_per_k=p[0], cool_w_per_k=p[1], relax_time_s=p[2], setpoint_c=p[3])
        a = hb.ahead_w(c[0], c[1], c[2])
        return float(np.sum(0.5 * (a[1:] + a[:-1]) * np.diff(c[2])))

    def res(p):
        return np.array([(pred(p, c) - c[3]) / c[4] for c in cases])

    fit = least_squares(
        res, [70.0, 30.0, 300.0, 20.0], bounds=([0, 0, 30, 15], [300, 300, 3000, 25])
    )
    p = fit.x
    const = np.array([(c[0] * c[2][-1] - c[3]) / c[4] for c in cases])
    print(
        f'  {len(cases)} checkpoints: heat_w_per_k {p[0]:.1f}, cool_w_per_k {p[1]:.1f}, '
        f'relax_time_s {p[2]:.0f}, setpoint_c {p[3]:.1f}'
    )
    print(
        f'  error of the HVAC energy ahead / battery energy ahead: relaxing belief median '
        f'{100 * np.median(np.abs(res(p))):.2f} %, worst {100 * np.max(np.abs(res(p))):.1f} %; '
        f'the HVAC power now held constant: median {100 * np.median(np.abs(const)):.2f} %, '
        f'worst {100 * np.max(np.abs(const)):.1f} %'
    )
    hb = ForecastConfig().hvac
    mean_err = [
        (pred([hb.heat_w_per_k, hb.cool_w_per_k, hb.relax_time_s, hb.setpoint_c], c) - c[3])
        / c[2][-1]
        for c in cases
    ]
    print(
        f'  1 sigma of the mean HVAC power error ahead (ForecastConfig.hvac_std_w): '
        f'{np.sqrt(np.mean(np.square(mean_err))):.0f} W'
    )
    print()


def part_noise(data: Path, maxfev: int = 70) -> None:
    from scipy.optimize import minimize

    print(f'== calibration noise levels by likelihood on the fit trips   [{CMD.format("noise")}]')
    trips = load_trips(data)
    veh = vehicle()
    refs = []
    for n in FIT:
        tr = trips.get(n)
        if tr is None:
            continue
        refs.append(
            (
                simulate(
                    veh,
                    tr.time_s,
                    tr.speed_mps,
                    grade_rad=tr.grade_rad,
                    aux_power_w=tr.aux_power_w,
                    soc0=0.8,
                ),
                tr.battery_power_w,
            )
        )
    names = [
        'height_std_m',
        'height_corr_length_m',
        'aux_q_w2_per_s',
        'cold_length_m',
        'power_rel_w2s',
        'start_time_s',
        'road_q_per_km',
        'mass_prior_std',
    ]
    base = CalibrationConfig()

    def nll(cfg):
        tot, m = 0.0, 0
        for ref, p in refs:
            r = run_calibration(veh, ref, p, cfg)
            tot += float(
                np.sum(np.log(r.innovation_var_j2) + r.innovation_j**2 / r.innovation_var_j2)
            )
            m += r.innovation_j.size
        return tot / m

    x0 = np.log([getattr(base, n) for n in names])
    best = [nll(base), dict((n, getattr(base, n)) for n in names)]
    print(f'  defaults: mean negative log-likelihood per window {best[0]:.4f}')

    def f(lx):
        kw = dict(zip(names, map(float, np.exp(lx))))
        v = nll(replace(base, **kw))
        if v < best[0]:
            best[:] = [v, kw]
        return v

    minimize(f, x0, method='Nelder-Mead', options=dict(maxfev=maxfev, xatol=0.03, fatol=2e-4))
    print(f'  best {best[0]:.4f}: ' + ', '.join(f'{k} {v:.4g}' for k, v in best[1].items()))
    # bounds: the model's residual error that makes the fit trips' normalised errors unit-rms
    rows = evaluate_real(trips, names=FIT)
    e = np.array([(r.cal_wh - r.meas_wh) for r in rows])
    sd = np.array([(r.hi_wh - r.lo_wh) / (2 * 1.6449) for r in rows])
    E = np.array([r.cal_wh for r in rows])
    mr = ForecastConfig().model_rel_std
    other = np.maximum(sd**2 - (mr * E) ** 2, 0.0)
    from scipy.optimize import brentq

    def gap(s):
        return float(np.median(e**2 / (other + (s * E) ** 2))) - 0.455  # median of chi2(1)

    s = brentq(gap, 1e-4, 1.0) if gap(1e-4) > 0 > gap(1.0) else float('nan')
    print(
        f'  model residual error for the bounds (median normalised error^2 = chi2(1) median on '
        f'the fit trips): model_rel_std {s:.3f} (ForecastConfig: {mr})'
    )
    print()


# ------------------------------------------------------------------------------------------
# the second pass at the forecast: empirical Bayes and the other variants (fit trips decide)
#: type-II maximum likelihood of the prior on the fit trips without A03 (--part prior, 300
#: Nelder-Mead evaluations from the defaults: mean NLL per window 20.160 -> 20.023)
EB_PRIOR = dict(
    rolling_prior_mean=1.008,
    aero_prior_mean=0.774,
    mass_prior_mean=1.119,
    aux_prior_mean_w=0.0,
    rolling_prior_std=0.352,
    aero_prior_std=0.0678,
    mass_prior_std=0.018,
    aux_prior_std_w=1.06,
    cold_prior_mean=0.808,
    cold_prior_std=0.758,
    start_prior_mean_w=178.0,
    start_prior_std_w=17.8,
)
VARIANTS = {
    'defaults (the estimator as it is)': {},
    'empirical-Bayes prior (type-II ML)': EB_PRIOR,
    'empirical-Bayes prior means, default stds': {
        k: EB_PRIOR[k]
        for k in ('aero_prior_mean', 'mass_prior_mean', 'cold_prior_mean', 'start_prior_mean_w')
    },
    'no mass state': dict(estimate_mass=False),
    'one road-load factor (C_d A; rolling pinned), no mass': dict(
        rolling_prior_std=0.01, estimate_mass=False
    ),
    'no start-up transients': dict(cold_length_m=0.0, start_time_s=0.0),
}


def part_prior(data: Path, maxfev: int = 300) -> None:
    from scipy.optimize import minimize

    print(f'== empirical-Bayes prior by type-II maximum likelihood   [{CMD.format("prior")}]')
    trips = load_trips(data)
    veh = vehicle()
    refs = []
    for n in FIT:
        tr = trips.get(n)
        if tr is None or n == 'TripA03':  # a descent missing from its log (see the module doc)
            continue
        ref = simulate(veh, tr.time_s, tr.speed_mps, tr.grade_rad, tr.aux_power_w, soc0=0.8)
        refs.append((ref, tr.battery_power_w))

    def nll(cfg):
        tot, m = 0.0, 0
        for ref, p in refs:
            r = run_calibration(veh, ref, p, cfg)
            tot += float(
                np.sum(np.log(r.innovation_var_j2) + r.innovation_j**2 / r.innovation_var_j2)
            )
            m += r.innovation_j.size
        return tot / m

    base = CalibrationConfig()
    means = ('rolling_prior_mean', 'aero_prior_mean', 'mass_prior_mean', 'cold_prior_mean')
    scaled = ('aux_prior_mean_w', 'start_prior_mean_w')  # in 100 W
    logs = (
        'rolling_prior_std',
        'aero_prior_std',
        'mass_prior_std',
        'aux_prior_std_w',
        'cold_prior_std',
        'start_prior_std_w',
    )

    def unpack(z):
        kw = {k: float(v) for k, v in zip(means, z[:4])}
        kw['cold_prior_mean'] = max(kw['cold_prior_mean'], 0.0)
        kw.update({k: 100.0 * float(v) for k, v in zip(scaled, z[4:6])})
        kw.update({k: float(np.exp(v)) for k, v in zip(logs, z[6:])})
        return kw

    z0 = np.array(
        [getattr(base, k) for k in means]
        + [getattr(base, k) / 100.0 for k in scaled]
        + [math.log(getattr(base, k)) for k in logs]
    )
    best = [nll(base), unpack(z0)]
    print(f'  defaults: mean negative log-likelihood per window {best[0]:.4f}')

    def f(z):
        try:
            v = nll(replace(base, **unpack(z)))
        except ValueError:
            return 1e9
        if v < best[0]:
            best[:] = [v, unpack(z)]
        return v

    minimize(f, z0, method='Nelder-Mead', options=dict(maxfev=maxfev, xatol=0.01, fatol=1e-4))
    print(f'  best {best[0]:.4f}: ' + ', '.join(f'{k} {v:.4g}' for k, v in best[1].items()))
    print(f'  (validate_forecast.EB_PRIOR holds the values of this run: {EB_PRIOR})')
    print()


def _variant_stats(rows, fraction):
    rs = [r for r in rows if r.fraction == fraction]
    e = np.array([r.err('cal') for r in rs])
    # the calibrated and open-loop forecasts blended by their variances: the calibrated one's
    # from its bounds, the open loop's its rms error on the OTHER trips of the group (leave one
    # out)
    eo = np.array([r.err('ol') for r in rs]) / 100.0
    bl = []
    for i, r in enumerate(rs):
        so = math.sqrt(float(np.mean(np.delete(eo, i) ** 2)))
        vc = ((r.hi_wh - r.lo_wh) / (2.0 * 1.6449)) ** 2
        vo = (so * r.ol_wh) ** 2
        est = (r.cal_wh / vc + r.ol_wh / vo) / (1.0 / vc + 1.0 / vo)
        bl.append(100.0 * (est - r.meas_wh) / r.meas_wh)
    return e, np.array(bl), float(np.mean([r.inside for r in rs]))


def part_variants(data: Path) -> None:
    print(f'== the forecast, second pass: variants   [{CMD.format("variants")}]')
    print(
        '   |energy error| median / mean / worst [%] from each checkpoint to the end; the choice '
        'is made on FIT, HELD-OUT is reported after it'
    )
    trips = load_trips(data)
    for g in ('fit', 'held'):
        names = [n for n in trips if group(n) == g]
        print(f'  {g.upper()} trips')
        blend_done = False
        for label, kw in VARIANTS.items():
            rows = evaluate_real(
                trips, ForecastConfig(calibration=CalibrationConfig(**kw)), names=names
            )
            cells, bcells = [], []
            for f in FRACTIONS:
                e, bl, cov = _variant_stats(rows, f)
                a = np.abs(e)
                cells.append(f'{np.median(a):5.2f}/{np.mean(a):5.2f}/{np.max(a):5.1f} ({cov:.0%})')
                b = np.abs(bl)
                bcells.append(f'{np.median(b):5.2f}/{np.mean(b):5.2f}/{np.max(b):5.1f}       ')
            print(f'    {label:<55} ' + ' | '.join(cells))
            if not blend_done:
                print(
                    f'    {"  ... blended with open loop by their variances":<55} '
                    + ' | '.join(bcells)
                )
                blend_done = True
    print('    (20 % | 40 % | 60 %; in brackets: the measured energy inside the 90 % bounds)')
    print()


def _persistence_stats(rows: List[Row], label: str, seed: int = 1) -> None:
    """Forecast weight of the calibration's correction (see the module doc, persistence)."""
    if not rows:
        return
    d = np.array([(r.cal_wh - r.ol_wh) / r.meas_wh for r in rows])
    y = np.array([(r.meas_wh - r.ol_wh) / r.meas_wh for r in rows])
    w = float(d @ y / (d @ d))
    a_i, w_i = np.linalg.lstsq(np.c_[np.ones_like(d), d], y, rcond=None)[0]
    trips = sorted({r.trip for r in rows})
    rng = np.random.default_rng(seed)
    idx = {t: [i for i, r in enumerate(rows) if r.trip == t] for t in trips}
    boot = []
    for _ in range(2000):
        sel = np.concatenate([idx[t] for t in rng.choice(trips, len(trips))])
        dd = d[sel] @ d[sel]
        if dd > 0:
            boot.append(float(d[sel] @ y[sel] / dd))
    lo, hi = np.percentile(boot, [5, 95])
    print(
        f'  {label:<22} n={len(trips):2d} trips  w* = {w:.2f} (5-95 % over trips {lo:.2f}..'
        f'{hi:.2f}; corr {np.corrcoef(d, y)[0, 1]:.2f});  with intercept: bias '
        f'{100 * a_i:+.1f} %, w {w_i:.2f}'
    )
    for f in sorted({r.fraction for r in rows}):
        sel = np.array([r.fraction == f for r in rows])
        cells = []
        for wt in (0.0, 0.5, 1.0):
            e = 100.0 * np.abs(y[sel] - wt * d[sel])
            cells.append(f'w={wt:.1f} {np.median(e):5.2f}/{np.mean(e):5.2f}/{np.max(e):5.1f}')
        print(f'    {f:.0%}: ' + '  '.join(cells))


def part_persistence(data: Path) -> None:
    print(
        '== does the calibration persist over the rest of the drive?   '
        f'[{CMD.format("persistence")}]'
    )
    print(
        '   Y = (measured - open loop) / measured, D = (calibrated - open loop) / measured; '
        '|error| median/mean/worst [%] of open loop + w D (w = 1: calibrated, 0: open loop)'
    )
    t0 = time.perf_counter()
    rows = evaluate_real(load_trips(data))
    fit = [r for r in rows if r.group == 'fit']
    _persistence_stats(fit, 'FIT')
    _persistence_stats([r for r in fit if r.trip != 'TripA03'], 'FIT without TripA03')
    _persistence_stats([r for r in rows if r.group == 'held'], 'HELD-OUT (reported)')
    print(f'  ({time.perf_counter() - t0:.1f} s)')
    print()


CHARGING_STOP = (600.0, 40.0)  # duration [s], current into the pack [A] (~15 kW, ~11 points)


def part_charging(data: Path) -> Dict[str, float]:
    """See the module doc (charging)."""
    print(f'== a charging stop inside the log   [{CMD.format("charging")}]')
    dur, amps = CHARGING_STOP
    print(
        f'   {dur / 60:.0f} min at {amps:.0f} A inserted at the last standstill between 5 and '
        '58 % of the distance; 60 % checkpoint (after the stop): with the stop / without it, '
        'and with the charging rule off'
    )
    t0 = time.perf_counter()
    veh = vehicle()
    cfg = ForecastConfig()
    off = replace(cfg, calibration=replace(cfg.calibration, charging_power_w=0.0))
    print(
        f'{"trip":<8} {"km":>5} {"Wh without":>10} {"with %":>7} {"rule off %":>10} '
        f'{"aux W":>6} {"aux off W":>9} {"SOC shift pt":>12} {"charge pt":>9}'
    )
    dev, dev_off = [], []
    for name, tr in model_trips(data).items():
        d = tr.distance_m
        if d[-1] / 1000.0 < MIN_KM or name in EXCLUDED:
            continue
        stops = np.flatnonzero((d >= 0.05 * d[-1]) & (d <= 0.58 * d[-1]) & (tr.speed_mps == 0.0))
        if not stops.size:
            print(f'{name:<8} {d[-1] / 1000:5.1f}  no standstill between 5 and 58 %')
            continue
        k = int(stops[-1])
        ch = tr.with_charging_stop(k, dur, amps, veh.capacity_ah)
        a = forecast_trip(veh, tr, [0.6], config=cfg).checkpoints[0]
        b = forecast_trip(veh, ch, [0.6], config=cfg).checkpoints[0]
        c = forecast_trip(veh, ch, [0.6], config=off).checkpoints[0]
        e_b = 100.0 * (b.predicted_energy_wh / a.predicted_energy_wh - 1.0)
        e_c = 100.0 * (c.predicted_energy_wh / a.predicted_energy_wh - 1.0)
        dev.append(abs(e_b))
        dev_off.append(abs(e_c))
        charge = 100.0 * amps * dur / 3600.0 / veh.capacity_ah
        print(
            f'{name:<8} {d[-1] / 1000:5.1f} {a.predicted_energy_wh:10.0f} {e_b:+7.2f} '
            f'{e_c:+10.1f} {b.calibration["values"]["aux_w"]:6.0f} '
            f'{c.calibration["values"]["aux_w"]:9.0f} '
            f'{100.0 * (b.predicted_end_soc - a.predicted_end_soc):12.2f} {charge:9.2f}'
        )
    res = {}
    if dev:
        res = dict(
            n=len(dev),
            median_pct=float(np.median(dev)),
            worst_pct=float(np.max(dev)),
            off_median_pct=float(np.median(dev_off)),
            off_worst_pct=float(np.max(dev_off)),
        )
        print(
            f'  n={res["n"]}: |with - without| median/worst {res["median_pct"]:.2f}/'
            f'{res["worst_pct"]:.2f} % of the energy ahead; rule off {res["off_median_pct"]:.1f}/'
            f'{res["off_worst_pct"]:.1f} %'
        )
    print(f'  ({time.perf_counter() - t0:.1f} s)')
    print()
    return res


# ------------------------------------------------------------------------------------------
def main(argv=None) -> int:
    # every part but sim reads the TUM data
    parts_of = {
        'real': part_real,
        'sim': lambda data: part_sim(),
        'design': part_design,
        'hvac': part_hvac,
        'noise': part_noise,
        'prior': part_prior,
        'variants': part_variants,
        'persistence': part_persistence,
        'oracle': part_oracle,
        'charging': part_charging,
    }
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--part', default='all', choices=tuple(parts_of) + ('all',))
    ap.add_argument('--data', type=Path, default=DEFAULT_DATA)
    args = ap.parse_args(argv)
    parts = (
        ('sim', 'real', 'oracle', 'design', 'hvac', 'charging')
        if args.part == 'all'
        else (args.part,)
    )
    if any(p != 'sim' for p in parts) and not (args.data / 'Overview.csv').is_file():
        print(f'validate_forecast: TUM data not found at {args.data}', file=sys.stderr)
        return 2
    for p in parts:
        parts_of[p](args.data)
    return 0


if __name__ == '__main__':
    sys.exit(main())
