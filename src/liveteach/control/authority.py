"""Dynamic Authority Distribution (DAD): energy monitoring and the operator's dominance per axis.

The teleoperation paper, section III-A. For each axis ``i`` and control period ``dT``:

- energy increment ``dE_i(k) = F_i(k) V_i(k) dT``, with ``F`` the force of the operator's hand on
  the master handle and ``V`` the handle velocity, so ``dE > 0`` means the operator is putting
  energy in (DESIGN decision 5);
- counter ``n_i += step`` if ``dE_i > 0``, ``n_i -= step`` if ``dE_i < 0``, unchanged otherwise,
  with ``step = 0.01``;
- dominance ``gamma_i = 0.5 + 0.4 tanh(n_i)``, in (0.1, 0.9);
- slave command ``V_sd = W V_op + (I - W) V_agent`` with ``W = diag(gamma)``.

Choices where the seed is silent
--------------------------------
- **Clamp.** The seed leaves ``n`` unbounded, which winds up during a long intervention and then
  holds the operator's authority for as long again after they relent. ``n`` is clamped to
  ``[-n_max, n_max]`` with ``n_max = 2`` by default: ``gamma`` then stays in
  ``[0.5 - 0.4 tanh 2, 0.5 + 0.4 tanh 2] = [0.114, 0.886]`` and a full hand-over (from ``-n_max``
  to the 0.7 threshold, ``n = atanh(0.5) = 0.549``) takes 255 ticks, 0.26 s at 1 kHz.
- **Start.** ``n`` starts at ``-n_max`` (the agent in authority) unless ``n0`` is given.
- **Axes without DAD** (the enable mask) have ``gamma = 0``: the agent alone drives them, as in
  the seed's experiment where only the vertical axis y has DAD. Their counters are not updated.
- **Deadband.** ``power_deadband`` (W, default 0, i.e. exactly the seed) treats an inflow
  ``0 < F V <= power_deadband`` as "otherwise" (no change), and ``outflow_deadband`` (default the
  same) does so for outflows, so that the tremor of a hand resting on a still handle does not
  random-walk the counter. With a zero outflow deadband any energy flowing back to the operator
  counts as yielding: authority then drifts back to the agent unless the operator keeps putting
  energy in.
- **Letting go** (``release_force``, off by default: exactly the seed). The counter falls only on
  negative power, so a person who simply lets go of the handle (a mouse released, a hand lifted:
  zero force) leaves the authority with the person whenever the agent already does what the
  person held. With ``release_force`` set (N), an axis on which the hand force stays at or below
  it for ``release_after`` seconds counts as let go, and its counter then falls by
  ``release_rate`` per second toward ``-n_max``; any larger force restarts the wait and the seed's
  law alone acts. A person holding the handle still against the agent pushes with a force, so
  keeps the authority; a hand lifted off gives it back. With the defaults (0.15 s, 4 /s) the
  authority goes from the clamp ``gamma(n_max)`` to below 0.5 (``n < 0``) within 0.65 s of
  letting go.
"""
from __future__ import annotations

import math

import numpy as np

from liveteach.numerics.validation import check_real

STEP = 0.01
GAMMA_MID = 0.5
GAMMA_SPAN = 0.4


def dominance(n):
    """The seed's eq. (1): ``gamma = 0.5 + 0.4 tanh(n)``.

    Parameters
    ----------
    n : float or array
        Energy counters (dimensionless). A float (the tick's case) is computed with
        ``math.tanh``, without numpy's per-call overhead.

    Returns
    -------
    float or array of the same shape, in (0.1, 0.9).
    """
    return GAMMA_MID + GAMMA_SPAN * (math.tanh(n) if isinstance(n, (float, int)) else np.tanh(n))


def energy_increment(force, velocity, dt: float):
    """``dE = F V dT`` per axis.

    Parameters
    ----------
    force : float or array, shape (n_axes,)
        Hand force on the master, N.
    velocity : float or array, shape (n_axes,)
        Master velocity, m/s.
    dt : float
        Control period, s.

    Returns
    -------
    float or array, shape (n_axes,), J.
    """
    return force * velocity * dt


