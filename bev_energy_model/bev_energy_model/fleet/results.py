"""The results of ``bev fleet`` on disk, streamed: memory stays bounded whatever the fleet size.

Every finished drive is appended at once to ``DIR/results.jsonl`` (one JSON row a line, flushed:
a crash or Ctrl-C loses nothing that was done) - the journal a re-run reads to skip what is done
(resume; ``--force`` starts a new journal: the old one is kept as ``results.jsonl.1``, ...).  At
the end (also after Ctrl-C) the journal is converted into ``results.parquet`` and
``results.csv`` in batches of :data:`BATCH` rows (pyarrow), the latest row of each (name,
setting) winning.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Any, Dict, Iterator, List, Sequence, Set, Tuple

from .drive import COLUMNS, INT_COLUMNS, TEXT_COLUMNS

JOURNAL = 'results.jsonl'
BATCH = 2000


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


class Journal:
    """Appends result rows to ``DIR/results.jsonl`` (see the module doc)."""

    def __init__(self, folder: Path, force: bool = False):
        self.path = Path(folder) / JOURNAL
        if force and self.path.exists():
            k = 1
            while self.path.with_name(f'{JOURNAL}.{k}').exists():
                k += 1
            os.replace(self.path, self.path.with_name(f'{JOURNAL}.{k}'))
        self._fh = open(self.path, 'a', encoding='utf-8')

    def done(self) -> Set[Tuple[str, str]]:
        """(name, setting) of the rows already there with status ok."""
        return {(r['name'], r['setting']) for r in read_journal(self.path) if r['status'] == 'ok'}

    def append(self, row: Dict[str, Any]) -> None:
        self._fh.write(json.dumps({k: _clean(v) for k, v in row.items()}) + '\n')
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


def read_journal(path: Path) -> Iterator[Dict[str, Any]]:
    """The rows of a journal (a torn last line - the process was killed while writing - is
    skipped)."""
    if not Path(path).exists():
        return
    with open(path, encoding='utf-8') as fh:
        for line in fh:
            try:
                row = json.loads(line)
            except ValueError:
                continue
            if isinstance(row, dict) and 'name' in row and 'setting' in row:
                yield row


def _latest_offsets(path: Path) -> List[int]:
    """Line numbers of the latest row of each (name, setting) (the index holds one small tuple
    per drive, not the rows)."""
    latest: Dict[Tuple[str, str], int] = {}
    for i, row in enumerate(read_journal(path)):
        latest[(row['name'], row['setting'])] = i
    return sorted(latest.values())


def write_tables(folder: Path, extra_columns: Sequence[str] = ()) -> int:
    """results.parquet and results.csv from the journal (see the module doc); the row count."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder = Path(folder)
    path = folder / JOURNAL
    keep = set(_latest_offsets(path))
    cols = list(COLUMNS[:3]) + list(extra_columns) + list(COLUMNS[3:])
    fields = []
    for c in cols:
        if c in TEXT_COLUMNS:
            fields.append(pa.field(c, pa.string()))
        elif c in INT_COLUMNS:
            fields.append(pa.field(c, pa.int64()))
        elif c in extra_columns:
            fields.append(pa.field(c, pa.string()))
        else:
            fields.append(pa.field(c, pa.float64()))
    schema = pa.schema(fields)
    tmp_pq = folder / 'results.parquet.tmp'
    tmp_csv = folder / 'results.csv.tmp'
    n = 0
    writer = pq.ParquetWriter(tmp_pq, schema)
    try:
        with open(tmp_csv, 'w', newline='', encoding='utf-8') as fh:
            out = csv.writer(fh)
            out.writerow(cols)
            batch: List[Dict[str, Any]] = []

            def flush():
                data = {c: [_typed(r.get(c), schema.field(c).type) for r in batch] for c in cols}
                writer.write_table(pa.table(data, schema=schema))
                for r in batch:
                    out.writerow(['' if r.get(c) is None else r.get(c) for c in cols])
                batch.clear()

            for i, row in enumerate(read_journal(path)):
                if i not in keep:
                    continue
                batch.append(row)
                n += 1
                if len(batch) >= BATCH:
                    flush()
            if batch:
                flush()
    finally:
        writer.close()
    os.replace(tmp_pq, folder / 'results.parquet')
    os.replace(tmp_csv, folder / 'results.csv')
    return n


def _typed(v, typ):
    import pyarrow as pa

    if v is None:
        return None
    if typ == pa.string():
        return str(v)
    if typ == pa.int64():
        return int(v)
    return float(v)
