"""The report's numbers (:func:`summarize`), their Markdown (:func:`to_markdown`) and the
comparison table over many bags (:func:`comparison_rows`, :func:`comparison_markdown`).

Definitions (all from the bag alone):

* distance: trapezoidal integral of ``drive_sample.speed_mps`` over its stamps (the model's
  ``energy_totals.distance_m`` integrates the same way and is given beside it);
  duration: span of the drive-sample stamps.
* battery energy: the model's ``energy_totals.battery_energy_wh`` (last message); also
  sum(battery_power_w * dt_s) over ``powertrain_state``, the measured pack (trapezoidal V * I of
  the measured BatteryState, + = discharging) and the simulated truth pack
  (``pack/truth.power_w``).
* SOC error: each estimate minus the reference (``pack/truth`` for a simulated pack, else the
  BMS ``reference/bms_soc``) linearly interpolated to the estimate's stamp; RMSE over the
  estimates inside the reference's time span.  ``rmse_converged``: from the first estimate
  whose status is OK (the filter's own convergence flag) on.
* range error: only when the reference SOC reaches the range estimator's ``min_soc`` inside the
  bag; the true remaining distance at time t is then distance(t_empty) - distance(t).
* limit events: per bit of ``PowertrainState.limits`` (named as in core.model.LIMITS), steps with
  the bit set, events (steps where it turns on) and the time it was set [s].
"""

from __future__ import annotations

import math
from typing import Any, Dict, List, Optional

import numpy as np

from bev_energy_model.core.model.fields import LIMITS
from bev_energy_model.report.extract import (
    BagData,
    cumulative_trapz,
    first_finite,
    integrate_trapz,
    interp_at,
    last_finite,
)

SOC_STATUS_OK = 0

# energy breakdown (energy_totals field -> label), in the order of the balance
BREAKDOWN = (
    ('wheel_energy_wh', 'wheel (net mechanical)'),
    ('rotor_kinetic_energy_wh', 'rotor kinetic energy change'),
    ('gearbox_loss_wh', 'gearbox losses'),
    ('motor_loss_wh', 'motor and inverter losses'),
    ('battery_loss_wh', 'battery losses'),
    ('friction_brake_energy_wh', 'friction brakes'),
    ('aux_energy_wh', 'auxiliaries'),
)


