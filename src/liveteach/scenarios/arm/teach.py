"""``liveteach teach goal-refinement``: a person refines the arm's motion by pushing it.

The goal-refinement experiment (:mod:`~liveteach.scenarios.arm.goal_refinement`) with a person
instead of the simulated hand in the refinement executions:

1. The primitive is taught as in the experiment (the simulated person's kinesthetic
   demonstrations, a left-right HMM).
2. The arm executes the primitive again and again, each execution on the wall clock at 1 kHz
   (:class:`~liveteach.runtime.arm.ArmLoop` through :func:`~liveteach.scenarios.arm.teaching.
   execute`). The person watches in a viewer and, when the motion should go elsewhere, pushes the
   end effector (Ctrl + right drag on the arm's last link, preselected): the viewer's pull times
   ``gain`` is the external force on link 7 that the momentum observer estimates; above the
   Task Transition Control thresholds the interaction task takes the first priority and the arm
   yields, as in the report.
3. **At the end of an execution the person guided** (the interaction task had the first priority
   for at least ``min_guided_s``), the recorded end-effector path is a new demonstration and
   ``HMM.refine(demo, forgetting=eta)`` gives the next model, as in the experiment. An execution
   without guidance leaves the model as it is.
4. Commands (the page's buttons, the desktop window's keys): ``pause`` (between two executions,
   the arm waits), ``undo`` (back to the model before the last refinement), ``save`` (ends the
   session after the execution in progress).
5. The view shows the generated trajectory (green), the one before the last refinement (the
   ghost, grey), and a panel with the execution, the refinements, the TTC level and the force
   the observer estimates.

Outputs as the experiment's (``summary.json``, ``demos/``, ``models/hmm_<k>.npz``), plus
``session.json`` with the options.

:mod:`~liveteach.scenarios.arm.teach_nullspace` (``liveteach teach nullspace``) is made of the
same parts: :class:`ArmSessionOptions`, :func:`start_session`, :class:`ViewerHand` and
:class:`ArmTeaching` (its buttons and view overridden).
"""
from __future__ import annotations

import collections
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from liveteach.numerics.validation import check_int, check_real
from liveteach.runtime.loop import SimClock, session_clock
from liveteach.scenarios.arm.goal_refinement import FORGETTING, REANCHOR
from liveteach.scenarios.arm.teaching import (SETTLE, START_Q, demo_array, execute,
                                              generated_reference, output_folder,
                                              teach_primitive)
from liveteach.sim.arm import LWR4Arm
from liveteach.sim.viewer import present, spring_mass
from liveteach.storage.files import save_demo_csv, write_json
from liveteach.storage.session import write_config

SCENARIO = "teach goal-refinement"

#: the person's stiffness on the arm, N/m of the viewer's spring stretch. MuJoCo's spring pulls
#: ``100 * m * stretch`` with ``m`` the link's effective mass at the grasp (5.3 kg for link 7 at
#: the start posture, 66 times the peg rig's handle): the pull is turned back into the stretch and
#: times this, so a 5 cm drag is 10 N, above Task Transition Control's 5 N upper threshold
ARM_DRAG_GAIN = 200.0
#: the largest push a person applies through the viewer, N
ARM_MAX_FORCE = 30.0

#: the page's buttons for the arm
BUTTONS = (("pause", "pause"), ("undo", "undo last refinement"), ("save", "save and quit"))

REFERENCE_RGBA = (0.1, 0.8, 0.2, 0.9)
GHOST_RGBA = (0.6, 0.6, 0.6, 0.6)


class ArmTeachError(ValueError):
    """A bad option of an arm teaching session."""


