"""Simulated kinesthetic demonstrations of point-to-point motions, for tests and examples.

A person guiding a robot from a start to a goal produces a smooth, bell-shaped velocity profile,
well described by the minimum-jerk trajectory (Flash & Hogan 1985)::

    x(t) = x_0 + (x_g - x_0) s(tau),  s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5,  tau = t / T.

Different people (and the same person on different trials) differ in

- **timing**: the duration ``T_d = T exp(timing_spread * n)``, ``n ~ N(0, 1)``, and the pacing, a
  monotone time warp ``tau_w = tau + k tau (1 - tau)`` with ``k ~ U(-warp_spread, warp_spread)``
  (``|k| < 1``, so the motion never goes back; some start briskly and settle slowly, others the
  reverse), applied inside ``s``, which keeps zero velocity at both ends;
- **path**: a smooth detour ``16 tau^2 (1 - tau)^2 v`` that vanishes with zero velocity at both
  ends, with ``v ~ N(0, path_spread^2)`` in the plane perpendicular to the start-goal line, and a
  small goal scatter ``N(0, goal_spread^2 I)`` (the start is where the robot stands, shared);
- **sensing**: white Gaussian noise of standard deviation ``noise`` on every position sample.

Every demonstration is an array with columns ``t, x, y, z`` (seconds, metres), sampled at ``rate``
Hz from ``t = 0``, ready for :class:`liveteach.models.hmm.HMM` (time in column 0).
"""
from __future__ import annotations

import numpy as np

from liveteach.numerics.phase import min_jerk

COLUMNS = ["t", "x", "y", "z"]

#: Default start and goal (metres, in front of a 7-DOF arm's base), 0.36 m apart.
DEFAULT_START = (0.45, -0.20, 0.40)
DEFAULT_GOAL = (0.55, 0.12, 0.25)


def minimum_jerk(start, goal, duration: float, rate: float = 100.0) -> np.ndarray:
    """A noiseless minimum-jerk point-to-point motion.

    Parameters
    ----------
    start, goal : array-like, shape (D,), metres
    duration : float, seconds, > 0
    rate : float, Hz, > 0

    Returns
    -------
    X : array, shape (round(duration * rate) + 1, D + 1), columns ``t, x_1..x_D``
    """
    start, goal = _point(start, "start"), _point(goal, "goal")
    if start.shape != goal.shape:
        raise ValueError(f"start has {start.size} coordinates, goal has {goal.size}")
    duration, rate = _positive(duration, "duration"), _positive(rate, "rate")
    t = np.arange(int(round(duration * rate)) + 1) / rate
    return np.column_stack([t, min_jerk_between(start, goal, t, 0.0, duration)])


def min_jerk_between(x0, x1, t, t0: float, t1: float) -> np.ndarray:
    """Minimum-jerk point-to-point interpolation, the one path of the law.

    ``x(t) = x0 + (x1 - x0) s((t - t0) / (t1 - t0))`` with ``s`` the minimum-jerk time scaling
    (:func:`liveteach.numerics.phase.min_jerk`), held at ``x0`` before ``t0`` and at ``x1``
    after ``t1``: :func:`minimum_jerk` and the arm experiments' simulated person use it.

    Parameters
    ----------
    x0, x1 : array-like, shape (D,)
        Positions at ``t0`` and ``t1`` (m).
    t : array-like, shape (N,)
        Times, s.
    t0, t1 : float
        Start and end of the motion, s, ``t1 > t0``.

    Returns
    -------
    array, shape (N, D)
    """
    s = min_jerk((np.asarray(t, dtype=float) - t0) / (t1 - t0))[0][:, None]
    return np.asarray(x0) + (np.asarray(x1) - np.asarray(x0)) * s


