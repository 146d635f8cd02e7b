#!/usr/bin/env python3
"""Accuracy figures of the SOC EKF (core/ekf) and the range estimator (core/range_estimator.py).

    PYTHONPATH=bev_energy_model python validate/validate_ekf.py \\
        [--part sim|range|real|chains|replay|identify|designs|all]

sim:      truth pack (core/pack.py) capacity -5 %, R0 +20 %, 0.5 V voltage noise, 0.5 A current
          bias, driven at 10 Hz with simulate()'s battery power of UDDS x2 / HWFET x3 / US06 x4;
          EKF (EkfConfig() = the simulated pack's calibration) 20 SOC points off.
range:    repeated UDDS from SOC 0.95 until the truth pack reaches min SOC 0.05, and UDDS x6
          then US06 until empty (mixed); EKF with the capacity state, 20 points off.
real:     TUM i3 trips, cold start (no SOC given: the filter reads the first voltage as a BMS
          does at wake-up), preset tum_i3_battery_identified with its calibration
          (core/ekf/battery_calibration.py), measured V, I and battery temperature, against the BMS
          ``SoC [%]``.  Per trip: RMSE, max |error| after 120 s, time the BMS is inside the
          published 3 sigma band after 120 s, the band's median half width (3 sigma), the
          smoothness (largest change of estimate - coulomb count of the measured current over
          any 10 s window, windows with a reported re-initialisation exempt), the first error.
chains:   the trips that continue one another (A01->A02, A03->A04->A05, A06->A07, A11->A12,
          A13->A14, A15->A16), each continued from the state FILE the previous one saved
          (core/ekf/state_file.py), rest = the next start (Overview.csv) - the previous start -
          its logged duration; plus an interrupted run (state saved and reloaded mid-trip)
          against the uninterrupted one.
replay:   the same through the commands a user runs, with their defaults: ``bev import-tum`` of
          every trip and ``bev replay BAG --out OUT`` (no parameter given: the imported bag's
          summary.json selects the preset, the EKF node takes its calibration), the estimates
          read back from the output bags; and the chains through ``bev replay A B --out DIR
          --state-file S`` (rests from the bags' absolute stamps).  Prints the per-trip figures
          beside those of ``real`` / ``chains`` and their largest difference (target: equal to
          rounding).  Needs the built workspace (``source env.sh``); ~10-20 min.
identify: the least-squares identification of the preset's tables and the calibration's
          battery-model numbers on FIT (prints what presets/tum_i3_battery_identified.yaml and
          BATTERY_CALIBRATIONS['tum_i3_battery_identified'] hold).
designs:  the filter designs compared on FIT (cold start): why the calibration is what it is.

FIT (declared; every identified number comes from these trips only): the odd A trips
TripA01, A03, ..., A15 (summer, 17-31 degC) and TripB05, B11 (mild winter, 10-16 degC), TripB18,
B32 (cold, 3-8 degC).  Every other trip is held out and reported apart; TripB02 is shown but not
counted (its logged current disagrees with the BMS SoC: 80 Ah per 100 %, as validate_tum.py).
Overview.csv rows of trips that are not here are metadata only (start times, start/end SoC).
"""

import argparse
from dataclasses import replace
import datetime as _dt
from functools import cache, lru_cache
from pathlib import Path
import sys
import tempfile
import time

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'bev_energy_model'))

from bev_energy_model.core import load_cycle, load_vehicle, repeat, resample, simulate  # noqa: E402
from bev_energy_model.core.ekf import (  # noqa: E402
    EVENT_NONE,
    EkfConfig,
    SocEkf,
    config_for_vehicle,
    load_state,
    run_ekf,
    save_state,
)
from bev_energy_model.core.pack import PackTruthParams, run_pack  # noqa: E402
from bev_energy_model.core.range_estimator import RangeConfig, RangeEstimator  # noqa: E402

CMD = 'PYTHONPATH=bev_energy_model python validate/validate_ekf.py --part {}'
DATA = REPO.parent / 'shared' / 'data' / 'tum_i3'
REAL_PRESET = 'tum_i3_battery_identified'
FIT = [f'TripA{i:02d}' for i in range(1, 17, 2)] + ['TripB05', 'TripB11', 'TripB18', 'TripB32']
#: the EKF settings of the real pack validated here (core.forecast uses the same; a test checks)
REAL_CFG = config_for_vehicle(REAL_PRESET)
SOC_EXCLUDED = {
    'TripB02': 'logged current inconsistent with BMS SoC (80 Ah/100 %), as validate_tum.py'
}
CHAINS = [
    ['TripA01', 'TripA02'],
    ['TripA03', 'TripA04', 'TripA05'],
    ['TripA06', 'TripA07'],
    ['TripA11', 'TripA12'],
    ['TripA13', 'TripA14'],
    ['TripA15', 'TripA16'],
]
Q_BMS_AH = 61.8  # coulomb count per 100 % BMS SoC (data README; preset capacity_ah)
# targets of issue 15 (cold start / consistency / smoothness / chains)
T_RMSE, T_RMSE_FRAC = 2.0, 0.85
T_MAX, T_MAX_FRAC = 4.0, 0.90
T_COV, T_COV_FRAC = 90.0, 0.80
T_SMOOTH = 1.0
T_CHAIN_MAX, T_CHAIN_MED = 1.5, 0.7


def truth(soc0, seed=1):
    return PackTruthParams(
        capacity_scale=0.95,
        r0_scale=1.2,
        voltage_noise_std_v=0.5,
        current_bias_a=0.5,
        soc0=soc0,
        seed=seed,
    )


