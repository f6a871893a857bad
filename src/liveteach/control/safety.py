"""Safety laws of the teleoperation loop: safe hand-back on stale master data, device limits, a
workspace clamp. Plain numpy arrays in and out; nothing here knows models or worlds.

Device limits (documented values, SI units)
-------------------------------------------
- :data:`OMNI_MAX_FORCE` = 3.3 N: the PHANToM Omni's peak force, the limit of the force displayed
  on the master (applied to the norm of the force vector, so the direction is kept).
- :data:`PREMIUM_MAX_VELOCITY` = 0.5 m/s: the speed the slave (a PHANToM Premium 1.5A) is
  commanded at most (norm of the velocity vector). The vendor lists force and workspace, not a
  speed; 0.5 m/s is well above any speed of the task (tens of mm/s) and keeps a runaway command
  from slamming the peg into the plate.

Safe hand-back (:class:`MasterWatchdog`, :class:`SafeCommand`)
--------------------------------------------------------------
The watchdog looks at the age of the last valid master sample. While it is at most ``timeout``
(default :data:`DEFAULT_TIMEOUT` = 50 ms; on a link with a known delay ``d`` use ``d + 50 ms``)
and samples keep coming, the operator may have authority: the **ceiling** is 1. Once the age
exceeds the timeout the ceiling falls to 0 at the bounded rate ``1/down_time`` (default 0.1 s
for the whole way); when valid data returns and has stayed fresh for ``recover_time`` (0.1 s,
against flapping) it rises back at ``1/up_time`` (0.5 s for the whole way). The dominance used is
``min(gamma, ceiling)`` per axis, so the operator's authority goes smoothly to the agent.

:class:`SafeCommand` does the whole slave command of one tick: the master velocity in use holds
its last valid value through missing or NaN samples and follows new data with a bounded
acceleration ``a_max`` (default 10 m/s^2, far above a hand's in this task, so it does not act in
normal operation), so returning data cannot make it jump either; both velocities are limited to
``v_max``, blended with ``min(gamma, ceiling)``, limited again and clamped to the workspace.
Between two ticks (``dt``) the command then changes by at most (away from the workspace walls)::

    |dv| <= 2 v_max dt / down_time  +  a_max dt  +  max|d gamma| 2 v_max  +  |d v_agent|

i.e. 10 mm/s (hand-back) + 10 mm/s (master data) per 1 ms tick with the defaults, plus what the
authority law and the agent change on their own (see :meth:`SafeCommand.jump_bound`).
Nothing of a stale period should reach the learner: :attr:`MasterWatchdog.clear` is False from
the tick the age exceeds the timeout until the data has been fresh again for ``recover_time``;
during the ceiling's ramp back to 1 the dominance in use, ``min(gamma, ceiling)``, still gates
what the learner takes.

Safe stop (:class:`LinkMonitor`, :meth:`SafeCommand.stop`)
----------------------------------------------------------
Shared control is safe only while the person can take over. :class:`LinkMonitor` watches the
watchdog's stale flag and trips when the master link is down for longer than ``max_outage``
(default :data:`MAX_OUTAGE` = 1 s in one stretch) or for more than ``max_stale_fraction``
(:data:`MAX_STALE_FRACTION` = 30 %) of the last ``window`` (10 s). Its reason is a sentence
naming the measured value and the limit. :meth:`SafeCommand.stop` then brings the slave to a
halt without a jump: the ceiling falls at its usual rate and the agent's velocity is scaled down
linearly over ``stop_time`` (:data:`STOP_TIME` = 0.25 s, i.e. at most 25 mm/s / 0.25 s =
0.1 m/s^2 at the task's speeds); :attr:`SafeCommand.stopped` is True once both are at zero and
from then on the command is exactly zero.

Workspace clamp (:func:`workspace_clamp`)
-----------------------------------------
The velocity component toward a wall of the box ``[lo, hi]`` is scaled by
``clip(distance / margin, 0, 1)``; the component away from it is untouched. With
``v_max dt <= margin`` a slave that integrates the clamped command never crosses a wall
(the scaled step is at most the remaining distance).
"""
from __future__ import annotations

