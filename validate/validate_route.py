#!/usr/bin/env python3
"""Accuracy of route plans, their synthetic speed profile and the arrival estimate
(core/route.py, core/arrival.py, ``bev forecast --route plan``, arrival_node).

    PYTHONPATH=bev_energy_model python validate/validate_route.py \\
        [--part magnitudes|profile|real|sim|all] [--data DIR] [--drives N]

(all = magnitudes, profile, real, sim: what ``make validate`` runs)

magnitudes: the typical magnitudes of the profile (core.route.ProfileConfig) measured on the FIT
        trips: the RMS acceleration / deceleration per speed band, the median speed dip, the
        kinetic energy cycled per metre by mean speed, the mean wait per stop; printed beside
        the configured values.
profile: the price of not knowing the driver: the synthetic profile of each trip's plan
        (``bev route from-trip``, 500 m) against the real trace of the same segments, through the
        same model (the TUM car, no aux: the energy of driving), for the whole trip and for the
        rest after 20/40/60 % of it; FIT and HELD-OUT apart; the plan-to-profile 1 sigma the
        bounds carry vs the distance left (ProfileConfig.plan_rel_std_at, fitted here by
        maximum likelihood on the FIT trips' remainders and on routes concatenated from the FIT
        trips' traces) and the segment-length sensitivity.
real:   ``bev forecast TRIP --route plan`` against the measured energy from the 20/40/60 %
        checkpoint to the end (integral of V*I) and the log's SoC [%] at the last sample, side by
        side with ``--route actual`` (the trace) and the plan mode open loop; the arrival SOC
        starts from the BMS's reported SoC at the checkpoint (core.forecast "SOC basis"); the
        EKF-basis column starts it from the SOC EKF's estimate instead (what the EKF's distance
        from the BMS at the checkpoint would cost).  FIT and HELD-OUT apart; the issue's targets
        on the held-out ones.  (The simulated drives of --part sim have no BMS: their arrival
        SOC starts from the EKF's.)
sim:    N drives (default 200) with randomised truth vehicles (rolling, aero, mass and unlogged
        aux drawn from the calibration's prior spreads: 20 %, 15 %, 10 %, 500 W) along routes of
        the FIT trips' real speed traces (40-80 km, 5 Hz) with hills seen through a noisy GPS
        height, a truth pack with R0 x1.2 and voltage noise (current-sensor bias: --current-bias-a,
        default 0), started so that the true arrival SOC is within
        +-4 points of the minimum; at 40 % of the route the plan-mode arrival estimate gives the
        probability of arriving above the minimum: reliability table in deciles, Brier score,
        truth inside the 90 % SOC bounds.

Fit set (declared, the same as validate_forecast.py): the odd-numbered trips A01 ... A15 without
A13, and B03, B05, B11, B13, B21.  Everything fitted for the route part - the profile's
magnitudes and plan_rel_std - was fitted on those trips only; held-out: every other shared trip.
The calibration, HVAC belief and error terms the forecast carries are validate_forecast.py's
(fitted on the same fit set).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from statistics import NormalDist
import sys
import time
from typing import Dict, List

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'bev_energy_model'))
sys.path.insert(0, str(REPO / 'validate'))

import validate_forecast as vf  # noqa: E402

from bev_energy_model.core import simulate  # noqa: E402
from bev_energy_model.core.ekf import EkfConfig  # noqa: E402
from bev_energy_model.core.forecast import (  # noqa: E402
    ForecastConfig,
    TripData,
    checkpoint_indices,
    forecast_trip,
    measured_energy_after_wh,
)
from bev_energy_model.core.pack import PackTruthParams, run_pack  # noqa: E402
from bev_energy_model.core.route import (  # noqa: E402
    ProfileConfig,
    plan_from_trace,
    speed_profile,
)
from bev_energy_model.core.tum import condition_grade  # noqa: E402

CMD = 'PYTHONPATH=bev_energy_model python validate/validate_route.py --part {}'
FIT, EXCLUDED, MIN_KM = vf.FIT, vf.EXCLUDED, vf.MIN_KM
FRACTIONS = (0.2, 0.4, 0.6)
SEGMENT_M = 500.0
TARGETS = dict(
    energy_median_pct=5.0, energy_worst_pct=12.0, soc_median_pt=1.0, soc_worst_pt=2.5, cover=0.8
)
BANDS = (0.5, 5.0, 10.0, 15.0, 20.0, 25.0, 40.0)
DIP_EDGES = (0.0, 5.0, 8.0, 11.0, 14.0, 17.0, 20.0, 25.0, 40.0)  # peak speed [m/s]


def group(name: str) -> str:
    return vf.group(name)


def _drive_energy_wh(veh, t, v, g) -> float:
    r = simulate(veh, t, v, grade_rad=g, aux_power_w=0.0, soc0=0.8)
    return float(np.dot(r.battery_power_w, r.dt_s)) / 3600.0


def _stop_waits(t, v, stop=0.5, go=2.0):
    """The time below ``stop`` of each stop as plan_from_trace counts them (the speed falls
    below ``stop`` after having exceeded ``go``; the car moves on afterwards)."""
    out, moving, k0 = [], False, None
    for k, x in enumerate(np.asarray(v).tolist()):
        if not moving and x > go:
            moving = True
            if k0 is not None:
                seg = slice(k0, k)
                out.append(float(np.sum(np.diff(t)[seg][np.asarray(v)[seg] < stop])))
                k0 = None
        elif moving and x < stop:
            moving = False
            k0 = k
    return out


# ------------------------------------------------------------------------------------------
def part_magnitudes(trips: Dict[str, TripData]) -> None:
    print(f'== typical magnitudes of the profile, FIT trips   [{CMD.format("magnitudes")}]')
    cfg = ProfileConfig()
    A, V = [], []
    dips: Dict[int, list] = {}
    waits = []
    seg_v, seg_pke, seg_l = [], [], []
    for name, tr in trips.items():
        if group(name) != 'fit':
            continue
        t, v = tr.time_s, tr.speed_mps
        k = 10
        A.append((v[2 * k :] - v[: -2 * k]) / (t[2 * k :] - t[: -2 * k]))
        V.append(v[k:-k])
        waits += _stop_waits(t, v)
        # speed dips of >= 1 m/s that do not reach standstill (zig-zag extrema)
        mode, hi, lo, ext = 'up', v[0], v[0], []
        for x in v.tolist():
            if mode == 'up':
                hi = max(hi, x)
                if hi - x >= 1.0:
                    ext.append(('max', hi))
                    mode, lo = 'down', x
            else:
                lo = min(lo, x)
                if x - lo >= 1.0:
                    ext.append(('min', lo))
                    mode, hi = 'up', x
        for (ka, va), (kb, vb) in zip(ext, ext[1:]):
            if ka == 'max' and kb == 'min' and vb > 0.5:
                b = min(int(np.searchsorted(DIP_EDGES, va, side='right')) - 1, len(DIP_EDGES) - 2)
                dips.setdefault(b, []).append(va - vb)
        plan = plan_from_trace(t, v, tr.grade_rad, SEGMENT_M)
        b = plan.boundaries_m()
        d = tr.distance_m
        inc = np.maximum(np.diff(v**2) / 2.0, 0.0)
        j = np.clip(np.searchsorted(b, 0.5 * (d[1:] + d[:-1]), side='right') - 1, 0, len(plan) - 1)
        pk = np.bincount(j, weights=inc, minlength=len(plan))
        for i, s in enumerate(plan.segments):
            seg_v.append(s.speed_mps)
            seg_pke.append(pk[i])
            seg_l.append(s.length_m)
    A, V = np.concatenate(A), np.concatenate(V)
    print('  acceleration by speed band (2-s differences; RMS over the samples beyond 0.15 m/s^2)')
    print(f'  {"band m/s":>10} {"accel RMS":>9} {"decel RMS":>9} {"median acc/dec":>15}  config')
    for lo, hi in zip(BANDS, BANDS[1:]):
        m = (V >= lo) & (V < hi)
        ap, an = A[m & (A > 0.15)], -A[m & (A < -0.15)]
        mid = 0.5 * (lo + hi)
        print(
            f'  {lo:4.1f}-{hi:4.1f} {np.sqrt(np.mean(ap**2)):9.2f} {np.sqrt(np.mean(an**2)):9.2f} '
            f'{np.median(ap):7.2f}/{np.median(an):.2f}   '
            f'{np.interp(mid, cfg.accel_speed_mps, cfg.accel_mps2):.2f}/'
            f'{np.interp(mid, cfg.decel_speed_mps, cfg.decel_mps2):.2f}'
        )
    print('  speed dips (max -> min >= 1 m/s, not to standstill): median depth by peak speed')
    for k in sorted(dips):
        lo, hi = DIP_EDGES[k], DIP_EDGES[k + 1]
        conf = float(np.interp(0.5 * (lo + hi), cfg.dip_speed_mps, cfg.dip_depth_mps))
        print(
            f'    peak {lo:4.1f}-{hi:4.1f} m/s: n {len(dips[k]):3d} median '
            f'{np.median(dips[k]):.2f} m/s  (config at the band centre: {conf:.2f})'
        )
    # kinetic energy cycled per metre vs the segment's mean speed: weighted least squares on
    # hat functions at the configured knots
    x = np.asarray(seg_v)
    y = np.asarray(seg_pke) / np.asarray(seg_l)
    w = np.asarray(seg_l)
    knots = np.asarray(cfg.fluct_speed_mps)
    H = np.stack([np.interp(x, knots, np.eye(knots.size)[i]) for i in range(knots.size)], 1)
    sw = np.sqrt(w)
    coef, *_ = np.linalg.lstsq(H * sw[:, None], y * sw, rcond=None)
    print(
        '  kinetic energy cycled per metre [m/s^2] at mean speeds '
        + ', '.join(f'{k:.0f}' for k in knots)
        + ' m/s: fitted '
        + ', '.join(f'{c:.3f}' for c in coef)
        + '; config '
        + ', '.join(f'{c:.3f}' for c in cfg.fluct_pke_mps2)
    )
    print(
        f'  wait per stop: mean {np.mean(waits):.1f} s, median {np.median(waits):.1f} s over '
        f'{len(waits)} stops; config stop_duration_s {cfg.stop_duration_s:.1f} s'
    )
    print()


# ------------------------------------------------------------------------------------------
def _price(veh, tr: TripData, k: int, cfg: ProfileConfig, seg_m=SEGMENT_M) -> Dict[str, float]:
    t, v, g = tr.time_s[k:], tr.speed_mps[k:], tr.grade_rad[k:]
    plan = plan_from_trace(t, v, g, seg_m)
    pr = speed_profile(plan, float(v[0]), cfg)
    et = _drive_energy_wh(veh, t, v, g)
    ep = _drive_energy_wh(veh, pr.time_s, pr.speed_mps, pr.grade_rad)
    return dict(
        trace_wh=et,
        profile_wh=ep,
        pct=100.0 * (ep / et - 1.0),
        time_pct=100.0 * (pr.time_s[-1] / (t[-1] - t[0]) - 1.0),
        segments=len(plan),
    )


def part_profile(trips: Dict[str, TripData]) -> Dict:
    print(f'== the price of not knowing the driver   [{CMD.format("profile")}]')
    print(
        '   synthetic profile of the plan (500 m segments) vs the real trace of the same '
        'segments, the same model (TUM car, no aux): energy of driving, profile - trace'
    )
    veh = vf.vehicle()
    cfg = ProfileConfig()
    rows = []
    hdr = (
        f'{"trip":<8} {"set":<4} {"km":>5} {"trace Wh":>8} {"whole %":>8} {"time %":>7} '
        + ' '.join(f'{"rest@" + format(f, ".0%"):>8}' for f in FRACTIONS)
    )
    print(hdr)
    print('-' * len(hdr))
    for name, tr in trips.items():
        km = tr.distance_m[-1] / 1000.0
        if name in EXCLUDED or km < MIN_KM:
            continue
        whole = _price(veh, tr, 0, cfg)
        rest = [_price(veh, tr, k, cfg) for k in checkpoint_indices(tr.distance_m, FRACTIONS)]
        rows.append((name, group(name), km, whole, rest))
        print(
            f'{name:<8} {group(name):<4} {km:5.1f} {whole["trace_wh"]:8.0f} {whole["pct"]:+8.1f} '
            f'{whole["time_pct"]:+7.1f} ' + ' '.join(f'{r["pct"]:+8.1f}' for r in rest)
        )
    out = {}
    for g in ('fit', 'held'):
        rs = [r for r in rows if r[1] == g]
        w = np.array([r[3]['pct'] for r in rs])
        re = np.array([x['pct'] for r in rs for x in r[4]])
        out[g] = dict(
            whole_mean=float(w.mean()),
            whole_median=float(np.median(w)),
            whole_std=float(w.std()),
            whole_worst=float(np.max(np.abs(w))),
            rest_mean=float(re.mean()),
            rest_rms=float(np.sqrt(np.mean(re**2))),
            rest_worst=float(np.max(np.abs(re))),
        )
        s = out[g]
        print(
            f'  {g:<4} n={len(rs):2d}  whole trip: mean {s["whole_mean"]:+.1f} %, median '
            f'{s["whole_median"]:+.1f} %, std {s["whole_std"]:.1f} %, worst '
            f'{s["whole_worst"]:.1f} %;  the rest after 20/40/60 %: mean {s["rest_mean"]:+.1f} '
            f'%, RMS {s["rest_rms"]:.1f} %, worst {s["rest_worst"]:.1f} %'
        )
    fit_plan_price(trips, veh, cfg)
    for seg in (250.0, 1000.0):
        ps = {g: [] for g in ('fit', 'held')}
        for name, g, _, _, _ in rows:
            ps[g].append(_price(veh, trips[name], 0, cfg, seg)['pct'])
        print(
            f'  segments of {seg:.0f} m, whole trip: '
            + '; '.join(
                f'{g} mean {np.mean(v):+.1f} % std {np.std(v):.1f} % worst '
                f'{np.max(np.abs(v)):.1f} %'
                for g, v in ps.items()
            )
        )
    print()
    return out


def fit_plan_price(trips: Dict[str, TripData], veh, cfg: ProfileConfig, routes: int = 40):
    """The plan-to-profile 1 sigma vs the distance left, by maximum likelihood on the FIT trips'
    remainders (after 0, 20, 40, 60, 80 %; >= 2 km) and on ``routes`` routes of 20-120 km
    concatenated from the FIT trips' traces (10 Hz): sigma(D)^2 = floor^2 + local^2 x L0 /
    max(D, D_min), L0 = ProfileConfig.plan_ref_length_m, D_min = plan_min_length_m."""
    from scipy.optimize import minimize

    pts = []
    for name, tr in trips.items():
        if group(name) != 'fit' or tr.distance_m[-1] / 1000.0 < MIN_KM:
            continue
        for f in (0.0, 0.2, 0.4, 0.6, 0.8):
            k = 0 if f == 0 else checkpoint_indices(tr.distance_m, [f])[0]
            d = float(tr.distance_m[-1] - tr.distance_m[k])
            if d >= 2000.0:
                pts.append((d, _price(veh, tr, k, cfg)['pct'] / 100.0))
    rng = np.random.default_rng(7)
    pool = [tr for name, tr in trips.items() if group(name) == 'fit' and len(tr) > 100]
    for _ in range(routes):
        t, v, g = _sim_route(pool, rng, 10.0, (20.0, 120.0))
        z = np.zeros(t.size)
        tr = TripData('route', t, v, g, z, z, z, z, z, z, z)
        for f in (0.0, 0.4):
            k = 0 if f == 0 else checkpoint_indices(tr.distance_m, [f])[0]
            pts.append(
                (float(tr.distance_m[-1] - tr.distance_m[k]), _price(veh, tr, k, cfg)['pct'] / 100)
            )
    D = np.array([p[0] for p in pts])
    r = np.array([p[1] for p in pts])
    L0, dmin = cfg.plan_ref_length_m, cfg.plan_min_length_m

    def nll(x):
        a, b = np.exp(x)
        s2 = a * a + b * b * L0 / np.maximum(D, dmin)
        return float(np.sum(np.log(s2) + r * r / s2))

    a, b = np.exp(minimize(nll, np.log([0.01, 0.04]), method='Nelder-Mead').x)
    print('  price vs the distance left (FIT remainders and routes of FIT traces, RMS [%]):')
    for lo, hi in ((2, 8), (8, 15), (15, 30), (30, 60), (60, 130)):
        m = (D >= lo * 1e3) & (D < hi * 1e3)
        if m.any():
            print(
                f'    {lo:3d}-{hi:3d} km: n {int(m.sum()):3d} mean {100 * r[m].mean():+.2f} RMS '
                f'{100 * np.sqrt(np.mean(r[m] ** 2)):.2f}   (bounds carry '
                f'{100 * cfg.plan_rel_std_at(float(np.median(D[m]))):.2f})'
            )
    print(
        f'  maximum likelihood: floor {100 * a:.2f} %, {100 * b:.2f} % at {L0 / 1000:.0f} km '
        f'falling as 1/sqrt(D); ProfileConfig: floor 0, plan_rel_std {100 * cfg.plan_rel_std:.2f}'
        ' %'
    )
    return a, b


# ------------------------------------------------------------------------------------------
def evaluate_real(trips: Dict[str, TripData], fractions=FRACTIONS) -> List[dict]:
    veh = vf.vehicle()
    rows = []
    for name, tr in trips.items():
        km = tr.distance_m[-1] / 1000.0
        if name in EXCLUDED or km < MIN_KM:
            continue
        plan = forecast_trip(veh, tr, fractions, route='plan', segment_m=SEGMENT_M)
        act = forecast_trip(veh, tr, fractions, route='actual')
        ol = forecast_trip(veh, tr, fractions, calibrate=False, route='plan', segment_m=SEGMENT_M)
        valid = np.flatnonzero(np.isfinite(tr.bms_soc))
        bms_end = float(tr.bms_soc[valid[-1]])
        for p, a, o in zip(plan.checkpoints, act.checkpoints, ol.checkpoints):
            k = p.index
            m = measured_energy_after_wh(tr, k)
            kb = valid[valid <= k]
            bms_k = float(tr.bms_soc[kb[-1]]) if kb.size else float('nan')
            drop = p.soc_at_checkpoint - p.predicted_end_soc
            rows.append(
                dict(
                    trip=name,
                    group=group(name),
                    km=km,
                    fraction=p.fraction,
                    meas_wh=m,
                    plan_pct=100.0 * (p.predicted_energy_wh / m - 1.0),
                    trace_pct=100.0 * (a.predicted_energy_wh / m - 1.0),
                    open_pct=100.0 * (o.predicted_energy_wh / m - 1.0),
                    lo=p.predicted_energy_lower_wh,
                    hi=p.predicted_energy_upper_wh,
                    inside=p.predicted_energy_lower_wh <= m <= p.predicted_energy_upper_wh,
                    soc_pt=100.0 * (p.predicted_end_soc - bms_end),
                    soc_trace_pt=100.0 * (a.predicted_end_soc - bms_end),
                    soc_inside=p.predicted_end_soc_lower <= bms_end <= p.predicted_end_soc_upper,
                    ekf_basis_pt=100.0 * (p.ekf_soc_at_checkpoint - drop - bms_end),
                    ekf_pt=100.0 * (p.ekf_soc_at_checkpoint - bms_k),
                    bms_basis=p.soc_basis == 'bms',
                )
            )
    return rows


def _mw(x):
    a = np.abs(np.asarray(x, dtype=float))
    return float(np.median(a)), float(np.max(a))


def part_real(trips: Dict[str, TripData]) -> Dict:
    print(f'== arrival along the plan on the TUM trips (>= {MIN_KM} km)   [{CMD.format("real")}]')
    print(
        f'   FIT: {", ".join(FIT)}; every other shared trip is HELD-OUT '
        f'({", ".join(f"{k}: {v}" for k, v in EXCLUDED.items())})'
    )
    t0 = time.perf_counter()
    rows = evaluate_real(trips)
    out = {}
    for f in FRACTIONS:
        rs = [r for r in rows if r['fraction'] == f]
        print(
            f'-- checkpoint {f:.0%}: energy from there to the end (plan = bev forecast --route '
            'plan, trace = --route actual, open = plan mode without calibration); arrival SOC '
            "vs the log's SoC at the last sample"
        )
        hdr = (
            f'{"trip":<8} {"set":<4} {"km":>5} {"meas Wh":>7} {"plan %":>7} '
            f'{"90 % bounds Wh":>15} {"in":>3} {"trace %":>7} {"open %":>7} '
            f'{"SOC plan pt":>11} {"SOC trace":>9} {"in":>3} {"EKF-basis":>9} {"ekf-bms pt":>10}'
        )
        print(hdr)
        print('-' * len(hdr))
        for r in rs:
            print(
                f'{r["trip"]:<8} {r["group"]:<4} {r["km"]:5.1f} {r["meas_wh"]:7.0f} '
                f'{r["plan_pct"]:+7.1f} [{r["lo"]:6.0f},{r["hi"]:6.0f}] '
                f'{"y" if r["inside"] else "N":>3} {r["trace_pct"]:+7.1f} {r["open_pct"]:+7.1f} '
                f'{r["soc_pt"]:+11.2f} {r["soc_trace_pt"]:+9.2f} '
                f'{"y" if r["soc_inside"] else "N":>3} {r["ekf_basis_pt"]:+9.2f} '
                f'{r["ekf_pt"]:+10.2f}'
            )
        out[f] = {}
        for g in ('fit', 'held'):
            gs = [r for r in rs if r['group'] == g]
            st = dict(
                n=len(gs),
                plan=_mw([r['plan_pct'] for r in gs]),
                trace=_mw([r['trace_pct'] for r in gs]),
                open=_mw([r['open_pct'] for r in gs]),
                cover=float(np.mean([r['inside'] for r in gs])),
                soc_cover=float(np.mean([r['soc_inside'] for r in gs])),
                soc=_mw([r['soc_pt'] for r in gs]),
                soc_trace=_mw([r['soc_trace_pt'] for r in gs]),
                ekf_basis=_mw([r['ekf_basis_pt'] for r in gs]),
                bms_basis=sum(r['bms_basis'] for r in gs),
                ekf=_mw([r['ekf_pt'] for r in gs]),
                bias=float(np.median([r['plan_pct'] for r in gs])),
            )
            out[f][g] = st
            soc_m, soc_w = st['soc']
            print(
                f'  {g:<4} n={st["n"]:2d}  |energy err| median/worst: plan {st["plan"][0]:5.2f}/'
                f'{st["plan"][1]:5.1f} %  trace {st["trace"][0]:5.2f}/{st["trace"][1]:5.1f} %  '
                f'plan open loop {st["open"][0]:5.2f}/{st["open"][1]:5.1f} %  (plan bias '
                f'{st["bias"]:+.1f} %); inside 90 % bounds {100 * st["cover"]:.0f} %'
            )
            print(
                f'       |arrival SOC err| median/worst: plan {soc_m:.2f}/{soc_w:.2f} pt, '
                f'trace {st["soc_trace"][0]:.2f}/{st["soc_trace"][1]:.2f} pt; BMS SoC at the '
                f'end inside the 90 % SOC bounds {100 * st["soc_cover"]:.0f} % (start: the BMS '
                f'SoC on {st["bms_basis"]} of {st["n"]} trips); plan started from the EKF SOC '
                f'instead: {st["ekf_basis"][0]:.2f}/{st["ekf_basis"][1]:.2f} pt (EKF SOC at the '
                f'checkpoint off the BMS by {st["ekf"][0]:.2f}/{st["ekf"][1]:.2f} pt)'
            )
        print()
    print('targets (issue 14), plan mode at the 40 % checkpoint:')
    for g in ('held', 'fit'):
        s = out[0.4][g]
        label = 'HELD-OUT' if g == 'held' else 'fit (in-sample, for reference)'
        items = [
            ('energy median', s['plan'][0], TARGETS['energy_median_pct'], '%'),
            ('energy worst', s['plan'][1], TARGETS['energy_worst_pct'], '%'),
            ('arrival SOC median', s['soc'][0], TARGETS['soc_median_pt'], 'pt'),
            ('arrival SOC worst', s['soc'][1], TARGETS['soc_worst_pt'], 'pt'),
        ]
        print(f'  {label}:')
        for what, val, lim, unit in items:
            print(
                f'    {what:<19} {val:6.2f} {unit} (target <= {lim}) '
                f'{"met" if val <= lim else "NOT met"}'
            )
        ok = s['cover'] >= TARGETS['cover']
        print(
            f'    inside 90 % bounds  {100 * s["cover"]:6.0f} %  (target >= '
            f'{100 * TARGETS["cover"]:.0f} %) {"met" if ok else "NOT met"}'
        )
    print(f'  ({time.perf_counter() - t0:.1f} s)')
    print()
    return out


# ------------------------------------------------------------------------------------------
SIM_ROUTE_KM = (40.0, 80.0)
SIM_RATE_HZ = 5.0  # (1 Hz windows cost the calibration ~5 % of energy; 5 Hz = 10 Hz here)
SIM_EDGE_PT = 4.0
#: the truth pack's current-sensor bias [A]: 0 here.  A bias is learned by the calibration as an
#: unlogged draw (the measured V*I holds it) which the true charge does not lose: with 0.5 A the
#: arrival SOC came out 0.6 pt pessimistic on average (z RMS 1.04, Brier 0.083 over 200 drives)
SIM_CURRENT_BIAS_A = 0.0


def _sim_route(pool: List[TripData], rng, rate_hz=SIM_RATE_HZ, km=None):
    """Fit trips' speed traces (and their conditioned grades as the true road) in random order
    until the route is ``km`` (default SIM_ROUTE_KM) long; resampled to ``rate_hz``.  Each trace
    from its first to its last standstill, so that no seam jumps in speed (some logs start or
    end moving: TripA05 starts at 4.0 m/s, TripA15 and TripB13 end at 4.3 and 20.2 m/s - a jump
    the model refuses as an acceleration beyond its input limit)."""
    goal = rng.uniform(*(km or SIM_ROUTE_KM)) * 1000.0
    ts, vs, gs, t0, dist = [], [], [], 0.0, 0.0
    pool = [tr for tr in pool if np.count_nonzero(tr.speed_mps < 0.5) >= 2]
    if not pool:
        raise ValueError('no trace with two standstills to build a route from')
    order = rng.permutation(len(pool))
    i = 0
    while dist < goal:
        tr = pool[order[i % len(order)]]
        i += 1
        step = max(int(round(1.0 / rate_hz / np.median(np.diff(tr.time_s)))), 1)
        still = np.flatnonzero(tr.speed_mps < 0.5)
        sel = slice(still[0], still[-1] + 1, step)
        t = tr.time_s[sel]
        ts.append(t - t[0] + t0)
        vs.append(tr.speed_mps[sel])
        gs.append(tr.grade_rad[sel])
        t0 = ts[-1][-1] + 1.0 / rate_hz
        d = tr.distance_m[sel]
        dist += float(d[-1] - d[0])
    return np.concatenate(ts), np.concatenate(vs), np.concatenate(gs)


def sim_drives(
    trips: Dict[str, TripData], n: int, seed: int = 14, bias_a: float = SIM_CURRENT_BIAS_A
) -> List[dict]:
    from bev_energy_model.core.calibration import CalibrationConfig, calibrated_vehicle

    rng = np.random.default_rng(seed)
    pool = [tr for name, tr in trips.items() if group(name) == 'fit' and len(tr) > 100]
    base = vf.vehicle()
    cc = CalibrationConfig()
    # the simulated world: an exact model structure, no HVAC, road load and aux constant along
    # the drive - the bounds' terms for those are off; what remains is the calibration's
    # covariance now, the SOC estimate's variance, the GPS height error and the plan price
    cfg = ForecastConfig(
        ekf=EkfConfig(voltage_noise_std_v=0.5),
        model_rel_std=0.0,
        hvac_std_w=0.0,
        drift_ahead=False,
    )
    min_soc = float(base.soc_min)
    base_aux = cfg.base_load_w
    out = []
    for i in range(n):
        t, v, g_true = _sim_route(pool, rng)
        d = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
        h_true = np.concatenate([[0.0], np.cumsum(np.sin(g_true[1:]) * np.diff(d))])
        h_gps = np.round(h_true + vf._gps_error(d, 5.0, 700.0, int(rng.integers(1 << 30))))
        g_gps = condition_grade(t, v, h_gps)
        k_r = float(np.clip(rng.normal(1.0, cc.rolling_prior_std), 0.6, 1.6))
        k_a = float(np.clip(rng.normal(1.0, cc.aero_prior_std), 0.6, 1.5))
        k_m = float(np.clip(rng.normal(1.0, cc.mass_prior_std), 0.8, 1.25))
        aux_off = float(np.clip(rng.normal(0.0, cc.aux_prior_std_w), -base_aux, 2000.0))
        truth = calibrated_vehicle(base, k_r, k_a, k_m)
        r = simulate(truth, t, v, grade_rad=g_true, aux_power_w=base_aux + aux_off, soc0=0.9)
        params = dict(voltage_noise_std_v=0.5, current_bias_a=bias_a, r0_scale=1.2)
        want = min_soc + rng.uniform(-SIM_EDGE_PT, SIM_EDGE_PT) / 100.0
        # start where the drive ends near the minimum: a first guess at the low-SOC voltage,
        # then one secant step (the drop grows as the OCV falls)
        e_wh = float(np.dot(r.battery_power_w, r.dt_s)) / 3600.0
        soc0 = min(want + e_wh / (base.capacity_ah * 345.0), 1.0)
        for _ in range(2):
            pk = run_pack(
                base, PackTruthParams(soc0=soc0, seed=i + 1, **params), t, r.battery_power_w
            )
            soc0 = min(soc0 + want - float(pk['soc'][-1]), 1.0)
        pm = pk['measured_voltage_v'] * pk['measured_current_a']
        td = TripData(
            name=f'sim{i}',
            time_s=t,
            speed_mps=v,
            grade_rad=g_gps,
            aux_power_w=np.full(t.size, base_aux),
            hvac_power_w=np.zeros(t.size),
            pack_voltage_v=pk['measured_voltage_v'],
            pack_current_a=pk['measured_current_a'],
            battery_temperature_c=np.full(t.size, 25.0),
            ambient_temperature_c=np.full(t.size, cfg.hvac.setpoint_c),
            bms_soc=np.full(t.size, np.nan),  # no BMS: the end SOC starts from the EKF's
        )
        c = forecast_trip(base, td, [0.4], config=cfg, route='plan').checkpoints[0]
        zq = NormalDist().inv_cdf(0.5 * (1.0 + cfg.confidence))
        sd = (c.predicted_end_soc_upper - c.predicted_end_soc_lower) / (2.0 * zq)
        # = ArrivalEstimator's probability_arrival (the same normal law of the SOC on arrival)
        p_arr = 1.0 - NormalDist().cdf((min_soc - c.predicted_end_soc) / max(sd, 1e-9))
        end = float(pk['soc'][-1])
        e_true = float(
            np.sum(0.5 * (pm[c.index + 1 :] + pm[c.index : -1]) * np.diff(t[c.index :]))
        )
        out.append(
            dict(
                energy_pct=100.0 * (c.predicted_energy_wh / (e_true / 3600.0) - 1.0),
                km=d[-1] / 1000.0,
                truth=(k_r, k_a, k_m, aux_off),
                p=p_arr,
                arrived=end >= min_soc,
                end=end,
                pred=c.predicted_end_soc,
                sd=sd,
                inside=c.predicted_end_soc_lower <= end <= c.predicted_end_soc_upper,
                soc_k=c.soc_at_checkpoint,
                soc_k_true=float(pk['soc'][c.index]),
            )
        )
    return out


def part_sim(trips: Dict[str, TripData], n: int = 200, bias_a: float = SIM_CURRENT_BIAS_A) -> Dict:
    print(f'== probability of arriving, simulation ({n} drives)   [{CMD.format("sim")}]')
    km = f'{SIM_ROUTE_KM[0]:.0f}-{SIM_ROUTE_KM[1]:.0f} km at {SIM_RATE_HZ:.0f} Hz'
    print(
        '   truth vehicles: rolling x N(1, 0.2), C_d A x N(1, 0.15), mass x N(1, 0.1), unlogged '
        f'aux N(0, 500 W) (clipped); routes of FIT-trip speed traces, {km}, hills through a '
        f'5-m GPS height error; truth pack R0 x1.2, 0.5 V noise, {bias_a} A current bias; '
        'true arrival SOC '
        f'within +-{SIM_EDGE_PT:.0f} pt of the minimum; estimate at 40 % of the route (plan)'
    )
    t0 = time.perf_counter()
    rows = sim_drives(trips, n, bias_a=bias_a)
    p = np.array([r['p'] for r in rows])
    y = np.array([r['arrived'] for r in rows], dtype=float)
    brier = float(np.mean((p - y) ** 2))
    base_rate = float(y.mean())
    ref = float(np.mean((base_rate - y) ** 2))
    print(f'  {"predicted P":>12} {"drives":>6} {"mean P":>7} {"arrived":>8}')
    table = []
    for lo in np.arange(0.0, 1.0, 0.1):
        m = (p >= lo) & (p < lo + 0.1 if lo < 0.9 else p <= 1.0)
        if m.any():
            table.append((lo, int(m.sum()), float(p[m].mean()), float(y[m].mean())))
            print(
                f'  {lo:4.1f} - {lo + 0.1:3.1f} {int(m.sum()):6d} {p[m].mean():7.2f} '
                f'{y[m].mean():8.2f}'
            )
    err = np.array([r['pred'] - r['end'] for r in rows])
    z = err / np.array([r['sd'] for r in rows])
    ek = np.array([r['soc_k'] - r['soc_k_true'] for r in rows])
    ee = np.array([r['energy_pct'] for r in rows])
    print(
        f'  Brier score {brier:.3f} (always the base rate {base_rate:.2f}: {ref:.3f}); arrival '
        f'SOC error mean {100 * err.mean():+.2f} pt, RMS {100 * np.sqrt(np.mean(err**2)):.2f} pt,'
        f' z RMS {np.sqrt(np.mean(z**2)):.2f}; truth inside the 90 % bounds '
        f'{100 * np.mean([r["inside"] for r in rows]):.0f} %; EKF SOC at 40 % off by RMS '
        f'{100 * np.sqrt(np.mean(ek**2)):.2f} pt; energy to go vs the measured V*I: mean '
        f'{ee.mean():+.1f} %, |err| median {np.median(np.abs(ee)):.1f} %, worst '
        f'{np.max(np.abs(ee)):.1f} %'
    )
    print(f'  ({time.perf_counter() - t0:.1f} s)')
    print()
    return dict(brier=brier, table=table, inside=float(np.mean([r['inside'] for r in rows])))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument(
        '--part', default='all', choices=('magnitudes', 'profile', 'real', 'sim', 'all')
    )
    ap.add_argument('--data', type=Path, default=vf.DEFAULT_DATA)
    ap.add_argument('--drives', type=int, default=200)
    ap.add_argument(
        '--current-bias-a',
        type=float,
        default=SIM_CURRENT_BIAS_A,
        help='the sim truth pack current-sensor bias [A] (see SIM_CURRENT_BIAS_A)',
    )
    args = ap.parse_args(argv)
    if not args.data.is_dir():
        print(f'validate_route: no TUM data at {args.data} (expected ../shared/data/tum_i3)')
        return 2
    trips = vf.model_trips(args.data)  # as the model node takes them
    parts = ('magnitudes', 'profile', 'real', 'sim') if args.part == 'all' else (args.part,)
    if 'magnitudes' in parts:
        part_magnitudes(trips)
    if 'profile' in parts:
        part_profile(trips)
    if 'real' in parts:
        part_real(trips)
    if 'sim' in parts:
        part_sim(trips, args.drives, args.current_bias_a)
    return 0


if __name__ == '__main__':
    sys.exit(main())