def part_sim():
    print(f'== SOC EKF, simulation   [{CMD.format("sim")}]')
    veh = load_vehicle('bmw_i3_2014')
    ok_all = True
    for soc0, off in ((0.85, -0.20), (0.60, +0.20)):
        for cyc, n in (('udds', 2), ('hwfet', 3), ('us06', 4)):
            c = resample(repeat(load_cycle(cyc), n), 10.0)
            sim = simulate(veh, c.time_s, c.speed_mps, soc0=soc0)
            pk = run_pack(veh, truth(soc0), sim.time_s, sim.battery_power_w)
            r = run_ekf(
                veh,
                config_for_vehicle(veh),
                sim.time_s,
                pk['measured_current_a'],
                pk['measured_voltage_v'],
                soc0 + off,
            )
            t = sim.time_s - sim.time_s[0]
            e = r['soc'] - pk['soc']
            sd = np.sqrt(r['soc_variance'])
            bad = np.flatnonzero(np.abs(e) >= 0.02)
            tc = 0.0 if not bad.size else (t[bad[-1] + 1] if bad[-1] + 1 < len(t) else np.inf)
            m = t >= tc
            rmse = float(np.sqrt(np.mean(e[m] ** 2)))
            cons = float(np.mean(np.abs(e) <= 3 * sd))
            ok = rmse <= 0.01 and tc <= 120 and cons >= 0.95
            ok_all &= ok
            print(
                f'  {cyc}x{n} truth {soc0:.2f} ekf {soc0 + off:.2f}: '
                f'converged (<2 pt for good) at '
                f'{tc:6.1f} s; RMSE after {rmse * 100:.3f} pt; |err|<=3sigma {cons * 100:.1f} % '
                f'(after convergence {np.mean(np.abs(e[m]) <= 3 * sd[m]) * 100:.1f} %); '
                f'R0 scale {r["r0_scale"][-1]:.3f} (truth 1.2); gate-rejected '
                f'{r["rejected_count"][-1]}/{len(t)}; reinit {r["reinit_count"][-1]}  '
                f'{"OK" if ok else "MISSED"}'
            )
    # the same drives with a cold start (no SOC given): the first voltage is read at rest
    worst = 0.0
    for soc0 in (0.85, 0.60):
        c = resample(repeat(load_cycle('udds'), 2), 10.0)
        sim = simulate(veh, c.time_s, c.speed_mps, soc0=soc0)
        pk = run_pack(veh, truth(soc0), sim.time_s, sim.battery_power_w)
        r = run_ekf(
            veh, EkfConfig(), sim.time_s, pk['measured_current_a'], pk['measured_voltage_v'], None
        )
        worst = max(worst, float(np.sqrt(np.mean((r['soc'] - pk['soc']) ** 2))))
    print(f'  cold start (soc0=None), UDDS x2 from 0.85 / 0.60: RMSE <= {worst * 100:.3f} pt')
    # one configuration for both packs? the real pack's error model on the simulated pack
    from bev_energy_model.core.ekf import battery_calibration_of

    cal = battery_calibration_of(REAL_PRESET)
    keys = [k for k in cal if 'std' in k or k.endswith(('_time_s', '_tau_s', '_per_s'))]
    keys = [k for k in keys if not k.startswith(('rc2', 'q_', 'p0_', 'cold_start'))]
    err_cfg = EkfConfig(**{k: cal[k] for k in keys})
    c = resample(repeat(load_cycle('udds'), 2), 10.0)
    sim = simulate(veh, c.time_s, c.speed_mps, soc0=0.85)
    pk = run_pack(veh, truth(0.85), sim.time_s, sim.battery_power_w)
    band = []
    for cf in (EkfConfig(), err_cfg):
        r = run_ekf(veh, cf, sim.time_s, pk['measured_current_a'], pk['measured_voltage_v'], 0.65)
        m = sim.time_s - sim.time_s[0] >= 120.0
        band.append(float(np.median(3 * np.sqrt(r['soc_variance'][m]))) * 100)
    print(
        f"  UDDS x2 with the real pack's error model ({', '.join(keys)}): 3-sigma band "
        f'+-{band[1]:.2f} pt instead of +-{band[0]:.2f} pt - the simulated pack has no model error'
    )
    print(
        '  targets (RMSE<=1 pt, conv<=120 s, 3sigma>=95 %): '
        f'{"all met" if ok_all else "NOT all met"}'
    )


def _calibrated_consumption(veh, t, v, pm, delay_s=20.0):
    """The model side of the range as the nodes give it (model_node -> model_calibration ->
    ekf_node): core.calibration.OnlineCalibration on the preset's rows and the measured V*I,
    the windows' consumption on the reference cycle; per sample the latest one whose window
    ended at least delay_s before (None before the first)."""
    from bev_energy_model.core import StreamingModel
    from bev_energy_model.core.calibration import CalibrationConfig, OnlineCalibration

    # run_pack answers each model step with the pack over it: a step mean (as bev run sets it)
    oc = OnlineCalibration(veh, CalibrationConfig(step_mean_measurement=True), delay_s=delay_s)
    m = StreamingModel(veh, soc0=0.95)
    wins = []
    for k in range(len(t)):
        wins += oc.add_row(t[k], m.step(t[k], v[k]))
        wins += oc.add_measurement(t[k], pm[k])
    ends = np.array([w.time_s for w in wins])
    out = [None] * len(t)
    j = np.searchsorted(ends, t - delay_s, side='right') - 1
    for k in np.flatnonzero(j >= 0):
        w = wins[j[k]]
        out[k] = (w.consumption_wh_per_km, w.consumption_std_wh_per_km, w.reference_cycle)
    return out, wins


def _range_run(veh, names, min_soc=0.05, soc0=0.95, rcfg=None, seed=3, calibrate=False):
    ts, vs, t0 = [], [], 0.0
    for nm in names:
        c = resample(load_cycle(nm), 10.0)
        ts.append(c.time_s - c.time_s[0] + t0)
        vs.append(c.speed_mps)
        t0 = ts[-1][-1] + 0.1
    t = np.concatenate(ts)
    sim = simulate(veh, t, np.concatenate(vs), soc0=soc0)
    pk = run_pack(veh, truth(soc0, seed=seed), sim.time_s, sim.battery_power_w)
    below = np.flatnonzero(pk['soc'] <= min_soc)
    if not below.size:
        raise RuntimeError('truth pack did not reach min SOC: add cycles')
    ke = int(below[0])
    d = sim.distance_m
    D = d[ke]
    r = run_ekf(
        veh,
        EkfConfig(estimate_capacity=True),
        t[: ke + 1],
        pk['measured_current_a'][: ke + 1],
        pk['measured_voltage_v'][: ke + 1],
        soc0 - 0.20,
    )
    pm = pk['measured_voltage_v'] * pk['measured_current_a']
    e = np.concatenate([[0.0], np.cumsum(pm[1:] * np.diff(t)) / 3600.0])
    est = RangeEstimator(veh, rcfg or RangeConfig(min_soc=min_soc))
    model = _calibrated_consumption(veh, t[: ke + 1], sim.speed_mps, pm)[0] if calibrate else None
    rows = []
    for k in range(0, ke + 1, 10):
        o = est.update(
            t[k],
            d[k],
            e[k],
            r['soc'][k],
            r['soc_variance'][k],
            r['capacity_ah'][k],
            r['capacity_variance_ah2'][k],
            r0_scale=r['r0_scale'][k],
            model=model[k] if model is not None else None,
        )
        rows.append(
            (
                d[k],
                D - d[k],
                o.range_m,
                o.range_lower_m,
                o.range_upper_m,
                o.consumption_wh_per_km,
                o.consumption_source,
                o.change_count,
            )
        )
    return np.array(rows), D, r, names


def _range_scores(a, D, lo=0.1, hi=1.0):
    """(fraction of the time within 5 % of the true remaining distance, fraction inside the
    bounds) over lo..hi of the true range."""
    true = a[:, 1]
    rel = (a[:, 2] - true) / np.maximum(true, 1.0)
    inb = (a[:, 3] <= true) & (true <= a[:, 4])
    m = (a[:, 0] >= lo * D) & (a[:, 0] <= hi * D)
    return float(np.mean(np.abs(rel[m]) <= 0.05)), float(np.mean(inb[m]))


