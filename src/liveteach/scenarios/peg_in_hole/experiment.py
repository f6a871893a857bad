"""The teleoperation paper's experiment end to end: rhythmic peg-in-hole with online correction.

1. **Demonstration.** The simulated operator performs one teleoperated cycle of the original task
   (four holes, clockwise) on the MuJoCo rig; the slave's peg-tip positions are recorded at 1 kHz.
2. **Fit.** One GMM per degree of freedom over (phase, position), rhythmic phase
   ``s = 2 pi t / T`` with ``T`` the demonstration's duration, ``N_COMPONENTS`` (20) components
   each.
3. **Supervised execution.** The agent replays the models (GMR); DAD on the vertical axis y only
   (the insertion direction, as the seed's y), the other axes are the agent's alone; kinesthetic
   coupling on the master (unless switched off). Cycle 1 runs the original task; the caps go on
   right after the agent's last insertion of cycle 1 (``margin``, 0.1 s, after the agent's
   reference is back near the transit height after hole 4: :func:`cap_time_after_last_insertion`); in cycle 2 the operator corrects the agent over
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

The loop itself is :class:`liveteach.runtime.teleop.TeleopLoop`; this module builds it for the
simulated rig (:func:`supervise`), with the world around it (:class:`PegInHoleWorld`: the caps
and the simulated person, through the loop's hooks), and runs the stages
(:func:`run_peg_in_hole`). The measures are in :mod:`~liveteach.scenarios.peg_in_hole.measures`,
the outputs in :mod:`~liveteach.scenarios.peg_in_hole.report`, the options and constants in
:mod:`~liveteach.scenarios.peg_in_hole.config`.
"""
from __future__ import annotations

import functools
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from liveteach.control.agent import GMRAgent
from liveteach.control.authority import DynamicAuthority
from liveteach.control.coupling import DEFAULT_GAIN, KinestheticCoupling
from liveteach.control.safety import (DEFAULT_TIMEOUT, HoldLast, LinkMonitor, MasterWatchdog,
                                      SafeCommand)
from liveteach.devices import RigState, SimulatedTeleop
from liveteach.learning.learner import OnlineLearner
from liveteach.learning.learner_thread import ThreadedLearner
from liveteach.models.gmm import GMM
from liveteach.models.partial import partial_update
from liveteach.numerics.phase import RhythmicPhase
from liveteach.runtime.loop import RealClock, SimClock
from liveteach.runtime.teleop import TeleopHooks, TeleopLoop, TeleopSafety
from liveteach.scenarios.peg_in_hole import report
from liveteach.scenarios.peg_in_hole.config import (AXES, CONDITIONS, DAD_AXIS, FIT_TOL,
                                                    FLUSH_ON_RELEASE, HANDLE_START_Y,
                                                    INPUT_MARGINAL, N_COMPONENTS, N_MAX, OUTFLOW_DEADBAND,
                                                    POWER_DEADBAND, SETTLE_TICKS,
                                                    PegInHoleConfig, session_config)
from liveteach.scenarios.peg_in_hole.measures import (RunLog, _stats, measure_latency, measure_run,
                                                      workload_measures)
from liveteach.sim.faults import FaultyDevices, parse_faults
from liveteach.sim.operator import OperatorParams, SimulatedOperator, TaskPlan, demonstrate
from liveteach.sim.rig import (MASTER_MAX_FORCE, SLAVE_WORKSPACE, SLAVE_Y_RANGE, TIMESTEP,
                               SimulatedRig)
from liveteach.storage.session import (DEMO_SIGNALS, SessionLog, SessionRecorder, claimed_folder,
                                       write_config)


def progress_bar(total: int, enabled: bool = True) -> tqdm:
    """A progress bar on stderr over ``total`` simulated ticks (silent when not ``enabled``); each
    stage names itself with ``set_description``."""
    return tqdm(total=max(int(total), 1), disable=not enabled, file=sys.stderr, unit="tick",
                unit_scale=True, dynamic_ncols=True)


