"""The peg-in-hole experiment's criteria: one function that judges a run, used by the
experiment's tests, the fault table (:mod:`liveteach.scenarios.peg_in_hole.faults`) and the sweeps.

A run meets the experiment when

1. the original agent inserts at every hole in cycle 1 (the seed's Fig. 4, region 1);
2. the operator does not take over in cycle 1 (before the caps go on) and does not need to
   correct again in the last cycle: the dominance stays under the threshold there (the seed:
   "the human gives back his/her authority to the agent");
3. in the last cycle that ran (the reference the robot executed) and in the final models'
   reference over a whole cycle (what the robot does from now on), every blocked hole is
   avoided with the reference above the cap plus a margin, and every open hole is still
   inserted nearly as deep as in cycle 1 (the seed's region 3);
4. the change of the model is local (the seed: "the incremental learning only affects the
   agent's behaviour locally in the region of modification"): the RMS change of the y reference
   outside the modified phase arcs, and its largest change outside those arcs widened by a
   margin, are under their limits;
5. at least one update was learned.

The limits are below, each with why; the numbers they were chosen from are in
``docs/decisions.md`` ("Criteria of the peg-in-hole experiment").
"""
from __future__ import annotations

from liveteach.sim.rig import CAP_HALF

#: The seed's dominance threshold (0.7): above it the operator is in control and his data is
#: learned. A run's own threshold is passed to :func:`judge` when it differs.
DOMINANCE_THRESHOLD = 0.7
#: Cycle 1 must insert at least this deep at every hole (mm): the original agent reproduces
#: the four-hole demonstration; 5 mm is a third of the 15 mm hole, so a reference that only
#: dips into a hole does not count as an insertion.
MIN_FIRST_DEPTH_MM = 5.0
#: An open hole must still be inserted at least this fraction of its cycle-1 depth: the
#: correction of a blocked hole must not undo the rest of the task (a lost insertion is a
#: failed task; 20 % leaves room for the small changes the update makes everywhere).
OPEN_DEPTH_FRACTION = 0.8
#: Height of a cap over the plate (mm): the cap is a box of half height ``CAP_HALF[1]`` lying
#: on the plate (liveteach.sim.rig), so a reference less than this above the plate presses into
#: the cap.
CAP_HEIGHT_MM = 2 * CAP_HALF[1] * 1000
#: Margin (mm) above the cap that a blocked hole's reference must keep: while the agent leads,
#: the slave stays within a fraction of a millimetre below its reference, so with 2 mm the peg
#: stays clear of the cap instead of resting on it, and a reference that only grazes the cap
#: top does not count as avoiding the hole.
CAP_MARGIN_MM = 2.0
#: A blocked hole is avoided when its depth (mm, + into the hole) is at most this: the
#: reference stays ``CAP_HEIGHT_MM + CAP_MARGIN_MM`` above the plate.
BLOCKED_MAX_DEPTH_MM = -(CAP_HEIGHT_MM + CAP_MARGIN_MM)
#: Limit of the RMS change of the y reference outside the modified arcs (mm, margin 0): the
#: experiment's locality since the first version (``locality_rms_mm``).
LOCALITY_RMS_MM = 2.0
#: The largest change outside the modified arcs is judged outside the arcs widened by this
#: (rad) on each side. An update moves whole Gaussian components, and the components of the
#: 20-component model are spaced 2 pi / 20 = 0.31 rad in phase (0.9 s of the 18.6 s cycle): the
#: model must join the new behaviour to the old within about one component of the recorded
#: arc, which also starts only where the dominance crosses the threshold, after the person has
#: already begun to push. Beyond that the old behaviour must be intact.
LOCALITY_MAX_MARGIN_RAD = 0.3
#: Limit of the largest change outside the widened arcs (mm): a tenth of an insertion's depth,
#: and well under the cap margin, so no part of the task that was not corrected moves visibly.
LOCALITY_MAX_MM = 1.0


def _fmt(v, unit="mm") -> str:
    return "-" if v is None else f"{v:.1f} {unit}"


def _hole_fails(holes, key: str, where: str) -> list[str]:
    """Failed hole criteria of one reference (``key``: which depth of each hole)."""
    fails = []
    for h in holes:
        d, n = h.get(key), h["hole"]
        if h["blocked"]:
            if d is None:
                fails.append(f"{where}hole {n} not reached")
            elif d > 0:
                fails.append(f"{where}hole {n} entered {d:.1f} mm")
            elif d > BLOCKED_MAX_DEPTH_MM:
                fails.append(f"{where}hole {n} only {-d:.1f} mm above the plate (limit "
                             f"{-BLOCKED_MAX_DEPTH_MM:.1f}: cap {CAP_HEIGHT_MM:.1f} + margin "
                             f"{CAP_MARGIN_MM:.1f})")
        else:
            first = h["depth_first_cycle_mm"]
            # an open hole not inserted in cycle 1 is judged against the least insertion
            need = OPEN_DEPTH_FRACTION * max(first if first is not None else 0.0,
                                             MIN_FIRST_DEPTH_MM)
            if d is None:
                fails.append(f"{where}hole {n} not reached")
            elif d < need:
                fails.append(f"{where}hole {n} lost depth: {d:.1f} mm (limit {need:.1f})")
    return fails


