"""``liveteach teach nullspace``: a person teaches the arm's elbow to avoid an obstacle by
pushing it, while the end effector keeps its path.

The null-space experiment (:mod:`~liveteach.scenarios.arm.nullspace`) with a person instead of
the simulated hand in the pushed executions:

1. The end-effector primitive is taught as in the experiment; an execution with nobody touching
   the robot (in simulated time, before the session starts) gives the nominal elbow path, and the
   obstacle (a sphere) is placed on it: the experiment's own setup
   (:func:`~liveteach.scenarios.arm.nullspace.nullspace_setup`).
2. The arm executes the primitive again and again, each execution on the wall clock at 1 kHz.
   The person watches in a viewer (the obstacle a red ball, the nominal elbow path grey) and
   pushes the elbow away from the obstacle (Ctrl + right drag on link 3, preselected): the
   viewer's spring stretch times ``gain`` (:data:`NS_DRAG_GAIN`: a 5 cm drag is 4.5 N, the
   experiment's push) is the external force at the elbow that the momentum observer estimates.
   Between Task Transition Control's thresholds (3 and 6 N) the interaction task enters at low
   priority: the elbow moves in the null space of the end-effector task and the end effector
   keeps its path. A harder push gives the interaction the first priority and the end effector
   yields, as in the report.
3. **An execution is pushed** when the interaction task had the low priority for at least
   ``min_guided_s`` and the first priority for less than that (a push so hard that the end
   effector left its path is not a null-space demonstration; the panel says so). Its elbow path
   (columns t, x, y, z, the whole execution at 100 Hz, as in the experiment) is an elbow
   demonstration.
4. **Learning**: once ``pushes`` demonstrations are recorded (the experiment's
   :data:`~liveteach.scenarios.arm.nullspace.N_PUSH_DEMOS`), or earlier when the person presses
   ``learn``, a left-right HMM is fitted to them as in the experiment and its Gaussian regression
   joins the task stack at low priority (free definition = (ee, elbow)) in the next executions:
   the person sees the elbow go around the obstacle (the learned elbow path blue). A pushed
   execution once a model is learned adds its demonstration and the model is fitted again on all.
5. Commands: ``pause`` (between two executions), ``undo`` (one step back: a model learned by
   reaching ``pushes`` or by ``learn`` is dropped and its demonstrations kept; otherwise the last
   demonstration is dropped, with the model fitted with it), ``learn``, ``save`` (ends the session
   after the execution in progress).

Measures (``summary.json``), in millimetres against the nominal execution, as the experiment's:
each execution's least obstacle clearance (upper arm and forearm, negative inside), largest
end-effector error and largest elbow displacement; ``obstacle_clearance_mm.before_learning`` (the
nominal execution), ``.after_learning`` and ``ee_error_max_mm_after_learning`` (the last execution
that ran with a learned elbow model and nobody pushing), ``.during_push``,
``ee_error_max_mm_during_push`` and ``elbow_displacement_mm_during_push`` (the pushed executions).
Outputs: ``demos/demo_<d>.csv`` (end effector), ``demos/elbow_<k>.csv`` (pushed execution k),
``models/ee_hmm.npz``, ``models/elbow_hmm_<j>.npz`` (every elbow model fitted, kept after an
undo; ``current_elbow_model_file`` names the one in use), ``session.json``.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np

from liveteach.numerics.validation import check_int
from liveteach.scenarios.arm.nullspace import (N_PUSH_DEMOS, NS_GAINS, OBSTACLE_RADIUS,
                                               fit_elbow_model, measures, nullspace_setup)
from liveteach.scenarios.arm.teach import (GHOST_RGBA, REFERENCE_RGBA, ArmSessionOptions,
                                           ArmTeaching, ViewerHand, realtime_summary,
                                           start_session)
from liveteach.scenarios.arm.teaching import START_Q, execute, generated_reference
from liveteach.storage.files import save_demo_csv, write_json
from liveteach.storage.session import write_config

SCENARIO = "teach nullspace"

#: the link the person pushes (its end is the elbow), preselected in the viewer
ELBOW_LINK = "link3"
#: the person's stiffness on the elbow, N/m of the viewer's spring stretch: a 5 cm drag is 4.5 N
#: (the experiment's push), a drag between 3.3 and 6.7 cm is between Task Transition Control's
#: thresholds (3 and 6 N: low priority)
NS_DRAG_GAIN = 90.0

BUTTONS = (("pause", "pause"), ("undo", "undo last step"), ("learn", "learn the elbow now"),
           ("save", "save and quit"))

OBSTACLE_RGBA = (0.9, 0.15, 0.1, 0.5)
ELBOW_RGBA = (0.2, 0.4, 1.0, 0.9)
DEMO_RGBA = (1.0, 0.6, 0.1, 0.7)
#: points at most per polyline of the view (the overlay holds 1000 segments in all)
VIEW_POINTS = 150


@dataclass
class NullspaceTeachOptions(ArmSessionOptions):
    """The options of ``liveteach teach nullspace``: :class:`~liveteach.scenarios.arm.teach.
    ArmSessionOptions` (``min_guided_s``: time at low priority for an execution to count as
    pushed) and

    Attributes
    ----------
    pushes : int
        Pushed executions after which the elbow model is learned (``learn`` learns earlier).
    """

    gain: float = NS_DRAG_GAIN
    pushes: int = N_PUSH_DEMOS

    def check(self) -> None:
        self.pushes = check_int("pushes", self.pushes, min=1, max=100)

    def settings(self) -> dict:
        return {**super().settings(), "pushes": int(self.pushes)}


def _thin(points: np.ndarray) -> np.ndarray:
    step = max(1, int(np.ceil(len(points) / VIEW_POINTS)))
    return np.vstack([points[::step], points[-1:]])


class NullspaceTeaching(ArmTeaching):
    """The commands and the view of a null-space session: the obstacle, the nominal elbow path,
    the end-effector reference, the last elbow demonstration and the learned elbow path."""

    BUTTONS = BUTTONS

    def __init__(self, viewer, options: NullspaceTeachOptions, centre: np.ndarray,
                 nominal_elbow: np.ndarray):
        super().__init__(viewer, options)
        #: the obstacle's centre (3,), m
        self.centre = np.asarray(centre, dtype=float)
        self.nominal_elbow = _thin(nominal_elbow)
        self.elbow = self.demo = None
        self.status.update(demos=0, model="none")

    def lines(self) -> list:
        # the ball: a capsule of radius OBSTACLE_RADIUS around a 0.2 mm segment
        c = self.centre
        out = [{"points": np.array([c - [0, 0, 1e-4], c + [0, 0, 1e-4]]),
                "rgba": OBSTACLE_RGBA, "width": OBSTACLE_RADIUS, "style": "tube"},
               {"points": self.nominal_elbow, "rgba": GHOST_RGBA, "width": 0.002}]
        if self.ref is not None:
            out.append({"points": self.ref, "rgba": REFERENCE_RGBA, "width": 0.003})
        if self.demo is not None:
            out.append({"points": self.demo, "rgba": DEMO_RGBA, "width": 0.002})
        if self.elbow is not None:
            out.append({"points": self.elbow, "rgba": ELBOW_RGBA, "width": 0.003})
        return out

    def text(self) -> str:
        st = self.status
        return "\n".join([
            f"execution {st['execution']}   elbow demonstrations {st['demos']}/{self.opt.pushes}"
            f"   elbow model: {st['model']}" + ("   PAUSED (press pause)" if self.paused else ""),
            f"t {st['t']:5.2f} s   estimated push {st['force']:.1f} N",
            "Ctrl + right drag on the elbow (link 3) to push it away from the red ball, gently",
            "(3-6 N): the hand keeps its path; the arm learns the elbow's pushed paths",
            st["message"]])


def run_nullspace_teach(out_dir, options: NullspaceTeachOptions | None = None, *, viewer=None,
                        script=None, force: bool = False, on_ready=None, progress: bool = True,
                        primitive=None) -> dict:
    """Run a null-space teaching session into ``out_dir`` (module docstring); returns the
    summary.

    Parameters
    ----------
    out_dir : path
    options : NullspaceTeachOptions
    viewer : liveteach.sim.viewer.Viewer, optional
        Running on an :class:`LWR4Arm`'s model (``open_viewer(kind, LWR4Arm().model,
        select=ELBOW_LINK)``); the caller closes it.
    script : callable(k, t, pos, vel) -> force (3,) N, optional
        A scripted push on the elbow in execution ``k`` (0 is the first execution).
    on_ready : callable(NullspaceTeaching), optional
        Called before the first execution (its ``centre`` is the obstacle's).
    primitive : (demos, model), optional
        The taught end-effector primitive
        (:func:`~liveteach.scenarios.arm.teach.start_session`).
    """
    opt = options if options is not None else NullspaceTeachOptions()
    wall0 = time.perf_counter()
    out, arm, ee_model = start_session(out_dir, SCENARIO, opt, force, primitive)
    ee_model.save(out / "models" / "ee_hmm.npz")
    setup = nullspace_setup(arm, ee_model)
    arm, nominal = setup.arm, setup.nominal
    write_config(out, {"scenario": SCENARIO, **opt.settings(), "stage": "teaching"})

    # the steps undo goes back through: (elbow demonstrations, model, its file, what it added)
    steps = [((), None, None, "the start")]
    fitted = [0]   # elbow models written so far

    def fit(demos) -> tuple:
        m = fit_elbow_model(demos)
        name = f"models/elbow_hmm_{fitted[0]}.npz"
        m.save(out / name)
        fitted[0] += 1
        return m, name

    teaching = NullspaceTeaching(viewer, opt, setup.centre, nominal["elbow"])
    teaching.ref = _thin(setup.generated[:, 1:])

    def show_step(message: str) -> None:
        demos, model, name, _ = steps[-1]
        teaching.status["demos"] = len(demos)
        teaching.status["model"] = "none" if model is None else f"{name} ({len(demos)} demos)"
        teaching.elbow = None if model is None else _thin(model.generate()[:, 1:])
        teaching.status["message"] = message

    executions, undos, learned, timing = [], [], [], []

    def learn(k: int, how: str) -> None:
        demos = steps[-1][0]
        m, name = fit(demos)
        steps.append((demos, m, name, f"the elbow model {name}"))
        learned.append({"execution": k, "model_file": name, "demos": len(demos), "how": how})
        show_step(f"learned the elbow from {len(demos)} pushed executions ({name})")

    def on_command(c: str, k: int) -> None:
        demos, model, _, _ = steps[-1]
        if c == "undo":
            if len(steps) == 1:
                teaching.status["message"] = "nothing to undo"
                return
            _, _, _, how = steps.pop()
            undos.append({"execution": k, "undone": how, "demos": len(steps[-1][0]),
                          "model_file": steps[-1][2]})
            show_step(f"undone: {how}")
        elif c == "learn":
            if not demos:
                teaching.status["message"] = "push the elbow first: nothing to learn from"
            elif model is not None:
                teaching.status["message"] = "already learned from these demonstrations"
            else:
                learn(k, "learn")

    teaching.start()
    if on_ready is not None:
        on_ready(teaching)
    try:
        for k in range(opt.executions):
            if not teaching.wait(lambda c, _k=k: on_command(c, _k)):
                break
            demos, model, name, _ = steps[-1]
            teaching.status["execution"] = k + 1
            arm.reset(START_Q)
            hand = ViewerHand(ELBOW_LINK, viewer, arm, opt.gain,
                              script=(lambda t, p, v, _k=k: script(_k, t, p, v))
                              if script is not None else None,
                              publish_every=opt.publish_every, status=teaching.status)
            rec = execute(arm, setup.duration, ee_ref=setup.ref, hand=hand, gains=NS_GAINS,
                          elbow_ref=generated_reference(model.generate())
                          if model is not None else None,
                          clock=opt.clock(arm.dt),
                          status=teaching.status)
            timing.append(rec["tick_stats"])
            dt_rec = float(np.median(np.diff(rec["t"]))) if len(rec["t"]) > 1 else arm.dt
            low_s = float(np.sum(rec["level"] == 1) * dt_rec)
            high_s = float(np.sum(rec["level"] == 2) * dt_rec)
            f_est = np.linalg.norm(rec["force_est"], axis=1)
            teaching.status["force"] = float(f_est.max()) if len(f_est) else 0.0
            m = measures(rec, nominal, arm)
            entry = {"execution": k + 1, "elbow_model_file": name, "low_s": low_s,
                     "high_s": high_s, "max_force_est_n": teaching.status["force"],
                     "clearance_min_mm": 1000.0 * float(m["clearance"].min()),
                     "ee_error_max_mm": 1000.0 * float(m["ee_error"].max()),
                     "elbow_displacement_max_mm": 1000.0 * float(m["displacement"].max()),
                     "pushed": False}
            if high_s >= opt.min_guided_s:
                teaching.status["message"] = (
                    f"execution {k + 1}: pushed too hard ({entry['max_force_est_n']:.1f} N): the "
                    "hand left its path; not learned (push below 6 N)")
            elif low_s >= opt.min_guided_s:
                X = np.column_stack([rec["t"], rec["elbow"]])
                save_demo_csv(out / "demos" / f"elbow_{k + 1}.csv", X, ["t", "x", "y", "z"])
                entry.update(pushed=True, demo_file=f"demos/elbow_{k + 1}.csv")
                teaching.demo = _thin(rec["elbow"])
                demos = demos + (X,)
                if model is None:
                    steps.append((demos, None, None, f"the elbow path of execution {k + 1}"))
                    show_step(f"recorded the elbow path of execution {k + 1} "
                              f"({low_s:.1f} s pushed)")
                    if len(demos) >= opt.pushes:
                        learn(k + 1, "pushes")
                else:
                    m2, name2 = fit(demos)
                    steps.append((demos, m2, name2,
                                  f"the elbow path of execution {k + 1} and {name2}"))
                    learned.append({"execution": k + 1, "model_file": name2,
                                    "demos": len(demos), "how": "push"})
                    show_step(f"learned the elbow path of execution {k + 1} too ({name2})")
            executions.append(entry)
            if progress:
                print(f"liveteach teach: execution {k + 1}: least clearance "
                      f"{entry['clearance_min_mm']:.0f} mm, end-effector error <= "
                      f"{entry['ee_error_max_mm']:.1f} mm, pushed {low_s:.2f} s"
                      + (", recorded" if entry["pushed"] else ""), file=sys.stderr, flush=True)
    finally:
        teaching.stop()
    pushed = [e for e in executions if e["pushed"]]
    after = [e for e in executions if e["elbow_model_file"] is not None and e["low_s"] == 0.0
             and e["high_s"] == 0.0]
    summary = {
        "format_version": 1, "scenario": SCENARIO, "settings": opt.settings(),
        "obstacle_centre_m": [float(x) for x in setup.centre],
        "obstacle_radius_m": OBSTACLE_RADIUS,
        "executions": executions, "undos": undos, "learned": learned,
        "elbow_demos_kept": len(steps[-1][0]), "current_elbow_model_file": steps[-1][2],
        "obstacle_clearance_mm": {
            "before_learning": 1000.0 * float(setup.clearance_before.min()),
            "after_learning": after[-1]["clearance_min_mm"] if after else None,
            "during_push": [e["clearance_min_mm"] for e in pushed]},
        "ee_error_max_mm_during_push": max((e["ee_error_max_mm"] for e in pushed), default=None),
        "elbow_displacement_mm_during_push": min((e["elbow_displacement_max_mm"]
                                                  for e in pushed), default=None),
        "ee_error_max_mm_after_learning": after[-1]["ee_error_max_mm"] if after else None,
        "realtime": realtime_summary(timing) if opt.realtime else None,
        "wall_s": time.perf_counter() - wall0}
    write_json(out / "summary.json", summary)
    write_config(out, {"scenario": SCENARIO, **opt.settings(), "stage": "done"})
    return summary


__all__ = ["ELBOW_LINK", "NS_DRAG_GAIN", "SCENARIO", "NullspaceTeachOptions",
           "NullspaceTeaching", "run_nullspace_teach"]
