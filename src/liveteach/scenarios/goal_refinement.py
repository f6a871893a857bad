"""SAPHARI report section 5.2, first experiment: refine a point-to-point goal by kinesthetic teaching.

Also holds the arm execution loop (:func:`execute`) and the simulated person (:class:`Hand`)
that :mod:`liveteach.scenarios.nullspace` reuses.

The experiment
--------------
1. Kinesthetic teaching: a simulated person guides the gravity-compensated arm (interaction task
   first) along the motion they intend, a minimum-jerk path from the start to the goal with a
   lift in the middle, a little different each time; the recorded end-effector paths (100 Hz) are
   the demonstrations of an HMM (:class:`liveteach.models.hmm.HMM`, left-right), whose Gaussian-regression
   trajectory is the motion primitive.
2. The arm executes the primitive (end-effector task first, orientation held). The distance
   between the end point and the *new* goal, 100 mm from the old one, is ``goal_error_mm[0]``.
3. In each refinement execution the person grabs the end effector part-way through the motion and
   guides it to the new goal (their push exceeds ``f_M``: the interaction task takes the first
   priority); the recorded end-effector path is a new demonstration and
   ``HMM.refine(demo, forgetting=eta)`` gives the next model. An unguided execution of that model
   measures ``goal_error_mm[k]``.

Choices where the report is silent (documented here)
----------------------------------------------------
* While the interaction task has the first priority, the end-effector task's position reference is
  re-anchored to where the person has put the end effector (an offset added to the primitive,
  relaxing toward the current position at ``RELAX_RATE * lambda_high``, so it changes
  continuously), and in the guided executions the primitive's clock stops once the person has
  taken the lead (``REANCHOR = "pause"``): after the person lets go the arm stays where it was
  left instead of springing back or carrying on with the rest of the old motion. Both are reset
  at the start of every execution.
* The person is a delayed hand impedance (stiffness, damping, reaction delay, force limit,
  low-pass noise) with slow integral action: they keep pushing until the hand is where they want
  it. They grab the end effector at 40 % of the motion and move their intended hand position from
  the grasp point to the new goal along a minimum-jerk path that arrives at 80 %.
* The person's accuracy sets a floor under the goal error, :data:`GUIDANCE_FLOOR_MM` = 6 mm
  (see there): below it, the error of one refinement to the next is noise, not progress.
* Forgetting factor eta = 0.6 (weight of the new demonstration).
* The contact link is known from the grasp (the end effector on link 7, the elbow at the end of
  link 3) rather than identified from the residual.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from liveteach.storage.files import write_json
from liveteach.control.observer import MomentumObserver, contact_wrench
from liveteach.numerics.phase import min_jerk
from liveteach.sim.arm import JOINT_LIMITS, N_DOF, VELOCITY_LIMITS, LWR4Arm
from liveteach.control.transition import Task, TaskTransitionController

DT = 0.001            # control period, s
RECORD_EVERY = 10     # record at 100 Hz
DURATION = 4.0        # duration of the point-to-point motion, s
START_Q = np.deg2rad([0.0, 30.0, 0.0, -70.0, 0.0, 80.0, 0.0])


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
        if x.ndim != 2 or x.shape[0] != t.size or not np.all(np.isfinite(x)):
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


def min_jerk_between(x0, x1, t, t0: float, t1: float) -> np.ndarray:
    """Minimum-jerk interpolation from ``x0`` (at ``t0``) to ``x1`` (at ``t1``), shape (len(t), D);
    see :func:`liveteach.numerics.phase.min_jerk`."""
    s = min_jerk((np.asarray(t, dtype=float) - t0) / (t1 - t0))[0][:, None]
    return np.asarray(x0) + (np.asarray(x1) - np.asarray(x0)) * s


# ----------------------------------------------------------------------------- the person
@dataclass
class Hand:
    """A simulated person's hand on one link: a delayed impedance toward what they intend.

    ``F = sat(K (x_i + b - x_c(t - delay)) - D v_c(t - delay)) + noise``, with
    ``b' = k_i (x_i - x_c(t - delay))`` while that error is below ``integral_zone`` (the person,
    close to where they want the link, keeps pushing until it is there; ``|b| <= b_max``) and
    ``|F| <= f_max``; ``x_i`` is the intended position of the contact point
    (``intent(t, x_c_delayed)`` returns it, or None when the person does not touch the robot).

    Parameters
    ----------
    link : str
        Link held (the force acts at its end).
    intent : callable (t, x_seen) -> array (3,) or None
    stiffness, damping : float
        N/m and N s/m.
    f_max : float
        Force limit, N.
    delay : float
        Reaction delay, s.
    integral_gain : float
        1/s.
    b_max : float
        m.
    integral_zone : float
        m.
    noise : float
        Standard deviation of the force noise, N (low-pass filtered at ~5 Hz).
    seed : int
    """
    link: str
    intent: Callable
    stiffness: float = 500.0
    damping: float = 30.0
    f_max: float = 25.0
    delay: float = 0.08
    integral_gain: float = 3.0
    b_max: float = 0.02
    integral_zone: float = 0.02
    noise: float = 0.2
    seed: int = 0
    _hist: list = field(default_factory=list, repr=False)

    def __post_init__(self):
        self._rng = np.random.default_rng(self.seed)
        self._b = np.zeros(3)
        self._n = np.zeros(3)
        self._hist = []

    def force(self, t: float, x_c, v_c, dt: float) -> np.ndarray:
        """The force (N, world frame, shape (3,)) the hand applies at time ``t`` (s)."""
        self._hist.append((np.array(x_c), np.array(v_c)))
        lag = int(round(self.delay / dt))
        if len(self._hist) > lag + 1:
            self._hist.pop(0)
        x_seen, v_seen = self._hist[0]
        x_i = self.intent(t, x_seen)
        self._n += (dt / 0.03) * (self._rng.normal(0.0, self.noise * np.sqrt(2 * 0.03 / dt), 3)
                                  - self._n)
        if x_i is None:
            self._b[:] = 0.0
            return np.zeros(3)
        err = np.asarray(x_i) - x_seen
        if np.linalg.norm(err) < self.integral_zone:
            self._b = np.clip(self._b + dt * self.integral_gain * err, -self.b_max, self.b_max)
        f = self.stiffness * (err + self._b) - self.damping * v_seen
        n = np.linalg.norm(f)
        if n > self.f_max:
            f *= self.f_max / n
        return f + self._n


# ----------------------------------------------------------------------------- controller loop
@dataclass
class ControlGains:
    """Gains of the kinematic controller (documented defaults).

    Attributes
    ----------
    k_pos : float
        End-effector position feedback, 1/s.
    k_ori : float
        End-effector orientation feedback, 1/s.
    k_elbow : float
        Learned elbow task feedback, 1/s.
    admittance : float
        ``K`` of ``x_ic = K f_e``, m/s per N.
    f_m, f_M, hysteresis : float
        Thresholds of Task Transition Control, N.
    omega : float
        Barycentric-coordinate natural frequency, 1/s.
    observer_gain : float
        ``K_O``, 1/s.
    """
    k_pos: float = 10.0
    k_ori: float = 10.0
    k_elbow: float = 5.0
    admittance: float = 0.012
    f_m: float = 3.0
    f_M: float = 6.0
    hysteresis: float = 1.5
    omega: float = 15.0
    observer_gain: float = 60.0


def _orientation_error(R, R_des) -> np.ndarray:
    """``0.5 sum_i r_i x d_i`` (columns of R and R_des) = ``0.5 vee(R_des R^T - R R_des^T)``."""
    W = R_des @ R.T
    return 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])


def execute(arm: LWR4Arm, duration: float, *, ee_ref: Reference | None = None,
            elbow_ref: Reference | None = None, hand: Hand | None = None,
            gains: ControlGains | None = None, mode: str = "execute",
            reanchor: str | None = "offset") -> dict:
    """Run the arm for ``duration`` seconds under Task Transition Control.

    Task definitions: free = (ee[, elbow]), low = (ee, interaction), high = (interaction, ee),
    where ``ee`` is the 6-D end-effector task (position from ``ee_ref``, orientation held at its
    initial value), ``interaction`` the admittance ``K f_e`` at the end of the hand's link and
    ``elbow`` the learned elbow task. ``mode="teach"`` (kinesthetic teaching) starts and stays in the
    high definition with no end-effector position task (only its orientation), so the arm goes
    wherever the person guides it.

    Parameters
    ----------
    arm : LWR4Arm
        Already reset to the start configuration.
    duration : float
        s.
    ee_ref, elbow_ref : Reference, optional
        End-effector (3-D) and elbow (3-D) position references.
    hand : Hand, optional
        The person; None for nobody touching the robot.
    gains : ControlGains
    mode : {"execute", "teach"}
    reanchor : {"offset", "pause", None}
        What the end-effector reference does while and after the interaction task is first (see
        the module docstring): ``"offset"`` continues the primitive shifted by where the person
        left the end effector; ``"pause"`` also stops the primitive's clock (its time advances at
        the rate ``1 - max lambda_high`` so far), so the end effector stays where the person
        leaves it; None springs back to the primitive.

    Returns
    -------
    dict of arrays recorded at 100 Hz: ``t`` (N,), ``q`` (N, 7), ``qdot_cmd`` (N, 7), ``ee``
    (N, 3), ``ee_ref`` (N, 3), ``elbow`` (N, 3), ``force_true`` (N, 3), ``force_est`` (N, 3),
    ``weights`` (N, 3), ``level`` (N,); plus ``max_qdot_jump`` (rad/s, the largest per-tick change of
    the command), ``jump_bound`` (rad/s), ``max_abs_q_over_limit`` (the largest ``|q_i| / limit_i``),
    ``wall_time`` (s).
    """
    if mode not in ("execute", "teach"):
        raise ValueError(f"mode must be 'execute' or 'teach', got {mode!r}")
    if mode == "execute" and ee_ref is None:
        raise ValueError("ee_ref is needed to execute a motion")
    g = gains or ControlGains()
    contact_link = hand.link if hand is not None else "link7"
    arm.jacobian(contact_link)  # a clear error for a link that does not exist
    defs = {"free": ("ee",) + (("elbow",) if elbow_ref is not None else ()),
            "low": ("ee", "interaction"), "high": ("interaction", "ee")}
    ttc = TaskTransitionController(N_DOF, g.f_m, g.f_M, g.hysteresis, defs, omega=g.omega, dt=DT,
                                   qdot_max=0.9 * VELOCITY_LIMITS, q_limits=(-JOINT_LIMITS,
                                                                             JOINT_LIMITS))
    if mode == "teach":
        ttc.reset(level=2)
    obs = MomentumObserver(N_DOF, g.observer_gain, DT)
    obs.reset(arm.qvel, arm.mass_matrix())
    R0 = arm.ee_rotation()
    if reanchor not in ("offset", "pause", None):
        raise ValueError(f"reanchor must be 'offset', 'pause' or None, got {reanchor!r}")
    offset = np.zeros(3)
    lead, clock = 0.0, 0.0
    n_ticks = int(round(duration / DT))
    rec = {k: [] for k in ("t", "q", "qdot_cmd", "ee", "ee_ref", "elbow", "force_true",
                           "force_est", "weights", "level")}
    prev_cmd = np.zeros(N_DOF)
    max_jump = 0.0
    max_ratio = 0.0
    f_true = np.zeros(3)
    t0 = time.perf_counter()
    for k in range(n_ticks):
        t = k * DT
        if k > 0:
            r = obs.update(arm.qvel, arm.mass_matrix(), arm.last_tau, arm.last_bias)
        else:
            r = np.zeros(N_DOF)
        Jc = arm.jacobian(contact_link)
        f_est = contact_wrench(r, Jc)
        x = arm.ee_position()
        J_ee = arm.ee_jacobian()
        v_ori = g.k_ori * _orientation_error(arm.ee_rotation(), R0)
        if mode == "teach":
            x_d = x.copy()
            v_pos = np.zeros(3)
            ee_task = Task(J_ee[3:], v_ori)
        else:
            w_lead = ttc.weights[2]
            if reanchor == "pause":
                lead = max(lead, w_lead)
            x_d, xd_d = ee_ref(clock)
            xd_d = (1.0 - lead) * xd_d
            clock += (1.0 - lead) * DT
            if reanchor is not None:
                # The offset relaxes toward where the person holds the end effector, at a rate
                # that grows with the weight of the interaction-first definition (continuous).
                offset += DT * RELAX_RATE * w_lead * ((x - x_d) - offset)
            x_d = x_d + offset
            v_pos = xd_d + g.k_pos * (x_d - x)
            ee_task = Task(J_ee, np.concatenate([v_pos, v_ori]))
        tasks = {"ee": ee_task, "interaction": Task(Jc, g.admittance * f_est)}
        if elbow_ref is not None:
            e_d, ed_d = elbow_ref(t)
            tasks["elbow"] = Task(arm.jacobian("link3"),
                                  ed_d + g.k_elbow * (e_d - arm.elbow_position()))
        force_norm = float(np.linalg.norm(f_est))
        cmd = ttc.step(tasks, force_norm if mode == "execute" else max(force_norm, g.f_M + 1.0),
                       arm.q)
        if k > 0:
            max_jump = max(max_jump, float(np.max(np.abs(cmd - prev_cmd))))
        prev_cmd = cmd
        arm.command_velocity(cmd)
        if hand is not None:
            pc = arm.link_end(contact_link)
            vc = Jc @ arm.qvel
            f_true = hand.force(t, pc, vc, DT)
            arm.apply_force(contact_link, f_true)
        if k % RECORD_EVERY == 0:
            rec["t"].append(t)
            rec["q"].append(arm.q)
            rec["qdot_cmd"].append(cmd)
            rec["ee"].append(x)
            rec["ee_ref"].append(x_d)
            rec["elbow"].append(arm.elbow_position())
            rec["force_true"].append(f_true.copy())
            rec["force_est"].append(f_est)
            rec["weights"].append(ttc.weights.copy())
            rec["level"].append(ttc.level)
        arm.step()
        max_ratio = max(max_ratio, float(np.max(np.abs(arm.data.qpos) / JOINT_LIMITS)))
    arm.clear_forces()
    out = {k: np.asarray(v) for k, v in rec.items()}
    out["max_qdot_jump"] = max_jump
    out["jump_bound"] = ttc.jump_bound()
    out["max_abs_q_over_limit"] = max_ratio
    out["wall_time"] = time.perf_counter() - t0
    return out


# ----------------------------------------------------------------------------- the experiment
#: mm. How close the simulated person brings the end effector to where they want it: a guided
#: link follows them only while their push, ``Hand.stiffness`` (500 N/m) times the remaining error
#: plus their integral term, stays above Task Transition Control's thresholds; at the lower one,
#: ``ControlGains.f_m`` = 3 N, the interaction task loses the first priority and the arm stops
#: short. Stiffness alone gives up at f_m / stiffness = 6 mm; the integral action brings them
#: closer, but not by a fixed amount. A refined model's end point is a weighted mean of these
#: guided end points, so its goal error decreases only while it is above this floor and moves
#: within it afterwards (values measured per seed: ``docs/decisions.md``).
GUIDANCE_FLOOR_MM = 1000.0 * ControlGains.f_m / Hand.stiffness
FORGETTING = 0.6
N_STATES = 8
N_DEMOS = 4
NEW_GOAL_OFFSET = np.array([0.0, 0.06, -0.08])   # 100 mm from the old goal
GOAL = np.array([0.45, 0.30, 0.30])
DEMO_DURATION = 3.0        # nominal duration of the person's intended motion, s
SETTLE = 0.5               # extra execution time after the primitive's end, s
REANCHOR = "pause"         # the guided end effector stays where the person leaves it
RELAX_RATE = 50.0          # 1/s, re-anchoring rate of the end-effector offset at full lead


def _demo_array(rec: dict, t_end: float | None = None) -> np.ndarray:
    """Columns t, x, y, z of the recorded end effector (up to ``t_end``)."""
    X = np.column_stack([rec["t"], rec["ee"]])
    if t_end is not None:
        X = X[X[:, 0] <= t_end + 1e-9]
    return X


def _path_intent(path: np.ndarray) -> Callable:
    """Intent of a person who moves their hand along ``path`` (columns t, x, y, z), then holds."""
    ref = Reference(path[:, 0], path[:, 1:])
    return lambda t, x_seen: ref(t)[0]


def _guide_intent(new_goal, t_grab: float, t_arrive: float) -> Callable:
    """Intent of a person who grabs the end effector at ``t_grab`` and brings it to ``new_goal``."""
    state = {}

    def intent(t, x_seen):
        if t < t_grab:
            return None
        if "x0" not in state:
            state["x0"] = np.array(x_seen)
        return min_jerk_between(state["x0"], new_goal, [t], t_grab, t_arrive)[0]
    return intent


def kinesthetic_teaching(arm: LWR4Arm, intended_paths, *, seed: int = 0,
                         gains: ControlGains | None = None, progress: bool = False) -> list:
    """Record demonstrations: the person guides the arm along each intended path (teach mode).

    Parameters
    ----------
    arm : LWR4Arm
    intended_paths : list of arrays, shape (T_d, 4), columns t, x, y, z (s, m)
    seed : int
        Seed of the hand noise.

    Returns
    -------
    list of arrays, shape (T_d', 4): the recorded end-effector paths at 100 Hz, t from 0.
    """
    demos = []
    for d, path in enumerate(intended_paths):
        arm.reset(START_Q)
        hand = Hand("link7", _path_intent(path), seed=seed * 1000 + d)
        rec = execute(arm, float(path[-1, 0]) + SETTLE, hand=hand, gains=gains, mode="teach")
        demos.append(_demo_array(rec))
        if progress:
            print(f"  demonstration {d + 1}: {rec['t'][-1]:.1f} s recorded, end "
                  f"{np.round(demos[-1][-1, 1:], 3)} m", flush=True)
    return demos


def run_goal_refinement(out_dir, *, seed: int = 0, refinements: int = 4,
                        progress: bool = True) -> dict:
    """Learn a point-to-point motion, then move its goal by kinesthetic refinement.

    Parameters
    ----------
    out_dir : path
        Receives ``summary.json``, ``demos/*.csv``, ``models/hmm_<k>.npz``, ``executions.npz``
        (the recorded executions) and ``goal_refinement.png``.
    seed : int
        Seed of the demonstrations and of the person's noise.
    refinements : int
        Number of guided executions (>= 1).
    progress : bool
        Print one line per step.

    Returns
    -------
    dict: the summary written to ``summary.json`` (``goal_error_mm``: list of refinements + 1
    distances in mm between the executed end point and the new goal, before refinement and after
    each; plus goals, timings and controller statistics).
    """
    from liveteach.models.datasets import kinesthetic_demos
    from liveteach.models.hmm import HMM
    from liveteach.storage.files import save_demo_csv

    if isinstance(refinements, bool) or int(refinements) != refinements or refinements < 1:
        raise ValueError(f"refinements must be an integer >= 1, got {refinements!r}")
    refinements = int(refinements)
    out = Path(out_dir)
    (out / "demos").mkdir(parents=True, exist_ok=True)
    (out / "models").mkdir(parents=True, exist_ok=True)
    wall0 = time.perf_counter()
    sim_time = 0.0
    arm = LWR4Arm(q0=START_Q)
    start = arm.ee_position()
    goal, new_goal = GOAL.copy(), GOAL + NEW_GOAL_OFFSET

    if progress:
        print(f"goal refinement: kinesthetic teaching of {N_DEMOS} demonstrations", flush=True)
    paths = kinesthetic_demos(N_DEMOS, start=start, goal=goal, duration=DEMO_DURATION,
                              seed=seed)
    demos = kinesthetic_teaching(arm, paths, seed=seed, progress=progress)
    sim_time += sum(float(p[-1, 0]) + SETTLE for p in paths)
    for d, X in enumerate(demos):
        save_demo_csv(out / "demos" / f"demo_{d}.csv", X, ["t", "x", "y", "z"])
    model = HMM(N_STATES, topology="left-right", reg_covar=1e-5).fit(demos)
    models = [model]
    model.save(out / "models" / "hmm_0.npz")

    errors, executions, guided, generated = [], [], [], []
    stats = {"max_qdot_jump": 0.0, "max_abs_q_over_limit": 0.0}
    for k in range(refinements + 1):
        gen = model.generate()
        generated.append(gen)
        ref = Reference(gen[:, 0] - gen[0, 0], gen[:, 1:])
        arm.reset(START_Q)
        rec = execute(arm, ref.duration + SETTLE, ee_ref=ref)
        sim_time += ref.duration + SETTLE
        end = rec["ee"][-1]
        errors.append(1000.0 * float(np.linalg.norm(end - new_goal)))
        executions.append(rec)
        for key in stats:
            stats[key] = max(stats[key], float(rec[key]))
        if progress:
            print(f"  model {k}: executed end point {errors[-1]:.1f} mm from the new goal",
                  flush=True)
        if k == refinements:
            break
        arm.reset(START_Q)
        hand = Hand("link7", _guide_intent(new_goal, 0.4 * ref.duration, 0.8 * ref.duration),
                    seed=seed * 1000 + 100 + k)
        rec = execute(arm, ref.duration + SETTLE, ee_ref=ref, hand=hand, reanchor=REANCHOR)
        sim_time += ref.duration + SETTLE
        for key in stats:
            stats[key] = max(stats[key], float(rec[key]))
        demo = _demo_array(rec, ref.duration)
        guided.append(rec)
        save_demo_csv(out / "demos" / f"guided_{k}.csv", demo, ["t", "x", "y", "z"])
        model = model.refine(demo, forgetting=FORGETTING)
        models.append(model)
        model.save(out / "models" / f"hmm_{k + 1}.npz")
        if progress:
            lv = np.bincount(rec["level"], minlength=3) / len(rec["level"])
            print(f"  guided execution {k + 1}: end {1000 * np.linalg.norm(demo[-1, 1:] - new_goal):.1f}"
                  f" mm from the new goal; time in free/low/high {np.round(lv, 2)}; refined",
                  flush=True)
    wall = time.perf_counter() - wall0
    arrays = {}
    for i, g in enumerate(generated):
        arrays[f"generated_{i}"] = g
    for i, r in enumerate(executions):
        arrays[f"execution_{i}_t"], arrays[f"execution_{i}_ee"] = r["t"], r["ee"]
    for i, r in enumerate(guided):
        for key in ("t", "ee", "force_true", "force_est", "weights", "level"):
            arrays[f"guided_{i}_{key}"] = r[key]
    np.savez(out / "executions.npz", **arrays)
    summary = {
        "goal_error_mm": errors,
        "old_goal_m": goal, "new_goal_m": new_goal, "start_m": start,
        "goal_shift_mm": 1000.0 * float(np.linalg.norm(NEW_GOAL_OFFSET)),
        "forgetting": FORGETTING, "n_states": N_STATES, "n_demos": N_DEMOS,
        "refinements": refinements, "seed": seed,
        "max_qdot_jump_rad_s": stats["max_qdot_jump"],
        "qdot_jump_bound_rad_s": float(executions[0]["jump_bound"]),
        "max_abs_q_over_limit": stats["max_abs_q_over_limit"],
        "simulated_time_s": sim_time, "wall_time_s": wall,
        "faster_than_real_time": sim_time / wall,
    }
    from liveteach.plots.arm import plot_goal_refinement
    plot_goal_refinement(out / "goal_refinement.png", demos, generated, guided, errors, goal,
                         new_goal)
    write_json(out / "summary.json", summary)
    if progress:
        print(f"goal refinement: errors {np.round(errors, 1)} mm; {sim_time:.1f} s simulated in "
              f"{wall:.1f} s ({sim_time / wall:.1f}x real time); results in {out}", flush=True)
    return summary
