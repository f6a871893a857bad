"""Phase variables that drive a motion model along a skill.

A rhythmic skill uses a phase that grows linearly over one cycle and wraps at 2*pi; a discrete
(point-to-point) skill uses an exponentially decaying phase from 1 to 0, as in the teleoperation
paper, section II.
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
    out = np.mod(x, period)
    # np.mod can return `period` itself for tiny negative inputs (rounding): fold it back.
    return np.where(out >= period, out - period, out) if np.ndim(out) else (
        out - period if out >= period else out)


def wrap_centered(x, period: float = TWO_PI):
    """Wrap values into ``[-period/2, period/2)``: the signed shortest difference on a circle.

    Parameters
    ----------
    x : float or array
        Differences, in the unit of ``period``.
    period : float
        Length of the period, > 0.

    Returns
    -------
    float or array, same shape as ``x``.
    """
    half = 0.5 * period
    return wrap(np.asarray(x) + half, period) - half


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
        float or array of the same shape, radians in ``[0, 2*pi)``.
        """
        return wrap(TWO_PI * np.asarray(t, dtype=float) / self.period) if np.ndim(t) else float(
            wrap(TWO_PI * float(t) / self.period))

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
