"""Time the whole simulated tick of one liveteach source tree; prints one JSON line.

Run as ``python sim_tick.py [cycles]`` with ``PYTHONPATH`` naming the ``src`` folder to time
(``bench_teleop.sim_tick_rows`` runs it for this tree and, to compare, for another one). The
tick is the default peg-in-hole's supervised execution (seed 0, hole 1 blocked, learning on, no
session recorded): the MuJoCo step, the simulated person, the safety layer and the control tick,
as :class:`liveteach.runtime.teleop.TeleopLoop` runs them on the simulated clock. Reported: the
median and the 10th percentile of the ticks' compute time and the wall time of the whole loop
per tick (µs), and a hash of the run's log (two trees that compute the same give the same hash).
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def main(cycles: int = 1) -> dict:
    from liveteach.control.agent import GMRAgent
    from liveteach.scenarios.peg_in_hole.experiment import (cap_time_after_last_insertion,
                                                            fit_models, record_demonstration,
                                                            supervise)
    from liveteach.sim.operator import TaskPlan
    plan = TaskPlan()
    t, X, period = record_demonstration(0, plan)
    models, _ = fit_models(t, X, period)
    cap = cap_time_after_last_insertion(GMRAgent(models), period, plan)
    t0 = time.perf_counter()
    log = supervise(models, period, cycles=cycles, blocked=(1,), cap_time=cap, seed=0)
    wall = time.perf_counter() - t0
    c = log.extra["ticks"].compute_s
    signals = (log.t, log.phase, log.gamma, log.master, log.slave, log.ref, log.hand,
               log.master_vel, log.display, log.contact)
    digest = hashlib.sha1(b"".join(np.ascontiguousarray(a).tobytes() for a in signals))
    return {"ticks": len(c), "median_us": float(np.median(c) * 1e6),
            "p10_us": float(np.percentile(c, 10) * 1e6), "wall_us": wall / len(c) * 1e6,
            "hash": digest.hexdigest()[:16]}


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]) if len(sys.argv) > 1 else 1)))
