#!/usr/bin/env python3
"""The online calibration as the nodes run it (core.calibration.OnlineCalibration: model_node ->
model_calibration -> ekf_node's range) on the real BMW i3 trips.

    PYTHONPATH=bev_energy_model python validate/validate_online.py [--part range|start|current|all]

range:   the range estimator's consumption at 20/40/60 % of each trip against what the pack
         really did over the rest of the trip (measured integral of V*I from the checkpoint to
         the end / remaining distance).  The trips end long before the battery is empty, so the
         range itself has no truth here; with the same remaining energy the range is inversely
         proportional to the consumption, so the range error the estimate implies is
         ``c_rest / c_estimate - 1`` (+ = the range was too short... see the sign below: we print
         range error = estimate / truth - 1 = c_rest / c_est - 1).  Side by side: the estimator
         of main before this step (history ramped against the preset's UDDS consumption over
         15 km, RangeConfig.blend='distance'), inverse variance with the preset's reference, and
         inverse variance with the calibrated model's (the nodes' default), and its two sides
         alone (history, calibrated model).  Also the fit trips' spread of c_rest / c_model - 1,
         which is RangeConfig.model_rel_std (the model side's error as a forecast of the road
         ahead).
start:   the range in the first 300 s of each trip, before and while the first calibration
         takes over: the preset's reference consumption with the preset's aux power, or with the
         drive's measured mean aux power (RangeConfig.measured_aux, what the EKF node does with
         DriveSample.aux_power_w), against the rest of the trip; and the largest step of the
         range between two updates.
reference: which reference the calibrated model should predict for the range: the consumption of
         the rest of each trip (as for range, at 5/10/20/40/60 % of it) against the calibrated
         model on UDDS with the aux draw of late (EMA 300 s) at the cycle's pace, at this drive's
         own pace (its time per km so far), at the drive's pace with the cycle's counted as
         L0 km of driving (1 ... 50 km; 10 km: OnlineCalibration.pace_prior_m, what the nodes
         use), and on the drive so far itself (grade removed; all of it, or forgotten over
         5 / 15 km; aux as logged or of late).
current: the model's current and SOC drop over each trip against the measured current and the
         BMS SoC drop: open loop, the calibrated chain (StreamingModel.set_vehicle with each
         applied estimate, what model_node publishes with calibration apply) and the calibrated
         power from the estimator's linearisation turned into a current at the open loop's
         terminal voltage (the alternative the first step named).

Trips: every shared TUM trip of >= 5 km (A13 excluded as in validate_tum.py); FIT and HELD-OUT as
validate_forecast.py declares them.  Vehicle, EKF settings and start SOC as bev forecast.
"""

from __future__ import annotations

import argparse
import inspect
import math
from pathlib import Path
import sys
import time

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'bev_energy_model'))
sys.path.insert(0, str(REPO / 'validate'))

import validate_forecast as vf  # noqa: E402

from bev_energy_model.core import StreamingModel  # noqa: E402
from bev_energy_model.core.calibration import ChainGain, OnlineCalibration  # noqa: E402
from bev_energy_model.core.calibration.chain import BATTERY_LIMIT_BITS  # noqa: E402
from bev_energy_model.core.ekf import run_ekf  # noqa: E402
from bev_energy_model.core.forecast import (  # noqa: E402
    ForecastConfig,
    _ekf_start_soc,
    _ffill,
    checkpoint_indices,
)
from bev_energy_model.core.range_estimator import RangeConfig, RangeEstimator  # noqa: E402

CMD = 'PYTHONPATH=bev_energy_model python validate/validate_online.py --part {}'
FRACTIONS = (0.2, 0.4, 0.6)
REF_FRACTIONS = (0.05, 0.1, 0.2, 0.4, 0.6)  # part reference: the start of a drive too
PACE_PRIOR_KM = inspect.signature(OnlineCalibration).parameters['pace_prior_m'].default / 1000.0
DELAY_S = 20.0  # calibration_delay_s of the nodes
RANGE_EVERY = 10  # range_every_n of ekf_node


