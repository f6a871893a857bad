"""The arm's task-space laws, below Task Transition Control (:mod:`liveteach.control.transition`):
the feedback that turns a reference into a task velocity, the orientation error, the
re-anchoring of the end-effector reference while the person leads, and the controller's gains.

Arrays in and out (m, m/s, rad, 1/s); :class:`liveteach.runtime.arm.ArmLoop` calls them every
tick.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: 1/s, re-anchoring rate of the end-effector offset at full lead (:func:`relax_offset`)
RELAX_RATE = 50.0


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


def tracking_velocity(v_ref, gain: float, x_ref, x) -> np.ndarray:
    """A task's velocity: the reference's own velocity plus proportional feedback,
    ``v_ref + gain (x_ref - x)`` (m/s, the shape of ``x``; ``gain`` in 1/s): the end effector's
    position task and the learned elbow task."""
    return v_ref + gain * (x_ref - x)


def orientation_error(R, R_des) -> np.ndarray:
    """``0.5 sum_i r_i x d_i`` (columns of R and R_des) = ``0.5 vee(R_des R^T - R R_des^T)``,
    shape (3,): the angular velocity (per unit gain) that turns ``R`` toward ``R_des``."""
    W = R_des @ R.T
    return 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])


def relax_offset(offset, dt: float, lead: float, error, rate: float = RELAX_RATE) -> np.ndarray:
    """One tick of the end-effector reference's offset relaxing toward where the person holds
    the end effector: ``offset + dt rate lead (error - offset)`` (m, (3,)), ``error`` = the end
    effector's position minus the reference's, ``lead`` in [0, 1] the weight of the
    interaction-first task definition (so the rate changes continuously with it)."""
    return offset + dt * rate * lead * (error - offset)


__all__ = ["RELAX_RATE", "ControlGains", "orientation_error", "relax_offset", "tracking_velocity"]
