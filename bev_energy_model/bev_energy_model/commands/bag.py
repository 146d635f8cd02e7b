"""``bev bag``: inspect and repair rosbag2 MCAP bags.

    bev bag info BAG                     topics, types, counts, duration
    bev bag repair BAG [--out DIR] [--overwrite]
                                         copy every intact chunk of a damaged bag into a new
                                         bag and say what was lost (chunks, messages, times)

Bad input prints one error line to stderr and returns 2.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import sys

HELP = 'inspect (info) or recover (repair) a rosbag2 MCAP bag'


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser('bag', help=HELP, description=HELP)
    sub = p.add_subparsers(dest='bag_command', metavar='VERB')
    pi = sub.add_parser('info', help='topics, types, message counts and duration of a bag')
    pi.add_argument('bag', metavar='BAG', help='bag folder or .mcap file')
    pi.set_defaults(func=info_main)
    pr = sub.add_parser(
        'repair',
        help='copy every intact chunk of a damaged bag (writer killed, corrupt chunks, lost '
        'summary) into a new bag and report what was lost',
    )
    pr.add_argument('bag', metavar='BAG', help='bag folder or .mcap file')
    pr.add_argument(
        '--out', metavar='DIR', default=None, help='new bag folder (default BAG_repaired)'
    )
    pr.add_argument(
        '--overwrite',
        action='store_true',
        help='replace DIR if it holds a bag (only the files its metadata names)',
    )
    pr.set_defaults(func=repair_main)
    p.set_defaults(func=lambda args: _err('missing verb: info or repair', 'bev bag'))
    return p


def _err(msg: str, prog: str = 'bev bag') -> int:
    print(f'{prog}: error: {msg}', file=sys.stderr)
    return 2


def _time(ns) -> str:
    if ns is None:
        return '-'
    return (
        _dt.datetime.fromtimestamp(ns * 1e-9, _dt.UTC).strftime('%Y-%m-%d %H:%M:%S.%f')[:-3]
        + ' UTC'
    )


def info_main(args) -> int:
    from bev_energy_model.bag.reader import BagError, info

    try:
        d = info(args.bag)
    except BagError as exc:
        return _err(str(exc), 'bev bag info')
    except OSError as exc:
        return _err(f'{args.bag}: {exc.strerror or exc}', 'bev bag info')
    print(f'bag:        {d["path"]}')
    print(f'file:       {d["file"]}')
    print(f'writer:     {d["library"]}')
    print(
        f'indexed:    {"yes" if d["indexed"] else "no (run bev bag repair)"}; metadata.yaml: '
        f'{"yes" if d["metadata_yaml"] else "no"}'
    )
    print(f'duration:   {d["duration_s"]:.3f} s')
    print(f'log time:   {d["log_time"][1]}')
    print(f'start:      {_time(d["start_ns"])}')
    print(f'end:        {_time(d["end_ns"])}')
    print(f'messages:   {d["message_count"]}')
    print('topics:')
    width = max([len(t['name']) for t in d['topics']] + [5])
    for t in d['topics']:
        print(f'  {t["name"]:<{width}}  {t["count"]:>9}  {t["type"]}')
    return 0


def repair_main(args) -> int:
    from bev_energy_model.bag.paths import OutputError
    from bev_energy_model.bag.reader import BagError
    from bev_energy_model.bag.repair import RepairReport, repair_bag

    rep = RepairReport()
    try:
        _kept, out = repair_bag(args.bag, args.out, overwrite=args.overwrite, report=rep)
    except (BagError, OutputError) as exc:
        return _err(str(exc), 'bev bag repair')
    except OSError as exc:
        return _err(f'{exc.filename or args.bag}: {exc.strerror or exc}', 'bev bag repair')
    for line in rep.lines():
        print(line)
    print(f'repaired bag: {out}')
    return 0