def _range_report(a, D, label, switch_m=None):
    true = a[:, 1]
    rel = (a[:, 2] - true) / np.maximum(true, 1.0)
    inb = (a[:, 3] <= true) & (true <= a[:, 4])
    for lo, hi, tag in ((0.1, 1.0, 'after first 10 %'), (0.1, 0.9, '10-90 % of the range')):
        m = (a[:, 0] >= lo * D) & (a[:, 0] <= hi * D)
        print(
            f'  {label} [{tag}]: |err|<=5 % of true remaining '
            f'{np.mean(np.abs(rel[m]) <= 0.05) * 100:.1f} % '
            f'of the time; median |err| {np.median(np.abs(rel[m])) * 100:.2f} %, 95th pct '
            f'{np.percentile(np.abs(rel[m]), 95) * 100:.2f} %; truth inside bounds '
            f'{np.mean(inb[m]) * 100:.1f} %'
        )
    if switch_m is not None:
        k = np.flatnonzero(a[:, 7] > 0)
        print(
            '    change of driving detected '
            + (f'{(a[k[0], 0] - switch_m) / 1000:.1f} km after the switch' if k.size else 'never')
        )
        for dd in (0, 2000, 5000, 10000, 15000, 20000):
            k = np.searchsorted(a[:, 0], switch_m + dd)
            if k < len(a):
                print(
                    f'    {dd / 1000:4.0f} km after the UDDS->US06 switch: '
                    f'estimate {a[k, 2] / 1000:6.1f} km '
                    f'[{a[k, 3] / 1000:.1f}, {a[k, 4] / 1000:.1f}], true {a[k, 1] / 1000:6.1f} km '
                    f'(err {rel[k] * 100:+.1f} %), consumption {a[k, 5]:.1f} Wh/km, '
                    f'source {int(a[k, 6])}'
                )


def part_range():
    print(f'== Range, simulation   [{CMD.format("range")}]')
    print(
        '  the nodes as they run (model_node estimates the calibration from the simulated pack, '
        "ekf_node blends the calibrated model's consumption with the history by inverse "
        'variance); "before" = the estimator before the calibration (history ramped against '
        "the preset's UDDS consumption over 15 km)"
    )
    veh = load_vehicle('bmw_i3_2014')
    a0, D0, _, _ = _range_run(veh, ['udds'] * 22, rcfg=RangeConfig(min_soc=0.05, blend='distance'))
    _range_report(a0, D0, 'UDDS, before')
    a, D, r, _ = _range_run(veh, ['udds'] * 22, calibrate=True)
    print(
        f'  repeated UDDS from SOC 0.95 to 0.05: true range {D / 1000:.1f} km, final capacity '
        f'estimate {r["capacity_ah"][-1]:.2f} Ah (truth {veh.capacity_ah * 0.95:.2f} Ah, apparent '
        f'with the +0.5 A bias slightly more)'
    )
    _range_report(a, D, 'UDDS')
    # the same drive with other sensor-noise / bias realisations of the truth pack (seed 3 above)
    rows = []
    for seed in (1, 2, 4, 5):
        a2, D2, _, _ = _range_run(veh, ['udds'] * 22, seed=seed, calibrate=True)
        rows.append(_range_scores(a2, D2) + _range_scores(a2, D2, 0.1, 0.9))
    r = np.array(rows) * 100
    print(
        f'  UDDS, truth-pack seeds 1, 2, 4, 5: within 5 % after first 10 % {r[:, 0].min():.1f}-'
        f'{r[:, 0].max():.1f} % (10-90 %: {r[:, 2].min():.1f}-{r[:, 2].max():.1f} %); '
        f'inside bounds '
        f'{r[:, 1].min():.1f}-{r[:, 1].max():.1f} %'
    )
    names = ['udds'] * 6 + ['us06'] * 20
    a, D, r, _ = _range_run(veh, names, calibrate=True)
    sw = 6 * load_cycle('udds').distance_m
    print(f'  mixed UDDS x6 then US06: true range {D / 1000:.1f} km')
    _range_report(a, D, 'mixed', switch_m=sw)


# ---------------------------------------------------------------------------- real data
@cache
def trip(name):
    from bev_energy_model.core.tum import load_tum_trip

    return load_tum_trip(DATA / f'{name}.csv')


def trip_names():
    from bev_energy_model.core.tum import list_tum_trips

    return [p.stem for p in list_tum_trips(DATA)]


@cache
def overview():
    from bev_energy_model.core.tum import load_overview

    return load_overview(DATA)


def start_time(name) -> _dt.datetime:
    """Trip start from Overview.csv (both date spellings of the file; local time)."""
    from bev_energy_model.core.tum import parse_overview_date

    return parse_overview_date(overview()[name]['Date'])


def rest_s(prev, nxt) -> float:
    """Rest between two trips: next start - previous start - previous logged duration [s]."""
    return (start_time(nxt) - start_time(prev)).total_seconds() - trip(prev).duration_s


def after_charge(name):
    """+1 if the pack was charged since the trip before it in Overview.csv (start SoC above that
    trip's end SoC + 1.5 points), -1 if not, 0 for the first trip of the set (unknown)."""
    ov = overview()
    order = sorted(ov, key=start_time)
    i = order.index(name)
    if i == 0:
        return 0.0
    prev = ov[order[i - 1]]
    s0 = float(ov[name]['Battery State of Charge (Start)'])
    return 1.0 if s0 > float(prev['Battery State of Charge (End)']) + 0.015 else -1.0


def rest_before(name):
    """Rest since the trip before it in Overview.csv ended [s] (from its start and duration
    columns; inf for the first trip of the set)."""
    ov = overview()
    order = sorted(ov, key=start_time)
    i = order.index(name)
    if i == 0:
        return float('inf')
    prev = order[i - 1]
    end = start_time(prev) + _dt.timedelta(minutes=float(ov[prev]['Duration [min]']))
    return (start_time(name) - end).total_seconds()


def real_setup():
    return load_vehicle(REAL_PRESET), REAL_CFG


def coulomb_soc(tr):
    """SOC change from a coulomb count of the measured current (trapezoid, 61.8 Ah)."""
    t, i = tr.time_s, tr.pack_current_a
    q = np.concatenate([[0.0], np.cumsum(0.5 * (i[1:] + i[:-1]) * np.diff(t))]) / 3600.0
    return -q / Q_BMS_AH


def metrics(tr, r):
    """Per-trip figures (points, %): see the module doc."""
    t = tr.time_s - tr.time_s[0]
    s = tr.bms_soc
    ok = np.isfinite(s)
    est = r['soc']
    e = est - s
    sd = np.sqrt(np.maximum(r['soc_variance'], 0.0))
    m2 = ok & (t >= 120.0)
    dev = est - coulomb_soc(tr)
    # largest change of dev over any 10 s window (windows containing an event are exempt)
    w = int(round(10.0 / np.median(np.diff(tr.time_s)))) + 1
    ev = r['event'] != EVENT_NONE
    ev[0] = False  # the first estimate has nothing to jump from
    worst = 0.0
    if len(dev) > w:
        from numpy.lib.stride_tricks import sliding_window_view

        win = sliding_window_view(dev, w)
        rng = win.max(axis=1) - win.min(axis=1)
        evw = sliding_window_view(ev, w).any(axis=1)
        rng[evw] = 0.0
        worst = float(rng.max())
    return dict(
        rmse=float(np.sqrt(np.mean(e[ok] ** 2))) * 100,
        maxe=float(np.max(np.abs(e[m2]))) * 100 if m2.any() else float('nan'),
        cov=float(np.mean(np.abs(e[m2]) <= 3 * sd[m2])) * 100 if m2.any() else float('nan'),
        band=float(np.median(3 * sd[m2])) * 100 if m2.any() else float('nan'),
        nees=float(np.mean((e[m2] / sd[m2]) ** 2)) if m2.any() else float('nan'),
        smooth=worst * 100,
        e0=float(e[ok][0]) * 100,
        eend=float(e[ok][-1]) * 100,
        rejected=int(r['rejected_count'][-1]),
        events=int(np.sum(ev)),
    )


