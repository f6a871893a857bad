"""``liveteach teach peg-in-hole``: a person corrects the rhythmic skill while the rig runs.

The same stages and loop as the experiment (:mod:`~liveteach.scenarios.peg_in_hole.experiment`),
with a person instead of the simulated operator in the supervised execution:

1. **Demonstration and fit** as in the experiment (the simulated operator demonstrates the
   original task once; one GMM per axis), so the person starts from the skill the experiment
   starts from.
2. **Teaching, at 1 kHz on the wall clock.** The rig runs the learned skill through the
   experiment's :class:`~liveteach.runtime.teleop.TeleopLoop` (DAD on y, kinesthetic coupling,
   the mini-batch learner on a worker thread, the safety layer). The person watches in a
   viewer (:mod:`liveteach.sim.viewer`: a browser page or a desktop window) and corrects by
   dragging the master handle with the mouse (Ctrl + right drag): the viewer's spring pull on
   the handle, times ``gain``, *is* the hand force the energy monitor reads, and the coupling's
   display force acts on the same simulated handle, so the person sees the agent's intention as
   a handle that lags the mouse. DAD hands the authority back when the person lets go
   (``release_force``: the mouse's pull is exactly zero once the button is up; see
   :class:`~liveteach.control.authority.DynamicAuthority`). An input device
   (:mod:`liveteach.devices.hands`, optional) adds its force to the mouse's.
3. **The person's commands** (the page's buttons, the desktop window's keys, or
   :meth:`Teaching.command` from a script): ``cap N`` places or removes the cap on hole N,
   ``pause`` holds the world (the loop waits inside one tick; the tick statistics count it as
   one late tick, and the log has ``pause``/``resume`` events), ``undo`` reverts the last
   correction (the session history's revert: the agent and the learner go back to the version
   before it, a batch still being learned is dropped), ``save`` ends the session.
4. **What the view shows** (refreshed by a presenter thread at ``overlay_hz``, never by the
   tick): the agent's reference path (green), the path before the last update (the ghost, grey),
   a bar at the peg tip as long as the operator's authority on y, and a panel with the authority
   per axis, the updates and undos so far and the last update's phase range.
5. **The session** is recorded exactly like the experiment's (``session.json``, ``demo/``,
   ``history.json``, ``models/``, ``log/``, ``summary.json``, ``fig3.png``, ``fig4.png``), so
   ``liveteach history``/``revert`` and the figures work on it.

The loop never waits for the viewer: per tick it calls the viewer's ``wrench`` (a copy), every
``publish_every`` ticks its ``publish`` (one ``mj_getState``), and handles queued commands at the
tick's start.
"""
from __future__ import annotations

import collections
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from liveteach.control.agent import GMRAgent
from liveteach.learning.learner import check_learning_params
from liveteach.numerics.validation import check_choice, check_int, check_real
from liveteach.learning.learner_thread import ThreadedLearner
from liveteach.runtime.loop import (RT_PRIORITY, RT_SPIN_S, SimClock,  # noqa: F401 (re-exported)
                                    format_tick_summary, session_clock)
from liveteach.runtime.teleop import TeleopHooks, TeleopLoop
from liveteach.scenarios.peg_in_hole.config import (AXES, DAD_AXIS, FLUSH_ON_RELEASE,
                                                    HANDLE_START_Y, INPUT_MARGINAL,
                                                    N_COMPONENTS, parse_blocked)
from liveteach.scenarios.peg_in_hole.experiment import (fit_models, learner_update,
                                                        record_demonstration, teleop_controllers)
from liveteach.scenarios.peg_in_hole.measures import RunLog, measure_run
from liveteach.sim.operator import TaskPlan
from liveteach.sim.rig_view import RigView
from liveteach.sim.viewer import present, simplify_polyline
from liveteach.sim.rig import TIMESTEP, SimulatedRig
from liveteach.storage import files as lio
from liveteach.storage.session import (DEMO_SIGNALS, ModelHistory, SessionError, SessionLock,
                                       SessionLog, SessionRecorder, claimed_folder, read_config,
                                       write_config)