def counter_step(n: float, d_energy: float, step: float = STEP, n_max: float = math.inf,
                 db_in: float = 0.0, db_out: float = 0.0) -> float:
    """One step of the seed's counter law on one axis, with the clamp and the deadbands.

    ``n + step`` if ``dE > db_in``, ``n - step`` if ``dE < -db_out``, else ``n`` (a NaN
    increment too: no information), clamped to ``[-n_max, n_max]``. The one home of the law:
    :meth:`DynamicAuthority.update` calls it on every tick.

    Parameters
    ----------
    n : float
        Current counter.
    d_energy : float
        Energy increment ``dE``, J.
    step : float
        Counter step (0.01 in the seed).
    n_max : float
        Clamp.
    db_in, db_out : float
        Inflow and outflow deadbands, J (>= 0; 0 is exactly the seed).

    Returns
    -------
    float, the new counter.
    """
    if d_energy > db_in:  # NaN compares False: no change
        return min(n + step, n_max)
    if d_energy < -db_out:
        return max(n - step, -n_max)
    return n


def release_step(n: float, idle_s: float, rate: float, dt: float, n_max: float,
                 after: float) -> float:
    """The counter of an axis the hand has let go of (see "Letting go" above): unchanged while
    the hand has been off for less than ``after`` s (``idle_s``), then ``n - rate dt``, never
    below ``-n_max``.

    Parameters
    ----------
    n : float, current counter
    idle_s : float, how long the hand force has been at or below the release force, s
    rate : float, counter units per second (> 0)
    dt : float, control period, s
    n_max : float, clamp
    after : float, s

    Returns
    -------
    float, the new counter.
    """
    if idle_s < after:
        return n
    return max(n - rate * dt, -n_max)


def blend(gamma, v_op, v_agent):
    """Slave velocity command ``V_sd = W V_op + (I - W) V_agent``, ``W = diag(gamma)``.

    Per axis ``gamma v_op + (1 - gamma) v_agent``. The one home of the law: the safety layer
    (:class:`liveteach.control.safety.SafeCommand`) calls it per axis with floats on every tick.

    Parameters
    ----------
    gamma : float or array, shape (n_axes,)
        Operator dominance per axis (0 on axes without DAD).
    v_op, v_agent : float or array, shape (n_axes,)
        Operator (master) and agent velocities, m/s.

    Returns
    -------
    float or array, shape (n_axes,), m/s.
    """
    return gamma * v_op + (1.0 - gamma) * v_agent