def run_trip(name, veh, cfg, ekf=None):
    tr = trip(name)
    return run_ekf(
        veh,
        cfg,
        tr.time_s,
        tr.pack_current_a,
        tr.pack_voltage_v,
        None,
        temperature_c=tr.battery_temperature_c,
        ekf=ekf,
    )


_HDR = (
    f'  {"trip":8s} {"set":8s} {"T_batt":>6s} {"RMSE":>5s} {"max>2m":>6s} {"in3s%":>5s} '
    f'{"band":>5s} {"NEES":>5s} {"10s":>5s} {"e0":>6s} {"e_end":>6s} {"rej":>4s}'
)


def _row(name, grp, m, extra=''):
    tb = np.nanmean(trip(name).battery_temperature_c)
    return (
        f'  {name:8s} {grp:8s} {tb:6.1f} {m["rmse"]:5.2f} {m["maxe"]:6.2f} {m["cov"]:5.1f} '
        f'{m["band"]:5.2f} {m["nees"]:5.2f} {m["smooth"]:5.2f} {m["e0"]:+6.2f} {m["eend"]:+6.2f} '
        f'{m["rejected"]:4d}{extra}'
    )


def summary(rows, label):
    """rows: list of metrics dicts.  Prints and returns the target verdicts."""
    rm = np.array([r['rmse'] for r in rows])
    mx = np.array([r['maxe'] for r in rows])
    cv = np.array([r['cov'] for r in rows])
    bd = np.array([r['band'] for r in rows])
    sm = np.array([r['smooth'] for r in rows])
    n = len(rows)
    res = {
        'rmse': np.mean(rm <= T_RMSE) >= T_RMSE_FRAC,
        'max': np.mean(mx <= T_MAX) >= T_MAX_FRAC,
        'cov': np.mean(cv >= T_COV) >= T_COV_FRAC,
        'smooth': bool(np.all(sm <= T_SMOOTH)),
    }
    print(
        f'  {label} ({n} trips): RMSE <= {T_RMSE:g} pt on {np.sum(rm <= T_RMSE)}/{n} '
        f'(target >= {T_RMSE_FRAC:.0%}: {"met" if res["rmse"] else "MISSED"}), median '
        f'{np.median(rm):.2f} pt; max|err| after 120 s <= {T_MAX:g} pt on {np.sum(mx <= T_MAX)}/'
        f'{n} ({"met" if res["max"] else "MISSED"}); BMS inside 3 sigma >= {T_COV:g} % of the '
        f'time on {np.sum(cv >= T_COV)}/{n} ({"met" if res["cov"] else "MISSED"}), median band '
        f'+-{np.median(bd):.2f} pt; smoothness <= {T_SMOOTH:g} pt on {np.sum(sm <= T_SMOOTH)}/{n}'
        f' (worst {sm.max():.2f} pt: {"met" if res["smooth"] else "MISSED"})'
    )
    return res


def part_real():
    print(f'== SOC EKF, TUM i3 real data, cold start   [{CMD.format("real")}]')
    veh, cfg = real_setup()
    print(
        f'  preset {REAL_PRESET}, calibration BATTERY_CALIBRATIONS[{REAL_PRESET!r}] (state '
        f'{list(SocEkf(veh, cfg).state_names)}); columns: RMSE, max|err| after 120 s, BMS inside '
        f'3 sigma after 120 s [%], median 3-sigma half width, NEES (mean (err/sigma)^2), worst '
        f'10-s change of (estimate - coulomb count), first error, last error [points]; gate '
        f'rejections'
    )
    print(_HDR)
    res = {'fit': [], 'held-out': []}
    nis = {'fit': [], 'held-out': []}
    for name in trip_names():
        r = run_trip(name, veh, cfg)
        m = metrics(trip(name), r)
        grp = 'fit' if name in FIT else 'held-out'
        note = ''
        if name in SOC_EXCLUDED:
            note = f'  (not counted: {SOC_EXCLUDED[name]})'
        else:
            res[grp].append(m)
            # the NIS window mean once the window is full (ekf_node's /diagnostics judges it)
            nis[grp].append((name, r['nis_window_mean'][cfg.divergence_window :]))
        print(_row(name, grp, m, note))
    out = {g: summary(v, g) for g, v in res.items()}
    for g, rows in nis.items():
        a = np.concatenate([w for _, w in rows])
        warn = [n[4:] for n, w in rows if w.size and w.max() > cfg.nis_window_warn]
        err = [n[4:] for n, w in rows if w.size and w.max() > cfg.nis_window_error]
        print(
            f'  NIS window mean ({cfg.divergence_window} measurements), {g}: median '
            f'{np.median(a):.2g}, 99th pct {np.percentile(a, 99):.2g}, 99.9th '
            f'{np.percentile(a, 99.9):.2g}, max '
            f'{a.max():.2g}; /diagnostics WARN above {cfg.nis_window_warn:g} on '
            f'{", ".join(warn) or "no trip"}, ERROR above {cfg.nis_window_error:g} on '
            f'{", ".join(err) or "no trip"}'
        )
    return out


def run_chain(names, veh, cfg, path, out=None):
    """Run trips in order, each continued from the state file the previous one saved."""
    rows = []
    for k, name in enumerate(names):
        tr = trip(name)
        ekf = SocEkf(veh, cfg, soc0=None)
        note = 'first'
        if k:
            ld = load_state(path, ekf)
            if not ld.ok:
                raise RuntimeError(ld.reason)
            # stamps: seconds since the first trip's start, from Overview.csv
            t0 = (start_time(name) - start_time(names[0])).total_seconds()
            rep = ekf.resume(ld.state, t0 + tr.time_s[0], tr.battery_temperature_c[0])
            if not rep.applied:
                raise RuntimeError(rep.reason)
            note = f'rest {rep.raw_rest_s:6.0f} s' + (' (neg.)' if rep.negative_rest else '')
        r = run_trip(name, veh, cfg, ekf=ekf)
        t0 = (start_time(name) - start_time(names[0])).total_seconds()
        save_state(path, ekf.export_state(t0 + tr.time_s[-1]))
        rows.append((name, note, metrics(tr, r), r))
    return rows


