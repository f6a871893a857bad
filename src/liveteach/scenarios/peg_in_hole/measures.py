"""The peg-in-hole experiment's measures: of one supervised run (hole depths, locality of the
learned change, dominance), of the operator's workload, and of the learning latency (Table I).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from liveteach.control.agent import GMRAgent
from liveteach.learning.learner import OnlineLearner, contiguous_arcs, in_arcs
from liveteach.models.gmm import GMM
from liveteach.scenarios.peg_in_hole.config import CONTROL_RADIUS_MM, DAD_AXIS, FIT_TOL, MERGE_GAP_S
from liveteach.scenarios.peg_in_hole.criteria import LOCALITY_MAX_MARGIN_RAD
from liveteach.sim.operator import SimulatedOperator
from liveteach.sim.rig import HOLE_CENTERS, TIMESTEP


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

    :func:`liveteach.scenarios.peg_in_hole.criteria.judge` judges this dict as it judges a summary.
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
    # a person at the viewer (no simulated operator) has no recorded interventions
    for t0, t1, *_ in (log.operator.log.interventions if log.operator is not None else ()):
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




def measure_latency(log: RunLog, n_components: int, period: float):
    """Table I's latencies: a full-demonstration refit vs the first mini batch (measured here).

    The full demonstration is the slave's y over the correction cycle (cycle 2), refitted from
    scratch with standard EM (``n_components``, ``FIT_TOL``); its total time is the recording
    (the whole cycle, or up to a safe stop) plus the wall-clock fit. The mini batch's is its
    recording in control-loop time plus its wall-clock update.

    Returns
    -------
    (latency, refit): ``latency`` with ``full_demo`` and ``mini_batch`` (each None, or
    ``total_s``, ``em_iterations``, ``idle_s``, ``recording_s``), and the refitted GMM (None when
    the run stopped before its correction cycle).
    """
    stopped = log.extra["stopped"]
    ups = log.learner.updates(DAD_AXIS)
    c2 = log.cycle_mask(1)
    latency = {"full_demo": None}
    refit = None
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
    return latency, refit