@dataclass
class ArmSessionOptions:
    """What the arm's teaching sessions (``liveteach teach goal-refinement``, ``... nullspace``)
    share.

    Attributes
    ----------
    seed : int
        Seed of the simulated demonstrations the primitive is taught from.
    executions : int
        Executions at most (``save`` ends the session earlier).
    gain : float
        The person's force per metre of the viewer's spring stretch, N/m (:data:`ARM_DRAG_GAIN`).
    min_guided_s : float
        Time with the interaction task at the priority the session asks for (first: guided;
        low: pushed in the null space) for an execution to count and be learned, s.
    realtime : bool
        Each execution on the wall clock (a person watching); False: simulated time (scripts).
    start_paused : bool
        Wait before the first execution until the person presses ``pause``.
    publish_every : int
        Ticks between two copies of the world into the viewer.
    rt_priority : int, optional
        Run the 1 kHz loop's thread under ``SCHED_FIFO`` at this priority (1-99; Linux, with the
        right to; :func:`~liveteach.runtime.loop.session_clock`). None (default): normal
        priority.
    """

    seed: int = 0
    executions: int = 20
    gain: float = ARM_DRAG_GAIN
    min_guided_s: float = 0.2
    realtime: bool = True
    start_paused: bool = False
    publish_every: int = 16
    rt_priority: int | None = None

    def __post_init__(self):
        try:  # the project's checks; the message names the option
            self.executions = check_int("executions", self.executions, min=1, max=1000)
            for name in ("gain", "min_guided_s"):
                setattr(self, name, check_real(name, getattr(self, name), min=0,
                                               include=(False, True)))
            if self.rt_priority is not None:
                self.rt_priority = check_int("rt_priority", self.rt_priority, min=1, max=99)
            self.check()
        except ValueError as e:
            raise ArmTeachError(f"teach: {e}") from None

    def check(self) -> None:
        """A session's own options (ValueError naming the option)."""

    def settings(self) -> dict:
        return {"seed": int(self.seed), "executions": int(self.executions),
                "gain": float(self.gain), "min_guided_s": float(self.min_guided_s),
                "realtime": bool(self.realtime), "rt_priority": self.rt_priority}

    def clock(self, dt: float):
        """The clock of one execution: the wall clock (under ``rt_priority``) or simulated time."""
        return session_clock(dt, self.rt_priority) if self.realtime else SimClock(dt)


def realtime_summary(stats: list) -> dict:
    """The session's real-time record from its executions' :class:`TickStats`: ticks, missed
    deadlines and how the loop was scheduled (the first execution's; the same for all)."""
    return {"ticks": sum(len(s.compute_s) for s in stats),
            "missed_deadlines": sum(int(s.missed.sum()) for s in stats),
            "scheduling": stats[0].scheduling if stats else "normal"}


@dataclass
class ArmTeachOptions(ArmSessionOptions):
    """The options of ``liveteach teach goal-refinement``: :class:`ArmSessionOptions` and

    Attributes
    ----------
    forgetting : float
        Weight of the new demonstration in a refinement (the experiment's 0.6).
    """

    forgetting: float = FORGETTING

    def check(self) -> None:
        self.forgetting = check_real("forgetting", self.forgetting, min=0, max=1,
                                     include=(False, True))

    def settings(self) -> dict:
        return {**super().settings(), "forgetting": float(self.forgetting)}


class ViewerHand:
    """The person's hand on the arm for :class:`~liveteach.sim.arm.ArmWithHand`: the viewer's
    pull on ``link`` (N, world frame) times ``gain``, plus a scripted force if given; it also
    copies the arm's state into the viewer every ``publish_every`` steps.

    Parameters
    ----------
    link : str
    viewer : liveteach.sim.viewer.Viewer or None
    arm : LWR4Arm
    gain : float
    script : callable(t, pos (3,), vel (3,)) -> force (3,) N, optional
        A scripted push (tests, demonstrations of the interface).
    max_force : float
        The viewer's force is limited to this, N.
    """

    def __init__(self, link: str, viewer, arm: LWR4Arm, gain: float, script=None,
                 publish_every: int = 16, status=None, max_force: float = ARM_MAX_FORCE):
        self.link, self.viewer, self.arm, self.gain = link, viewer, arm, float(gain)
        self.script, self.every, self.status = script, int(publish_every), status
        self.max_force = float(max_force)
        self._id = viewer.body_id(link) if viewer is not None else -1
        self._k = 0
        self._spring = (100.0 * spring_mass(arm.model, arm.data, link) if viewer is not None
                        else 1.0)

    def force(self, t: float, pos, vel, dt: float) -> np.ndarray:
        f = np.zeros(3)
        v = self.viewer
        if v is not None:
            if self._k % self.every == 0:
                v.publish(self.arm.data)
            # the viewer's pull -> the spring's stretch (m) -> the person's force
            pull = self.gain / self._spring * v.wrench(self._id)[:3]
            n = float(np.linalg.norm(pull))
            f += pull if n <= self.max_force else pull * (self.max_force / n)
        self._k += 1
        if self.script is not None:
            f += np.asarray(self.script(t, pos, vel), dtype=float)
        if self.status is not None:
            self.status["t"] = t
        return f