import math

import numpy as np

from liveteach.control.authority import blend

OMNI_MAX_FORCE = 3.3  #: N, PHANToM Omni peak force
PREMIUM_MAX_VELOCITY = 0.5  #: m/s, commanded slave speed limit (see the module docstring)
DEFAULT_TIMEOUT = 0.05  #: s, age of master data beyond which it is stale
DEFAULT_MARGIN = 0.01  #: m, distance to a workspace wall over which the velocity is scaled
MAX_OUTAGE = 1.0  #: s, longest stretch of stale master data before teaching stops
MAX_STALE_FRACTION = 0.3  #: largest share of stale ticks over the monitor's window
STOP_TIME = 0.25  #: s, the agent's velocity ramps to zero over this time on a safe stop


def limit_norm(v, limit: float) -> np.ndarray:
    """Scale a vector so that its norm is at most ``limit`` (direction kept).

    Parameters
    ----------
    v : array, shape (n,)
    limit : float, > 0

    Returns
    -------
    array, shape (n,). A vector with a non-finite entry gives zeros: inside the control tick a
    NaN command means a fault upstream, and the safe command is to stop, not to raise. A finite
    vector whose squares overflow (entries beyond about 1e154) is scaled to the limit like any
    other: its norm is finite.
    """
    v = np.asarray(v, dtype=float)
    if v.ndim == 1 and v.size <= 8 and limit > 0:
        # the tick's case: a short vector well inside the limit is returned as it is, decided
        # on floats; within a relative 1e-9 of the limit (where the sum of squares here and
        # numpy's dot may round differently) or above it, the norm below decides
        n2 = 0.0
        vals = v.tolist()
        for x in vals:
            n2 += x * x
        if n2 < limit * limit * (1.0 - 1e-9):
            return v.copy()
        if n2 == math.inf and all(map(math.isfinite, vals)):  # the squares overflowed
            return v * (limit / math.hypot(*vals))
    n = math.sqrt(float(v @ v)) if v.ndim == 1 else float(np.linalg.norm(v))
    if n == math.inf and np.isfinite(v).all():  # the squares overflowed, not the norm
        big = float(np.abs(v).max())
        n = big * float(np.linalg.norm(v / big))
    if not math.isfinite(n):
        return np.zeros_like(v)
    return v * (limit / n) if n > limit else v.copy()


def limit_velocity(v, v_max: float = PREMIUM_MAX_VELOCITY) -> np.ndarray:
    """The slave's commanded velocity limited to ``v_max`` (m/s, norm); see :func:`limit_norm`."""
    return limit_norm(v, v_max)


def limit_force(f, f_max: float = OMNI_MAX_FORCE) -> np.ndarray:
    """The master's display force limited to ``f_max`` (N, norm); see :func:`limit_norm`."""
    return limit_norm(f, f_max)


def limit_display_force(f, clip: float, f_max: float = OMNI_MAX_FORCE) -> np.ndarray:
    """The force displayed on the master: each axis clipped to ``[-clip, clip]`` (N, the
    motors' range), then the norm limited to ``f_max`` (N, :func:`limit_force`).

    Parameters
    ----------
    f : array, shape (3,), N
    clip, f_max : float, N (> 0)

    Returns
    -------
    array, shape (3,), N: ``limit_force(np.minimum(np.maximum(f, -clip), clip), f_max)``
    (computed on floats; the norm decides exactly as :func:`limit_norm` does).
    """
    # NaN stays NaN, as with np.minimum(np.maximum(f, -clip), clip)
    if type(f) is np.ndarray and f.shape == (3,) and f.dtype.char == "d":  # the tick's case
        a, b, c = f.tolist()
        a = -clip if a < -clip else clip if a > clip else a
        b = -clip if b < -clip else clip if b > clip else b
        c = -clip if c < -clip else clip if c > clip else c
        if f_max > 0 and a * a + b * b + c * c < f_max * f_max * (1.0 - 1e-9):  # see below
            return np.array((a, b, c))
        return limit_norm(np.array((a, b, c)), f_max)
    c = [-clip if x < -clip else clip if x > clip else x for x in _floats(f)]
    n2 = 0.0
    for x in c:
        n2 += x * x
    if f_max > 0 and n2 < f_max * f_max * (1.0 - 1e-9):  # well inside: see limit_norm
        return np.array(c)
    return limit_norm(np.array(c), f_max)


