"""A sweep on 2 local Dask workers against the same cells run one after another in one process.

The cells: peg-in-hole at 0.3 of the task's durations, seeds 0.. and hole 1 blocked;
``BENCH_SWEEP_CELLS`` of them (100 by default, as issue 18 names). Each way runs in a fresh
interpreter, as ``liveteach sweep`` (``--workers 0`` for one after another) would: the
benchmark's own process, after the other benchmarks, runs cells slower than a new one. Both
runs start from nothing (imports included; the cluster's start-up is in the Dask time). The
target: Dask's wall time at most 0.6 of the one-after-another time (2 cores: 0.5 is the ideal).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))


def _cells(n):
    from liveteach.sweeps.experiments import convert
    from liveteach.sweeps.grid import expand
    return expand("peg-in-hole", convert("peg-in-hole", {
        "seed": list(range(n)), "blocked": [[1]], "time_scale": [0.3]}))


def sweep(mode: str, n: int, folder: str) -> float:
    """Wall time (s) of ``n`` cells run ``mode`` ("sequential" or "dask") into ``folder``."""
    from liveteach.sweeps.run import run_sweep
    from liveteach.sweeps.table import SweepTable
    t0 = time.perf_counter()
    cells = _cells(n)
    table = SweepTable(Path(folder) / f"{mode}.parquet")
    run_sweep(cells, table, runs_dir=Path(folder) / f"{mode}.runs",
              scheduler="in-process" if mode == "sequential" else None, n_workers=2,
              progress=False)
    wall = time.perf_counter() - t0
    assert len(table.rows) == n and not any(r["error"] for r in table.rows)
    return wall


def _fresh(mode: str, n: int, folder: str) -> float:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    out = subprocess.run([sys.executable, __file__, mode, str(n), folder], env=env,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])["wall_s"]


def run(repeats: int = 1) -> list[dict]:
    n = int(os.environ.get("BENCH_SWEEP_CELLS", "100"))
    with tempfile.TemporaryDirectory() as d:
        walls = {mode: _fresh(mode, n, d) for mode in ("sequential", "dask")}
    ratio = walls["dask"] / walls["sequential"]
    return [{"name": f"sweep of {n} peg-in-hole cells, 2 Dask workers (s)",
             "ours_ms_median": walls["dask"], "ours_ms_spread": None,
             "peer": "one after another (a fresh process)", "peer_ms_median": walls["sequential"],
             "ratio": ratio, "note": f"target <= 0.6; {n / walls['dask'] * 60:.1f} cells/min"}]


if __name__ == "__main__":
    if len(sys.argv) == 4:  # one way of running the cells, in this fresh interpreter
        print(json.dumps({"wall_s": sweep(sys.argv[1], int(sys.argv[2]), sys.argv[3])}))
    else:
        for row in run():
            print(row)