def run_trip(veh, tr, cfg=None):
    """The nodes' online chain over one trip: per sample the open loop row, the calibrated chain's
    row, the estimator's linearised power; the windows; the EKF."""
    cfg = cfg or ForecastConfig()
    soc0 = _ekf_start_soc(veh, cfg, tr)
    tb = _ffill(tr.battery_temperature_c, 25.0)
    ekf = run_ekf(
        veh,
        cfg.ekf,
        tr.time_s,
        np.nan_to_num(tr.pack_current_a),
        tr.pack_voltage_v,
        soc0,
        current_measured=np.isfinite(tr.pack_current_a),
        temperature_c=tb,
    )
    m = StreamingModel(veh, soc0=soc0)
    oc = OnlineCalibration(veh, delay_s=DELAY_S, soc0=soc0)
    p = tr.battery_power_w
    n = len(tr)
    ol_i = np.empty(n)
    ol_p = np.empty(n)
    cal_i = np.empty(n)
    lin_i = np.empty(n)
    sums = np.zeros((n, 9))  # per sample: what the drive-so-far references sum (see _drive_ref)
    gain = ChainGain(veh)
    wins = []
    for k in range(n):
        t = float(tr.time_s[k])
        r = m.step(t, tr.speed_mps[k], tr.grade_rad[k], tr.aux_power_w[k])
        wins += oc.add_row(t, r)
        wins += oc.add_measurement(t, p[k])
        rc = oc.calibrated_step(
            t, tr.speed_mps[k], tr.grade_rad[k], tr.aux_power_w[k], r.distance_m
        )
        ol_i[k], ol_p[k], cal_i[k] = r.battery_current_a, r.battery_power_w, rc.battery_current_a
        pl = oc.estimator.calibrated_power_w(r)
        v = r.battery_voltage_v
        lin_i[k] = r.battery_current_a + ((pl - r.battery_power_w) / v if v > 1.0 else 0.0)
        g = gain(r.motor_speed_radps, r.motor_torque_nm, r.wheel_power_demand_w, r.mode, r.limits)
        ds = r.wheel_speed_radps * veh.wheel_radius_m * r.dt_s
        gvd = g * ds
        free = 0.0 if r.limits & BATTERY_LIMIT_BITS else r.dt_s
        sums[k] = (
            r.battery_power_w * r.dt_s,
            r.aux_power_w * r.dt_s,
            gvd * r.rolling_force_n,
            gvd * r.aero_force_n,
            gvd * r.inertia_force_n,
            gvd * r.grade_force_n,
            free,
            ds,
            r.dt_s,
        )
    return dict(
        ekf=ekf, wins=wins, ol_i=ol_i, cal_i=cal_i, lin_i=lin_i, soc0=soc0, sums=sums, oc=oc
    )


def _drive_ref(sums, k, x, aux_w, forget_m=None):
    """The calibrated model's Wh/km on the drive up to sample k itself (grade removed; the
    transients and the height error left out), aux ``aux_w`` [W] (None: as logged)."""
    a = sums[: k + 1]
    if forget_m is not None:
        d = np.cumsum(a[:, 7])
        a = a * np.exp(-(d[-1] - d) / forget_m)[:, None]
    eb, eaux, jr, ja, ji, jg, tf, dist, tt = a.sum(0)
    e = eb - eaux - jg + jr * (x['rolling'] - 1) + ja * (x['aero'] - 1) + ji * (x['mass'] - 1)
    e += tf * ((eaux / tt if aux_w is None else aux_w) + x['aux_w'])
    return e / 3600.0 / (dist / 1000.0)


def _model_at(wins, t):
    """The consumption of the latest window ended at or before t - DELAY_S (ekf_node's rule)."""
    ends = np.array([w.time_s for w in wins])
    j = np.searchsorted(ends, t - DELAY_S, side='right') - 1
    if j < 0:
        return None
    w = wins[j]
    return (w.consumption_wh_per_km, w.consumption_std_wh_per_km, w.reference_cycle)


def _measured_energy_wh(tr):
    """Cumulative measured battery energy [Wh] (trapezoids of V*I) at each sample of a trip."""
    p = tr.battery_power_w
    seg = np.nan_to_num(0.5 * (p[1:] + p[:-1])) * np.diff(tr.time_s) / 3600.0
    return np.concatenate([[0.0], np.cumsum(seg)])


