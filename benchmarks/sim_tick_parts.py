"""Where the whole simulated tick goes: the time of each part of ``TeleopLoop.tick``, per tick.

Run as ``PYTHONPATH=src python benchmarks/sim_tick_parts.py [runs]``: the default peg-in-hole's
supervised execution (seed 0, hole 1 blocked, one cycle, as ``sim_tick.py``) with a timer
around each call the tick makes on its parts (the rig's read and local state, DAD, the two
holds, the agent, the safety command, the link monitor, the coupling and the display limit,
the command, the simulated person, the MuJoCo step, the learner's offer, the tick's log). The
timers wrap the parts' methods, not the tick's code, so they follow the tick as it changes; each
costs about 1 µs a call (the tick's median goes from about 48 to 63 µs with its 16 timed calls),
part of it inside its part's number and the rest in "the rest of the tick": compare parts with
each other and with earlier runs of this script, not with ``sim_tick.py``. Printed: the mean per
tick of each part (µs) of the run with the smallest median tick, that median with the timers,
and what the timers leave unnamed.
"""
from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def _timed(obj, name, label, acc):
    """Replace ``obj.name`` (a method or a callable attribute) by a timed call of it."""
    f = getattr(obj, name)
    clock = time.perf_counter_ns

    def timed(*a, **k):
        t0 = clock()
        try:
            return f(*a, **k)
        finally:
            acc[label] = acc.get(label, 0) + clock() - t0
    setattr(obj, name, timed)


def _timed_call(obj, label, acc):
    """Time ``obj(...)`` while keeping the object (its attributes are read by the tick): its
    class becomes a subclass whose ``__call__`` is timed."""
    cls = type(obj)
    clock = time.perf_counter_ns

    def __call__(self, *a, **k):
        t0 = clock()
        try:
            return cls.__call__(self, *a, **k)
        finally:
            acc[label] = acc.get(label, 0) + clock() - t0
    obj.__class__ = type(f"Timed{cls.__name__}", (cls,), {"__call__": __call__})


def run(runs: int = 3) -> tuple[float, dict]:
    """(median tick in µs with the timers, mean µs per tick of each part) of the best run."""
    from liveteach.control.agent import GMRAgent
    from liveteach.runtime import teleop
    from liveteach.scenarios.peg_in_hole import experiment as E
    from liveteach.sim.operator import TaskPlan

    plan = TaskPlan()
    t, X, period = E.record_demonstration(0, plan)
    models, _ = E.fit_models(t, X, period)
    cap = E.cap_time_after_last_insertion(GMRAgent(models), period, plan)
    best = None
    original_init = teleop.TeleopLoop.__init__
    original_limit = teleop.limit_display_force
    for _ in range(runs):
        acc: dict = {}

        def init(self, devices, agent, authority, coupling, safety, learner=None, *a, **k):
            original_init(self, devices, agent, authority, coupling, safety, learner, *a, **k)
            for obj, name, label in (
                    (devices, "read", "read"), (devices, "local", "local"),
                    (authority, "update", "DAD"), (safety, "slave_hold", "holds"),
                    (safety, "contact_hold", "holds"), (agent, "velocity", "agent"),
                    (safety.monitor, "update", "monitor"),
                    (self, "coupling", "coupling + display limit"),
                    (devices, "command", "command"), (self.hooks, "actuated", "person"),
                    (devices, "step", "MuJoCo step"), (self, "_record", "log")):
                _timed(obj, name, label, acc)
            _timed_call(safety.command, "safety command", acc)
            if learner is not None:
                _timed(learner, "offer", "offer", acc)
                _timed(learner, "poll", "poll", acc)

        def limit(*a, **k):
            t0 = time.perf_counter_ns()
            try:
                return original_limit(*a, **k)
            finally:
                acc["coupling + display limit"] = (acc.get("coupling + display limit", 0)
                                                   + time.perf_counter_ns() - t0)
        teleop.TeleopLoop.__init__, teleop.limit_display_force = init, limit
        try:
            log = E.supervise(models, period, cycles=1, blocked=(1,), cap_time=cap, seed=0)
        finally:
            teleop.TeleopLoop.__init__, teleop.limit_display_force = original_init, original_limit
        c = log.extra["ticks"].compute_s
        med = float(np.median(c)) * 1e6
        parts = {k: v / len(c) / 1e3 for k, v in acc.items()}
        parts["(the rest of the tick)"] = float(np.mean(c)) * 1e6 - sum(parts.values())
        if best is None or med < best[0]:
            best = (med, parts)
    return best


def main() -> None:
    med, parts = run(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
    print(f"median tick with the timers: {med:.1f} µs; mean per tick of each part:")
    for k, v in sorted(parts.items(), key=lambda kv: -kv[1]):
        print(f"  {k:28s} {v:6.2f} µs")


if __name__ == "__main__":
    main()
