"""The report as Markdown (:func:`to_markdown` of :func:`.summary.summarize`'s numbers) and the
comparison table over many bags (:func:`comparison_row`, :func:`comparison_markdown`)."""

from __future__ import annotations

import math
from typing import Any, Dict, List

from bev_energy_model.report.summary import BREAKDOWN, CALIBRATION_VALUES

# -- Markdown ------------------------------------------------------------------------------


def _soc_basis_note(arr) -> str:
    """' (the BMS's SoC; EKF x)' where the arrival estimate started from the BMS's SoC."""
    if arr.get('soc_basis') == 'bms':
        return f" (the BMS's SoC; EKF {_fmt(arr.get('last_ekf_soc_now'), '{:.4f}')})"
    if arr.get('soc_basis') == 'ekf':
        return " (the EKF's)"
    return ''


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
            f'| SOC now | {_fmt(a["soc_now"], "{:.4f}")}{_soc_basis_note(arr)} |',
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