class ArmTeaching:
    """The person's commands and the view of an arm teaching session (module docstring).

    A session with other commands or another view subclasses it: :attr:`BUTTONS` (the commands),
    :meth:`lines` and :meth:`text` (what the presenter thread shows a few times a second)."""

    #: (command, label) of the page's buttons
    BUTTONS = BUTTONS

    def __init__(self, viewer, options: ArmSessionOptions):
        self.viewer, self.opt = viewer, options
        self.paused = bool(options.start_paused)
        self.quit = False
        self._queue: collections.deque = collections.deque()
        self.status = {"t": 0.0, "execution": 0, "refinements": 0, "message": "",
                       "level": 0, "force": 0.0}
        self.ref = self.ghost = None
        self._stop = threading.Event()
        self._thread = None

    def command(self, name: str) -> None:
        """Queue one of :attr:`BUTTONS`' commands (any thread)."""
        name = " ".join(str(name).split())
        if name not in {c for c, _ in self.BUTTONS}:
            raise ArmTeachError(f"teach: unknown command {name!r}: give one of "
                                + ", ".join(c for c, _ in self.BUTTONS))
        self._queue.append(name)

    def take(self) -> list[str]:
        out = []
        while self._queue:
            out.append(self._queue.popleft())
        return out

    def wait(self, on_command) -> bool:
        """Between two executions: take the queued commands (``pause`` toggles, ``save`` ends,
        any other goes to ``on_command(name)``) and wait while paused; False once saved."""
        while self.paused or self._queue:
            for c in self.take():
                if c == "pause":
                    self.paused = not self.paused
                elif c == "save":
                    self.quit = True
                else:
                    on_command(c)
            if self.quit:
                return False
            if self.paused:
                time.sleep(0.02)
        return not self.quit

    def lines(self) -> list:
        """The view's polylines (:meth:`liveteach.sim.viewer.Viewer.show`): the reference and
        its ghost."""
        lines = []
        if self.ghost is not None:
            lines.append({"points": self.ghost, "rgba": GHOST_RGBA, "width": 0.002})
        if self.ref is not None:
            lines.append({"points": self.ref, "rgba": REFERENCE_RGBA, "width": 0.003})
        return lines

    def text(self) -> str:
        """The panel's status text."""
        st = self.status
        return "\n".join([
            f"execution {st['execution']}   refinements {st['refinements']}"
            + ("   PAUSED (press pause)" if self.paused else ""),
            f"t {st['t']:5.2f} s   TTC level {st['level']}   "
            f"estimated push {st['force']:.1f} N",
            "Ctrl + right drag on the arm's last link to guide it;",
            "the arm learns the guided path when the motion ends",
            st["message"]])

    def start(self) -> None:
        if self.viewer is not None:
            self._thread = threading.Thread(target=self._present, daemon=True,
                                            name="liveteach-arm-presenter")
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def _present(self) -> None:
        def step(n: int) -> None:
            for c in self.viewer.commands():
                try:
                    self.command(c)
                except ArmTeachError:
                    pass
            if n % 4 == 0:
                self.viewer.show(self.lines(), self.text(), self.BUTTONS)

        present(self.viewer, self._stop, step, who="liveteach teach")  # (sim.viewer.present)


def start_session(out_dir, scenario: str, opt: ArmSessionOptions, force: bool,
                  primitive=None):
    """The start of an arm teaching session: the output folder (an earlier session in it moved
    aside with ``force``), ``session.json``, and the end-effector primitive taught as in the
    experiments (:func:`~liveteach.scenarios.arm.teaching.teach_primitive`, ``opt.seed``), its
    demonstrations in ``demos/demo_<d>.csv``.

    Parameters
    ----------
    primitive : (demos, model), optional
        What ``teach_primitive(LWR4Arm(q0=START_Q), seed=opt.seed)`` returned (its first two
        values), to start from it instead of teaching it again (it is the same for a seed).

    Returns
    -------
    (out, arm, model): the folder (Path), the arm (``LWR4Arm`` at the start posture's model)
    and the end-effector ``HMM``.
    """
    out = output_folder(out_dir, force)  # a folder with a session: refused, or moved aside
    write_config(out, {"scenario": scenario, **opt.settings(), "stage": "demonstration"})
    arm = LWR4Arm(q0=START_Q)
    if primitive is None:
        demos, model, _ = teach_primitive(arm, seed=opt.seed, progress=False)
    else:
        demos, model = primitive
    for d, X in enumerate(demos):
        save_demo_csv(out / "demos" / f"demo_{d}.csv", X, ["t", "x", "y", "z"])
    return out, arm, model


