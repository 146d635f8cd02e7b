"""``bev report``: figures and a summary of one recorded drive, or a comparison over many.

Modules:

* :mod:`.extract`  - bag -> numpy arrays per topic (:class:`~.extract.BagData`); the conversions
  from messages to arrays are pure functions, so they are tested without a bag.
* :mod:`.summary`  - the numbers (distance, Wh/km, energy breakdown, SOC per source and its RMSE,
  range error, limit events, rejected measurements) as a dict, and its Markdown rendering;
  the comparison table over many bags.
* :mod:`.figures`  - the PNG figures (matplotlib, Agg canvas: no display needed).
* :mod:`.progress` - a plain-text progress bar on stderr for work that takes more than ~1.5 s.

:func:`build_report` ties them together for one bag.
"""

from bev_energy_model.report.extract import BagData, ReportError, load_bag  # noqa: F401


def build_report(bag, out_dir, progress=None):
    """Read ``bag``, write ``out_dir``/{*.png, summary.json, summary.md}; returns the summary dict.
    Raises :class:`ReportError` (one line) for input that cannot be reported on."""
    import json
    from pathlib import Path

    from bev_energy_model.report import figures, markdown, summary

    out = Path(out_dir)
    data = load_bag(bag, progress=progress)
    out.mkdir(parents=True, exist_ok=True)
    s = summary.summarize(data)
    made, skipped = figures.make_all(data, s, out, progress=progress)
    s['figures'] = made
    s['figures_skipped'] = skipped
    (out / 'summary.json').write_text(json.dumps(summary.jsonable(s), indent=2) + '\n')
    (out / 'summary.md').write_text(markdown.to_markdown(s))
    return s
