"""``bev replay``: re-run the energy model and the EKF over a recorded drive and record the new
outputs beside the inputs, so other settings can be tried on yesterday's drive.

``bev replay BAG --out OUT``: one drive into the output bag OUT.
``bev replay A B C --out DIR``: several drives in order, one output bag per input under DIR,
named after the input (``DIR/A``, ...; the folder name, or the stem of a ``.mcap`` file), each
replay as ``bev replay X --out DIR/X`` would run it (its own recorded parameters).
``--state-file S``: the EKF loads S if it is there and saves its state into S at the end of
each complete replay, so a drive continues where the previous one ended; the rest between two
drives is the time between their stamps (``bev import-tum`` stamps a trip in absolute time).
Each input is a new drive (ekf_node ``state_resume`` new_drive: a start before the saved stamp -
logs overlapping in time - counts as no rest).  An interrupted replay leaves S as it was before
that drive.
"""

from __future__ import annotations

import json
from pathlib import Path
import sys

from bev_energy_model.commands import argtypes
from bev_energy_model.pipeline import registry


def register(sub):
    p = sub.add_parser(
        'replay',
        help='re-run the model and the EKF over a recorded bag',
        description='Play a bag (recorded by bev run / bev import-tum / rosbag2) '
        'into the energy model and the EKF and record inputs and new '
        'outputs into another bag.',
    )
    p.add_argument(
        'bags',
        nargs='+',
        metavar='BAG',
        help='input bag folder or .mcap file; several: replayed in order (see --out)',
    )
    p.add_argument(
        '--out',
        required=True,
        help='output bag folder; with several input bags the folder that gets one output bag '
        'per input, named after it',
    )
    p.add_argument(
        '--state-file',
        default=None,
        metavar='PATH',
        help="the EKF's persistent state: loaded if present, saved at the end of each complete "
        'replay (several bags: carried from one drive to the next)',
    )
    p.add_argument(
        '--rate',
        type=argtypes.speed_factor,
        help='pace at X times the recorded time (default: as fast as the consumers keep up)',
    )
    p.add_argument('--overwrite', action='store_true', help='replace an existing output bag')
    p.add_argument(
        '-p',
        dest='params',
        action='append',
        default=[],
        metavar='NODE:PARAM:=VALUE',
        help=f'override a node parameter (nodes: {", ".join(registry.REPLAY_NODES)}); repeatable',
    )
    p.add_argument(
        '--ignore-recorded-parameters',
        action='store_true',
        help="don't start from the energy_model / soc_ekf parameters that `bev run` "
        'saved in BAG/summary.json (default: use them; -p overrides single values)',
    )
    p.add_argument(
        '--route',
        default=None,
        metavar='ROUTE.csv',
        help='a route plan (bev route from-trip / the plan CSV): the arrival node publishes it '
        'latched on route_plan and its arrival estimates at 1 Hz of drive time; both recorded '
        '(in place of any recorded ones; several bags: the same plan for each)',
    )
    p.add_argument(
        '--timeout-s',
        type=argtypes.positive_seconds,
        default=3600.0,
        help='give up after this long [s] (a stall ends the replay much earlier: see README)',
    )
    p.set_defaults(func=main)


def recorded_parameters(bag: str) -> dict:
    """{node: {param: value}} of the stages a replay runs again (energy_model, soc_ekf) from
    ``BAG/summary.json`` as `bev run` writes it ({} when there is none or it has no parameters)."""
    path = Path(bag)
    summary = (path if path.is_dir() else path.parent) / 'summary.json'
    try:
        data = json.loads(summary.read_text())
    except (OSError, ValueError):
        return {}
    params = data.get('parameters') if isinstance(data, dict) else None
    if not isinstance(params, dict):
        return {}
    return {
        n: dict(v)
        for n, v in params.items()
        if n in registry.REPLAYED_STAGES and isinstance(v, dict)
    }


def bag_name(bag) -> str:
    """The name of a replay's output for input ``bag`` (a folder's name, a .mcap file's stem)."""
    p = Path(bag)
    return p.stem if p.suffix == '.mcap' and not p.is_dir() else p.name


