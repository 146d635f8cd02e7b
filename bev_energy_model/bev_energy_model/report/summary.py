"""The report's numbers (:func:`summarize`); their Markdown and the comparison table over many
bags are :mod:`.markdown` (``to_markdown``, ``comparison_row``, ``comparison_markdown``).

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
from typing import Any, Dict, Optional

import numpy as np

from bev_energy_model.core.arrival_types import ARRIVAL_SUMMARY_FIELDS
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
ARRIVAL_LAST = ARRIVAL_SUMMARY_FIELDS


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
    # the SOC the estimates started from (arrival_node, SOC basis): the BMS's or the EKF's
    basis = ae.get('soc_basis_bms')
    if basis is not None and np.isfinite(basis[-1]):
        out['soc_basis'] = 'bms' if basis[-1] > 0.5 else 'ekf'
        out['bms_basis_fraction'] = float(np.mean(basis[np.isfinite(basis)] > 0.5))
        out['last_ekf_soc_now'] = _f(ae['ekf_soc_now'][-1])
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
