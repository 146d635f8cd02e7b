#!/usr/bin/env python3
"""A 10^6-row drive cycle through the offline tools: what it costs (issue 18 item 14: a 10^6-row
CSV took 35 s and 2 GB in `bev simulate`).

Each phase runs in a fresh child process, so its peak resident memory (ru_maxrss, minus the
child's RSS after the imports) is its own: parsing the CSV (``load_cycle``); ``simulate`` (the
SOC floor binds after ~20 % of this 28-h cycle, so most of it runs in the scalar loop); writing
``timeseries.csv``.  Baseline, measured the same way: the scalar loop storing its rows as it did
before (a list of tuples, then ``zip(*rows)``) over the same samples.

Usage (in a shell that sourced env.sh):  python bench/bench_large.py [--rows 1000000]
"""

import argparse
import json
from pathlib import Path
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bev_energy_model'))

from bev_energy_model.core import load_cycle, load_vehicle, simulate  # noqa: E402
from bev_energy_model.core.model import SIM_FIELDS, SimResult, _prep  # noqa: E402
from bev_energy_model.core.model.fields import INT_FIELDS  # noqa: E402
from bev_energy_model.core.model.streaming import _scalar_step  # noqa: E402


def old_loop(P, t, v, dt, th, aux, s0):
    """The scalar loop's storage before issue 18: a list of tuples, then zip(*rows)."""
    tl, vl, dtl, thl, al = t.tolist(), v.tolist(), dt.tolist(), th.tolist(), aux.tolist()
    rows = []
    soc, vrc, q, dist, vprev = s0, 0.0, 0.0, 0.0, 0.0
    for k in range(len(tl)):
        vals, soc, vrc, q, dist = _scalar_step(
            P, vprev, vl[k], dtl[k], thl[k], al[k], soc, vrc, q, tl[k], dist, s0, None
        )
        vprev = vl[k]
        rows.append(vals)
    cols = list(zip(*rows))
    d = {
        f: np.asarray(c, dtype=np.int64 if f in INT_FIELDS else float)
        for f, c in zip(SIM_FIELDS, cols)
    }
    return SimResult(**d, solver='scalar loop (old storage)')


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def phase(name: str, csv: Path) -> dict:
    """One phase in this (child) process: time and peak memory above the start."""
    veh = load_vehicle('bmw_i3_2014')
    P = _prep(veh)
    cyc = load_cycle(csv) if name != 'load' else None
    base = _rss_mb()
    t0 = time.perf_counter()
    out = {}
    if name == 'load':
        load_cycle(csv)
    elif name == 'simulate':
        r = simulate(veh, cyc.time_s, cyc.speed_mps)
        out['solver'] = r.solver
        out['soc_end'] = float(r.soc[-1])
    elif name == 'baseline':
        n = len(cyc)
        dt = np.r_[0.0, np.diff(cyc.time_s)]
        r = old_loop(P, cyc.time_s, cyc.speed_mps, dt, np.zeros(n), np.full(n, P.aux), P.soc0)
        out['soc_end'] = float(r.soc[-1])
    elif name == 'csv':
        r = simulate(veh, cyc.time_s, cyc.speed_mps)
        base = _rss_mb()
        t0 = time.perf_counter()
        r.to_csv(csv.parent / 'timeseries.csv')
        out['bytes'] = (csv.parent / 'timeseries.csv').stat().st_size
    out.update(seconds=time.perf_counter() - t0, peak_mb=_rss_mb() - base)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--rows', type=int, default=1_000_000)
    ap.add_argument('--phase', help=argparse.SUPPRESS)
    ap.add_argument('--csv', help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.phase:
        print(json.dumps(phase(a.phase, Path(a.csv))))
        return
    n = a.rows
    with tempfile.TemporaryDirectory() as d:
        csv = Path(d) / 'big.csv'
        t = np.arange(n) * 0.1
        v = 10.0 + 5.0 * np.sin(t / 30.0)
        with open(csv, 'w') as fh:
            fh.write('time_s,speed_mps\n')
            fh.write('\n'.join(f'{x:.1f},{y:.4f}' for x, y in zip(t, v)) + '\n')
        res = {}
        for name in ('baseline', 'simulate', 'load', 'csv'):
            p = subprocess.run(
                [sys.executable, __file__, '--phase', name, '--csv', str(csv)],
                capture_output=True,
                text=True,
                check=True,
            )
            res[name] = json.loads(p.stdout.strip().splitlines()[-1])
    b, s = res['baseline'], res['simulate']
    print(f'{n:,} rows, preset bmw_i3_2014; simulate solver: {s["solver"]}')
    print(f'{"":40s}{"time":>10s}{"peak RSS":>12s}{"x baseline":>12s}')
    name = 'baseline: scalar loop, list of tuples'
    print(f'{name:40s}{b["seconds"]:9.2f}s{b["peak_mb"]:9.0f} MB{1.0:12.2f}')
    print(
        f'{"simulate() now":40s}{s["seconds"]:9.2f}s{s["peak_mb"]:9.0f} MB'
        f'{s["seconds"] / b["seconds"]:12.2f}'
    )
    ld, c = res['load'], res['csv']
    print(f'{"load_cycle (CSV parse + rules)":40s}{ld["seconds"]:9.2f}s{ld["peak_mb"]:9.0f} MB')
    print(f'{"timeseries.csv":40s}{c["seconds"]:9.2f}s{c["bytes"] / 1e6:9.0f} MB on disk')
    print(
        f'memory now / baseline: {s["peak_mb"] / b["peak_mb"]:.2f}; '
        f'SOC at the end now {s["soc_end"]:.6f}, baseline {b["soc_end"]:.6f}'
    )


if __name__ == '__main__':
    main()
