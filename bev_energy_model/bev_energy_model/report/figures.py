"""The report's PNG figures (matplotlib's Agg canvas: no display, no pyplot state).

Each ``fig_*`` function takes the :class:`~.extract.BagData` (and the summary) and returns a
matplotlib Figure, or raises :class:`Skip` with the reason when the bag lacks what it needs.
:func:`make_all` writes those that can be made and returns (files made, {file: reason skipped}).

Time is in seconds since the first drive sample, shown in minutes for drives over 10 minutes.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Dict, List, Tuple

import numpy as np

from bev_energy_model.report.extract import BagData, interp_at

DPI = 100
SIZE = (12.0, 7.0)  # inches -> 1200 x 700 px
MAX_POINTS = 40000  # longer series are thinned for drawing (every k-th sample)
C_TRUTH, C_MODEL, C_EKF, C_MEAS = 'black', 'tab:blue', 'tab:red', 'tab:orange'
C_WHEEL, C_BATT = 'tab:green', 'tab:purple'


class Skip(Exception):
    """The bag lacks what a figure needs; the text says what."""


def _figure(rows=1, height_ratios=None, sharex=True, size=SIZE):
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=DPI, layout='constrained')
    axes = fig.subplots(
        rows,
        1,
        sharex=sharex,
        squeeze=False,
        gridspec_kw={'height_ratios': height_ratios} if height_ratios else None,
    )[:, 0]
    for ax in axes:
        ax.grid(True, alpha=0.35)
        ax.tick_params(labelsize=10)
    return fig, list(axes)


def _style():
    import matplotlib

    matplotlib.rcParams.update(
        {
            'font.size': 11,
            'axes.titlesize': 12,
            'axes.labelsize': 11,
            'legend.fontsize': 10,
            'figure.titlesize': 14,
            'lines.linewidth': 1.2,
        }
    )


class TimeAxis:
    """Seconds since the start of the drive, in minutes for drives over 10 min."""

    def __init__(self, data: BagData):
        self.t0 = data.t0
        ends = [s['t'][-1] for s in data.series.values() if len(s['t'])]
        span = (max(ends) - self.t0) if ends else 0.0
        self.minutes = span > 600.0
        self.label = 'time [min]' if self.minutes else 'time [s]'

    def __call__(self, t) -> np.ndarray:
        x = np.asarray(t, float) - self.t0
        return x / 60.0 if self.minutes else x

    def scale(self, seconds: float) -> float:
        return seconds / 60.0 if self.minutes else seconds


def _thin(*arrays):
    n = len(arrays[0])
    if n <= MAX_POINTS:
        return arrays
    k = int(math.ceil(n / MAX_POINTS))
    return tuple(a[::k] for a in arrays)


def _title(fig, text, data):
    fig.suptitle(f'{text} - {data.name}', fontweight='bold')


# -- figures -------------------------------------------------------------------------------
def fig_speed_grade(data: BagData, s: Dict[str, Any]):
    src = data.get('drive_sample') or data.get('powertrain_state')
    if src is None:
        raise Skip('no drive_sample or powertrain_state topic')
    ta = TimeAxis(data)
    has_grade = 'grade_rad' in src
    fig, axes = _figure(2 if has_grade else 1, [3, 2] if has_grade else None)
    x, v = _thin(ta(src['t']), src['speed_mps'] * 3.6)
    axes[0].plot(x, v, color=C_MODEL, label='speed')
    axes[0].set_ylabel('speed [km/h]')
    axes[0].set_ylim(bottom=0)
    d = s.get('drive', {})
    axes[0].set_title(
        f'{d.get("distance_km", 0):.2f} km in {d.get("duration_s", 0) / 60:.1f} min, '
        f'mean {d.get("mean_speed_kmh") or 0:.1f} km/h, max {d.get("max_speed_kmh", 0):.1f} km/h'
    )
    if has_grade:
        x, g = _thin(ta(src['t']), np.tan(src['grade_rad']) * 100.0)
        axes[1].plot(x, g, color=C_WHEEL)
        axes[1].axhline(0.0, color='0.3', lw=0.8)
        axes[1].fill_between(x, 0, g, where=g > 0, color=C_WHEEL, alpha=0.25, label='uphill')
        axes[1].fill_between(x, 0, g, where=g < 0, color='tab:brown', alpha=0.25, label='downhill')
        axes[1].set_ylabel('grade [%]')
        lim = max(1.0, float(np.nanmax(np.abs(g))) * 1.15) if g.size else 1.0
        axes[1].set_ylim(-lim, lim)
        if g.size and np.nanmax(np.abs(g)) < 1e-9:
            axes[1].text(
                0.5,
                0.7,
                'flat: grade 0 throughout',
                transform=axes[1].transAxes,
                ha='center',
                fontsize=11,
                color='0.3',
            )
        else:
            axes[1].legend(loc='upper right')
    axes[-1].set_xlabel(ta.label)
    axes[-1].set_xlim(left=0)
    _title(fig, 'Speed and road grade', data)
    return fig


def _zoom_window(t_rel: np.ndarray, p: np.ndarray) -> Tuple[float, float]:
    """A window of ~1/8 of the drive (120 s at least) around the highest battery power."""
    span = float(t_rel[-1] - t_rel[0])
    w = min(span, max(120.0, span / 8.0))
    c = float(t_rel[int(np.nanargmax(np.abs(p)))])
    lo = min(max(t_rel[0], c - w / 2), t_rel[-1] - w)
    return lo, lo + w


def fig_power(data: BagData, s: Dict[str, Any]):
    ps = data.get('powertrain_state')
    if ps is None:
        raise Skip('no powertrain_state topic (the model did not run on this bag: try bev replay)')
    ta = TimeAxis(data)
    trel = data.rel(ps['t'])
    zlo, zhi = _zoom_window(trel, ps['battery_power_w'])
    fig, axes = _figure(2, [1, 1], sharex=False)
    x, pw, pb = _thin(ta(ps['t']), ps['wheel_power_w'] / 1000.0, ps['battery_power_w'] / 1000.0)
    for ax, sel in ((axes[0], slice(None)), (axes[1], (trel >= zlo) & (trel <= zhi))):
        if isinstance(sel, slice):
            xx, a, b = x, pw, pb
        else:
            xx, a, b = (
                ta(ps['t'][sel]),
                ps['wheel_power_w'][sel] / 1000.0,
                ps['battery_power_w'][sel] / 1000.0,
            )
        ax.plot(xx, b, color=C_BATT, label='electrical power at the battery terminals')
        ax.plot(xx, a, color=C_WHEEL, label='mechanical power at the wheels', alpha=0.85)
        ax.axhline(0.0, color='0.3', lw=0.8)
        ax.set_ylabel('power [kW]')
        ax.set_xlabel(ta.label)
    axes[0].axvspan(ta.scale(zlo), ta.scale(zhi), color='0.6', alpha=0.2, label='zoomed below')
    lo, hi = float(np.nanmin([pw.min(), pb.min()])), float(np.nanmax([pw.max(), pb.max()]))
    axes[0].set_ylim(lo - 0.05 * (hi - lo), hi + 0.3 * (hi - lo))  # room for the legend
    axes[0].set_xlim(left=0)
    axes[0].legend(loc='upper right', ncol=3)
    e = s.get('energy', {})
    axes[0].set_title(
        f'whole drive: + traction, - regenerative braking; wheel traction '
        f'{e.get("wheel_traction_wh", 0):.0f} Wh, braking {e.get("wheel_braking_wh", 0):.0f} Wh, '
        f'battery net {e.get("battery_energy_integrated_wh", 0):.0f} Wh'
    )
    axes[1].set_title(
        f'zoom: {zhi - zlo:.0f} s around the highest battery power '
        '(gap between the curves: drivetrain losses and auxiliaries)'
    )
    axes[1].set_xlim(ta.scale(zlo), ta.scale(zhi))
    _title(fig, 'Mechanical (wheel) vs electrical (battery) power', data)
    return fig


def fig_soc(data: BagData, s: Dict[str, Any]):
    ps, se = data.get('powertrain_state'), data.get('soc_estimate')
    ref_kind, ref = data.reference
    if ps is None and se is None and ref is None:
        raise Skip(
            'no SOC in the bag (powertrain_state, soc_estimate, pack/truth, reference/bms_soc)'
        )
    ta = TimeAxis(data)
    two = ref is not None and (ps is not None or se is not None)
    fig, axes = _figure(2 if two else 1, [3, 2] if two else None)
    ax = axes[0]
    ref_label = 'truth (simulated pack)' if ref_kind == 'truth' else 'BMS reference'
    if ref is not None:
        x, y = _thin(ta(ref['t']), ref['soc'] * 100)
        ax.plot(x, y, color=C_TRUTH, lw=1.8, label=ref_label)
    if ps is not None:
        x, y = _thin(ta(ps['t']), ps['soc'] * 100)
        ax.plot(x, y, color=C_MODEL, ls='--', lw=1.5, label='model (coulomb counting)')
    if se is not None:
        sig3 = 3 * np.sqrt(np.maximum(se['soc_variance'], 0.0)) * 100
        x, y, b = _thin(ta(se['t']), se['soc'] * 100, sig3)
        ax.fill_between(x, y - b, y + b, color=C_EKF, alpha=0.2, lw=0, label='EKF ±3σ')
        ax.plot(x, y, color=C_EKF, lw=1.3, label='EKF')
    lines = [ln.get_ydata() for ln in ax.get_lines()]
    if lines:
        allv = np.concatenate([np.asarray(v, float) for v in lines])
        allv = allv[np.isfinite(allv)]
        if allv.size:
            lo, hi = float(allv.min()), float(allv.max())
            pad = max(0.5, 0.08 * (hi - lo))
            ax.set_ylim(lo - pad, hi + pad + 0.35 * (hi - lo + 2 * pad))  # room for the legend
    ax.set_ylabel('state of charge [%]')
    ax.legend(loc='upper right', ncol=2)
    err = s.get('soc_error', {})
    parts = []
    for k, name in (('ekf', 'EKF'), ('model', 'model')):
        v = err.get(k)
        if v:
            parts.append(
                f'{name} RMSE {v["rmse"] * 100:.2f} pts'
                + (
                    f' ({v["rmse_converged"] * 100:.2f} once converged)'
                    if 'rmse_converged' in v
                    else ''
                )
            )
    if parts:
        ax.set_title('vs ' + ref_label + ': ' + ', '.join(parts))
    elif ref is not None:
        ax.set_title(f'{ref_label} only: no model or EKF SOC in this bag (bev replay adds them)')
    else:
        ax.set_title('no SOC reference in the bag (pack/truth or reference/bms_soc): no SOC error')
    if two:
        ax2 = axes[1]
        if se is not None:
            r = interp_at(ref['t'], ref['soc'], se['t'])
            e = (se['soc'] - r) * 100
            sig3 = 3 * np.sqrt(np.maximum(se['soc_variance'], 0.0)) * 100
            x, e, b = _thin(ta(se['t']), e, sig3)
            ax2.fill_between(x, -b, b, color=C_EKF, alpha=0.2, lw=0, label='EKF ±3σ')
            ax2.plot(x, e, color=C_EKF, label='EKF - reference')
            # the start (prior far off) would flatten the rest: zoom on the converged part
            tail = np.abs(e[len(e) // 10 :]) if len(e) > 10 else np.abs(e)
            fin = tail[np.isfinite(tail)]
            if fin.size:
                lim = max(0.5, 1.5 * float(np.max(np.concatenate([fin, b[len(b) // 10 :]]))))
                if np.nanmax(np.abs(e)) > lim:
                    ax2.set_ylim(-lim, lim)
                    ax2.text(
                        0.01,
                        0.04,
                        'y axis clipped: the start (prior) is off the scale',
                        transform=ax2.transAxes,
                        fontsize=9,
                        color='0.3',
                        bbox=dict(facecolor='white', alpha=0.8, edgecolor='none'),
                    )
        if ps is not None:
            r = interp_at(ref['t'], ref['soc'], ps['t'])
            x, e = _thin(ta(ps['t']), (ps['soc'] - r) * 100)
            ax2.plot(x, e, color=C_MODEL, ls='--', label='model - reference')
        ax2.axhline(0.0, color='0.3', lw=0.8)
        ax2.set_ylabel('SOC error [% pts]')
        ax2.legend(loc='upper right', ncol=3)
    axes[-1].set_xlabel(ta.label)
    axes[-1].set_xlim(left=0)
    _title(fig, 'State of charge', data)
    return fig


def fig_range(data: BagData, s: Dict[str, Any]):
    re = data.get('range_estimate')
    if re is None:
        raise Skip('no range_estimate topic')
    ta = TimeAxis(data)
    fig, axes = _figure(1, size=(12.0, 5.5))
    ax = axes[0]
    x, r, lo, hi = _thin(
        ta(re['t']), re['range_m'] / 1000, re['range_lower_m'] / 1000, re['range_upper_m'] / 1000
    )
    conf = float(re['confidence'][-1]) if 'confidence' in re else float('nan')
    band = f'bounds ({conf:.0%})' if math.isfinite(conf) and conf > 0 else 'bounds'
    ax.fill_between(x, lo, hi, color=C_EKF, alpha=0.2, lw=0, label=band)
    ax.plot(x, r, color=C_EKF, lw=1.5, label='range estimate')
    rng = s.get('range', {})
    if rng.get('truth_known'):
        from bev_energy_model.report.summary import drive_distance

        t_d, d = drive_distance(data)
        t_empty = rng['t_empty_s'] + data.t0
        sel = re['t'] <= t_empty
        true_rem = rng['distance_to_empty_km'] - np.interp(re['t'][sel], t_d, d) / 1000
        ax.plot(ta(re['t'][sel]), true_rem, color=C_TRUTH, lw=1.8, label='true remaining distance')
        er = rng.get('error') or {}
        ax.set_title(
            f'error RMSE {er.get("rmse_km", float("nan")):.1f} km; truth inside the bounds '
            f'{er.get("within_bounds_fraction", float("nan")):.0%} of the time'
        )
    else:
        ax.set_title('true remaining distance unknown', color='0.25')
        ax.text(
            0.01,
            0.03,
            _wrap(rng.get('truth_reason', ''), 120),
            transform=ax.transAxes,
            fontsize=9.5,
            color='0.25',
            va='bottom',
        )
    last = rng.get('last') or {}
    ax.annotate(
        f'{last.get("range_km", 0):.0f} km '
        f'[{last.get("lower_km", 0):.0f}, {last.get("upper_km", 0):.0f}]',
        xy=(x[-1], r[-1]),
        xytext=(-10, 12),
        textcoords='offset points',
        ha='right',
        fontsize=10,
        color=C_EKF,
    )
    ax.set_ylabel('remaining range [km]')
    ax.set_xlabel(ta.label)
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.legend(loc='upper right')
    _title(fig, 'Remaining-range estimate', data)
    return fig


def _wrap(text: str, n: int) -> str:
    import textwrap

    return '\n'.join(textwrap.wrap(text, n))


def fig_current_voltage(data: BagData, s: Dict[str, Any]):
    ms, ps = data.measured, data.get('powertrain_state')
    if ms is None and ps is None:
        raise Skip(
            'no measured battery (pack/battery_state, battery/state) and no powertrain_state'
        )
    ta = TimeAxis(data)
    fig, axes = _figure(2, [1, 1])
    if ms is not None:
        x, i, v = _thin(ta(ms['t']), ms['current_a'], ms['voltage_v'])
        lab = f'measured ({data.measured_topic})'
        wide = ps is not None  # a halo under the model's line, else a plain line
        axes[0].plot(
            x, i, color=C_MEAS, lw=2.2 if wide else 1.0, alpha=0.75 if wide else 1.0, label=lab
        )
        axes[1].plot(
            x, v, color=C_MEAS, lw=1.6 if wide else 1.0, alpha=0.75 if wide else 1.0, label=lab
        )
    if ps is not None:
        x, i, v = _thin(ta(ps['t']), ps['battery_current_a'], ps['battery_voltage_v'])
        axes[0].plot(x, i, color=C_MODEL, lw=0.8, label='model (powertrain_state)')
        axes[1].plot(x, v, color=C_MODEL, lw=0.8, label='model (powertrain_state)')
    ol = data.get('model/open_loop/battery_state')
    if ol is not None:  # the calibrated chain above; the preset as it is
        x, i, v = _thin(ta(ol['t']), ol['current_a'], ol['voltage_v'])
        axes[0].plot(x, i, color='0.45', lw=0.7, ls='--', label='model open loop (preset)')
        axes[1].plot(x, v, color='0.45', lw=0.7, ls='--', label='model open loop (preset)')
    title = '+ = discharging'
    if ms is not None and ps is not None:
        im = interp_at(ms['t'], ms['current_a'], ps['t'])
        vm = interp_at(ms['t'], ms['voltage_v'], ps['t'])
        di, dv = ps['battery_current_a'] - im, ps['battery_voltage_v'] - vm
        if np.isfinite(di).any():
            title += (
                f'; model - measured: current mean {np.nanmean(di):+.1f} A '
                f'(RMS {np.sqrt(np.nanmean(di**2)):.1f} A), '
                f'voltage mean {np.nanmean(dv):+.2f} V (RMS {np.sqrt(np.nanmean(dv**2)):.2f} V)'
            )
    axes[0].axhline(0.0, color='0.3', lw=0.8)
    axes[0].set_ylabel('battery current [A]')
    axes[0].set_title(title)
    axes[1].set_ylabel('terminal voltage [V]')
    for ax in axes:
        ax.legend(loc='upper right', ncol=2, framealpha=0.9)
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, hi + 0.15 * (hi - lo))
    axes[-1].set_xlabel(ta.label)
    axes[-1].set_xlim(left=0)
    _title(fig, 'Battery current and voltage: measured vs model', data)
    return fig


def fig_energy_breakdown(data: BagData, s: Dict[str, Any]):
    from bev_energy_model.report.summary import BREAKDOWN

    e = s.get('energy', {})
    if not e.get('breakdown_wh'):
        raise Skip('no energy_totals topic')
    bd = e['breakdown_wh']
    labels = [lab for _, lab in BREAKDOWN] + ['regeneration recovered\n(back into the pack)']
    vals = [bd[k] for k, _ in BREAKDOWN] + [e.get('regen_recovered_wh', 0.0)]
    colors = [C_WHEEL, '0.6', 'tab:cyan', C_MODEL, C_BATT, 'tab:brown', C_MEAS, 'tab:olive']
    tot = e.get('battery_internal_energy_wh') or 0.0
    fig, axes = _figure(1, size=(12.0, 6.0))
    ax = axes[0]
    y = np.arange(len(vals))[::-1]
    ax.barh(y, vals, color=colors, edgecolor='0.2', height=0.65)
    span = max(abs(v) for v in vals) if vals else 1.0
    for yi, v, lab in zip(y, vals, labels):
        share = f' ({100 * v / tot:.1f} %)' if tot and not lab.startswith('regeneration') else ''
        ax.text(
            v + (0.01 * span if v >= 0 else -0.01 * span),
            yi,
            f'{v:.0f} Wh{share}',
            va='center',
            ha='left' if v >= 0 else 'right',
            fontsize=10,
        )
    ax.set_yticks(y, labels)
    ax.axvline(0, color='0.3', lw=0.8)
    ax.set_xlim(min(0, min(vals)) - 0.05 * span, max(vals) * 1.22 + 0.05 * span)
    ax.set_xlabel('energy [Wh]')
    ax.grid(True, axis='x', alpha=0.35)
    ax.grid(False, axis='y')
    d = s.get('drive', {})
    ax.axhline(y[-1] + 0.5, color='0.3', lw=1.0, ls='--')
    ax.set_title(
        f'battery internal energy {tot:.0f} Wh = the seven bars above the dashed line '
        f'(share in %)\n'
        f'terminals {e.get("battery_energy_wh", 0):.0f} Wh = {e.get("wh_per_km") or 0:.1f} Wh/km '
        f'over {d.get("distance_km", 0):.2f} km; '
        f'regeneration (below) is netted in the wheel energy'
    )
    _title(fig, 'Energy breakdown (model)', data)
    return fig


def fig_calibration(data: BagData, s: Dict[str, Any]):
    """The online load calibration over the drive: the road-load factors, the unlogged aux
    draw and the calibrated reference consumption, each with its 3 sigma band."""
    mc = data.get('model_calibration')
    if mc is None:
        raise Skip('no model_calibration topic (bev run / bev replay record it)')
    ta = TimeAxis(data)
    fig, axes = _figure(3, [3, 2, 2])
    x = ta(mc['t'])
    ax = axes[0]
    for f, sd, lab, c in (
        ('rolling_factor', 'rolling_factor_std', 'rolling force', C_MODEL),
        ('aero_factor', 'aero_factor_std', 'C_d A', C_EKF),
        ('mass_factor', 'mass_factor_std', 'mass', C_WHEEL),
    ):
        y, b = mc[f], 3.0 * mc[sd]
        if not np.any(b > 0) and np.all(y == 1.0):
            continue  # a state the estimator was configured without
        ax.fill_between(x, y - b, y + b, color=c, alpha=0.15, lw=0)
        ax.plot(x, y, color=c, lw=1.4, label=f'{lab} (±3σ band)')
    if np.any(mc['rolling_cold_excess'] > 1e-6):
        y = mc['rolling_factor'] + mc['rolling_cold_excess']
        ax.plot(x, y, color=C_MODEL, lw=0.9, ls=':', label='rolling incl. the cold-start excess')
    ax.axhline(1.0, color='0.3', lw=0.8)
    ax.set_ylabel('factor on the preset [1]')
    ax.legend(loc='upper right', ncol=2, framealpha=0.9)
    cal = s.get('calibration') or {}
    fin = cal.get('final') or {}

    def val(key, fmt):
        v = fin.get(key) or {}
        if v.get('value') is None:
            return '-'
        return fmt.format(v['value']) + (f' ± {fmt.format(v["std"])}' if v.get('std') else '')

    ax.set_title(
        f'final: rolling {val("rolling_factor", "{:.3f}")}, C_d A {val("aero_factor", "{:.3f}")}'
        f', mass {val("mass_factor", "{:.3f}")}  (1σ; over '
        f'{cal.get("distance_learned_km", 0):.1f} km, {cal.get("changes_detected", 0)} '
        f'changes detected)'
    )
    ax = axes[1]
    b = 3.0 * mc['aux_offset_std_w']
    y = mc['aux_steady_w']
    ax.fill_between(x, y - b, y + b, color=C_BATT, alpha=0.15, lw=0)
    ax.plot(x, mc['aux_steady_w'], color=C_BATT, lw=1.4, label='steady (±3σ band)')
    ax.plot(x, mc['aux_offset_w'], color=C_BATT, lw=0.9, ls='--', label='now, with the start-up')
    ax.axhline(0.0, color='0.3', lw=0.8)
    ax.set_ylabel('unlogged aux [W]')
    ax.legend(loc='upper right', ncol=2, framealpha=0.9)
    ax.set_title(
        f'final: steady {val("aux_steady_w", "{:.0f}")} W, now {val("aux_offset_w", "{:.0f}")} W'
    )
    ax = axes[2]
    c, b = mc['consumption_wh_per_km'], 3.0 * mc['consumption_std_wh_per_km']
    ok = c > 0
    if ok.any():
        ax.fill_between(x[ok], (c - b)[ok], (c + b)[ok], color=C_MEAS, alpha=0.2, lw=0)
        ax.plot(x[ok], c[ok], color=C_MEAS, lw=1.4, label='calibrated model, reference cycle')
        ax.legend(loc='upper right', framealpha=0.9)
        ax.set_title(
            f"final {val('consumption_wh_per_km', '{:.1f}')} Wh/km (the range's model side)"
        )
    ax.set_ylabel('consumption [Wh/km]')
    axes[-1].set_xlabel(ta.label)
    axes[-1].set_xlim(left=0)
    _title(fig, 'Online load calibration', data)
    return fig


def fig_arrival(data: BagData, s: Dict[str, Any]):
    """The arrival estimate along the route plan over the drive: the predicted SOC on arrival
    with its bounds against the minimum and the truth / BMS SOC at the end of the drive, and the
    probability of arriving above the minimum."""
    ae = data.get('arrival_estimate')
    if ae is None:
        raise Skip('no arrival_estimate topic (bev run / bev replay --route ROUTE.csv record it)')
    ok = (ae['status'] == 0) | (ae['status'] == 3)  # OK, ARRIVED: estimates with numbers
    if not ok.any():
        arr = s.get('arrival') or {}
        raise Skip(f'no arrival estimate with numbers (last status {arr.get("last_status")})')
    ta = TimeAxis(data)
    fig, axes = _figure(2, [3, 2])
    x = ta(ae['t'][ok])
    y = 100.0 * ae['soc_at_arrival'][ok]
    lo, hi = 100.0 * ae['soc_at_arrival_lower'][ok], 100.0 * ae['soc_at_arrival_upper'][ok]
    conf = float(ae['confidence'][ok][-1])
    ax = axes[0]
    ax.fill_between(x, lo, hi, color=C_EKF, alpha=0.2, lw=0, label=f'bounds ({conf:.0%})')
    ax.plot(x, y, color=C_EKF, lw=1.5, label='predicted SOC on arrival')
    ax.plot(ta(ae['t']), 100.0 * ae['soc_now'], color='0.5', lw=0.9, ls=':', label='SOC now')
    ax.plot(x, 100.0 * ae['min_soc'][ok], color='0.3', lw=1.0, ls='--', label='minimum SOC')
    arr = s.get('arrival') or {}
    ref = arr.get('reference')
    if ref:
        lab = 'truth pack' if ref['kind'] == 'truth' else 'BMS'
        ax.axhline(100.0 * ref['soc_end'], color=C_TRUTH, lw=1.2, label=f'{lab} SOC at the end')
        ax.plot([x[-1]], [100.0 * ref['soc_end']], 'o', color=C_TRUTH, ms=6)
        ax.set_title(
            f'last estimate {y[-1]:.2f} % [{lo[-1]:.2f}, {hi[-1]:.2f}] vs {lab} '
            f'{100.0 * ref["soc_end"]:.2f} % at the end; inside the bounds '
            f'{ref["within_bounds_fraction"]:.0%} of the drive'
        )
    else:
        ax.set_title(f'last estimate {y[-1]:.2f} % [{lo[-1]:.2f}, {hi[-1]:.2f}] (no reference)')
    ax.set_ylabel('SOC [%]')
    ax.legend(loc='upper right', ncol=2, framealpha=0.9)
    ax = axes[1]
    ax.plot(x, ae['probability_arrival'][ok], color=C_MODEL, lw=1.4)
    ax.set_ylim(-0.03, 1.03)
    ax.set_ylabel('P(arrive above min)')
    last = arr.get('last') or {}
    ax.set_title(
        f'distance to go {(last.get("distance_to_go_m") or 0) / 1000:.2f} km, margin '
        f'{(last.get("margin_m") or 0) / 1000:+.1f} km at the last estimate'
    )
    axes[-1].set_xlabel(ta.label)
    axes[-1].set_xlim(left=0)
    _title(fig, 'Arrival along the route plan', data)
    return fig


FIGURES = (
    ('speed_grade.png', fig_speed_grade),
    ('power_wheel_vs_battery.png', fig_power),
    ('soc.png', fig_soc),
    ('range.png', fig_range),
    ('current_voltage.png', fig_current_voltage),
    ('energy_breakdown.png', fig_energy_breakdown),
    ('calibration.png', fig_calibration),
    ('arrival.png', fig_arrival),
)
FIGURE_WORK = (
    8000  # progress units per figure (drawing one takes about as long as reading ~8000 messages)
)


def make_all(
    data: BagData, s: Dict[str, Any], out: Path, progress=None
) -> Tuple[List[str], Dict[str, str]]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    _style()
    made: List[str] = []
    skipped: Dict[str, str] = {}
    if progress is not None:
        progress.add_total(FIGURE_WORK * len(FIGURES))
    for name, fn in FIGURES:
        try:
            fig = fn(data, s)
        except Skip as exc:
            skipped[name] = str(exc)
        else:
            FigureCanvasAgg(fig)
            fig.savefig(Path(out) / name, dpi=DPI)
            made.append(name)
        if progress is not None:
            progress.advance(FIGURE_WORK)
    return made, skipped