#: the session's scenario name in ``session.json``
SCENARIO = "teach peg-in-hole"

#: the viewer's spring pull (``100 * mass * stretch``: 0.8 N for 10 cm on the 80 g handle) times
#: this is the hand force: a 10 cm drag then gives 4 N, a little above the master's 3.3 N
DRAG_GAIN = 5.0

#: hand force (N) at or below which the person counts as having let go (DAD's ``release_force``)
RELEASE_FORCE = 0.05

#: the page's buttons: (command, label)
BUTTONS = tuple([(f"cap {h}", f"cap {h}") for h in range(1, 5)]
                + [("pause", "pause"), ("undo", "undo last correction"),
                   ("save", "save and quit")])

#: colours of the overlay (RGBA)
REFERENCE_RGBA = (0.1, 0.8, 0.2, 0.9)
GHOST_RGBA = (0.6, 0.6, 0.6, 0.6)
AUTHORITY_RGBA = (0.9, 0.2, 0.1, 0.9)
#: the drawn reference and ghost leave out points within this distance of their segments, m
#: (2,048 table points become a few dozen segments; simplified once here, when the reference
#: changes, so the viewer is given the points to draw as they are: "tolerance" 0)
PATH_TOLERANCE = 2e-4


class TeachError(ValueError):
    """A bad option of a teaching session (named, with what to give)."""


@dataclass
class TeachOptions:
    """The options of ``liveteach teach peg-in-hole`` (checked on construction).

    Attributes
    ----------
    seed : int
        Seed of the demonstration (the simulated operator's one cycle).
    cycles : int
        Cycles the session runs at most (``save`` ends it earlier); the log is allocated for them.
    time_scale : float
        Scales the task's durations (a shorter cycle for tests), > 0.
    blocked : tuple of int
        Holes capped from the start (the person adds or removes caps while it runs).
    gain : float
        Hand force per newton of the viewer's spring pull (see :data:`DRAG_GAIN`).
    batch_size, alpha, threshold : learning settings, as the experiment's.
    coupling : bool
        Kinesthetic coupling on the master.
    release_force : float
        DAD's release force, N (:data:`RELEASE_FORCE`).
    n_components : int
    input_marginal : str
        The learner's variant of the partial update: ``"local"`` (the default, as in the
        experiment: :data:`~liveteach.scenarios.peg_in_hole.config.INPUT_MARGINAL`), ``"seed"``
        (the paper's M-step) or ``"keep"``.
    realtime : bool
        Pace on the wall clock (a person is watching); False runs in simulated time (scripts).
    publish_every : int
        Ticks between two copies of the world into the viewer (16: about 60 Hz).
    overlay_hz : float
        How often the presenter thread redraws the overlay and the panel.
    spin_s : float, optional
        :class:`~liveteach.runtime.loop.RealClock`'s spin before each tick, s (default: the
        whole slot, the fewest missed deadlines; a short spin leaves the core to a browser on
        the same machine).
    start_paused : bool
        The world waits at its first tick until the person presses ``pause`` (the CLI's default
        with a viewer: the page may take seconds to load).
    rt_priority : int, optional
        Run the 1 kHz loop's thread under ``SCHED_FIFO`` at this priority (1-99; Linux, with the
        right to; :class:`~liveteach.runtime.loop.RealClock`), spinning only ``RT_SPIN_S`` of
        each slot unless ``spin_s`` says otherwise. None (default): normal priority.
    """

    seed: int = 0
    cycles: int = 20
    time_scale: float = 1.0
    blocked: tuple = ()
    gain: float = DRAG_GAIN
    batch_size: int = 3000
    alpha: float = 10.0
    threshold: float = 0.7
    coupling: bool = True
    release_force: float = RELEASE_FORCE
    n_components: int = N_COMPONENTS
    input_marginal: str = INPUT_MARGINAL
    realtime: bool = True
    publish_every: int = 16
    overlay_hz: float = 5.0
    start_paused: bool = False
    spin_s: float | None = None
    rt_priority: int | None = None

    def __post_init__(self):
        try:  # the project's checks; the message names the option
            self.cycles = check_int("cycles", self.cycles, min=1, max=1000)
            for name in ("time_scale", "gain", "overlay_hz"):
                setattr(self, name, check_real(name, getattr(self, name), min=0,
                                               include=(False, True)))
            self.release_force = check_real("release_force", self.release_force, min=0,
                                            note="N")
            self.publish_every = check_int("publish_every", self.publish_every, min=1, max=1000)
            check_choice("input_marginal", self.input_marginal, ("seed", "keep", "local"))
            self.blocked = parse_blocked(self.blocked) if self.blocked else ()
            check_learning_params(self.batch_size, self.alpha, self.threshold, self.n_components)
            if self.rt_priority is not None:
                self.rt_priority = check_int("rt_priority", self.rt_priority, min=1, max=99)
        except ValueError as e:
            raise TeachError(f"teach: {e}") from None

    @property
    def plan(self) -> TaskPlan:
        return TaskPlan().scaled(self.time_scale)

    def settings(self) -> dict:
        """The options as ``session.json`` stores them."""
        return {"seed": int(self.seed), "cycles": int(self.cycles),
                "time_scale": float(self.time_scale), "blocked": list(self.blocked),
                "gain": float(self.gain), "batch_size": int(self.batch_size),
                "alpha": float(self.alpha), "threshold": float(self.threshold),
                "coupling": bool(self.coupling), "release_force": float(self.release_force),
                "n_components": int(self.n_components), "input_marginal": self.input_marginal,
                "realtime": bool(self.realtime), "rt_priority": self.rt_priority}