def part_chains():
    print(f'== SOC EKF, chains continued from the state file   [{CMD.format("chains")}]')
    veh, cfg = real_setup()
    print(_HDR.replace('set     ', 'rest        '))
    after = []
    with tempfile.TemporaryDirectory() as d:
        for c in CHAINS:
            for k, (name, note, m, _) in enumerate(run_chain(c, veh, cfg, Path(d) / 's.json')):
                print(_row(name, f'{note:12s}'[:12], m))
                if k:
                    after.append(m['rmse'])
    a = np.array(after)
    ok = bool(a.max() <= T_CHAIN_MAX and np.median(a) <= T_CHAIN_MED)
    print(
        f'  trips after the first: RMSE max {a.max():.2f} pt (target <= {T_CHAIN_MAX}), median '
        f'{np.median(a):.2f} pt (target <= {T_CHAIN_MED}): {"met" if ok else "MISSED"}'
    )
    # interrupted run: save the state mid-trip, reload it in a new filter, go on
    worst = 0.0
    for name in ('TripA06', 'TripB18'):
        tr = trip(name)
        full = run_trip(name, veh, cfg)
        k = len(tr.time_s) // 2
        ekf = SocEkf(veh, cfg, soc0=None)
        args = (tr.time_s, tr.pack_current_a, tr.pack_voltage_v)
        run_ekf(veh, cfg, *(a[:k] for a in args), None, None, tr.battery_temperature_c[:k], ekf)
        with tempfile.TemporaryDirectory() as d:
            save_state(Path(d) / 's.json', ekf.export_state(tr.time_s[k - 1]))
            ekf2 = SocEkf(veh, cfg, soc0=None)
            ld = load_state(Path(d) / 's.json', ekf2)
            ekf2.resume(ld.state, tr.time_s[k], tr.battery_temperature_c[k])
        r2 = run_ekf(veh, cfg, *(a[k:] for a in args), None, None, tr.battery_temperature_c[k:],
                     ekf2)  # fmt: skip
        worst = max(worst, float(np.max(np.abs(r2['soc'] - full['soc'][k:]))))
    print(
        f'  interrupted mid-trip (TripA06, TripB18), restarted from the state file: max '
        f'|difference| to the uninterrupted run {worst * 100:.3f} pt (target <= 0.5)'
    )
    return ok


# ---------------------------------------------------------------------------- the commands
#: the columns compared between the core run and the replay (points; cov in % of the time)
COMPARED = ('rmse', 'maxe', 'cov', 'band', 'smooth', 'e0', 'eend')


def _bev(*args):
    """Run the ``bev`` command (its output is returned; a failure raises with its stderr)."""
    import shutil
    import subprocess

    exe = shutil.which('bev') or str(REPO / 'bin' / 'bev')
    proc = subprocess.run([exe, *map(str, args)], capture_output=True, text=True)
    if proc.returncode:
        raise RuntimeError(
            f'bev {" ".join(map(str, args))}: exit {proc.returncode}\n{proc.stderr}'
        )
    return proc.stdout


def bag_estimates(out_bag, tr, in_bag):
    """The EKF estimates of a replay's output bag as run_ekf's arrays, one per trip sample (the
    estimate at the sample's stamp, as ``bev import-tum`` stamped it into ``in_bag``; a sample
    without one keeps the previous: counted)."""
    import json

    from bev_energy_model.bag.reader import BagReader
    from bev_energy_model.core.ekf import STATUS_REINITIALISED

    bag = Path(out_bag)
    rd = BagReader(bag)
    try:
        msgs = [m.msg for m in rd.messages(topics=['/soc_estimate'], deserialize=True)]
    finally:
        rd.close()
    ns = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs])
    # the trip's sample stamps as the importer wrote them (its start: the input's summary.json)
    start = json.loads((Path(in_bag) / 'summary.json').read_text())['start_time_s']
    epoch = start - tr.time_s[0]
    want = np.round((epoch + tr.time_s) * 1e9).astype(np.int64)
    k = np.clip(np.searchsorted(ns, want - 1000), 0, len(ns) - 1)  # within 1 us
    hit = np.abs(ns[k] - want) <= 1000
    idx = np.maximum.accumulate(np.where(hit, k, 0))
    r = {
        'soc': np.array([msgs[i].soc for i in idx]),
        'soc_variance': np.array([msgs[i].soc_variance for i in idx]),
        'event': np.array(
            [1 if (msgs[i].status == STATUS_REINITIALISED and h) else 0 for i, h in zip(idx, hit)]
        ),
        'rejected_count': np.array([msgs[i].rejected_count for i in idx]),
    }
    return r, int(np.sum(~hit))


def _import(name, d):
    bag = Path(d) / 'bags' / name
    if not bag.exists():
        _bev('import-tum', DATA / f'{name}.csv', '--out', bag)
    return bag


def _diff(a, b):
    return max(abs(a[k] - b[k]) for k in COMPARED)


def part_replay(names=None, chains=None):
    """See the module doc: --part real and --part chains through bev import-tum + bev replay."""
    import json

    print(f'== SOC EKF through bev import-tum + bev replay (defaults)   [{CMD.format("replay")}]')
    veh, cfg = real_setup()
    names = trip_names() if names is None else names
    chains = CHAINS if chains is None else chains
    hdr = (
        f'  {"trip":8s} {"set":8s} {"RMSE":>11s} {"max>2m":>11s} {"in3s%":>11s} {"band":>11s} '
        f'{"10s":>11s} {"e0":>13s} {"e_end":>13s}  max|diff|  (core / replay)'
    )

    def row(name, grp, a, b, extra=''):
        fm = {k: '+6.2f' if k in ('e0', 'eend') else '5.2f' for k in COMPARED}
        cols = ' '.join(f'{a[k]:{fm[k]}}/{b[k]:{fm[k]}}' for k in COMPARED)
        return f'  {name:8s} {grp:8s} {cols}  {_diff(a, b):9.4f}{extra}'

    worst = 0.0
    t0 = time.time()
    with tempfile.TemporaryDirectory() as d:
        print(hdr)
        for name in names:
            tr = trip(name)
            bag = _import(name, d)
            out = Path(d) / 'out' / name
            _bev('replay', bag, '--out', out)
            s = json.loads((out / 'summary.json').read_text())
            r, missing = bag_estimates(out, tr, bag)
            a = metrics(tr, run_trip(name, veh, cfg))
            b = metrics(tr, r)
            grp = 'fit' if name in FIT else 'held-out'
            note = f'  ({missing} samples without an estimate)' if missing else ''
            if s.get('ekf_calibration') != REAL_PRESET:
                note += f'  (EKF calibration {s.get("ekf_calibration")}!)'
            print(row(name, grp, a, b, note), flush=True)
            worst = max(worst, _diff(a, b))
        print(
            f'  per trip: largest difference of any figure {worst:.4f} pt '
            f'({"equal to rounding" if worst < 0.005 else "DIFFERENT"}); '
            f'{time.time() - t0:.0f} s'
        )
        print('  chains: bev replay A B ... --out DIR --state-file S')
        print(hdr.replace('set     ', 'rest    '))
        cworst = 0.0
        for c in chains:
            bags = [_import(n, d) for n in c]
            out = Path(d) / 'chains' / c[0]
            _bev('replay', *bags, '--out', out, '--state-file', Path(d) / f'{c[0]}.json')
            with tempfile.TemporaryDirectory() as d2:
                ref = run_chain(c, veh, cfg, Path(d2) / 's.json')
            for k, (name, note, a, _) in enumerate(ref):
                s = json.loads((out / name / 'summary.json').read_text())
                r, _ = bag_estimates(out / name, trip(name), bags[k])
                b = metrics(trip(name), r)
                rest = s.get('ekf_state_rest_s')
                tag = 'first' if not k else (f'{rest:.0f} s' if rest is not None else 'NONE')
                print(row(name, tag, a, b, f'  (core: {note.strip()})' if k else ''), flush=True)
                cworst = max(cworst, _diff(a, b))
        print(
            f'  chains: largest difference of any figure {cworst:.4f} pt '
            f'({"equal to rounding" if cworst < 0.005 else "DIFFERENT"})'
        )
    return max(worst, cworst) < 0.005


