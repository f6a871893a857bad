"""SAPHARI report section 5.2, second experiment: learn a null-space (elbow) motion.

1. The end-effector primitive is taught kinesthetically exactly as in
   :mod:`liveteach.scenarios.arm.goal_refinement` (same demonstrations for the same seed:
   :func:`liveteach.scenarios.arm.teaching.kinesthetic_teaching`).
2. A nominal execution (nobody touching the robot) gives the elbow path; an obstacle (a sphere,
   radius 5 cm) is placed where the elbow passes late in the motion, displaced by 3 cm along the
   elbow's self-motion direction, so that the elbow would run into it:
   ``obstacle_clearance_mm.before_learning`` (the least signed distance between the upper arm or
   forearm capsule and the sphere, negative = the elbow would be inside it).
3. In several executions a simulated person pushes the elbow away from the obstacle whenever it
   comes within ``ENGAGE`` of it, aiming to keep it ``SAFE`` from the obstacle's centre. They push
   gently (force limited to 4.5 N, below ``f_M = 6 N``), so Task Transition Control inserts the
   interaction task at low priority: the elbow moves in the null space of the end-effector task
   and the end effector keeps its path (``ee_error_max_mm_during_push``: the largest distance
   between the end effector and where it was at the same time in the nominal execution;
   ``elbow_displacement_mm_during_push``: the least, over these executions, of the largest distance
   between the pushed and the nominal elbow at the same time).
4. The elbow paths of these executions are the demonstrations of an elbow HMM; its Gaussian
   regression is inserted in the task stack at low priority (free definition = (ee, elbow)), and
   an execution with nobody touching the robot gives ``obstacle_clearance_mm.after_learning`` and
   ``ee_error_max_mm_after_learning`` (again against the nominal path).

``ee_reference_error_max_mm`` gives, for comparison, the largest distance to the primitive's
reference; it includes the few millimetres between the arm's start and the first point the HMM
generates (the mean of the demonstrations' starts), which the arm closes in the first ~0.3 s.

Choices where the report is silent: the admittance gain of the elbow interaction is 0.03 m/s per N
and the person pushes with a soft hand (150 N/m); the elbow task feedback gain is 5 1/s; the elbow
HMM has 8 left-right states like the end-effector one.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from liveteach.runtime.arm import ControlGains, Reference
from liveteach.scenarios.arm.teaching import (N_DEMOS, N_STATES, SETTLE, START_Q, execute,
                                              generated_reference, output_folder, teach_primitive)
from liveteach.sim.arm import Hand, LWR4Arm, Obstacle
from liveteach.storage.files import save_demo_csv, save_npz, write_json

N_PUSH_DEMOS = 3
OBSTACLE_RADIUS = 0.05
OBSTACLE_AT = 0.75          # fraction of the motion at which the obstacle stands on the elbow path
OBSTACLE_SHIFT = 0.03       # m along the elbow's self-motion direction
SAFE = 0.17                 # m, elbow-to-obstacle-centre distance the person aims for
ENGAGE = 0.22               # m, the person starts pushing when the elbow comes this close
NS_GAINS = ControlGains(admittance=0.03)


def pushing_hand(centre: np.ndarray, seed: int) -> Hand:
    """The simulated person who pushes the elbow (link 3) away from the obstacle at ``centre``
    (3,), m: a soft hand (150 N/m), at most 4.5 N (below ``f_M``), force noise seeded ``seed``."""
    return Hand("link3", _push_intent(centre), stiffness=150.0, damping=10.0, f_max=4.5,
                integral_gain=0.0, noise=0.15, seed=seed)


def _push_intent(centre: np.ndarray):
    def intent(t, x_seen):
        d = x_seen - centre
        n = np.linalg.norm(d)
        if n > ENGAGE or n == 0.0:
            return None
        return centre + SAFE * d / n
    return intent


def obstacle_on_elbow_path(arm: LWR4Arm, nominal: dict, duration: float) -> np.ndarray:
    """Where the obstacle stands: on the nominal elbow path at :data:`OBSTACLE_AT` of the motion,
    moved :data:`OBSTACLE_SHIFT` along the elbow's self-motion direction (on the side the elbow
    is heading to), so that the elbow would run into it.

    Parameters
    ----------
    arm : LWR4Arm
        Any arm of the experiment (it is reset to a configuration of ``nominal``).
    nominal : dict
        The log of an execution with nobody touching the robot (:func:`execute`): ``t`` (N,),
        ``q`` (N, 7), ``elbow`` (N, 3).
    duration : float
        The primitive's duration, s.

    Returns
    -------
    array (3,): the obstacle's centre, m, world frame.
    """
    i_obs = int(round(OBSTACLE_AT * duration / (nominal["t"][1] - nominal["t"][0])))
    arm.reset(nominal["q"][i_obs])
    null = scipy.linalg.null_space(arm.ee_jacobian())[:, 0]
    u = arm.jacobian("link3") @ null
    u /= np.linalg.norm(u)
    if np.dot(u, nominal["elbow"][-1] - nominal["elbow"][0]) < 0:
        u = -u  # on the side the elbow is heading to
    return nominal["elbow"][i_obs] + OBSTACLE_SHIFT * u


def obstacle_arm(centre) -> LWR4Arm:
    """The arm with the obstacle (a sphere of :data:`OBSTACLE_RADIUS`, named ``obstacle``, not
    colliding: it is measured) at ``centre`` (3,), m."""
    return LWR4Arm(obstacles=[Obstacle("obstacle", "sphere", tuple(centre), (OBSTACLE_RADIUS,))],
                   q0=START_Q)


def clearance(rec_q: np.ndarray, arm: LWR4Arm) -> np.ndarray:
    """Least distance of the upper arm and forearm to the obstacle along recorded configurations.

    ``rec_q`` (N, 7) rad, ``arm`` an :func:`obstacle_arm`; returns (N,) m, negative inside."""
    out = np.empty(len(rec_q))
    for i, q in enumerate(rec_q):
        arm.reset(q)
        out[i] = min(arm.distance_to_obstacle("obstacle", "link3"),
                     arm.distance_to_obstacle("obstacle", "link4"))
    return out


def measures(rec: dict, nominal: dict, arm: LWR4Arm) -> dict:
    """What an execution is measured by, against the nominal one at the same time.

    Parameters
    ----------
    rec, nominal : dict
        Logs of :func:`execute` (``q`` (N, 7) rad, ``ee`` (N, 3) m, ``elbow`` (N, 3) m); the
        nominal one is the execution with nobody touching the robot. Where the logs differ in
        length, the errors cover the ticks both have.
    arm : LWR4Arm
        An :func:`obstacle_arm` (it is reset to the configurations of ``rec``).

    Returns
    -------
    dict of arrays, m: ``clearance`` (N,) (:func:`clearance`), ``ee_error`` (n,) (end-effector
    distance to the nominal end effector), ``displacement`` (n,) (elbow distance to the nominal
    elbow), n the shorter log's length.
    """
    n = min(len(rec["q"]), len(nominal["q"]))
    return {"clearance": clearance(rec["q"], arm),
            "ee_error": np.linalg.norm(rec["ee"][:n] - nominal["ee"][:n], axis=1),
            "displacement": np.linalg.norm(rec["elbow"][:n] - nominal["elbow"][:n], axis=1)}


def fit_elbow_model(demos):
    """The elbow primitive: a left-right HMM of :data:`N_STATES` states (like the end-effector
    one) fitted to the elbow demonstrations ``demos`` (each (N_k, 4): t s, x y z m)."""
    from liveteach.models.hmm import HMM

    return HMM(N_STATES, topology="left-right", reg_covar=1e-5).fit(list(demos))


@dataclass(frozen=True)
class NullspaceSetup:
    """What the experiment and a teaching session (``liveteach teach nullspace``) start from,
    made once from the taught end-effector primitive by :func:`nullspace_setup`.

    Attributes
    ----------
    generated : array (M, 4)
        The end-effector primitive's Gaussian-regression trajectory: t (s), x, y, z (m).
    ref : Reference
        Its reference from t = 0 (:func:`generated_reference`).
    duration : float
        One execution, s: the primitive's duration plus :data:`SETTLE`.
    nominal : dict
        The log of the execution with nobody touching the robot (:func:`execute`, ``NS_GAINS``):
        ``t`` (N,) s, ``q`` (N, 7) rad, ``ee`` and ``elbow`` (N, 3) m, ...
    centre : array (3,)
        The obstacle's centre, m, world frame (:func:`obstacle_on_elbow_path`).
    arm : LWR4Arm
        The arm with the obstacle (:func:`obstacle_arm`), on which every later execution runs
        (reset it to ``START_Q`` first).
    clearance_before : array (N,)
        The nominal execution's clearance, m (:func:`clearance`; negative: the elbow would be
        inside the obstacle).
    """

    generated: np.ndarray
    ref: Reference
    duration: float
    nominal: dict
    centre: np.ndarray
    arm: LWR4Arm
    clearance_before: np.ndarray


def nullspace_setup(arm: LWR4Arm, ee_model) -> NullspaceSetup:
    """Run the nominal execution of the end-effector primitive ``ee_model`` (an HMM) on ``arm``
    (any arm without the obstacle; reset to ``START_Q`` here) in simulated time and place the
    obstacle on its elbow path (step 2 of the module docstring). The experiment and the teaching
    session both start from it, so that they measure against the same nominal execution and
    obstacle. Its simulated time is ``duration``."""
    generated = ee_model.generate()
    ref = generated_reference(generated)
    duration = ref.duration + SETTLE
    arm.reset(START_Q)
    nominal = execute(arm, duration, ee_ref=ref, gains=NS_GAINS)
    centre = obstacle_on_elbow_path(arm, nominal, ref.duration)
    arm = obstacle_arm(centre)
    return NullspaceSetup(generated, ref, duration, nominal, centre, arm,
                          clearance(nominal["q"], arm))


def run_nullspace(out_dir, *, seed: int = 0, progress: bool = True, force: bool = False) -> dict:
    """Learn an elbow motion in the null space of the end-effector task, then avoid an obstacle.

    Parameters
    ----------
    out_dir : path
        Receives ``summary.json``, ``demos/elbow_<k>.csv``, ``models/ee_hmm.npz``,
        ``models/elbow_hmm.npz``, ``executions.npz``, ``nullspace_elbow.png`` (like the report's
        Fig. 4) and ``nullspace_learning.png`` (like Fig. 5).
    seed : int
    progress : bool
    force : bool
        A folder that already holds a run is refused unless ``force``; then it is moved aside.

    Returns
    -------
    dict: the summary (see the module docstring for the fields).
    """
    out = output_folder(out_dir, force)
    wall0 = time.perf_counter()
    arm = LWR4Arm(q0=START_Q)
    if progress:
        print(f"null-space learning: kinesthetic teaching of {N_DEMOS} end-effector demonstrations",
              flush=True)
    demos, ee_model, sim_time = teach_primitive(arm, seed=seed, progress=progress)
    ee_model.save(out / "models" / "ee_hmm.npz")

    # Nominal execution and the obstacle on the elbow's way.
    setup = nullspace_setup(arm, ee_model)
    gen, ref, T, nominal = setup.generated, setup.ref, setup.duration, setup.nominal
    centre, arm, before = setup.centre, setup.arm, setup.clearance_before
    sim_time += T
    if progress:
        print(f"  nominal execution: least elbow clearance {1000 * before.min():.0f} mm", flush=True)

    # Pushed executions: the elbow demonstrations.
    pushed, elbow_demos = [], []
    for k in range(N_PUSH_DEMOS):
        arm.reset(START_Q)
        hand = pushing_hand(centre, seed * 1000 + 200 + k)
        rec = execute(arm, T, ee_ref=ref, hand=hand, gains=NS_GAINS)
        sim_time += T
        rec.update(measures(rec, nominal, arm))
        rec["ee_ref_error"] = np.linalg.norm(rec["ee"] - rec["ee_ref"], axis=1)
        pushed.append(rec)
        X = np.column_stack([rec["t"], rec["elbow"]])
        elbow_demos.append(X)
        save_demo_csv(out / "demos" / f"elbow_{k}.csv", X, ["t", "x", "y", "z"])
        if progress:
            lv = np.bincount(rec["level"], minlength=3) / len(rec["level"])
            print(f"  pushed execution {k + 1}: elbow moved {1000 * rec['displacement'].max():.0f} mm, "
                  f"end-effector error <= {1000 * rec['ee_error'].max():.2f} mm, least clearance "
                  f"{1000 * rec['clearance'].min():.0f} mm, time in free/low/high {np.round(lv, 2)}",
                  flush=True)

    # The elbow primitive, inserted at low priority.
    elbow_model = fit_elbow_model(elbow_demos)
    elbow_model.save(out / "models" / "elbow_hmm.npz")
    egen = elbow_model.generate()
    elbow_ref = generated_reference(egen)
    arm.reset(START_Q)
    learned = execute(arm, T, ee_ref=ref, elbow_ref=elbow_ref, gains=NS_GAINS)
    sim_time += T
    m = measures(learned, nominal, arm)
    after = m["clearance"]
    learned["ee_error"] = m["ee_error"]
    learned["ee_ref_error"] = np.linalg.norm(learned["ee"] - learned["ee_ref"], axis=1)
    if progress:
        print(f"  with the learned elbow task: least clearance {1000 * after.min():.0f} mm, "
              f"end-effector error <= {1000 * learned['ee_error'].max():.2f} mm", flush=True)
    wall = time.perf_counter() - wall0

    arrays = {"obstacle_centre": centre, "nominal_t": nominal["t"],
              "nominal_elbow": nominal["elbow"], "nominal_ee": nominal["ee"],
              "nominal_clearance": before, "elbow_generated": egen, "ee_generated": gen,
              "learned_elbow": learned["elbow"], "learned_ee": learned["ee"],
              "learned_clearance": after, "learned_ee_error": learned["ee_error"]}
    for k, r in enumerate(pushed):
        for key in ("elbow", "ee", "ee_error", "ee_ref_error", "clearance", "force_true", "force_est", "weights",
                    "level", "displacement"):
            arrays[f"pushed_{k}_{key}"] = r[key]
    save_npz(out / "executions.npz", arrays)  # plain numpy .npz, written atomically
    stats = [nominal, learned] + pushed
    summary = {
        "ee_error_max_mm_during_push": 1000.0 * max(float(r["ee_error"].max()) for r in pushed),
        "elbow_displacement_mm_during_push": 1000.0 * min(float(r["displacement"].max())
                                                          for r in pushed),
        "elbow_displacement_mm_per_push": [1000.0 * float(r["displacement"].max()) for r in pushed],
        "obstacle_clearance_mm": {"before_learning": 1000.0 * float(before.min()),
                                  "after_learning": 1000.0 * float(after.min()),
                                  "during_push": [1000.0 * float(r["clearance"].min())
                                                  for r in pushed]},
        "ee_error_max_mm_after_learning": 1000.0 * float(learned["ee_error"].max()),
        "ee_reference_error_max_mm": {
            "nominal": 1000.0 * float(np.linalg.norm(nominal["ee"] - nominal["ee_ref"], axis=1).max()),
            "during_push": 1000.0 * max(float(r["ee_ref_error"].max()) for r in pushed),
            "after_learning": 1000.0 * float(learned["ee_ref_error"].max())},
        "push_force_max_n": max(float(np.linalg.norm(r["force_true"], axis=1).max())
                                for r in pushed),
        "time_in_levels_during_push": [list(np.bincount(r["level"], minlength=3)
                                            / len(r["level"])) for r in pushed],
        "obstacle_centre_m": centre, "obstacle_radius_m": OBSTACLE_RADIUS,
        "n_push_demos": N_PUSH_DEMOS, "seed": seed,
        "max_qdot_jump_rad_s": max(float(r["max_qdot_jump"]) for r in stats),
        "qdot_jump_bound_rad_s": float(nominal["jump_bound"]),
        "max_abs_q_over_limit": max(float(r["max_abs_q_over_limit"]) for r in stats),
        "simulated_time_s": sim_time, "wall_time_s": wall,
        "faster_than_real_time": sim_time / wall,
    }
    from liveteach.plots.arm import plot_nullspace_elbow, plot_nullspace_learning
    plot_nullspace_elbow(out / "nullspace_elbow.png", nominal, pushed, learned, centre,
                         OBSTACLE_RADIUS, before, after)
    plot_nullspace_learning(out / "nullspace_learning.png", elbow_demos, egen)
    write_json(out / "summary.json", summary)
    if progress:
        print(f"null-space learning: {sim_time:.1f} s simulated in {wall:.1f} s "
              f"({sim_time / wall:.1f}x real time); results in {out}", flush=True)
    return summary


__all__ = ["NullspaceSetup", "clearance", "fit_elbow_model", "measures", "nullspace_setup",
           "obstacle_arm", "obstacle_on_elbow_path", "pushing_hand", "run_nullspace"]
