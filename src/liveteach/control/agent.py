"""The agent that replays the current model (:class:`GMRAgent`).

One model per degree of freedom (the seed's default), each a GMM over (phase, position). The
agent's reference is the GMR mean ``r_i(s)``; its velocity (DESIGN decision 7) is the phase
derivative plus position feedback, ``v_i = r_i'(s) ds/dt + k_p (r_i(s) - x_i)`` with
``k_p = 10 1/s`` by default, the feedback saturated at 25 mm/s (see ``v_fb_max``). To keep the 1 kHz tick lean the GMR of each model is evaluated once,
when the model is swapped in, on a grid of 2048 phases (vectorised ``predict``); the tick
interpolates linearly in that table (the interpolation error of a smooth GMR on a 3 mrad grid is
far below a micrometre) and takes ``r'`` from periodic central differences of the table.
"""
from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def _clip(v: float, limit: float) -> float:
    """``v`` clipped to ``[-limit, limit]`` (``limit > 0``); NaN stays NaN, as with
    ``np.minimum(np.maximum(v, -limit), limit)``."""
    return -limit if v < -limit else limit if v > limit else v


class GMRAgent:
    """The agent: replays one GMM per axis along the phase (see the module docstring).

    Parameters
    ----------
    models : sequence of models, one per axis
        Each a GMM over (phase, position) with the phase in column 0.
    kp : float
        Position feedback gain, 1/s.
    v_fb_max : float
        Saturation of the feedback term, m/s. While the operator holds the slave away from the
        reference with dominance gamma, the agent's share ``(1 - gamma)`` of an unsaturated
        feedback ``kp * error`` would drag the slave (and, through the coupling, the handle)
        toward the reference; saturated, it drifts by at most ``(1 - gamma) v_fb_max``.
    grid : int
        Number of phases in the reference table.
    """

    def __init__(self, models, kp: float = 10.0, v_fb_max: float = 0.025, grid: int = 2048):
        if not (np.isfinite(kp) and kp >= 0):
            raise ValueError(f"kp must be finite and >= 0 (1/s), got {kp!r}")
        if not (np.isfinite(v_fb_max) and v_fb_max > 0):
            raise ValueError(f"v_fb_max must be finite and > 0 (m/s), got {v_fb_max!r}")
        self.kp = float(kp)
        self.v_fb_max = float(v_fb_max)
        self.n_grid = int(grid)
        self.phases = np.linspace(0.0, TWO_PI, self.n_grid, endpoint=False)
        self.models = list(models)
        self._ref = np.empty((self.n_grid + 1, len(self.models)))
        self._dref = np.empty_like(self._ref)
        # the same tables per axis as lists of floats: the tick interpolates 3 scalars, where
        # indexing lists costs less than numpy's per-call overhead
        self._ref_l = [None] * len(self.models)
        self._dref_l = [None] * len(self.models)
        for a, m in enumerate(self.models):
            self.set_model(a, m)

    def tabulate(self, model) -> tuple[np.ndarray, np.ndarray]:
        """The reference of ``model`` on :attr:`phases` and its phase derivative, each (grid,).

        Costs one vectorised GMR over the grid; a learning worker calls it off the control
        thread so that :meth:`set_model` with ``table`` is only a copy.
        """
        r = np.asarray(model.predict(self.phases), dtype=float).reshape(self.n_grid, -1)[:, 0]
        if not np.all(np.isfinite(r)):
            raise ValueError("the model gives a non-finite reference")
        h = TWO_PI / self.n_grid
        return r, (np.roll(r, -1) - np.roll(r, 1)) / (2 * h)

    def set_model(self, axis: int, model, table: tuple | None = None) -> None:
        """Swap in a new model for ``axis``; ``table`` is its :meth:`tabulate` if already made."""
        if table is None:
            try:
                table = self.tabulate(model)
            except ValueError:
                raise ValueError(f"model for axis {axis} gives a non-finite reference") from None
        r, d = table
        self.models[axis] = model
        self._ref[:-1, axis], self._ref[-1, axis] = r, r[0]
        self._dref[:-1, axis], self._dref[-1, axis] = d, d[0]
        self._ref_l[axis] = self._ref[:, axis].tolist()
        self._dref_l[axis] = self._dref[:, axis].tolist()

    def _reference(self, s: float) -> tuple[list, list]:
        """:meth:`reference` as two lists of floats (one per axis)."""
        u = (s % TWO_PI) * (self.n_grid / TWO_PI)
        j = int(u)
        if j >= self.n_grid:
            j = self.n_grid - 1
        f = u - j
        r, d = [], []
        for ra, da in zip(self._ref_l, self._dref_l):
            r0, d0 = ra[j], da[j]
            r.append(r0 + f * (ra[j + 1] - r0))
            d.append(d0 + f * (da[j + 1] - d0))
        return r, d

    def reference(self, s: float):
        """Reference position (m) and its phase derivative (m/rad), arrays shape (n_axes,):
        linear interpolation in the tables between the two grid phases around ``s``."""
        r, d = self._reference(s)
        return np.array(r), np.array(d)

    def velocity(self, s: float, ds_dt: float, x) -> tuple[np.ndarray, np.ndarray]:
        """Agent velocity ``r'(s) ds/dt + sat(kp (r(s) - x))`` (m/s) and the reference (m), (n_axes,).

        A non-finite ``x_i`` gives a NaN velocity on axis i (the saturation keeps NaN)."""
        kp, vm = self.kp, self.v_fb_max
        x = x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]
        if len(self._ref_l) == 3 == len(x):  # the tick's case, written out per axis
            u = (s % TWO_PI) * (self.n_grid / TWO_PI)
            j = int(u)
            if j >= self.n_grid:
                j = self.n_grid - 1
            f = u - j
            (r0, r1, r2), (d0, d1, d2) = self._ref_l, self._dref_l
            a, b = r0[j], d0[j]
            r0, d0 = a + f * (r0[j + 1] - a), b + f * (d0[j + 1] - b)
            a, b = r1[j], d1[j]
            r1, d1 = a + f * (r1[j + 1] - a), b + f * (d1[j + 1] - b)
            a, b = r2[j], d2[j]
            r2, d2 = a + f * (r2[j + 1] - a), b + f * (d2[j + 1] - b)
            x0, x1, x2 = x
            a, b, c = kp * (r0 - x0), kp * (r1 - x1), kp * (r2 - x2)
            # _clip per axis (NaN stays NaN)
            a = -vm if a < -vm else vm if a > vm else a
            b = -vm if b < -vm else vm if b > vm else b
            c = -vm if c < -vm else vm if c > vm else c
            return (np.array((d0 * ds_dt + a, d1 * ds_dt + b, d2 * ds_dt + c)),
                    np.array((r0, r1, r2)))
        r, d = self._reference(s)
        v = [di * ds_dt + _clip(kp * (ri - xi), vm) for ri, di, xi in zip(r, d, x)]
        return np.array(v), np.array(r)

    def table(self, axis: int) -> np.ndarray:
        """The tabulated reference of ``axis`` on :attr:`phases`, shape (grid,), m."""
        return self._ref[:-1, axis].copy()