def workspace_clamp(x, v, lo, hi, margin: float = DEFAULT_MARGIN) -> np.ndarray:
    """Scale the velocity components that point toward a near wall of the box ``[lo, hi]``.

    Parameters
    ----------
    x : array, shape (n,)
        Slave position, m. A NaN entry leaves its axis' velocity unscaled (no position, no
        clamp: the device's own joint limits remain); an infinite one is beyond a wall (scale 0
        toward it, 1 away from it).
    v : array, shape (n,)
        Commanded velocity, m/s.
    lo, hi : array, shape (n,)
        The box, m (``lo < hi``).
    margin : float
        Distance to a wall over which the velocity toward it falls linearly to 0, m (> 0).

    Returns
    -------
    array, shape (n,): ``v_i * clip((hi_i - x_i)/margin, 0, 1)`` where ``v_i > 0``, and
    ``v_i * clip((x_i - lo_i)/margin, 0, 1)`` where ``v_i < 0``.
    """
    x = np.asarray(x, dtype=float)
    v = np.asarray(v, dtype=float)
    room = np.where(v > 0, np.asarray(hi, float) - x, x - np.asarray(lo, float))
    scale = np.clip(room / margin, 0.0, 1.0)
    scale = np.where(np.isfinite(scale), scale, 1.0)
    return v * scale


def _floats(v) -> list:
    """A 1-D array or sequence as a list of Python floats."""
    if isinstance(v, np.ndarray) and v.dtype.char == "d":
        return v.tolist()
    return [float(x) for x in v]


def _limit_list(v: list, limit: float) -> list:
    """:func:`limit_norm` on a list of floats (zeros for a non-finite norm)."""
    n = math.hypot(*v)
    if n <= limit:
        return v
    if not math.isfinite(n):
        return [0.0] * len(v)
    f = limit / n
    return [x * f for x in v]


def _limit3(a: float, b: float, c: float, limit: float) -> tuple:
    """:func:`_limit_list` on three floats."""
    n = math.hypot(a, b, c)
    if n <= limit:
        return a, b, c
    if not math.isfinite(n):
        return 0.0, 0.0, 0.0
    f = limit / n
    return a * f, b * f, c * f


