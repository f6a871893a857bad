"""The simulated human operator of the peg-in-hole rig.

The operator is a human model, not a replay of the answer:

- **Hand.** It holds the master handle through a hand impedance,
  ``F = clip(K (x_h - x_m) + B (v_h - v_m) + tremor, +-F_max)``, where ``x_h`` is where the hand
  "wants" the handle (the equilibrium its muscles set), ``K``/``B`` switch between a compliant
  grip (yielding) and a stiff one (pushing), and the tremor is low-pass filtered (10 Hz) Gaussian
  noise. ``F_max`` is the force the person is willing to apply.
- **Perception.** It sees the slave through a camera with a delay (``vision_delay``), and feels
  the handle (its motion and the force displayed on it) with a shorter haptic delay. It reacts
  to what it perceives after a reaction time; it notices a cap ``cap_reaction`` seconds after the
  cap is put on.
- **Intention: the task as it currently is.** The operator knows the task (insert the peg in every
  open hole, clockwise) and which holes it has seen blocked. It does not replay a trajectory of
  the answer: while supervising it yields to the agent and only acts on a conflict with the
  task, the slave over a hole it knows is blocked. While it expects the agent to insert there
  (it saw it do so; and always when it knows the agent does not learn) it pushes as soon as the
  slave has arrived over that hole; once it has corrected the agent there and expects it to
  have learned, it only watches and pushes if it perceives the agent heading down (felt through
  the handle with coupling, seen without). A push drives the handle so that the slave rises
  ``raise_height`` above the transit height and stays there, correcting from delayed vision
  (feed-forward from the handle, plus an integral of the seen error).
- **Handing back.** The person hands back once the agent has moved on from the blocked hole:
  with coupling it feels the handle being carried sideways (the agent alone drives x and z, and
  the coupling makes the handle follow), without coupling it must see the slave move away. With
  coupling it then lets go: it lifts the handle a few millimetres (``release_lift``, over
  ``release_time``) and relaxes. The agent pulls the slave back to its reference through the
  coupling and the compliant hand brakes that pull, which is negative power and returns the
  authority. Merely relaxing is not enough when the agent already does what the person intends
  (its learned reference runs where the person holds the slave, e.g. over a second blocked hole
  right after the first): there is then no motion to yield to, and the energy monitor would
  leave the authority with the person. The lift makes the agent show its intention (its
  position feedback pulls the slave back) and the person feels it take the handle over.
  Without coupling there is no pull to feel: it tries to give the handle back by the only means
  the energy monitor understands, brief pushes braked slowly (negative power while braking),
  alternating in direction, until it sees the slave back near the transit height on its own:
  a jerk has moved the handle and the slave did not follow it (a slave merely held near the
  transit height by the person's own hand says nothing about who has it; a jerk against the end
  of the master's workspace moves nothing, and the person then jerks from where the handle is).
  These are the "abrupt jerks and oscillations" the seed's subjects report.
- **Demonstration.** :func:`demonstrate` is the single original teleoperated demonstration: pure
  teleoperation (slave velocity = master velocity, the slave's contact force displayed), one
  cycle, the hand tracking the person's own plan of the task with human timing (each segment's
  duration jittered) and spatial noise (heights and depths vary hole to hole), corrected from
  delayed vision.

Coordinates are the rig's (:mod:`liveteach.sim.rig`): y vertical, plate top at y = 0.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass, field, replace

import numpy as np

from liveteach.numerics.phase import min_jerk
from liveteach.sim.rig import HOLE_CENTERS, RigState, TIMESTEP, check_hole

#: nominal durations (s) of one hole's slot: hover, descend, dwell, ascend, transit to the next
NOMINAL_SEGMENTS = (0.9, 0.85, 0.9, 0.85, 1.2)
#: ticks of tremor noise :class:`SimulatedOperator` draws at once (3 normals a tick)
NOISE_BLOCK = 1024


@dataclass(frozen=True)
class TaskPlan:
    """The task as the person understands it: where the holes are and how to visit them.

    Parameters
    ----------
    transit_height : float
        Peg-tip height above the plate top while moving between holes, m.
    depth : float
        Insertion depth below the plate top, m (the holes are 15 mm deep).
    segments : tuple of 5 float
        Durations (s) of hover, descend, dwell, ascend and transit in one hole's slot; the cycle
        lasts four slots, starting with the hover above hole 1.
    arc : float
        Extra height (m) at the middle of each transit: a person lifts the peg in an arc when
        moving between holes.
    """

    transit_height: float = 0.015
    depth: float = 0.011
    segments: tuple = NOMINAL_SEGMENTS
    arc: float = 0.008

    def __post_init__(self):
        if len(self.segments) != 5 or any(not (np.isfinite(s) and s > 0) for s in self.segments):
            raise ValueError(f"segments must be 5 durations > 0 (s), got {self.segments!r}")
        if not 0 < self.depth < 0.015:
            raise ValueError(f"depth must be in (0, 15 mm) (hole depth), got {self.depth!r} m")
        if not self.transit_height > 0.004:
            raise ValueError(f"transit_height must be > 4 mm (cap height), got "
                             f"{self.transit_height!r} m")

    @property
    def period(self) -> float:
        """Nominal duration of one cycle, s."""
        return 4.0 * float(sum(self.segments))

    def scaled(self, factor: float) -> "TaskPlan":
        """The same plan with every duration multiplied by ``factor`` (> 0)."""
        if not (np.isfinite(factor) and factor > 0):
            raise ValueError(f"factor must be finite and > 0, got {factor!r}")
        return replace(self, segments=tuple(factor * s for s in self.segments))

    def waypoints(self, rng: np.random.Generator | None = None, timing_jitter: float = 0.0,
                  height_jitter: float = 0.0):
        """Piecewise minimum-jerk segments of one cycle (a person's rendition if jittered).

        Parameters
        ----------
        rng : Generator, optional
            Needed when a jitter is > 0.
        timing_jitter : float
            Relative standard deviation of each segment's duration.
        height_jitter : float
            Standard deviation (m) of each hover height and insertion depth.

        Returns
        -------
        list of (t0, duration, p0 (3,), p1 (3,), arc) covering [0, period), and the period (s).
        """
        segs, t, = [], 0.0
        h = self.transit_height
        for k in range(4):
            cx, cz = HOLE_CENTERS[k]
            nx, nz = HOLE_CENTERS[(k + 1) % 4]
            durs = np.array(self.segments, dtype=float)
            if timing_jitter > 0:
                durs = durs * np.clip(1.0 + timing_jitter * rng.standard_normal(5), 0.6, 1.4)
            hj = (lambda: height_jitter * rng.standard_normal()) if height_jitter > 0 else (
                lambda: 0.0)
            top = np.array([cx, h + hj() if k else h, cz])
            bottom = np.array([cx, -self.depth + hj(), cz])
            nxt = np.array([nx, h + (hj() if k < 3 else 0.0), nz])
            pts = [top, top, bottom, bottom, top, nxt]
            for j in range(5):
                arc = 0.0
                if j == 4:
                    arc = self.arc + (hj() if height_jitter > 0 else 0.0)
                segs.append((t, float(durs[j]), pts[j], pts[j + 1], arc))
                t += float(durs[j])
        return segs, t


class PlanTrajectory:
    """Evaluate a list of minimum-jerk segments (from :meth:`TaskPlan.waypoints`) at a time.

    Parameters
    ----------
    segments : list of (t0, duration, p0, p1, arc)
    period : float
        Cycle duration, s; times wrap around it.
    """

    def __init__(self, segments, period: float):
        self.segments = segments
        self.period = float(period)
        # per segment, as Python floats: t0, duration, p0, p1 - p0 (3 each), arc
        self._segs = [(float(t0), float(d), [float(v) for v in p0],
                       [float(b) - float(a) for a, b in zip(p0, p1)], float(arc))
                      for t0, d, p0, p1, arc in segments]
        self._starts = [f[0] for f in self._segs]

    def __call__(self, t: float):
        """Position (3,) in m and velocity (3,) in m/s at time ``t`` (s)."""
        pos, vel = self.floats(t)
        return np.array(pos), np.array(vel)

    def floats(self, t: float) -> tuple[list, list]:
        """:meth:`__call__` as two lists of 3 floats (every tick of a demonstration: the same
        operations, on floats)."""
        tau = t % self.period
        i = bisect.bisect_right(self._starts, tau) - 1  # numpy's searchsorted, side="right"
        t0, d, p0, dp, arc = self._segs[max(i, 0)]
        u = min(max((tau - t0) / d, 0.0), 1.0)
        f, df = min_jerk(u)
        r = df / d
        pos = [p0[0] + dp[0] * f, p0[1] + dp[1] * f, p0[2] + dp[2] * f]
        vel = [dp[0] * r, dp[1] * r, dp[2] * r]
        if arc:
            # smooth bump in y, zero velocity at both ends, ``arc`` at mid-segment
            pos[1] += arc * 16.0 * u * u * (1 - u) ** 2
            vel[1] += arc * 32.0 * u * (1 - u) * (1 - 2 * u) / d
        return pos, vel


@dataclass(frozen=True)
class OperatorParams:
    """One person's characteristics (SI units). :meth:`sample` draws a plausible person.

    Attributes
    ----------
    push_stiffness, push_damping : float
        Hand impedance while pushing or teleoperating, N/m and N s/m.
    yield_stiffness, yield_damping : float
        Compliant grip while yielding, N/m and N s/m. The default is a pure damper: a relaxed
        hand led by the handle only dissipates (a spring toward a lagging position would store
        energy and give it back when the motion reverses, which the energy monitor would read
        as the person pushing). 4 N s/m is about the coupling's damping at full operator
        authority, which maximises the power the monitor sees while the person yields.
    yield_lag : float
        Time constant (s) with which a yielding hand follows the handle.
    force_limit : float
        Largest hand force the person applies, N.
    tremor : float
        Standard deviation of the hand-force tremor, N.
    vision_delay, haptic_delay : float
        Perception delays, s (camera stream; handle).
    reaction_time : float
        Time from a perceived cue to the start of the response, s (1.5x for visual-only cues).
    cap_reaction : float
        Time from a cap being put on to the person knowing the hole is blocked, s.
    vision_gain : float
        Integral gain (1/s) of the correction from the seen slave error (3x while pushing
        without coupling: with nothing felt, the person corrects harder from the image).
    raise_height : float
        How far above the transit height the person lifts the slave over a blocked hole, m.
    conflict_height : float
        Height above the plate (m) below which the perceived agent motion must head, over a
        blocked hole, before a watching person intervenes (the cap is 3 mm high; the person
        tolerates small dips). Without coupling the person judges from the image alone, which has
        no depth: it needs the slave to head 1.5x as far below the transit height.
    departure : float
        How far (m) the agent must have carried the slave (or, felt, the handle) sideways away
        from the blocked hole before the person judges the agent has moved on and hands back.
    release_lift, release_time : float
        With coupling, handing back: the person lifts the handle by ``release_lift`` (m, away from
        the plate: safe over any hole) in ``release_time`` (s, minimum jerk) and then lets go.
        With the slave ~3.5 mm off the agent's reference, the agent's position feedback saturates
        (25 mm/s) and its pull, braked by the relaxed hand, absorbs ~0.6 mW, above the energy
        monitor's outflow deadband even at the operator's full authority.
    """

    push_stiffness: float = 600.0
    push_damping: float = 10.0
    yield_stiffness: float = 0.0
    yield_damping: float = 4.0
    yield_lag: float = 0.15
    force_limit: float = 6.0
    tremor: float = 0.015
    vision_delay: float = 0.10
    haptic_delay: float = 0.05
    reaction_time: float = 0.15
    cap_reaction: float = 0.5
    vision_gain: float = 3.0
    raise_height: float = 0.006
    conflict_height: float = 0.008
    departure: float = 0.015
    release_lift: float = 0.004
    release_time: float = 0.1

    @classmethod
    def sample(cls, rng: np.random.Generator) -> "OperatorParams":
        """A person drawn around the defaults (each parameter within +-25 %, sd 12 %)."""
        base = cls()
        kw = {}
        for name in base.__dataclass_fields__:
            v = getattr(base, name)
            kw[name] = float(v * np.clip(1.0 + 0.12 * rng.standard_normal(), 0.75, 1.25))
        return cls(**kw)


@dataclass
class OperatorLog:
    """What the operator did (appended by :class:`SimulatedOperator`).

    Attributes
    ----------
    interventions : list of [t_start, t_end, hole, kind]
        Each push the person decided on; ``kind`` is ``"anticipated"`` (it expected the agent to
        insert into the blocked hole) or ``"reactive"`` (it perceived the agent going down).
    """

    interventions: list = field(default_factory=list)


#: hole centres (x, z) as Python floats, for the per-tick geometry of :func:`_lateral2`
_HOLE_XZ = [(float(x), float(z)) for x, z in HOLE_CENTERS]


def _floats(v) -> list:
    """A vector (array or sequence) as a list of Python floats."""
    return v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]


def tremor_filter(tremor: float, dt: float) -> tuple[float, float]:
    """The hand's tremor as a 10 Hz low-pass of Gaussian noise: ``r <- a r + b n`` per axis and
    tick, ``n`` standard normal, ``b`` keeping the variance at ``tremor**2`` (N). Returns
    ``(a, b)`` as Python floats (numpy scalars are slow in the per-tick float arithmetic)."""
    a = np.exp(-2 * np.pi * 10.0 * dt)
    return float(a), float(np.sqrt(1 - a * a) * tremor)


def _lateral2(pos, hole) -> float:
    """Squared horizontal (x, z) distance of ``pos`` (3 floats, m) from the centre of ``hole``."""
    cx, cz = _HOLE_XZ[hole - 1]
    return (pos[0] - cx) ** 2 + (pos[2] - cz) ** 2


class SimulatedOperator:
    """A person supervising the agent through the master handle.

    Parameters
    ----------
    params : OperatorParams
    coupling : bool
        Whether the master displays the kinesthetic coupling (the person then feels the agent).
    rng : Generator
        Noise source (tremor), this person's own: the tremor's normals are drawn from it in
        blocks of :data:`NOISE_BLOCK` ticks (the same numbers, in the same order, as three per
        tick; the generator is then ahead of the ticks run).
    plan : TaskPlan
        The person's knowledge of the task (transit height).
    learning_expected : bool
        Whether the person knows the agent learns from corrections. Over a hole it knows is
        blocked it anticipates an insertion (pushes as soon as the slave has arrived) while it
        expects one; after correcting the agent there it expects the agent to have learned and
        only watches on the next visit (pushing if it perceives the agent going down). Without
        learning it anticipates on every visit.
    dad_axes : sequence of bool
        Axes on which the person may take authority (only y by default).
    dt : float
        Control period, s.

    Notes
    -----
    Call :meth:`act` once per tick with the rig state and the force displayed on the master; it
    returns the hand force to apply. :meth:`cap_placed` tells the world's events to the person's
    eyes (the person knows after ``cap_reaction``).
    """

    SUPERVISE, PUSH, JERKS, RELEASE = "supervise", "push", "jerks", "release"

    def __init__(self, params: OperatorParams, coupling: bool, rng: np.random.Generator,
                 plan: TaskPlan | None = None, learning_expected: bool = True,
                 dad_axes=(False, True, False), dt: float = TIMESTEP):
        self.p = params
        self.coupling = bool(coupling)
        self.rng = rng
        self.plan = plan or TaskPlan()
        self.learning_expected = bool(learning_expected)
        self.dad = np.array([bool(a) for a in dad_axes])
        self.dt = float(dt)
        nv = max(1, int(round(params.vision_delay / dt)))
        nh = max(1, int(round(params.haptic_delay / dt)))
        # ring buffers of (position, velocity) pairs, each a list of 3 floats (m, m/s): the
        # person's perception runs every tick on 3-vectors, where floats cost less than numpy
        self._vis = [None] * nv  # seen slave
        self._hap = [None] * nh  # felt handle
        self._k = 0
        self._primed = False
        self._cap_events: list[tuple[float, int]] = []
        self.known_blocked: set[int] = set()
        self._expect_insert = {h: True for h in range(1, 5)}
        self._done_hole = None
        self.mode = self.SUPERVISE
        self._xh = None  # where the hand wants the handle, list of 3 floats (m)
        self._tremor = [0.0, 0.0, 0.0]  # N
        self._noise: list = []  # the tremor's next normals (3 a tick), drawn in blocks
        self._noise_i = 0
        self._cue_since = None
        self._t_mode = 0.0
        self._push = None
        self._hb_pos = None
        self.log = OperatorLog()
        self._tremor_a, self._tremor_b = tremor_filter(params.tremor, dt)

    # ------------------------------------------------------------------ perception
    def cap_placed(self, hole: int, t: float) -> None:
        """A cap was put on ``hole`` at time ``t`` (s); the person will know after cap_reaction."""
        self._cap_events.append((float(t) + self.p.cap_reaction, check_hole(hole)))

    def _perceive(self, st: RigState, xm: list, vm: list):
        """Seen slave position and velocity and felt handle position and velocity, each a list
        of 3 floats, as the delays let the person perceive them this tick (``xm``, ``vm``: the
        handle now)."""
        k = self._k
        vis, hap = self._vis, self._hap
        now_seen = (_floats(st.slave_pos), _floats(st.slave_vel))
        now_felt = (xm, vm)
        if not self._primed:
            vis[:] = [now_seen] * len(vis)
            hap[:] = [now_felt] * len(hap)
            self._primed = True
        iv, ih = k % len(vis), k % len(hap)
        seen, felt = vis[iv], hap[ih]  # oldest entries = delayed
        vis[iv], hap[ih] = now_seen, now_felt
        self._k = k + 1
        if self._cap_events:
            for tk, hole in list(self._cap_events):
                if st.t >= tk:
                    self.known_blocked.add(hole)
                    self._cap_events.remove((tk, hole))
        return seen[0], seen[1], felt[0], felt[1]

    def knowledge(self) -> dict:
        """What the person knows, for a session to record (and :meth:`restore` after a resume):
        ``known_blocked``, the holes it knows are blocked, and ``expects_learned``, the blocked
        holes it corrected and now expects the agent to avoid (it only watches there)."""
        return {"known_blocked": sorted(self.known_blocked),
                "expects_learned": sorted(h for h, e in self._expect_insert.items() if not e)}

    def restore(self, knowledge) -> None:
        """Take back what the person knew at the end of an earlier run (:meth:`knowledge`); the
        expectation that the agent learned only if this person knows the agent learns."""
        self.known_blocked |= {check_hole(h) for h in knowledge.get("known_blocked", ())}
        if self.learning_expected:
            for h in knowledge.get("expects_learned", ()):
                self._expect_insert[check_hole(h)] = False

    def _near_blocked(self, pos, radius=0.006):
        for h in self.known_blocked:
            if _lateral2(pos, h) < radius * radius:
                return h
        return None

    def _cue(self, present: bool, t: float, delay: float) -> bool:
        """True once a cue has been present continuously for the reaction ``delay``."""
        if not present:
            self._cue_since = None
            return False
        if self._cue_since is None:
            self._cue_since = t
        return t - self._cue_since >= delay

    # ------------------------------------------------------------------ acting
    def act(self, st: RigState, f_display=None) -> np.ndarray:
        """Hand force on the handle for this tick.

        Parameters
        ----------
        st : RigState
            The rig now (the person perceives it through its delays).
        f_display : array, shape (3,), optional
            Force the master displays this tick, N (felt through the handle's motion, which the
            simulation already contains; accepted for the interface of a richer hand model).

        Returns
        -------
        array, shape (3,), N.
        """
        # per-axis arithmetic on floats (x, z: the yielding hand; y: the mode's law), the same
        # operations as on (3,) arrays
        p, dt, t = self.p, self.dt, st.t
        xm, vm = _floats(st.master_pos), _floats(st.master_vel)
        seen_pos, seen_vel, felt_pos, felt_vel = self._perceive(st, xm, vm)
        if self._xh is None:
            self._xh = list(xm)
        # a yielding hand follows the handle with a lag
        c = dt / p.yield_lag
        h0, h1, h2 = self._xh
        x0, x1, x2 = xm
        h0, h1, h2 = h0 + (x0 - h0) * c, h1 + (x1 - h1) * c, h2 + (x2 - h2) * c
        self._xh = xh = [h0, h1, h2]
        k_yield, b_yield = p.yield_stiffness, p.yield_damping
        ky, by, ty, tvy = k_yield, b_yield, xh[1], 0.0  # the y axis' stiffness, damping, target
        y = 1
        if self.dad[y]:
            slow = 1.0 if self.coupling else 1.5  # visual-only cues take longer
            if self.mode == self.SUPERVISE:
                if self._done_hole is not None and _lateral2(seen_pos, self._done_hole) > 0.015 ** 2:
                    self._done_hole = None
                hole = self._near_blocked(seen_pos)
                cue, kind = False, None
                if hole is not None and hole != self._done_hole:
                    if self._expect_insert[hole]:
                        cue, kind = seen_vel[0] ** 2 + seen_vel[2] ** 2 < 0.005 ** 2, "anticipated"
                    else:
                        v_pred = felt_vel[y] if self.coupling else seen_vel[y]
                        h_t = self.plan.transit_height
                        cue = (seen_pos[y] + 0.2 * v_pred
                               < h_t - (h_t - p.conflict_height) * slow)
                        kind = "reactive"
                if self._cue(cue, t, p.reaction_time * slow):
                    self._start_push(t, xm, seen_pos, felt_pos, hole, kind)
            elif self.mode == self.PUSH:
                ty, tvy = self._push_target(t, seen_pos)
                ky, by = p.push_stiffness, p.push_damping
                xh[y] = xm[y]
                if self._cue(self._departed(seen_pos, felt_pos), t, p.reaction_time * slow):
                    self._end_push(t, xm)
            elif self.mode == self.RELEASE:
                # lift a little, then let go (see the module docstring, "Handing back")
                tr = p.release_time
                f, df = min_jerk((t - self._t_mode) / tr)
                ty, tvy = self._hb_pos + p.release_lift * f, p.release_lift * df / tr
                ky, by = p.push_stiffness, p.push_damping
                xh[y] = xm[y]
                if t - self._t_mode >= tr:
                    self.mode = self.SUPERVISE
                    self._xh = list(xm)
            elif self.mode == self.JERKS:
                # no coupling to yield to: brief pushes braked slowly, alternating in direction
                # (negative power while braking), until the slave is seen back near the transit
                # height on its own
                period, vj = 0.25, 0.08  # s per jerk; peak handle speed, m/s
                stroke = vj * (0.02 + 0.12) / 2  # handle travel of one jerk (5.6 mm)
                if self._hb_pos is None:
                    self._hb_pos = float(xm[y])
                    # the last jerk's start: its index, the seen slave y and the felt handle y
                    self._jerk = [0, float(seen_pos[y]), float(felt_pos[y])]
                j = int((t - self._t_mode) / period)
                on_its_own = False
                if j > self._jerk[0]:  # a jerk (push, brake, pause) has ended: judge it
                    d = 1.0 if self._jerk[0] % 2 == 0 else -1.0
                    dh = d * (felt_pos[y] - self._jerk[2])  # how far the handle went
                    ds = d * (seen_pos[y] - self._jerk[1])  # how far the slave followed it
                    # "on its own": the handle moved (not against an end stop) and the slave did
                    # not follow it; a slave that is merely where the person holds it says
                    # nothing about who has it
                    on_its_own = dh > 0.5 * stroke and ds < 0.5 * dh
                    if dh <= 0.5 * stroke:  # felt the end stop: stop pressing, jerk from here
                        self._hb_pos = float(xm[y])
                    self._jerk = [j, float(seen_pos[y]), float(felt_pos[y])]
                ph = (t - self._t_mode) % (2 * period)
                sign = 1.0 if ph < period else -1.0
                ph = ph % period
                if ph < 0.02:
                    v = vj * ph / 0.02
                elif ph < 0.14:
                    v = vj * (1.0 - (ph - 0.02) / 0.12)
                else:
                    v = 0.0
                self._hb_pos += sign * v * dt
                ty, tvy = self._hb_pos, sign * v
                ky, by = p.push_stiffness, p.push_damping
                xh[y] = xm[y]
                back = abs(seen_pos[y] - self.plan.transit_height) < p.raise_height / 3
                if (on_its_own and back) or t - self._t_mode > 3.0:
                    self.mode = self.SUPERVISE
                    self._xh = list(xm)
        i = self._noise_i
        noise = self._noise
        if i + 3 > len(noise):
            noise = self._noise = self.rng.standard_normal(3 * NOISE_BLOCK).tolist()
            i = 0
        self._noise_i = i + 3
        a, b = self._tremor_a, self._tremor_b
        r0, r1, r2 = self._tremor
        r0, r1, r2 = a * r0 + b * noise[i], a * r1 + b * noise[i + 1], a * r2 + b * noise[i + 2]
        self._tremor = [r0, r1, r2]
        lim = p.force_limit
        v0, v1, v2 = vm
        f0 = k_yield * (h0 - x0) + b_yield * (0.0 - v0) + r0
        f1 = ky * (ty - x1) + by * (tvy - v1) + r1
        f2 = k_yield * (h2 - x2) + b_yield * (0.0 - v2) + r2
        # clipped to +-lim (NaN stays NaN, as with np.minimum(np.maximum(f, -lim), lim))
        return np.array([-lim if f0 < -lim else lim if f0 > lim else f0,
                         -lim if f1 < -lim else lim if f1 > lim else f1,
                         -lim if f2 < -lim else lim if f2 > lim else f2])

    def _start_push(self, t, xm, seen_pos, felt_pos, hole, kind):
        self.mode = self.PUSH
        self._t_mode = t
        self._cue_since = None
        self._push = dict(hole=hole, anchor_m=float(xm[1]), start=float(seen_pos[1]), c=0.0,
                          felt0=(float(felt_pos[0]), float(felt_pos[2])))
        self.log.interventions.append([t, None, hole, kind])

    def _push_target(self, t, seen_pos):
        p, s = self.p, self._push
        goal = self.plan.transit_height + p.raise_height
        f, df = min_jerk((t - self._t_mode) / 0.4)
        want = s["start"] + (goal - s["start"]) * f
        want_seen = s["start"] + (goal - s["start"]) * min_jerk(
            (t - p.vision_delay - self._t_mode) / 0.4)[0]
        # without the haptic channel the person corrects harder from what it sees
        gain = p.vision_gain * (1.0 if self.coupling else 3.0)
        s["c"] = float(min(max(s["c"] + gain * (want_seen - seen_pos[1]) * self.dt, -0.03), 0.03))
        return s["anchor_m"] + (want - s["start"]) + s["c"], (goal - s["start"]) * df / 0.4

    def _departed(self, seen_pos, felt_pos) -> bool:
        """Has the agent moved on from the blocked hole (felt with coupling, else seen)?"""
        d2 = self.p.departure ** 2
        if self.coupling:
            x0, z0 = self._push["felt0"]
            return (felt_pos[0] - x0) ** 2 + (felt_pos[2] - z0) ** 2 > d2
        return _lateral2(seen_pos, self._push["hole"]) > d2

    def _end_push(self, t, xm):
        hole = self._push["hole"]
        self.log.interventions[-1][1] = t
        self._done_hole = hole
        self._expect_insert[hole] = not self.learning_expected
        self._t_mode = t
        self._cue_since = None
        self.mode = self.RELEASE if self.coupling else self.JERKS
        self._hb_pos = float(xm[1]) if self.coupling else None


def demonstrate(rig, plan: TaskPlan, params: OperatorParams, rng: np.random.Generator,
                timing_jitter: float = 0.06, height_jitter: float = 0.0007, log=None):
    """The single original teleoperated demonstration: pure teleoperation, one cycle.

    The slave follows the master's velocity (``V_sd = V_op``), the master displays the slave's
    contact force; the person's hand tracks its own rendition of the task (durations and heights
    jittered) through the push impedance, from feed-forward on the handle plus an integral of the
    error it sees in the delayed camera image.

    Parameters
    ----------
    rig : SimulatedRig
        Reset by this function to the start of the task (peg above hole 1 at transit height).
    plan : TaskPlan
    params : OperatorParams
    rng : Generator
    timing_jitter, height_jitter : float
        See :meth:`TaskPlan.waypoints`.
    log : liveteach.storage.session.SessionLog, optional
        Records the demonstration as it is taken (signals ``t``, ``slave``: each tick's rig time
        and peg tip, the values returned below before ``t`` is shifted to start at 0), between
        a ``"demonstration_start"`` event (``period_s``, ``samples`` planned) and a
        ``"demonstration_end"`` event, flushed at the end; the caller closes it. Recording
        draws nothing from ``rng``: the demonstration is the same with or without it.

    Returns
    -------
    t : array, shape (N,)
        Time since the start, s (N = demonstration duration / 1 ms).
    slave_pos : array, shape (N, 3)
        Peg tip positions, m.
    period : float
        Duration of the demonstrated cycle, s.
    """
    segs, period = plan.waypoints(rng, timing_jitter, height_jitter)
    traj = PlanTrajectory(segs, period)
    start, _ = traj(0.0)
    # the person holds the handle where the slave's start maps (task centre -> workspace centre)
    rig.reset(slave_start=start, master_start=start)
    n = int(round(period / TIMESTEP))
    nv = max(1, int(round(params.vision_delay / TIMESTEP)))
    seen = [start.tolist()] * nv  # the delayed camera image (a ring of 3-float lists)
    st = rig.read()
    anchor = (st.master_pos - start).tolist()
    c0 = c1 = c2 = 0.0  # the integral of the seen error, m
    r0 = r1 = r2 = 0.0  # the tremor, N
    a, b = tremor_filter(params.tremor, TIMESTEP)
    # the same numbers as three normals a tick, drawn at once (the generator ends where it would)
    noise = rng.standard_normal(3 * n).tolist()
    ts = np.empty(n)
    xs = np.empty((n, 3))
    gain, delay, dt = params.vision_gain, params.vision_delay, TIMESTEP
    K, B, lim = params.push_stiffness, params.push_damping, params.force_limit
    if log is not None:
        log.event("demonstration_start", None, period_s=float(period), samples=n)
    # per axis on floats: the same operations, in the same order, as on (3,) arrays
    for k in range(n):
        st = rig.read()
        t = st.t
        ts[k], xs[k] = t, st.slave_pos
        if log is not None:
            log.append(t, st.slave_pos)
        want, vwant = traj.floats(t)
        want_seen, _ = traj.floats(max(t - delay, 0.0))
        i = k % nv
        d0, d1, d2 = seen[i]
        seen[i] = st.slave_pos.tolist()
        c0, c1, c2 = (c0 + gain * (want_seen[0] - d0) * dt, c1 + gain * (want_seen[1] - d1) * dt,
                      c2 + gain * (want_seen[2] - d2) * dt)
        c0 = -0.02 if c0 < -0.02 else 0.02 if c0 > 0.02 else c0  # np.clip (NaN stays NaN)
        c1 = -0.02 if c1 < -0.02 else 0.02 if c1 > 0.02 else c1
        c2 = -0.02 if c2 < -0.02 else 0.02 if c2 > 0.02 else c2
        j = 3 * k
        r0, r1, r2 = a * r0 + b * noise[j], a * r1 + b * noise[j + 1], a * r2 + b * noise[j + 2]
        x0, x1, x2 = st.master_pos.tolist()
        v0, v1, v2 = st.master_vel.tolist()
        f0 = K * (anchor[0] + want[0] + c0 - x0) + B * (vwant[0] - v0) + r0
        f1 = K * (anchor[1] + want[1] + c1 - x1) + B * (vwant[1] - v1) + r1
        f2 = K * (anchor[2] + want[2] + c2 - x2) + B * (vwant[2] - v2) + r2
        rig.apply_hand_force(np.array((-lim if f0 < -lim else lim if f0 > lim else f0,
                                       -lim if f1 < -lim else lim if f1 > lim else f1,
                                       -lim if f2 < -lim else lim if f2 > lim else f2)))
        rig.command(st.master_vel, st.contact_force)
        rig.step()
    if log is not None:
        log.event("demonstration_end", None, period_s=float(period), samples=n)
        log.flush()
    return ts - ts[0], xs, period