@dataclass
class _Shown:
    """What the tick hands the presenter (plain floats and references; no arrays copied)."""

    gamma: tuple = (0.0, 0.0, 0.0)
    slave: tuple = (0.0, 0.0, 0.0)
    t: float = 0.0
    paused: bool = False
    caps: tuple = ()
    updates: int = 0
    undos: int = 0
    last_range: tuple | None = None
    message: str = ""


class Teaching(TeleopHooks):
    """The world around the loop when a person teaches (its hooks): the viewer's pull as the hand
    force, the person's commands, the viewer's copy of the world, and the presenter thread that
    draws the overlay. See the module docstring.

    Parameters
    ----------
    rig : SimulatedRig
    viewer : liveteach.sim.viewer.Viewer or None
        None: no viewer (commands only from :meth:`command`; hand force from ``hand`` or none).
    agent : GMRAgent
    learner : ThreadedLearner
    recorder : SessionRecorder
    options : TeachOptions
    hand : HandInput, optional
        An input device whose force is added to the viewer's pull.
    """

    def __init__(self, rig: SimulatedRig, viewer, agent: GMRAgent, learner, recorder,
                 options: TeachOptions, hand=None):
        self.rig, self.viewer, self.agent, self.learner = rig, viewer, agent, learner
        self.recorder, self.opt, self.hand = recorder, options, hand
        self.loop: TeleopLoop | None = None
        self._body = viewer.body_id("master") if viewer is not None else -1
        self.view = RigView() if viewer is not None else None
        self._queue: collections.deque = collections.deque()
        self._k = 0
        self.paused = False
        self.quit = False
        self.undos: list[dict] = []
        self.pauses: list[dict] = []
        self.caps: list[dict] = []
        self.stop_reason: str | None = None
        #: ``time.monotonic()`` of each tick at which the person's force became nonzero (latency)
        self.pull_onsets: list[float] = []
        self._pulling = False
        # the models swapped in (with their tables), for undo: [(model, prepared)] per version
        self._stack: list = [(agent.models[DAD_AXIS], agent.tabulate(agent.models[DAD_AXIS]))]
        self.shown = _Shown(caps=tuple(sorted(rig.blocked)))
        self._ghost = None
        self._present_stop = threading.Event()
        self._presenter: threading.Thread | None = None
        if options.start_paused:
            self._queue.append("pause")

    # ------------------------------------------------------------------ commands
    def command(self, name: str) -> None:
        """Queue a command (``cap N``, ``pause``, ``undo``, ``save``) for the next tick; any
        thread. ``TeachError`` names an unknown one."""
        name = " ".join(str(name).split())
        if name not in {c for c, _ in BUTTONS}:
            raise TeachError(f"teach: unknown command {name!r}: give one of "
                             + ", ".join(c for c, _ in BUTTONS))
        self._queue.append(name)

    def _from_viewer(self, c: str) -> None:
        """A command from the viewer: a button or key of the session, or a key for a keyboard
        input device (``key NAME down|up``, ``press NAME``); others are ignored."""
        parts = c.split()
        hand = self.hand
        if parts and parts[0] == "key" and len(parts) == 3:
            if hand is not None and hasattr(hand, "key"):
                hand.key(parts[1], parts[2] == "down")
        elif parts and parts[0] == "press" and len(parts) == 2:
            if hand is not None and hasattr(hand, "press"):
                hand.press(parts[1])
        else:
            try:
                self.command(c)
            except TeachError:
                pass

    def _handle(self, name: str, t: float) -> None:
        rec = self.recorder
        if name.startswith("cap "):
            h = int(name.split()[1])
            on = h not in self.rig.blocked
            self.rig.set_cap(h, on)
            self.caps.append({"t_s": t, "hole": h, "on": on})
            rec.event("cap", t, hole=h, on=on)
            self.shown.caps = tuple(sorted(self.rig.blocked))
            self.shown.message = f"cap {'on' if on else 'off'} hole {h}"
        elif name == "pause":
            self.paused = not self.paused
            if self.paused:
                self.pauses.append({"t_s": t, "wall_s": None})
                self._pause_wall = time.monotonic()
            else:
                self.pauses[-1]["wall_s"] = time.monotonic() - self._pause_wall
            rec.event("pause" if self.paused else "resume", t)
            self.shown.paused = self.paused
        elif name == "undo":
            self._undo(t)
        elif name == "save":
            self.quit = True
            rec.event("save", t)

    def _undo(self, t: float) -> None:
        """Undo the last correction. One still being buffered or learned is that one: it is
        dropped and the reference stays as it is (its samples are in the session's log); else the
        last version swapped in is reverted (the history keeps it)."""
        busy = self.learner.in_progress(DAD_AXIS)
        if busy:
            self.learner.reset(DAD_AXIS, self._stack[-1][0])
            self.recorder.event("undo", t, axis=DAD_AXIS, dropped_points=int(busy))
            self.undos.append({"t_s": t, "version": None, "dropped_in_progress": int(busy)})
            self.shown.undos = len(self.undos)
            self.shown.message = ("undone: the correction still being learned was dropped; "
                                  "the reference stays as it is")
            return
        if len(self._stack) < 2:
            self.shown.message = "nothing to undo"
            return
        version = self.recorder.undo(DAD_AXIS, t)
        self._stack.pop()
        model, table = self._stack[-1]
        self.learner.reset(DAD_AXIS, model)
        self.agent.set_model(DAD_AXIS, model, table)
        self.undos.append({"t_s": t, "version": None if version is None else version.id})
        self.shown.undos = len(self.undos)
        self.shown.message = "undone: the reference is back to the version before"
        self._ghost = None

    # ------------------------------------------------------------------ the loop's hooks
    def start(self, t: float) -> None:
        """Swapped-in models onto the undo stack; queued commands; the viewer's copy; a pause
        holds here (the world does not advance)."""
        learner = self.learner
        n_up = len(learner.versions) - 1
        if n_up > self.shown.updates:
            for v in learner.versions[self.shown.updates + 1:]:
                self._stack.append((v.model, learner.prepared.get(v.axis)))
                self.shown.last_range = v.phase_range
            self.shown.updates = n_up
            self.shown.message = "update landed"
        while self._queue:
            self._handle(self._queue.popleft(), t)
        v = self.viewer
        if v is not None:
            if self._k % self.opt.publish_every == 0:
                v.publish(self.view.update(self.rig.data))
            self._k += 1
        while self.paused and not self.quit:
            time.sleep(0.02)
            while self._queue:
                self._handle(self._queue.popleft(), t)
        if self.quit and self.loop is not None:
            self.loop.end_now = True

    def actuated(self, local, f_master: np.ndarray) -> np.ndarray:
        """The person's hand force for this tick: the viewer's pull on the handle times
        ``gain``, plus the input device's force (a lost device is a safe stop)."""
        f = np.zeros(3)
        if self.viewer is not None:
            f += self.opt.gain * RigView.to_rig(self.viewer.wrench(self._body))
        if self.hand is not None and self.stop_reason is None:
            try:
                f += self.hand.hand_force(local.t, local.master_pos, local.master_vel)
                self.hand.display(f_master)
            except OSError as e:
                self.stop_reason = f"input device lost: {e}"
                self.loop.safety.command.stop(self.stop_reason)
                self.loop.stop_tick = int(round(local.t / self.loop.dt))  # this tick's index
                self.recorder.event("stop", local.t, reason=self.stop_reason)
                print(f"liveteach teach: {e}", file=sys.stderr)
        self.rig.apply_hand_force(f)
        pulling = bool(f[0] or f[1] or f[2])
        if pulling and not self._pulling:
            self.pull_onsets.append(time.monotonic())
        self._pulling = pulling
        g, x = self.loop.safety.command.gamma, local.slave_pos
        self.shown.gamma = (float(g[0]), float(g[1]), float(g[2]))
        self.shown.slave = (float(x[0]), float(x[1]), float(x[2]))
        self.shown.t = local.t
        return f

    # ------------------------------------------------------------------ the presenter
    def start_presenter(self) -> None:
        """Start the thread that draws the overlay and forwards the viewer's commands."""
        if self.viewer is None:
            return
        self._presenter = threading.Thread(target=self._present, daemon=True,
                                           name="liveteach-teach-presenter")
        self._presenter.start()

    def stop_presenter(self) -> None:
        self._present_stop.set()
        if self._presenter is not None:
            self._presenter.join(timeout=5.0)

    def reference_path(self, table=None) -> np.ndarray:
        """The agent's reference over one cycle, (n, 3) m, world frame (y from ``table`` if
        given: an earlier version's), simplified to within :data:`PATH_TOLERANCE`."""
        a = self.agent
        cols = [a.table(i) for i in range(3)]
        if table is not None:
            cols[DAD_AXIS] = np.asarray(table)
        path = np.column_stack(cols)
        # a few dozen segments, not the table's 2,048: each is a geom in the page's every frame
        return RigView.to_view(simplify_polyline(np.vstack([path, path[:1]]), PATH_TOLERANCE))

    def _present(self) -> None:
        # the viewer's commands 20 times a second (keys of an input device among them), the
        # overlay at overlay_hz (sim.viewer.present: a failed step does not end it)
        every = max(1, round(20.0 / self.opt.overlay_hz))
        seen = {"updates": -1, "undos": -1, "ref": None, "ghost": None}

        def step(n: int) -> None:
            for c in self.viewer.commands():
                self._from_viewer(c)
            if n % every:
                return
            sh = self.shown
            if (sh.updates, sh.undos) != (seen["updates"], seen["undos"]):
                if sh.updates > seen["updates"] >= 0 and seen["ref"] is not None:
                    seen["ghost"] = seen["ref"]  # the reference before this update
                elif sh.undos != seen["undos"]:
                    seen["ghost"] = None
                seen["ref"] = self.reference_path()
                seen["updates"], seen["undos"] = sh.updates, sh.undos
            self.viewer.show(self._lines(seen["ref"], seen["ghost"], sh), self._text(sh),
                             BUTTONS)

        present(self.viewer, self._present_stop, step, who="liveteach teach")

    @staticmethod
    def _lines(ref, ghost, sh: _Shown) -> list[dict]:
        lines = []
        if ghost is not None:
            lines.append({"points": ghost, "rgba": GHOST_RGBA, "width": 0.0008, "tolerance": 0})
        lines.append({"points": ref, "rgba": REFERENCE_RGBA, "width": 0.001, "tolerance": 0})
        x = np.array(sh.slave)
        g = max(sh.gamma[DAD_AXIS], 0.0)
        if g > 0.01:
            bar = np.array([x + (0.01, 0, 0), x + (0.01, 0.04 * g, 0)])
            lines.append({"points": RigView.to_view(bar), "rgba": AUTHORITY_RGBA,
                          "width": 0.002, "style": "tube"})
        return lines

    def _text(self, sh: _Shown) -> str:
        g = sh.gamma
        rng = "" if sh.last_range is None else \
            f" (phase {sh.last_range[0]:.2f}-{sh.last_range[1]:.2f} rad)"
        return "\n".join([
            f"t {sh.t:7.1f} s   cycle {int(sh.t // self.loop.period) + 1 if self.loop else 1}"
            + ("   PAUSED (press pause)" if sh.paused else ""),
            f"your authority   x {g[0]:.2f}   y {g[1]:.2f}   z {g[2]:.2f}",
            f"updates {sh.updates}{rng}   undos {sh.undos}",
            "caps on: " + (", ".join(str(h) for h in sh.caps) if sh.caps else "none"),
            "Ctrl + right drag the yellow handle to correct",
            sh.message])


