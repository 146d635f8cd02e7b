"""paths: where a command may write, checked before any work, and what ``--overwrite`` may delete.

Every command that writes (``bev run``, ``replay``, ``import-tum``, ``bag repair``, ``report``,
``simulate``, the recorder node's ``output``) goes through this module:

* **Only what we own is deleted or replaced.**  A bag folder owns its ``metadata.yaml``, the
  files that metadata names (plain names inside the folder: :func:`reader.metadata_files`) and a
  ``summary.json`` written by ``bev run`` / ``bev replay`` (recognised by its content).  Nothing
  is ever removed by pattern (``*.mcap``, ``*.yaml``): a ``my_vehicle.yaml``, a ``precious_0.mcap``
  the metadata does not name, a README or a report sub-folder stay where they are.  A report
  folder owns its ``summary.json`` (a report's), ``summary.md`` and the figures that summary
  lists; a ``bev simulate`` folder its ``summary.json`` and ``timeseries.csv``.
* **An output is never an input.**  The output is refused when it is, contains, or lies inside an
  input, compared as resolved paths (symlinks, ``..``, relative spellings); a ``.mcap`` file input
  stands for its folder too when that folder is its bag (``metadata.yaml`` beside it) -- so
  ``bev replay b1/b1_0.mcap --out b1`` is refused.  (``bev report`` may write *inside* the bag it
  reports on, ``BAG/report``, never into the bag folder itself.)
* **Foreign folders are refused**, with and without ``--overwrite``: a non-empty folder that is
  not a bag (bag outputs), or that holds files of those names we did not write (report /
  simulate outputs); an existing file where a folder is wanted.
* **Checked before any work**: the folder (or its nearest existing parent) must be a folder we can
  create files in -- tried with a real temporary file, so a read-only mount, a path under a
  regular file or a missing permission fails at once, not after the drive.
* **Replacing a bag is staged**: the new bag is written into a staging folder inside the old one
  (``new-bag.partial-*``, same file system) and moved in only once it is complete
  (:meth:`BagOutput.commit`); a crash or a failed run leaves the old bag as it was (and what was
  written of the new one in the staging folder, for ``bev bag repair``).

Errors are :class:`OutputError` (a ``ValueError``), one line meant for the user.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
import os
from pathlib import Path
import tempfile
from typing import Callable, Iterable, List, Optional, Sequence, Union

PathLike = Union[str, 'os.PathLike[str]']

STAGING_PREFIX = 'new-bag.partial-'


class OutputError(ValueError):
    """An output path that must not or cannot be written; the text is one line."""


# -- resolved paths and their relations ---------------------------------------------------------
def resolve(path: PathLike) -> Path:
    """Absolute path with symlinks and ``..`` resolved (also for parts that do not exist)."""
    return Path(os.path.abspath(os.path.expanduser(os.fspath(path)))).resolve()


def _inside(a: Path, b: Path) -> bool:
    """``a`` is ``b`` or lies somewhere below it (both resolved)."""
    return a == b or b in a.parents


def check_not_input(
    out: PathLike,
    inputs: Iterable[PathLike],
    option: str = '--out',
    allow_inside: bool = False,
    hint: str = '',
) -> None:
    """OutputError when ``out`` is, contains, or (unless ``allow_inside``) lies inside an input
    or, for a file input in a bag folder (``metadata.yaml`` beside it), that folder."""
    o = resolve(out)
    raw = [i for i in inputs if i is not None]
    where = f'write the output elsewhere{f" ({hint})" if hint else ""}'
    areas = []
    for i in raw:
        p = resolve(i)
        areas.append((p, f'the input {i}'))
        if p.is_file() and (p.parent / 'metadata.yaml').is_file():
            areas.append((p.parent, f'the bag folder of the input {i}'))
    for a, what in areas:
        if o == a:
            raise OutputError(f'{option} {out} is {what}: {where}')
    for a, what in areas:
        if _inside(a, o):
            raise OutputError(f'{option} {out} contains {what}: {where}')
    if not allow_inside:
        for a, what in areas:
            if _inside(o, a):
                raise OutputError(f'{option} {out} lies inside {what}: {where}')


# -- can we write there at all ------------------------------------------------------------------
def _nearest_existing(p: Path) -> Path:
    q = p
    while not os.path.lexists(q) and q != q.parent:
        q = q.parent
    return q


def probe_writable(folder: PathLike, option: str = '--out') -> None:
    """OutputError unless files can be created in ``folder`` (when it exists) or in its nearest
    existing parent (when it does not): a real temporary file is created and removed."""
    p = Path(os.path.abspath(os.fspath(folder)))
    base = p if p.is_dir() else _nearest_existing(p)
    if not base.is_dir():
        what = 'is a file' if base.exists() else 'does not exist'
        if base == p:
            raise OutputError(f'{option} {folder}: {base} {what}, not a folder')
        raise OutputError(f'{option} {folder}: cannot be created ({base} {what}, not a folder)')
    try:
        fd, tmp = tempfile.mkstemp(prefix='.bev-write-test-', dir=base)
    except OSError as exc:
        where = '' if base == p else f' (in {base})'
        raise OutputError(
            f'{option} {folder}: cannot write there{where}: {exc.strerror or exc}'
        ) from None
    os.close(fd)
    os.unlink(tmp)


# -- what a folder of ours holds ----------------------------------------------------------------
def _json(path: Path):
    try:
        if path.stat().st_size > 64 << 20:
            return None
        return json.loads(path.read_text(encoding='utf-8'))
    except (OSError, ValueError):
        return None


def is_run_summary(path: Path) -> bool:
    """``path`` is a summary.json that ``bev run`` / ``bev replay`` wrote."""
    d = _json(path)
    return isinstance(d, dict) and {'samples_published', 'parameters', 'replay'} <= set(d)


def is_report_summary(path: Path) -> bool:
    """``path`` is a summary.json that ``bev report`` wrote."""
    d = _json(path)
    return (
        isinstance(d, dict)
        and {'figures', 'figures_skipped', 'drive', 'energy'} <= set(d)
        and isinstance(d['figures'], list)
    )


def is_simulate_summary(path: Path) -> bool:
    """``path`` is a summary.json that ``bev simulate`` wrote."""
    d = _json(path)
    return isinstance(d, dict) and {'energy_balance_residual_wh', 'solver', 'losses_wh'} <= set(d)


def is_comparison(path: Path) -> bool:
    """``path`` is a comparison.json that ``bev report`` wrote (a list of rows with 'bag')."""
    d = _json(path)
    return isinstance(d, list) and all(isinstance(r, dict) and 'bag' in r for r in d)


def _is_timeseries(path: Path) -> bool:
    try:
        with open(path, encoding='utf-8', errors='replace') as fh:
            return fh.readline(4096).startswith('time_s,dt_s,')
    except OSError:
        return False


def bag_owned_files(folder: PathLike) -> List[Path]:
    """The files of the bag in ``folder`` (metadata.yaml, the files it names, a run summary.json);
    BagError when there is no readable metadata.yaml or it names a file outside the folder."""
    from bev_energy_model.bag.reader import metadata_files, read_metadata

    f = Path(folder)
    info = read_metadata(f)
    owned = [f / 'metadata.yaml'] + metadata_files(f, info)
    if is_run_summary(f / 'summary.json'):
        owned.append(f / 'summary.json')
    return owned


def _listing(folder: Path, limit: int = 4) -> str:
    try:
        names = sorted(c.name + ('/' if c.is_dir() else '') for c in folder.iterdir())
    except OSError:
        return '?'
    more = f', ... ({len(names)} entries)' if len(names) > limit else ''
    return ', '.join(names[:limit]) + more


def _is_empty_dir(p: Path) -> bool:
    try:
        return p.is_dir() and next(p.iterdir(), None) is None
    except OSError:
        return False


# -- bag outputs --------------------------------------------------------------------------------
@dataclass
class BagOutput:
    """A checked bag output: the folder, and when it replaces a bag of ours, that bag's files.
    :meth:`begin` gives the folder to write into (the final one, or a staging folder inside
    it); :meth:`commit` moves the finished files in, replacing only what the old bag owned."""

    path: Path
    replaces: bool = False
    owned: List[Path] = field(default_factory=list)
    staging: Optional[Path] = None

    def begin(self) -> Path:
        if not self.replaces:
            self.path.mkdir(parents=True, exist_ok=True)
            return self.path
        self.staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=self.path))
        return self.staging

    def free_name(self, name: str) -> str:
        """``name`` unless a file of that name is there and not the old bag's own (then
        ``<stem>.<k><suffix>``, the first free k)."""
        if not self.replaces:
            return name
        owned = {p.name for p in self.owned}
        stem, suffix = os.path.splitext(name)
        cand, k = name, 0
        while os.path.lexists(self.path / cand) and cand not in owned:
            k += 1
            cand = f'{stem}.{k}{suffix}'
        return cand

    def commit(self, files: Sequence[str]) -> None:
        """Move ``files`` (names; ``metadata.yaml`` last) from the staging folder into the bag
        folder, after removing the files the old bag owned (its metadata.yaml first, so a crash
        half-way never leaves old metadata describing new files)."""
        if self.staging is None:
            return
        try:  # what the old bag owns now (its metadata may have changed while we wrote)
            owned = bag_owned_files(self.path)
        except Exception:  # noqa: BLE001 - gone or unreadable: nothing of it to remove
            owned = []
        new = set(files)
        meta = self.path / 'metadata.yaml'
        if meta in owned:
            meta.unlink(missing_ok=True)
        for p in owned:
            if p.name not in new and p != meta:
                p.unlink(missing_ok=True)
        for name in sorted(new, key=lambda n: n == 'metadata.yaml'):
            os.replace(self.staging / name, self.path / name)
        try:
            self.staging.rmdir()
        except OSError:
            pass
        self.staging = None


def check_bag_output(
    out: PathLike,
    *,
    overwrite: bool = False,
    inputs: Iterable[PathLike] = (),
    option: str = '--out',
) -> BagOutput:
    """Check a bag folder to be written (see the module doc); OutputError when it must not or
    cannot be.  Nothing is created or deleted here."""
    from bev_energy_model.bag.reader import BagError

    p = Path(out)
    check_not_input(p, inputs, option)
    if os.path.lexists(p) and not p.exists():
        raise OutputError(f'{option} {out}: a broken symbolic link')
    if not p.exists():
        probe_writable(p, option)
        return BagOutput(p)
    if not p.is_dir():
        raise OutputError(
            f'{option} {out} is an existing file, not a bag folder'
            + ('; --overwrite replaces only bag folders' if overwrite else '')
            + ': choose another --out'
        )
    if _is_empty_dir(p):
        probe_writable(p, option)
        return BagOutput(p)
    if (p / 'metadata.yaml').is_file():
        try:
            owned = bag_owned_files(p)
        except BagError as exc:
            raise OutputError(f'{option} {out}: not replacing it ({exc})') from None
        if not overwrite:
            raise OutputError(f'{option} {out}: a bag is already there (--overwrite replaces it)')
        probe_writable(p, option)
        return BagOutput(p, True, owned)
    if any(p.glob('*.mcap')):
        raise OutputError(
            f'{option} {out} holds an unindexed bag (.mcap without metadata.yaml: a recorder '
            'that was killed?): recover it with `bev bag repair`, or choose another --out'
        )
    raise OutputError(
        f'{option} {out} is not a bag folder (it holds {_listing(p)}); '
        + ('--overwrite replaces only bags: ' if overwrite else '')
        + 'choose another --out'
    )


# -- folders of files (report, simulate, run --no-record) -----------------------------------------
Owner = Callable[[Path], List[str]]


def check_files_output(
    out: PathLike,
    files: Sequence[str],
    owned: Owner,
    *,
    inputs: Iterable[PathLike] = (),
    overwrite: bool = True,
    allow_inside_input: bool = False,
    what: str = 'output',
    writer: str = 'we',
    option: str = '--out',
) -> List[Path]:
    """Check a folder into which ``files`` (names) will be written: not an input, not a bag
    folder, and every one of ``files`` already there is ours (``owned(folder)`` lists the names
    of ours there); ``overwrite`` False refuses to replace even those.  Returns the paths of
    ours that are there (the caller may remove those it does not write again)."""
    p = Path(out)
    inputs = list(inputs)
    hint = f'e.g. {Path(out) / what.split()[0]}' if allow_inside_input else ''
    check_not_input(p, inputs, option, allow_inside=allow_inside_input, hint=hint)
    for name in files:  # none of the files written may be an input (e.g. a cycle CSV)
        check_not_input(p / name, inputs, option, allow_inside=True)
    if os.path.lexists(p) and not p.exists():
        raise OutputError(f'{option} {out}: a broken symbolic link')
    if not p.exists():
        probe_writable(p, option)
        return []
    if not p.is_dir():
        raise OutputError(f'{option} {out} is an existing file, not a folder: choose another')
    if (p / 'metadata.yaml').is_file():
        raise OutputError(
            f"{option} {out} is a bag folder: the {what} would replace or mix with the bag's "
            f'own files; write it to a folder of its own (e.g. {Path(out) / what.split()[0]})'
        )
    mine = set(owned(p))
    present = [n for n in files if os.path.lexists(p / n)]
    foreign = [n for n in present if n not in mine]
    if foreign:
        raise OutputError(
            f'{option} {out} already holds {", ".join(foreign)}, which {writer} did not write: '
            'not replacing it; choose another folder'
        )
    if present and not overwrite:
        raise OutputError(
            f'{option} {out} already holds a {what} ({", ".join(present)}; --overwrite '
            'replaces it)'
        )
    probe_writable(p, option)
    return [p / n for n in sorted(mine) if os.path.lexists(p / n)]


def report_owned(folder: Path) -> List[str]:
    """Names of a report of ours in ``folder``: summary.json (a report's), summary.md and the
    figures it lists; comparison.json / .md of a comparison."""
    names: List[str] = []
    s = folder / 'summary.json'
    if is_report_summary(s):
        names += ['summary.json', 'summary.md']
        d = _json(s)
        names += [f for f in d['figures'] if isinstance(f, str) and '/' not in f and f]
    if is_comparison(folder / 'comparison.json'):
        names += ['comparison.json', 'comparison.md']
    return names


def simulate_owned(folder: Path) -> List[str]:
    """Names of a ``bev simulate`` output of ours in ``folder``."""
    names = []
    if is_simulate_summary(folder / 'summary.json'):
        names.append('summary.json')
    if _is_timeseries(folder / 'timeseries.csv'):
        names.append('timeseries.csv')
    return names


def run_summary_owned(folder: Path) -> List[str]:
    return ['summary.json'] if is_run_summary(folder / 'summary.json') else []


def file_inputs(*names: Optional[str]) -> List[str]:
    """Those of ``names`` (``--cycle``, ``--vehicle``: a shipped name or a path) that are files."""
    return [n for n in names if n and os.path.isfile(n)]


# -- one call per command -----------------------------------------------------------------------
def check_run_output(out: PathLike, overwrite: bool, record: bool, inputs=()) -> None:
    """``bev run``: a bag folder (recording), or a folder for ``summary.json`` only."""
    if record:
        check_bag_output(out, overwrite=overwrite, inputs=inputs)
    else:
        check_files_output(
            out,
            ['summary.json'],
            run_summary_owned,
            inputs=inputs,
            overwrite=overwrite,
            what='run summary',
            writer='bev run',
        )


def check_report_output(
    out: PathLike, targets: Sequence[PathLike], bags: Sequence[PathLike], files: Sequence[str]
) -> List[List[Path]]:
    """``bev report``: each bag's report folder (``targets``, holding ``files``) and, for several
    bags, the comparison in ``out``; a report may lie inside the bag it reports on (``BAG/report``)
    but never be the bag folder.  Returns per target the files of an earlier report there."""
    if len(targets) > 1 or Path(targets[0]) != Path(out):
        check_files_output(
            out,
            ['comparison.json', 'comparison.md'],
            report_owned,
            inputs=bags,
            allow_inside_input=True,
            what='report',
            writer='bev report',
        )
    return [
        check_files_output(
            t,
            list(files),
            report_owned,
            inputs=bags,
            allow_inside_input=True,
            what='report',
            writer='bev report',
        )
        for t in targets
    ]


def check_simulate_output(out: PathLike, cycle: Optional[str], vehicle: Optional[str]) -> None:
    """``bev simulate``: timeseries.csv and summary.json; a previous simulate output is replaced
    (the command has always done that), anything else of those names is refused."""
    check_files_output(
        out,
        ['timeseries.csv', 'summary.json'],
        simulate_owned,
        inputs=file_inputs(cycle, vehicle),
        what='simulation output',
        writer='bev simulate',
    )
