"""Running sweep cells: serially in this process, or on a Dask cluster; results written as they finish.

Both drivers skip the cells already in the store, run the rest with
:func:`~sshc.tuning.cells.run_cell` and write each one as soon as it is back, so the table they
leave is the same cell for cell, bit for bit. The Dask driver starts a
``dask.distributed.LocalCluster`` with one single-threaded worker process per core (``workers``
to choose), or connects to an existing scheduler (``scheduler="tcp://host:8786"``); the workers
only compute, and this process writes every file, so they need no shared file system (only the
same sshc version: a cell refuses to run under another). Dask is imported here only.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Sequence
from typing import NamedTuple

from sshc._progress import ProgressFn
from sshc.tuning.cells import Cell, run_cell
from sshc.tuning.store import ResultStore

__all__ = ["CONNECT_TIMEOUT", "SweepRun", "run_dask", "run_serial", "run_sweep"]

#: How long to try to reach a scheduler before giving up.
CONNECT_TIMEOUT = "10s"
#: Seconds the local cluster gets to stop (its workers may be busy with a cell).
CLOSE_TIMEOUT = 10.0


class SweepRun(NamedTuple):
    """What a run did: cells run now, cells found done, the wall time (s) and the worker count."""

    ran: int
    skipped: int
    seconds: float
    workers: int


def _todo(cells: Sequence[Cell], store: ResultStore) -> list[Cell]:
    done = store.done()
    return [c for c in cells if c.key not in done]


def run_serial(cells: Sequence[Cell], store: ResultStore, progress: ProgressFn | None = None) -> SweepRun:
    """Run the cells not yet in ``store`` one after the other in this process."""
    start = time.perf_counter()
    todo = _todo(cells, store)
    for i, cell in enumerate(todo):
        store.write(cell, run_cell(cell))
        if progress is not None:
            progress(i + 1, len(todo), f"{cell.scenario} {cell.point}")
    return SweepRun(len(todo), len(cells) - len(todo), time.perf_counter() - start, 1)


def _dask() -> object:
    try:
        import dask.distributed
    except ImportError:
        raise ValueError(
            "a Dask sweep needs dask.distributed: pip install 'sshc[sweep]' (or --serial)"
        ) from None
    return dask.distributed


def run_dask(
    cells: Sequence[Cell],
    store: ResultStore,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    processes: bool = True,
    progress: ProgressFn | None = None,
) -> SweepRun:
    """Run the cells not yet in ``store`` on Dask, writing each as it completes.

    Parameters
    ----------
    workers : int, optional
        Workers of the local cluster (default: the machine's cores); not with ``scheduler``.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``) instead of a local cluster.
    processes : bool
        Local workers as processes (the default) or threads of this process.

    Raises
    ------
    ValueError
        Dask is not installed, or the scheduler cannot be reached (one line, naming it).
    """
    dd = _dask()
    start = time.perf_counter()
    todo = _todo(cells, store)
    skipped = len(cells) - len(todo)
    if scheduler is not None and workers is not None:
        raise ValueError("--workers: only for the local cluster (an existing cluster has its own workers)")
    if not todo:
        return SweepRun(0, skipped, time.perf_counter() - start, 0)
    for name in ("distributed", "distributed.scheduler", "distributed.nanny", "distributed.worker"):
        logging.getLogger(name).setLevel(logging.ERROR)
    cluster = None
    try:
        if scheduler is None:
            n = workers or os.cpu_count() or 1
            cluster = dd.LocalCluster(  # type: ignore[attr-defined]
                n_workers=n,
                threads_per_worker=1,
                processes=processes,
                dashboard_address=":0",
                silence_logs=logging.ERROR,
            )
            address = cluster
        else:
            address = scheduler
        try:
            client = dd.Client(address, timeout=CONNECT_TIMEOUT)  # type: ignore[attr-defined]
        except (OSError, TimeoutError, ValueError) as exc:
            raise ValueError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({exc})") from None
        with client:
            n_workers = len(client.scheduler_info().get("workers", {}))
            by_key = {c.key: c for c in todo}
            futures = [client.submit(run_cell, c, key=f"sshc-cell-{c.key}", pure=False) for c in todo]
            try:
                for i, future in enumerate(dd.as_completed(futures)):  # type: ignore[attr-defined]
                    try:
                        result = future.result()
                    except Exception as exc:  # raised on a worker: one line
                        raise ValueError(
                            f"a Dask worker failed on a cell ({type(exc).__name__}: {exc})"
                        ) from exc
                    cell = by_key[result.key]
                    store.write(cell, result)
                    future.release()
                    if progress is not None:
                        progress(i + 1, len(todo), f"{cell.scenario} {cell.point}")
            except BaseException:  # interrupted: leave no cell running on the cluster
                client.cancel(futures)
                raise
            n_workers = max(n_workers, len(client.scheduler_info().get("workers", {})))
    finally:
        if cluster is not None:
            cluster.close(timeout=CLOSE_TIMEOUT)
    return SweepRun(len(todo), skipped, time.perf_counter() - start, n_workers)


def run_sweep(
    cells: Sequence[Cell],
    store: ResultStore,
    *,
    serial: bool = False,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: ProgressFn | None = None,
) -> SweepRun:
    """:func:`run_serial` when ``serial``, else :func:`run_dask`."""
    if serial:
        if scheduler is not None or workers is not None:
            raise ValueError("--serial: runs in this process, without --workers or --scheduler")
        return run_serial(cells, store, progress)
    return run_dask(cells, store, workers=workers, scheduler=scheduler, progress=progress)