class _TeachLoop(TeleopLoop):
    """The experiment's loop, ended at a tick boundary when the person saves."""

    end_now = False

    def tick(self, k: int):
        result = super().tick(k)  # the tick in which the person saved is the last one logged
        return False if self.end_now else result


@dataclass
class TeachResult:
    """What :func:`run_teach` returns: the summary (also ``summary.json``) and the run's log."""

    summary: dict
    log: RunLog
    teaching: Teaching = field(repr=False)


def run_teach(out_dir, options: TeachOptions | None = None, *, viewer=None, hand=None,
              force: bool = False, progress: bool = True, on_ready=None,
              resume: bool = False) -> TeachResult:
    """Run a teaching session into ``out_dir`` (see the module docstring).

    Parameters
    ----------
    out_dir : path
        The session folder (refused if it holds a session, unless ``force``: then moved aside).
    options : TeachOptions
    viewer : liveteach.sim.viewer.Viewer, optional
        A running viewer on a :class:`SimulatedRig`'s model (``open_viewer(kind, rig.model,
        select="master")``); the caller closes it. None: no viewer.
    hand : HandInput, optional
        An input device (:mod:`liveteach.devices.hands`).
    on_ready : callable(Teaching), optional
        Called once the loop is built, before the first tick (a script or a test gets the
        :class:`Teaching` to send commands).

    Returns
    -------
    TeachResult
    """
    opt = options if options is not None else TeachOptions()
    if resume:
        if force:
            raise TeachError("resume continues the session in the folder and force would move "
                             "it aside: give one of them")
        with SessionLock(out_dir):  # the folder's lock held for the session
            return _run_teach(Path(out_dir), opt, viewer, hand, progress, on_ready, True)
    with claimed_folder(out_dir, force) as out:  # the folder's lock held for the session
        return _run_teach(out, opt, viewer, hand, progress, on_ready, False)


