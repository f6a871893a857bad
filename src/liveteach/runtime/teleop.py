"""The teleoperation loop: one tick of shared control with online learning, for any devices.

:class:`TeleopLoop` wires what the teleoperation paper's controller does every 1 ms tick
(``docs/architecture.md``, "One tick of the teleoperation loop"):

1. read the devices (:meth:`liveteach.devices.TeleopDevices.read`); a model the learner finished
   is swapped into the agent at this tick boundary (and recorded as a version);
2. the hooks' :meth:`TeleopHooks.start` (a simulation's scheduled events: caps on the holes);
3. the phase ``s = 2 pi t / T mod 2 pi``; the authority (DAD's energy monitor) takes every master
   sample that arrived; the agent's velocity from its model at ``s`` and the held slave position;
4. the safety layer: the slave command ``V_sd`` (blend of operator and agent by the dominance
   under the watchdog's ceiling, limits, workspace clamp;
   :class:`~liveteach.control.safety.SafeCommand`), the link monitor (a safe stop when the
   master link is unusable);
5. the kinesthetic coupling's display force (on the master's local velocity, limited), then
   ``command(V_sd, F_m)``; the hooks' :meth:`TeleopHooks.actuated` (a simulated person's hand
   reacting to the display force); ``step()``;
6. the learner is offered the tick's (phase, slave position, dominance) while the safety layer
   is clear and the slave sample valid; the tick is logged (and recorded into a session).

After a safe stop the command is zero; the run goes on ``settle_ticks`` so the slave comes to
rest, then ends. The loop calls only :class:`~liveteach.devices.TeleopDevices` on the devices and
one interface on either learner (``offer``, ``poll``, ``prepared``, ``refusals``, ``workers``,
``finish``); what only a simulation has goes through :class:`TeleopHooks`. Pacing is
:class:`liveteach.runtime.loop.ControlLoop` on a :class:`~liveteach.runtime.loop.SimClock` or
:class:`~liveteach.runtime.loop.RealClock`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from liveteach.control.safety import HoldLast, LinkMonitor, SafeCommand, limit_display_force
from liveteach.devices import RigState, TeleopDevices
from liveteach.numerics.phase import RhythmicPhase
from liveteach.runtime.loop import ControlLoop, SimClock, TickStats


#: ticks between two reports of the learner's refused batches and of :meth:`TeleopHooks.report`
REPORT_EVERY = 100


@dataclass
class TeleopSafety:
    """The safety layer of one run (:mod:`liveteach.control.safety`).

    Attributes
    ----------
    command : SafeCommand
        The slave command of every tick (watchdog, limits, workspace clamp, safe stop).
    monitor : LinkMonitor
        Trips a safe stop when the master link is unusable.
    slave_hold, contact_hold : HoldLast
        Hold the last finite slave position (m) and contact force (N) through bad samples.
    max_display_force : float
        Per-axis clip of the display force before its norm limit, N (the master's motors).
    settle_ticks : int
        Ticks the run goes on after the command reached zero in a safe stop.
    """

    command: SafeCommand
    monitor: LinkMonitor
    slave_hold: HoldLast
    contact_hold: HoldLast
    max_display_force: float
    settle_ticks: int = 200


class TeleopHooks:
    """What a scenario does around the loop's ticks (no-ops here): a simulation drives its world
    and its simulated person through these; real devices need none of them."""

    def start(self, t: float) -> None:
        """After the read and the model swap of the tick at time ``t`` (s)."""

    def actuated(self, local: RigState, f_master: np.ndarray) -> np.ndarray | None:
        """After ``command``, before ``step``: ``local`` is the tick's local state, ``f_master``
        the display force (N, (3,)). Returns the hand force (N, (3,)) the log records for this
        tick, or None for ``local.hand_force``."""
        return None

    def recorded(self, k: int, t: float, recorder) -> None:
        """After tick ``k`` was recorded into the session ``recorder`` (world events to log)."""

    def report(self, t: float | None, recorder) -> None:
        """Every ``REPORT_EVERY`` ticks and at the end of the run (slowly changing state to log)."""


@dataclass
class TeleopLog:
    """Per-tick record of one run (arrays of length N = ticks run; SI units).

    Attributes
    ----------
    t, phase : arrays (N,)
        Time (s) and phase (rad).
    gamma : array (N, 3)
        Dominance in use (under the watchdog's ceiling).
    master : array (N, 3)
        Handle position (local) mapped into slave coordinates (+ ``master_offset``).
    slave, ref, hand, master_vel, display, contact : arrays (N, 3)
        Local slave position, agent reference, hand force, local handle velocity, display force,
        contact force.
    ticks : TickStats
    stopped : dict or None
        ``t_s``, ``halted_t_s`` (command at zero) and ``reason`` of a safe stop.
    """

    t: np.ndarray
    phase: np.ndarray
    gamma: np.ndarray
    master: np.ndarray
    slave: np.ndarray
    ref: np.ndarray
    hand: np.ndarray
    master_vel: np.ndarray
    display: np.ndarray
    contact: np.ndarray
    ticks: TickStats
    stopped: dict | None


_SIGNALS = ("gamma", "master", "slave", "ref", "hand", "mvel", "display", "contact")


class TeleopLoop:
    """Shared control with online learning: agent, authority, coupling, safety, learner.

    Parameters
    ----------
    devices : TeleopDevices
    agent : GMRAgent-like
        ``velocity(s, rate, x) -> (v (3,) m/s, reference (3,) m)`` and
        ``set_model(axis, model, prepared)``.
    authority : DynamicAuthority
        ``update(f_hand, v_master)`` per master sample, ``gamma`` (3,).
    coupling : KinestheticCoupling
        ``coupling(gamma, v_agent, v_master, f_contact) -> display force (3,) N``.
    safety : TeleopSafety
    learner : OnlineLearner or ThreadedLearner, optional
        None: no learning.
    recorder : SessionRecorder, optional
        Records every tick's signals, model versions, refused batches and a safe stop.
    period : float
        Cycle duration T, s (phase ``s = 2 pi t / T``).
    n_ticks : int
        Ticks to run (fewer after a safe stop).
    dt : float
        Control period, s (the default clock's).
    master_offset : array (3,), optional
        Added to the handle position in the log and the session (handle -> slave coordinates).
    hooks : TeleopHooks, optional
    """

    def __init__(self, devices: TeleopDevices, agent, authority, coupling, safety: TeleopSafety,
                 learner=None, recorder=None, *, period: float, n_ticks: int, dt: float = 1e-3,
                 master_offset=None, hooks: TeleopHooks | None = None):
        self.devices = devices
        self.agent = agent
        self.authority = authority
        self.coupling = coupling
        self.safety = safety
        self.learner = learner
        self.recorder = recorder
        self.period = float(period)
        self.phase = RhythmicPhase(self.period)
        self.rate = self.phase.rate
        self.n_ticks = int(n_ticks)
        self.dt = float(dt)
        self.offset = np.zeros(3) if master_offset is None else np.asarray(master_offset, float)
        self.hooks = hooks if hooks is not None else TeleopHooks()
        n = self.n_ticks
        self._t, self._s = np.empty(n), np.empty(n)
        self._L = {k: np.empty((n, 3)) for k in _SIGNALS}
        self._rows = [self._L[k] for k in _SIGNALS]  # the same arrays, in _SIGNALS' order
        self.stop_tick = self.halt_tick = None
        self._refused_seen = 0

    # ------------------------------------------------------------------ one tick
    def tick(self, k: int) -> bool | None:
        """Run tick ``k``; returns False when the run is over (settled after a safe stop)."""
        dev, learner, recorder, hooks = self.devices, self.learner, self.recorder, self.hooks
        safety = self.safety
        safe = safety.command
        st = dev.read()
        t = st.t
        if learner is not None:  # a finished update is swapped in at the start of a tick
            versions = learner.poll(t)
            if versions:
                self._swap_in(versions, t)
        hooks.start(t)
        s = self.phase(t)
        local = dev.local()
        auth = self.authority
        # DAD counts every valid master sample that arrived (a jittery link delivers bursts)
        # and nothing else
        for f_s, v_s in st.master_samples():
            auth.update(f_s, v_s)
        x_s = safety.slave_hold(st.slave_pos)
        v_a, ref = self.agent.velocity(s, self.rate, x_s)
        v_cmd = safe(auth.gamma, st.master_vel, v_a, x_s, st.master_age, st.master_valid)
        gamma = safe.gamma
        reason = safety.monitor.update(safe.watchdog.stale)
        if reason is not None:
            safe.stop(reason)
            self.stop_tick = k
            if recorder is not None:
                recorder.event("stop", t, reason=reason)
        # the coupling's damping runs in the master's own haptic loop, on its local velocity: fed
        # with the link's delayed velocity it is a delayed damper, which shakes the handle
        # (an example: docs/decisions.md)
        f_m = limit_display_force(
            self.coupling(gamma, v_a, local.master_vel, safety.contact_hold(st.contact_force)),
            safety.max_display_force)
        dev.command(v_cmd, f_m)
        f_h = hooks.actuated(local, f_m)
        if f_h is None:
            f_h = local.hand_force
        dev.step()
        if learner is not None and safe.clear and st.slave_valid:
            learner.offer(t, s, x_s, gamma)
        self._record(k, t, s, gamma, local, ref, f_h, f_m)
        if recorder is not None:
            recorder.tick(t, s, gamma, local.master_pos + self.offset, local.slave_pos, ref, f_h)
            hooks.recorded(k, t, recorder)
            if k % REPORT_EVERY == 0:
                self._report_refused(t)
                hooks.report(t, recorder)
        if safe.stopped:  # command at zero: let the slave settle, then end the run
            if self.halt_tick is None:
                self.halt_tick = k
            if k - self.halt_tick >= safety.settle_ticks:
                return False
        return None

    def _record(self, k, t, s, gamma, st, ref, f_h, f_m) -> None:
        """Log tick k (``st``: the devices' local state)."""
        self._t[k], self._s[k] = t, s
        g, m, x, r, h, v, d, c = self._rows
        g[k], m[k], x[k], r[k], h[k], v[k], d[k], c[k] = gamma, st.master_pos, st.slave_pos, ref, \
            f_h, st.master_vel, f_m, st.contact_force

    def _learn_the_rest(self, t_last: float) -> None:
        """At the end of a run nothing the person taught is lost: a partial buffer the learner
        would learn when the person lets go (``flush_on_release``, at least ``min_flush``
        points) is learned now, every batch in flight is finished, and each finished update is
        swapped into the agent and recorded as a version (at ``t_last`` + one tick), as the next
        tick would have done."""
        learner = self.learner
        if getattr(learner, "flush_on_release", False):
            for axis in list(learner.models):
                if learner.buffered(axis) >= learner.min_flush:
                    learner.flush(axis)
        learner.finish()
        t = t_last + self.dt
        self._swap_in(learner.poll(t), t)

    def _swap_in(self, versions, t: float) -> None:
        """The learner's new versions into the agent and, with a recorder, into the session."""
        learner, recorder = self.learner, self.recorder
        for v in versions:
            self.agent.set_model(v.axis, v.model, learner.prepared.get(v.axis))
            if recorder is not None:
                recorder.version(v.model, v.axis, phase_range=v.phase_range,
                                 n_points=v.n_points, alpha=learner.alpha, t=t)

    def _report_refused(self, t) -> None:
        """Refused batches and failed updates not yet in the session's log."""
        if self.learner is None:
            return
        refused = self.learner.refusals
        for r in refused[self._refused_seen:]:
            self.recorder.event("rejection", t, reason=r.reason)
        self._refused_seen = len(refused)

    # ------------------------------------------------------------------ the run
    def run(self, clock=None, progress: Callable[[int], None] | None = None) -> TeleopLog:
        """Run the ticks on ``clock`` (default simulated time) and return the run's log.

        Parameters
        ----------
        clock : SimClock or RealClock, optional
        progress : callable(n), optional
            Told how many more ticks are done (every ``REPORT_EVERY`` ticks, outside the timed
            part of a tick; at the end the rest of ``n_ticks``, also after an early stop).

        Returns
        -------
        TeleopLog over the ticks that ran (with the tick timing and the safe stop, if any).
        """
        learner, recorder = self.learner, self.recorder
        watch = list(learner.workers.values()) if learner is not None else []
        clock = clock if clock is not None else SimClock(self.dt)
        idle = recorder.idle if recorder is not None and not recorder.log.auto_flush else None
        done = [0]

        def advance(k):
            progress(k + 1 - done[0])
            done[0] = k + 1

        stats = ControlLoop(clock, watch=watch).run(self.n_ticks, self.tick, idle=idle,
                                                    progress=advance if progress else None)
        ran = len(stats.compute_s)
        ts = self._t
        if learner is not None:
            self._learn_the_rest(float(ts[ran - 1]) if ran else 0.0)
        if recorder is not None:
            self._report_refused(None)
            self.hooks.report(float(ts[ran - 1]) if ran else 0.0, recorder)
        if progress is not None:
            progress(self.n_ticks - done[0])
        safe = self.safety.command
        stopped = None
        if safe.stop_reason is not None:
            stopped = {"t_s": float(ts[self.stop_tick]),
                       "halted_t_s": float(ts[self.halt_tick if self.halt_tick is not None
                                              else ran - 1]),
                       "reason": safe.stop_reason}
        cut = slice(0, ran)
        L = self._L
        return TeleopLog(ts[cut], self._s[cut], L["gamma"][cut], L["master"][cut] + self.offset,
                         L["slave"][cut], L["ref"][cut], L["hand"][cut], L["mvel"][cut],
                         L["display"][cut], L["contact"][cut], stats, stopped)


__all__ = ["REPORT_EVERY", "TeleopHooks", "TeleopLog", "TeleopLoop", "TeleopSafety"]