def stage(bar: tqdm | None, label: str) -> None:
    """Name the stage the bar is in."""
    if bar is not None:
        bar.set_description(label, refresh=False)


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
    s = RhythmicPhase(period)(np.asarray(t, dtype=float))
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



class PegInHoleWorld(TeleopHooks):
    """The simulated world around the loop (its hooks): the caps go on the blocked holes at
    ``cap_time``, the simulated person's hand reacts to the display force every tick, and a
    session records the fault episodes and what the person knows.

    Parameters
    ----------
    sim : SimulatedTeleop
        The rig (or its fault-injecting wrapper): ``set_cap``, ``apply_hand_force``, ``episodes``.
    person : SimulatedOperator
    blocked : tuple of int
    cap_time : float or None
        When the caps go on (s); <= 0 for on from the start (placed here, the person knowing it
        since ``cap_reaction`` before 0); None for never.
    cap_reaction : float
        The person's reaction time to a cap placed, s.
    """

    def __init__(self, sim: SimulatedTeleop, person: SimulatedOperator, blocked, cap_time,
                 cap_reaction: float):
        self.sim, self.person, self.blocked, self.cap_time = sim, person, tuple(blocked), cap_time
        self.caps_pending = bool(blocked) and cap_time is not None
        if self.caps_pending and cap_time <= 0:
            for h in self.blocked:
                sim.set_cap(h)
                person.cap_placed(h, -cap_reaction)
            self.caps_pending = False
        self._episodes_seen = 0
        self._known = None

    def start(self, t: float) -> None:
        """The caps go on once ``t >= cap_time``; the person sees them."""
        if self.caps_pending and t >= self.cap_time:
            for h in self.blocked:
                self.sim.set_cap(h)
                self.person.cap_placed(h, t)
            self.caps_pending = False

    def actuated(self, local: RigState, f_master: np.ndarray) -> np.ndarray:
        """The person's hand force for this tick: it feels the real handle (``local``), not the
        controller's (faulty) reading."""
        f_h = self.person.act(local, f_master)
        self.sim.apply_hand_force(f_h)
        return f_h

    def recorded(self, k: int, t: float, recorder) -> None:
        """New fault episodes as ``"fault"`` events."""
        episodes = self.sim.episodes
        if len(episodes) > self._episodes_seen:
            for kind, a, b in episodes[self._episodes_seen:]:
                recorder.event("fault", t, fault=kind, t_start=a, t_end=b)
            self._episodes_seen = len(episodes)

    def report(self, t, recorder) -> None:
        """What the person knows, logged when it changed (a resume restores the last one)."""
        known = self.person.knowledge()
        if known != self._known:
            recorder.event("person", t, **known)
            self._known = known


def teleop_controllers(r0, *, coupling: bool = True, coupling_gain: float = DEFAULT_GAIN,
                       power_deadband: float = POWER_DEADBAND,
                       outflow_deadband: float = OUTFLOW_DEADBAND,
                       release_force: float | None = None, timeout: float = DEFAULT_TIMEOUT):
    """The peg-in-hole's controllers around the agent, as the experiment and a teaching session
    both build them: the safety layer (the slave's workspace box, the master watchdog with
    ``timeout`` s, the link monitor, the held slave position from ``r0`` (m, (3,)) and contact
    force, the display-force limit), DAD on the y axis and the kinesthetic coupling.

    Returns
    -------
    (TeleopSafety, DynamicAuthority, KinestheticCoupling)
    """
    half_x, half_z = SLAVE_WORKSPACE[0] / 2, SLAVE_WORKSPACE[2] / 2
    safe = SafeCommand(np.array([-half_x, SLAVE_Y_RANGE[0], -half_z]),
                       np.array([half_x, SLAVE_Y_RANGE[1], half_z]),
                       MasterWatchdog(timeout=timeout, dt=TIMESTEP))
    safety = TeleopSafety(safe, LinkMonitor(dt=TIMESTEP), HoldLast(r0), HoldLast(np.zeros(3)),
                          MASTER_MAX_FORCE, SETTLE_TICKS)
    auth = DynamicAuthority(enabled=[i == DAD_AXIS for i in range(3)], dt=TIMESTEP,
                            n_max=N_MAX, power_deadband=power_deadband,
                            outflow_deadband=outflow_deadband, release_force=release_force)
    return safety, auth, KinestheticCoupling(coupling_gain, enabled=coupling)


