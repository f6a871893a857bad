"""The teleoperation paper's experiment end to end: rhythmic peg-in-hole with online correction.

1. **Demonstration.** The simulated operator performs one teleoperated cycle of the original task
   (four holes, clockwise) on the MuJoCo rig; the slave's peg-tip positions are recorded at 1 kHz.
2. **Fit.** One GMM per degree of freedom over (phase, position), rhythmic phase
   ``s = 2 pi t / T`` with ``T`` the demonstration's duration, ``N_COMPONENTS`` (20) components
   each.
3. **Supervised execution.** The agent replays the models (GMR); DAD on the vertical axis y only
   (the insertion direction, as the seed's y), the other axes are the agent's alone; kinesthetic
   coupling on the master (unless switched off). Cycle 1 runs the original task; the caps go on
   right after the agent's last insertion of cycle 1 (``cap_margin`` after the agent's reference
   is back near the transit height after hole 4); in cycle 2 the operator corrects the agent over
   the blocked holes; later cycles show what the agent learned. While the operator's dominance
   on y exceeds the threshold, (phase, slave y) fill mini batches of ``batch_size`` points, each
   learned with one ``partial_update`` and swapped in at a tick boundary; when the dominance
   falls back to the threshold a partial buffer of at least ``10 x n_components`` points is
   learned as a smaller batch (``FLUSH_ON_RELEASE``, an extension of the seed's fixed batches,
   needed with two blocked holes).
4. **Workload.** The seed's three conditions, ``shared_teleoperation`` (DAD and coupling, no
   learning), ``incremental_no_coupling`` and ``incremental_coupling``, each run by several seeded
   simulated operators (each a person drawn by :meth:`OperatorParams.sample`) on the modified
   task (caps on from the start) for ``workload_cycles`` cycles from the original model; measured:
   the operator's positive mechanical work on the handle, the time its dominance exceeds the
   learning threshold (0.7 in the seed, the line Fig. 4 draws), the peak hand force and the
   number of its interventions (pushes it decided on). These physical measures replace the
   seed's NASA-TLX questionnaire.

5. **Session and safety.** The supervised execution is recorded into the output folder while it
   runs (:class:`liveteach.storage.session.SessionRecorder`: every model version with its parent, the
   Fig. 4 signals, updates, faults, refused batches, flushed every second), so ``liveteach
   history``, ``revert`` and ``resume`` work on it. Every tick goes through the safety layer
   (:mod:`liveteach.control.safety`); with faults injected (``faults=``) the controller reads the devices
   through :class:`liveteach.sim.faults.FaultyDevices`, and an unusable master link stops the run
   safely (``summary["stopped"]``).

Choices where the seed is silent are documented where they are made: the rig
(:mod:`liveteach.sim.rig`), the person (:mod:`liveteach.sim.operator`), the control laws
(:mod:`liveteach.control.authority`; here ``n_max = 1.5``, a 0.5 mW inflow and a 0.3 mW outflow power
deadband, see ``N_MAX``, ``POWER_DEADBAND`` and ``OUTFLOW_DEADBAND``), the agent
(:class:`liveteach.control.agent.GMRAgent`, ``k_p = 10 1/s`` saturated at 25 mm/s).
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from liveteach.storage import files as lio
from liveteach.control.authority import DynamicAuthority
from liveteach.control.coupling import KinestheticCoupling
from liveteach.models.gmm import GMM
from liveteach.learning.learner_thread import ThreadedLearner
from liveteach.runtime.loop import ControlLoop, RealClock, SimClock
from liveteach.storage.session import DEMO_SIGNALS, SessionLog, SessionRecorder, prepare_output_folder, write_config
from liveteach.control.safety import DEFAULT_TIMEOUT, HoldLast, LinkMonitor, MasterWatchdog, SafeCommand, limit_force
from liveteach.sim.faults import FaultyDevices, parse_faults
from liveteach.control.agent import GMRAgent
from liveteach.learning.learner import OnlineLearner, check_learning_params, contiguous_arcs, in_arcs
from liveteach.sim.operator import OperatorParams, SimulatedOperator, TaskPlan, demonstrate
from liveteach.scenarios.criteria import LOCALITY_MAX_MARGIN_RAD
from liveteach.sim.rig import HOLE_CENTERS, MASTER_MAX_FORCE, SLAVE_WORKSPACE, SLAVE_Y_RANGE, TIMESTEP, SimulatedRig, check_hole
from liveteach.numerics.validation import check_int

AXES = "xyz"
DAD_AXIS = 1  #: y, vertical: the insertion direction
#: components per axis: 20 rather than the "typical" 15, because four insertions make about
#: twenty segments (hover, descend, dwell, ascend, transit per hole) and with fewer components the
#: GMR of a partially updated model extrapolates component slopes into the gaps left by
#: components the batch pulled in phase (the locality with each: ``docs/decisions.md``)
N_COMPONENTS = 20
#: EM stops when the mean log-likelihood per sample changes by less than this (x and z are
#: step-like and creep for hundreds of iterations at 1e-5 without visibly changing the GMR)
FIT_TOL = 1e-4
#: Power (W) at or below which the energy monitor counts no change. A hand resting on a still
#: handle injects tremor power of order 1e-5 to 2e-4 W whose sign is biased positive (the device
#: and the coupling damp the tremor); deliberate pushes are ~1e-2 W and a hand yielding to the
#: coupling's pull ~1e-3 W. 0.5 mW separates them.
POWER_DEADBAND = 5e-4
#: Power (W) at or below which an *outflow* (F V < 0) counts as no change. Lower than the inflow
#: deadband because the two failure modes differ: a hand holding the slave against the agent's
#: drag is pushed back slowly, about -0.1 mW, which must not read as yielding; a relaxed hand
#: yielding to the agent's pull at the operator's full authority absorbs only up to ~0.6 mW
#: (pull ``K_c (1 - gamma) v_fb_max`` ~ 0.1 N), which must read as yielding. 0.3 mW lies between
#: the two (what 0.1 and 0.5 mW did in this scenario: ``docs/decisions.md``).
#: Negative tremor power on a still handle only pushes a counter that is already at -n_max.
OUTFLOW_DEADBAND = 3e-4
#: counter clamp (see liveteach.control.authority): gamma in [0.138, 0.862]
N_MAX = 1.5
#: runs of recorded ticks closer than this (s) belong to one intervention (one modified region)
MERGE_GAP_S = 0.5
#: Learn the partial buffer when the dominance falls back to the threshold (see
#: :class:`liveteach.learning.learner.OnlineLearner`; an extension of the seed's fixed batches): with
#: fixed batches the tail of a correction waits for the next correction's batch (which then
#: mixes two holes), and the last correction's tail is never learned, so with two blocked holes
#: the agent can still head into a blocked hole in the last cycle (how often:
#: ``docs/decisions.md``).
FLUSH_ON_RELEASE = True
#: after a safe stop the command is zero; the run goes on this many ticks so the slave comes to
#: rest (its velocity loop lags the command by ~10 ms) before it ends
SETTLE_TICKS = 200
CONTROL_RADIUS_MM = 2.0  #: lateral distance from a hole centre that counts as "at the hole"
CONDITIONS = ("shared_teleoperation", "incremental_no_coupling", "incremental_coupling")


class Progress:
    """A one-line progress bar on stderr (silent when ``enabled`` is False)."""

    def __init__(self, total: int, enabled: bool = True, stream=None):
        self.total = max(int(total), 1)
        self.done = 0
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self._last = -1
        self.label = ""

    def advance(self, n: int, label: str | None = None) -> None:
        """Add ``n`` units of work; redraw when the percentage changes."""
        self.done += n
        if label is not None:
            self.label = label
        pct = int(100 * self.done / self.total)
        if self.enabled and pct != self._last:
            self._last = pct
            bar = "#" * (pct // 4) + "." * (25 - pct // 4)
            self.stream.write(f"\r[{bar}] {min(pct, 100):3d}% {self.label:<40s}")
            self.stream.flush()

    def close(self) -> None:
        """End the line."""
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def parse_blocked(blocked) -> tuple[int, ...]:
    """Blocked holes from a comma-separated string or a sequence; ``ValueError`` on bad holes."""
    if isinstance(blocked, str):
        items = [b.strip() for b in blocked.split(",") if b.strip()]
        try:
            blocked = [int(b) for b in items]
        except ValueError:
            raise ValueError(f"blocked must be hole numbers 1-4 separated by commas, got "
                             f"{','.join(items)!r}") from None
    elif isinstance(blocked, (int, np.integer)):
        blocked = [blocked]
    out = tuple(sorted({check_hole(b) for b in blocked}))
    if len(out) == 4:
        raise ValueError("blocked: at least one hole must stay open")
    return out


@dataclass
class RunLog:
    """Per-tick record of one supervised run (arrays of length N = ticks).

    Attributes (SI units; positions of the peg tip and of the handle mapped into slave
    coordinates by its start offset)
    """

    t: np.ndarray
    phase: np.ndarray
    gamma: np.ndarray  #: (N, 3)
    master: np.ndarray  #: (N, 3) handle position + (slave start - master start)
    slave: np.ndarray  #: (N, 3)
    ref: np.ndarray  #: (N, 3) agent reference
    hand: np.ndarray  #: (N, 3) hand force
    master_vel: np.ndarray  #: (N, 3)
    display: np.ndarray  #: (N, 3)
    contact: np.ndarray  #: (N, 3)
    period: float
    learner: OnlineLearner | None = None
    operator: SimulatedOperator | None = None
    cap_time: float | None = None
    wall_s: float = 0.0
    extra: dict = field(default_factory=dict)

    def cycle_mask(self, c: int) -> np.ndarray:
        """Ticks of cycle ``c`` (0-based)."""
        return (self.t >= c * self.period - 1e-9) & (self.t < (c + 1) * self.period - 1e-9)


def record_demonstration(seed: int, plan: TaskPlan, log=None):
    """The operator's single teleoperated demonstration; see :func:`demonstrate` (``log``: a
    :class:`liveteach.storage.session.SessionLog` that records it as it is taken)."""
    rng = np.random.default_rng([seed, 1])
    rig = SimulatedRig()
    return demonstrate(rig, plan, OperatorParams(), rng, log=log)


def fit_models(t, X, period, n_components=N_COMPONENTS, tol: float = FIT_TOL):
    """One GMM per DOF over (phase, position), standard EM, ``tol`` on the mean log-likelihood.

    Returns
    -------
    models : list of GMM (x, y, z)
    info : list of dict per axis with ``fit_s`` (wall) and ``em_iterations``
    """
    s = np.mod(2 * np.pi * np.asarray(t) / period, 2 * np.pi)
    models, info = [], []
    for d in range(X.shape[1]):
        t0 = time.perf_counter()
        g = GMM(n_components, periodic={0: 2 * np.pi}, tol=tol).fit(np.column_stack([s, X[:, d]]))
        info.append({"fit_s": time.perf_counter() - t0, "em_iterations": int(g.n_iter_),
                     "converged": bool(g.converged_)})
        models.append(g)
    return models, info


def cap_time_after_last_insertion(agent: GMRAgent, period: float, plan: TaskPlan,
                                  margin: float = 0.1) -> float:
    """Time in cycle 1 just after the agent's last insertion (its reference back near transit)."""
    y = agent.table(DAD_AXIS)
    below = np.flatnonzero(y < 0.0)
    if below.size == 0:
        raise ValueError("the original model never goes below the plate: no insertion to cap after")
    last = below[-1]
    after = np.flatnonzero(y[last:] > plan.transit_height - 0.003)
    j = last + (after[0] if after.size else 0)
    return float(agent.phases[j] / (2 * np.pi) * period + margin)


