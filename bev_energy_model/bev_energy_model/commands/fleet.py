"""``bev fleet run`` / ``bev fleet sweep``: many logged drives re-estimated on Dask (see
bev_energy_model/fleet and the README's section).

Settings per drive, lowest rank first: the nodes' defaults; what the drive's recording says
(a bag's ``summary.json`` parameters - bev run's, bev import-tum's; a TUM trip file: the
parameters bev import-tum would write for it) unless ``--ignore-recorded-parameters``; ``-p``;
a sweep's values.  As bev replay does, a real trip's model starts at its first BMS SoC unless a
soc0 is given.  Resolved here (the parameter tables are the nodes'); the workers get plain
values and run core.chain, no rclpy.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
import signal
import sys
import time
from typing import Dict, List, Tuple

from bev_energy_model.commands import argtypes

STAGES = ('energy_model', 'soc_ekf')


def register(sub):
    p = sub.add_parser(
        'fleet',
        help='re-estimate many logged drives on Dask (one table out)',
        description='Re-run the estimation chain (model, calibration, EKF, range) offline over '
        'many drives on a local Dask cluster or a scheduler; one results table.',
    )
    fsub = p.add_subparsers(dest='fleet_command', metavar='{run,sweep}')
    run = fsub.add_parser('run', help='every drive once, with the settings given')
    sweep = fsub.add_parser(
        'sweep', help='every drive under each value of --param (a column per parameter)'
    )
    for q in (run, sweep):
        q.add_argument(
            'inputs',
            nargs='+',
            metavar='INPUT',
            help='TUM trip CSV, bag (folder or .mcap), a folder of them, or a glob',
        )
        q.add_argument('--out', required=True, help='results folder (created; resumed)')
        g = q.add_mutually_exclusive_group()
        g.add_argument('--workers', type=argtypes.worker_count,
                       help='local cluster of N worker processes '
                       '(default: one per core)')  # fmt: skip
        g.add_argument('--scheduler', metavar='tcp://HOST:PORT', help='a running Dask scheduler')
        q.add_argument(
            '--scheduler-timeout-s',
            type=argtypes.positive_seconds,
            default=10.0,
            help='give up on an unreachable --scheduler after this long (default 10 s)',
        )
        q.add_argument(
            '-p',
            dest='params',
            action='append',
            default=[],
            metavar='NODE:PARAM:=VALUE',
            help=f'override a parameter (nodes: {", ".join(STAGES)}); repeatable',
        )
        q.add_argument('--force', action='store_true', help='re-run drives already done')
        q.add_argument(
            '--ignore-recorded-parameters',
            action='store_true',
            help="don't start from the parameters the drive's summary.json (or a trip file's "
            'import) says',
        )
        q.add_argument('--no-figures', action='store_true', help='no summary figures')
        q.set_defaults(func=main)
    sweep.add_argument(
        '--param',
        dest='sweep',
        action='append',
        required=True,
        metavar='NODE:PARAM:=V1,V2,...',
        help='values to sweep; several --param: every combination',
    )
    run.set_defaults(sweep=[])
    p.set_defaults(func=lambda a: (p.print_help(), 2)[1])


def _err(text: str) -> int:
    print(f'bev fleet: error: {text}', file=sys.stderr)
    return 2


def parse_sweep(items: List[str]) -> List[Tuple[str, str, list]]:
    """``node:param:=a,b,c`` -> [(node, param, [values])] (values typed as -p types them)."""
    from bev_energy_model.errors import StartupError
    from bev_energy_model.pipeline.overrides import parse_value

    out = []
    for item in items:
        if ':=' not in item or ':' not in item.split(':=', 1)[0]:
            raise StartupError(f'bad --param {item!r}: expected node:param:=v1,v2,...')
        lhs, vals = item.split(':=', 1)
        node, _, param = lhs.rpartition(':')
        if node not in STAGES:
            raise StartupError(f'bad --param {item!r}: node must be one of {", ".join(STAGES)}')
        values = [parse_value(v.strip()) for v in vals.split(',') if v.strip()]
        if not values:
            raise StartupError(f'bad --param {item!r}: no values')
        out.append((node, param, values))
    return out


class Resolver:
    """Per-node parameter values -> core.chain.ChainSettings (checked against the nodes' tables;
    cached: a fleet has few distinct settings)."""

    def __init__(self):
        from bev_energy_model.pipeline import registry
        from bev_energy_model.pipeline.overrides import declared_defaults

        self.decl = {n: declared_defaults(n) for n in STAGES}
        self.params = {n: {p.name: p for p in registry.params(n)} for n in STAGES}
        self._cache: Dict[str, object] = {}

    def settings(self, overrides: Dict[str, Dict]):
        """(ChainSettings, soc0 given to the model?) for resolved per-node overrides."""
        from bev_energy_model.core.chain import ChainSettings
        from bev_energy_model.core.vehicle import PresetError, load_vehicle
        from bev_energy_model.errors import StartupError
        from bev_energy_model.nodes.ekf_params import filter_config, range_config

        key = json.dumps(overrides, sort_keys=True)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        values = {}
        for n in STAGES:
            v = dict(self.decl[n])
            for k, x in overrides.get(n, {}).items():
                param = self.params[n].get(k)
                if param is None:
                    if k == 'use_sim_time':
                        continue
                    raise StartupError(f'node {n} has no parameter {k}')
                why = param.check(x)
                if why:
                    raise StartupError(f'{n}:{why}')
                v[k] = float(x) if isinstance(param.default, float) else x
            values[n] = v
        try:
            veh = load_vehicle(values['soc_ekf']['vehicle'])
            cfg, _ = filter_config(veh, values['soc_ekf'])
            rc = range_config(values['soc_ekf'])
            load_vehicle(values['energy_model']['vehicle'])
        except (PresetError, ValueError, TypeError, OSError) as exc:
            raise StartupError(str(exc)) from None
        out = (
            ChainSettings(values['energy_model'], values['soc_ekf'], veh, cfg, rc),
            'soc0' in overrides.get('energy_model', {}),
        )
        self._cache[key] = out
        return out


def check_out(out: str, inputs: List[str]) -> Path:
    """The results folder: never an input, never a file, never a folder of something else."""
    from bev_energy_model.bag.paths import OutputError, check_not_input, probe_writable
    from bev_energy_model.fleet.results import JOURNAL

    p = Path(out)
    check_not_input(p, inputs, '--out')
    if p.exists() and not p.is_dir():
        raise OutputError(f'--out {out} is an existing file, not a folder: choose another --out')
    if p.is_dir() and any(p.iterdir()) and not (p / JOURNAL).exists():
        raise OutputError(
            f'--out {out} is a folder that holds something else (no {JOURNAL} of a fleet run): '
            'choose another --out'
        )
    probe_writable(p, '--out')
    p.mkdir(parents=True, exist_ok=True)
    return p


class _Stop:
    """SIGINT and SIGTERM during a fleet run: the first one raises KeyboardInterrupt where the
    main thread is (run_tasks cancels what runs and keeps what is done); later ones are noted and
    ignored until the journal is closed and the tables are written (a second Ctrl-C, or a job
    scheduler's TERM after an INT, interrupted writing results.parquet otherwise).  Exit code
    128 + the first signal's number (130 for SIGINT, 143 for SIGTERM).  Outside the main thread
    nothing is installed (Python's defaults stay)."""

    def __init__(self):
        self.signum = None
        self.armed = True  # False once the drives are done: a signal then only gets noted
        self._old = {}

    def __enter__(self):
        import threading

        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._on_signal)
        return self

    def _on_signal(self, signum, frame):
        if self.signum is None:
            self.signum = signum
            if self.armed:
                raise KeyboardInterrupt
        print(
            f'bev fleet: {signal.Signals(signum).name} again: already stopping, writing what is '
            'done', file=sys.stderr, flush=True,
        )  # fmt: skip

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False

    @property
    def exit_code(self) -> int:
        return 128 + int(self.signum or signal.SIGINT)


def main(args) -> int:
    with _Stop() as stop:
        try:
            code = _main(args, stop)
        except KeyboardInterrupt:  # outside run_tasks (starting the cluster): nothing ran
            print(
                'bev fleet: interrupted while starting: the rows of earlier runs are kept in the '
                'journal (run again to resume)', file=sys.stderr,
            )  # fmt: skip
            return stop.exit_code
    return code


def _main(args, stop: _Stop) -> int:
    from bev_energy_model.bag.paths import OutputError
    from bev_energy_model.commands.replay import recorded_parameters
    from bev_energy_model.errors import StartupError
    from bev_energy_model.fleet import inputs as fin
    from bev_energy_model.fleet.drive import Task
    from bev_energy_model.fleet.results import Journal, write_tables
    from bev_energy_model.fleet.runner import FleetError, connect, run_tasks
    from bev_energy_model.fleet.summary import write_summary
    from bev_energy_model.pipeline.overrides import (
        parse_overrides,
        recorded_defaults,
        resolve_overrides,
    )
    from bev_energy_model.report.progress import Progress

    t0 = time.monotonic()
    try:
        given = resolve_overrides(parse_overrides(args.params, nodes=STAGES), STAGES)
        sweep = parse_sweep(args.sweep)
        resolver = Resolver()
    except StartupError as exc:
        return _err(str(exc))
    drives = fin.unique_names(fin.expand_inputs(args.inputs))
    if not drives:
        return _err('no drives in the inputs')
    try:
        out = check_out(args.out, [p for _, p in drives])
    except OutputError as exc:
        return _err(str(exc))
    combos = list(itertools.product(*[v for _, _, v in sweep])) or [()]
    sweep_cols = [f'{n}:{k}' for n, k, _ in sweep]

    def setting_of(combo) -> Tuple[str, Dict[str, Dict]]:
        over = {n: dict(v) for n, v in given.items()}
        for (n, k, _), val in zip(sweep, combo):
            over.setdefault(n, {})[k] = val
        label = ','.join(f'{c}={v}' for c, v in zip(sweep_cols, combo)) or 'default'
        return label, over

    # the settings are checked before any work (a bad -p or --param value: one error)
    try:
        for combo in combos:
            resolver.settings(resolve_overrides(setting_of(combo)[1], STAGES))
    except StartupError as exc:
        return _err(str(exc))
    journal = Journal(out, force=args.force)
    done = set() if args.force else journal.done()

    def tasks():
        for name, path in drives:
            if not args.ignore_recorded_parameters:
                if path.lower().endswith('.csv'):
                    rec = fin_trip_parameters()
                else:
                    rec = recorded_parameters(path)
            else:
                rec = {}
            for combo in combos:
                label, over = setting_of(combo)
                if (name, label) in done:
                    continue
                merged, _dropped = recorded_defaults(rec, STAGES, over)
                try:
                    settings, soc0_given = resolver.settings(resolve_overrides(merged, STAGES))
                except StartupError as exc:
                    journal.append(
                        _error_row(name, path, label, f'bad recorded parameters: {exc}',
                                   dict(zip(sweep_cols, map(str, combo)))))  # fmt: skip
                    continue
                yield Task(name, path, label, settings, soc0_given,
                           dict(zip(sweep_cols, map(str, combo))))  # fmt: skip

    total = sum(1 for n, _ in drives for c in combos if (n, setting_of(c)[0]) not in done)
    skipped = len(drives) * len(combos) - total
    if skipped:
        print(f'bev fleet: {skipped} drive(s) already done in {out} (resume; --force re-runs)')
    stats = {'done': 0, 'errors': 0, 'interrupted': False}
    workers_text = ''
    if total:
        try:
            client, cluster = connect(args.workers, args.scheduler, args.scheduler_timeout_s)
        except FleetError as exc:
            journal.close()
            return _err(str(exc))
        try:
            nw = len(client.scheduler_info().get('workers', {}))
            workers_text = (
                f'scheduler {args.scheduler} ({nw} workers)'
                if args.scheduler
                else f'a local cluster of {nw} workers'
            )
            print(f'bev fleet: {total} drive(s) on {workers_text}', flush=True)
            with Progress('fleet', total=total) as prog:
                stats = run_tasks(client, tasks(), total, journal.append, progress=prog)
        finally:
            stop.armed = False  # from here on a signal waits for the tables
            try:
                client.close()
                if cluster is not None:
                    cluster.close()
            except Exception:  # noqa: BLE001 - closing after Ctrl-C may find it half gone
                pass
    journal.close()
    n = write_tables(out, sweep_cols)
    if not args.no_figures and n:
        write_summary(out, time.monotonic() - t0, workers_text or 'no workers (all done)',
                      stats['interrupted'])  # fmt: skip
    print(
        f'bev fleet: {stats["done"]} drive(s) run, {stats["errors"]} error row(s); {n} rows in '
        f'{out}/results.parquet, results.csv' + ('' if args.no_figures else ', summary.md')
    )
    if stats['interrupted'] or stop.signum is not None:
        why = signal.Signals(stop.signum).name if stop.signum else 'interrupted'
        print(f'bev fleet: interrupted ({why}): the drives done are kept (run again to resume)',
              file=sys.stderr)  # fmt: skip
        return stop.exit_code
    return 1 if stats['errors'] else 0


def fin_trip_parameters() -> dict:
    from bev_energy_model.bag.tum_import import replay_parameters

    return replay_parameters()


def _error_row(name, path, setting, status, extra) -> dict:
    from bev_energy_model.fleet.drive import COLUMNS, INT_COLUMNS

    row = {c: None for c in COLUMNS}
    row.update({c: 0 for c in INT_COLUMNS})
    row.update(name=name, path=path, setting=setting, status=status)
    row.update(extra)
    return row