def _resume_point(out: Path):
    """What a resumed teaching session starts from: (settings, the current models, the
    period, the recorded demonstration or None, the resume's number)."""
    from liveteach.scenarios.peg_in_hole.resume import current_models, demonstration_if_recorded
    prev = read_config(out)
    if prev.get("scenario") != SCENARIO:
        raise TeachError(f"{out}: not a teaching session (scenario {prev.get('scenario')!r}); "
                         "'liveteach resume' continues an experiment's session")
    if "period_s" not in prev or not (out / "history.json").exists():
        raise TeachError(f"{out}: the session stopped before teaching began (no models yet): "
                         f"start it again with --force")
    try:
        models = current_models(out, ModelHistory(out, create=False))
    except SessionError as e:
        raise TeachError(f"{e}: start again with --force") from None
    return (prev, models, float(prev["period_s"]), demonstration_if_recorded(out),
            int(prev.get("resumes", 0)) + 1)


def _run_teach(out: Path, opt: TeachOptions, viewer, hand, progress: bool,
               on_ready, resume: bool) -> "TeachResult":
    wall0 = time.perf_counter()
    if resume:  # from the versions current now, without a demonstration
        prev, models, period, demo, n_resume = _resume_point(out)
        settings = {**prev, "resumes": n_resume}
        t_demo, X_demo = demo[:2] if demo is not None else (np.empty(0), np.empty((0, 3)))
        fit_info = None
        write_config(out, {**settings, "stage": "teaching"})
    else:
        n_resume = 0
        settings = {"scenario": SCENARIO, **opt.settings()}
        write_config(out, {**settings, "stage": "demonstration"})
        with SessionLog(out, signals=DEMO_SIGNALS, name="demo") as demo_log:
            t_demo, X_demo, period = record_demonstration(opt.seed, opt.plan, log=demo_log)
        models, fit_info = fit_models(t_demo, X_demo, period, opt.n_components)
        write_config(out, {**settings, "period_s": period, "stage": "teaching"})
    agent0 = GMRAgent(models)
    agent = GMRAgent(models)
    r0, _ = agent.reference(0.0)
    rig = SimulatedRig(slave_start=r0, master_start=(r0[0], HANDLE_START_Y, r0[2]))
    for h in opt.blocked:
        rig.set_cap(h)
    offset = r0 - rig.read().master_pos
    safety, auth, coup = teleop_controllers(r0, coupling=opt.coupling,
                                            release_force=opt.release_force)
    update = learner_update(opt.input_marginal)
    learner = ThreadedLearner({DAD_AXIS: models[DAD_AXIS]}, opt.batch_size, opt.alpha,
                              opt.threshold, dt=TIMESTEP, threaded=opt.realtime,
                              prepare=lambda axis, m: agent.tabulate(m),
                              flush_on_release=FLUSH_ON_RELEASE, update=update)
    recorder = SessionRecorder(out, background=opt.realtime)
    teaching = None
    try:
        if resume:
            recorder.event("resume", 0.0, resume=n_resume, from_versions={
                AXES[a]: recorder.history.current_ids[a] for a in range(3)}, cycles=opt.cycles)
        else:
            for i, mod in enumerate(models):
                recorder.original(mod, i, note=f"original {AXES[i]}")
        teaching = Teaching(rig, viewer, agent, learner, recorder, opt, hand=hand)
        n_ticks = int(round(opt.cycles * period / TIMESTEP))
        loop = _TeachLoop(rig, agent, auth, coup, safety, learner, recorder, period=period,
                          n_ticks=n_ticks, dt=TIMESTEP, master_offset=offset, hooks=teaching)
        teaching.loop = loop
        if hand is not None:
            hand.open()
        if viewer is not None:
            viewer.publish(teaching.view.update(rig.data))
        teaching.start_presenter()
        if on_ready is not None:
            on_ready(teaching)
        run = loop.run(session_clock(TIMESTEP, opt.rt_priority, opt.spin_s) if opt.realtime
                       else SimClock(TIMESTEP))
    finally:
        try:
            if teaching is not None:
                teaching.stop_presenter()
            if hand is not None:
                hand.close()
            learner.close()
        finally:  # whatever failed above (or a second Ctrl+C), the session is closed on disk
            recorder.close()
    log = RunLog(run.t, run.phase, run.gamma, run.master, run.slave, run.ref, run.hand,
                 run.master_vel, run.display, run.contact, period, learner, None, None,
                 time.perf_counter() - wall0,
                 extra={"ticks": run.ticks, "stopped": run.stopped})
    summary = summarize(opt, period, log, agent0, teaching, fit_info)
    write_config(out, {**settings, "period_s": period, "stage": "done"})
    stem = f"resume_{n_resume:02d}_" if resume else ""
    figures(out, opt, period, log, agent0, models, t_demo, X_demo, summary, teaching, stem)
    if resume:  # the first session's summary stays; each resume has its own
        summary["resume"] = n_resume
        lio.write_json(out / f"resume_{n_resume:02d}.json", summary)
    else:
        from liveteach.scenarios.peg_in_hole.report import write_summary
        write_summary(out, summary)
    learner.models[DAD_AXIS].save(out / "models" / f"final_{AXES[DAD_AXIS]}.npz")
    return TeachResult(summary, log, teaching)