def supervise(models, period: float, *, cycles: int, blocked=(), cap_time: float | None = 0.0,
              coupling: bool = True, learning: bool = True, batch_size: int = 3000,
              alpha: float = 10.0, threshold: float = 0.7, op_params: OperatorParams | None = None,
              seed: int = 0, plan: TaskPlan | None = None, progress: Progress | None = None,
              label: str = "", flush_on_release: bool | None = None, clock=None,
              threaded: bool = False, faults=None, recorder=None, person=None) -> RunLog:
    """Supervised execution on the rig: agent, DAD, coupling, simulated operator, learner.

    Parameters
    ----------
    models : list of 3 GMM
        The agent's models (x, y, z).
    period : float
        Cycle duration, s.
    cycles : int
    blocked : tuple of int
        Holes the caps block.
    cap_time : float or None
        When the caps go on (s); 0 for blocked from the start (the operator knowing it).
    coupling, learning : bool
    batch_size, alpha, threshold : learner settings
    op_params : OperatorParams
    seed : int
        Seed of the operator's noise.
    flush_on_release : bool, optional
        Learner option (see :class:`OnlineLearner`); default ``FLUSH_ON_RELEASE``.
    clock : liveteach.runtime.loop.SimClock or RealClock, optional
        Simulated time by default; a ``RealClock`` paces every tick (the world's step included)
        on the wall clock.
    threaded : bool
        Learn on a worker thread (:class:`liveteach.learning.learner_thread.ThreadedLearner`), the agent's
        new reference tabulated there too; for real time. The default learns at the tick a batch
        closes, which is deterministic.
    faults : str, list of str or FaultConfig, optional
        Fault injection (:mod:`liveteach.sim.faults`, e.g. ``"dropout:0.05"``): the controller
        then reads the devices through :class:`FaultyDevices`.

    recorder : liveteach.storage.session.SessionRecorder, optional
        Records the run while it goes: every tick's Fig. 4 signals, every swapped-in model as a
        version of the history, fault episodes, refused batches and a safe stop as events, and
        what the simulated person knows (``"person"`` events with
        :meth:`SimulatedOperator.knowledge`, checked every 100 ticks and at the end). The caller
        closes it.
    person : dict, optional
        What the person knew at the end of an earlier run of the session
        (:meth:`SimulatedOperator.restore`; a resume).

    The safety laws (:mod:`liveteach.control.safety`) act on every run, faults or not: the slave is
    commanded through :class:`~liveteach.control.safety.SafeCommand` (stale or missing master data hands
    the authority back to the agent smoothly, watchdog timeout the link's delay and jitter plus
    50 ms; non-finite samples are held and never learned; command and displayed force limited;
    the slave kept in its workspace), and a :class:`~liveteach.control.safety.LinkMonitor` stops the run
    safely (the slave brought to a halt, learning off) when the master link is unusable; the
    reason is in ``extra["stopped"]``. Without faults none of them binds.

    Returns
    -------
    RunLog, with the tick timing (:class:`liveteach.runtime.loop.TickStats`) in ``extra["ticks"]``
    and ``extra["stopped"]`` (None, or ``t_s``, ``halted_t_s`` (command at zero) and ``reason``
    of a safe stop; the run then goes on ``SETTLE_TICKS`` so that the slave comes to rest);
    after a stop its arrays end there.
    """
    plan = plan or TaskPlan()
    op_params = op_params or OperatorParams()
    rng = np.random.default_rng([seed, 2])
    agent = GMRAgent(models)
    r0, _ = agent.reference(0.0)
    rig = SimulatedRig(slave_start=r0, master_start=r0)
    offset = r0 - rig.read().master_pos
    cfg = parse_faults(faults)
    faulty = bool(cfg.active)
    dev = FaultyDevices(rig, cfg, rng=np.random.default_rng([seed, 3])) if faulty else rig
    half_x, half_z = SLAVE_WORKSPACE[0] / 2, SLAVE_WORKSPACE[2] / 2
    # a link with a known delay and jitter delivers data up to delay + jitter old: the timeout
    # counts from there
    safe = SafeCommand(np.array([-half_x, SLAVE_Y_RANGE[0], -half_z]),
                       np.array([half_x, SLAVE_Y_RANGE[1], half_z]),
                       MasterWatchdog(timeout=cfg.delay + cfg.jitter + DEFAULT_TIMEOUT, dt=TIMESTEP))
    monitor = LinkMonitor(dt=TIMESTEP)
    hold_x, hold_fc = HoldLast(r0), HoldLast(np.zeros(3))
    auth = DynamicAuthority(enabled=[i == DAD_AXIS for i in range(3)], dt=TIMESTEP,
                            n_max=N_MAX, power_deadband=POWER_DEADBAND,
                            outflow_deadband=OUTFLOW_DEADBAND)
    coup = KinestheticCoupling(enabled=coupling)
    op = SimulatedOperator(op_params, coupling, rng, plan, learning_expected=learning)
    if person is not None:
        op.restore(person)
    if flush_on_release is None:
        flush_on_release = FLUSH_ON_RELEASE
    learner = None
    if learning and threaded:
        learner = ThreadedLearner({DAD_AXIS: models[DAD_AXIS]}, batch_size, alpha, threshold,
                                  dt=TIMESTEP, prepare=lambda axis, m: agent.tabulate(m),
                                  flush_on_release=flush_on_release)
    elif learning:
        learner = OnlineLearner({DAD_AXIS: models[DAD_AXIS]}, batch_size, alpha, threshold,
                                flush_on_release=flush_on_release)
    prepared = getattr(learner, "prepared", {})
    rate = 2 * np.pi / period
    n = int(round(cycles * period / TIMESTEP))
    L = {k: np.empty((n, 3)) for k in ("gamma", "master", "slave", "ref", "hand", "mvel",
                                       "display", "contact")}
    ts, ph = np.empty(n), np.empty(n)
    caps_pending = bool(blocked) and cap_time is not None
    if caps_pending and cap_time <= 0:
        for h in blocked:
            rig.set_cap(h)
            op.cap_placed(h, -op_params.cap_reaction)
        caps_pending = False
    fmax = MASTER_MAX_FORCE
    chunk = max(n // 50, 1)
    stop_tick = halt_tick = None
    episodes = getattr(dev, "episodes", [])
    seen = [0, 0, None]  # fault episodes, refused batches, person's knowledge sent to the recorder
    wall0 = time.perf_counter()

    def tick(k):
        nonlocal caps_pending, stop_tick, halt_tick
        st = dev.read()
        t = st.t
        if learner is not None:  # a finished update is swapped in at the start of a tick
            for v in learner.poll(t):
                agent.set_model(v.axis, v.model, prepared.get(v.axis))
                if recorder is not None:
                    recorder.version(v.model, v.axis, phase_range=v.phase_range,
                                     n_points=v.n_points, alpha=alpha, t=t)
        if caps_pending and t >= cap_time:
            for h in blocked:
                dev.set_cap(h)
                op.cap_placed(h, t)
            caps_pending = False
        s = (rate * t) % (2 * np.pi)
        if faulty:  # what the controller receives over the faulty link, and the real handle
            truth, age, ok, s_ok = dev.truth, st.master_age, st.master_valid, st.slave_valid
            # DAD counts every valid master sample that arrived (a jittery link delivers
            # bursts) and nothing else
            for f_s, v_s in zip(st.master_hand_forces, st.master_velocities):
                auth.update(f_s, v_s)
        else:
            truth, age, ok, s_ok = st, 0.0, True, True
            auth.update(st.hand_force, st.master_vel)
        x_s = hold_x(st.slave_pos)
        v_a, ref = agent.velocity(s, rate, x_s)
        v_cmd = safe(auth.gamma, st.master_vel, v_a, x_s, age, ok)
        gamma = safe.gamma
        reason = monitor.update(safe.watchdog.stale)
        if reason is not None:
            safe.stop(reason)
            stop_tick = k
            if recorder is not None:
                recorder.event("stop", t, reason=reason)
        # the coupling's damping runs in the master's own haptic loop, on its local velocity: fed
        # with the link's delayed velocity it is a delayed damper, which shakes the handle
        # (an example: docs/decisions.md)
        f_m = limit_force(np.minimum(np.maximum(
            coup(gamma, v_a, truth.master_vel, hold_fc(st.contact_force)), -fmax), fmax))
        dev.command(v_cmd, f_m)
        f_h = op.act(truth, f_m)  # the person feels the real handle, not the faulty reading
        dev.apply_hand_force(f_h)
        dev.step()
        if learner is not None and safe.clear and s_ok:
            learner.offer(t, s, x_s, gamma)
        record(k, t, s, gamma, truth, ref, f_h, f_m)
        if recorder is not None:
            recorder.tick(t, s, gamma, truth.master_pos + offset, truth.slave_pos, ref, f_h)
            if len(episodes) > seen[0]:
                for kind, a, b in episodes[seen[0]:]:
                    recorder.event("fault", t, fault=kind, t_start=a, t_end=b)
                seen[0] = len(episodes)
            if k % 100 == 0:
                report_refused(t)
                report_person(t)
        if safe.stopped:  # command at zero: let the slave settle, then end the run
            if halt_tick is None:
                halt_tick = k
            if k - halt_tick >= SETTLE_TICKS:
                return False

    def report_refused(t):
        """Refused batches (sync learner) and failed updates (threaded) not yet in the log."""
        if learner is None:
            return
        refused = list(getattr(learner, "rejections", [])) + list(getattr(learner, "errors", []))
        for r in refused[seen[1]:]:
            recorder.event("rejection", t, reason=getattr(r, "reason", None) or
                           getattr(r, "error", ""))
        seen[1] = len(refused)

    def report_person(t):
        """What the person knows, logged when it changed (a resume restores the last one)."""
        known = op.knowledge()
        if known != seen[2]:
            recorder.event("person", t, **known)
            seen[2] = known

    def record(k, t, s, gamma, st, ref, f_h, f_m):
        """Log tick k (``st``: the devices' true state) and advance the progress bar."""
        ts[k], ph[k] = t, s
        L["gamma"][k], L["master"][k], L["slave"][k], L["ref"][k] = gamma, st.master_pos, \
            st.slave_pos, ref
        L["hand"][k], L["mvel"][k], L["display"][k], L["contact"][k] = f_h, st.master_vel, f_m, \
            st.contact_force
        if progress is not None and (k + 1) % chunk == 0:
            progress.advance(chunk, label)

    watch = list(learner.workers.values()) if threaded and learner is not None else []
    clock = clock if clock is not None else SimClock(TIMESTEP)
    idle = recorder.idle if recorder is not None and not recorder.log.auto_flush else None
    stats = ControlLoop(clock, watch=watch).run(n, tick, idle=idle)
    if threaded and learner is not None:
        learner.drain()
        learner.close()
    if recorder is not None:
        report_refused(None)
        report_person(float(ts[len(stats.compute_s) - 1]) if len(stats.compute_s) else 0.0)
    ran = len(stats.compute_s)
    if progress is not None:
        progress.advance(n - (ran // chunk) * chunk, label)
    stopped = None
    if safe.stop_reason is not None:
        stopped = {"t_s": float(ts[stop_tick]),
                   "halted_t_s": float(ts[halt_tick if halt_tick is not None else ran - 1]),
                   "reason": safe.stop_reason}
    cut = slice(0, ran)
    return RunLog(ts[cut], ph[cut], L["gamma"][cut], L["master"][cut] + offset, L["slave"][cut],
                  L["ref"][cut], L["hand"][cut], L["mvel"][cut], L["display"][cut],
                  L["contact"][cut], period, learner, op, cap_time if blocked else None,
                  time.perf_counter() - wall0,
                  extra={"ticks": stats, "stopped": stopped,
                         "fault_episodes": list(getattr(dev, "episodes", [])),
                         "fault_config": cfg.describe() if faulty else None})


# ---------------------------------------------------------------------- measures
def measure_run(log: RunLog, agent0: GMRAgent, blocked, threshold: float) -> dict:
    """The experiment's measures of one supervised run with learning.

    Parameters
    ----------
    log : RunLog
        With its learner and operator; may end early (a safe stop).
    agent0 : GMRAgent
        The agent of the original models.
    blocked : tuple of int
    threshold : float

    Returns
    -------
    dict with

    - ``holes``: per hole ``depth_first_cycle_mm`` and ``depth_last_cycle_mm`` (how far the
      executed reference went into the hole in the first and in the last cycle that ran,
      see :func:`hole_depths_mm`) and ``depth_final_model_mm`` (the same for the reference of
      the final models over one whole cycle: what the robot does from now on);
    - ``modified_phase_ranges``: the phase arcs of every run of ticks with the operator's
      dominance above the threshold;
    - ``locality_rms_mm``: RMS difference of the y reference between the original and the final
      model outside those ranges, over the phase grid (``locality_rms_margin_rad``: 0, the
      ranges as recorded);
    - ``locality_max_mm``: the largest ``|y_final - y_original|`` on the grid outside those
      ranges widened by ``locality_max_margin_rad`` (``criteria.LOCALITY_MAX_MARGIN_RAD``) on
      each side; ``locality_edge_max_mm``: the same outside the ranges as recorded (the join
      at the arcs' edges, a diagnostic);
    - ``locality_outside_interventions_mm``: the same outside the phase arcs of the simulated
      person's interventions (from the decision to push to letting go). Under faults that cut
      a correction short (a stale link hands the authority back mid-push) the model also moves
      in the rest of the region the person was correcting; the first measure counts that, this
      one does not. Without faults the two differ little;
    - ``dominance_max`` per cycle that ran, ``updates``, ``cycles_run``, ``stopped`` (the
      run's safe stop or None).

    :func:`liveteach.scenarios.criteria.judge` judges this dict as it judges a summary.
    """
    cycles = max(int(np.ceil(log.t[-1] / log.period - 1e-9)), 1)
    d_first = hole_depths_mm(log.ref[log.cycle_mask(0)])
    d_last = hole_depths_mm(log.ref[log.cycle_mask(cycles - 1)])
    grid = agent0.phases
    y0 = agent0.table(DAD_AXIS)
    y1 = GMRAgent([log.learner.models[DAD_AXIS]]).table(0)
    final_ref = np.column_stack([agent0.table(i) if i != DAD_AXIS else y1 for i in range(3)])
    d_final = hole_depths_mm(final_ref)
    holes = [{"hole": h + 1, "blocked": (h + 1) in blocked, "depth_first_cycle_mm": d_first[h],
              "depth_last_cycle_mm": d_last[h], "depth_final_model_mm": d_final[h]}
             for h in range(4)]
    rec = log.gamma[:, DAD_AXIS] > threshold
    # one intervention is one region even if the dominance dips under the threshold for a moment
    arcs = contiguous_arcs(log.phase[rec], log.t[rec], gap=MERGE_GAP_S)

    change = np.abs(y1 - y0) * 1000

    def outside(a, margin=0.0):
        """Grid points outside the arcs ``a`` widened by ``margin`` rad on each side."""
        return ~in_arcs(grid, [(lo - margin, hi + margin) for lo, hi in a]) if a else \
            np.ones(grid.shape, bool)

    def rms_outside(a):
        out = outside(a)
        return float(np.sqrt(np.mean(change[out] ** 2))) if out.any() else None

    def max_outside(a, margin=0.0):
        out = outside(a, margin)
        return float(change[out].max()) if out.any() else None

    pushing = np.zeros(len(log.t), dtype=bool)
    for t0, t1, *_ in log.operator.log.interventions:
        pushing |= (log.t >= t0) & (log.t <= (log.t[-1] if t1 is None else t1))
    person = contiguous_arcs(log.phase[pushing], log.t[pushing], gap=MERGE_GAP_S)
    return {"holes": holes, "modified_phase_ranges": arcs, "locality_rms_mm": rms_outside(arcs),
            "locality_rms_margin_rad": 0.0,
            "locality_max_mm": max_outside(arcs, LOCALITY_MAX_MARGIN_RAD),
            "locality_max_margin_rad": LOCALITY_MAX_MARGIN_RAD,
            "locality_edge_max_mm": max_outside(arcs),
            "intervention_phase_ranges": person,
            "locality_outside_interventions_mm": rms_outside(arcs + person),
            "dominance_max": [float(log.gamma[log.cycle_mask(c), DAD_AXIS].max())
                              for c in range(cycles)],
            "updates": len(log.learner.updates(DAD_AXIS)), "cycles_run": cycles,
            "stopped": log.extra.get("stopped")}


def hole_depths_mm(ref: np.ndarray) -> list[float | None]:
    """How far the reference goes below the plate top at each hole (mm, + = into the hole).

    Parameters
    ----------
    ref : array, shape (N, 3)
        Reference positions over the ticks considered, m.

    Returns
    -------
    list of 4 floats (None where the reference never comes within 2 mm of the hole centre).
    """
    out = []
    r2 = (CONTROL_RADIUS_MM / 1000) ** 2
    for cx, cz in HOLE_CENTERS:
        m = (ref[:, 0] - cx) ** 2 + (ref[:, 2] - cz) ** 2 < r2
        out.append(float(-ref[m, 1].min() * 1000) if m.any() else None)
    return out


def workload_measures(log: RunLog, blocked=(), threshold: float = 0.7) -> dict:
    """The operator's effort in one run, and how often the peg hit a cap.

    Parameters
    ----------
    log : RunLog
    blocked : tuple of int
        The capped holes.
    threshold : float
        Dominance above which the operator counts as in control: the run's learning threshold
        (the one Fig. 4 draws and above which its samples are learned), 0.7 in the seed.

    Returns
    -------
    dict with ``operator_work_J`` (sum over ticks of the positive part of the hand's power on the
    handle, ``F . v``, times dT), ``time_in_control_s`` (time with y dominance > ``threshold``),
    ``time_in_control_threshold`` (that threshold), ``peak_force_N`` (largest hand-force norm),
    ``interventions`` (pushes the person decided on) and ``cap_contact_s`` (time the peg pressed
    on a cap with more than 0.5 N: task errors).
    """
    power = np.sum(log.hand * log.master_vel, axis=1)
    on_cap = np.zeros(len(log.t), dtype=bool)
    for h in blocked:
        cx, cz = HOLE_CENTERS[h - 1]
        near = (log.slave[:, 0] - cx) ** 2 + (log.slave[:, 2] - cz) ** 2 < 0.009 ** 2
        on_cap |= near & (np.linalg.norm(log.contact, axis=1) > 0.5)
    return {"operator_work_J": float(np.sum(np.maximum(power, 0.0)) * TIMESTEP),
            "time_in_control_s": float(np.sum(log.gamma[:, DAD_AXIS] > threshold) * TIMESTEP),
            "time_in_control_threshold": float(threshold),
            "peak_force_N": float(np.max(np.linalg.norm(log.hand, axis=1))),
            "interventions": int(len(log.operator.log.interventions)),
            "cap_contact_s": float(np.sum(on_cap) * TIMESTEP)}


def _stats(values) -> dict:
    v = np.asarray(values, dtype=float)
    return {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max()),
            "values": [float(x) for x in v]}


def run_workload(models, period, blocked, *, operators: int, cycles: int, batch_size, alpha,
                 threshold, seed, plan, progress=None) -> dict:
    """The three conditions x ``operators`` seeded persons; mean, min, max of each measure."""
    out = {}
    for cond in CONDITIONS:
        per = []
        for j in range(operators):
            params = OperatorParams.sample(np.random.default_rng([seed, 100 + j]))
            log = supervise(models, period, cycles=cycles, blocked=blocked, cap_time=0.0,
                            coupling=cond != "incremental_no_coupling",
                            learning=cond != "shared_teleoperation", batch_size=batch_size,
                            alpha=alpha, threshold=threshold, op_params=params,
                            seed=seed * 1000 + 100 + j, plan=plan, progress=progress,
                            label=f"workload {cond} #{j + 1}")
            m = workload_measures(log, blocked, threshold)
            m["updates"] = len(log.learner.updates()) if log.learner else 0
            per.append(m)
        out[cond] = {key: _stats([p[key] for p in per]) for key in per[0]}
    return out


# ---------------------------------------------------------------------- the experiment
def run_peg_in_hole(out_dir, *, blocked=(1,), cycles: int = 3, batch_size: int = 3000,
                    alpha: float = 10.0, threshold: float = 0.7, coupling: bool = True,
                    seed: int = 0, workload: bool = True, progress: bool = True,
                    workload_operators: int = 3, workload_cycles: int = 3,
                    time_scale: float = 1.0, figures: bool = True,
                    n_components: int = N_COMPONENTS, realtime: bool = False,
                    faults=None, force: bool = False) -> dict:
    """Run the experiment and write its outputs; returns the summary (also ``summary.json``).

    Parameters
    ----------
    out_dir : path
        Output folder (created): fig3.png, fig4.png, fig5.png, table1.md, models/*.npz,
        summary.json, and the session (:mod:`liveteach.storage.session`): ``session.json`` (written
        before the demonstration, completed after the fit), ``demo/`` (the demonstration,
        recorded as it is taken, flushed every second), ``history.json``, ``models/v*.npz``,
        ``log/``. A folder that already holds a session is refused
        (:class:`liveteach.storage.session.SessionExistsError`) unless ``force``.
    blocked : int, str or sequence of int
        Holes blocked near the end of cycle 1 (1-4, visiting order).
    cycles : int
        Supervised cycles, >= 3 (original, correction, learned).
    batch_size, alpha, threshold :
        Learner settings (3000, 10, 0.7 in the seed).
    coupling : bool
        Kinesthetic coupling in the main run.
    seed : int
    workload : bool
        Run the three-condition workload comparison (fig5.png, ``workload`` in the summary).
    progress : bool
        Progress bar on stderr.
    workload_operators, workload_cycles : int
        Simulated persons per condition and cycles per workload run.
    time_scale : float
        Multiplies the task's durations (1 = the default 20.8 s cycle); shorter runs for tests.
    figures : bool
        Write the PNG figures.
    n_components : int
        Components of each axis's GMM.
    faults : str, list of str or FaultConfig, optional
        Faults injected into the supervised execution (see :func:`supervise`); the
        demonstration and the workload runs stay fault-free.
    realtime : bool
        Pace the supervised execution on the wall clock at 1 kHz (the world stepping inside each
        tick, learning on a worker thread) and add its tick timing to the summary under
        ``realtime``. The demonstration and the workload runs stay in simulated time.
    force : bool
        If ``out_dir`` holds a session, move it aside to ``OUT.old-YYYYmmdd-HHMMSS`` (printed on
        stderr; nothing is deleted) and start in a new empty folder.

    Returns
    -------
    dict, the summary. ``holes[i].depth_*_cycle_mm``: how far the agent's reference (its model,
    not the slave) goes below the plate top within 2 mm (laterally) of the hole centre during the
    first/last cycle, positive into the hole. ``locality_rms_mm``: RMS over the phase grid of the
    difference between the original and the final y reference outside the modified phase ranges,
    which are the phase arcs of every run of ticks with the operator's dominance above the
    threshold (``modified_phase_ranges``); ``locality_max_mm`` and the other measures: see
    :func:`measure_run`; :func:`liveteach.scenarios.criteria.judge` judges the summary.
    """
    blocked = parse_blocked(blocked)
    check_int("cycles", cycles, min=3, note="original, correction, learned")
    check_learning_params(batch_size, alpha, threshold, n_components)
    check_int("workload_operators", workload_operators, min=1)
    check_int("workload_cycles", workload_cycles, min=1)
    fault_cfg = parse_faults(faults)  # a bad spec fails before anything is written
    plan = TaskPlan().scaled(time_scale)
    out = Path(out_dir)
    moved = prepare_output_folder(out, force)  # refuses a session unless force: moved aside
    if moved is not None:
        print(f"liveteach: moved the earlier session in {out} to {moved}", file=sys.stderr)
    wall0 = time.perf_counter()
    # the settings go first, so that a run killed during the demonstration or the fit leaves a
    # session (its demonstration so far); period and cap time follow once they are known
    config = {"scenario": "peg-in-hole", "blocked": list(blocked), "cycles": cycles,
              "batch_size": batch_size, "alpha": alpha, "threshold": threshold,
              "coupling": coupling, "seed": seed, "n_components": n_components,
              "time_scale": time_scale, "period_s": None, "cap_time_s": None,
              "faults": fault_cfg.describe() if fault_cfg.active else None, "resumes": 0,
              "stage": "demonstration"}
    write_config(out, config)

    demo_ticks = int(round(plan.period * 1.1 / TIMESTEP))
    main_ticks = int(round(cycles * plan.period / TIMESTEP))
    wl_ticks = (len(CONDITIONS) * workload_operators * int(round(
        workload_cycles * plan.period / TIMESTEP))) if workload else 0
    bar = Progress(demo_ticks + main_ticks + wl_ticks, enabled=progress)

    bar.advance(0, "demonstration")
    with SessionLog(out, signals=DEMO_SIGNALS, name="demo") as demo_log:
        t_demo, X_demo, period = record_demonstration(seed, plan, log=demo_log)
    config["period_s"], config["stage"] = period, "fit"
    write_config(out, config)
    bar.advance(demo_ticks, "fitting the original models")
    models, fit_info = fit_models(t_demo, X_demo, period, n_components)
    agent0 = GMRAgent(models)
    cap_t = cap_time_after_last_insertion(agent0, period, plan)
    if cap_t >= period:
        raise ValueError("internal: the last insertion ends too late in the cycle to cap in cycle 1")

    config["cap_time_s"], config["stage"] = cap_t, "supervised execution"
    write_config(out, config)
    recorder = SessionRecorder(out, background=realtime)
    try:
        for i, mod in enumerate(models):
            recorder.original(mod, i, note=f"original {AXES[i]}")
        log = supervise(models, period, cycles=cycles, blocked=blocked, cap_time=cap_t,
                        coupling=coupling, learning=True, batch_size=batch_size, alpha=alpha,
                        threshold=threshold, seed=seed, plan=plan, progress=bar,
                        label="supervised execution (real time)" if realtime else
                        "supervised execution", clock=RealClock(TIMESTEP) if realtime else None,
                        threaded=realtime, faults=fault_cfg if fault_cfg.active else None,
                        recorder=recorder)
    finally:
        recorder.close()
    learner = log.learner
    ups = learner.updates(DAD_AXIS)
    final = learner.models[DAD_AXIS]

    # ---- measures
    meas = measure_run(log, agent0, blocked, threshold)
    holes, arcs, locality = meas["holes"], meas["modified_phase_ranges"], meas["locality_rms_mm"]
    first, last = log.cycle_mask(0), log.cycle_mask(meas["cycles_run"] - 1)
    stopped = log.extra["stopped"]
    y0 = agent0.table(DAD_AXIS)
    ums = [v.update_ms for v in ups]

    # ---- latency: full-demonstration refit vs mini batch (all measured here)
    c2 = log.cycle_mask(1)
    latency = {"full_demo": None}
    if c2.sum() >= 10 * n_components:  # (a run stopped in cycle 1 has no correction cycle)
        X_full = np.column_stack([log.phase[c2], log.slave[c2, DAD_AXIS]])
        t0 = time.perf_counter()
        refit = GMM(n_components, periodic={0: 2 * np.pi}, tol=FIT_TOL).fit(X_full)
        refit_s = time.perf_counter() - t0
        rec_s = float(period if stopped is None else c2.sum() * TIMESTEP)
        latency["full_demo"] = {"total_s": rec_s + float(refit_s),
                                "em_iterations": int(refit.n_iter_), "idle_s": float(refit_s),
                                "recording_s": rec_s}
    if ups:
        u = ups[0]
        rec = float(u.t_closed - u.t_first)
        latency["mini_batch"] = {"total_s": rec + u.update_ms / 1000, "em_iterations": 1,
                                 "idle_s": u.update_ms / 1000, "recording_s": rec}
    else:
        latency["mini_batch"] = None

    wl = None
    if workload:
        wl = run_workload(models, period, blocked, operators=workload_operators,
                          cycles=workload_cycles, batch_size=batch_size, alpha=alpha,
                          threshold=threshold, seed=seed, plan=plan, progress=bar)
    bar.advance(bar.total - bar.done, "done")
    bar.close()

    # ---- files
    mdir = out / "models"
    for i, m in enumerate(models):
        m.save(mdir / f"original_{AXES[i]}.npz")
    for v in ups:
        v.model.save(mdir / f"{AXES[v.axis]}_update_{v.version:02d}.npz")
    final.save(mdir / f"final_{AXES[DAD_AXIS]}.npz")
    if latency["full_demo"] is not None:
        refit.save(mdir / f"full_demo_refit_{AXES[DAD_AXIS]}.npz")
    lio.atomic_write_text(out / "table1.md", table1_markdown(latency, batch_size))

    wl_cycles = len(CONDITIONS) * workload_operators * workload_cycles if workload else 0
    sim_s = float(period * (1.1 + wl_cycles) + len(log.t) * TIMESTEP)
    summary = {
        "config": {"blocked": list(blocked), "cycles": cycles, "batch_size": batch_size,
                   "alpha": alpha, "threshold": threshold, "coupling": coupling, "seed": seed,
                   "n_components": n_components, "period_s": period, "dad_axis": "y",
                   "cap_time_s": cap_t, "power_deadband_W": POWER_DEADBAND,
                   "outflow_deadband_W": OUTFLOW_DEADBAND, "flush_on_release": FLUSH_ON_RELEASE,
                   "workload_operators": workload_operators if workload else 0,
                   "workload_cycles": workload_cycles if workload else 0,
                   "faults": log.extra["fault_config"]},
        "fault_episodes": [list(e) for e in log.extra["fault_episodes"]],
        "demonstration": {"duration_s": period, "samples": int(len(t_demo)),
                          "fit": {AXES[i]: fit_info[i] for i in range(3)}},
        "stopped": stopped,
        "cycles_run": meas["cycles_run"],
        "holes": holes,
        "locality_rms_mm": locality,
        **{k: meas[k] for k in ("locality_rms_margin_rad", "locality_max_mm",
                                "locality_max_margin_rad", "locality_edge_max_mm")},
        "locality_outside_interventions_mm": meas["locality_outside_interventions_mm"],
        "intervention_phase_ranges": [list(a) for a in meas["intervention_phase_ranges"]],
        "updates": len(ups),
        "modified_phase_ranges": [list(a) for a in arcs],
        "update_versions": [{"version": v.version, "phase_range": list(v.phase_range),
                             "phase_ranges": [list(a) for a in v.phase_ranges],
                             "t_first_s": v.t_first, "t_closed_s": v.t_closed,
                             "t_swapped_s": v.t_swapped, "update_ms": v.update_ms,
                             "n_points": v.n_points} for v in ups],
        "update_ms": {"median": float(np.median(ums)) if ums else None,
                      "max": float(np.max(ums)) if ums else None},
        "dominance_max": {"first_cycle": float(log.gamma[first, DAD_AXIS].max()),
                          "last_cycle": float(log.gamma[last, DAD_AXIS].max()),
                          "per_cycle": meas["dominance_max"]},
        "latency": latency,
        "workload": wl,
        "operator": {"interventions": [
            [float(a), None if b is None else float(b), int(h), kind]
            for a, b, h, kind in log.operator.log.interventions]},
        "buffered_unlearned": learner.buffered(DAD_AXIS),
        "rejected_samples": learner.rejected,
        "rejected_batches": [{"axis": r.axis, "t_closed_s": r.t_closed, "n_points": r.n_points,
                              "reason": r.reason} for r in getattr(learner, "rejections", [])]
        + [{"reason": e.error} for e in getattr(learner, "errors", [])],
    }
    if figures:
        from liveteach.plots import teleop as tplots
        tplots.fig3(out / "fig3.png", t_demo, X_demo[:, DAD_AXIS], period, models[DAD_AXIS],
                    agent0.phases, y0, [GMRAgent([v.model]).table(0) for v in ups],
                    blocked=blocked)
        tplots.fig4(out / "fig4.png", log.t, log.gamma[:, DAD_AXIS], log.master[:, DAD_AXIS],
                    log.ref[:, DAD_AXIS], log.slave[:, DAD_AXIS], period, cycles, threshold,
                    arcs, cap_t if blocked else None)
        if wl is not None:
            tplots.fig5(out / "fig5.png", wl, workload_operators, workload_cycles,
                        blocked=blocked)
    wall = time.perf_counter() - wall0
    summary["timing"] = {"wall_s": wall, "simulated_s": sim_s,
                         "faster_than_real_time": sim_s / wall}
    if realtime:
        summary["realtime"] = log.extra["ticks"].summary()
        summary["realtime"]["update_errors"] = [e.error for e in learner.errors]
    lio.write_json(out / "summary.json", summary)
    return summary


def table1_markdown(latency: dict, batch_size: int) -> str:
    """Table I of the seed from the measured latencies (markdown)."""
    rows = ["| | Total time (s) | EM iteration(s) | Idle time (s) |", "|---|---:|---:|---:|"]
    f = latency["full_demo"]
    if f:
        rows.append(f"| Full demo. | {f['total_s']:.3f} | {f['em_iterations']} | "
                    f"{f['idle_s']:.4f} |")
    else:
        rows.append("| Full demo. | (the run stopped before the correction cycle) | | |")
    m = latency.get("mini_batch")
    if m:
        rows.append(f"| Mini-batch | {m['total_s']:.3f} | {m['em_iterations']} | "
                    f"{m['idle_s']:.4f} |")
    else:
        rows.append("| Mini-batch | (no batch filled in this run) | | |")
    if not f:
        return "\n".join(rows) + "\n"
    note = (f"\nTable I: latency, full demonstration vs. mini-batched incremental learning, "
            f"measured in this run. Total time: from the first modified sample recorded until the "
            f"updated model is available (recording in control-loop time, {f['recording_s']:.3f} s "
            f"for the full cycle" + (f", {m['recording_s']:.3f} s for one batch of {batch_size}"
                                     if m else "") +
            ", plus the wall-clock update). Idle time: wall-clock time of the EM itself. The full "
            "demonstration is the slave's trajectory over the correction cycle, refitted from "
            "scratch with standard EM (same number of components).\n")
    return "\n".join(rows) + "\n" + note
