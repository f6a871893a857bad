"""Time the arm's tick of one liveteach source tree; prints one JSON line.

Run as ``python arm_tick.py`` with ``PYTHONPATH`` naming the ``src`` folder to time
(``bench_arm.arm_tick_rows`` runs it for this tree and, to compare, for another one). The tick is
:class:`liveteach.runtime.arm.ArmLoop`'s in simulated time: the momentum observer, the contact
force estimate, Task Transition Control over its task definitions and the LWR4's step with its
inner velocity loop. Three executions of 2 s from the start posture, each with a moving
end-effector reference: a pull on link 7 that takes the first priority (1.2 s), a light pull on
the elbow with an elbow task, and nobody touching the arm with the elbow task. Reported: the
median and the 10th percentile of the ticks' compute time (µs) and a hash of the records (two
trees that compute the same give the same hash).
"""
from __future__ import annotations

import hashlib
import json
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def main() -> dict:
    from liveteach.runtime.arm import Reference
    from liveteach.scenarios.arm.teaching import START_Q, execute
    from liveteach.sim.arm import Hand, LWR4Arm

    digest, ticks, levels = hashlib.sha1(), [], set()
    arm = LWR4Arm(q0=START_Q)
    x0, e0 = arm.ee_position(), arm.link_end("link3")
    t = np.arange(0, 1.0, 0.01)
    ref = Reference(t, x0 + np.outer(t, [0.02, 0.0, 0.01]))
    elbow = Reference(t, e0 + np.outer(t, [0.0, 0.03, 0.0]))
    for dy, elbow_ref, link in ((0.05, None, "link7"), (0.015, elbow, "link3"),
                                (None, elbow, "link7")):
        arm.reset(START_Q)
        target = None if dy is None else x0 + np.array([0.0, dy, 0.0])
        hand = Hand(link, lambda tt, xs, _t=target: _t if _t is not None and tt < 1.2 else None,
                    seed=0)
        rec = execute(arm, 2.0, ee_ref=ref, elbow_ref=elbow_ref, hand=hand)
        for k in sorted(rec):
            v = rec[k]
            if isinstance(v, np.ndarray):
                digest.update(np.ascontiguousarray(v).tobytes())
            elif k not in ("tick_stats", "wall_time"):
                digest.update(json.dumps(v).encode())
        ticks.append(rec["tick_stats"].compute_s)
        levels |= {int(x) for x in rec["level"]}
    c = np.concatenate(ticks)
    return {"ticks": len(c), "median_us": float(np.median(c) * 1e6),
            "p10_us": float(np.percentile(c, 10) * 1e6), "levels": sorted(levels),
            "hash": digest.hexdigest()[:16]}


if __name__ == "__main__":
    print(json.dumps(main()))