class MasterWatchdog:
    """Authority ceiling from the age of the master data (see the module docstring).

    Parameters
    ----------
    timeout : float
        Age (s) beyond which master data is stale (default 50 ms).
    dt : float
        Control period, s.
    down_time, up_time : float
        Time for the ceiling to go all the way from 1 to 0 and back, s (> 0).
    recover_time : float
        How long data must be fresh again before the ceiling starts rising, s (>= 0).
    start_clear : bool
        Start with fresh data and the ceiling at 1 (default); False starts stale, the ceiling
        at 0, until data has been fresh for ``recover_time``.
    learn_timeout : float, optional
        Largest age at which samples may be learned (:attr:`clear`), s; default ``timeout``. A
        smaller value also keeps out the ticks between the data stopping and the timeout, when
        the slave still follows the last master velocity (with a delayed link keep it above the
        largest delay plus jitter).

    Attributes
    ----------
    ceiling : float
        In [0, 1]; starts at 1 if ``start_clear`` else 0.
    stale : bool
        The last update saw data older than the timeout (or invalid for longer).
    clear : bool
        The master data is within ``learn_timeout`` and has been fresh for ``recover_time``
        (after a stale period, while the ceiling may still be rising): the tick's samples may be
        learned. A single missing or NaN sample within the timeout does not count as stale (a
        jittery link delivers in bursts).
    """

    def __init__(self, timeout: float = DEFAULT_TIMEOUT, dt: float = 1e-3,
                 down_time: float = 0.1, up_time: float = 0.5, recover_time: float = 0.1,
                 start_clear: bool = True, learn_timeout: float | None = None):
        for name, val, lo in (("timeout", timeout, 0.0), ("dt", dt, 0.0),
                              ("down_time", down_time, 0.0), ("up_time", up_time, 0.0)):
            if not (math.isfinite(val) and val > lo):
                raise ValueError(f"{name} must be a finite number of seconds > {lo:g}, got {val!r}")
        if not (math.isfinite(recover_time) and recover_time >= 0):
            raise ValueError(f"recover_time must be >= 0 s, got {recover_time!r}")
        self.timeout = float(timeout)
        self.learn_timeout = self.timeout if learn_timeout is None else float(learn_timeout)
        if not (self.learn_timeout > 0):
            raise ValueError(f"learn_timeout must be > 0 s, got {learn_timeout!r}")
        self.dt = float(dt)
        self.down_step = self.dt / float(down_time)
        self.up_step = self.dt / float(up_time)
        self.recover_time = float(recover_time)
        self.ceiling = 1.0 if start_clear else 0.0
        self.stale = not start_clear
        self.clear = bool(start_clear)
        self._fresh_for = math.inf if start_clear else 0.0

    def update(self, age: float, valid: bool = True) -> float:
        """One tick: the new ceiling.

        Parameters
        ----------
        age : float
            Seconds since the last valid master sample was taken (``inf`` if none yet; NaN counts
            as stale).
        valid : bool
            A new valid master sample arrived this tick (kept for the callers' record; the age
            alone decides, since it grows from the last valid sample).

        Returns
        -------
        float, the ceiling in [0, 1].
        """
        # fresh = within the timeout, whether or not a sample arrived on this very tick: a
        # jittery link delivers in bursts, leaving most ticks without a new sample
        # (docs/decisions.md), and demanding one per tick kept the ceiling from ever recovering
        self.stale = not (age <= self.timeout)  # True for NaN age
        if not self.stale:
            self._fresh_for += self.dt
        else:
            self._fresh_for = 0.0
        if self.stale:
            self.ceiling = max(0.0, self.ceiling - self.down_step)
        elif self._fresh_for >= self.recover_time and self.ceiling < 1.0:
            self.ceiling = min(1.0, self.ceiling + self.up_step)
        # learnable once the data has been fresh for recover_time; during the ceiling's ramp the
        # dominance actually used (min(gamma, ceiling)) still gates what the learner takes
        self.clear = bool(age <= self.learn_timeout) and self._fresh_for >= self.recover_time
        return self.ceiling


class HoldLast:
    """Replace non-finite entries of a signal by the last finite value of the same entry.

    Parameters
    ----------
    initial : array, shape (n,)
        Used until a finite value has been seen.
    """

    def __init__(self, initial):
        self.value = np.array(initial, dtype=float)

    def __call__(self, x) -> np.ndarray:
        """The signal with holes filled, shape (n,): ``x`` itself when it has none (a float
        array: the tick's case, without a copy), else a new array. The held value is a copy
        either way, so changing what this returns changes nothing here."""
        if type(x) is not np.ndarray or x.dtype.char != "d":
            x = np.asarray(x, dtype=float)
        if x.ndim == 1 and x.size <= 8 and all(map(math.isfinite, x.tolist())):
            self.value = x.copy()  # the usual case, without numpy's per-call overhead
            return x
        self.value = np.where(np.isfinite(x), x, self.value)
        return self.value.copy()


