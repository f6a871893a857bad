"""Continue a recorded teaching session (``liveteach resume SESSION_DIR``).

A peg-in-hole run records its session into its output folder (:mod:`liveteach.session`): the
settings (``session.json``), every model version (``history.json``, ``models/v*.npz``) and the log.
Resuming runs further supervised cycles from the *current* version of each axis (after a
``liveteach revert``, the reverted one), with the session's settings and faults, learning on, and
records them into the same history (new versions are children of the current ones) and the same
log (after a ``"resume"`` event: the loop's time restarts at 0).

Choices where nothing is specified: the caps stay where the session put them and the person
knows it from the start (as in the workload runs); the person's noise is seeded from the
session's seed and the resume count, so a resumed session is reproducible and different from the
first run; the resume's measures go to ``resume_NN.json`` (NN = 1, 2, ...), locality measured
against the session's original models.
"""
from __future__ import annotations

import time
from pathlib import Path

from .. import io as lio
from ..learner import GMRAgent
from ..runtime import RealClock
from ..session import ModelHistory, SessionError, SessionRecorder, read_config, write_config
from ..sim.operator import TaskPlan
from ..sim.rig import TIMESTEP
from .peg_in_hole import AXES, Progress, measure_run, supervise


def _originals(history: ModelHistory) -> list:
    """The original model of each axis 0-2 (the first version without a parent)."""
    out = []
    for axis in range(3):
        recs = [r for r in history.versions(axis) if r.parent is None]
        if not recs:
            raise SessionError(f"{history.folder}: no original model of axis {AXES[axis]}")
        out.append(history.model(recs[0].id))
    return out


def resume_session(session_dir, cycles: int = 2, progress: bool = True,
                   realtime: bool = False) -> dict:
    """Run ``cycles`` more supervised cycles of a recorded peg-in-hole session.

    Parameters
    ----------
    session_dir : path
        A folder written by ``liveteach peg-in-hole`` (or by an earlier resume).
    cycles : int
        Supervised cycles to run, >= 1.
    progress : bool
        Progress bar on stderr.
    realtime : bool
        Pace the cycles on the wall clock (learning on a worker thread).

    Returns
    -------
    dict, also written to ``resume_NN.json``: ``resume`` (NN), ``started_from`` (the version id
    of each axis it started from), ``new_versions``, ``holes`` (depths in its first and last
    cycle and of the final models, as in the peg-in-hole summary), ``locality_rms_mm`` and
    ``locality_outside_interventions_mm`` against the original models, ``updates``,
    ``stopped``, ``timing``.

    Raises
    ------
    SessionError
        Not a session folder, not a peg-in-hole session, or a model of an axis missing.
    ValueError
        ``cycles`` < 1.
    """
    if isinstance(cycles, bool) or not isinstance(cycles, int) or cycles < 1:
        raise ValueError(f"cycles must be an integer >= 1, got {cycles!r}")
    folder = Path(session_dir)
    cfg = read_config(folder)
    if cfg.get("scenario") != "peg-in-hole":
        raise SessionError(f"{folder}: not a peg-in-hole session (scenario "
                           f"{cfg.get('scenario')!r})")
    history = ModelHistory(folder, create=False)
    missing = [AXES[a] for a in range(3) if a not in history.current_ids]
    if missing:
        raise SessionError(f"{folder}: no current model of axis {', '.join(missing)}")
    start_ids = {AXES[a]: history.current_ids[a] for a in range(3)}
    models = [history.current_model(a) for a in range(3)]
    originals = _originals(history)
    n_resume = int(cfg.get("resumes", 0)) + 1
    period, blocked = float(cfg["period_s"]), tuple(cfg["blocked"])
    plan = TaskPlan().scaled(float(cfg.get("time_scale", 1.0)))
    bar = Progress(int(round(cycles * period / TIMESTEP)), enabled=progress)
    wall0 = time.perf_counter()
    n_before = len(history.versions())
    del history  # the recorder reopens it: one writer
    recorder = SessionRecorder(folder, background=realtime)
    try:
        recorder.event("resume", 0.0, resume=n_resume, from_versions=start_ids, cycles=cycles)
        log = supervise(models, period, cycles=cycles, blocked=blocked, cap_time=0.0,
                        coupling=bool(cfg["coupling"]), learning=True,
                        batch_size=int(cfg["batch_size"]), alpha=float(cfg["alpha"]),
                        threshold=float(cfg["threshold"]), seed=int(cfg["seed"]) * 1000 + 500
                        + n_resume, plan=plan, progress=bar, label=f"resume {n_resume}",
                        clock=RealClock(TIMESTEP) if realtime else None, threaded=realtime,
                        faults=cfg.get("faults") or None, recorder=recorder)
    finally:
        recorder.close()
        bar.close()
    write_config(folder, {**cfg, "resumes": n_resume})
    meas = measure_run(log, GMRAgent(originals), blocked, float(cfg["threshold"]))
    versions = recorder.history.versions()
    summary = {
        "resume": n_resume, "cycles": cycles, "started_from": start_ids,
        "new_versions": [r.id for r in versions[n_before:]],
        "current": {AXES[a]: recorder.history.current_ids[a] for a in range(3)},
        "holes": meas["holes"], "locality_rms_mm": meas["locality_rms_mm"],
        "locality_outside_interventions_mm": meas["locality_outside_interventions_mm"],
        "updates": meas["updates"], "dominance_max_per_cycle": meas["dominance_max"],
        "stopped": log.extra["stopped"],
        "timing": {"wall_s": time.perf_counter() - wall0, "simulated_s": len(log.t) * TIMESTEP}}
    lio.write_json(folder / f"resume_{n_resume:02d}.json", summary)
    return summary


__all__ = ["resume_session"]