def range_rows(veh, tr, run):
    """Consumption estimates at the checkpoints for each estimator variant."""
    t, d = tr.time_s, tr.distance_m
    e = _measured_energy_wh(tr)
    ekf = run['ekf']
    ends = np.array([w.time_s for w in run['wins']])
    variants = {
        'main (distance, preset)': (RangeConfig(blend='distance'), False),
        'inv. var., preset': (RangeConfig(), False),
        'inv. var., calibrated': (RangeConfig(), True),
    }
    est = {k: RangeEstimator(veh, c) for k, (c, _) in variants.items()}
    ks = checkpoint_indices(d, FRACTIONS)
    out = {f: {} for f in FRACTIONS}
    want = dict(zip(ks, FRACTIONS))
    last = {}
    for k in range(0, len(tr)):
        if k % RANGE_EVERY and k not in want:
            continue
        j = np.searchsorted(ends, t[k] - DELAY_S, side='right') - 1
        w = run['wins'][j] if j >= 0 else None
        model = (
            (w.consumption_wh_per_km, w.consumption_std_wh_per_km, w.reference_cycle)
            if w
            else None
        )
        for name, (_cfg, cal) in variants.items():
            last[name] = est[name].update(
                float(t[k]),
                float(d[k]),
                float(e[k]),
                float(ekf['soc'][k]),
                float(ekf['soc_variance'][k]),
                model=model if cal else None,
            )
        if k in want:
            f = want[k]
            rest = (e[-1] - e[k]) / ((d[-1] - d[k]) / 1000.0)
            row = {name: o.consumption_wh_per_km for name, o in last.items()}
            o = last['inv. var., calibrated']
            row['history alone'] = o.history_consumption_wh_per_km
            row['calibrated model alone'] = o.model_consumption_wh_per_km
            row['weight of the history'] = o.window_weight
            row['history m'] = o.history_distance_m
            row['rest'] = rest
            out[f] = row
    return out


COLS = (
    'main (distance, preset)',
    'inv. var., preset',
    'inv. var., calibrated',
    'history alone',
    'calibrated model alone',
)


def part_range(data: Path) -> None:
    print(
        '== range on the real trips: consumption at the checkpoints vs the rest   '
        f'[{CMD.format("range")}]'
    )
    print(
        '   range error implied = estimate / truth - 1 = c_rest / c_estimate - 1 (same remaining '
        'energy; + = range too long)'
    )
    t0 = time.perf_counter()
    veh = vf.vehicle()
    trips = vf.model_trips(data)
    res = []
    for name, tr in trips.items():
        if tr.distance_m[-1] < vf.MIN_KM * 1000 or name in vf.EXCLUDED:
            continue
        run = run_trip(veh, tr)
        res.append((name, vf.group(name), tr.distance_m[-1] / 1000.0, range_rows(veh, tr, run)))
    short = ('main', 'ivar pre', 'ivar cal', 'hist', 'model')
    for f in FRACTIONS:
        print(f'-- {f:.0%}: range error [%] by estimator (rest Wh/km measured)')
        print(
            f'{"trip":<8} {"set":<4} {"km":>5} {"rest":>6} '
            + ' '.join(f'{s:>9}' for s in short)
            + '  w_hist'
        )
        errs = {g: {c: [] for c in COLS} for g in ('fit', 'held')}
        for name, g, km, rows in res:
            r = rows[f]
            e = {c: 100.0 * (r['rest'] / r[c] - 1.0) for c in COLS}
            for c in COLS:
                errs[g][c].append(e[c])
            print(
                f'{name:<8} {g:<4} {km:5.1f} {r["rest"]:6.1f} '
                + ' '.join(f'{e[c]:+9.1f}' for c in COLS)
                + f'  {r["weight of the history"]:.2f}'
            )
        for g in ('fit', 'held'):
            print(
                f'  {g:<4} |range error| median / worst: '
                + ';  '.join(
                    f'{s} {np.median(np.abs(errs[g][c])):.1f}/{np.max(np.abs(errs[g][c])):.0f} %'
                    for s, c in zip(short, COLS)
                )
            )
    # the two sides' errors as forecasts of the road ahead, FIT trips only (RangeConfig)
    fit = [rows[f] for _, g, _, rows in res if g == 'fit' for f in FRACTIONS]
    rel = np.array([r['calibrated model alone'] / r['rest'] - 1.0 for r in fit])
    rc = RangeConfig()
    print(
        '  the calibrated model alone as a forecast of the rest, FIT trips (20/40/60 %): '
        f'rms {100 * math.sqrt(np.mean(rel**2)):.1f} %, mean {100 * np.mean(rel):+.1f} % '
        f'(RangeConfig.model_rel_std = {rc.model_rel_std})'
    )
    L = rc.history_length_m
    eh = np.array([r['history alone'] / r['rest'] - 1.0 for r in fit])
    hd = np.array([r['history m'] for r in fit])
    s_h = math.sqrt(np.mean(eh**2 * (L + hd) / L))
    print(
        f'  the history alone: rms {100 * math.sqrt(np.mean(eh**2)):.1f} %, mean '
        f'{100 * np.mean(eh):+.1f} % over {np.median(hd) / 1000:.1f} km (median) of history; '
        f'as sigma_h^2 L / (L + history), L = {L / 1000:.0f} km: sigma_h {100 * s_h:.1f} % '
        f'(RangeConfig.history_rel_std = {rc.history_rel_std})'
    )
    print(f'  ({time.perf_counter() - t0:.1f} s)')
    print()


