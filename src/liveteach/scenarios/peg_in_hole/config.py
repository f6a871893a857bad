"""The peg-in-hole experiment's constants and its configuration (:class:`PegInHoleConfig`), which
is written to the session's ``session.json`` and read back by a resume.

Choices where the seed is silent are documented where they are made: the rig
(:mod:`liveteach.sim.rig`), the person (:mod:`liveteach.sim.operator`), the control laws
(:mod:`liveteach.control.authority`; here ``n_max = 1.5``, by default a 0.5 mW inflow and a 0.3 mW
outflow power deadband, see ``N_MAX``, ``POWER_DEADBAND`` and ``OUTFLOW_DEADBAND``), the agent
(:class:`liveteach.control.agent.GMRAgent`, ``k_p = 10 1/s`` saturated at 25 mm/s).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from liveteach.control.coupling import DEFAULT_GAIN
from liveteach.learning.learner import check_learning_params
from liveteach.models.partial import INPUT_MARGINAL as _INPUT_MARGINAL
from liveteach.numerics.validation import check_choice, check_int, check_real
from liveteach.sim.faults import parse_faults
from liveteach.sim.operator import TaskPlan
from liveteach.sim.rig import check_hole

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
#: Where the person holds the master's handle along y when a supervised run starts, relative to
#: the centre of its travel (m; the Omni's is +-60 mm). Teleoperation maps velocities, so the
#: handle need not start where the slave is (y ~ +15 mm), and every correction here lifts: it
#: leaves the handle ~25 mm higher (the person pushes against the agent's share of ``V_sd``).
#: Started at the slave's height, the third correction of a cycle stalls at the end of the
#: travel and is learned too low; from -25 mm three corrections fit (docs/reliability.md).
HANDLE_START_Y = -0.025
#: runs of recorded ticks closer than this (s) belong to one intervention (one modified region)
MERGE_GAP_S = 0.5
#: Learn the partial buffer when the dominance falls back to the threshold (see
#: :class:`liveteach.learning.learner.OnlineLearner`; an extension of the seed's fixed batches): with
#: fixed batches the tail of a correction waits for the next correction's batch (which then
#: mixes two holes), and the last correction's tail is never learned, so with two blocked holes
#: the agent can still head into a blocked hole in the last cycle (how often:
#: ``docs/decisions.md``).
FLUSH_ON_RELEASE = True
#: the learner's partial update in the experiment and in teaching sessions
#: (:func:`liveteach.models.partial.partial_update`'s ``input_marginal``): the library's default,
#: ``"local"``. The paper's M-step (``"seed"``) moves every component's phase marginal, so the
#: rest of the skill moves with a correction: it failed the 2 mm locality limit on all four
#: three-hole sets of seed 0 (``docs/reliability.md``)
INPUT_MARGINAL = _INPUT_MARGINAL
#: after a safe stop the command is zero; the run goes on this many ticks so the slave comes to
#: rest (its velocity loop lags the command by ~10 ms) before it ends
SETTLE_TICKS = 200
CONTROL_RADIUS_MM = 2.0  #: lateral distance from a hole centre that counts as "at the hole"
CONDITIONS = ("shared_teleoperation", "incremental_no_coupling", "incremental_coupling")

#: the scenario's name in ``session.json``
SCENARIO = "peg-in-hole"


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




@dataclass(frozen=True)
class PegInHoleConfig:
    """Every option of :func:`liveteach.scenarios.peg_in_hole.run_peg_in_hole`, validated.

    Attributes
    ----------
    blocked : tuple of int
        Holes blocked near the end of cycle 1 (1-4, visiting order; given as an int, a
        comma-separated string or a sequence; sorted, duplicates dropped).
    cycles : int
        Supervised cycles, >= 3 (original, correction, learned).
    batch_size, alpha, threshold :
        Learner settings (3000, 10, 0.7 in the seed).
    coupling : bool
        Kinesthetic coupling in the main run.
    power_deadband, outflow_deadband : float
        DAD's inflow and outflow power deadbands, W, >= 0 (default ``POWER_DEADBAND`` 0.5 mW
        and ``OUTFLOW_DEADBAND`` 0.3 mW; see
        :class:`liveteach.control.authority.DynamicAuthority`).
    coupling_gain : float
        The kinesthetic coupling's gain ``K_c``, N s/m, >= 0 (default
        :data:`liveteach.control.coupling.DEFAULT_GAIN`, 30); used by every run with coupling,
        the workload's included.
    seed : int
    workload : bool
        Run the three-condition workload comparison.
    progress : bool
        Progress bar on stderr.
    workload_operators, workload_cycles : int
        Simulated persons per condition and cycles per workload run, >= 1.
    time_scale : float
        Multiplies the task's durations (1 = the default cycle of about 18.6 s).
    figures : bool
        Write the PNG figures.
    n_components : int
        Components of each axis's GMM.
    realtime : bool
        Pace the supervised execution on the wall clock.
    input_marginal : str
        The learner's variant of the partial update (:func:`liveteach.models.partial.partial_update`):
        ``"local"`` (the default, :data:`INPUT_MARGINAL`: the library's local correction),
        ``"seed"`` (the paper's M-step, the experiment as published) or ``"keep"``.
    faults : str or None
        Faults injected into the supervised execution, as a spec string
        (:meth:`liveteach.sim.faults.FaultConfig.describe`; given as anything
        :func:`~liveteach.sim.faults.parse_faults` takes); None for none.
    force : bool
        Move an earlier session in the output folder aside.

    Raises
    ------
    ValueError (``InvalidParameterError``) naming the bad option, in the order of the
    attributes above (the fault spec last, so that it fails after the numbers).
    """

    blocked: tuple = (1,)
    cycles: int = 3
    batch_size: int = 3000
    alpha: float = 10.0
    threshold: float = 0.7
    coupling: bool = True
    seed: int = 0
    workload: bool = True
    progress: bool = True
    workload_operators: int = 3
    workload_cycles: int = 3
    time_scale: float = 1.0
    figures: bool = True
    n_components: int = N_COMPONENTS
    realtime: bool = False
    faults: Any = None
    force: bool = False
    input_marginal: str = INPUT_MARGINAL
    power_deadband: float = POWER_DEADBAND
    outflow_deadband: float = OUTFLOW_DEADBAND
    coupling_gain: float = DEFAULT_GAIN

    def __post_init__(self):
        put = lambda name, v: object.__setattr__(self, name, v)  # noqa: E731 (frozen)
        put("blocked", parse_blocked(self.blocked))
        put("cycles", check_int("cycles", self.cycles, min=3,
                                note="original, correction, learned"))
        check_learning_params(self.batch_size, self.alpha, self.threshold, self.n_components)
        put("batch_size", int(self.batch_size))
        put("n_components", int(self.n_components))
        put("alpha", check_real("alpha", self.alpha, min=0))
        put("threshold", float(self.threshold))
        put("power_deadband", check_real("power_deadband", self.power_deadband, min=0, note="W"))
        put("outflow_deadband", check_real("outflow_deadband", self.outflow_deadband, min=0,
                                           note="W"))
        put("coupling_gain", check_real("coupling_gain", self.coupling_gain, min=0,
                                        note="N s/m"))
        put("workload_operators", check_int("workload_operators", self.workload_operators, min=1))
        put("workload_cycles", check_int("workload_cycles", self.workload_cycles, min=1))
        fault_cfg = parse_faults(self.faults)  # a bad spec fails before anything is written
        put("faults", fault_cfg.describe() if fault_cfg.active else None)
        put("time_scale", check_real("time_scale", self.time_scale, min=0,
                                     include=(False, True)))
        put("seed", check_int("seed", self.seed, min=0))
        put("input_marginal", check_choice("input_marginal", self.input_marginal,
                                           ("seed", "keep", "local")))
        for name in ("coupling", "workload", "progress", "figures", "realtime", "force"):
            put(name, bool(getattr(self, name)))

    @property
    def plan(self) -> TaskPlan:
        """The task (its durations scaled by ``time_scale``)."""
        return TaskPlan().scaled(self.time_scale)

    def session_settings(self) -> dict:
        """The options as ``session.json`` holds them (JSON types; ``blocked`` a list)."""
        out = dataclasses.asdict(self)
        out["blocked"] = list(self.blocked)
        return out

    @classmethod
    def from_session(cls, settings: Mapping[str, Any]) -> "PegInHoleConfig":
        """The configuration a ``session.json`` ``config`` holds (:meth:`session_settings`).

        Keys that are not options (``scenario``, ``period_s``, ``stage``, ...) are ignored;
        options missing from it (a session written before they were recorded, which holds
        ``blocked``, ``cycles``, ``batch_size``, ``alpha``, ``threshold``, ``coupling``, ``seed``,
        ``n_components``, ``time_scale`` and ``faults``; or before the deadbands and the
        coupling gain were options) take their defaults.
        """
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in settings.items() if k in names})


def session_config(config: PegInHoleConfig, *, period_s=None, cap_time_s=None, resumes: int = 0,
                   stage: str = "demonstration") -> dict:
    """What ``session.json`` holds for a peg-in-hole run: the scenario's name, its options, and
    the run's state (the cycle duration and the cap time once they are known, the number of
    resumes and the stage the run reached)."""
    return {"scenario": SCENARIO, **config.session_settings(), "period_s": period_s,
            "cap_time_s": cap_time_s, "resumes": resumes, "stage": stage}