def kinesthetic_demos(n_demos: int = 5, start=DEFAULT_START, goal=DEFAULT_GOAL,
                      duration: float = 2.0, rate: float = 100.0, timing_spread: float = 0.1,
                      warp_spread: float = 0.3, path_spread: float = 0.02,
                      goal_spread: float = 0.002, noise: float = 0.0005,
                      seed=None) -> list[np.ndarray]:
    """Simulated kinesthetic demonstrations of one point-to-point skill by different people.

    Parameters
    ----------
    n_demos : int, >= 1
    start, goal : array-like, shape (3,), metres
    duration : float
        Nominal duration T in seconds.
    rate : float
        Sampling rate in Hz.
    timing_spread : float
        Standard deviation of ``log(T_d / T)``.
    warp_spread : float in [0, 1)
        Range of the pacing warp ``k``.
    path_spread : float
        Standard deviation (metres) of the mid-course detour perpendicular to the motion.
    goal_spread : float
        Standard deviation (metres) of the goal reached, per axis.
    noise : float
        Standard deviation (metres) of the sensor noise, per axis and sample.
    seed : int or numpy Generator, optional
        ``np.random.default_rng(seed)``; the same seed gives the same demonstrations.

    Returns
    -------
    list of n_demos arrays, shape (T_d, 4), columns ``t, x, y, z`` (see ``COLUMNS``)
    """
    if isinstance(n_demos, bool) or not isinstance(n_demos, (int, np.integer)) or n_demos < 1:
        raise ValueError(f"n_demos must be an integer >= 1, got {n_demos!r}")
    start, goal = _point(start, "start"), _point(goal, "goal")
    if start.shape != (3,) or goal.shape != (3,):
        raise ValueError(f"start and goal must have 3 coordinates, got {start.size} and "
                         f"{goal.size}")
    duration, rate = _positive(duration, "duration"), _positive(rate, "rate")
    for name, v in (("timing_spread", timing_spread), ("path_spread", path_spread),
                    ("goal_spread", goal_spread), ("noise", noise)):
        if not (np.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be finite and >= 0, got {v!r}")
    if not (np.isfinite(warp_spread) and 0 <= warp_spread < 1):
        raise ValueError(f"warp_spread must be in [0, 1), got {warp_spread!r}")
    rng = np.random.default_rng(seed)
    basis = _perpendicular_basis(goal - start)
    demos = []
    for _ in range(int(n_demos)):
        T_d = duration * float(np.exp(timing_spread * rng.standard_normal()))
        k = float(rng.uniform(-warp_spread, warp_spread)) if warp_spread > 0 else 0.0
        detour = basis @ (path_spread * rng.standard_normal(2))
        goal_d = goal + goal_spread * rng.standard_normal(3)
        n = max(int(round(T_d * rate)) + 1, 2)
        t = np.arange(n) / rate
        tau = np.clip(t / T_d, 0.0, 1.0)
        s = min_jerk(tau + k * tau * (1.0 - tau))[0]
        bump = 16.0 * tau ** 2 * (1.0 - tau) ** 2
        pos = start + (goal_d - start) * s[:, None] + bump[:, None] * detour
        pos = pos + noise * rng.standard_normal(pos.shape)
        demos.append(np.column_stack([t, pos]))
    return demos


def _perpendicular_basis(direction: np.ndarray) -> np.ndarray:
    """Two orthonormal vectors perpendicular to ``direction`` (shape (3,)), as columns (3, 2)."""
    norm = np.linalg.norm(direction)
    if norm == 0:
        return np.eye(3)[:, :2]
    u = direction / norm
    helper = np.eye(3)[int(np.argmin(np.abs(u)))]
    a = np.cross(u, helper)
    a /= np.linalg.norm(a)
    return np.column_stack([a, np.cross(u, a)])


def _point(p, name: str) -> np.ndarray:
    p = np.asarray(p, dtype=float).reshape(-1)
    if p.size == 0 or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be a finite point, got {p}")
    return p


def _positive(v, name: str) -> float:
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number > 0, got {v!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    return v