def main(args) -> int:
    bags = list(args.bags)
    if args.state_file is not None and Path(args.state_file).is_dir():
        print(
            f'bev replay: error: --state-file {args.state_file} is a directory (a file path is '
            'expected)',
            file=sys.stderr,
        )
        return 2
    if len(bags) == 1:
        return _replay_one(args, bags[0], args.out)
    names = [bag_name(b) for b in bags]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        print(
            f'bev replay: error: several input bags are named {", ".join(dup)}: their outputs '
            f'under {args.out} would collide',
            file=sys.stderr,
        )
        return 2
    outs = [Path(args.out) / n for n in names]
    ins = {Path(b).resolve() for b in bags}
    for o in [Path(args.out)] + outs:
        if o.resolve() in ins:
            print(f'bev replay: error: the output {o} is an input bag', file=sys.stderr)
            return 2
    for k, (bag, out) in enumerate(zip(bags, outs), start=1):
        print(f'bev replay: [{k}/{len(bags)}] {bag} -> {out}', flush=True)
        code = _replay_one(args, bag, str(out))
        if code:
            more = (
                f'; state file {args.state_file} holds the state after the last complete drive'
                if args.state_file
                else ''
            )
            print(
                f'bev replay: error: stopped at {bag} ({k} of {len(bags)}){more}', file=sys.stderr
            )
            return code
    return 0


def _replay_one(args, bag: str, out_path: str) -> int:
    """One input bag into the output bag ``out_path``; the exit code."""
    from bev_energy_model.bag.paths import OutputError, check_bag_output
    from bev_energy_model.commands.run import format_summary, report_end
    from bev_energy_model.errors import StartupError
    from bev_energy_model.pipeline.builders import ReplaySource, build_replay, replay_nodes
    from bev_energy_model.pipeline.overrides import (
        declared_defaults,
        parse_overrides,
        recorded_defaults,
        resolve_overrides,
    )
    from bev_energy_model.pipeline.runner import execute

    route = getattr(args, 'route', None)
    try:  # before any work: never the input (resolved; its folder for a .mcap), only a bag
        check_bag_output(
            out_path, overwrite=args.overwrite, inputs=[bag] + ([route] if route else [])
        )
    except OutputError as exc:
        print(f'bev replay: error: {exc}', file=sys.stderr)
        return 2
    if route is not None:
        from bev_energy_model.commands.run import route_error

        why = route_error(route)
        if why:
            print(f'bev replay: error: {why}', file=sys.stderr)
            return 2
    try:
        given = parse_overrides(args.params, nodes=registry.REPLAY_NODES)
    except StartupError as exc:
        print(f'bev replay: error: {exc}', file=sys.stderr)
        return 2
    # the input bag is opened once: what the replay needs from it is read here and passed on
    try:
        source = ReplaySource.open(bag)
    except StartupError as exc:
        print(f'bev replay: error: {exc}', file=sys.stderr)
        return 2
    for name, why in source.unplayable.items():
        print(f'bev replay: warning: not playing {name}: {why}', file=sys.stderr)
    try:
        overrides = resolve_overrides(given, replay_nodes(source.with_ekf, route is not None))
    except StartupError as exc:
        source.close()
        print(f'error: {exc}', file=sys.stderr)
        return 2
    if not args.ignore_recorded_parameters:
        rec = recorded_parameters(bag)
        if rec:
            nodes = [n for n in registry.REPLAYED_STAGES if source.with_ekf or n != 'soc_ekf']
            before = {n: dict(v) for n, v in overrides.items()}
            overrides, dropped = recorded_defaults(rec, nodes, overrides)
            used = [
                (n, k, v)
                for n, ps in overrides.items()
                for k, v in ps.items()
                if n in nodes and k not in before.get(n, {})
            ]
            shown = [f'{n}:{k}:={v}' for n, k, v in used if declared_defaults(n).get(k) != v]
            print(
                f"bev replay: the recorded run's {len(used)} parameters applied (-p overrides "
                f'single values, --ignore-recorded-parameters drops them); not at their defaults: '
                f'{", ".join(shown) or "none"}'
            )
            if dropped:
                print(
                    'bev replay: recorded parameters not applied '
                    f'(no such node or parameter here): '
                    f'{", ".join(dropped)}'
                )
    if args.state_file is not None and source.with_ekf:
        from bev_energy_model.commands.run import state_file_overrides

        state_file_overrides(overrides, args.state_file)
    code, ok, s = execute(
        lambda: build_replay(
            source, out_path, overrides, rate=args.rate, overwrite=args.overwrite, route=route
        ),
        timeout_s=args.timeout_s,
    )
    if code and not s:
        return code
    out = Path(out_path)
    (out / 'summary.json').write_text(json.dumps(s, indent=2) + '\n')
    print(format_summary(s))
    inp = s.get('input') or {}
    if inp:
        print(
            f'input            {inp["messages_played"]} of {inp["messages_expected"]} messages, '
            f'{inp["played_s"]:.1f} of {inp["bag_s"]:.1f} s of the bag'
            + ('' if inp['complete'] else f' ({inp["reason"]})')
        )
    partial = bool(inp) and not inp['complete']
    if partial:
        print(
            f'bev replay: error: the input bag was only partly played ({inp["reason"]})',
            file=sys.stderr,
        )
    return report_end('bev replay', s, ok and not partial, code)
