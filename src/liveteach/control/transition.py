"""Task Transition Control: prioritized inverse kinematics blended by barycentric coordinates.

SAPHARI report section 4 and DESIGN decision 11. Several *task definitions* (ordered stacks of
basic tasks, each a Jacobian and a desired task velocity) each give a prioritized inverse
solution ``qdot_j``; the commanded joint velocity is their convex combination
``qdot = sum_j lambda_j qdot_j`` with barycentric coordinates ``lambda`` (``lambda_j >= 0``,
``sum lambda_j = 1``). A discrete trigger picks the active definition (a vertex ``e_a`` of the
simplex) and every coordinate follows the critically damped linear system

    lambda_j'' = omega^2 (e_a,j - lambda_j) - 2 omega lambda_j'

which has no overshoot. It is integrated exactly (closed form over one tick), so the sampled
coordinates are samples of the continuous solution. That solution never leaves the simplex: the
set ``{0 <= lambda_j <= 1, -omega lambda_j <= lambda_j' <= omega (1 - lambda_j)}`` is invariant
for either target (0 or 1) of each coordinate, so switching targets at any time keeps it, and the
sum stays 1 because the system is linear and the targets sum to 1.

Triggers (three definitions, names chosen by the caller)::

    level 0 "free": e.g. (ee,)                  |f| <= f_m
    level 1 "low":  e.g. (ee, interaction)      f_m < |f| <= f_M   (interaction in the null space)
    level 2 "high": e.g. (interaction, ee)      |f| > f_M          (interaction first)

with hysteresis ``h`` on the way back: level 2 is left when ``|f| < f_M - h``, level 1 when
``|f| < f_m - h``.

Bounds (documented, tested)
---------------------------
* Each definition's solution is scaled uniformly (direction kept) so that
  ``|qdot_j,i| <= qdot_max_i``; the blend, convex, obeys the same bound.
* Over one tick ``sum_j |Delta lambda_j| <= 2 omega dt`` (from the invariant set above:
  ``sum_j |lambda_j'| <= 2 omega``), so with task velocities and Jacobians held fixed the commanded
  joint velocity changes by at most ``2 omega dt max_i qdot_max_i`` per tick in every joint
  (:meth:`TaskTransitionController.jump_bound`); the rest of any change comes from the tasks
  themselves changing, which is continuous in time.
* Damped pseudo-inverses (:func:`damped_pinv`) leave well-conditioned directions exact and fade the
  singular ones out smoothly, so solutions stay bounded and continuous near kinematic and
  algorithmic singularities.
* Optional joint-limit damper: ``k (lo + margin - q) <= qdot <= k (hi - margin - q)`` applied
  joint-wise to the blend (a continuous clip).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from liveteach.numerics.linalg import damped_pinv


@dataclass(frozen=True)
class Task:
    """One basic task: a Jacobian and the task velocity wanted from it.

    Parameters
    ----------
    jacobian : array, shape (m, n_dof)
        Task Jacobian (task velocity per joint velocity).
    velocity : array, shape (m,)
        Desired task velocity (m/s, rad/s, ...).
    """
    jacobian: np.ndarray
    velocity: np.ndarray

    def checked(self, name: str, n_dof: int) -> tuple[np.ndarray, np.ndarray]:
        """The arrays, validated: a ``ValueError`` naming task ``name`` if shapes are wrong."""
        J = np.asarray(self.jacobian, dtype=float)
        v = np.asarray(self.velocity, dtype=float).reshape(-1) if np.ndim(self.velocity) <= 1 \
            else np.asarray(self.velocity, dtype=float)
        if J.ndim != 2 or J.shape[1] != n_dof:
            raise ValueError(f"task {name!r}: jacobian must have shape (m, {n_dof}), got {J.shape}")
        if v.shape != (J.shape[0],):
            raise ValueError(f"task {name!r}: velocity must have shape ({J.shape[0]},) to match its "
                             f"jacobian {J.shape}, got {np.shape(self.velocity)}")
        if not (np.isfinite(J).all() and np.isfinite(v).all()):
            raise ValueError(f"task {name!r}: jacobian and velocity must be finite")
        return J, v


def prioritized_solution(tasks: Sequence[tuple[np.ndarray, np.ndarray]], n_dof: int,
                         damping: float = 0.05, threshold: float = 0.1, *,
                         names: Sequence[str] | None = None,
                         memo: dict | None = None) -> np.ndarray:
    """Prioritized inverse kinematics (Siciliano-Slotine recursion) with damped pseudo-inverses.

    ``qdot_1 = J_1# xdot_1``, then for each lower-priority task
    ``qdot_i = qdot_{i-1} + (J_i N_{i-1})# (xdot_i - J_i qdot_{i-1})``,
    ``N_i = N_{i-1} - (J_i N_{i-1})# J_i N_{i-1}``, ``N_0 = I``: task ``i`` acts only in the null
    space of the tasks above it.

    Parameters
    ----------
    tasks : sequence of (jacobian (m_i, n_dof), velocity (m_i,))
        Highest priority first (already validated, see :meth:`Task.checked`).
    n_dof : int
    damping, threshold : float
        Of :func:`damped_pinv`.
    names, memo : optional
        The tasks' names and a dict shared by the solutions of one tick (Task Transition
        Control's definitions): a leading run of tasks that another definition of the tick
        already solved (the same names in the same order) is taken from ``memo``, which gives
        the same numbers without computing them again.

    Returns
    -------
    array, shape (n_dof,): joint velocities.
    """
    qdot = np.zeros(n_dof)
    N = np.eye(n_dof)
    last, start = len(tasks) - 1, 0
    if memo is not None:
        names = tuple(names)
        for i in range(last, -1, -1):
            if names[:i + 1] in memo:
                qdot, N = memo[names[:i + 1]]
                start = i + 1
                break
    for i in range(start, last + 1):
        J, v = tasks[i]
        JN = J @ N
        P = damped_pinv(JN, damping, threshold)
        qdot = qdot + P @ (v - J @ qdot)
        if memo is not None:
            N = N - P @ JN
            memo[names[:i + 1]] = (qdot, N)
        elif i < last:  # the null space left below the last task is not needed
            N = N - P @ JN
    return qdot


def critically_damped_step(x, v, target, omega: float, dt: float):
    """Exact step of ``x'' = omega^2 (target - x) - 2 omega x'`` over ``dt``.

    Parameters
    ----------
    x, v, target : arrays of one shape
        Position, velocity and target.
    omega : float
        Natural frequency, 1/s.
    dt : float
        Step, s.

    Returns
    -------
    (x_new, v_new)
    """
    y = np.asarray(x, dtype=float) - target
    v = np.asarray(v, dtype=float)
    w = v + omega * y
    e = np.exp(-omega * dt)
    return target + (y + w * dt) * e, (v - omega * w * dt) * e


LEVEL_NAMES = ("free", "low", "high")
#: the simplex's vertices, one per level (read only)
_VERTICES = np.eye(3)
_VERTICES.flags.writeable = False


class TaskTransitionController:
    """Task Transition Control over three task definitions switched by the external force.

    Parameters
    ----------
    n_dof : int
        Number of joints.
    f_m, f_M : float
        Force thresholds, N: above ``f_m`` the "low" definition (interaction task in the null space),
        above ``f_M`` the "high" one (interaction first). Requires ``0 < f_m < f_M``.
    hysteresis : float
        ``h``, N, ``0 <= h < f_m``: a level is left only when the force is ``h`` below its threshold.
    definitions : mapping {"free", "low", "high"} -> sequence of task names
        Each an ordered stack, highest priority first (default free=("ee",),
        low=("ee", "interaction"), high=("interaction", "ee")).
    omega : float
        Natural frequency of the coordinates' critically damped system, 1/s (settling ~ 5/omega).
    dt : float
        Control period, s.
    qdot_max : array, shape (n_dof,)
        Joint velocity bounds, rad/s.
    damping, threshold : float
        Of :func:`damped_pinv`.
    q_limits : (lo, hi) arrays of shape (n_dof,), optional
        Joint limits, rad, for the joint-limit damper.
    limit_margin : float
        Distance from a limit at which the damper stops motion toward it, rad.
    limit_gain : float
        ``k`` of the damper, 1/s.
    """

    def __init__(self, n_dof: int, f_m: float, f_M: float, hysteresis: float = 0.0,
                 definitions: Mapping[str, Sequence[str]] | None = None, omega: float = 10.0,
                 dt: float = 0.001, qdot_max=None, damping: float = 0.05, threshold: float = 0.1,
                 q_limits=None, limit_margin: float = np.deg2rad(5.0), limit_gain: float = 10.0):
        if int(n_dof) != n_dof or n_dof < 1:
            raise ValueError(f"n_dof must be a positive integer, got {n_dof!r}")
        self.n_dof = int(n_dof)
        f_m, f_M, hysteresis = float(f_m), float(f_M), float(hysteresis)
        if not (np.isfinite(f_m) and f_m > 0):
            raise ValueError(f"f_m must be a force threshold > 0 N, got {f_m!r}")
        if not (np.isfinite(f_M) and f_M > f_m):
            raise ValueError(f"f_M must be greater than f_m (got f_M={f_M!r} N, f_m={f_m!r} N)")
        if not (0 <= hysteresis < f_m):
            raise ValueError(f"hysteresis must be in [0, f_m={f_m!r}) N, got {hysteresis!r}")
        if not (np.isfinite(omega) and omega > 0):
            raise ValueError(f"omega must be > 0 (1/s), got {omega!r}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be > 0 seconds, got {dt!r}")
        self.f_m, self.f_M, self.hysteresis = f_m, f_M, hysteresis
        self.omega, self.dt = float(omega), float(dt)
        defs = dict(definitions) if definitions is not None else {
            "free": ("ee",), "low": ("ee", "interaction"), "high": ("interaction", "ee")}
        if set(defs) != set(LEVEL_NAMES):
            raise ValueError(f"definitions must have exactly the keys {LEVEL_NAMES}, got {sorted(defs)}")
        self.definitions = tuple(tuple(str(n) for n in defs[k]) for k in LEVEL_NAMES)
        for k, d in zip(LEVEL_NAMES, self.definitions):
            if len(d) == 0 or len(set(d)) != len(d):
                raise ValueError(f"definition {k!r} must list distinct task names, got {d}")
        if qdot_max is None:
            qdot_max = np.full(self.n_dof, np.inf)
        qdot_max = np.broadcast_to(np.asarray(qdot_max, dtype=float), (self.n_dof,)).copy()
        if np.any(~(qdot_max > 0)):
            raise ValueError(f"qdot_max must be > 0 rad/s, got {qdot_max}")
        self.qdot_max = qdot_max
        if not (damping >= 0 and threshold > damping):
            raise ValueError(f"need 0 <= damping < threshold, got {damping!r}, {threshold!r}")
        self.damping, self.threshold = float(damping), float(threshold)
        if q_limits is not None:
            lo, hi = (np.broadcast_to(np.asarray(a, dtype=float), (self.n_dof,)).copy()
                      for a in q_limits)
            if np.any(~(hi - lo > 2 * limit_margin)):
                raise ValueError("q_limits: every upper limit must exceed the lower by more than "
                                 "2 * limit_margin")
            self.q_limits = (lo, hi)
        else:
            self.q_limits = None
        self.limit_margin, self.limit_gain = float(limit_margin), float(limit_gain)
        self.reset()

    def reset(self, level: int = 0) -> None:
        """Start at rest on the vertex of ``level`` (0 free, 1 low, 2 high)."""
        if level not in (0, 1, 2):
            raise ValueError(f"level must be 0, 1 or 2, got {level!r}")
        self.level = level
        self.weights = np.eye(3)[level]
        self.weight_rates = np.zeros(3)
        self.solutions = np.zeros((3, self.n_dof))
        self.qdot = np.zeros(self.n_dof)

    def jump_bound(self) -> float:
        """Largest per-tick change of any joint velocity caused by the blend alone, rad/s.

        ``2 omega dt max(qdot_max)`` (see the module docstring); infinite without ``qdot_max``.
        """
        return 2.0 * self.omega * self.dt * float(np.max(self.qdot_max))

    def trigger(self, force_norm: float) -> int:
        """Update and return the level from the force magnitude (N), with hysteresis."""
        f = float(force_norm)
        if not math.isfinite(f) or f < 0:
            raise ValueError(f"force_norm must be a finite magnitude >= 0 N, got {force_norm!r}")
        h = self.hysteresis
        if f > self.f_M:
            self.level = 2
        elif self.level == 2 and f >= self.f_M - h:
            pass
        elif f > self.f_m:
            self.level = 1
        elif self.level >= 1 and f >= self.f_m - h:
            self.level = 1
        else:
            self.level = 0
        return self.level

    def step(self, tasks: Mapping[str, Task], force_norm: float, q=None) -> np.ndarray:
        """One control tick: trigger, move the coordinates, blend the prioritized solutions.

        Parameters
        ----------
        tasks : mapping name -> Task
            Every task named in the definitions.
        force_norm : float
            Magnitude of the estimated external force, N.
        q : array, shape (n_dof,), optional
            Joint angles, rad (needed for the joint-limit damper if ``q_limits`` was given).

        Returns
        -------
        array, shape (n_dof,): the joint velocity command, rad/s.
        """
        checked = {}
        for d in self.definitions:
            for name in d:
                if name not in checked:
                    if name not in tasks:
                        raise ValueError(f"task {name!r} (used by a definition) was not given")
                    checked[name] = tasks[name].checked(name, self.n_dof)
        self.trigger(force_norm)
        target = _VERTICES[self.level]
        lam, rate = critically_damped_step(self.weights, self.weight_rates, target, self.omega,
                                           self.dt)
        lam = np.minimum(np.maximum(lam, 0.0), 1.0)  # rounding only: the exact solution stays on the simplex
        self.weights, self.weight_rates = lam / lam.sum(), rate
        qdot = np.zeros(self.n_dof)
        memo = {}  # the definitions share leading tasks (free and low both start with "ee")
        for j, d in enumerate(self.definitions):
            if self.weights[j] < 1e-12 and target[j] == 0.0:
                self.solutions[j] = 0.0
                continue
            sol = prioritized_solution([checked[n] for n in d], self.n_dof, self.damping,
                                       self.threshold, names=d, memo=memo)
            scale = (np.abs(sol) / self.qdot_max).max()
            if scale > 1.0:
                sol = sol / scale
            self.solutions[j] = sol
            qdot += self.weights[j] * sol
        if self.q_limits is not None:
            if q is None:
                raise ValueError("q is needed for the joint-limit damper (q_limits was given)")
            q = np.asarray(q, dtype=float)
            if q.shape != (self.n_dof,):
                raise ValueError(f"q must have shape ({self.n_dof},), got {q.shape}")
            lo, hi = self.q_limits
            k, mgn = self.limit_gain, self.limit_margin
            qdot = np.minimum(np.maximum(qdot, k * (lo + mgn - q)), k * (hi - mgn - q))
        self.qdot = qdot
        return qdot.copy()