def summarize(opt: TeachOptions, period: float, log: RunLog, agent0: GMRAgent,
              teaching: Teaching, fit_info) -> dict:
    """``summary.json`` of a teaching session: the experiment's measures of the run (holes,
    locality outside the corrected phase ranges, dominance per cycle, updates) and what the
    person did (caps, undos, pauses)."""
    blocked = tuple(sorted({c["hole"] for c in teaching.caps if c["on"]} | set(opt.blocked)))
    meas = measure_run(log, agent0, blocked, opt.threshold) if len(log.t) else {}
    ticks = log.extra["ticks"].summary() if len(log.t) else {}
    return {"format_version": 1, "scenario": SCENARIO, "settings": opt.settings(),
            "period_s": period, "ticks_run": int(len(log.t)), "blocked": list(blocked),
            "simulated_s": float(len(log.t) * TIMESTEP), "wall_s": log.wall_s,
            "fit": fit_info, **meas,
            "updates_kept": len(teaching._stack) - 1,
            "person": {"caps": teaching.caps, "undos": teaching.undos, "pauses": teaching.pauses,
                       "stopped": teaching.stop_reason},
            "dominance_max_overall": float(log.gamma[:, DAD_AXIS].max()) if len(log.t) else 0.0,
            "realtime": ticks if opt.realtime else None}