def run_arm_teach(out_dir, options: ArmTeachOptions | None = None, *, viewer=None,
                  script=None, force: bool = False, on_ready=None, progress: bool = True,
                  primitive=None) -> dict:
    """Run an arm teaching session into ``out_dir`` (module docstring); returns the summary.

    Parameters
    ----------
    out_dir : path
    options : ArmTeachOptions
    viewer : liveteach.sim.viewer.Viewer, optional
        Running on an :class:`LWR4Arm`'s model (``open_viewer(kind, LWR4Arm().model,
        select="link7")``); the caller closes it.
    script : callable(k, t, pos, vel) -> force (3,) N, optional
        A scripted push in execution ``k`` (0 is the first execution).
    on_ready : callable(ArmTeaching), optional
        Called before the first execution.
    primitive : (demos, model), optional
        The taught primitive (:func:`start_session`).
    """
    opt = options if options is not None else ArmTeachOptions()
    wall0 = time.perf_counter()
    out, arm, model = start_session(out_dir, SCENARIO, opt, force, primitive)
    model.save(out / "models" / "hmm_0.npz")
    write_config(out, {"scenario": SCENARIO, **opt.settings(), "stage": "teaching"})
    models, files = [model], ["models/hmm_0.npz"]
    saved = 1   # models/hmm_<k>.npz written so far (k < saved)
    teaching = ArmTeaching(viewer, opt)
    teaching.start()
    if on_ready is not None:
        on_ready(teaching)
    executions, undos, timing = [], [], []
    try:
        def undo(_c, k):   # the only other command
            if len(models) > 1:
                models.pop()
                files.pop()
                undos.append({"execution": k, "model": len(models) - 1})
                teaching.status["refinements"] = len(models) - 1
                teaching.status["message"] = "undone: back to the model before"
                teaching.ghost = None
            else:
                teaching.status["message"] = "nothing to undo"

        for k in range(opt.executions):
            if not teaching.wait(lambda c, _k=k: undo(c, _k)):
                break
            model = models[-1]
            gen = model.generate()
            ref = generated_reference(gen)
            teaching.ref = gen[:, 1:]
            teaching.status["execution"] = k + 1
            arm.reset(START_Q)
            hand = ViewerHand("link7", viewer, arm, opt.gain,
                              script=(lambda t, p, v, _k=k: script(_k, t, p, v))
                              if script is not None else None,
                              publish_every=opt.publish_every, status=teaching.status)
            rec = execute(arm, ref.duration + SETTLE, ee_ref=ref, hand=hand, reanchor=REANCHOR,
                          clock=opt.clock(arm.dt),
                          status=teaching.status)
            timing.append(rec["tick_stats"])
            dt_rec = float(np.median(np.diff(rec["t"]))) if len(rec["t"]) > 1 else arm.dt
            guided_s = float(np.sum(rec["level"] == 2) * dt_rec)
            f_est = np.linalg.norm(rec["force_est"], axis=1)
            teaching.status["force"] = float(f_est.max()) if len(f_est) else 0.0
            entry = {"execution": k + 1, "model": len(models) - 1,
                     "end_m": rec["ee"][-1].tolist(), "guided_s": guided_s,
                     "max_force_est_n": teaching.status["force"], "refined": False}
            if guided_s >= opt.min_guided_s:
                demo = demo_array(rec, ref.duration)
                save_demo_csv(out / "demos" / f"guided_{k + 1}.csv", demo, ["t", "x", "y", "z"])
                new = model.refine(demo, forgetting=opt.forgetting)
                models.append(new)
                files.append(f"models/hmm_{saved}.npz")
                new.save(out / files[-1])
                entry.update(refined=True, new_model_file=f"models/hmm_{saved}.npz")
                saved += 1
                teaching.ghost = teaching.ref
                teaching.status["refinements"] = len(models) - 1
                teaching.status["message"] = (f"learned the guided path of execution {k + 1} "
                                              f"({guided_s:.1f} s guided)")
            executions.append(entry)
            if progress:
                print(f"liveteach teach: execution {k + 1}: end "
                      f"{np.round(rec['ee'][-1], 3)} m, guided {guided_s:.2f} s"
                      + (", refined" if entry["refined"] else ""), file=sys.stderr, flush=True)
    finally:
        teaching.stop()
    summary = {"format_version": 1, "scenario": SCENARIO, "settings": opt.settings(),
               "executions": executions, "undos": undos,
               "refinements_kept": len(models) - 1, "current_model_file": files[-1],
               "final_model_end_m": models[-1].generate()[-1, 1:].tolist(),
               "realtime": realtime_summary(timing) if opt.realtime else None,
               "wall_s": time.perf_counter() - wall0}
    write_json(out / "summary.json", summary)
    write_config(out, {"scenario": SCENARIO, **opt.settings(), "stage": "done"})
    return summary