START_S = (10.0, 30.0, 60.0, 120.0, 300.0)  # part start: the checkpoints [s from the start]


def start_rows(veh, tr, run):
    """The range's consumption at START_S after the start of a trip, with the preset's aux power
    or the drive's measured mean aux power (RangeConfig.measured_aux) before the first
    calibration, against the rest of the trip; and the largest step between two range updates
    in the first 300 s (where the first calibration takes over)."""
    t, d = tr.time_s, tr.distance_m
    e = _measured_energy_wh(tr)
    aux = np.nan_to_num(tr.aux_power_w)
    aux_j = np.concatenate([[0.0], np.cumsum(0.5 * (aux[1:] + aux[:-1]) * np.diff(t))])
    ekf = run['ekf']
    variants = {'preset aux': False, 'measured aux': True}
    est = {k: RangeEstimator(veh, RangeConfig(measured_aux=m)) for k, m in variants.items()}
    want = {int(np.searchsorted(t, t[0] + s_)): s_ for s_ in START_S}
    out = {s_: {} for s_ in START_S}
    prev = {}
    step = dict.fromkeys(variants, 0.0)
    for k in range(len(tr)):
        if t[k] - t[0] > START_S[-1] + 1.0:
            break
        if k % RANGE_EVERY and k not in want:
            continue
        model = _model_at(run['wins'], t[k])
        dt = t[k] - t[0]
        mean_aux = float(aux_j[k] / dt) if dt > 0 else float(aux[0])
        for name in variants:
            o = est[name].update(
                float(t[k]),
                float(d[k]),
                float(e[k]),
                float(ekf['soc'][k]),
                float(ekf['soc_variance'][k]),
                model=model,
                aux_power_w=mean_aux,
            )
            c = o.consumption_wh_per_km
            if name in prev and prev[name] > 0:
                step[name] = max(step[name], abs(c / prev[name] - 1.0))
            prev[name] = c
            if k in want:
                rest = (e[-1] - e[k]) / ((d[-1] - d[k]) / 1000.0)
                out[want[k]][name] = 100.0 * (rest / c - 1.0)
    return out, step