# ---------------------------------------------------------------------------- identification
ID_GRID = np.array(
    [
        0.0,
        0.1,
        0.2,
        0.25,
        0.3,
        0.35,
        0.4,
        0.45,
        0.5,
        0.55,
        0.6,
        0.65,
        0.7,
        0.75,
        0.8,
        0.85,
        0.9,
        1.0,
    ]
)
ID_SKIP_S = 60.0  # the first minute of each trip is left out (unknown RC states at the start)
ID_TREF = 25.0


def _hat(s):
    g = ID_GRID
    i = np.clip(np.searchsorted(g, s, side='right') - 1, 0, len(g) - 2)
    w = np.clip((s - g[i]) / (g[i + 1] - g[i]), 0, 1)
    A = np.zeros((len(s), len(g)))
    A[np.arange(len(s)), i] = 1 - w
    A[np.arange(len(s)), i + 1] += w
    return A


def _arr(T, ea):
    return np.exp(ea * (1.0 / (T + 273.15) - 1.0 / (ID_TREF + 273.15)))


def _lowpass(x, tau, dt):
    from scipy.signal import lfilter

    a = np.exp(-dt / tau)
    return lfilter([1 - a], [1, -a], x)


def _hyst(I, gamma, dt, h0):
    """Unit hysteresis state (EKF's h): h -> -sign(I), e-folding 1/gamma Ah."""
    a = np.exp(-gamma * np.abs(I) * dt / 3600.0)
    u = (1 - a) * (-np.sign(I))
    h = np.empty(len(I))
    v = h0
    for k in range(len(I)):
        v = a[k] * v + u[k]
        h[k] = v
    return h


def _columns(tr, p):
    """Regressors of V for one trip (dict name -> array) for nonlinear parameters p (cached:
    the leave-one-out fits reuse them; a small LRU, one entry is ~4 MB)."""
    return _columns_cached(tr.name, tuple(sorted(p.items())))


@lru_cache(maxsize=32)
def _columns_cached(name, key):
    return _columns_of(trip(name), dict(key))


def _columns_of(tr, p):
    I = tr.pack_current_a
    T = tr.battery_temperature_c
    T = np.where(np.isfinite(T), T, np.nanmean(T))
    s = np.where(np.isfinite(tr.bms_soc), tr.bms_soc, np.nanmean(tr.bms_soc))
    dt = float(np.median(np.diff(tr.time_s)))
    c = {f'ocv{j}': col for j, col in enumerate(_hat(s).T)}
    c['kT'] = T - ID_TREF
    f0 = _arr(T, p['Ea0'])
    c['R0d'] = -f0 * np.clip(I, 0, None)
    c['R0c'] = -f0 * np.clip(I, None, 0)
    c['R1'] = -_lowpass(_arr(T, p['Ea_rc']) * I, p['tau1'], dt)
    if p.get('tau2'):
        c['R2'] = -_lowpass(_arr(T, p['Ea2']) * I, p['tau2'], dt)
    if p.get('gamma'):
        c['H'] = _arr(T, p.get('Eh', 0.0)) * _hyst(I, p['gamma'], dt, after_charge(tr.name))
    return c


def _ls(names, p):
    Xs, ys, keys = [], [], None
    for n in names:
        tr = trip(n)
        c = _columns(tr, p)
        keys = keys or list(c)
        ok = np.isfinite(tr.bms_soc) & np.isfinite(tr.pack_voltage_v)
        ok &= tr.time_s - tr.time_s[0] >= ID_SKIP_S
        idx = np.flatnonzero(ok)[::5]
        Xs.append(np.column_stack([c[k] for k in keys])[idx])
        ys.append(tr.pack_voltage_v[idx])
    X, y = np.vstack(Xs), np.concatenate(ys)
    used = np.abs(X).sum(0) > 0
    th = np.zeros(X.shape[1])
    th[used], *_ = np.linalg.lstsq(X[:, used], y, rcond=None)
    return dict(zip(keys, th)), dict(zip(keys, used))


def _residual(name, th, p):
    tr = trip(name)
    c = _columns(tr, p)
    ok = np.isfinite(tr.bms_soc) & np.isfinite(tr.pack_voltage_v)
    r = tr.pack_voltage_v - sum(th[k] * c[k] for k in c if k in th)
    return r[ok], tr.time_s[ok], np.nanmean(tr.battery_temperature_c)


def _rest_rms(th, p, names):
    """rms over trips of the mean residual of their first 10 s (the pack at rest)."""
    v = []
    for n in names:
        r, t, _ = _residual(n, th, p)
        v.append(float(np.mean(r[t - t[0] < 10.0])))
    return float(np.sqrt(np.mean(np.square(v))))


def _fit_rms(th, p, names):
    return float(np.sqrt(np.mean([np.mean(_residual(n, th, p)[0] ** 2) for n in names])))