class DynamicAuthority:
    """Per-axis energy monitoring and dominance, updated once per control tick.

    Parameters
    ----------
    enabled : sequence of bool, length n_axes
        Which axes have DAD (default: only y of x, y, z, as the seed). Others get ``gamma = 0``.
    dt : float
        Control period, s (1 ms).
    step : float
        Counter step (0.01).
    n_max : float
        Counter clamp (see the module docstring), > 0.
    n0 : float or array, optional
        Initial counters; default ``-n_max`` (the agent in authority).
    power_deadband : float
        Inflow power (W) at or below which an increment counts as zero; 0 is exactly the seed.
    outflow_deadband : float, optional
        The same for outflow (``F V < 0``); default equal to ``power_deadband``.
    release_force : float, optional
        Hand force (N) at or below which an axis counts as let go (see "Letting go"); None (the
        default) is exactly the seed: no release.
    release_after : float
        Seconds the force must stay at or below ``release_force`` before the counter falls.
    release_rate : float
        How fast the counter falls then, per second (> 0).

    Attributes
    ----------
    n : array, shape (n_axes,)
        Counters (0 on axes without DAD).
    gamma : array, shape (n_axes,)
        Current dominance.
    """

    def __init__(self, enabled=(False, True, False), dt: float = 0.001, step: float = STEP,
                 n_max: float = 2.0, n0=None, power_deadband: float = 0.0,
                 outflow_deadband: float | None = None, release_force: float | None = None,
                 release_after: float = 0.15, release_rate: float = 4.0):
        self.enabled = np.array([bool(e) for e in enabled])
        if self.enabled.ndim != 1 or self.enabled.size == 0:
            raise ValueError(f"enabled must be a non-empty sequence of booleans, got {enabled!r}")
        dt, step, n_max = (check_real(name, v, min=0, include=(False, True))
                           for name, v in (("dt", dt), ("step", step), ("n_max", n_max)))
        power_deadband = check_real("power_deadband", power_deadband, min=0, note="W")
        if outflow_deadband is None:
            outflow_deadband = power_deadband
        self.outflow_deadband = check_real("outflow_deadband", outflow_deadband, min=0, note="W")
        self.dt, self.step, self.n_max = dt, step, n_max
        self.power_deadband = power_deadband
        self.release_force = (None if release_force is None else
                              check_real("release_force", release_force, min=0, note="N"))
        self.release_after = check_real("release_after", release_after, min=0, note="s")
        self.release_rate = check_real("release_rate", release_rate, min=0,
                                       include=(False, True), note="per second")
        self._n0 = n0
        self.reset()

    def reset(self) -> None:
        """Counters back to ``n0`` (default ``-n_max``)."""
        n0 = -self.n_max if self._n0 is None else self._n0
        n = np.broadcast_to(np.asarray(n0, dtype=float), self.enabled.shape).copy()
        if not np.all(np.isfinite(n)):
            raise ValueError(f"n0 must be finite, got {self._n0!r}")
        self.n = np.where(self.enabled, np.clip(n, -self.n_max, self.n_max), 0.0)
        self.gamma = np.where(self.enabled, dominance(self.n), 0.0)
        self._axes = [int(i) for i in np.flatnonzero(self.enabled)]
        self.idle_s = np.zeros(self.enabled.shape)  # how long each axis's hand has been off

    def update(self, hand_force, master_velocity) -> np.ndarray:
        """Advance one tick from the operator's force and the handle velocity.

        Parameters
        ----------
        hand_force : array, shape (n_axes,), N
        master_velocity : array, shape (n_axes,), m/s

        Returns
        -------
        gamma : array, shape (n_axes,), a copy of the new dominance.

        Notes
        -----
        A non-finite force or velocity on an axis (NaN or infinite) counts as "no information":
        that axis' counter, dominance and release wait are left unchanged for that tick (a release
        neither starts, goes on nor ends).
        """
        # scalar loop over the DAD axes: this runs every 1 ms tick
        db_in = self.power_deadband * self.dt
        db_out = self.outflow_deadband * self.dt
        release = self.release_force
        isfinite = math.isfinite
        for i in self._axes:
            f, v = float(hand_force[i]), float(master_velocity[i])
            if not (isfinite(f) and isfinite(v)):
                continue  # no information on this axis this tick
            dE = energy_increment(f, v, self.dt)
            n = counter_step(self.n[i], dE, self.step, self.n_max, db_in, db_out)
            if release is not None:
                if abs(f) <= release:
                    self.idle_s[i] += self.dt
                    n = release_step(n, self.idle_s[i], self.release_rate, self.dt, self.n_max,
                                     self.release_after)
                else:
                    self.idle_s[i] = 0.0
            self.n[i] = n
            self.gamma[i] = dominance(n)
        return self.gamma.copy()

    @property
    def W(self) -> np.ndarray:
        """``diag(gamma)``, shape (n_axes, n_axes)."""
        return np.diag(self.gamma)

    def blend(self, v_op, v_agent) -> np.ndarray:
        """``V_sd`` with the current dominance, shape (n_axes,); see :func:`blend`."""
        return blend(self.gamma, np.asarray(v_op, dtype=float), np.asarray(v_agent, dtype=float))
