"""The fault table: the default peg-in-hole experiment under each injected fault, at several
intensities, with the outcome of every cell measured (``liveteach faults --out DIR``)."""
from __future__ import annotations

import time
from pathlib import Path

from .. import io as lio
from .peg_in_hole import run_peg_in_hole

#: (fault kind, intensities as fault specs); see liveteach.sim.faults for the spec syntax
DEFAULT_GRID = (
    ("dropout", ("dropout:0.01", "dropout:0.05", "dropout:0.2")),
    ("nan", ("nan:0.01", "nan:0.05")),
    ("stale", ("stale:0.05", "stale:0.2", "stale:0.5")),
    ("delay", ("delay:0.02", "delay:0.05", "delay:0.1")),
    ("jitter", ("delay:0.02,jitter:0.02", "delay:0.02,jitter:0.08")),
    ("spike", ("spike:5", "spike:20")),
    ("letgo", ("letgo:0.5", "letgo:1.5")),
)


def outcome(summary: dict, threshold: float = 0.7) -> list[str]:
    """The experiment's criteria that a run fails (empty: the run meets all of them).

    Blocked holes: the agent's last-cycle reference at least 2 mm above the plate; open holes:
    at least 80 % of the first cycle's depth; locality under 2 mm; dominance under the
    threshold in the first and the last cycle; at least one update.
    """
    fails = []
    for h in summary["holes"]:
        first, last = h["depth_first_cycle_mm"], h["depth_last_cycle_mm"]
        if h["blocked"] and not (last is not None and last <= -2.0):
            fails.append(f"hole {h['hole']} not avoided")
        if not h["blocked"] and first and not (last is not None and last >= 0.8 * first):
            fails.append(f"hole {h['hole']} lost depth")
    if not summary["locality_rms_mm"] < 2.0:
        fails.append(f"locality {summary['locality_rms_mm']:.1f} mm")
    dom = summary["dominance_max"]
    if not (dom["first_cycle"] < threshold and dom["last_cycle"] < threshold):
        fails.append("operator still in control in the first or last cycle")
    if summary["updates"] < 1:
        fails.append("nothing learned")
    return fails


def run_fault_table(out_dir, grid=DEFAULT_GRID, seed: int = 0, progress: bool = True) -> list[dict]:
    """Run every cell of ``grid`` and write ``faults.md`` and ``faults.json`` to ``out_dir``.

    Parameters
    ----------
    out_dir : path
    grid : sequence of (kind, sequence of fault specs); a spec may join several with commas
    seed : int
    progress : bool
        One line per cell on stderr.

    Returns
    -------
    list of dict, one per cell: kind, spec, outcome ("ok" or the failed criteria), the hole
    depths, locality, last-cycle dominance, updates, refused batches, fault episodes, wall time.
    """
    import sys
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for kind, specs in grid:
        for spec in specs:
            t0 = time.perf_counter()
            s = run_peg_in_hole(out / "runs" / spec.replace(":", "_").replace(",", "+"),
                                faults=spec.split(","), seed=seed, workload=False,
                                figures=False, progress=False)
            fails = outcome(s)
            rows.append({"kind": kind, "spec": spec, "outcome": "ok" if not fails else
                         "; ".join(fails),
                         "depth_last_cycle_mm": [h["depth_last_cycle_mm"] for h in s["holes"]],
                         "locality_rms_mm": s["locality_rms_mm"],
                         "dominance_last_cycle": s["dominance_max"]["last_cycle"],
                         "updates": s["updates"], "rejected_batches": len(s["rejected_batches"]),
                         "fault_episodes": len(s["fault_episodes"]),
                         "wall_s": time.perf_counter() - t0})
            if progress:
                print(f"{spec:28s} {rows[-1]['outcome']}", file=sys.stderr, flush=True)
            lio.write_json(out / "faults.json", rows)
    lines = ["| fault | spec | outcome | last-cycle depth at holes 1-4 (mm) | locality (mm) | "
             "updates | refused batches | fault episodes |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        depths = ", ".join("-" if d is None else f"{d:.1f}" for d in r["depth_last_cycle_mm"])
        lines.append(f"| {r['kind']} | `{r['spec']}` | {r['outcome']} | {depths} | "
                     f"{r['locality_rms_mm']:.2f} | {r['updates']} | {r['rejected_batches']} | "
                     f"{r['fault_episodes']} |")
    lio.atomic_write_text(out / "faults.md", "Peg-in-hole (hole 1 blocked, seed "
                          f"{seed}) under injected faults; every cell measured by "
                          "`liveteach faults`. Negative depth: above the plate.\n\n"
                          + "\n".join(lines) + "\n")
    return rows