def identify(verbose=True, scan=True):
    """The identification (see the module doc); returns a dict of the identified numbers.
    ``scan=False``: the nonlinear parameters as the calibration holds them (no scan)."""
    say = print if verbose else (lambda *a, **k: None)
    # nonlinear parameters scanned; chosen by the residual in both regimes the EKF uses the
    # model in: driving (all samples) and at rest (first 10 s of the trips after >= 30 min rest)
    rested = [n for n in FIT if rest_before(n) >= 1800.0]
    best = None
    if not scan:
        _, cfg = real_setup()
        keep = dict(
            Ea0=cfg.r_activation_k,
            Ea_rc=cfg.rc_activation_k,
            Ea2=cfg.rc2_activation_k,
            tau1=load_vehicle(REAL_PRESET).rc_tau_s,
            tau2=cfg.rc2_tau_s,
        )
        th, _ = _ls(FIT, keep)
        best = (0.0, keep, th, _fit_rms(th, keep, FIT), _rest_rms(th, keep, rested))
    for Ea0 in (2500.0, 3500.0) if scan else ():
        for Ea_rc in (2000.0, 3500.0):
            for Ea2 in (2000.0, 4000.0, 6000.0):
                for tau1 in (20.0, 40.0):
                    for tau2 in (400.0, 1000.0):
                        p = dict(Ea0=Ea0, Ea_rc=Ea_rc, Ea2=Ea2, tau1=tau1, tau2=tau2)
                        th, _ = _ls(FIT, p)
                        rms = _fit_rms(th, p, FIT)
                        rr = _rest_rms(th, p, rested)
                        score = float(np.hypot(rms, rr))
                        if best is None or score < best[0]:
                            best = (score, p, th, rms, rr)
    _, p, th, rms, rms_rest = best
    p1 = dict(Ea0=0.0, Ea_rc=0.0, Ea2=0.0, tau1=40.0, tau2=0.0)
    th1 = _ls(FIT, p1)[0]
    say(
        f'  one RC branch (tau 40 s), no temperature terms: fit-trip residual '
        f'{_fit_rms(th1, p1, FIT):.3f} V rms driving, {_rest_rms(th1, p1, rested):.3f} V at rest'
    )
    say(
        f'  scan E_a/R of R0 {{2500, 3500}}, R1 {{2000, 3500}}, R2 {{2000, 4000, 6000}} K x tau1 '
        f'{{20, 40}} s x tau2 {{400, 1000}} s, by hypot(driving, at-rest residual): E_a/R R0 '
        f'{p["Ea0"]:.0f}, R1 {p["Ea_rc"]:.0f}, R2 {p["Ea2"]:.0f} K, tau1 {p["tau1"]:.0f} s, tau2 '
        f'{p["tau2"]:.0f} s: residual {rms:.3f} V rms driving, {rms_rest:.3f} V at rest'
    )
    say(
        f'  at {ID_TREF:.0f} degC: R0 discharge {th["R0d"]:.4f} ohm, charge {th["R0c"]:.4f} ohm, '
        f'R1 {th["R1"]:.4f} ohm, R2 {th["R2"]:.4f} ohm; dOCV/dT {th["kT"]:+.4f} V/K'
    )
    _, used = _ls(FIT, p)
    ocv = [(g, th[f'ocv{j}']) for j, g in enumerate(ID_GRID) if used[f'ocv{j}']]
    say(
        '  OCV (BMS SoC -> V, identified points): '
        + ', '.join(f'{g:.2f}: {v:.1f}' for g, v in ocv)
    )
    # hysteresis: h0 from Overview.csv (after a charge +1, else -1); rate and temperature scanned
    hy = None
    for gamma in (0.2, 0.5, 1.0, 2.0):
        for Eh in (0.0, 3000.0):
            ph = dict(p, gamma=gamma, Eh=Eh)
            thh, _ = _ls(FIT, ph)
            r = _fit_rms(thh, ph, FIT)
            if hy is None or r < hy[0]:
                hy = (r, ph, thh)
    say(
        f'  hysteresis (one state, h0 from Overview.csv: +1 after a charge, -1 else): best '
        f'gamma {hy[1]["gamma"]:.1f} /Ah, E {hy[1]["Eh"]:.0f} K: H {hy[2]["H"]:+.3f} V at '
        f'{ID_TREF:.0f} degC; fit residual {rms:.3f} -> {hy[0]:.3f} V rms'
    )
    # error model from leave-one-trip-out residuals (each fit trip predicted by the others),
    # scaled to the reference temperature by the R0 Arrhenius factor (physics: the model's
    # errors are overpotentials, which scale with the resistances):
    #  - slow part b: the trip's mean offset (sigma_b); its correlation time from the
    #    correlation of the first-half and second-half means at the half-trip lag
    #  - within-trip wander around that mean: sigma_c and the integral of its autocorrelation
    #    (to the first zero crossing) as tau_c; it enters R as sigma_c^2 * 2 tau_c / dt
    m_all, m1, m2, lags, wander, acf = [], [], [], [], [], []
    nl = np.array([1, 10, 30, 100, 300, 1000, 3000])  # lags [samples at 10 Hz]
    for n in FIT:
        thl, _ = _ls([m for m in FIT if m != n], p)
        r, t, tb = _residual(n, thl, p)
        r = r / _arr(np.array([tb]), p['Ea0'])[0]
        h = len(r) // 2
        m_all.append(float(np.mean(r)))
        m1.append(float(np.mean(r[:h])))
        m2.append(float(np.mean(r[h:])))
        lags.append(0.5 * float(t[-1] - t[0]))
        w = r - np.mean(r)
        wander.append(float(np.std(w)))
        acf.append([np.mean(w[:-L] * w[L:]) / np.var(w) if L < len(w) else 0.0 for L in nl])
    m1, m2 = np.array(m1), np.array(m2)
    rho = float(np.sum(m1 * m2) / np.sqrt(np.sum(m1**2) * np.sum(m2**2)))
    tau_b = float(-np.mean(lags) / np.log(rho)) if 0 < rho < 1 else float('inf')
    sig_b = float(np.sqrt(np.mean(np.square(m_all))))
    sig_c = float(np.sqrt(np.mean(np.square(wander))))
    ac = np.mean(np.array(acf), axis=0)
    k0 = int(np.argmax(ac <= 0)) if np.any(ac <= 0) else len(ac)
    lag_s = np.r_[0.0, nl * 0.1]
    acs = np.r_[1.0, ac]
    tau_c = float(np.trapezoid(acs[: k0 + 2].clip(0), lag_s[: k0 + 2]))
    say(
        f'  error model from leave-one-trip-out residuals on FIT (scaled to {ID_TREF:.0f} degC '
        f'by the R0 Arrhenius factor): slow model error sigma_b {sig_b:.2f} V (trip offsets), '
        f'correlation time {tau_b:.0f} s (half-trip correlation {rho:.2f} at {np.mean(lags):.0f}'
        f' s); within-trip wander sigma_c {sig_c:.2f} V, correlation time {tau_c:.0f} s '
        f'(autocorrelation at {", ".join(f"{v:g}" for v in nl * 0.1)} s: '
        f'{", ".join(f"{v:.2f}" for v in ac)})'
    )
    say(
        '    trip offsets (V, scaled): '
        + ', '.join(f'{n[4:]} {o:+.2f}' for n, o in zip(FIT, m_all))
    )
    # at rest: the first 10 s of the fit trips that start after >= 30 min of rest (Overview.csv)
    starts = []
    for n in FIT:
        if rest_before(n) < 1800.0:
            continue
        thl, _ = _ls([m for m in FIT if m != n], p)
        r, t, tb = _residual(n, thl, p)
        starts.append((n, float(np.mean(r[t - t[0] < 10.0])), tb))
    sig_rest = float(np.sqrt(np.mean([v * v for _, v, _ in starts])))
    say(
        f'  at rest (first 10 s of the fit trips after >= 30 min of rest, not scaled): model '
        f'error {sig_rest:.2f} V rms: '
        + ', '.join(f'{n[4:]} ({tb:.0f} degC) {v:+.2f}' for n, v, tb in starts)
    )
    # the hysteresis an at-rest reading cannot know: the split of those offsets by the charge
    # history (Overview.csv: after a charge h0 = +1, else -1), with the temperature law of R0
    # (physics: the fit trips' three cold rested starts cannot resolve a law of their own)
    hs = []
    for n, v, _ in starts:
        h0 = after_charge(n)
        if h0:
            T0 = float(trip(n).battery_temperature_c[0])
            hs.append((n, v, h0, T0, float(_arr(np.array([T0]), p['Ea0'])[0])))
    warm = [(v, h0, f) for _, v, h0, T0, f in hs if T0 >= 15.0]
    h_rest = sum(v * h0 * f for v, h0, f in warm) / sum(f * f for _, _, f in warm)
    cold = [(n, v, h0, T0) for n, v, h0, T0, _ in hs if T0 < 15.0]
    say(
        f'  at-rest hysteresis (half the split of those offsets after a charge / after a '
        f'discharge, rested starts >= 15 degC, scaled to {ID_TREF:.0f} degC with the R0 '
        f'Arrhenius {p["Ea0"]:.0f} K): H_rest {h_rest:.3f} V; the cold rested starts do not '
        'resolve it: '
        + ', '.join(f'{n[4:]} ({T0:.0f} degC, h0 {h0:+.0f}) {v:+.2f}' for n, v, h0, T0 in cold)
    )
    tmin = min(float(np.nanmin(trip(n).battery_temperature_c)) for n in FIT)
    tmax = max(float(np.nanmax(trip(n).battery_temperature_c)) for n in FIT)
    say(f'  battery temperature on FIT: {tmin:.0f} .. {tmax:.0f} degC (the identified range)')
    return dict(
        p=p,
        th=th,
        ocv=ocv,
        hyst=hy,
        sig_b=sig_b,
        tau_b=tau_b,
        sig_c=sig_c,
        tau_c=tau_c,
        sig_rest=sig_rest,
        h_rest=h_rest,
        tmin=tmin,
        tmax=tmax,
    )


