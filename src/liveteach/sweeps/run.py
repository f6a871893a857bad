"""Running a sweep's cells on Dask distributed: a ``LocalCluster`` of one single-threaded worker
process per core by default, or an existing cluster (``scheduler="tcp://HOST:8786"``). Each
finished cell is one row of the table at once; a cell that raises, or whose worker dies, is a
row with its error, never a lost sweep.
"""
from __future__ import annotations

import json
import os
import shutil
import socket
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, Sequence

from liveteach.sweeps.experiments import EXPERIMENTS
from liveteach.sweeps.grid import Cell
from liveteach.sweeps.table import SweepTable, param_text

#: set in every worker process: one BLAS thread each (a worker per core), figures off-screen
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "MPLBACKEND": "Agg"}


def run_cell(experiment: str, params: dict, cell_id: str, runs_dir: str,
             keep_runs: bool = False) -> dict:
    """Run one cell and return its row (never raises for the run's own errors).

    The run's outputs go to ``runs_dir/cell_id``; they are removed after a run that meets its
    criteria unless ``keep_runs``, and kept after one that fails or raises (to look into).
    A folder left by an earlier attempt is moved aside first (nothing is deleted).

    The run uses one BLAS thread wherever it runs (in this process, a ``LocalCluster`` worker or
    a worker of someone's cluster): a matrix product summed by two threads rounds differently
    from one summed by one, so without the limit the same cell would give different rows in
    this process and on a cluster.
    """
    from threadpoolctl import threadpool_limits

    from liveteach.storage.session import move_aside

    folder = Path(runs_dir) / cell_id
    if folder.exists():
        move_aside(folder)
    row = {"cell_id": cell_id, "experiment": experiment,
           "params": json.dumps(params, sort_keys=True)}
    row.update({k: param_text(v) for k, v in params.items()})
    t0 = time.perf_counter()
    try:
        with threadpool_limits(limits=1):
            measures = EXPERIMENTS[experiment].run(dict(params), folder)
        row.update(error=None, traceback=None)
    except Exception as e:  # the row records it; the sweep goes on
        measures = {"success": False, "reasons": f"raised {type(e).__name__}: {e}"}
        row.update(error=f"{type(e).__name__}: {e}", traceback=traceback.format_exc())
    row.update(measures)
    row.update(wall_s=time.perf_counter() - t0, worker=f"{socket.gethostname()}:{os.getpid()}",
               finished_at=datetime.now(timezone.utc).isoformat(timespec="seconds"))
    if row["success"] and not keep_runs:
        shutil.rmtree(folder, ignore_errors=True)
    return row


def lost_cell_row(cell: Cell, error: BaseException) -> dict:
    """The row of a cell whose worker died or whose task could not run."""
    row = {"cell_id": cell.id, "experiment": cell.experiment,
           "params": json.dumps(cell.kwargs(), sort_keys=True)}
    row.update({k: param_text(v) for k, v in cell.params})
    row.update(success=False, reasons=f"lost: {type(error).__name__}: {error}",
               error=f"{type(error).__name__}: {error}", traceback="".join(
                   traceback.format_exception(error)), wall_s=None, worker=None,
               finished_at=datetime.now(timezone.utc).isoformat(timespec="seconds"))
    return row


#: Dask's nannies start each worker with glibc's ``MALLOC_TRIM_THRESHOLD_=65536`` (to hand freed
#: memory back to the system at once); a cell's many small numpy and MuJoCo allocations then cost
#: page faults, and a cell ran slower on a worker than in a plain process (measured:
#: docs/reliability.md). Our workers start without it: glibc's own adaptive threshold.
NANNY_CONFIG = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}


