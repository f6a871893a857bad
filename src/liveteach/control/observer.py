"""Momentum observer of the external joint torques, and the contact wrench it implies.

DESIGN decision 12 (De Luca's generalized-momentum residual, SAPHARI report section 5.1)::

    r(t) = K_O ( p(t) - p(0) - integral_0^t (tau + C^T qdot - g + r) ds ),   p = M(q) qdot

so that ``r_dot = K_O (tau_ext - r)``: each component of ``r`` is the external joint torque passed
through a first-order low-pass filter with bandwidth ``K_O`` (1/s).

``C^T qdot`` without Christoffel symbols
---------------------------------------
MuJoCo (like most dynamics libraries) gives the bias forces ``b = C qdot + g`` but not ``C^T qdot``.
Because ``Mdot = C + C^T`` (skew-symmetry of ``Mdot - 2C``),
``tau + C^T qdot - g = tau + Mdot qdot - C qdot - g = tau - b + Mdot qdot``.
The observer therefore needs ``M`` and ``b`` only; ``Mdot qdot`` comes from the finite difference of
``M`` along the trajectory.

Discretisation (1 kHz, exact for a semi-implicit Euler simulator)
-----------------------------------------------------------------
With samples ``k`` of ``M_k``, ``qdot_k`` and the torques ``tau_{k-1}``, ``b_{k-1}`` that acted from
sample ``k-1`` to ``k``::

    I_k = I_{k-1} + dt (tau_{k-1} - b_{k-1} + r_{k-1}) + (M_k - M_{k-1}) qdot_k
    r_k = K_O (M_k qdot_k - p_0 - I_k)

Since ``p_k - p_{k-1} = dt (tau_{k-1} + tau_ext - b_{k-1}) + (M_k - M_{k-1}) qdot_k`` holds exactly
for semi-implicit Euler, ``r_k = (1 - K_O dt) r_{k-1} + K_O dt tau_ext``: the discrete first-order
filter, with no model error in simulation (``K_O dt < 1`` is required).

Contact wrench
--------------
The contact is assumed at the end of the contact link (report section 5.1); with its Jacobian
``J_C`` (3 x n for a force, 6 x n for a force and a moment), ``f_e = pinv(J_C^T) r`` through the
damped pseudo-inverse of :func:`liveteach.numerics.linalg.damped_pinv`: exact where ``J_C`` is well
conditioned; directions in which a force produces no joint torque (``J_C^T`` rank deficient, e.g. a
push along the upper arm at the elbow) are unobservable and estimated as zero.
"""
from __future__ import annotations

import numpy as np

from liveteach.numerics.linalg import damped_pinv


