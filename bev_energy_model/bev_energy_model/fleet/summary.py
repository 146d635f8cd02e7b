"""``DIR/summary.md`` and the figures of a fleet run, from results.parquet (a few columns).

Figures (matplotlib, headless): ``energy_error.png`` (distribution of the model's energy error
against the measured energy, per setting), ``consumption_vs_temperature.png`` and
``consumption_vs_speed.png`` (measured and model Wh/km per drive against the mean battery
temperature / mean speed): what a fleet engineer looks at first.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Dict, List

import numpy as np

FIGURES = ('energy_error.png', 'consumption_vs_temperature.png', 'consumption_vs_speed.png')
_COLS = (
    'name', 'setting', 'status', 'distance_km', 'duration_s', 'energy_error_pct', 'soc_rmse_pt',
    'measured_wh_per_km', 'model_wh_per_km', 'battery_temp_c', 'mean_speed_kmh', 'wall_s',
    'range_km',
)  # fmt: skip


def _stats(a: np.ndarray) -> str:
    a = a[np.isfinite(a)]
    if not len(a):
        return 'n/a'
    return (
        f'median {np.median(a):+.2f}, mean {a.mean():+.2f}, |.| median {np.median(abs(a)):.2f}, '
        f'5-95 % [{np.percentile(a, 5):+.2f}, {np.percentile(a, 95):+.2f}] (n={len(a)})'
    )


def write_summary(folder: Path, wall_s: float, workers: str, interrupted: bool = False) -> Path:
    import pyarrow.parquet as pq

    folder = Path(folder)
    t = pq.read_table(folder / 'results.parquet', columns=list(_COLS)).to_pydict()
    col = {k: np.asarray([math.nan if v is None else v for v in t[k]], float)
           for k in _COLS if k not in ('name', 'setting', 'status')}  # fmt: skip
    status = t['status']
    setting = t['setting']
    ok = np.asarray([s == 'ok' for s in status])
    n = len(status)
    lines: List[str] = [
        '# Fleet re-estimation',
        '',
        f'{n} drive rows, {int(ok.sum())} ok, {n - int(ok.sum())} errors'
        + (' - INTERRUPTED (Ctrl-C): the rows done so far' if interrupted else ''),
        f'wall time {wall_s:.1f} s on {workers}; chain time per drive: '
        + _stats(col['wall_s'][ok]).replace('+', ''),
        f'{np.nansum(col["distance_km"][ok]):.1f} km, '
        f'{np.nansum(col["duration_s"][ok]) / 3600.0:.2f} h driven',
        '',
    ]
    for s in sorted(set(setting)):
        m = ok & np.asarray([x == s for x in setting])
        lines += [
            f'## Setting `{s}` ({int(m.sum())} drives)',
            '',
            '- energy error (model - measured) / measured [%]: '
            + _stats(col['energy_error_pct'][m]),
            f'- SOC RMSE against the BMS / truth [points]: {_stats(col["soc_rmse_pt"][m])}',
            f'- measured consumption [Wh/km]: {_stats(col["measured_wh_per_km"][m])}',
            f'- model consumption [Wh/km]: {_stats(col["model_wh_per_km"][m])}',
            f'- final range [km]: {_stats(col["range_km"][m])}',
            '',
        ]
    err = [(t['name'][i], setting[i], status[i]) for i in range(n) if not ok[i]]
    if err:
        lines += ['## Errors', '']
        lines += [f'- `{a}` ({b}): {c}' for a, b, c in err[:200]]
        if len(err) > 200:
            lines.append(f'- ... {len(err) - 200} more (results.csv)')
        lines.append('')
    worst = np.argsort(-np.abs(np.nan_to_num(col['energy_error_pct'], nan=0.0)))[:10]
    worst = [i for i in worst if ok[i] and math.isfinite(col['energy_error_pct'][i])]
    if worst:
        lines += ['## Largest energy errors', '', '| drive | setting | error % | SOC RMSE pt |',
                  '| --- | --- | --- | --- |']  # fmt: skip
        lines += [
            f'| {t["name"][i]} | {setting[i]} | {col["energy_error_pct"][i]:+.2f} | '
            f'{col["soc_rmse_pt"][i]:.2f} |'
            for i in worst
        ]
        lines.append('')
    lines += ['Figures: ' + ', '.join(FIGURES), '']
    _figures(folder, col, ok, setting)
    out = folder / 'summary.md'
    out.write_text('\n'.join(lines))
    return out


def _figures(folder: Path, col: Dict[str, np.ndarray], ok, setting) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    settings = sorted(set(setting))
    masks = {s: ok & np.asarray([x == s for x in setting]) for s in settings}
    fig, ax = plt.subplots(figsize=(7, 4))
    for s in settings:
        e = col['energy_error_pct'][masks[s]]
        e = e[np.isfinite(e)]
        if len(e):
            ax.hist(e, bins=min(40, max(5, len(e) // 3)), alpha=0.6, label=s)
    ax.set_xlabel('model energy error vs measured [%]')
    ax.set_ylabel('drives')
    ax.set_title('Energy error distribution')
    if len(settings) > 1:
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(folder / FIGURES[0], dpi=110)
    plt.close(fig)
    for name, key, label in (
        (FIGURES[1], 'battery_temp_c', 'mean battery temperature [degC]'),
        (FIGURES[2], 'mean_speed_kmh', 'mean speed [km/h]'),
    ):
        fig, ax = plt.subplots(figsize=(7, 4))
        for s in settings:
            m = masks[s]
            ax.scatter(col[key][m], col['model_wh_per_km'][m], s=12, marker='x',
                       label=f'model ({s})')  # fmt: skip
        m = ok
        ax.scatter(col[key][m], col['measured_wh_per_km'][m], s=14, c='k', label='measured')
        ax.set_xlabel(label)
        ax.set_ylabel('consumption [Wh/km]')
        ax.set_title('Consumption per drive')
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(folder / name, dpi=110)
        plt.close(fig)
