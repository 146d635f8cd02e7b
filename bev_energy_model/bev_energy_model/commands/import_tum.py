"""``bev import-tum``: convert a TUM BMW i3 trip into a rosbag2 MCAP bag.

    bev import-tum TRIP.csv --out BAG [--start-time T] [--current-sign charging|discharging]
                   [--base-load-w W] [--overwrite]

Topics and conventions: see bev_energy_model.bag.tum_import.  It prints which header cell gave
which quantity, the time base used, the empty cells and the messages they withheld, and what it
flagged.  Bad input prints one error line to stderr and returns 2.
"""

from __future__ import annotations

import argparse
import math
import sys

from bev_energy_model.commands import argtypes

HELP = 'convert a TUM BMW i3 trip CSV into a bag (drive samples, battery, temperatures, BMS SoC)'


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser('import-tum', help=HELP, description=HELP)
    p.add_argument('trip', metavar='TRIP.csv', help='a TripXnn.csv of the TUM i3 data set')
    p.add_argument('--out', required=True, metavar='BAG', help='bag folder to create')
    p.add_argument(
        '--base-load-w',
        type=argtypes.aux_power_w,
        default=None,
        metavar='W',
        help='constant low-voltage base load added to the HVAC power (default 430 W)',
    )
    p.add_argument(
        '--start-time',
        default=None,
        metavar='T',
        help="the trip's start in absolute time: ISO 8601 (2019-06-25T13:21:14 is Europe/Berlin "
        "local time, as the data set's; add Z or +02:00 for another zone) or epoch seconds "
        "(default: the trip's Date in Overview.csv beside the CSV)",
    )
    p.add_argument(
        '--current-sign',
        choices=('charging', 'discharging'),
        default='charging',
        help="what + means in the file's current column (default charging, as the data set "
        'records it); the sign is checked against the drive either way',
    )
    p.add_argument(
        '--overwrite', action='store_true', help='replace BAG if it holds a bag (only its files)'
    )
    p.set_defaults(func=main)
    return p


def _err(msg: str) -> int:
    print(f'bev import-tum: error: {msg}', file=sys.stderr)
    return 2


def main(args) -> int:
    from pathlib import Path

    if args.base_load_w is not None and not (
        math.isfinite(args.base_load_w) and args.base_load_w >= 0
    ):
        return _err(f'--base-load-w must be a finite value >= 0, got {args.base_load_w}')
    from bev_energy_model.bag.paths import OutputError, check_bag_output

    trip = Path(args.trip)
    if not trip.is_file():
        return _err(f'{trip}: no such file')
    try:  # before any work: never the trip or its folder, only a bag of ours is replaced
        check_bag_output(
            args.out, overwrite=args.overwrite, inputs=[trip, trip.parent / 'Overview.csv']
        )
    except OutputError as exc:
        return _err(str(exc))
    try:
        from bev_energy_model.bag.tum_import import import_tum, replay_parameters

        res = import_tum(
            trip,
            args.out,
            base_load_w=args.base_load_w,
            overwrite=args.overwrite,
            start_time=args.start_time,
            current_sign=args.current_sign,
        )
    except (ValueError, UnicodeDecodeError) as exc:
        return _err(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    except OSError as exc:
        return _err(f'{exc.filename or args.out}: {exc.strerror or exc}')
    print(
        f'{res.trip}: {res.samples} samples, {sum(res.counts.values())} messages -> {res.out_path}'
    )
    print(f'time base: {res.epoch_source}')
    print(f'file: {res.encoding}; columns read:')
    for k, v in res.columns.items():
        print(f'  {k:<12} <- {v}')
    print(
        f'replay defaults: {res.out_path / "summary.json"} (bev replay applies them: '
        + ', '.join(
            f'{n}:{k}:={v}' for n, ps in replay_parameters().items() for k, v in ps.items()
        )
        + ')'
    )
    for k, v in res.counts.items():
        held = res.withheld.get(k)
        print(f'  {k:<28} {v}' + (f'  ({held} not published: value missing)' if held else ''))
    if res.missing:
        print('empty cells: ' + ', '.join(f'{k} {v}' for k, v in res.missing.items()))
    for f in res.flags:
        print(f'flagged: {f}')
    return 0