class MomentumObserver:
    """Discrete generalized-momentum observer of external joint torques.

    Parameters
    ----------
    n_dof : int
        Number of joints.
    gain : float or array, shape (n_dof,)
        ``K_O``, 1/s; ``gain * dt`` must lie in (0, 1).
    dt : float
        Sample time, s (0.001 for the 1 kHz loop).

    Attributes
    ----------
    residual : array, shape (n_dof,)
        The latest estimate ``r`` of the external joint torques, N m.
    """

    def __init__(self, n_dof: int, gain, dt: float = 0.001):
        if int(n_dof) != n_dof or n_dof < 1:
            raise ValueError(f"n_dof must be a positive integer, got {n_dof!r}")
        self.n_dof = int(n_dof)
        dt = float(dt)
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be > 0 seconds, got {dt!r}")
        gain = np.broadcast_to(np.asarray(gain, dtype=float), (self.n_dof,)).copy()
        if not np.isfinite(gain).all() or np.any(gain <= 0) or np.any(gain * dt >= 1.0):
            raise ValueError(f"gain (K_O) must be > 0 and < 1/dt = {1 / dt:g} 1/s, got {gain}")
        self.gain, self.dt = gain, dt
        self._started = False
        self.residual = np.zeros(self.n_dof)

    def _vec(self, v, name):
        v = np.asarray(v, dtype=float)
        if v.shape != (self.n_dof,) or not np.isfinite(v).all():
            raise ValueError(f"{name} must be {self.n_dof} finite numbers, got shape {v.shape}")
        return v

    def reset(self, qvel, M) -> np.ndarray:
        """Start observing from the state ``(qvel, M)``; the residual restarts at zero.

        Parameters
        ----------
        qvel : array, shape (n_dof,)
            Joint velocities, rad/s.
        M : array, shape (n_dof, n_dof)
            Joint-space inertia, kg m^2.

        Returns
        -------
        array, shape (n_dof,): the residual (zeros).
        """
        qvel = self._vec(qvel, "qvel")
        M = np.asarray(M, dtype=float)
        if M.shape != (self.n_dof, self.n_dof) or not np.isfinite(M).all():
            raise ValueError(f"M must be a finite ({self.n_dof}, {self.n_dof}) matrix, got {M.shape}")
        self._M_prev = M.copy()
        self._p0 = M @ qvel
        self._integral = np.zeros(self.n_dof)
        self.residual = np.zeros(self.n_dof)
        self._started = True
        return self.residual.copy()

    def update(self, qvel, M, tau, bias) -> np.ndarray:
        """One 1 kHz sample.

        Parameters
        ----------
        qvel : array, shape (n_dof,)
            Joint velocities at this sample, rad/s.
        M : array, shape (n_dof, n_dof)
            Joint-space inertia at this sample, kg m^2.
        tau : array, shape (n_dof,)
            Joint torques commanded (applied by the motors) since the previous sample, N m.
        bias : array, shape (n_dof,)
            ``C qdot + g`` at the previous sample (MuJoCo's ``qfrc_bias``), N m.

        Returns
        -------
        array, shape (n_dof,): the residual ``r``, the filtered external joint torques, N m.
        """
        if not self._started:
            raise ValueError("call reset(qvel, M) before update()")
        qvel = self._vec(qvel, "qvel")
        tau = self._vec(tau, "tau")
        bias = self._vec(bias, "bias")
        M = np.asarray(M, dtype=float)
        if M.shape != (self.n_dof, self.n_dof) or not np.isfinite(M).all():
            raise ValueError(f"M must be a finite ({self.n_dof}, {self.n_dof}) matrix, got {M.shape}")
        self._integral += self.dt * (tau - bias + self.residual) + (M - self._M_prev) @ qvel
        self._M_prev = M.copy()
        self.residual = self.gain * (M @ qvel - self._p0 - self._integral)
        return self.residual.copy()


def contact_wrench(residual, jacobian, damping: float = 1e-3, threshold: float = 1e-2) -> np.ndarray:
    """External force (or wrench) at the contact point from the joint residual: ``pinv(J_C^T) r``.

    Parameters
    ----------
    residual : array, shape (n_dof,)
        Estimated external joint torques, N m.
    jacobian : array, shape (3, n_dof) or (6, n_dof)
        Jacobian of the contact point (linear rows, then angular rows if 6), as from
        :meth:`liveteach.sim.arm.LWR4Arm.jacobian`.
    damping, threshold : float
        Of :func:`liveteach.numerics.linalg.damped_pinv`.

    Returns
    -------
    array, shape (3,) (force, N) or (6,) (force N, then moment N m).
    """
    r = np.asarray(residual, dtype=float)
    J = np.asarray(jacobian, dtype=float)
    if J.ndim != 2 or J.shape[0] not in (3, 6):
        raise ValueError(f"jacobian must have 3 or 6 rows (contact force or wrench), got shape {J.shape}")
    if r.shape != (J.shape[1],):
        raise ValueError(f"residual must have {J.shape[1]} entries (the Jacobian's columns), got "
                         f"shape {r.shape}")
    if not (np.isfinite(r).all() and np.isfinite(J).all()):
        raise ValueError("residual and jacobian must be finite")
    return damped_pinv(J.T, damping=damping, threshold=threshold) @ r
