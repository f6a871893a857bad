"""A sweep on 2 local Dask workers against the same cells run one after another in one process.

The cells: peg-in-hole at 0.3 of the task's durations, seeds 0.. and hole 1 blocked;
``BENCH_SWEEP_CELLS`` of them (100 by default, as issue 18 names). Both runs start from nothing
(the cluster's start-up is in the Dask time). The target: Dask's wall time at most 0.6 of
the one-after-another time (2 cores: 0.5 is the ideal).
"""
from __future__ import annotations

import os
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


def run(repeats: int = 1) -> list[dict]:
    from liveteach.sweeps.run import run_sweep
    from liveteach.sweeps.table import SweepTable

    n = int(os.environ.get("BENCH_SWEEP_CELLS", "100"))
    cells = _cells(n)
    walls = {}
    with tempfile.TemporaryDirectory() as d:
        for mode, scheduler in (("sequential", "in-process"), ("dask", None)):
            t0 = time.perf_counter()
            table = SweepTable(Path(d) / f"{mode}.parquet")
            run_sweep(cells, table, runs_dir=Path(d) / f"{mode}.runs", scheduler=scheduler,
                      n_workers=2, progress=False)
            walls[mode] = time.perf_counter() - t0
            assert len(table.rows) == n and not any(r["error"] for r in table.rows)
    ratio = walls["dask"] / walls["sequential"]
    return [{"name": f"sweep of {n} peg-in-hole cells, 2 Dask workers (s)",
             "ours_ms_median": walls["dask"], "ours_ms_spread": None,
             "peer": "one after another", "peer_ms_median": walls["sequential"],
             "ratio": ratio, "note": f"target <= 0.6; {n / walls['dask'] * 60:.1f} cells/min"}]


if __name__ == "__main__":
    for row in run():
        print(row)
