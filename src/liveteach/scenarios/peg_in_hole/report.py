"""The peg-in-hole experiment's outputs: the model files, Table I, the figures and
``summary.json`` (the numbers of one run, from :mod:`~liveteach.scenarios.peg_in_hole.measures`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from liveteach.control.agent import GMRAgent
from liveteach.scenarios.peg_in_hole.config import (AXES, DAD_AXIS, FLUSH_ON_RELEASE,
                                                    PegInHoleConfig)
from liveteach.storage import files as lio


def save_models(out: Path, models, log, refit) -> None:
    """``models/``: the originals, every update of y, the final y model and the full-demonstration
    refit (if there was one)."""
    mdir = out / "models"
    for i, m in enumerate(models):
        m.save(mdir / f"original_{AXES[i]}.npz")
    for v in log.learner.updates(DAD_AXIS):
        v.model.save(mdir / f"{AXES[v.axis]}_update_{v.version:02d}.npz")
    log.learner.models[DAD_AXIS].save(mdir / f"final_{AXES[DAD_AXIS]}.npz")
    if refit is not None:
        refit.save(mdir / f"full_demo_refit_{AXES[DAD_AXIS]}.npz")


def summarize(cfg: PegInHoleConfig, *, period: float, cap_t: float, t_demo, fit_info, log,
              meas: dict, latency: dict, wl: dict | None) -> dict:
    """The run's summary (``summary.json`` without ``timing`` and ``realtime``): see
    :func:`liveteach.scenarios.peg_in_hole.run_peg_in_hole`."""
    learner = log.learner
    ups = learner.updates(DAD_AXIS)
    first, last = log.cycle_mask(0), log.cycle_mask(meas["cycles_run"] - 1)
    ums = [v.update_ms for v in ups]
    return {
        "config": {"blocked": list(cfg.blocked), "cycles": cfg.cycles,
                   "batch_size": cfg.batch_size, "alpha": cfg.alpha, "threshold": cfg.threshold,
                   "coupling": cfg.coupling, "seed": cfg.seed,
                   "n_components": cfg.n_components, "period_s": period, "dad_axis": "y",
                   "cap_time_s": cap_t, "power_deadband_W": cfg.power_deadband,
                   "outflow_deadband_W": cfg.outflow_deadband,
                   "coupling_gain_N_s_per_m": cfg.coupling_gain,
                   "flush_on_release": FLUSH_ON_RELEASE,
                   "workload_operators": cfg.workload_operators if cfg.workload else 0,
                   "workload_cycles": cfg.workload_cycles if cfg.workload else 0,
                   "faults": log.extra["fault_config"]},
        "fault_episodes": [list(e) for e in log.extra["fault_episodes"]],
        "demonstration": {"duration_s": period, "samples": int(len(t_demo)),
                          "fit": {AXES[i]: fit_info[i] for i in range(3)}},
        "stopped": log.extra["stopped"],
        "cycles_run": meas["cycles_run"],
        "holes": meas["holes"],
        "locality_rms_mm": meas["locality_rms_mm"],
        **{k: meas[k] for k in ("locality_rms_margin_rad", "locality_max_mm",
                                "locality_max_margin_rad", "locality_edge_max_mm")},
        "locality_outside_interventions_mm": meas["locality_outside_interventions_mm"],
        "intervention_phase_ranges": [list(a) for a in meas["intervention_phase_ranges"]],
        "updates": len(ups),
        "modified_phase_ranges": [list(a) for a in meas["modified_phase_ranges"]],
        "update_versions": [{"version": v.version, "phase_range": list(v.phase_range),
                             "phase_ranges": [list(a) for a in v.phase_ranges],
                             "t_first_s": v.t_first, "t_closed_s": v.t_closed,
                             "t_swapped_s": v.t_swapped, "update_ms": v.update_ms,
                             "n_points": v.n_points} for v in ups],
        "update_ms": {"median": float(np.median(ums)) if ums else None,
                      "max": float(np.max(ums)) if ums else None},
        "dominance_max": {"first_cycle": float(log.gamma[first, DAD_AXIS].max()),
                          "last_cycle": float(log.gamma[last, DAD_AXIS].max()),
                          "per_cycle": meas["dominance_max"]},
        "latency": latency,
        "workload": wl,
        "operator": {"interventions": [
            [float(a), None if b is None else float(b), int(h), kind]
            for a, b, h, kind in log.operator.log.interventions]},
        "buffered_unlearned": learner.buffered(DAD_AXIS),
        "rejected_samples": learner.rejected,
        "rejected_batches": [{"axis": r.axis, "t_closed_s": r.t_closed, "n_points": r.n_points,
                              "reason": r.reason} for r in learner.refusals],
    }


def figures(out: Path, cfg: PegInHoleConfig, *, period: float, cap_t: float, t_demo, X_demo,
            models, log, meas: dict, wl: dict | None) -> None:
    """fig3.png (demonstration, original and updated models), fig4.png (the supervised cycles)
    and, with the workload, fig5.png."""
    from liveteach.plots import teleop as tplots
    agent0 = GMRAgent(models)
    ups = log.learner.updates(DAD_AXIS)
    tplots.fig3(out / "fig3.png", t_demo, X_demo[:, DAD_AXIS], period, models[DAD_AXIS],
                agent0.phases, agent0.table(DAD_AXIS), [GMRAgent([v.model]).table(0) for v in ups],
                blocked=cfg.blocked)
    tplots.fig4(out / "fig4.png", log.t, log.gamma[:, DAD_AXIS], log.master[:, DAD_AXIS],
                log.ref[:, DAD_AXIS], log.slave[:, DAD_AXIS], period, cfg.cycles, cfg.threshold,
                meas["modified_phase_ranges"], cap_t if cfg.blocked else None)
    if wl is not None:
        tplots.fig5(out / "fig5.png", wl, cfg.workload_operators, cfg.workload_cycles,
                    blocked=cfg.blocked)


def write_table1(out: Path, latency: dict, batch_size: int) -> None:
    """``table1.md``: :func:`table1_markdown`."""
    lio.atomic_write_text(out / "table1.md", table1_markdown(latency, batch_size))


def table1_markdown(latency: dict, batch_size: int) -> str:
    """Table I of the seed from the measured latencies (markdown)."""
    rows = ["| | Total time (s) | EM iteration(s) | Idle time (s) |", "|---|---:|---:|---:|"]
    f = latency["full_demo"]
    if f:
        rows.append(f"| Full demo. | {f['total_s']:.3f} | {f['em_iterations']} | "
                    f"{f['idle_s']:.4f} |")
    else:
        rows.append("| Full demo. | (the run stopped before the correction cycle) | | |")
    m = latency.get("mini_batch")
    if m:
        rows.append(f"| Mini-batch | {m['total_s']:.3f} | {m['em_iterations']} | "
                    f"{m['idle_s']:.4f} |")
    else:
        rows.append("| Mini-batch | (no batch filled in this run) | | |")
    if not f:
        return "\n".join(rows) + "\n"
    note = (f"\nTable I: latency, full demonstration vs. mini-batched incremental learning, "
            f"measured in this run. Total time: from the first modified sample recorded until the "
            f"updated model is available (recording in control-loop time, {f['recording_s']:.3f} s "
            f"for the full cycle" + (f", {m['recording_s']:.3f} s for one batch of {batch_size}"
                                     if m else "") +
            ", plus the wall-clock update). Idle time: wall-clock time of the EM itself. The full "
            "demonstration is the slave's trajectory over the correction cycle, refitted from "
            "scratch with standard EM (same number of components).\n")
    return "\n".join(rows) + "\n" + note


def write_summary(out: Path, summary: dict) -> None:
    """``summary.json``."""
    lio.write_json(out / "summary.json", summary)
