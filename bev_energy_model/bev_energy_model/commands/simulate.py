"""``bev simulate``: run the backward energy model over a drive cycle.

    bev simulate --vehicle NAME|FILE --cycle NAME|FILE [--rate-hz R] [--repeat N]
                 [--soc0 X] --out DIR

Writes ``DIR/timeseries.csv`` (``SimResult.to_csv``: every per-step field of the core's field
table, one row per sample; column names carry the units) and ``DIR/summary.json``, and prints a
short summary.  Bad inputs print one error line to stderr and return 2.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys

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
        type=float,
        default=None,
        metavar='R',
        help='resample the cycle linearly to R Hz before simulating',
    )
    p.add_argument(
        '--repeat', type=int, default=1, metavar='N', help='run the cycle N times back to back'
    )
    p.add_argument(
        '--soc0',
        type=float,
        default=None,
        metavar='X',
        help="initial SOC, fraction 0..1 (default: the preset's soc_initial)",
    )
    p.add_argument('--out', required=True, metavar='DIR', help='output folder (created if needed)')
    p.set_defaults(func=main)
    return p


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
        if args.rate_hz is not None:
            cyc = resample(cyc, args.rate_hz)
        if args.repeat is not None and args.repeat != 1:
            cyc = repeat(cyc, args.repeat)
        if args.soc0 is not None and not 0.0 <= args.soc0 <= 1.0:
            return _err(f'--soc0 must be a fraction in [0, 1], got {args.soc0}')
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
        res.to_csv(out / 'timeseries.csv')
        with open(out / 'summary.json', 'w', encoding='utf-8') as fh:
            json.dump(_json_clean(summ), fh, indent=2, sort_keys=False)
            fh.write('\n')
    except OSError as exc:
        return _err(f'cannot write to {out}: {exc}')
    L = summ['losses_wh']
    ev = {k: v for k, v in summ['limit_events'].items() if v}
    print(f'{veh.name} on {cyc.name}: {summ["distance_km"]:.2f} km in {summ["duration_s"]:.0f} s')
    print(
        f'  battery {summ["battery_energy_wh"]:.1f} Wh = {summ["wh_per_km"]:.1f} Wh/km '
        f'(regen {summ["regen_wh"]:.1f} Wh), SOC {summ["soc_start"]:.4f} -> {summ["soc_end"]:.4f}'
    )
    print(
        f'  losses Wh: motor {L["motor"]:.1f}, gearbox {L["gearbox"]:.1f}, '
        f'battery {L["battery"]:.1f}, '
        f'friction brakes {L["friction_brakes"]:.1f}; aux {summ["aux_wh"]:.1f}'
    )
    print(f'  limit events: {ev if ev else "none"}; shortfall {summ["shortfall_wh"]:.2f} Wh')
    print(f'  wrote {out / "timeseries.csv"} and {out / "summary.json"}')
    return 0
