"""Fault injection for the teleoperation rig: a wrapper around any device behind the
:class:`~liveteach.devices.SimulatedTeleop` interface (the loop's ``read()``, ``local()``,
``command()``, ``step()``, and the simulation's ``set_cap``, ``apply_hand_force``, ``episodes``),
itself one.

What it simulates
-----------------
The controller is taken to run on the slave's side; the master's sample (handle position,
velocity and the hand-force sensor) travels over a link to it. Per control tick:

- ``dropout:p``: each sample (the master's over the link, the slave's sensor) is lost with
  probability ``p``; the controller sees the last sample it received again, flagged
  (``master_valid`` / ``slave_valid`` False) and ageing.
- ``nan:p``: each sample arrives corrupted with probability ``p``: its values are NaN (as a driver
  reports a failed read), flagged. A tick on which only corrupted master samples arrived reads
  NaN; a valid sample arriving in the same tick wins.
- ``stale:D``: the master stops sending for ``D`` seconds (a cable or network hiccup; the issue's
  range is 20-500 ms) at random times: after each episode, a pause of ``every`` seconds on
  average (exponential, default 2 s) before the next one starts, so episodes start ``D +
  every`` apart on average.
- ``delay:d`` and ``jitter:j``: every master sample arrives ``d + U(0, j)`` seconds after it was
  taken (a delay line of master states). The link delivers in order (like TCP or a sequence
  numbered UDP stream that drops late packets): a sample never arrives before an earlier one, so
  a late packet holds back the next ones (head-of-line blocking). The controller gets the newest
  sample that has arrived. Only the master-to-slave direction is delayed; the display force
  command is applied at once.
- ``spike:A``: at random times (after each spike a pause of ``every`` s on average, default 1 s;
  exponential) the hand-force and
  contact-force readings get an added spike of ``A`` newtons in a random direction for
  ``SPIKE_TICKS`` ticks (a sensor glitch: the physics is not pushed).
- ``letgo:D``: the operator lets go of the handle for ``D`` seconds at random times (after each
  episode a pause of ``every`` s on average, default 6 s; exponential): the hand force applied to
  the handle, and the one the sensor reads, are zero.

No episode starts before ``start`` (default 0.5 s) so that a run settles first.

Each :meth:`FaultyDevices.read` returns a :class:`FaultyState`: the :class:`RigState` fields as
the controller receives them, plus ``master_valid``, ``master_age`` (seconds since the last valid
master sample was *taken*, so a delayed link shows its delay; ``inf`` before the first one),
``slave_valid`` and ``faults`` (names of the faults acting on this tick). :attr:`truth` (also
:meth:`FaultyDevices.local`) is the unfaulted state of the same tick (what the master's own
haptic loop measures and the person's hand feels).

Spec strings
------------
``kind:value`` or ``kind:value:every`` (``every`` only for ``stale``, ``spike`` and ``letgo``),
several separated by commas or given as a list, e.g. ``"dropout:0.05,delay:0.05,jitter:0.01"``.
See :func:`parse_faults`; a bad spec raises ``ValueError`` naming it.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from liveteach.sim.rig import RigState

FAULT_KINDS = ("dropout", "nan", "stale", "delay", "jitter", "spike", "letgo")
EPISODIC = ("stale", "spike", "letgo")
SPIKE_TICKS = 3  #: duration of one force spike, ticks
#: allowed value range per kind (inclusive) and its unit, for the parser's messages
_RANGES = {"dropout": (0.0, 0.999, "probability per tick"), "nan": (0.0, 0.999,
                                                                      "probability per tick"),
           "stale": (0.0, 10.0, "s"), "delay": (0.0, 1.0, "s"), "jitter": (0.0, 1.0, "s"),
           "spike": (0.0, 1000.0, "N"), "letgo": (0.0, 60.0, "s")}


@dataclass(frozen=True)
class FaultConfig:
    """Intensities of every fault kind (0 = off); see the module docstring.

    Attributes
    ----------
    dropout, nan : float
        Probability per tick that a sample is lost / arrives as NaN.
    stale, stale_every : float
        Duration of one stale-master episode and the mean pause from the end of one episode to
        the start of the next, s.
    delay, jitter : float
        Constant master-to-slave delay and the upper end of its uniform jitter, s.
    spike, spike_every : float
        Spike amplitude (N) and the mean pause from the end of one spike to the start of the
        next (s).
    letgo, letgo_every : float
        Duration of one let-go episode and the mean pause from the end of one episode to the
        start of the next, s.
    start : float
        No episode (stale, spike, let-go) starts before this time, s.
    """

    dropout: float = 0.0
    nan: float = 0.0
    stale: float = 0.0
    stale_every: float = 2.0
    delay: float = 0.0
    jitter: float = 0.0
    spike: float = 0.0
    spike_every: float = 1.0
    letgo: float = 0.0
    letgo_every: float = 6.0
    start: float = 0.5

    @property
    def active(self) -> tuple[str, ...]:
        """Names of the kinds switched on."""
        return tuple(k for k in FAULT_KINDS if getattr(self, k) > 0)

    def describe(self) -> str:
        """The config as a spec string (``parse_faults`` reads it back)."""
        out = []
        for k in self.active:
            s = f"{k}:{_number(getattr(self, k))}"
            if k in EPISODIC:
                s += f":{_number(getattr(self, k + '_every'))}"
            out.append(s)
        return ",".join(out)


def _number(v: float) -> str:
    """The shortest text that reads back as ``v`` exactly (``2`` for 2.0, as ``:g`` writes it)."""
    r = repr(float(v))
    return r[:-2] if r.endswith(".0") else r


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def parse_fault(spec: str) -> dict:
    """Parse one ``kind:value[:every]`` spec into FaultConfig fields.

    Parameters
    ----------
    spec : str
        E.g. ``"dropout:0.05"``, ``"stale:0.2"``, ``"letgo:1.5:10"``.

    Returns
    -------
    dict of FaultConfig field -> float.

    Raises
    ------
    ValueError
        Naming the spec: unknown kind, missing or non-numeric value, value out of range, an
        ``every`` on a kind without episodes, or a non-positive ``every``.
    """
    if not isinstance(spec, str):
        raise ValueError(f"fault spec must be a string like 'dropout:0.05', got {spec!r}")
    parts = [p.strip() for p in spec.strip().split(":")]
    kind = parts[0].lower()
    if len(parts) == 1 and _is_number(kind):  # "stale:0,2": a decimal comma split the spec
        raise ValueError(f"fault spec {spec!r} is a number, not a kind: write decimals with a "
                         f"point (stale:0.2) and separate specs with commas "
                         f"(dropout:0.05,nan:0.01)")
    if kind not in FAULT_KINDS:
        raise ValueError(f"fault spec {spec!r}: unknown kind {parts[0]!r}; expected one of "
                         f"{', '.join(FAULT_KINDS)}")
    n_max = 3 if kind in EPISODIC else 2
    if len(parts) < 2 or not parts[1]:
        raise ValueError(f"fault spec {spec!r}: missing value, write {kind}:VALUE")
    if len(parts) > n_max:
        extra = "kind:value:every" if kind in EPISODIC else "kind:value"
        raise ValueError(f"fault spec {spec!r}: too many fields, expected {extra}")
    try:
        vals = [float(p) for p in parts[1:]]
    except ValueError:
        raise ValueError(f"fault spec {spec!r}: value must be a number") from None
    lo, hi, unit = _RANGES[kind]
    v = vals[0]
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"fault spec {spec!r}: {kind} must lie in [{lo:g}, {hi:g}] ({unit}), "
                         f"got {v:g}")
    out = {kind: v}
    if len(vals) == 2:
        e = vals[1]
        if not (math.isfinite(e) and e > 0):
            raise ValueError(f"fault spec {spec!r}: the mean gap between episodes ('every') must "
                             f"be > 0 s, got {e:g}")
        out[kind + "_every"] = e
    return out


def parse_faults(specs) -> FaultConfig:
    """A :class:`FaultConfig` from spec strings.

    Parameters
    ----------
    specs : str, sequence of str, FaultConfig or None
        Comma-separated specs or a list of them (each ``kind:value[:every]``); ``None`` or ``""``
        for no faults.

    Returns
    -------
    FaultConfig

    Raises
    ------
    ValueError
        A bad spec (see :func:`parse_fault`) or a kind given twice.
    """
    if isinstance(specs, FaultConfig):
        return specs
    if specs is None:
        return FaultConfig()
    if isinstance(specs, str):
        specs = [specs]
    items = []
    for s in specs:
        if not isinstance(s, str):
            raise ValueError(f"fault spec must be a string like 'dropout:0.05', got {s!r}")
        items += [p.strip() for p in s.split(",") if p.strip()]
    kw: dict = {}
    for s in items:
        d = parse_fault(s)
        kind = next(iter(d))
        if kind in kw:
            raise ValueError(f"fault spec {s!r}: {kind} is given twice")
        kw.update(d)
    return FaultConfig(**kw)


@dataclass(frozen=True)
class FaultyState(RigState):
    """A :class:`RigState` as the controller receives it under faults.

    Attributes
    ----------
    master_valid, master_age, slave_valid : as :class:`RigState` (over the faulty link)
    faults : frozenset of str
        Fault kinds acting on this tick (``"dropout"``, ``"nan"``, ``"stale"``, ``"delay"``,
        ``"spike"``, ``"letgo"``).
    master_hand_forces, master_velocities : array, shape (m, 3)
        Hand force (N) and handle velocity (m/s) of every valid master sample that arrived this
        tick, oldest first (``m = 0`` when none did; a jittery link delivers bursts). The
        reading above is the last of them. An energy monitor should take every one, so that its
        counter advances per master sample, not per tick that happened to receive one.
    """

    faults: frozenset = field(default_factory=frozenset)
    master_hand_forces: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    master_velocities: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))

    def master_samples(self):
        """The master samples that arrived this tick (none, one or a burst), oldest first."""
        return zip(self.master_hand_forces, self.master_velocities)


@dataclass
class _Episodes:
    """Random episodes of one kind: fixed duration, each followed by an exponential pause (mean
    ``every``) before the next starts."""

    duration: float
    every: float
    next_start: float
    until: float = -math.inf

    def active(self, t: float, rng: np.random.Generator, log: list, kind: str) -> bool:
        if t >= self.next_start:
            self.until = t + self.duration
            log.append((kind, t, self.until))
            self.next_start = self.until + rng.exponential(self.every)
        return t < self.until


class FaultyDevices:
    """Fault-injecting wrapper around a teleoperation device (see the module docstring).

    Parameters
    ----------
    inner : SimulatedTeleop
        The device (:class:`liveteach.sim.rig.SimulatedRig`): ``read``, ``command``, ``step``;
        ``apply_hand_force(f)`` for the let-go fault (the simulated operator's hand) and
        ``set_cap``, passed on. Every other attribute is delegated to it (``time``, ...).
    faults : FaultConfig, str or sequence of str
        What to inject (see :func:`parse_faults`).
    rng : numpy.random.Generator or int, optional
        Seed or generator of every random draw (default seed 0).
    dt : float
        Control period, s (1 ms).

    Attributes
    ----------
    config : FaultConfig
    episodes : list of (kind, t_start, t_end)
        Every stale, spike and let-go episode started so far (s).
    counts : dict kind -> int
        Samples each per-sample fault (dropout, nan) hit, master and slave samples counted
        separately.
    """

    def __init__(self, inner, faults=None, rng=None, dt: float = 1e-3):
        self.inner = inner
        self.config = parse_faults(faults)
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(
            0 if rng is None else rng)
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        self.dt = float(dt)
        self.episodes: list = []
        self._reset_link(float(inner.read().t))

    # ------------------------------------------------------------------ state
    def _reset_link(self, t0: float) -> None:
        c = self.config
        start = max(t0, c.start)
        r = self.rng
        self._stale = _Episodes(c.stale, c.stale_every, start + r.exponential(c.stale_every)) \
            if c.stale > 0 else None
        self._spike = _Episodes(SPIKE_TICKS * self.dt - 1e-9, c.spike_every,
                                start + r.exponential(c.spike_every)) if c.spike > 0 else None
        self._letgo = _Episodes(c.letgo, c.letgo_every, start + r.exponential(c.letgo_every)) \
            if c.letgo > 0 else None
        self._spike_dir = (np.zeros(3), np.zeros(3))
        self._spike_t = -math.inf
        self._link: deque = deque()  # (t_sent, t_arrival, pos, vel, hand, corrupt)
        self._last_arrival = -math.inf
        self._master = None  # last delivered (pos, vel, hand)
        self._master_t = -math.inf  # time the last valid sample was taken
        self._slave = None  # last slave sample (pos, vel, contact)
        self._cache_t = None
        self._cache: FaultyState | None = None
        self.truth: RigState | None = None
        self.counts = {"dropout": 0, "nan": 0}

    def _now(self) -> float:
        # the time of this tick's read (apply_hand_force comes after it); a read if none yet
        return self._cache_t if self._cache_t is not None else float(self.inner.read().t)

    # ------------------------------------------------------------------ device interface
    def read(self) -> FaultyState:
        """The state as the controller receives it this tick (the same object if called again
        before :meth:`step`)."""
        st = self.inner.read()
        t = float(st.t)
        if self._cache_t == t and self._cache is not None:
            return self._cache
        c, rng = self.config, self.rng
        u = rng.random(6)  # fixed number of draws per tick: runs reproducible across configs
        active = set()
        if self._letgo is not None and self._letgo.active(t, rng, self.episodes, "letgo"):
            active.add("letgo")
            st = replace(st, hand_force=np.zeros(3))
        self.truth = st
        # ---- master side: send this tick's sample over the link
        stale = self._stale is not None and self._stale.active(t, rng, self.episodes, "stale")
        if stale:
            active.add("stale")
        elif u[0] >= c.dropout:
            corrupt = u[1] < c.nan
            arrival = max(self._last_arrival, t + c.delay + c.jitter * u[2])
            self._last_arrival = arrival
            self._link.append((t, arrival, st.master_pos, st.master_vel, st.hand_force, corrupt))
        else:
            active.add("dropout")
            self.counts["dropout"] += 1
        if c.delay > 0 or c.jitter > 0:
            active.add("delay")
        # ---- slave side: every sample that arrived; the newest valid one is the reading
        link = self._link
        got, corrupt_seen = [], False
        while link and link[0][1] <= t + 1e-12:
            item = link.popleft()
            if item[5]:
                corrupt_seen = True
            else:
                got.append(item)
        nan3 = np.full(3, np.nan)
        if corrupt_seen:
            active.add("nan")
            self.counts["nan"] += 1
        if got:
            newest = got[-1]
            self._master = newest[2:5]
            self._master_t = newest[0]
            mpos, mvel, hand = (a.copy() for a in self._master)
            m_valid = True
            batch = (np.array([g[4] for g in got]), np.array([g[3] for g in got]))
        else:
            m_valid = False
            batch = (np.empty((0, 3)), np.empty((0, 3)))
            if self._master is None or corrupt_seen:
                mpos, mvel, hand = nan3, nan3.copy(), nan3.copy()
            else:
                mpos, mvel, hand = (a.copy() for a in self._master)
        # ---- slave sensor (no link)
        s_valid = True
        if u[3] < c.dropout and self._slave is not None:
            active.add("dropout")
            self.counts["dropout"] += 1
            spos, svel, fc = (a.copy() for a in self._slave)
            s_valid = False
        elif u[4] < c.nan:
            active.add("nan")
            self.counts["nan"] += 1
            spos, svel, fc = nan3.copy(), nan3.copy(), nan3.copy()
            s_valid = False
        else:
            self._slave = (st.slave_pos, st.slave_vel, st.contact_force)
            spos, svel, fc = st.slave_pos.copy(), st.slave_vel.copy(), st.contact_force.copy()
        # ---- force spikes in the readings
        spiking = self._spike is not None and self._spike.active(t, rng, self.episodes, "spike")
        if spiking:
            if self._spike_t != self._spike.until:
                self._spike_t = self._spike.until
                d = rng.standard_normal((2, 3))
                d /= np.linalg.norm(d, axis=1, keepdims=True)
                self._spike_dir = (c.spike * d[0], c.spike * d[1])
            active.add("spike")
            hand = hand + self._spike_dir[0]
            fc = fc + self._spike_dir[1]
        if spiking and len(batch[0]):
            batch = (batch[0] + self._spike_dir[0], batch[1])
        out = FaultyState(t, mpos, mvel, hand, spos, svel, fc, m_valid, t - self._master_t,
                          s_valid, frozenset(active), batch[0], batch[1])
        self._cache_t, self._cache = t, out
        return out

    def local(self) -> RigState:
        """This tick's state as the devices measure it before the link (:attr:`truth`: the
        inner device's reading, the hand force zero while the person has let go)."""
        if self.truth is None:  # before the first read
            self.read()
        return self.truth

    def command(self, v_slave, f_master) -> None:
        """Slave velocity command (m/s, (3,)) and master display force (N, (3,)), passed on."""
        self.inner.command(v_slave, f_master)

    def apply_hand_force(self, f_hand) -> None:
        """The operator's hand force (N, (3,)); zero while the operator has let go."""
        if self._letgo is not None and self._letgo.active(self._now(), self.rng,
                                                          self.episodes, "letgo"):
            f_hand = np.zeros(3)
        self.inner.apply_hand_force(f_hand)

    def set_cap(self, hole: int, on: bool = True) -> None:
        """Block or open a hole of the inner device (no fault acts on the world's events)."""
        self.inner.set_cap(hole, on)

    def step(self) -> None:
        """Advance the inner device by one control period."""
        self.inner.step()

    def reset(self, *args, **kwargs) -> None:
        """Reset the inner device and the link (episodes re-drawn from the new time)."""
        self.inner.reset(*args, **kwargs)
        self._reset_link(float(self.inner.read().t))

    def __getattr__(self, name):
        # only called for attributes not found here: delegate to the device
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)


__all__ = ["FAULT_KINDS", "FaultConfig", "FaultyDevices", "FaultyState", "parse_fault",
           "parse_faults", "SPIKE_TICKS"]