def part_start(data: Path) -> None:
    print(
        "== range at the start of the real trips: before the first calibration, the preset's "
        "reference with the preset's or the drive's measured aux power   "
        f'[{CMD.format("start")}]'
    )
    print(
        '   range error implied = c_rest / c_estimate - 1 [%] at 10/30/60/120/300 s; step = the '
        'largest change of the range between two updates in the first 300 s [%]'
    )
    t0 = time.perf_counter()
    veh = vf.vehicle()
    trips = vf.model_trips(data)
    names = ('preset aux', 'measured aux')
    errs = {g: {n: {s_: [] for s_ in START_S} for n in names} for g in ('fit', 'held')}
    steps = {g: {n: [] for n in names} for g in ('fit', 'held')}
    print(
        f'{"trip":<8} {"set":<4} {"aux W":>6}  '
        + '  '.join(f'{int(s_):>4}s pre/meas' for s_ in START_S)
        + '  step pre/meas'
    )
    for name, tr in trips.items():
        if tr.distance_m[-1] < vf.MIN_KM * 1000 or name in vf.EXCLUDED:
            continue
        g = vf.group(name)
        rows, step = start_rows(veh, tr, run_trip(veh, tr))
        for n in names:
            steps[g][n].append(100.0 * step[n])
            for s_ in START_S:
                errs[g][n][s_].append(rows[s_][n])
        i5 = int(np.searchsorted(tr.time_s, tr.time_s[0] + 300.0))
        aux5 = float(np.mean(np.nan_to_num(tr.aux_power_w[:i5])))
        print(
            f'{name:<8} {g:<4} {aux5:6.0f}  '
            + '  '.join(
                f'{rows[s_]["preset aux"]:+6.0f}/{rows[s_]["measured aux"]:+5.0f}'
                for s_ in START_S
            )
            + f'  {100 * step["preset aux"]:5.0f}/{100 * step["measured aux"]:4.0f}'
        )
    for g in ('fit', 'held'):
        print(
            f'  {g:<4} |range error| median (worst) preset -> measured aux: '
            + ';  '.join(
                f'{int(s_)} s {np.median(np.abs(errs[g]["preset aux"][s_])):.0f}'
                f' ({np.max(np.abs(errs[g]["preset aux"][s_])):.0f})'
                f' -> {np.median(np.abs(errs[g]["measured aux"][s_])):.0f}'
                f' ({np.max(np.abs(errs[g]["measured aux"][s_])):.0f}) %'
                for s_ in START_S
            )
        )
        print(
            f'  {g:<4} largest step in the first 300 s, median (worst) preset -> measured aux: '
            f'{np.median(steps[g]["preset aux"]):.0f} ({np.max(steps[g]["preset aux"]):.0f}) -> '
            f'{np.median(steps[g]["measured aux"]):.0f} ({np.max(steps[g]["measured aux"]):.0f}) %'
        )
    print(f'  ({time.perf_counter() - t0:.1f} s)')
    print()


def part_reference(data: Path) -> None:
    print(f"== which reference for the range's model side   [{CMD.format('reference')}]")
    veh = vf.vehicle()
    trips = vf.model_trips(data)
    res = []
    for name, tr in trips.items():
        if tr.distance_m[-1] < vf.MIN_KM * 1000 or name in vf.EXCLUDED:
            continue
        run = run_trip(veh, tr)
        wins, sums, rc = run['wins'], run['sums'], run['oc'].reference
        ends = np.array([w.time_s for w in wins])
        p = tr.battery_power_w
        e = np.concatenate(
            [[0.0], np.cumsum(np.nan_to_num(0.5 * (p[1:] + p[:-1])) * np.diff(tr.time_s))]
        )
        aux_now = vf.ema(tr.time_s, tr.aux_power_w, 300.0)
        out = {}
        for f, k in zip(REF_FRACTIONS, checkpoint_indices(tr.distance_m, REF_FRACTIONS)):
            w = wins[np.searchsorted(ends, tr.time_s[k] - DELAY_S, side='right') - 1]
            x = w.calibration.values
            rest = (e[-1] - e[k]) / 3600.0 / ((tr.distance_m[-1] - tr.distance_m[k]) / 1000.0)
            t_s, d_km = sums[: k + 1, 8].sum(), sums[: k + 1, 7].sum() / 1000.0
            v = {
                "UDDS, aux of late, the cycle's pace": rc(w.calibration, aux_now[k])[0],
                "  ... the drive's own pace": rc(w.calibration, aux_now[k], t_s / d_km)[0],
            }
            for L0 in (1.0, 3.0, 10.0, 20.0, 50.0):
                pace = (t_s + rc.s_per_km * L0) / (d_km + L0)
                lab = f'  ... prior of {L0:g} km' + (' (nodes)' if L0 == PACE_PRIOR_KM else '')
                v[lab] = rc(w.calibration, aux_now[k], pace)[0]
            for lab, fm in (('all', None), ('5 km', 5000.0), ('15 km', 15000.0)):
                v[f'drive so far ({lab}), aux logged'] = _drive_ref(sums, k, x, None, fm)
                v[f'drive so far ({lab}), aux of late'] = _drive_ref(sums, k, x, aux_now[k], fm)
            out[f] = (rest, v)
        res.append((vf.group(name), out))
    for g in ('fit', 'held'):
        print(
            f'  {g.upper()} trips: the rest of the trip Wh/km vs the prediction, |error| median / '
            'mean error / rms [%] at '
            + ' / '.join(f'{f:.0%}' for f in REF_FRACTIONS)
            + '; rms over all'
        )
        for key in res[0][1][0.4][1]:
            cells = []
            errs = []
            for f in REF_FRACTIONS:
                err = np.array([100 * (o[f][1][key] / o[f][0] - 1) for gg, o in res if gg == g])
                med, mean, rms = np.median(np.abs(err)), np.mean(err), np.sqrt(np.mean(err**2))
                cells.append(f'{med:4.1f} {mean:+5.1f} {rms:5.1f}')
                errs.append(err)
            rms_all = float(np.sqrt(np.mean(np.concatenate(errs) ** 2)))
            print(f'    {key:<34} ' + ' | '.join(cells) + f' | {rms_all:5.1f}')
    print()


