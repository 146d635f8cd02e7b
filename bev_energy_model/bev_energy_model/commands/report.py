"""``bev report``: figures (PNG) and a summary (summary.json, summary.md) of a recorded drive;
with several bags also a comparison table (comparison.md, comparison.json) and each bag's own
report in ``DIR/<bagname>/``."""

from __future__ import annotations

import json
from pathlib import Path
import sys


def register(sub):
    p = sub.add_parser(
        'report',
        help='figures and a summary of recorded drives',
        description='Figures (speed/grade, wheel vs battery power, SOC, range, current '
        'and voltage, energy breakdown) and summary.json/summary.md of a bag '
        'recorded by bev run, bev replay or bev import-tum.  With several '
        'bags: DIR/comparison.md and comparison.json, one row per bag, and '
        "each bag's report in DIR/<bagname>/.",
    )
    p.add_argument('bags', nargs='+', metavar='BAG', help='bag folder(s) or .mcap file(s)')
    p.add_argument('--out', required=True, help='output folder')
    prog = p.add_mutually_exclusive_group()
    prog.add_argument(
        '--progress',
        dest='progress',
        action='store_true',
        default=None,
        help='always show the progress bar (after 1.5 s)',
    )
    prog.add_argument(
        '--no-progress', dest='progress', action='store_false', help='never show the progress bar'
    )
    p.set_defaults(func=main)


def _err(text):
    print(f'bev report: error: {text}', file=sys.stderr)


#: names in DIR that a bag's report folder may not take
RESERVED = ('comparison.json', 'comparison.md')


def _unique_names(bags):
    """A distinct report folder name per bag: the bag's name, else ``<name>_2``, ``_3``... (the
    first free one: ``x/a y/a z/a_2`` give a, a_2, a_2_2); '.' and '..' by the folder's real
    name; compared case-insensitively (a case-insensitive file system would merge them)."""
    from bev_energy_model.bag.paths import resolve

    names, taken = [], {r.casefold() for r in RESERVED}
    for b in bags:
        p = Path(b)
        if p.name in ('', '.', '..'):
            p = resolve(p)
        base = (p.stem if p.suffix == '.mcap' else p.name) or 'bag'
        name, k = base, 1
        while name.casefold() in taken:
            k += 1
            name = f'{base}_{k}'
        taken.add(name.casefold())
        names.append(name)
    return names


def main(args) -> int:
    try:
        from bev_energy_model.report import ReportError, build_report
        from bev_energy_model.report.extract import work_estimate
        from bev_energy_model.report.figures import FIGURE_WORK, FIGURES
        from bev_energy_model.report.markdown import comparison_markdown, comparison_row
        from bev_energy_model.report.progress import Planned, Progress
        from bev_energy_model.report.summary import jsonable
    except ImportError as exc:  # matplotlib / numpy / rclpy missing
        _err(f'cannot load the report ({exc}); source env.sh')
        return 2
    from bev_energy_model.bag.paths import OutputError, check_report_output

    out = Path(args.out)
    many = len(args.bags) > 1
    names = _unique_names(args.bags)
    targets = [out / n for n in names] if many else [out]
    files = ['summary.json', 'summary.md'] + [name for name, _fn in FIGURES]
    try:  # before any work: never into the bag, never over files that are not a report's
        earlier = check_report_output(out, targets, args.bags, files)
    except OutputError as exc:
        _err(str(exc))
        return 2
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _err(f'{out}: cannot create the output folder ({exc.strerror or exc})')
        return 2
    progress = Progress('bev report', enabled=args.progress)
    # plan the whole batch up front (message counts from the bags' summaries, plus the figures),
    # so that the bar moves forward only
    plan = [work_estimate(b) + FIGURE_WORK * len(FIGURES) for b in args.bags]
    progress.add_total(sum(plan))
    rows, failed, summaries = [], 0, []
    try:
        for bag, name, budget, old in zip(args.bags, names, plan, earlier):
            progress.set_label(
                f'report {name}' + (f' ({len(summaries) + 1}/{len(args.bags)})' if many else '')
            )
            target = out / name if many else out
            part = Planned(progress, budget)
            try:
                s = build_report(bag, target, progress=part)
            except ReportError as exc:
                failed += 1
                _err(str(exc))
                rows.append({'bag': name, 'path': str(bag), 'error': str(exc)})
                summaries.append(None)
                part.finish()
                continue
            except OSError as exc:
                failed += 1
                _err(f'{target}: cannot write the report ({exc.strerror or exc})')
                rows.append({'bag': name, 'path': str(bag), 'error': str(exc)})
                summaries.append(None)
                part.finish()
                continue
            part.finish()
            # figures an earlier report of ours drew there and this one did not: not left stale
            made = {'summary.json', 'summary.md', *s['figures']}
            for f in old:
                if f.name not in made:
                    f.unlink(missing_ok=True)
            summaries.append(s)
            # the row is named by the report folder: bags of the same name stay apart
            rows.append({**comparison_row(s), 'bag': name})
    except KeyboardInterrupt:
        progress.close()
        return 130
    progress.close()
    for _bag, name, s in zip(args.bags, names, summaries):
        if s is None:
            continue
        target = out / name if many else out
        d, e = s.get('drive', {}), s.get('energy', {})
        dist = d.get('distance_km')
        whkm = e.get('wh_per_km')
        print(
            f'{name}: {"-" if dist is None else f"{dist:.2f} km"}, '
            f'{"-" if whkm is None else f"{whkm:.1f} Wh/km"}; {len(s["figures"])} figures, '
            f'summary {target / "summary.md"}'
        )
        for topic, what in (s.get('missing') or {}).items():
            print(f'  missing {topic}: no {what}')
        for fig, why in (s.get('figures_skipped') or {}).items():
            print(f'  skipped {fig}: {why}')
        if s.get('range') and not s['range'].get('truth_known'):
            print(f'  range error not computed: {s["range"].get("truth_reason")}')
    if many:
        (out / 'comparison.json').write_text(json.dumps(jsonable(rows), indent=2) + '\n')
        (out / 'comparison.md').write_text(comparison_markdown(rows))
        print(f'comparison: {out / "comparison.md"} ({len(rows) - failed} of {len(rows)} bags)')
    return 2 if failed else 0