def _f(x) -> Optional[float]:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def jsonable(obj):
    """numpy scalars/arrays -> Python; NaN/inf -> None (JSON has no NaN)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [jsonable(v) for v in obj.tolist()]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _f(obj)
    return obj


def drive_distance(data: BagData):
    """(t [s, absolute], cumulative distance [m]) from the drive samples, else from the model's
    speed; (None, None) without either."""
    for topic in ('drive_sample', 'powertrain_state'):
        s = data.get(topic)
        if s is not None:
            return s['t'], cumulative_trapz(s['t'], s['speed_mps'])
    return None, None


def soc_error(t_est, soc_est, t_ref, soc_ref, status=None) -> Optional[Dict[str, Any]]:
    """Error statistics of an SOC estimate against a reference (see the module doc)."""
    ref = interp_at(t_ref, soc_ref, t_est)
    err = np.asarray(soc_est, float) - ref
    ok = np.isfinite(err)
    if not ok.any():
        return None
    e = err[ok]
    out = {
        'rmse': float(np.sqrt(np.mean(e**2))),
        'max_abs': float(np.max(np.abs(e))),
        'mean': float(np.mean(e)),
        'final_abs': float(abs(e[-1])),
        'samples': int(ok.sum()),
    }
    if status is not None:
        good = np.flatnonzero(np.asarray(status) == SOC_STATUS_OK)
        if good.size:
            sel = ok.copy()
            sel[: good[0]] = False
            if sel.any():
                out['rmse_converged'] = float(np.sqrt(np.mean(err[sel] ** 2)))
                out['converged_after_s'] = float(t_est[good[0]] - t_est[0])
    return out


def limit_events(limits: np.ndarray, dt_s: np.ndarray) -> Dict[str, Any]:
    lim = np.asarray(limits, dtype=np.int64)
    dt = np.asarray(dt_s, float)
    by_bit = {}
    for lb in LIMITS:
        on = (lim & lb.bit) != 0
        rises = int(on[0]) + int(np.count_nonzero(on[1:] & ~on[:-1])) if on.size else 0
        by_bit[lb.name] = {
            'bit': lb.bit,
            'steps': int(on.sum()),
            'events': rises,
            'seconds': float(dt[on].sum()),
        }
    return {'steps_with_any': int(np.count_nonzero(lim)), 'steps': int(lim.size), 'by_bit': by_bit}


def range_truth(data: BagData, min_soc: float):
    """(t_empty [s, absolute], distance at t_empty [m]) when the reference SOC reaches min_soc
    inside the bag, else (None, reason)."""
    kind, ref = data.reference
    if ref is None:
        return None, 'no SOC reference in the bag (pack/truth or reference/bms_soc)'
    soc = ref['soc']
    below = np.flatnonzero(np.isfinite(soc) & (soc <= min_soc))
    t_d, d = drive_distance(data)
    if below.size == 0:
        end = last_finite(soc)
        return None, (
            f'the {"truth pack" if kind == "truth" else "BMS"} SOC did not reach the range '
            f"estimator's min SOC {min_soc:.3f} (it ends at {end:.3f}), so the true "
            f'remaining distance is unknown'
        )
    if t_d is None:
        return None, 'no drive samples to measure the distance driven'
    t_empty = float(ref['t'][below[0]])
    return t_empty, float(np.interp(t_empty, t_d, d))


#: the corrections the report states: (field, std field, label, unit)
CALIBRATION_VALUES = (
    ('rolling_factor', 'rolling_factor_std', 'rolling force factor', ''),
    ('aero_factor', 'aero_factor_std', 'C_d A factor', ''),
    ('mass_factor', 'mass_factor_std', 'mass factor', ''),
    ('aux_steady_w', 'aux_offset_std_w', 'unlogged aux draw, steady', 'W'),
    ('aux_offset_w', None, 'unlogged aux draw now (with the start-up part)', 'W'),
    ('rolling_cold_excess', None, 'cold-start excess of the rolling factor now', ''),
    ('height_error_m', 'height_error_std_m', 'GPS height error now', 'm'),
    (
        'consumption_wh_per_km',
        'consumption_std_wh_per_km',
        'calibrated reference consumption',
        'Wh/km',
    ),
)


def calibration_summary(mc: Dict[str, np.ndarray], t0: float) -> Dict[str, Any]:
    """The final corrections with their 1 sigma, and what they were learned over."""
    final = {}
    for f, sd, _, _ in CALIBRATION_VALUES:
        final[f] = {'value': _f(mc[f][-1]), 'std': _f(mc[sd][-1]) if sd else None}
    return {
        'windows': int(len(mc['t'])),
        'first_t_s': float(mc['t'][0] - t0),
        'last_t_s': float(mc['t'][-1] - t0),
        'distance_learned_km': float(mc['distance_learned_m'][-1]) / 1000.0,
        'rejected_windows': int(mc['rejected_windows'][-1]),
        'changes_detected': int(mc['changes_detected'][-1]),
        'noise_scale': _f(mc['noise_scale'][-1]),
        'final': final,
    }


#: ArrivalEstimate.status values (bev_msgs/msg/ArrivalEstimate.msg; the report imports no ROS)
ARRIVAL_STATUS = {
    0: 'ok',
    1: 'no_plan',
    2: 'waiting',
    3: 'arrived',
    4: 'plan_rejected',
    5: 'plan_behind',
    6: 'unreachable',
}
#: the fields of the last arrival estimate the summary states
ARRIVAL_LAST = (
    'progress_m',
    'plan_length_m',
    'distance_to_go_m',
    'energy_to_go_wh',
    'energy_to_go_lower_wh',
    'energy_to_go_upper_wh',
    'soc_now',
    'soc_at_arrival',
    'soc_at_arrival_lower',
    'soc_at_arrival_upper',
    'min_soc',
    'probability_arrival',
    'margin_m',
)


def arrival_summary(ae: Dict[str, np.ndarray], data: BagData) -> Dict[str, Any]:
    """The arrival estimates (arrival_estimate): how many, by status, the last one, and against
    the SOC reference at the end of the drive (truth pack or BMS: a check of the estimate when
    the plan ends where the drive ends)."""
    st = ae['status'].astype(int)
    last = {k: _f(ae[k][-1]) for k in ARRIVAL_LAST}
    out: Dict[str, Any] = {
        'estimates': int(len(ae['t'])),
        'by_status': {ARRIVAL_STATUS.get(k, str(k)): int(np.sum(st == k)) for k in np.unique(st)},
        'calibrated_fraction': float(np.mean(ae['calibrated'] > 0)),
        'last_t_s': float(ae['t'][-1] - data.t0),
        'last_status': ARRIVAL_STATUS.get(int(st[-1]), str(int(st[-1]))),
        'last': last,
    }
    kind, ref = data.reference
    ok = (st == 0) | (st == 3)
    if ref is not None and ok.any():
        fin = np.isfinite(ref['soc'])
        if fin.any():
            end = float(ref['soc'][fin][-1])
            pred = ae['soc_at_arrival'][ok]
            lo, hi = ae['soc_at_arrival_lower'][ok], ae['soc_at_arrival_upper'][ok]
            out['reference'] = {
                'kind': kind,
                'soc_end': end,
                'last_error': _f(pred[-1] - end),
                'rmse': _f(np.sqrt(np.mean((pred - end) ** 2))),
                'within_bounds_fraction': float(np.mean((lo <= end) & (end <= hi))),
            }
    return out


def summarize(data: BagData) -> Dict[str, Any]:
    s: Dict[str, Any] = {
        'bag': str(data.path),
        'name': data.name,
        'kind': (
            'simulated pack'
            if data.has('pack/truth')
            else 'real trip'
            if data.has('reference/bms_soc')
            else 'unknown'
        ),
        'topics': {k: int(len(v['t'])) for k, v in sorted(data.series.items())},
        'measured_topic': data.measured_topic,
        'missing': data.missing(),
        'notes': list(data.notes),
    }
    ds = data.get('drive_sample')
    ps = data.get('powertrain_state')
    et = data.get('energy_totals')
    ms = data.measured
    pt = data.get('pack/truth')
    se = data.get('soc_estimate')
    re = data.get('range_estimate')
    ref_kind, ref = data.reference

    # -- drive ------------------------------------------------------------------------------
    drive: Dict[str, Any] = {}
    base = ds if ds is not None else ps
    if base is not None:
        t = base['t']
        drive['duration_s'] = float(t[-1] - t[0])
        drive['distance_km'] = integrate_trapz(t, base['speed_mps']) / 1000.0
        drive['distance_source'] = 'drive_sample' if ds is not None else 'powertrain_state'
        drive['max_speed_kmh'] = float(np.nanmax(base['speed_mps']) * 3.6)
        drive['mean_speed_kmh'] = (
            drive['distance_km'] / (drive['duration_s'] / 3600.0)
            if drive['duration_s'] > 0
            else None
        )
        drive['samples'] = int(len(t))
    if ds is not None:
        g = np.tan(ds['grade_rad']) * 100.0
        drive['grade_min_pct'] = float(np.nanmin(g))
        drive['grade_max_pct'] = float(np.nanmax(g))
    if et is not None:
        drive['distance_model_km'] = float(et['distance_m'][-1]) / 1000.0
    s['drive'] = drive
    dist_km = drive.get('distance_km')

    # -- energy -----------------------------------------------------------------------------
    energy: Dict[str, Any] = {}

    def per_km(wh):
        return wh / dist_km if (wh is not None and dist_km and dist_km >= 0.1) else None

    if et is not None:
        energy['battery_energy_wh'] = float(et['battery_energy_wh'][-1])
        energy['battery_internal_energy_wh'] = float(et['battery_internal_energy_wh'][-1])
        energy['regen_recovered_wh'] = float(et['regen_energy_wh'][-1])
        energy['wh_per_km'] = per_km(energy['battery_energy_wh'])
        energy['wh_per_km_source'] = 'model (energy_totals)'
        bd = {k: float(et[k][-1]) for k, _ in BREAKDOWN}
        tot = energy['battery_internal_energy_wh']
        energy['breakdown_wh'] = bd
        energy['breakdown_pct_of_internal'] = (
            {k: 100.0 * v / tot for k, v in bd.items()} if abs(tot) > 1e-9 else None
        )
        energy['balance_residual_wh'] = tot - sum(bd.values())
    if ps is not None:
        e_int = float(np.sum(ps['battery_power_w'] * ps['dt_s'])) / 3600.0
        energy['battery_energy_integrated_wh'] = e_int
        pw = ps['wheel_power_w'] * ps['dt_s']
        energy['wheel_traction_wh'] = float(np.sum(pw[pw > 0])) / 3600.0
        energy['wheel_braking_wh'] = float(-np.sum(pw[pw < 0])) / 3600.0
        energy['friction_brake_integrated_wh'] = (
            float(np.sum(ps['friction_brake_power_w'] * ps['dt_s'])) / 3600.0
        )
        if 'wh_per_km' not in energy:
            energy['battery_energy_wh'] = e_int
            energy['wh_per_km'] = per_km(e_int)
            energy['wh_per_km_source'] = 'model (powertrain_state)'
    if ms is not None:
        p = ms['voltage_v'] * ms['current_a']
        ok = np.isfinite(p)
        e = integrate_trapz(ms['t'][ok], p[ok]) / 3600.0
        energy['measured_energy_wh'] = e
        energy['measured_wh_per_km'] = per_km(e)
        if 'wh_per_km' not in energy:
            energy['battery_energy_wh'] = e
            energy['wh_per_km'] = per_km(e)
            energy['wh_per_km_source'] = f'measured ({data.measured_topic})'
    if pt is not None:
        e = integrate_trapz(pt['t'], pt['power_w']) / 3600.0
        energy['truth_energy_wh'] = e
        energy['truth_wh_per_km'] = per_km(e)
    s['energy'] = energy

    # -- SOC --------------------------------------------------------------------------------
    soc: Dict[str, Any] = {}
    if ps is not None:
        soc['model'] = {'start': _f(ps['soc'][0]), 'end': _f(ps['soc'][-1])}
    if se is not None:
        soc['ekf'] = {
            'start': _f(se['soc'][0]),
            'end': _f(se['soc'][-1]),
            'end_3sigma': 3.0 * math.sqrt(max(float(se['soc_variance'][-1]), 0.0)),
        }
    if pt is not None:
        soc['truth'] = {'start': _f(pt['soc'][0]), 'end': _f(pt['soc'][-1])}
    bms = data.get('reference/bms_soc')
    if bms is not None:
        soc['bms'] = {'start': first_finite(bms['soc']), 'end': last_finite(bms['soc'])}
    for v in soc.values():
        if v.get('start') is not None and v.get('end') is not None:
            v['delta'] = v['end'] - v['start']
    s['soc'] = soc
    err: Dict[str, Any] = {'reference': ref_kind}
    if ref is not None:
        if se is not None:
            err['ekf'] = soc_error(se['t'], se['soc'], ref['t'], ref['soc'], se['status'])
            sig3 = 3.0 * np.sqrt(np.maximum(se['soc_variance'], 0.0))
            r = interp_at(ref['t'], ref['soc'], se['t'])
            ok = np.isfinite(r)
            if ok.any() and err['ekf'] is not None:
                err['ekf']['within_3sigma_fraction'] = float(
                    np.mean(np.abs(se['soc'][ok] - r[ok]) <= sig3[ok])
                )
        if ps is not None:
            err['model'] = soc_error(ps['t'], ps['soc'], ref['t'], ref['soc'])
    s['soc_error'] = err

    # -- range ------------------------------------------------------------------------------
    rng: Dict[str, Any] = {}
    if re is not None:

        def row(i):
            return {
                't_s': float(re['t'][i] - data.t0),
                'range_km': float(re['range_m'][i]) / 1000.0,
                'lower_km': float(re['range_lower_m'][i]) / 1000.0,
                'upper_km': float(re['range_upper_m'][i]) / 1000.0,
                'consumption_wh_per_km': float(re['consumption_wh_per_km'][i]),
            }

        rng['estimates'] = int(len(re['t']))
        rng['first'] = row(0)
        rng['last'] = row(-1)
        min_soc = float(re['min_soc'][-1])
        rng['min_soc'] = min_soc
        t_empty, d_or_reason = range_truth(data, min_soc)
        if t_empty is None:
            rng['truth_known'] = False
            rng['truth_reason'] = d_or_reason
        else:
            rng['truth_known'] = True
            t_d, d = drive_distance(data)
            sel = re['t'] <= t_empty
            true_rem = d_or_reason - np.interp(re['t'][sel], t_d, d)
            e = re['range_m'][sel] - true_rem
            rng['t_empty_s'] = t_empty - data.t0
            rng['distance_to_empty_km'] = d_or_reason / 1000.0
            if e.size:
                rng['error'] = {
                    'rmse_km': float(np.sqrt(np.mean(e**2))) / 1000.0,
                    'mean_km': float(np.mean(e)) / 1000.0,
                    'max_abs_km': float(np.max(np.abs(e))) / 1000.0,
                    'first_km': float(e[0]) / 1000.0,
                    'within_bounds_fraction': float(
                        np.mean(
                            (true_rem >= re['range_lower_m'][sel])
                            & (true_rem <= re['range_upper_m'][sel])
                        )
                    ),
                    'samples': int(e.size),
                }
    s['range'] = rng

    # -- the online load calibration (model_calibration) -------------------------------------
    mc = data.get('model_calibration')
    if mc is not None:
        s['calibration'] = calibration_summary(mc, data.t0)

    # -- the arrival estimate along a route plan (arrival_estimate, with --route) -------------
    ae = data.get('arrival_estimate')
    if ae is not None:
        s['arrival'] = arrival_summary(ae, data)

    # -- limits, measurements ---------------------------------------------------------------
    if ps is not None:
        s['limits'] = limit_events(ps['limits'], ps['dt_s'])
    if pt is not None:
        s['pack_limited_steps'] = int(np.count_nonzero(pt['limited']))
    if se is not None:
        s['measurements'] = {
            'estimates': int(len(se['t'])),
            'rejected_count': int(se['rejected_count'][-1]),
            'update_count': int(se['update_count'][-1]),
            'reinit_count': int(se['reinit_count'][-1]),
            'model_current_fallback_steps': int(np.count_nonzero(se['current_measured'] == 0)),
        }
    return s


# -- Markdown ------------------------------------------------------------------------------
def _fmt(v, fmt='{:.2f}', unit=''):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return '-'
    return fmt.format(v) + unit


def to_markdown(s: Dict[str, Any]) -> str:
    L: List[str] = [f'# Drive report: {s["name"]}', '', f'Bag: `{s["bag"]}` ({s["kind"]})', '']
    d, e = s.get('drive', {}), s.get('energy', {})
    L += [
        '## Drive',
        '',
        '| quantity | value |',
        '| --- | --- |',
        f'| distance | {_fmt(d.get("distance_km"), "{:.3f}", " km")} '
        f'(from {d.get("distance_source", "-")}) |',
        f'| distance, model | {_fmt(d.get("distance_model_km"), "{:.3f}", " km")} |',
        f'| duration | {_fmt(d.get("duration_s"), "{:.0f}", " s")} '
        f'({_fmt((d.get("duration_s") or 0) / 60, "{:.1f}", " min")}) |',
        f'| mean / max speed | {_fmt(d.get("mean_speed_kmh"), "{:.1f}")} / '
        f'{_fmt(d.get("max_speed_kmh"), "{:.1f}", " km/h")} |',
        f'| consumption | {_fmt(e.get("wh_per_km"), "{:.1f}", " Wh/km")} '
        f'({e.get("wh_per_km_source", "-")}) |',
        f'| battery energy | {_fmt(e.get("battery_energy_wh"), "{:.1f}", " Wh")} |',
        f'| regeneration recovered | {_fmt(e.get("regen_recovered_wh"), "{:.1f}", " Wh")} |',
    ]
    if 'measured_energy_wh' in e:
        L.append(
            f'| measured pack energy | {_fmt(e["measured_energy_wh"], "{:.1f}", " Wh")} '
            f'({_fmt(e.get("measured_wh_per_km"), "{:.1f}", " Wh/km")}) |'
        )
    if 'truth_energy_wh' in e:
        L.append(
            f'| truth pack energy | {_fmt(e["truth_energy_wh"], "{:.1f}", " Wh")} '
            f'({_fmt(e.get("truth_wh_per_km"), "{:.1f}", " Wh/km")}) |'
        )
    L.append('')
    if e.get('breakdown_wh'):
        pct = e.get('breakdown_pct_of_internal') or {}
        L += [
            '## Energy breakdown (model, last energy_totals)',
            '',
            '| where | energy [Wh] | share of battery internal energy |',
            '| --- | ---: | ---: |',
        ]
        for k, label in BREAKDOWN:
            L.append(
                f'| {label} | {_fmt(e["breakdown_wh"][k], "{:.1f}")} | '
                f'{_fmt(pct.get(k), "{:.1f}", " %")} |'
            )
        L += [
            f'| **battery internal (sum)** | '
            f'{_fmt(e.get("battery_internal_energy_wh"), "{:.1f}")} | 100 % |',
            f'| battery terminals | {_fmt(e.get("battery_energy_wh"), "{:.1f}")} | |',
            f'| regeneration recovered (into the pack) | '
            f'{_fmt(e.get("regen_recovered_wh"), "{:.1f}")} | |',
            '',
            f'Balance residual: {_fmt(e.get("balance_residual_wh"), "{:.2e}", " Wh")}.',
            '',
        ]
    soc = s.get('soc', {})
    if soc:
        L += [
            '## State of charge',
            '',
            '| source | start | end | change |',
            '| --- | ---: | ---: | ---: |',
        ]
        names = {
            'model': 'model (coulomb counting)',
            'ekf': 'EKF',
            'truth': 'truth pack',
            'bms': 'BMS reference',
        }
        for k, v in soc.items():
            extra = f' (3σ {_fmt(v.get("end_3sigma"), "{:.4f}")})' if 'end_3sigma' in v else ''
            L.append(
                f'| {names.get(k, k)} | {_fmt(v.get("start"), "{:.4f}")} | '
                f'{_fmt(v.get("end"), "{:.4f}")}{extra} '
                f'| {_fmt(v.get("delta"), "{:+.4f}")} |'
            )
        L.append('')
    err = s.get('soc_error', {})
    if err.get('reference'):
        L += [
            'SOC error against the '
            f'{"truth pack" if err["reference"] == "truth" else "BMS reference"}:',
            '',
            '| estimate | RMSE | max abs | final abs | RMSE once converged | within 3σ |',
            '| --- | ---: | ---: | ---: | ---: | ---: |',
        ]
        for k in ('ekf', 'model'):
            v = err.get(k)
            if v:
                within = (
                    _fmt(v.get('within_3sigma_fraction'), '{:.1%}')
                    if 'within_3sigma_fraction' in v
                    else '-'
                )
                L.append(
                    f'| {k} | {_fmt(v["rmse"], "{:.4f}")} | {_fmt(v["max_abs"], "{:.4f}")} | '
                    f'{_fmt(v["final_abs"], "{:.4f}")} | '
                    f'{_fmt(v.get("rmse_converged"), "{:.4f}")} | {within} |'
                )
        L.append('')
    else:
        L += ['No SOC reference in the bag: no SOC error.', '']
    r = s.get('range', {})
    if r:
        fl = r['last']
        L += [
            '## Remaining range',
            '',
            f'Last estimate: {_fmt(fl["range_km"], "{:.1f}")} km '
            f'[{_fmt(fl["lower_km"], "{:.1f}")}, {_fmt(fl["upper_km"], "{:.1f}")}] km '
            f'at {_fmt(fl["consumption_wh_per_km"], "{:.0f}")} Wh/km '
            f'({r["estimates"]} estimates, min SOC {_fmt(r.get("min_soc"), "{:.3f}")}).',
            '',
        ]
        if r.get('truth_known'):
            er = r.get('error') or {}
            L += [
                f'True distance to empty: {_fmt(r["distance_to_empty_km"], "{:.2f}")} km '
                f'(reached at {_fmt(r["t_empty_s"], "{:.0f}")} s). Range error: RMSE '
                f'{_fmt(er.get("rmse_km"), "{:.2f}")} km, '
                f'mean {_fmt(er.get("mean_km"), "{:+.2f}")} km, truth within the bounds '
                f'{_fmt(er.get("within_bounds_fraction"), "{:.1%}")} of the time.',
                '',
            ]
        else:
            L += [f'Range error: not known - {r.get("truth_reason")}.', '']
    cal = s.get('calibration')
    if cal:
        L += [
            '## Model calibration (model_calibration)',
            '',
            f'{cal["windows"]} estimates (10 s windows of measured pack samples) over '
            f'{_fmt(cal["distance_learned_km"], "{:.2f}", " km")} learned; '
            f'{cal["changes_detected"]} sudden changes detected, {cal["rejected_windows"]} '
            f'windows down-weighted as outliers, measurement noise '
            f'{_fmt(cal["noise_scale"], "{:.2f}")} x the configured. Final values (1 sigma):',
            '',
            '| correction | final | 1 sigma |',
            '| --- | ---: | ---: |',
        ]
        for f, _, label, unit in CALIBRATION_VALUES:
            v = cal['final'][f]
            u = f' {unit}' if unit else ''
            L.append(
                f'| {label} | {_fmt(v["value"], "{:.3f}", u)} | '
                f'{_fmt(v["std"], "{:.3f}", u) if v["std"] is not None else "-"} |'
            )
        L.append('')
    arr = s.get('arrival')
    if arr:
        a = arr['last']
        L += [
            '## Arrival along the route plan (arrival_estimate)',
            '',
            f'{arr["estimates"]} estimates (by status: '
            + ', '.join(f'{k} {v}' for k, v in arr['by_status'].items())
            + f'), {arr["calibrated_fraction"]:.0%} with the model calibration. The last one '
            f'({arr["last_status"]}, at {_fmt(arr["last_t_s"], "{:.0f}", " s")}):',
            '',
            '| quantity | value |',
            '| --- | ---: |',
            f'| progress / plan length | {_fmt(a["progress_m"], "{:.0f}")} / '
            f'{_fmt(a["plan_length_m"], "{:.0f}", " m")} |',
            f'| distance to go | {_fmt(a["distance_to_go_m"], "{:.0f}", " m")} |',
            f'| energy to go [lower, upper] | {_fmt(a["energy_to_go_wh"], "{:.1f}")} '
            f'[{_fmt(a["energy_to_go_lower_wh"], "{:.1f}")}, '
            f'{_fmt(a["energy_to_go_upper_wh"], "{:.1f}")}] Wh |',
            f'| SOC now | {_fmt(a["soc_now"], "{:.4f}")} |',
            f'| SOC on arrival [lower, upper] | {_fmt(a["soc_at_arrival"], "{:.4f}")} '
            f'[{_fmt(a["soc_at_arrival_lower"], "{:.4f}")}, '
            f'{_fmt(a["soc_at_arrival_upper"], "{:.4f}")}] |',
            f'| P(SOC on arrival >= {_fmt(a["min_soc"], "{:.3f}")}) | '
            f'{_fmt(a["probability_arrival"], "{:.3f}")} |',
            f'| margin | {_fmt(a["margin_m"], "{:.0f}", " m")} |',
            '',
        ]
        ref = arr.get('reference')
        if ref:
            L += [
                f'Against the {ref["kind"]} SOC at the end of the drive '
                f'({_fmt(ref["soc_end"], "{:.4f}")}; a check when the plan ends where the drive '
                f'ends): last estimate off by {_fmt(ref["last_error"], "{:+.4f}")}, RMSE over '
                f'the drive {_fmt(ref["rmse"], "{:.4f}")}, inside the bounds '
                f'{ref["within_bounds_fraction"]:.0%} of the estimates.',
                '',
            ]
    lim = s.get('limits')
    if lim:
        L += [
            '## Limit events (PowertrainState.limits)',
            '',
            f'{lim["steps_with_any"]} of {lim["steps"]} steps had a limit active.',
            '',
            '| limit | bit | steps | events | time [s] |',
            '| --- | ---: | ---: | ---: | ---: |',
        ]
        for name, v in lim['by_bit'].items():
            L.append(
                f'| {name} | {v["bit"]} | {v["steps"]} | {v["events"]} | {v["seconds"]:.1f} |'
            )
        L.append('')
    m = s.get('measurements')
    if m:
        L += [
            '## EKF measurements',
            '',
            f'{m["update_count"]} accepted, '
            f'{m["rejected_count"]} rejected by the innovation gate, '
            f'{m["reinit_count"]} re-initialisations, over {m["estimates"]} estimates.',
            '',
        ]
    if s.get('figures'):
        L += ['## Figures', ''] + [f'![{f}]({f})' for f in s['figures']] + ['']
    if s.get('missing') or s.get('figures_skipped') or s.get('notes'):
        L += ['## Missing', '']
        for t, what in (s.get('missing') or {}).items():
            L.append(f'- topic `{t}` not in the bag: no {what}')
        for f, why in (s.get('figures_skipped') or {}).items():
            L.append(f'- figure {f}: {why}')
        for n in s.get('notes') or []:
            L.append(f'- {n}')
        L.append('')
    return '\n'.join(L)


# -- comparison over many bags -------------------------------------------------------------
COMPARISON_COLUMNS = (
    ('bag', 'bag', '{}'),
    ('kind', 'kind', '{}'),
    ('distance_km', 'distance [km]', '{:.2f}'),
    ('duration_min', 'duration [min]', '{:.1f}'),
    ('wh_per_km', 'consumption [Wh/km]', '{:.1f}'),
    ('battery_energy_wh', 'battery [Wh]', '{:.0f}'),
    ('regen_recovered_wh', 'regen [Wh]', '{:.0f}'),
    ('soc_reference', 'SOC ref', '{}'),
    ('soc_ref_start', 'ref SOC start', '{:.3f}'),
    ('soc_ref_end', 'ref SOC end', '{:.3f}'),
    ('soc_ekf_end', 'EKF SOC end', '{:.3f}'),
    ('ekf_rmse', 'EKF RMSE', '{:.4f}'),
    ('ekf_rmse_converged', 'EKF RMSE conv.', '{:.4f}'),
    ('model_rmse', 'model RMSE', '{:.4f}'),
    ('range_km', 'range [km]', '{:.0f}'),
    ('range_rmse_km', 'range RMSE [km]', '{:.1f}'),
    ('limit_steps', 'limit steps', '{}'),
    ('rejected', 'rejected meas.', '{}'),
    ('missing', 'missing', '{}'),
)


def comparison_row(s: Dict[str, Any]) -> Dict[str, Any]:
    if 'error' in s and 'drive' not in s:
        return {'bag': s.get('name'), 'path': s.get('bag'), 'error': s['error']}
    d, e, soc, err, r = (s.get(k, {}) for k in ('drive', 'energy', 'soc', 'soc_error', 'range'))
    ref = err.get('reference')
    refsoc = soc.get('truth' if ref == 'truth' else 'bms', {}) if ref else {}
    return {
        'bag': s['name'],
        'path': s['bag'],
        'kind': s['kind'],
        'distance_km': d.get('distance_km'),
        'duration_min': d['duration_s'] / 60.0 if d.get('duration_s') is not None else None,
        'wh_per_km': e.get('wh_per_km'),
        'battery_energy_wh': e.get('battery_energy_wh'),
        'regen_recovered_wh': e.get('regen_recovered_wh'),
        'soc_reference': ref,
        'soc_ref_start': refsoc.get('start'),
        'soc_ref_end': refsoc.get('end'),
        'soc_ekf_end': soc.get('ekf', {}).get('end'),
        'ekf_rmse': (err.get('ekf') or {}).get('rmse'),
        'ekf_rmse_converged': (err.get('ekf') or {}).get('rmse_converged'),
        'model_rmse': (err.get('model') or {}).get('rmse'),
        'range_km': (r.get('last') or {}).get('range_km'),
        'range_rmse_km': (r.get('error') or {}).get('rmse_km'),
        'limit_steps': (s.get('limits') or {}).get('steps_with_any'),
        'rejected': (s.get('measurements') or {}).get('rejected_count'),
        'missing': ', '.join(s.get('missing') or {}) or None,
    }


def comparison_markdown(rows: List[Dict[str, Any]]) -> str:
    cols = COMPARISON_COLUMNS
    L = [
        '# Comparison',
        '',
        f'{len(rows)} bag(s); "-" = not available in that bag.',
        '',
        '| ' + ' | '.join(c[1] for c in cols) + ' |',
        '| '
        + ' | '.join(
            '---' if c[0] in ('bag', 'kind', 'soc_reference', 'missing') else '---:' for c in cols
        )
        + ' |',
    ]
    for row in rows:
        if 'error' in row:
            L.append(f'| {row["bag"]} | error: {row["error"]} |' + ' |' * (len(cols) - 2))
            continue
        cells = []
        for key, _, fmt in cols:
            v = row.get(key)
            cells.append('-' if v is None else fmt.format(v))
        L.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(L) + '\n'
