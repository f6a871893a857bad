"""Kinesthetic coupling: the force displayed on the master (the teleoperation paper, eq. 2).

``F_display = K_c (V_agent - V_op)(I - W) + W F_s`` per axis, ``W = diag(gamma)``:

- the first term, the coupling force ``F^c``, pulls the handle toward the agent's velocity in
  proportion to the agent's share of authority, so the operator feels what the agent intends;
- the second, ``F^s``, feeds back the slave's interaction force ``F_s`` in proportion to the
  operator's share.

The seed's eq. (2) adds a velocity difference to a force; the gain ``K_c`` (N s/m, DESIGN
decision 6) makes the units consistent. Coupling off (the seed's ablation, ``F^c = 0``) keeps only
the interaction-force term.
"""
from __future__ import annotations

import numpy as np

#: default coupling gain, N s/m: 60 mm/s of disagreement with the agent in full authority -> 1.8 N
DEFAULT_GAIN = 30.0


def coupling_force(gamma, v_agent, v_op, f_slave, gain: float = DEFAULT_GAIN,
                   enabled: bool = True) -> np.ndarray:
    """Force to display on the master.

    Parameters
    ----------
    gamma : array, shape (n_axes,)
        Operator dominance per axis (0 on axes without DAD).
    v_agent, v_op : array, shape (n_axes,)
        Agent and operator (master) velocities, m/s.
    f_slave : array, shape (n_axes,)
        Interaction force measured at the slave, N.
    gain : float
        Coupling gain ``K_c``, N s/m, >= 0.
    enabled : bool
        False switches the coupling term off (``F^c = 0``).

    Returns
    -------
    array, shape (n_axes,), N.
    """
    g = np.asarray(gamma, dtype=float)
    f = g * np.asarray(f_slave, dtype=float)
    if enabled:
        f = f + gain * (np.asarray(v_agent, dtype=float) - np.asarray(v_op, dtype=float)) * (1.0 - g)
    return f


def _vector(a) -> bool:
    """``a`` is a 1-D float64 array."""
    return type(a) is np.ndarray and a.ndim == 1 and a.dtype.char == "d"


class KinestheticCoupling:
    """The coupling law with its gain and switch bound.

    Parameters
    ----------
    gain : float
        ``K_c``, N s/m, finite and >= 0.
    enabled : bool
        False for the ablation without coupling.
    """

    def __init__(self, gain: float = DEFAULT_GAIN, enabled: bool = True):
        gain = float(gain)
        if not (np.isfinite(gain) and gain >= 0):
            raise ValueError(f"gain must be finite and >= 0 (N s/m), got {gain!r}")
        self.gain = gain
        self.enabled = bool(enabled)

    def __call__(self, gamma, v_agent, v_op, f_slave) -> np.ndarray:
        """See :func:`coupling_force`; 1-D float arrays (the tick's case) are computed per axis
        on floats, the same operations in the same order."""
        nd = np.ndarray
        if (type(gamma) is nd and type(v_agent) is nd and type(v_op) is nd
                and type(f_slave) is nd and gamma.shape == (3,) == v_agent.shape == v_op.shape
                == f_slave.shape and gamma.dtype.char == "d" == v_agent.dtype.char
                == v_op.dtype.char == f_slave.dtype.char):  # three axes, written out
            g0, g1, g2 = gamma.tolist()
            f0, f1, f2 = f_slave.tolist()
            if not self.enabled:
                return np.array((g0 * f0, g1 * f1, g2 * f2))
            a0, a1, a2 = v_agent.tolist()
            o0, o1, o2 = v_op.tolist()
            k = self.gain
            return np.array((g0 * f0 + k * (a0 - o0) * (1.0 - g0),
                             g1 * f1 + k * (a1 - o1) * (1.0 - g1),
                             g2 * f2 + k * (a2 - o2) * (1.0 - g2)))
        if not (_vector(gamma) and _vector(v_agent) and _vector(v_op) and _vector(f_slave)
                and len(gamma) == len(v_agent) == len(v_op) == len(f_slave)):
            return coupling_force(gamma, v_agent, v_op, f_slave, self.gain, self.enabled)
        g, va, vo, fs = gamma.tolist(), v_agent.tolist(), v_op.tolist(), f_slave.tolist()
        if not self.enabled:
            return np.array([gi * fi for gi, fi in zip(g, fs)])
        k = self.gain
        return np.array([gi * fi + k * (a - o) * (1.0 - gi)
                         for gi, fi, a, o in zip(g, fs, va, vo)])