def part_current(data: Path) -> None:
    print(f'== the calibrated chain: current and SOC drop vs measured   [{CMD.format("current")}]')
    veh = vf.vehicle()
    trips = vf.model_trips(data)
    print(
        f'{"trip":<8} {"set":<4} {"km":>5}   {"mean current error A":^26}   {"rms error A":^26}'
        f'   {"SOC drop error pt (BMS)":^26}'
    )
    print(f'{"":<20}' + '   '.join(f'{"open":>8}{"chain":>9}{"linear":>9}' for _ in range(3)))
    acc = {g: [] for g in ('fit', 'held')}
    cap = 3600.0 * veh.capacity_ah
    for name, tr in trips.items():
        if tr.distance_m[-1] < vf.MIN_KM * 1000 or name in vf.EXCLUDED:
            continue
        run = run_trip(veh, tr)
        i_meas = tr.pack_current_a
        ok = np.isfinite(i_meas)
        valid = np.flatnonzero(np.isfinite(tr.bms_soc))
        drop_bms = float(tr.bms_soc[valid[0]] - tr.bms_soc[valid[-1]])
        dt = np.concatenate([[0.0], np.diff(tr.time_s)])
        sl = slice(valid[0], valid[-1] + 1)
        row = []
        for key in ('ol_i', 'cal_i', 'lin_i'):
            i = run[key]
            err = (i - i_meas)[ok]
            drop = float(np.sum((i * dt)[sl][1:])) / cap
            row.append(
                (float(np.mean(err)), float(np.sqrt(np.mean(err**2))), 100 * (drop - drop_bms))
            )
        acc[vf.group(name)].append(row)
        print(
            f'{name:<8} {vf.group(name):<4} {tr.distance_m[-1] / 1000:5.1f}   '
            + '   '.join(''.join(f'{row[j][m]:+9.2f}' for j in range(3)) for m in range(3))
        )
    for g, rows in acc.items():
        a = np.array(rows)  # trips x (ol, chain, lin) x (mean, rms, drop)
        mean_e = np.median(np.abs(a[:, :, 0]), 0).round(2)
        rms_e = np.median(a[:, :, 1], 0).round(1)
        drop_med = np.median(np.abs(a[:, :, 2]), 0).round(2)
        drop_max = np.max(np.abs(a[:, :, 2]), 0).round(2)
        print(
            f'  {g:<4} median |mean error| open/chain/linear {mean_e} A; median rms {rms_e} A; '
            f'median |SOC drop error| {drop_med} pt, worst {drop_max}'
        )
    print()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        '--part', default='all', choices=('range', 'start', 'reference', 'current', 'all')
    )
    ap.add_argument('--data', type=Path, default=vf.DEFAULT_DATA)
    args = ap.parse_args(argv)
    if not (args.data / 'Overview.csv').is_file():
        print(f'validate_online: TUM data not found at {args.data}', file=sys.stderr)
        return 2
    if args.part in ('range', 'all'):
        part_range(args.data)
    if args.part in ('start', 'all'):
        part_start(args.data)
    if args.part in ('reference', 'all'):
        part_reference(args.data)
    if args.part in ('current', 'all'):
        part_current(args.data)
    return 0


if __name__ == '__main__':
    sys.exit(main())