def _locality_fails(s: dict) -> list[str]:
    fails = []
    rms, mx = s.get("locality_rms_mm"), s.get("locality_max_mm")
    margin = s.get("locality_max_margin_rad")
    if rms is None or not rms < LOCALITY_RMS_MM:
        fails.append(f"locality {_fmt(rms)} RMS (limit {LOCALITY_RMS_MM:.1f})"
                     if rms is not None else "locality not measured")
    if mx is None or margin is None:
        fails.append("largest change outside the arcs not measured")
    elif margin < LOCALITY_MAX_MARGIN_RAD:
        fails.append(f"largest change measured within {margin:.2f} rad of the arcs, "
                     f"not {LOCALITY_MAX_MARGIN_RAD:.2f}")
    elif not mx < LOCALITY_MAX_MM:
        fails.append(f"largest change {mx:.1f} mm beyond {margin:.2f} rad of the arcs "
                     f"(limit {LOCALITY_MAX_MM:.1f})")
    return fails


def judge_model(summary: dict) -> list[str]:
    """The criteria on the final models alone (what the robot does from now on): holes over a
    whole cycle of the final models' reference (``depth_final_model_mm``) and locality.

    Parameters
    ----------
    summary : dict
        A peg-in-hole summary (``summary.json``) or the dict of
        :func:`liveteach.scenarios.peg_in_hole.measures.measure_run`.

    Returns
    -------
    list of str, the failed criteria (empty: the final model meets them), each naming the
    hole or measure, the measured value and the limit.
    """
    return _hole_fails(summary["holes"], "depth_final_model_mm", "") + _locality_fails(summary)


def judge(summary: dict, threshold: float = DOMINANCE_THRESHOLD) -> list[str]:
    """The experiment's criteria that a run fails (empty: the run meets every one).

    Judged: cycle 1 (every hole inserted at least ``MIN_FIRST_DEPTH_MM``, the operator's
    dominance under ``threshold``); the last cycle that ran, on the reference executed
    (``depth_last_cycle_mm``: blocked holes at most ``BLOCKED_MAX_DEPTH_MM``, open holes at
    least ``OPEN_DEPTH_FRACTION`` of their cycle-1 depth; the dominance under ``threshold``:
    a run that needs a second correction fails); the final models' reference (the same hole
    criteria on ``depth_final_model_mm``); locality (``locality_rms_mm`` under
    ``LOCALITY_RMS_MM``, ``locality_max_mm`` under ``LOCALITY_MAX_MM`` measured at least
    ``LOCALITY_MAX_MARGIN_RAD`` outside the arcs); at least one update. A run that stopped
    safely fails with the stop named first (it did not complete the experiment).

    Parameters
    ----------
    summary : dict
        A peg-in-hole summary (``summary.json``) or the dict of
        :func:`~liveteach.scenarios.peg_in_hole.measures.measure_run` (``dominance_max`` then the list
        per cycle).
    threshold : float
        Dominance threshold of the run.

    Returns
    -------
    list of str, the failed criteria in that order, each naming what failed with the
    measured value and the limit.
    """
    fails = []
    st = summary.get("stopped")
    if st:
        fails.append(f"stopped safely at {st['t_s']:.1f} s: {st['reason']}")
    holes = summary["holes"]
    for h in holes:
        d = h["depth_first_cycle_mm"]
        if d is None:
            fails.append(f"hole {h['hole']} not reached in cycle 1")
        elif not d > MIN_FIRST_DEPTH_MM:
            fails.append(f"hole {h['hole']} only {d:.1f} mm deep in cycle 1 (limit "
                         f"{MIN_FIRST_DEPTH_MM:.1f})")
    dom = summary["dominance_max"]
    first, last = ((dom["first_cycle"], dom["last_cycle"]) if isinstance(dom, dict)
                   else (dom[0], dom[-1]))
    if not first < threshold:
        fails.append(f"operator in control in cycle 1 (dominance {first:.2f}, threshold "
                     f"{threshold:.2f})")
    fails += _hole_fails(holes, "depth_last_cycle_mm", "last cycle: ")
    if not last < threshold:
        fails.append(f"corrected again in the last cycle (dominance {last:.2f}, threshold "
                     f"{threshold:.2f})")
    fails += ["final model: " + f for f in _hole_fails(holes, "depth_final_model_mm", "")]
    fails += _locality_fails(summary)
    if summary["updates"] < 1:
        fails.append("nothing learned")
    return fails


def describe(summary: dict, threshold: float = DOMINANCE_THRESHOLD) -> str:
    """One line for a run: ``"ok"``, the failed criteria of :func:`judge` joined by ``"; "``,
    or for a run that stopped safely ``"stopped safely at T s: REASON; model left: ..."`` with
    the final model's failed criteria (:func:`judge_model`, joined by ``", "``) or ``"meets
    the criteria"``."""
    st = summary.get("stopped")
    if st:
        left = judge_model(summary)
        return (f"stopped safely at {st['t_s']:.1f} s: {st['reason']}; model left: "
                + (", ".join(left) if left else "meets the criteria"))
    fails = judge(summary, threshold)
    return "ok" if not fails else "; ".join(fails)