def local_cluster(n_workers: int | None = None, dashboard: bool = False):
    """A ``LocalCluster`` on 127.0.0.1: ``n_workers`` processes (default: one per core) of one
    thread each, started without Dask's memory-trim setting (:data:`NANNY_CONFIG`); the
    dashboard only if asked for, on 127.0.0.1."""
    import dask
    from distributed import LocalCluster

    with dask.config.set(NANNY_CONFIG):  # read by each nanny when it is made
        return LocalCluster(n_workers=n_workers or os.cpu_count() or 1, threads_per_worker=1,
                            processes=True, host="127.0.0.1",
                            dashboard_address="127.0.0.1:8787" if dashboard else None,
                            env=dict(WORKER_ENV))


def run_sweep(cells: Sequence[Cell], table: SweepTable, *, runs_dir, scheduler=None,
              n_workers: int | None = None, resume: bool = False, retry_errors: bool = False,
              keep_runs: bool = False, progress: bool = True,
              on_row: Callable[[dict], None] | None = None) -> dict:
    """Run the cells not yet in ``table`` and add each row as it finishes.

    Parameters
    ----------
    cells : the grid
    table : the table rows go to (it may hold rows of an earlier run of the same sweep)
    runs_dir : folder of the runs' outputs (one folder per cell)
    scheduler : None (a local cluster), ``"tcp://HOST:8786"`` (an existing cluster), a
        ``distributed.Client``, or ``"in-process"`` (one after another in this process, no Dask)
    n_workers : processes of the local cluster (default one per core)
    resume : skip the cells already in the table (with ``retry_errors``: run again those that
        raised). Without it, a table that already holds rows is refused.
    keep_runs : keep the run folders of cells that meet their criteria too
    progress : a tqdm bar on stderr (cells done, failed, time left)
    on_row : called with each row as it is added to the table (for a caller's own record)

    Returns
    -------
    dict: ``ran``, ``skipped``, ``failed`` (rows not meeting the criteria, errors included),
    ``errors`` (cells that raised or were lost), ``wall_s``.
    """
    from tqdm import tqdm

    if table.rows and not resume:
        raise FileExistsError(f"{table.path} already holds {len(table.rows)} cells; pass "
                              "--resume to run only the missing ones, or choose another --out")
    done = table.ids(errors=not retry_errors)
    todo = [c for c in cells if c.id not in done]
    stats = {"ran": 0, "skipped": len(cells) - len(todo), "failed": 0, "errors": 0}
    runs_dir = str(Path(runs_dir).absolute())
    t0 = time.perf_counter()
    bar = tqdm(total=len(todo), unit="cell", disable=not progress or not todo, dynamic_ncols=True,
               desc="sweep")

    def take(row):
        table.add(row)
        stats["ran"] += 1
        stats["failed"] += not row["success"]
        stats["errors"] += bool(row.get("error"))
        bar.set_postfix(failed=stats["failed"], errors=stats["errors"], refresh=False)
        bar.update()
        if on_row is not None:
            on_row(row)

    try:
        if scheduler == "in-process":
            for c in todo:
                take(run_cell(c.experiment, c.kwargs(), c.id, runs_dir, keep_runs))
        elif todo:
            _run_distributed(todo, take, scheduler, n_workers, runs_dir, keep_runs)
    finally:
        bar.close()
    stats["wall_s"] = time.perf_counter() - t0
    return stats


def _run_distributed(todo, take, scheduler, n_workers, runs_dir, keep_runs):
    from distributed import Client, as_completed

    cluster = None
    if scheduler is None:
        cluster = local_cluster(n_workers)
        client = Client(cluster)
    elif isinstance(scheduler, str):
        client = Client(scheduler)
    else:
        client = scheduler
    try:
        futures = {client.submit(run_cell, c.experiment, c.kwargs(), c.id, runs_dir, keep_runs,
                                 key=f"liveteach-cell-{c.id}", pure=False, retries=0): c
                   for c in todo}
        for fut in as_completed(futures):
            try:
                row = fut.result()
            except Exception as e:  # the worker died (KilledWorker) or the task could not run
                row = lost_cell_row(futures[fut], e)
            take(row)
            fut.release()
    finally:
        if client is not scheduler:
            client.close()
        if cluster is not None:
            cluster.close()
