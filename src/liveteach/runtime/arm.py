"""The arm loop: one execution of a 7-DOF arm under Task Transition Control, on the project's
runner (:class:`liveteach.runtime.loop.ControlLoop`).

One tick (1 kHz), data flowing one way::

    device.read()                 -> joint state q, qdot, last torques tau, bias forces
    momentum observer             -> residual r (external joint torques), SAPHARI sec. 5.1
    f_e = pinv(J_C^T) r           -> contact force at the end of the contact link
    tasks: ee (position from the reference, orientation held), interaction K f_e, elbow
    TTC blend of the task definitions (free, low, high), triggered by |f_e| -> qdot command
    device.command(qdot); device.step()

The loop reads and commands the arm only through :class:`liveteach.devices.ArmDevice`. What only
a simulation has (the simulated person pushing the arm, the true contact force) is on the
simulation's side (:mod:`liveteach.sim.arm`), wired by the scenarios.

Re-anchoring (a choice where the SAPHARI report is silent): while the interaction task has the
first priority, the end-effector task's position reference is re-anchored to where the person
has put the end effector (an offset added to the primitive, relaxing toward the current position
at ``RELAX_RATE * lambda_high``, so it changes continuously); with ``reanchor="pause"`` the
primitive's clock also stops once the person has taken the lead, so that after the person lets go
the arm stays where it was left instead of springing back or carrying on with the rest of the old
motion. Both are reset at the start of every run.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from liveteach.control.observer import MomentumObserver, contact_wrench
from liveteach.control.tasks import (RELAX_RATE, ControlGains,  # noqa: F401 (re-exported)
                                     orientation_error, relax_offset, tracking_velocity)
from liveteach.control.transition import Task, TaskTransitionController
from liveteach.devices import ArmDevice
from liveteach.runtime.loop import ControlLoop

DT = 0.001            # control period, s
RECORD_EVERY = 10     # record at 100 Hz
MODES = ("execute", "teach")
REANCHORS = ("offset", "pause", None)


# ----------------------------------------------------------------------------- references
@dataclass(frozen=True)
class Reference:
    """A time-indexed reference trajectory, held at its last sample after its end.

    Parameters
    ----------
    t : array, shape (N,)
        Strictly increasing sample times, s, starting at 0.
    x : array, shape (N, D)
        Positions, m.
    """
    t: np.ndarray
    x: np.ndarray

    def __post_init__(self):
        t = np.asarray(self.t, dtype=float)
        x = np.asarray(self.x, dtype=float)
        if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("reference t must be a strictly increasing 1-D array of >= 2 times")
        if x.ndim != 2 or x.shape[0] != t.size or not np.isfinite(x).all():
            raise ValueError(f"reference x must be finite with shape ({t.size}, D), got {x.shape}")
        v = np.gradient(x, t, axis=0)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "_v", v)

    @classmethod
    def from_samples(cls, x, rate: float = 100.0) -> "Reference":
        """A reference from positions sampled at ``rate`` Hz, shape (N, D)."""
        x = np.asarray(x, dtype=float)
        return cls(np.arange(x.shape[0]) / float(rate), x)

    @property
    def duration(self) -> float:
        """Time of the last sample, s."""
        return float(self.t[-1])

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position (D,) and velocity (D,) at time ``t`` (s); velocity 0 after the end."""
        if t >= self.t[-1]:
            return self.x[-1].copy(), np.zeros(self.x.shape[1])
        t = max(t, 0.0)
        i = min(int(np.searchsorted(self.t, t, side="right")) - 1, self.t.size - 2)
        a = (t - self.t[i]) / (self.t[i + 1] - self.t[i])
        return ((1 - a) * self.x[i] + a * self.x[i + 1],
                (1 - a) * self._v[i] + a * self._v[i + 1])


