"""Measure the peg-in-hole criteria's inputs over seeds and blocked-hole sets (docs/decisions.md,
"Criteria of the peg-in-hole experiment").

    PYTHONPATH=src python benchmarks/criteria_margins.py --seeds 0,1,2,3 \
        --blocked 1,3,12,13,14,23,24,34

One line per run: the largest change of the y reference outside the modified arcs widened by
each margin (mm), the RMS outside the arcs, the blocked holes' last-cycle depth, the last
cycle's dominance, the slave's largest excursion below the reference while the agent leads, and
the criteria the run fails (liveteach.scenarios.peg_in_hole.criteria.judge). Each run is a full supervised
execution (3 cycles, ~5 s of CPU).
"""
from __future__ import annotations

import argparse

import numpy as np

from liveteach.control.agent import GMRAgent

from liveteach.learning.learner import in_arcs
from liveteach.scenarios import peg_in_hole as P
from liveteach.scenarios.peg_in_hole.criteria import judge
from liveteach.sim.operator import TaskPlan

MARGINS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2,3")
    ap.add_argument("--blocked", default="1,3,12,13,14,23,24,34",
                    help="blocked-hole sets, comma separated, each a string of hole numbers")
    a = ap.parse_args(argv)
    plan = TaskPlan()
    print("seed | blocked | max beyond " + "/".join(f"{m:g}" for m in MARGINS) + " rad (mm) | "
          "RMS (mm) | blocked depth last cycle (mm) | dominance last | slave below ref (mm) | "
          "failed criteria")
    for seed in (int(s) for s in a.seeds.split(",")):
        t, X, T = P.record_demonstration(seed, plan)
        models, _ = P.fit_models(t, X, T)
        agent0 = GMRAgent(models)
        cap_t = P.cap_time_after_last_insertion(agent0, T, plan)
        for b in a.blocked.split(","):
            blocked = tuple(int(h) for h in b)
            log = P.supervise(models, T, cycles=3, blocked=blocked, cap_time=cap_t, plan=plan,
                              seed=seed)
            m = P.measure_run(log, agent0, blocked, 0.7)
            grid = agent0.phases
            change = np.abs(GMRAgent([log.learner.models[1]]).table(0) - agent0.table(1)) * 1e3
            arcs = m["modified_phase_ranges"]
            mx = []
            for mg in MARGINS:
                out = ~in_arcs(grid, [(lo - mg, hi + mg) for lo, hi in arcs])
                mx.append(f"{change[out].max():.2f}" if out.any() else "-")
            agent_leads = log.gamma[:, 1] < 0.5
            below = float(np.max(log.ref[agent_leads, 1] - log.slave[agent_leads, 1]) * 1e3)
            depths = ", ".join(f"{m['holes'][h - 1]['depth_last_cycle_mm']:.1f}" for h in blocked)
            fails = judge(m)
            print(f"{seed} | {b} | {' / '.join(mx)} | {m['locality_rms_mm']:.2f} | {depths} | "
                  f"{m['dominance_max'][-1]:.2f} | {below:.2f} | "
                  f"{'; '.join(fails) if fails else 'pass'}", flush=True)


if __name__ == "__main__":
    main()