def figures(out: Path, opt: TeachOptions, period: float, log: RunLog, agent0: GMRAgent, models,
            t_demo, X_demo, summary: dict, teaching: Teaching, stem: str = "") -> None:
    """fig3.png (the demonstration, the model the session started from and every update the
    person kept) and fig4.png (the session's dominance and y signals), as the experiment draws
    them; ``stem`` before the names (a resumed session's ``resume_NN_``)."""
    if not len(log.t):
        return
    from liveteach.plots import teleop as tplots
    kept = [m for m, _ in teaching._stack[1:]]
    tplots.fig3(out / f"{stem}fig3.png", t_demo, X_demo[:, DAD_AXIS], period, models[DAD_AXIS],
                agent0.phases, agent0.table(DAD_AXIS), [GMRAgent([m]).table(0) for m in kept],
                blocked=tuple(summary["blocked"]))
    tplots.fig4(out / f"{stem}fig4.png", log.t, log.gamma[:, DAD_AXIS], log.master[:, DAD_AXIS],
                log.ref[:, DAD_AXIS], log.slave[:, DAD_AXIS], period,
                summary.get("cycles_run", 1), opt.threshold,
                summary.get("modified_phase_ranges", []), None)


def print_tick_summary(summary: dict) -> None:
    """The real-time tick statistics of a session on stderr."""
    if summary.get("realtime"):
        print(format_tick_summary(summary["realtime"]), file=sys.stderr)


__all__ = ["BUTTONS", "DRAG_GAIN", "RELEASE_FORCE", "SCENARIO", "TeachError", "TeachOptions",
           "TeachResult", "Teaching", "run_teach"]
