"""Phase variables that drive a motion model along a skill.

A rhythmic skill uses a phase that grows linearly over one cycle and wraps at 2*pi; a discrete
(point-to-point) skill uses an exponentially decaying phase from 1 to 0, as in the teleoperation
paper, section II. Also here, as the one home of each: the shortest arc that holds a set of
phases (:func:`shortest_arc`) and the minimum-jerk time scaling (:func:`min_jerk`).
"""
from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap(x, period: float = TWO_PI):
    """Wrap values into ``[0, period)``.

    Parameters
    ----------
    x : float or array
        Values, in the unit of ``period`` (radians for a phase).
    period : float
        Length of the period, > 0.

    Returns
    -------
    float or array, same shape as ``x``.
    """
    # np.mod can return `period` itself for tiny negative inputs (rounding): fold it back. A
    # float (the control loop's phase, every tick) on plain floats: Python's % is np.mod's value
    if type(x) is float:
        out = x % period
        return out - period if out >= period else out
    out = np.mod(x, period)
    return np.where(out >= period, out - period, out) if np.ndim(out) else (
        out - period if out >= period else out)


def wrap_centered(x, period: float = TWO_PI, out=None):
    """Differences on a circle of circumference ``period`` into ``[-period/2, period/2]``: the
    signed shortest difference, and the one home of the wrap of a periodic difference (every
    pdf, E-step, M-step sum and GMR term of a periodic model: ``gaussian.wrap_columns``).

    ``x - period * rint(x / period)``: a few SIMD passes on an array, many times faster than
    ``np.mod``. An exact half period keeps its sign (``rint`` rounds half to even, to 0).

    Parameters
    ----------
    x : float or array
        Differences, in the unit of ``period``.
    period : float
        Length of the period, > 0.
    out : array, optional
        Where to write (``x`` itself for in place; a view works).

    Returns
    -------
    float or array, same shape as ``x`` (``out`` when given).
    """
    return np.subtract(x, period * np.rint(np.multiply(x, 1.0 / period)), out=out)


def shortest_arc(phases, period: float = TWO_PI) -> tuple[float, float]:
    """Smallest arc of the circle ``[0, period)`` that holds every phase.

    The arc is the circle minus the largest gap between circularly consecutive (sorted, wrapped)
    phases. This is the reference: the learner's batch arcs, the guard's phase extent and the
    partial update's frame (``quadratic._arc_frame``, a fast path held equal to this by a test)
    all measure the arc this way.

    Parameters
    ----------
    phases : array, shape (N,), N >= 1
        Phases, in the unit of ``period`` (radians for a rhythmic phase).
    period : float
        Length of the period, > 0.

    Returns
    -------
    (start, end) : floats with ``0 <= start < period`` and ``start <= end < start + period``;
    the arc runs counter-clockwise from ``start`` to ``end`` (``end`` may exceed ``period`` when
    it wraps); ``end - start`` is its length. Of two equally large gaps the first after sorting
    is left out.
    """
    p = np.sort(np.atleast_1d(wrap(np.asarray(phases, dtype=float), period)))
    if p.size == 0:
        raise ValueError("phases is empty")
    gaps = np.diff(np.concatenate([p, [p[0] + period]]))
    j = int(np.argmax(gaps))  # the largest gap is outside the arc
    start, end = p[(j + 1) % p.size], p[j]
    if end < start:
        end += period
    return float(start), float(end)


def min_jerk(tau):
    """Minimum-jerk time scaling (Flash & Hogan 1985) and its derivative, the one home of the law.

    ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` and ``ds/dtau = 30 tau^2 (1 - tau)^2``, with
    ``tau`` clipped to [0, 1]: ``s`` goes from 0 to 1 with zero velocity and acceleration at
    both ends. A point-to-point motion from ``x_0`` to ``x_1`` over ``[t_0, t_1]`` is
    ``x_0 + (x_1 - x_0) s((t - t_0) / (t_1 - t_0))``: the simulated person's plan
    (:mod:`liveteach.sim.operator`), the simulated demonstrations (:mod:`liveteach.models.datasets`)
    and the arm experiments' guided motions use it.

    Parameters
    ----------
    tau : float or array
        Normalised time ``(t - t_0) / (t_1 - t_0)``. A float (the simulated person's case, every
        tick) is computed with plain floats, without numpy's per-call overhead.

    Returns
    -------
    (s, ds) : floats, or arrays of the shape of ``tau``; ``ds`` is per unit of ``tau``.
    """
    if isinstance(tau, (float, int)):
        tau = min(max(float(tau), 0.0), 1.0)
    else:
        tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    t2 = tau * tau
    return t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2), 30.0 * t2 * (1.0 - tau) ** 2


class RhythmicPhase:
    """Phase of a rhythmic skill: ``s(t) = (2*pi*t/period) mod 2*pi``.

    Parameters
    ----------
    period : float
        Duration of one cycle in seconds, > 0.
    """

    def __init__(self, period: float):
        period = float(period)
        if not np.isfinite(period) or period <= 0:
            raise ValueError(f"period must be a finite number > 0 (seconds), got {period!r}")
        self.period = period

    @property
    def rate(self) -> float:
        """Phase velocity ds/dt in rad/s (constant)."""
        return TWO_PI / self.period

    def __call__(self, t):
        """Phase at time ``t``.

        Parameters
        ----------
        t : float or array, seconds

        Returns
        -------
        float or array of the same shape, radians in ``[0, 2*pi)`` (a float for a float ``t``).
        """
        if type(t) is not float and np.ndim(t):
            return wrap(TWO_PI * np.asarray(t, dtype=float) / self.period)
        return wrap(TWO_PI * float(t) / self.period)

    def derivative(self, t):
        """ds/dt at time ``t`` (rad/s), same shape as ``t``."""
        return np.full(np.shape(t), self.rate) if np.ndim(t) else self.rate

    def cycle(self, t):
        """Index of the cycle that time ``t`` (seconds) falls in (0 for the first)."""
        return np.floor_divide(np.asarray(t, dtype=float), self.period).astype(int) if np.ndim(
            t) else int(float(t) // self.period)

    def __repr__(self) -> str:
        return f"RhythmicPhase(period={self.period!r})"


class DiscretePhase:
    """Phase of a discrete skill: ``s(t) = exp(-alpha * t / duration)``, from 1 at t=0 toward 0.

    Parameters
    ----------
    duration : float
        Duration of the motion in seconds, > 0.
    alpha : float
        Decay rate, > 0; at ``t = duration`` the phase is ``exp(-alpha)``.
    """

    def __init__(self, duration: float, alpha: float = 4.6):
        duration, alpha = float(duration), float(alpha)
        if not np.isfinite(duration) or duration <= 0:
            raise ValueError(f"duration must be a finite number > 0 (seconds), got {duration!r}")
        if not np.isfinite(alpha) or alpha <= 0:
            raise ValueError(f"alpha must be a finite number > 0, got {alpha!r}")
        self.duration = duration
        self.alpha = alpha

    def __call__(self, t):
        """Phase at time ``t`` (seconds), same shape as ``t``, in ``(0, 1]`` for ``t >= 0``."""
        s = np.exp(-self.alpha * np.asarray(t, dtype=float) / self.duration)
        return s if np.ndim(t) else float(s)

    def derivative(self, t):
        """ds/dt at time ``t`` (1/s), same shape as ``t``."""
        return -self.alpha / self.duration * self(t)

    def __repr__(self) -> str:
        return f"DiscretePhase(duration={self.duration!r}, alpha={self.alpha!r})"
