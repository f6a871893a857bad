"""Continue a recorded teaching session (``liveteach resume SESSION_DIR``).

A peg-in-hole run records its session into its output folder (:mod:`liveteach.storage.session`): the
settings (``session.json``, written before the demonstration), the demonstration as it is taken
(``demo/``), every model version (``history.json``, ``models/v*.npz``) and the log. Resuming
runs further supervised cycles from the *current* version of each axis (after a ``liveteach
revert``, the reverted one), with the session's settings and faults, learning on, and records
them into the same history (new versions are children of the current ones) and the same log
(after a ``"resume"`` event: the loop's time restarts at 0).

A session killed before its supervised execution began (no model in the history) resumes from
its recorded demonstration if the demonstration is complete: the original models are fitted
from it (the same numbers as the interrupted run would have fitted), recorded as the originals,
and the run's planned supervised execution follows (its cycles, the caps going on after the
last insertion of cycle 1, the run's seed), so that the session ends as the interrupted run
would have. A demonstration cut short cannot be resumed (a partial cycle gives no rhythmic
model): :class:`SessionError` says what is recorded.

What the person knows (choice): the simulated operator's knowledge of the agent is part of the
session, as a person at the master would remember it. The supervised execution logs it as
``"person"`` events (:meth:`liveteach.sim.operator.SimulatedOperator.knowledge`: the holes it
knows are blocked, and those it corrected and expects the agent to avoid), and a resume restores
the last one. Without this the resumed person expected the agent to insert into the blocked hole
it had already corrected, pushed there as soon as the slave arrived (an "anticipated"
intervention) and the agent relearned the range it already avoided (docs/decisions.md has the
numbers). A ``liveteach revert`` after the
person's last recorded knowledge undoes what it corrected, and the person knows it (it reverted):
it expects the agent to insert again (the blocked holes stay known). Sessions recorded before
the person was logged resume with a person who expects nothing learned.

Other choices where nothing is specified: the caps stay where the session put them and the
person knows it from the start (as in the workload runs); the person's noise is seeded from the
session's seed and the resume count, so a resumed session is reproducible and different from the
first run; the resume's measures go to ``resume_NN.json`` (NN = 1, 2, ...), its locality measured
against the models it started from (what this resume changed outside the ranges the person
modified in it; against the originals, a resume that learns nothing new would count the earlier
runs' corrections as non-local), and its figures to ``resume_NN_fig3.png`` (the model it
started from and its updates) and ``resume_NN_fig4.png`` (its cycles).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from liveteach.control.agent import GMRAgent
from liveteach.numerics.validation import check_int
from liveteach.runtime.loop import RealClock
from liveteach.scenarios.peg_in_hole.config import (AXES, DAD_AXIS, SCENARIO, PegInHoleConfig,
                                                    session_config)
from liveteach.scenarios.peg_in_hole.experiment import (cap_time_after_last_insertion,
                                                        dad_coupling, fit_models, progress_bar,
                                                        supervise)
from liveteach.scenarios.peg_in_hole.measures import measure_run
from liveteach.sim.rig import TIMESTEP
from liveteach.storage import files as lio
from liveteach.storage.session import (ModelHistory, SessionError, SessionLock, SessionRecorder,
                                       read_config, read_log, write_config)


def recorded_demonstration(folder):
    """The demonstration recorded in ``folder/demo``, if it is complete.

    Returns
    -------
    (t, X, period): t (N,) s from 0, X (N, 3) slave peg tip in m, period s; or None if the
    session has no ``demo/`` folder.

    Raises
    ------
    SessionError
        The demonstration is incomplete (the run was stopped while it was taken).
    """
    folder = Path(folder)
    if not (folder / "demo").is_dir():
        return None
    d = read_log(folder, "demo")
    kinds = {e["kind"]: e for e in d.events}
    start, end = kinds.get("demonstration_start"), kinds.get("demonstration_end")
    if end is None or d.rows != int(end["samples"]):
        planned = "" if start is None else f" of {float(start['period_s']):.1f} s"
        raise SessionError(
            f"{folder}: the demonstration is incomplete ({d.rows * TIMESTEP:.1f} s{planned} "
            f"recorded, {d.rows} samples; the run stopped while it was taken): it cannot be "
            f"resumed; start again with 'liveteach peg-in-hole --out {folder} --force' (moves "
            f"this session aside)")
    t = d["t"] - d["t"][0]
    return t, d["slave"], float(end["period_s"])


def _person(folder: Path, history: ModelHistory) -> dict | None:
    """What the person knew at the end of the recorded runs (module docstring), or None."""
    try:
        events = read_log(folder).events
    except SessionError:
        return None
    last = next((e for e in reversed(events) if e["kind"] == "person"), None)
    if last is None:
        return None
    known = {"known_blocked": list(last["known_blocked"]),
             "expects_learned": list(last["expects_learned"])}
    if any(e.get("kind") == "revert" and e.get("wall_time", 0.0) > last["wall_time"]
           for e in history.events):
        known["expects_learned"] = []  # the person undid its corrections and knows it
    return known


def current_models(folder, history) -> list:
    """The model of each axis (x, y, z) current in ``history``; :class:`SessionError` naming an
    axis that has none."""
    missing = [AXES[a] for a in range(3) if a not in history.current_ids]
    if missing:
        raise SessionError(f"{folder}: no current model of axis {', '.join(missing)}")
    return [history.current_model(a) for a in range(3)]


def demonstration_if_recorded(folder):
    """:func:`recorded_demonstration`, or None when the folder holds no complete one."""
    try:
        return recorded_demonstration(folder)
    except SessionError:
        return None


def resume_session(session_dir, cycles: int | None = None, progress: bool = True,
                   realtime: bool = False, figures: bool = True) -> dict:
    """Run more supervised cycles of a recorded peg-in-hole session.

    Parameters
    ----------
    session_dir : path
        A folder written by ``liveteach peg-in-hole`` (or by an earlier resume).
    cycles : int, optional
        Supervised cycles to run, >= 1; default 2, or the session's planned cycles for a
        session killed before its supervised execution (module docstring).
    progress : bool
        Progress bar on stderr.
    realtime : bool
        Pace the cycles on the wall clock (learning on a worker thread).
    figures : bool
        Write ``resume_NN_fig3.png`` and ``resume_NN_fig4.png``.

    Returns
    -------
    dict, also written to ``resume_NN.json``: ``resume`` (NN), ``started_from`` (the version id
    of each axis it started from), ``fitted_from_demonstration`` (the originals were fitted by
    this resume), ``person`` (the person's knowledge restored, or None), ``new_versions``,
    ``holes`` (depths in its first and last cycle and of the final models, as in the peg-in-hole
    summary), ``locality_rms_mm`` and ``locality_outside_interventions_mm`` against the models it
    started from, ``updates``, ``updates_per_cycle``, ``interventions`` (the person's pushes:
    ``[t_start, t_end, hole, kind]``), ``stopped``, ``timing``.

    Raises
    ------
    SessionError
        Not a session folder, not a peg-in-hole session, an incomplete demonstration and no
        models, or a model of an axis missing.
    ValueError
        ``cycles`` < 1.
    """
    cycles = check_int("cycles", cycles, min=1, allow_none=True)
    folder = Path(session_dir)
    read_config(folder)  # a session folder, before a lock file is made in it
    with SessionLock(folder):  # never two processes on one session
        return _resume(folder, cycles, progress, realtime, figures)


def _resume(folder: Path, cycles: int | None, progress: bool, realtime: bool,
            figures: bool) -> dict:
    settings = read_config(folder)
    if settings.get("scenario") != SCENARIO:
        scenario = settings.get("scenario")
        if isinstance(scenario, str) and scenario.startswith("teach"):
            task = scenario.split(" ", 1)[-1]
            raise SessionError(f"{folder}: a teaching session ({scenario!r}), which resume does "
                               "not continue (it runs the simulated person): go on teaching with "
                               f"'liveteach teach {task} --out {folder} --resume'; "
                               f"'liveteach history {folder}' lists its versions")
        raise SessionError(f"{folder}: not a peg-in-hole session (scenario {scenario!r})")
    try:
        cfg = PegInHoleConfig.from_session(settings)
    except (TypeError, ValueError) as e:
        raise SessionError(f"{folder / 'session.json'}: bad settings ({e})") from None
    plan = cfg.plan
    blocked = cfg.blocked
    n_resumes = int(settings.get("resumes", 0))
    history = ModelHistory(folder) if (folder / "history.json").exists() else None
    # no supervised execution yet: no history, or only some of the originals (killed while they
    # were written)
    fitted = history is None or (not any(r.parent is not None for r in history.versions())
                                 and any(a not in history.current_ids for a in range(3)))
    # killed before the supervised execution: the demonstration is needed; else for Fig. 3 only
    demo = recorded_demonstration(folder) if fitted else demonstration_if_recorded(folder)
    if fitted:  # killed before the supervised execution: fit from the demonstration
        if demo is None:
            raise SessionError(f"{folder}: no models and no recorded demonstration: nothing to "
                               f"resume from; start again with 'liveteach peg-in-hole --out "
                               f"{folder} --force'")
        t_demo, X_demo, period = demo
        models, _ = fit_models(t_demo, X_demo, period, cfg.n_components)
        cap_t = cap_time_after_last_insertion(GMRAgent(models), period, plan)
        state = {"period_s": period, "cap_time_s": cap_t, "stage": "supervised execution"}
        write_config(folder, session_config(cfg, resumes=n_resumes, **state))
        cycles = cfg.cycles if cycles is None else cycles
        start_ids, person, seed, cap_time = None, None, cfg.seed, cap_t
    else:
        models = current_models(folder, history)
        start_ids = {AXES[a]: history.current_ids[a] for a in range(3)}
        period = float(settings["period_s"])
        state = {k: settings.get(k) for k in ("period_s", "cap_time_s", "stage")}
        cycles = 2 if cycles is None else cycles
        person = _person(folder, history)
        cap_time = None
    n_resume = n_resumes + 1
    if not fitted:
        seed = cfg.seed * 1000 + 500 + n_resume
    bar = progress_bar(int(round(cycles * period / TIMESTEP)), enabled=progress)
    wall0 = time.perf_counter()
    n_before = len(history.versions()) if history is not None else 0
    del history  # the recorder reopens it: one writer
    recorder = SessionRecorder(folder, background=realtime)
    try:
        if fitted:
            have = set(recorder.history.current_ids)
            for i, mod in enumerate(models):
                if i not in have:
                    recorder.original(mod, i, note=f"original {AXES[i]}")
            start_ids = {AXES[a]: recorder.history.current_ids[a] for a in range(3)}
            n_before = len(recorder.history.versions())
        recorder.event("resume", 0.0, resume=n_resume, from_versions=start_ids, cycles=cycles,
                       fitted_from_demonstration=fitted, person=person)
        log = supervise(models, period, cycles=cycles, blocked=blocked,
                        cap_time=0.0 if cap_time is None else cap_time,
                        coupling=cfg.coupling, learning=True, batch_size=cfg.batch_size,
                        alpha=cfg.alpha, threshold=cfg.threshold, seed=seed, plan=plan,
                        progress=bar, label=f"resume {n_resume}",
                        input_marginal=cfg.input_marginal,
                        clock=RealClock(TIMESTEP) if realtime else None, threaded=realtime,
                        faults=cfg.faults, recorder=recorder, person=person,
                        **dad_coupling(cfg))
    finally:
        recorder.close()
        bar.close()
    write_config(folder, session_config(cfg, resumes=n_resume, **state))
    threshold = cfg.threshold
    meas = measure_run(log, GMRAgent(models), blocked, threshold)  # against its start models
    versions = recorder.history.versions()
    ups = log.learner.updates(DAD_AXIS)
    summary = {
        "resume": n_resume, "cycles": cycles, "started_from": start_ids,
        "fitted_from_demonstration": fitted, "person": person,
        "new_versions": [r.id for r in versions[n_before:]],
        "current": {AXES[a]: recorder.history.current_ids[a] for a in range(3)},
        "holes": meas["holes"], "locality_rms_mm": meas["locality_rms_mm"],
        "locality_outside_interventions_mm": meas["locality_outside_interventions_mm"],
        "updates": meas["updates"],
        "updates_per_cycle": [int(sum(c * period <= u.t_swapped < (c + 1) * period
                                      for u in ups)) for c in range(meas["cycles_run"])],
        "interventions": [[float(a), None if b is None else float(b), int(h), kind]
                          for a, b, h, kind in log.operator.log.interventions],
        "dominance_max_per_cycle": meas["dominance_max"],
        "stopped": log.extra["stopped"],
        "timing": {"wall_s": time.perf_counter() - wall0, "simulated_s": len(log.t) * TIMESTEP}}
    lio.write_json(folder / f"resume_{n_resume:02d}.json", summary)
    if figures:
        from liveteach.plots import teleop as tplots
        stem = folder / f"resume_{n_resume:02d}"
        agent = GMRAgent(models)
        t_d, y_d = (demo[0], demo[1][:, DAD_AXIS]) if demo is not None else (np.empty(0),) * 2
        tplots.fig3(f"{stem}_fig3.png", t_d, y_d, period, models[DAD_AXIS], agent.phases,
                    agent.table(DAD_AXIS), [GMRAgent([u.model]).table(0) for u in ups])
        tplots.fig4(f"{stem}_fig4.png", log.t, log.gamma[:, DAD_AXIS], log.master[:, DAD_AXIS],
                    log.ref[:, DAD_AXIS], log.slave[:, DAD_AXIS], period, meas["cycles_run"],
                    threshold, meas["modified_phase_ranges"], cap_time if blocked else None)
    return summary


__all__ = ["recorded_demonstration", "resume_session"]
