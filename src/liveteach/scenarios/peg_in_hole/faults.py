"""The fault table: the default peg-in-hole experiment under each injected fault, at several
intensities, with the outcome of every cell measured (``liveteach faults --out DIR``)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from liveteach.storage import files as lio
from liveteach.storage.session import SessionExistsError, move_aside, session_markers
from liveteach.scenarios.peg_in_hole.criteria import describe, judge
from liveteach.scenarios.peg_in_hole.experiment import run_peg_in_hole

#: (fault kind, intensities as fault specs); see liveteach.sim.faults for the spec syntax
DEFAULT_GRID = (
    ("dropout", ("dropout:0.01", "dropout:0.05", "dropout:0.2", "dropout:0.6")),
    ("nan", ("nan:0.01", "nan:0.05", "nan:0.2")),
    ("stale", ("stale:0.05", "stale:0.2", "stale:0.5", "stale:2:20")),
    ("delay", ("delay:0.02", "delay:0.05", "delay:0.1")),
    ("jitter", ("delay:0.02,jitter:0.02", "delay:0.02,jitter:0.08")),
    ("spike", ("spike:5", "spike:20", "spike:100")),
    ("letgo", ("letgo:0.5", "letgo:1.5", "letgo:4:8")),
)


def outcome(summary: dict, threshold: float = 0.7) -> list[str]:
    """The experiment's criteria that a run fails (empty: the run meets all of them): exactly
    :func:`liveteach.scenarios.peg_in_hole.criteria.judge`, the criteria of the experiment's tests."""
    return judge(summary, threshold)


def cell_outcome(summary: dict, threshold: float = 0.7) -> str:
    """One cell of the fault table: ``"ok"``, the failed criteria of :func:`outcome` joined by
    ``"; "``, or ``"stopped safely at T s: REASON; model left: ..."`` with the state the run
    left its final model in (see :func:`liveteach.scenarios.peg_in_hole.criteria.describe`)."""
    return describe(summary, threshold)


def _yes_no(v) -> str:
    return "-" if v is None else ("yes" if v else "no")


def run_fault_table(out_dir, grid=DEFAULT_GRID, seed: int = 0, progress: bool = True,
                    force: bool = False) -> list[dict]:
    """Run every cell of ``grid`` and write ``faults.md`` and ``faults.json`` to ``out_dir``.

    Parameters
    ----------
    out_dir : path
    grid : sequence of (kind, sequence of fault specs); a spec may join several with commas
    seed : int
    progress : bool
        One line per cell on stderr.
    force : bool
        ``out_dir/runs`` holding sessions of an earlier table is refused
        (:class:`liveteach.storage.session.SessionExistsError`) unless ``force``, which moves it aside
        to ``runs.old-YYYYmmdd-HHMMSS`` first (nothing is deleted), as ``liveteach peg-in-hole``
        does with its folder.

    Returns
    -------
    list of dict, one per cell: kind, spec, outcome (:func:`cell_outcome`), the final-model
    hole depths, locality (``locality_rms_mm``, ``locality_max_mm`` with its margin, and the
    diagnostic ``locality_outside_interventions_mm``), last-cycle dominance, updates, refused
    batches, fault episodes, wall time.
    """
    out = Path(out_dir)
    runs = out / "runs"
    earlier = sorted(d.name for d in runs.iterdir() if session_markers(d)) if runs.is_dir() else []
    if earlier and not force:
        raise SessionExistsError(f"{runs} holds {len(earlier)} sessions of an earlier fault table "
                                 f"({earlier[0]}, ...); pass --force to move it aside to "
                                 f"runs.old-<date-time> (nothing is deleted), or choose another "
                                 f"--out")
    if earlier:
        moved = move_aside(runs)
        print(f"liveteach: moved the earlier runs in {runs} to {moved}", file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for kind, specs in grid:
        for spec in specs:
            t0 = time.perf_counter()
            s = run_peg_in_hole(out / "runs" / spec.replace(":", "_").replace(",", "+"),
                                faults=spec.split(","), seed=seed, workload=False,
                                figures=False, progress=False)
            rows.append({"kind": kind, "spec": spec, "outcome": cell_outcome(s),
                         "depth_final_model_mm": [h["depth_final_model_mm"] for h in s["holes"]],
                         "locality_rms_mm": s["locality_rms_mm"],
                         "locality_max_mm": s["locality_max_mm"],
                         "locality_max_margin_rad": s["locality_max_margin_rad"],
                         "locality_outside_interventions_mm":
                             s["locality_outside_interventions_mm"],
                         "corrected_in_last_cycle": None if s["stopped"] else bool(
                             not s["dominance_max"]["last_cycle"] < 0.7),
                         "dominance_last_cycle": s["dominance_max"]["last_cycle"],
                         "updates": s["updates"], "rejected_batches": len(s["rejected_batches"]),
                         "fault_episodes": len(s["fault_episodes"]),
                         "wall_s": time.perf_counter() - t0})
            if progress:
                print(f"{spec:28s} {rows[-1]['outcome']}", file=sys.stderr, flush=True)
            lio.write_json(out / "faults.json", rows)
    lines = ["| fault | spec | outcome | final-model depth at holes 1-4 (mm) | locality RMS "
             "(mm) | largest change (mm) | corrected again in the last cycle | updates | "
             "refused batches | fault episodes |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    margin = rows[0]["locality_max_margin_rad"] if rows else None
    for r in rows:
        depths = ", ".join("-" if d is None else f"{d:.1f}" for d in r["depth_final_model_mm"])
        loc, mx = ("-" if v is None else f"{v:.2f}" for v in (r["locality_rms_mm"],
                                                               r["locality_max_mm"]))
        lines.append(f"| {r['kind']} | `{r['spec']}` | {r['outcome']} | {depths} | {loc} | {mx} | "
                     f"{_yes_no(r['corrected_in_last_cycle'])} | {r['updates']} | "
                     f"{r['rejected_batches']} | {r['fault_episodes']} |")
    head = (f"Peg-in-hole (hole 1 blocked, seed {seed}) under injected faults; every cell "
            "measured by `liveteach faults`. Depth: how far the final models' reference goes "
            "into each hole (negative: above the plate). Locality RMS: RMS change of the final "
            "models' y reference outside the modified phase arcs; largest change: its largest "
            f"change outside those arcs widened by {margin} rad. Outcome: the criteria of "
            "liveteach.scenarios.peg_in_hole.criteria that the run fails. \"Stopped safely\": the link "
            "monitor (liveteach.control.safety.LinkMonitor) halted the slave; \"model left\": the "
            "criteria the final model then fails.\n\n")
    lio.atomic_write_text(out / "faults.md", head + "\n".join(lines) + "\n")
    return rows
