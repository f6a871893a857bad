"""SAPHARI report section 5.2, first experiment: refine a point-to-point goal by kinesthetic teaching.

The experiment
--------------
1. Kinesthetic teaching (:func:`liveteach.scenarios.arm.teaching.kinesthetic_teaching`): a
   simulated person guides the gravity-compensated arm along the motion they intend; the
   recorded end-effector paths are the demonstrations of an HMM (:class:`liveteach.models.hmm.HMM`,
   left-right), whose Gaussian-regression trajectory is the motion primitive.
2. The arm executes the primitive (end-effector task first, orientation held). The distance
   between the end point and the *new* goal, 100 mm from the old one, is ``goal_error_mm[0]``.
3. In each refinement execution the person grabs the end effector part-way through the motion and
   guides it to the new goal (their push exceeds ``f_M``: the interaction task takes the first
   priority); the recorded end-effector path is a new demonstration and
   ``HMM.refine(demo, forgetting=eta)`` gives the next model. An unguided execution of that model
   measures ``goal_error_mm[k]``.

Each execution is one run of the arm loop (:class:`liveteach.runtime.arm.ArmLoop`, through
:func:`liveteach.scenarios.arm.teaching.execute`).

Choices where the report is silent (documented here)
----------------------------------------------------
* While the interaction task has the first priority, the end-effector task's position reference is
  re-anchored to where the person has put the end effector, and in the guided executions the
  primitive's clock stops once the person has taken the lead (``REANCHOR = "pause"``, see
  :mod:`liveteach.runtime.arm`): after the person lets go the arm stays where it was left instead
  of springing back or carrying on with the rest of the old motion.
* The person is a delayed hand impedance (stiffness, damping, reaction delay, force limit,
  low-pass noise) with slow integral action (:class:`liveteach.sim.arm.Hand`): they keep pushing
  until the hand is where they want it. They grab the end effector at 40 % of the motion and move
  their intended hand position from the grasp point to the new goal along a minimum-jerk path
  that arrives at 80 %.
* The person's accuracy sets a floor under the goal error, :data:`GUIDANCE_FLOOR_MM` = 6 mm
  (see there): below it, the error of one refinement to the next is noise, not progress.
* Forgetting factor eta = 0.6 (weight of the new demonstration).
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

from liveteach.models.datasets import min_jerk_between
from liveteach.runtime.arm import ControlGains
from liveteach.scenarios.arm.teaching import (GOAL, N_DEMOS, N_STATES, SETTLE, START_Q, demo_array,
                                              execute, generated_reference, output_folder,
                                              teach_primitive)
from liveteach.sim.arm import Hand, LWR4Arm
from liveteach.storage.files import save_npz, write_json

# ----------------------------------------------------------------------------- the experiment
#: mm. How close the simulated person brings the end effector to where they want it: a guided
#: link follows them only while their push, ``Hand.stiffness`` (500 N/m) times the remaining error
#: plus their integral term, stays above Task Transition Control's thresholds; at the lower one,
#: ``ControlGains.f_m`` = 3 N, the interaction task loses the first priority and the arm stops
#: short. Stiffness alone gives up at f_m / stiffness = 6 mm; the integral action brings them
#: closer, but not by a fixed amount. A refined model's end point is a weighted mean of these
#: guided end points, so its goal error decreases only while it is above this floor and moves
#: within it afterwards (values measured per seed: ``docs/decisions.md``).
GUIDANCE_FLOOR_MM = 1000.0 * ControlGains.f_m / Hand.stiffness
FORGETTING = 0.6
NEW_GOAL_OFFSET = np.array([0.0, 0.06, -0.08])   # 100 mm from the old goal
REANCHOR = "pause"         # the guided end effector stays where the person leaves it


def _guide_intent(new_goal, t_grab: float, t_arrive: float) -> Callable:
    """Intent of a person who grabs the end effector at ``t_grab`` and brings it to ``new_goal``."""
    state = {}

    def intent(t, x_seen):
        if t < t_grab:
            return None
        if "x0" not in state:
            state["x0"] = np.array(x_seen)
        return min_jerk_between(state["x0"], new_goal, [t], t_grab, t_arrive)[0]
    return intent


def run_goal_refinement(out_dir, *, seed: int = 0, refinements: int = 4,
                        progress: bool = True, force: bool = False) -> dict:
    """Learn a point-to-point motion, then move its goal by kinesthetic refinement.

    Parameters
    ----------
    out_dir : path
        Receives ``summary.json``, ``demos/*.csv``, ``models/hmm_<k>.npz``, ``executions.npz``
        (the recorded executions) and ``goal_refinement.png``.
    seed : int
        Seed of the demonstrations and of the person's noise.
    refinements : int
        Number of guided executions (>= 1).
    progress : bool
        Print one line per step.
    force : bool
        A folder that already holds a run (a ``summary.json``, ...) is refused unless ``force``;
        then it is moved aside (:func:`liveteach.storage.session.prepare_output_folder`), so the
        new run's folder holds only its own files.

    Returns
    -------
    dict: the summary written to ``summary.json`` (``goal_error_mm``: list of refinements + 1
    distances in mm between the executed end point and the new goal, before refinement and after
    each; plus goals, timings and controller statistics).
    """
    from liveteach.storage.files import save_demo_csv

    if isinstance(refinements, bool) or int(refinements) != refinements or refinements < 1:
        raise ValueError(f"refinements must be an integer >= 1, got {refinements!r}")
    refinements = int(refinements)
    out = output_folder(out_dir, force)
    wall0 = time.perf_counter()
    arm = LWR4Arm(q0=START_Q)
    start = arm.ee_position()
    goal, new_goal = GOAL.copy(), GOAL + NEW_GOAL_OFFSET

    if progress:
        print(f"goal refinement: kinesthetic teaching of {N_DEMOS} demonstrations", flush=True)
    demos, model, sim_time = teach_primitive(arm, seed=seed, progress=progress)
    for d, X in enumerate(demos):
        save_demo_csv(out / "demos" / f"demo_{d}.csv", X, ["t", "x", "y", "z"])
    models = [model]
    model.save(out / "models" / "hmm_0.npz")

    errors, executions, guided, generated = [], [], [], []
    stats = {"max_qdot_jump": 0.0, "max_abs_q_over_limit": 0.0}
    for k in range(refinements + 1):
        gen = model.generate()
        generated.append(gen)
        ref = generated_reference(gen)
        arm.reset(START_Q)
        rec = execute(arm, ref.duration + SETTLE, ee_ref=ref)
        sim_time += ref.duration + SETTLE
        end = rec["ee"][-1]
        errors.append(1000.0 * float(np.linalg.norm(end - new_goal)))
        executions.append(rec)
        for key in stats:
            stats[key] = max(stats[key], float(rec[key]))
        if progress:
            print(f"  model {k}: executed end point {errors[-1]:.1f} mm from the new goal",
                  flush=True)
        if k == refinements:
            break
        arm.reset(START_Q)
        hand = Hand("link7", _guide_intent(new_goal, 0.4 * ref.duration, 0.8 * ref.duration),
                    seed=seed * 1000 + 100 + k)
        rec = execute(arm, ref.duration + SETTLE, ee_ref=ref, hand=hand, reanchor=REANCHOR)
        sim_time += ref.duration + SETTLE
        for key in stats:
            stats[key] = max(stats[key], float(rec[key]))
        demo = demo_array(rec, ref.duration)
        guided.append(rec)
        save_demo_csv(out / "demos" / f"guided_{k}.csv", demo, ["t", "x", "y", "z"])
        model = model.refine(demo, forgetting=FORGETTING)
        models.append(model)
        model.save(out / "models" / f"hmm_{k + 1}.npz")
        if progress:
            lv = np.bincount(rec["level"], minlength=3) / len(rec["level"])
            print(f"  guided execution {k + 1}: end {1000 * np.linalg.norm(demo[-1, 1:] - new_goal):.1f}"
                  f" mm from the new goal; time in free/low/high {np.round(lv, 2)}; refined",
                  flush=True)
    wall = time.perf_counter() - wall0
    arrays = {}
    for i, g in enumerate(generated):
        arrays[f"generated_{i}"] = g
    for i, r in enumerate(executions):
        arrays[f"execution_{i}_t"], arrays[f"execution_{i}_ee"] = r["t"], r["ee"]
    for i, r in enumerate(guided):
        for key in ("t", "ee", "force_true", "force_est", "weights", "level"):
            arrays[f"guided_{i}_{key}"] = r[key]
    save_npz(out / "executions.npz", arrays)  # plain numpy .npz, written atomically
    summary = {
        "goal_error_mm": errors,
        "old_goal_m": goal, "new_goal_m": new_goal, "start_m": start,
        "goal_shift_mm": 1000.0 * float(np.linalg.norm(NEW_GOAL_OFFSET)),
        "forgetting": FORGETTING, "n_states": N_STATES, "n_demos": N_DEMOS,
        "refinements": refinements, "seed": seed,
        "max_qdot_jump_rad_s": stats["max_qdot_jump"],
        "qdot_jump_bound_rad_s": float(executions[0]["jump_bound"]),
        "max_abs_q_over_limit": stats["max_abs_q_over_limit"],
        "simulated_time_s": sim_time, "wall_time_s": wall,
        "faster_than_real_time": sim_time / wall,
    }
    from liveteach.plots.arm import plot_goal_refinement
    plot_goal_refinement(out / "goal_refinement.png", demos, generated, guided, errors, goal,
                         new_goal)
    write_json(out / "summary.json", summary)
    if progress:
        print(f"goal refinement: errors {np.round(errors, 1)} mm; {sim_time:.1f} s simulated in "
              f"{wall:.1f} s ({sim_time / wall:.1f}x real time); results in {out}", flush=True)
    return summary
