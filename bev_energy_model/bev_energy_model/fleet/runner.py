"""The drives of ``bev fleet`` on a Dask cluster: an embedded local cluster (``workers`` processes,
one thread each: the chain is pure Python, so one drive per core) or a running scheduler.

:func:`connect` gives the client: a scheduler that does not answer within ``timeout_s`` is one
:class:`FleetError`.  :func:`run_tasks` submits the tasks with a bounded number in flight
(``4 x`` the cluster's threads: the driver never holds the whole fleet's futures or rows), writes
each row to the journal as it arrives, draws the progress bar (drives done / total, ETA), and on
Ctrl-C cancels what is still running and returns what is done.  A worker that dies mid-drive
(killed, out of memory) is Dask's to handle: the scheduler gives its drives to another worker
(``distributed.scheduler.allowed-failures``, 3 by default; a drive that killed that many workers
becomes an error row, ``KilledWorker``).
"""

from __future__ import annotations

import itertools
import logging
from typing import Callable, Iterable, List, Optional

from .drive import Task, empty_row, run_task

#: how long a scheduler address may take to answer [s]
SCHEDULER_TIMEOUT_S = 10.0

#: ``distributed.admin.low-level-log-length`` for a fleet run (Dask's default: 1000)
DEBUG_LOG_LENGTH = 16


def limit_debug_logs() -> None:
    """Keep Dask's developer logs short in this process.  Each connection keeps its last
    ``distributed.admin.low-level-log-length`` messages (default 1000) for debugging, and a
    submitted drive's message holds its pickled settings (~10 kB): the driver's memory grew with
    the fleet up to 1,000 drives (tracemalloc, scheduler in its own process: 1.3 MB at 50
    drives, 4.6 MB at 300, all of it those messages).  With 16 it stays flat
    (bench/bench_fleet.py, part 4)."""
    import dask

    dask.config.set({'distributed.admin.low-level-log-length': DEBUG_LOG_LENGTH})


class FleetError(Exception):
    """A fleet run that cannot start (one line)."""


def connect(
    workers: Optional[int] = None,
    scheduler: Optional[str] = None,
    timeout_s: float = SCHEDULER_TIMEOUT_S,
):
    """(client, cluster or None): a client of ``scheduler``, or of a new local cluster."""
    from distributed import Client, LocalCluster

    limit_debug_logs()

    if scheduler:
        try:
            client = Client(scheduler, timeout=f'{timeout_s}s', set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise FleetError(
                f'cannot reach the Dask scheduler {scheduler} within {timeout_s:g} s '
                f'({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ""})'
            ) from None
        return client, None
    import os

    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.ERROR,
        memory_limit=0,
    )
    return Client(cluster, set_as_default=False), cluster


def run_tasks(
    client,
    tasks: Iterable[Task],
    total: int,
    on_row: Callable[[dict], None],
    progress=None,
    max_inflight: Optional[int] = None,
) -> dict:
    """Run ``tasks`` (an iterable: consumed as slots free up) and hand each row to ``on_row``
    (in completion order).  Returns {'done', 'errors', 'interrupted'}."""
    from distributed import as_completed

    nthreads = max(1, sum(client.nthreads().values()))
    limit = max_inflight or 4 * nthreads
    it = iter(tasks)
    by_future = {}
    stats = {'done': 0, 'errors': 0, 'interrupted': False}
    ac = as_completed([], with_results=False, loop=client.loop)
    keys = itertools.count()

    def submit_more():
        while len(by_future) < limit:
            task = next(it, None)
            if task is None:
                return
            f = client.submit(run_task, task, pure=False, key=f'drive-{next(keys)}-{task.name}')
            by_future[f] = task
            ac.add(f)

    def label():
        return f'fleet {stats["done"]}/{total} drives ({stats["errors"]} errors)'

    submit_more()
    try:
        for fut in ac:
            task = by_future.pop(fut)
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - KilledWorker, a task that failed itself
                text = str(exc).splitlines()[0] if str(exc) else ''
                row = empty_row(task, f'error: {type(exc).__name__}: {text}'[:500])
            fut.release()
            on_row(row)
            stats['done'] += 1
            if row['status'] != 'ok':
                stats['errors'] += 1
            if progress is not None:
                progress.label = label()
                progress.advance(1)
            submit_more()
    except KeyboardInterrupt:
        stats['interrupted'] = True
        pending: List = list(by_future)
        if pending:
            client.cancel(pending, force=True)
    return stats