def part_identify():
    print(f'== identification on FIT = {", ".join(FIT)}   [{CMD.format("identify")}]')
    res = identify()
    veh, cfg = real_setup()
    th, p = res['th'], res['p']
    rows = [
        ('R0 discharge [ohm] (preset)', th['R0d'], veh.r_dchg_ohm[0]),
        ('R0 charge [ohm] (preset)', th['R0c'], veh.r_chg_ohm[0]),
        ('R1 [ohm] (preset)', th['R1'], veh.rc_r1_ohm),
        ('tau1 [s] (preset)', p['tau1'], veh.rc_tau_s),
        ('R2 [ohm]', th['R2'], cfg.rc2_r_ohm),
        ('tau2 [s]', p['tau2'], cfg.rc2_tau_s),
        ('E_a/R R0 [K]', p['Ea0'], cfg.r_activation_k),
        ('E_a/R R1 [K]', p['Ea_rc'], cfg.rc_activation_k),
        ('E_a/R R2 [K]', p['Ea2'], cfg.rc2_activation_k),
        ('dOCV/dT [V/K]', th['kT'], cfg.ocv_temperature_coeff_v_per_k),
        ('sigma_b [V]', res['sig_b'], cfg.model_error_std_v),
        ('tau_b [s]', res['tau_b'], cfg.model_error_tau_s),
        ('sigma_c [V]', res['sig_c'], cfg.voltage_corr_std_v),
        ('tau_c [s]', res['tau_c'], cfg.voltage_corr_time_s),
        ('sigma at rest [V]', res['sig_rest'], cfg.rest_model_error_std_v),
        ('H_rest at-rest hysteresis [V]', res['h_rest'], cfg.rest_hysteresis_v),
    ]
    print('  identified -> held by the preset / BATTERY_CALIBRATIONS (rounded there):')
    for label, a, b in rows:
        print(
            f'    {label:28s} {a:10.4f}  {b:10.4f}'
            + ('' if np.isclose(a, b, rtol=0.02, atol=2e-3) else '  DIFFERS')
        )
    grid_v = dict(zip(veh.ocv_soc, veh.ocv_v))
    bad = [g for g, v in res['ocv'] if abs(grid_v.get(round(g, 2), np.nan) - v) > 0.06]
    print(
        '    OCV points 0.30-0.90: '
        + ('preset matches (0.1 V)' if not bad else f'preset DIFFERS at {bad}')
    )
    return res


# ---------------------------------------------------------------------------- designs
def designs():
    """(label, vehicle, config) of the designs compared on FIT."""
    veh, cfg = real_setup()
    white = replace(
        cfg,
        model_error_std_v=0.0,
        voltage_corr_std_v=0.0,
        rc2_consider=False,
        max_soc_rate_sigma_per_s=0.0,
        max_soc_rate_per_s=0.0,
    )
    fast_r = dict(voltage_corr_time_s=0.05)  # the wander treated as white at 10 Hz
    no_bound = dict(max_soc_rate_sigma_per_s=0.0, max_soc_rate_per_s=0.0)
    cons = dict(model_error_consider=True, rc2_consider=True)
    return [
        (
            'A  white noise, fixed R: 0.05 V sensor + 1 V model error',
            replace(white, voltage_model_std_v=1.0),
        ),
        (
            'B  white noise, R by covariance matching on 60 s of innovations',
            replace(white, voltage_model_std_v=0.0, adaptive_r_window=600),
        ),
        (
            'C  model-error state b (full EKF), wander as white noise, no bound',
            replace(cfg, **fast_r, **no_bound),
        ),
        (
            'D  C with b and v2 as Schmidt consider states',
            replace(cfg, **cons, **fast_r, **no_bound),
        ),
        (
            'E  b and v2 consider states, wander correlated (identified tau_c), evidence bound',
            replace(cfg, **cons),
        ),
        ('F  b estimated, wander correlated, evidence bound [the calibration]', cfg),
        ('G  F without the evidence bound', replace(cfg, **no_bound)),
        (
            'J  G with h(x) on the raw tables and a +-0.02 secant Jacobian (as before issue 15)',
            replace(cfg, **no_bound, smoothed_tables=False, ocv_slope_half_width=0.02),
        ),
        (
            'K  C with h(x) on the raw tables and a +-0.02 secant Jacobian',
            replace(cfg, **fast_r, **no_bound, smoothed_tables=False, ocv_slope_half_width=0.02),
        ),
        ('H  F + the identified hysteresis state', with_hysteresis(cfg)),
        ("I  the simulated pack's settings, EkfConfig()", EkfConfig()),
    ]


def with_hysteresis(cfg):
    """The calibration plus the identified hysteresis (identify(): gamma, E, H)."""
    res = identify(verbose=False)
    _, ph, th = res['hyst']
    return replace(
        cfg,
        hysteresis_v=abs(float(th['H'])),
        hysteresis_rate_per_ah=ph['gamma'],
        hysteresis_activation_k=ph['Eh'],
    )


def part_designs():
    print(f'== filter designs on FIT, cold start   [{CMD.format("designs")}]')
    veh, _ = real_setup()
    for label, cfg in designs():
        rows = [metrics(trip(n), run_trip(n, veh, cfg)) for n in FIT]
        rm = np.array([r['rmse'] for r in rows])
        cv = np.array([r['cov'] for r in rows])
        dev = max(abs(r['eend'] - r['e0']) for r in rows)
        print(
            f'  {label}\n     RMSE <= 2 pt {np.sum(rm <= 2)}/{len(rows)} (median '
            f'{np.median(rm):.2f}, worst {rm.max():.2f}); max|err| after 2 min <= 4 pt '
            f'{sum(r["maxe"] <= 4 for r in rows)}; 3 sigma >= 90 % on {np.sum(cv >= 90)} '
            f'(median {np.median(cv):.0f} %); band median '
            f'+-{np.median([r["band"] for r in rows]):.2f} pt; '
            f'NEES median {np.median([r["nees"] for r in rows]):.2f}; smoothness worst '
            f'{max(r["smooth"] for r in rows):.2f} pt; largest drift first->last error '
            f'{dev:.2f} pt'
        )


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        '--part',
        default='all',
        choices=('sim', 'range', 'real', 'chains', 'replay', 'identify', 'designs', 'all'),
    )
    args = ap.parse_args()
    t0 = time.time()
    parts = {
        'sim': part_sim,
        'range': part_range,
        'identify': part_identify,
        'real': part_real,
        'chains': part_chains,
        'replay': part_replay,
        'designs': part_designs,
    }
    for name, fn in parts.items():
        if args.part in (name, 'all'):
            fn()
    print(f'({time.time() - t0:.0f} s)')


if __name__ == '__main__':
    main()
