"""``bev simulate``: run the backward energy model over a drive cycle.

    bev simulate --vehicle NAME|FILE --cycle NAME|FILE [--rate-hz R] [--repeat N]
                 [--soc0 X] [--no-timeseries] --out DIR

Writes ``DIR/timeseries.csv`` (``SimResult.to_csv``: every per-step field of the core's field
table, one row per sample; column names carry the units) and ``DIR/summary.json``, and prints a
short summary.  Bad inputs print one error line to stderr and return 2: the cycle is checked by
the model's input rules (core/inputs.py: the same the model node applies), its size after
resampling and repeating is estimated before anything is allocated (at most
core.inputs.MAX_SAMPLES); numeric options go through commands/argtypes.py.  A run above
LARGE_RUN samples says what it will cost first (measured here, bench/bench_large.py: simulate
1-15 us and 0.5-0.8 kB per sample, timeseries.csv ~0.3-0.4 kB and ~20 us per row).  A cycle
without distance prints "- (no distance)" for Wh/km (summary.json: null).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys

from bev_energy_model.commands import argtypes

HELP = 'simulate a vehicle preset over a drive cycle (energy, losses, SOC)'


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser('simulate', help=HELP, description=HELP)
    p.add_argument(
        '--vehicle',
        required=True,
        metavar='NAME|FILE',
        help='shipped preset name (e.g. bmw_i3_2014, bmw_i3_2014_epa) or a YAML file',
    )
    p.add_argument(
        '--cycle',
        required=True,
        metavar='NAME|FILE',
        help='udds, hwfet, us06 or a CSV file time_s,speed_mps[,grade_rad]',
    )
    p.add_argument(
        '--rate-hz',
        type=argtypes.rate_hz,
        default=None,
        metavar='R',
        help='resample the cycle linearly to R Hz before simulating',
    )
    p.add_argument(
        '--repeat',
        type=argtypes.repeat_count,
        default=1,
        metavar='N',
        help='run the cycle N times back to back',
    )
    p.add_argument(
        '--soc0',
        type=argtypes.fraction,
        default=None,
        metavar='X',
        help="initial SOC, fraction 0..1 (default: the preset's soc_initial)",
    )
    p.add_argument('--out', required=True, metavar='DIR', help='output folder (created if needed)')
    p.add_argument(
        '--no-timeseries',
        action='store_true',
        help='write only summary.json (timeseries.csv takes ~0.4 kB and ~20 us per sample)',
    )
    p.set_defaults(func=main)
    return p


#: above this many samples bev simulate says up front what the run will cost
LARGE_RUN = 200_000


def _err(msg: str) -> int:
    print(f'bev simulate: error: {msg}', file=sys.stderr)
    return 2


def _json_clean(x):
    if isinstance(x, dict):
        return {k: _json_clean(v) for k, v in x.items()}
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def main(args) -> int:
    from bev_energy_model.bag.paths import OutputError, check_simulate_output
    from bev_energy_model.core import (
        CycleError,
        PresetError,
        load_cycle,
        load_vehicle,
        repeat,
        resample,
        simulate,
        summarize,
    )

    try:  # before any work: never an input, never over files that are not a simulate output
        check_simulate_output(args.out, args.cycle, args.vehicle)
    except OutputError as exc:
        return _err(str(exc))
    try:
        veh = load_vehicle(args.vehicle)
        cyc = load_cycle(args.cycle)
        # the size first (resample / repeat refuse more than MAX_SAMPLES before allocating)
        if args.rate_hz is not None:
            cyc = resample(cyc, args.rate_hz)
        if args.repeat is not None and args.repeat != 1:
            cyc = repeat(cyc, args.repeat)
        n = len(cyc)
        if n > LARGE_RUN:
            print(
                f'bev simulate: {n:,} samples: up to ~{n * 0.8e-6:.1f} GB of memory, '
                + (
                    'summary only'
                    if args.no_timeseries
                    else f'timeseries.csv ~{n * 0.3e-6:.1f} GB (~{n * 20e-6:.0f} s to write; '
                    '--no-timeseries skips it)'
                ),
                file=sys.stderr,
            )
        res = simulate(
            veh, cyc.time_s, cyc.speed_mps, cyc.grade_rad, cyc.aux_power_w, soc0=args.soc0
        )
    except (PresetError, CycleError, ValueError) as exc:
        return _err(str(exc))
    summ = summarize(res)
    summ['cycle'] = cyc.name
    summ['vehicle_source'] = veh.source
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        if not args.no_timeseries:
            res.to_csv(out / 'timeseries.csv')
        with open(out / 'summary.json', 'w', encoding='utf-8') as fh:
            json.dump(_json_clean(summ), fh, indent=2, sort_keys=False)
            fh.write('\n')
    except OSError as exc:
        return _err(f'cannot write to {out}: {exc}')
    L = summ['losses_wh']
    ev = {k: v for k, v in summ['limit_events'].items() if v}
    whkm = summ['wh_per_km']
    per_km = f'{whkm:.1f} Wh/km' if math.isfinite(whkm) else '- (no distance)'
    print(f'{veh.name} on {cyc.name}: {summ["distance_km"]:.2f} km in {summ["duration_s"]:.0f} s')
    print(
        f'  battery {summ["battery_energy_wh"]:.1f} Wh = {per_km} '
        f'(regen {summ["regen_wh"]:.1f} Wh), SOC {summ["soc_start"]:.4f} -> {summ["soc_end"]:.4f}'
    )
    print(
        f'  losses Wh: motor {L["motor"]:.1f}, gearbox {L["gearbox"]:.1f}, '
        f'battery {L["battery"]:.1f}, '
        f'friction brakes {L["friction_brakes"]:.1f}; aux {summ["aux_wh"]:.1f}'
    )
    print(f'  limit events: {ev if ev else "none"}; shortfall {summ["shortfall_wh"]:.2f} Wh')
    if args.no_timeseries:
        print(f'  wrote {out / "summary.json"}')
    else:
        print(f'  wrote {out / "timeseries.csv"} and {out / "summary.json"}')
    return 0