class SafeCommand:
    """The slave's velocity command of one tick under the safety laws (module docstring).

    Parameters
    ----------
    lo, hi : array, shape (3,)
        Slave workspace box, m.
    watchdog : MasterWatchdog, optional
        Default ``MasterWatchdog(dt=dt)``.
    v_max : float
        Slave velocity limit, m/s (norm).
    a_max : float
        Largest change of the master velocity in use per second, m/s^2.
    margin : float
        Workspace clamp margin, m; must be >= ``v_max * dt``.
    dt : float
        Control period, s.

    Attributes
    ----------
    v_master : array, shape (3,)
        The master velocity in use (held and rate-limited).
    gamma : array, shape (3,)
        The dominance used on the last tick, ``min(gamma, ceiling)``.
    """

    def __init__(self, lo, hi, watchdog: MasterWatchdog | None = None,
                 v_max: float = PREMIUM_MAX_VELOCITY, a_max: float = 10.0,
                 margin: float = DEFAULT_MARGIN, dt: float = 1e-3):
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)
        if self.lo.shape != self.hi.shape or not np.all(self.lo < self.hi):
            raise ValueError(f"workspace: need lo < hi on every axis, got lo={lo}, hi={hi}")
        if not (math.isfinite(v_max) and v_max > 0):
            raise ValueError(f"v_max must be > 0 m/s, got {v_max!r}")
        if not (math.isfinite(a_max) and a_max > 0):
            raise ValueError(f"a_max must be > 0 m/s^2, got {a_max!r}")
        if not (math.isfinite(margin) and margin >= v_max * dt):
            raise ValueError(f"margin must be >= v_max * dt = {v_max * dt:g} m so that one step "
                             f"cannot cross a wall, got {margin!r}")
        self.watchdog = watchdog or MasterWatchdog(dt=dt)
        self.v_max, self.a_max, self.margin, self.dt = float(v_max), float(a_max), float(margin), \
            float(dt)
        self._vm = [0.0] * self.lo.size
        self._lo, self._hi = [float(v) for v in self.lo], [float(v) for v in self.hi]
        self.gamma = np.zeros(self.lo.shape)
        self.stop_reason: str | None = None
        self._agent_scale = 1.0
        self._stop_step = 0.0
        self._stopped = False

    def stop(self, reason: str, stop_time: float = STOP_TIME) -> None:
        """Bring the slave to a halt smoothly (module docstring); the first reason is kept.

        Parameters
        ----------
        reason : str
            Why, for the log and the user.
        stop_time : float
            Time over which the agent's velocity ramps to zero, s (> 0).
        """
        if not (math.isfinite(stop_time) and stop_time > 0):
            raise ValueError(f"stop_time must be > 0 s, got {stop_time!r}")
        if self.stop_reason is None:
            self.stop_reason = str(reason)
            self._stop_step = self.dt / float(stop_time)

    @property
    def stopped(self) -> bool:
        """A stop was asked and the command has reached zero."""
        return self._stopped

    @property
    def clear(self) -> bool:
        """Samples of this tick may be learned (see :attr:`MasterWatchdog.clear`); never after
        a stop was asked."""
        return self.watchdog.clear and self.stop_reason is None

    def __call__(self, gamma, v_master, v_agent, x_slave, age: float, valid: bool) -> np.ndarray:
        """The safe slave velocity command, m/s, shape (3,).

        Parameters
        ----------
        gamma : array, shape (3,)
            Operator dominance from the authority law.
        v_master : array, shape (3,)
            Master velocity as received (may be NaN or old), m/s.
        v_agent : array, shape (3,)
            Agent velocity, m/s (non-finite entries count as 0: stop that axis).
        x_slave : array, shape (3,)
            Slave position, m (for the workspace clamp).
        age : float
            Age of the last valid master sample, s.
        valid : bool
            A new valid master sample arrived this tick.
        """
        prev = self.watchdog.ceiling
        c = self.watchdog.update(age, valid)
        n = len(self._vm)
        if self.stop_reason is not None:  # the ceiling only falls from here on
            self.watchdog.ceiling = c = max(0.0, prev - self.watchdog.down_step)
            self._agent_scale = max(0.0, self._agent_scale - self._stop_step)
            if self._stopped or (c == 0.0 and self._agent_scale == 0.0):
                self._stopped = True
                self.gamma = np.zeros(n)
                return np.zeros(n)
        # plain floats: this runs every 1 ms tick on 3-vectors, where numpy calls cost more
        # than the arithmetic (same laws as limit_norm and workspace_clamp; the blend is
        # authority.blend, per axis); three axes (the tick's case) unrolled, the same operations
        if n == 3:
            return self._command3(gamma, v_master, v_agent, x_slave, c, valid)
        return self._command_n(gamma, v_master, v_agent, x_slave, c, valid)

    def _command_n(self, gamma, v_master, v_agent, x_slave, c: float, valid: bool) -> np.ndarray:
        """:meth:`__call__`'s laws on any number of axes (``c``: the ceiling)."""
        vm, v_max, isfinite = self._vm, self.v_max, math.isfinite
        if valid:
            target = _limit_list(_floats(v_master), v_max)
            step = _limit_list([t - v for t, v in zip(target, vm)], self.a_max * self.dt)
            vm = self._vm = [v + d for v, d in zip(vm, step)]
        sa = self._agent_scale
        va = _limit_list([v if isfinite(v) else 0.0 for v in _floats(v_agent)], v_max)
        gl = [(g if g < c else c) if isfinite(g) else 0.0 for g in _floats(gamma)]
        self.gamma = np.array(gl)
        v = _limit_list([blend(g, m, a * sa) for g, m, a in zip(gl, vm, va)], v_max)
        margin = self.margin
        out = []
        for vi, x, lo, hi in zip(v, _floats(x_slave), self._lo, self._hi):
            scale = ((hi - x) if vi > 0 else (x - lo)) / margin
            if scale == scale:  # NaN: no position, unscaled (workspace_clamp)
                vi = vi * (0.0 if scale < 0.0 else 1.0 if scale > 1.0 else scale)
            out.append(vi)
        return np.array(out)

    def _command3(self, gamma, v_master, v_agent, x_slave, c: float, valid: bool) -> np.ndarray:
        """:meth:`__call__`'s laws for three axes, written out per axis (``c``: the ceiling)."""
        v_max, isfinite = self.v_max, math.isfinite
        m0, m1, m2 = self._vm
        if valid:
            a, b, d = _limit3(*_floats(v_master), v_max)
            a, b, d = _limit3(a - m0, b - m1, d - m2, self.a_max * self.dt)
            m0, m1, m2 = m0 + a, m1 + b, m2 + d
            self._vm = [m0, m1, m2]
        sa = self._agent_scale
        a, b, d = _floats(v_agent)
        a, b, d = _limit3(a if isfinite(a) else 0.0, b if isfinite(b) else 0.0,
                          d if isfinite(d) else 0.0, v_max)
        g0, g1, g2 = _floats(gamma)
        g0 = (g0 if g0 < c else c) if isfinite(g0) else 0.0
        g1 = (g1 if g1 < c else c) if isfinite(g1) else 0.0
        g2 = (g2 if g2 < c else c) if isfinite(g2) else 0.0
        self.gamma = np.array((g0, g1, g2))
        v0, v1, v2 = _limit3(blend(g0, m0, a * sa), blend(g1, m1, b * sa), blend(g2, m2, d * sa),
                             v_max)
        x0, x1, x2 = _floats(x_slave)
        (lo0, lo1, lo2), (hi0, hi1, hi2), margin = self._lo, self._hi, self.margin
        # NaN (no position): unscaled; +-inf clips to 0 or 1, as workspace_clamp's np.clip does
        s = ((hi0 - x0) if v0 > 0 else (x0 - lo0)) / margin
        if s == s:
            v0 = v0 * (0.0 if s < 0.0 else 1.0 if s > 1.0 else s)
        s = ((hi1 - x1) if v1 > 0 else (x1 - lo1)) / margin
        if s == s:
            v1 = v1 * (0.0 if s < 0.0 else 1.0 if s > 1.0 else s)
        s = ((hi2 - x2) if v2 > 0 else (x2 - lo2)) / margin
        if s == s:
            v2 = v2 * (0.0 if s < 0.0 else 1.0 if s > 1.0 else s)
        return np.array((v0, v1, v2))

    @property
    def v_master(self) -> np.ndarray:
        """The master velocity in use (held and rate-limited), m/s, shape (3,)."""
        return np.array(self._vm)

    def jump_bound(self, d_gamma_max: float = 0.0, d_agent_max: float = 0.0) -> float:
        """Bound on the change of the command between two ticks away from the walls, m/s.

        Parameters
        ----------
        d_gamma_max : float
            Largest per-tick change of the authority law's gamma.
        d_agent_max : float
            Largest per-tick change of the agent's velocity (its norm), m/s.
        """
        return (2 * self.v_max * (self.watchdog.down_step + d_gamma_max)
                + self.a_max * self.dt + d_agent_max)