def learner_update(input_marginal: str):
    """The learner's ``update`` for a variant of the partial update: None for ``"seed"`` (the
    learners' own default, :data:`liveteach.learning.learner.seed_update`)."""
    if input_marginal == "seed":
        return None
    return functools.partial(partial_update, input_marginal=input_marginal)


def supervise(models, period: float, *, cycles: int, blocked=(), cap_time: float | None = 0.0,
              coupling: bool = True, learning: bool = True, batch_size: int = 3000,
              alpha: float = 10.0, threshold: float = 0.7, op_params: OperatorParams | None = None,
              seed: int = 0, plan: TaskPlan | None = None, progress: tqdm | None = None,
              label: str = "", flush_on_release: bool | None = None, clock=None,
              threaded: bool = False, faults=None, recorder=None, person=None,
              input_marginal: str = INPUT_MARGINAL, power_deadband: float = POWER_DEADBAND,
              outflow_deadband: float = OUTFLOW_DEADBAND,
              coupling_gain: float = DEFAULT_GAIN,
              handle_start_y: float = HANDLE_START_Y) -> RunLog:
    """Supervised execution on the rig: agent, DAD, coupling, simulated operator, learner, run by
    a :class:`~liveteach.runtime.teleop.TeleopLoop` with :class:`PegInHoleWorld` as its hooks.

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

    input_marginal : str
        The learner's variant of the partial update: ``"local"`` (the default,
        :data:`~liveteach.scenarios.peg_in_hole.config.INPUT_MARGINAL`), ``"seed"`` (the paper's
        M-step) or ``"keep"``.
    power_deadband, outflow_deadband : float
        DAD's inflow and outflow power deadbands, W (:class:`DynamicAuthority`; default
        ``POWER_DEADBAND``, ``OUTFLOW_DEADBAND``).
    coupling_gain : float
        The coupling's gain ``K_c``, N s/m (:class:`KinestheticCoupling`; default
        ``DEFAULT_GAIN``); unused when ``coupling`` is False.
    handle_start_y : float
        Where the person holds the master's handle along y at the start, m from the centre of
        its travel (default ``HANDLE_START_Y``).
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
    wall0 = time.perf_counter()
    rng = np.random.default_rng([seed, 2])
    agent = GMRAgent(models)
    r0, _ = agent.reference(0.0)
    rig = SimulatedRig(slave_start=r0, master_start=(r0[0], handle_start_y, r0[2]))
    offset = r0 - rig.read().master_pos
    cfg = parse_faults(faults)
    faulty = bool(cfg.active)
    dev = FaultyDevices(rig, cfg, rng=np.random.default_rng([seed, 3])) if faulty else rig
    # a link with a known delay and jitter delivers data up to delay + jitter old: the timeout
    # counts from there
    safety, auth, coup = teleop_controllers(
        r0, coupling=coupling, coupling_gain=coupling_gain, power_deadband=power_deadband,
        outflow_deadband=outflow_deadband, timeout=cfg.delay + cfg.jitter + DEFAULT_TIMEOUT)
    op = SimulatedOperator(op_params, coupling, rng, plan, learning_expected=learning)
    if person is not None:
        op.restore(person)
    if flush_on_release is None:
        flush_on_release = FLUSH_ON_RELEASE
    learner = None
    update = learner_update(input_marginal)
    if learning and threaded:
        learner = ThreadedLearner({DAD_AXIS: models[DAD_AXIS]}, batch_size, alpha, threshold,
                                  dt=TIMESTEP, prepare=lambda axis, m: agent.tabulate(m),
                                  flush_on_release=flush_on_release, update=update)
    elif learning:
        learner = OnlineLearner({DAD_AXIS: models[DAD_AXIS]}, batch_size, alpha, threshold,
                                flush_on_release=flush_on_release, update=update)
    world = PegInHoleWorld(dev, op, blocked, cap_time, op_params.cap_reaction)
    loop = TeleopLoop(dev, agent, auth, coup, safety, learner, recorder, period=period,
                      n_ticks=int(round(cycles * period / TIMESTEP)), dt=TIMESTEP,
                      master_offset=offset, hooks=world)
    stage(progress, label)
    run = loop.run(clock if clock is not None else SimClock(TIMESTEP),
                   progress=progress.update if progress is not None else None)
    return RunLog(run.t, run.phase, run.gamma, run.master, run.slave, run.ref, run.hand,
                  run.master_vel, run.display, run.contact, period, learner, op,
                  cap_time if blocked else None, time.perf_counter() - wall0,
                  extra={"ticks": run.ticks, "stopped": run.stopped,
                         "fault_episodes": list(dev.episodes),
                         "fault_config": cfg.describe() if faulty else None})


def run_workload(models, period, blocked, *, operators: int, cycles: int, batch_size, alpha,
                 threshold, seed, plan, progress=None, input_marginal: str = INPUT_MARGINAL,
                 power_deadband: float = POWER_DEADBAND,
                 outflow_deadband: float = OUTFLOW_DEADBAND,
                 coupling_gain: float = DEFAULT_GAIN) -> dict:
    """The three conditions x ``operators`` seeded persons; mean, min, max of each measure
    (the deadbands and the coupling gain as :func:`supervise`'s, in every condition)."""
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
                            label=f"workload {cond} #{j + 1}", input_marginal=input_marginal,
                            power_deadband=power_deadband, outflow_deadband=outflow_deadband,
                            coupling_gain=coupling_gain)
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
                    faults=None, force: bool = False, input_marginal: str = INPUT_MARGINAL,
                    power_deadband: float = POWER_DEADBAND,
                    outflow_deadband: float = OUTFLOW_DEADBAND,
                    coupling_gain: float = DEFAULT_GAIN) -> dict:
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
    blocked, cycles, batch_size, alpha, threshold, coupling, seed, workload, progress,
    workload_operators, workload_cycles, time_scale, figures, n_components, input_marginal,
    power_deadband, outflow_deadband, coupling_gain :
        As the fields of :class:`~liveteach.scenarios.peg_in_hole.config.PegInHoleConfig` (which
        checks them; ``workload`` adds fig5.png and ``workload`` to the summary; ``time_scale``
        shortens runs for tests).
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
    :func:`measure_run`; :func:`liveteach.scenarios.peg_in_hole.criteria.judge` judges the summary.
    """
    cfg = PegInHoleConfig(blocked=blocked, cycles=cycles, batch_size=batch_size, alpha=alpha,
                          threshold=threshold, coupling=coupling, seed=seed, workload=workload,
                          progress=progress, workload_operators=workload_operators,
                          workload_cycles=workload_cycles, time_scale=time_scale,
                          figures=figures, n_components=n_components, realtime=realtime,
                          faults=faults, force=force, input_marginal=input_marginal,
                          power_deadband=power_deadband, outflow_deadband=outflow_deadband,
                          coupling_gain=coupling_gain)
    return run_config(out_dir, cfg)


def dad_coupling(cfg: PegInHoleConfig) -> dict:
    """The configuration's DAD deadbands and coupling gain as :func:`supervise`'s keywords."""
    return {"power_deadband": cfg.power_deadband, "outflow_deadband": cfg.outflow_deadband,
            "coupling_gain": cfg.coupling_gain}


def run_config(out_dir, cfg: PegInHoleConfig) -> dict:
    """:func:`run_peg_in_hole` with its options as a :class:`PegInHoleConfig`. A folder that
    holds a session is refused unless ``force`` (then moved aside); the run holds the folder's
    lock (:class:`liveteach.storage.session.SessionLock`) until it ends."""
    with claimed_folder(out_dir, cfg.force) as out:
        return _run_config(out, cfg)


def _run_config(out: Path, cfg: PegInHoleConfig) -> dict:
    blocked, n_components = cfg.blocked, cfg.n_components
    fault_cfg = parse_faults(cfg.faults)
    plan = cfg.plan
    wall0 = time.perf_counter()
    # the settings go first, so that a run killed during the demonstration or the fit leaves a
    # session (its demonstration so far); period and cap time follow once they are known
    write_config(out, session_config(cfg, stage="demonstration"))

    demo_ticks = int(round(plan.period * 1.1 / TIMESTEP))
    main_ticks = int(round(cfg.cycles * plan.period / TIMESTEP))
    wl_ticks = (len(CONDITIONS) * cfg.workload_operators * int(round(
        cfg.workload_cycles * plan.period / TIMESTEP))) if cfg.workload else 0
    bar = progress_bar(demo_ticks + main_ticks + wl_ticks, enabled=cfg.progress)
    try:
        stage(bar, "demonstration")
        with SessionLog(out, signals=DEMO_SIGNALS, name="demo") as demo_log:
            t_demo, X_demo, period = record_demonstration(cfg.seed, plan, log=demo_log)
        write_config(out, session_config(cfg, period_s=period, stage="fit"))
        bar.update(demo_ticks)
        stage(bar, "fitting the original models")
        models, fit_info = fit_models(t_demo, X_demo, period, n_components)
        agent0 = GMRAgent(models)
        cap_t = cap_time_after_last_insertion(agent0, period, plan)
        if cap_t >= period:
            raise ValueError("internal: the last insertion ends too late in the cycle to cap in "
                             "cycle 1")

        write_config(out, session_config(cfg, period_s=period, cap_time_s=cap_t,
                                         stage="supervised execution"))
        recorder = SessionRecorder(out, background=cfg.realtime)
        try:
            for i, mod in enumerate(models):
                recorder.original(mod, i, note=f"original {AXES[i]}")
            log = supervise(models, period, cycles=cfg.cycles, blocked=blocked, cap_time=cap_t,
                            coupling=cfg.coupling, learning=True, batch_size=cfg.batch_size,
                            alpha=cfg.alpha, threshold=cfg.threshold, seed=cfg.seed, plan=plan,
                            progress=bar, label="supervised execution (real time)"
                            if cfg.realtime else "supervised execution",
                            clock=RealClock(TIMESTEP) if cfg.realtime else None,
                            threaded=cfg.realtime,
                            faults=fault_cfg if fault_cfg.active else None, recorder=recorder,
                            input_marginal=cfg.input_marginal, **dad_coupling(cfg))
        finally:
            recorder.close()

        meas = measure_run(log, agent0, blocked, cfg.threshold)
        latency, refit = measure_latency(log, n_components, period)
        wl = None
        if cfg.workload:
            wl = run_workload(models, period, blocked, operators=cfg.workload_operators,
                              cycles=cfg.workload_cycles, batch_size=cfg.batch_size,
                              alpha=cfg.alpha, threshold=cfg.threshold, seed=cfg.seed, plan=plan,
                              progress=bar, input_marginal=cfg.input_marginal,
                              **dad_coupling(cfg))
        stage(bar, "done")
        bar.update(bar.total - bar.n)
    finally:
        bar.close()

    report.save_models(out, models, log, refit)
    report.write_table1(out, latency, cfg.batch_size)
    wl_cycles = len(CONDITIONS) * cfg.workload_operators * cfg.workload_cycles \
        if cfg.workload else 0
    sim_s = float(period * (1.1 + wl_cycles) + len(log.t) * TIMESTEP)
    summary = report.summarize(cfg, period=period, cap_t=cap_t, t_demo=t_demo, fit_info=fit_info,
                               log=log, meas=meas, latency=latency, wl=wl)
    if cfg.figures:
        report.figures(out, cfg, period=period, cap_t=cap_t, t_demo=t_demo, X_demo=X_demo,
                       models=models, log=log, meas=meas, wl=wl)
    wall = time.perf_counter() - wall0
    summary["timing"] = {"wall_s": wall, "simulated_s": sim_s,
                         "faster_than_real_time": sim_s / wall}
    if cfg.realtime:
        summary["realtime"] = log.extra["ticks"].summary()
        summary["realtime"]["update_errors"] = [e.error for e in log.learner.errors]
    report.write_summary(out, summary)
    return summary
