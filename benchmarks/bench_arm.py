"""The arm's 1 kHz tick (``arm_tick.py``: observer, contact force, Task Transition Control, the
LWR4's step) against its 1 ms deadline, or, with ``BENCH_BASELINE_SRC`` naming another tree's
``src`` folder (an older commit), against that tree, the two run alternately in the same minutes.
"""
from __future__ import annotations


def arm_tick_rows(repeats: int = 3, baseline: str | None = None) -> list[dict]:
    """The arm's tick, µs: the best median over ``repeats`` runs (the machine's load only adds
    time), against the 1 ms deadline or the baseline tree."""
    from trees import alternate, tick_row
    ours, base, baseline = alternate("arm_tick.py", repeats, baseline)
    best = min(ours, key=lambda r: r["median_us"])
    note = (f"{best['ticks']} ticks in 3 executions (TTC levels {best['levels']}); best of "
            f"{len(ours)} runs: median {best['median_us']:.1f} µs, p10 {best['p10_us']:.1f} µs")
    return [tick_row("arm tick (momentum observer, contact force, Task Transition Control, LWR4 "
                     "step with its velocity loop), median per tick", ours, base, baseline, note,
                     "tick deadline", 1.0)]


def run(repeats: int = 15) -> list[dict]:
    return arm_tick_rows()


if __name__ == "__main__":
    for row in run():
        print(row)