class LinkMonitor:
    """Trips when the master link is unusable for teaching (module docstring, "Safe stop").

    Parameters
    ----------
    dt : float
        Control period, s.
    window : float
        Length of the sliding window for the stale share, s.
    max_stale_fraction : float
        Largest share of stale ticks in the window, in (0, 1].
    max_outage : float
        Longest stretch of consecutive stale ticks, s.

    Attributes
    ----------
    reason : str or None
        Set on the tick the monitor trips; stays set.
    """

    def __init__(self, dt: float = 1e-3, window: float = 10.0,
                 max_stale_fraction: float = MAX_STALE_FRACTION, max_outage: float = MAX_OUTAGE):
        for name, v in (("dt", dt), ("window", window), ("max_outage", max_outage)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number of seconds > 0, got {v!r}")
        if not (0 < max_stale_fraction <= 1):
            raise ValueError(f"max_stale_fraction must lie in (0, 1], got {max_stale_fraction!r}")
        self.dt, self.window = float(dt), float(window)
        self.max_stale_fraction, self.max_outage = float(max_stale_fraction), float(max_outage)
        self._ring = bytearray(max(int(round(window / dt)), 1))  # 1: that tick was stale
        self._i = 0
        self._n_stale = 0
        self._filled = 0
        self._run = 0
        self.reason: str | None = None

    def update(self, stale: bool) -> str | None:
        """One tick; returns the reason on the tick the monitor trips, else None."""
        stale = bool(stale)
        ring, i = self._ring, self._i
        size = len(ring)
        self._n_stale += stale - ring[i]
        ring[i] = stale
        self._i = (i + 1) % size
        if self._filled < size:
            self._filled += 1
        self._run = self._run + 1 if stale else 0
        if self.reason is not None:
            return None
        outage = self._run * self.dt
        if outage > self.max_outage:
            self.reason = (f"master link down for more than {self.max_outage:g} s in one "
                           f"stretch: the operator cannot take over")
            return self.reason
        if self._filled == size:
            share = self._n_stale / size
            if share > self.max_stale_fraction:
                self.reason = (f"master link stale {100 * share:.1f} % of the last "
                               f"{self.window:g} s (limit {100 * self.max_stale_fraction:.0f} %): "
                               f"the operator cannot take over reliably")
                return self.reason
        return None
