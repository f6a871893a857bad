"""The arm's 1 kHz tick (``arm_tick.py``: observer, contact force, Task Transition Control, the
LWR4's step) against its 1 ms deadline, or, with ``BENCH_BASELINE_SRC`` naming another tree's
``src`` folder (an older commit), against that tree, the two run alternately in the same minutes.
"""
from __future__ import annotations


def arm_tick_rows(repeats: int = 3, baseline: str | None = None) -> list[dict]:
    """The arm's tick, µs: the best median over ``repeats`` runs (the machine's load only adds
    time)."""
    from trees import alternate
    ours, base, baseline = alternate("arm_tick.py", repeats, baseline)
    best = min(ours, key=lambda r: r["median_us"])
    note = (f"{best['ticks']} ticks in 3 executions (TTC levels {best['levels']}); best of "
            f"{len(ours)} runs: median {best['median_us']:.1f} µs, p10 {best['p10_us']:.1f} µs")
    if base:
        b = min(base, key=lambda r: r["median_us"])
        same = all(r["hash"] == b["hash"] for r in ours + base)
        peer, peer_ms = f"the same tick of {baseline}", b["median_us"] * 1e-3
        note += (f"; baseline median {b['median_us']:.1f} µs, p10 {b['p10_us']:.1f} µs; records "
                 f"{'identical' if same else 'DIFFER'}")
    else:
        peer, peer_ms = "tick deadline", 1.0
    return [{"name": "arm tick (momentum observer, contact force, Task Transition Control, LWR4 "
                     "step with its velocity loop), median per tick",
             "ours_ms_median": best["median_us"] * 1e-3, "ours_ms_spread": 0.0, "peer": peer,
             "peer_ms_median": peer_ms, "ratio": best["median_us"] * 1e-3 / peer_ms,
             "note": note}]


def run(repeats: int = 15) -> list[dict]:
    return arm_tick_rows()


if __name__ == "__main__":
    for row in run():
        print(row)