# ----------------------------------------------------------------------------- the loop
class ArmLoop:
    """One execution of the arm for ``duration`` seconds under Task Transition Control.

    Task definitions: free = (ee[, elbow]), low = (ee, interaction), high = (interaction, ee),
    where ``ee`` is the 6-D end-effector task (position from ``ee_ref``, orientation held at its
    value when the run starts), ``interaction`` the admittance ``K f_e`` at the end of the contact
    link and ``elbow`` the learned elbow task. ``mode="teach"`` (kinesthetic teaching) starts and
    stays in the high definition with no end-effector position task (only its orientation), so
    the arm goes wherever the person guides it.

    Parameters
    ----------
    device : ArmDevice
        The arm, already where the execution starts.
    duration : float
        s; the run has ``round(duration / dt)`` ticks.
    ee_ref, elbow_ref : Reference, optional
        End-effector (3-D) and elbow (3-D) position references (``ee_ref`` needed to execute).
    contact_link : str
        The link whose end the interaction force is estimated at (the person's grasp).
    gains : ControlGains
    mode : {"execute", "teach"}
    reanchor : {"offset", "pause", None}
        What the end-effector reference does while and after the interaction task is first (see
        the module docstring): ``"offset"`` continues the primitive shifted by where the person
        left the end effector; ``"pause"`` also stops the primitive's clock (its time advances at
        the rate ``1 - max lambda_high`` so far), so the end effector stays where the person
        leaves it; None springs back to the primitive.
    elbow_link : str
        The link whose end is the elbow.
    dt : float
        Control period, s (the clock's).
    record_every : int
        Record one tick in this many (10: 100 Hz at 1 kHz).
    status : dict, optional
        Written at each recorded tick for a view to show while the arm runs: ``"level"`` (the
        TTC level, 0-2) and ``"force"`` (the estimated interaction force's norm, N).
    """

    def __init__(self, device: ArmDevice, duration: float, *, ee_ref: Reference | None = None,
                 elbow_ref: Reference | None = None, contact_link: str = "link7",
                 gains: ControlGains | None = None, mode: str = "execute",
                 reanchor: str | None = "offset", elbow_link: str = "link3", dt: float = DT,
                 record_every: int = RECORD_EVERY, status: dict | None = None):
        if mode not in MODES:
            raise ValueError(f"mode must be 'execute' or 'teach', got {mode!r}")
        if mode == "execute" and ee_ref is None:
            raise ValueError("ee_ref is needed to execute a motion")
        device.jacobian(contact_link)  # a clear error for a link that does not exist
        if reanchor not in REANCHORS:
            raise ValueError(f"reanchor must be 'offset', 'pause' or None, got {reanchor!r}")
        if not duration >= 0:
            raise ValueError(f"duration must be >= 0 s, got {duration!r}")
        self.device = device
        self.n_ticks = int(round(duration / dt))
        self.ee_ref, self.elbow_ref = ee_ref, elbow_ref
        self.contact_link, self.elbow_link = contact_link, elbow_link
        self.gains = gains or ControlGains()
        self.mode, self.reanchor = mode, reanchor
        self.dt = float(dt)
        self.record_every = int(record_every)
        self.status = status
        self.n_dof = int(device.n_dof)
        self.q_limits = np.asarray(device.joint_limits, dtype=float)

    def start(self) -> None:
        """Set the controller, the observer and the run's records from where the arm is now."""
        g, d = self.gains, self.device
        defs = {"free": ("ee",) + (("elbow",) if self.elbow_ref is not None else ()),
                "low": ("ee", "interaction"), "high": ("interaction", "ee")}
        self.ttc = TaskTransitionController(
            self.n_dof, g.f_m, g.f_M, g.hysteresis, defs, omega=g.omega, dt=self.dt,
            qdot_max=0.9 * np.asarray(d.velocity_limits), q_limits=(-self.q_limits,
                                                                    self.q_limits))
        if self.mode == "teach":
            self.ttc.reset(level=2)
        self.observer = MomentumObserver(self.n_dof, g.observer_gain, self.dt)
        self.observer.reset(d.read().qdot, d.mass_matrix())
        self._R0 = d.ee_rotation()
        self._offset = np.zeros(3)
        self._lead, self._clock = 0.0, 0.0
        self._rec = {k: [] for k in ("t", "q", "qdot_cmd", "ee", "ee_ref", "elbow", "force_est",
                                     "weights", "level")}
        self._prev_cmd = np.zeros(self.n_dof)
        self._max_jump = 0.0
        self._max_ratio = 0.0

    def tick(self, k: int) -> None:
        """Tick ``k`` (time ``k dt``): read, observe, blend the tasks, command, step (after
        :meth:`start`; :meth:`run` calls both)."""
        d, g, dt = self.device, self.gains, self.dt
        t = k * dt
        s = d.read()
        if k > 0:
            # the state the previous tick's step left: its joint-limit ratio, then the observer
            self._max_ratio = max(self._max_ratio, float((np.abs(s.q) / self.q_limits).max()))
            r = self.observer.update(s.qdot, d.mass_matrix(), s.tau, s.bias)
        else:
            r = np.zeros(self.n_dof)
        Jc = d.jacobian(self.contact_link)
        f_est = contact_wrench(r, Jc)
        x = d.ee_position()
        J_ee = d.ee_jacobian()
        v_ori = g.k_ori * orientation_error(d.ee_rotation(), self._R0)
        if self.mode == "teach":
            x_d = x.copy()
            ee_task = Task(J_ee[3:], v_ori)
        else:
            w_lead = self.ttc.weights[2]
            if self.reanchor == "pause":
                self._lead = max(self._lead, w_lead)
            x_d, xd_d = self.ee_ref(self._clock)
            xd_d = (1.0 - self._lead) * xd_d
            self._clock += (1.0 - self._lead) * dt
            if self.reanchor is not None:
                # The offset relaxes toward where the person holds the end effector, at a rate
                # that grows with the weight of the interaction-first definition (continuous).
                self._offset = relax_offset(self._offset, dt, w_lead, x - x_d)
            x_d = x_d + self._offset
            v_pos = tracking_velocity(xd_d, g.k_pos, x_d, x)
            ee_task = Task(J_ee, np.concatenate([v_pos, v_ori]))
        tasks = {"ee": ee_task, "interaction": Task(Jc, g.admittance * f_est)}
        if self.elbow_ref is not None:
            e_d, ed_d = self.elbow_ref(t)
            tasks["elbow"] = Task(d.jacobian(self.elbow_link), tracking_velocity(
                ed_d, g.k_elbow, e_d, d.link_end(self.elbow_link)))
        force_norm = math.sqrt(float(f_est.dot(f_est)))  # np.linalg.norm's own formula
        cmd = self.ttc.step(tasks, force_norm if self.mode == "execute"
                            else max(force_norm, g.f_M + 1.0), s.q)
        if k > 0:
            self._max_jump = max(self._max_jump, float(np.abs(cmd - self._prev_cmd).max()))
        self._prev_cmd = cmd
        d.command(cmd)
        if k % self.record_every == 0:
            rec = self._rec
            rec["t"].append(t)
            rec["q"].append(s.q)
            rec["qdot_cmd"].append(cmd)
            rec["ee"].append(x)
            rec["ee_ref"].append(x_d)
            rec["elbow"].append(d.link_end(self.elbow_link))
            rec["force_est"].append(f_est)
            rec["weights"].append(self.ttc.weights.copy())
            rec["level"].append(self.ttc.level)
            if self.status is not None:
                self.status["level"], self.status["force"] = int(self.ttc.level), force_norm
        d.step()

    def run(self, clock) -> dict:
        """Run the execution on ``clock`` (a :class:`~liveteach.runtime.loop.SimClock` or
        ``RealClock`` of period ``dt``).

        Returns
        -------
        dict, the run log: arrays recorded every ``record_every`` ticks, ``t`` (N,), ``q``
        (N, 7), ``qdot_cmd`` (N, 7), ``ee`` (N, 3), ``ee_ref`` (N, 3), ``elbow`` (N, 3),
        ``force_est`` (N, 3), ``weights`` (N, 3), ``level`` (N,); plus ``max_qdot_jump`` (rad/s,
        the largest per-tick change of the command), ``jump_bound`` (rad/s),
        ``max_abs_q_over_limit`` (the largest ``|q_i| / limit_i`` after a step), ``wall_time``
        (s) and ``tick_stats`` (the run's :class:`~liveteach.runtime.loop.TickStats`).
        """
        if clock.dt != self.dt:
            raise ValueError(f"the clock's period ({clock.dt!r} s) is not the loop's dt "
                             f"({self.dt!r} s)")
        t0 = time.perf_counter()
        self.start()
        stats = ControlLoop(clock).run(self.n_ticks, self.tick)
        if self.n_ticks > 0:  # the state the last step left
            q = self.device.read().q
            self._max_ratio = max(self._max_ratio, float(np.max(np.abs(q) / self.q_limits)))
        out = {k: np.asarray(v) for k, v in self._rec.items()}
        out["max_qdot_jump"] = self._max_jump
        out["jump_bound"] = self.ttc.jump_bound()
        out["max_abs_q_over_limit"] = self._max_ratio
        out["wall_time"] = time.perf_counter() - t0
        out["tick_stats"] = stats
        return out
