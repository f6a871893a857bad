"""What the two arm experiments share: their setting, kinesthetic teaching, one execution.

Both experiments start the same way (the same demonstrations for the same seed): a simulated
person guides the gravity-compensated arm (interaction task first) along the motion they intend,
a minimum-jerk path from the start to the goal with a lift in the middle, a little different each
time (:func:`liveteach.models.datasets.kinesthetic_demos`); the recorded end-effector paths
(100 Hz) are the demonstrations of an HMM (:class:`liveteach.models.hmm.HMM`, left-right), whose
Gaussian-regression trajectory is the motion primitive.

:func:`execute` is one execution: the arm loop (:class:`liveteach.runtime.arm.ArmLoop`) on
simulated time, on the simulated arm with the simulated person's hand on it
(:class:`liveteach.sim.arm.ArmWithHand`), whose true force joins the loop's log.

Choices where the report is silent: the contact link is known from the grasp (the end effector on
link 7, the elbow at the end of link 3) rather than identified from the residual.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from liveteach.runtime.arm import DT, ArmLoop, ControlGains, Reference
from liveteach.runtime.loop import SimClock
from liveteach.sim.arm import ArmWithHand, Hand, LWR4Arm
from liveteach.storage.session import open_output_folder

START_Q = np.deg2rad([0.0, 30.0, 0.0, -70.0, 0.0, 80.0, 0.0])
GOAL = np.array([0.45, 0.30, 0.30])
N_STATES = 8
N_DEMOS = 4
DEMO_DURATION = 3.0        # nominal duration of the person's intended motion, s
SETTLE = 0.5               # extra execution time after the primitive's end, s


def execute(arm: LWR4Arm, duration: float, *, ee_ref: Reference | None = None,
            elbow_ref: Reference | None = None, hand: Hand | None = None,
            gains: ControlGains | None = None, mode: str = "execute",
            reanchor: str | None = "offset", clock=None, status: dict | None = None) -> dict:
    """Run the arm for ``duration`` seconds under Task Transition Control, a person's hand on it.

    The arm loop (:class:`liveteach.runtime.arm.ArmLoop`, see there for the task definitions,
    ``mode`` and ``reanchor``) on a :class:`~liveteach.runtime.loop.SimClock`, with the contact
    link the hand's (link 7 if nobody touches the robot).

    Parameters
    ----------
    arm : LWR4Arm
        Already reset to the start configuration; its pushes are cleared at the end.
    duration : float
        s.
    ee_ref, elbow_ref : Reference, optional
        End-effector (3-D) and elbow (3-D) position references.
    hand : Hand, optional
        The person; None for nobody touching the robot.
    gains : ControlGains
    mode : {"execute", "teach"}
    reanchor : {"offset", "pause", None}
    clock : SimClock or RealClock, optional
        Simulated time by default; a ``RealClock`` for a person at a viewer.
    status : dict, optional
        The loop writes the TTC level and the estimated force into it as it runs (a view's
        panel; :class:`~liveteach.runtime.arm.ArmLoop`).

    Returns
    -------
    dict: the loop's run log (see :meth:`ArmLoop.run`) plus ``force_true`` (N, 3), the hand's
    force at the recorded ticks (N, world frame).
    """
    device = ArmWithHand(arm, hand)
    loop = ArmLoop(device, duration, ee_ref=ee_ref, elbow_ref=elbow_ref,
                   contact_link=hand.link if hand is not None else "link7", gains=gains,
                   mode=mode, reanchor=reanchor, dt=DT, status=status)
    rec = loop.run(clock if clock is not None else SimClock(DT))
    rec["force_true"] = device.true_forces()[::loop.record_every]
    arm.clear_forces()
    return rec


def demo_array(rec: dict, t_end: float | None = None) -> np.ndarray:
    """Columns t, x, y, z of the recorded end effector (up to ``t_end``)."""
    X = np.column_stack([rec["t"], rec["ee"]])
    if t_end is not None:
        X = X[X[:, 0] <= t_end + 1e-9]
    return X


def _path_intent(path: np.ndarray) -> Callable:
    """Intent of a person who moves their hand along ``path`` (columns t, x, y, z), then holds."""
    ref = Reference(path[:, 0], path[:, 1:])
    return lambda t, x_seen: ref(t)[0]


def kinesthetic_teaching(arm: LWR4Arm, intended_paths, *, seed: int = 0,
                         gains: ControlGains | None = None, progress: bool = False) -> list:
    """Record demonstrations: the person guides the arm along each intended path (teach mode).

    Parameters
    ----------
    arm : LWR4Arm
    intended_paths : list of arrays, shape (T_d, 4), columns t, x, y, z (s, m)
    seed : int
        Seed of the hand noise.

    Returns
    -------
    list of arrays, shape (T_d', 4): the recorded end-effector paths at 100 Hz, t from 0.
    """
    demos = []
    for d, path in enumerate(intended_paths):
        arm.reset(START_Q)
        hand = Hand("link7", _path_intent(path), seed=seed * 1000 + d)
        rec = execute(arm, float(path[-1, 0]) + SETTLE, hand=hand, gains=gains, mode="teach")
        demos.append(demo_array(rec))
        if progress:
            print(f"  demonstration {d + 1}: {rec['t'][-1]:.1f} s recorded, end "
                  f"{np.round(demos[-1][-1, 1:], 3)} m", flush=True)
    return demos


def output_folder(out_dir, force: bool = False) -> Path:
    """``out_dir`` as a Path, with its ``demos/`` and ``models/`` folders made.

    A folder that already holds a run (a session's or an experiment's ``summary.json``, ...) is
    refused with :class:`~liveteach.storage.session.SessionExistsError` unless ``force``; with
    ``force`` it is moved aside (nothing is deleted; said on stderr), so that a run never leaves
    its files mixed with an earlier run's."""
    out = open_output_folder(out_dir, force)
    (out / "demos").mkdir(parents=True, exist_ok=True)
    (out / "models").mkdir(parents=True, exist_ok=True)
    return out


def teach_primitive(arm: LWR4Arm, *, seed: int = 0, progress: bool = False):
    """The end-effector primitive both experiments start from.

    The person's :data:`N_DEMOS` intended paths from where the arm's end effector is to
    :data:`GOAL` (:func:`liveteach.models.datasets.kinesthetic_demos`, ``seed``), taught
    kinesthetically (:func:`kinesthetic_teaching`), and a left-right HMM of :data:`N_STATES`
    states fitted to the recorded paths.

    Returns
    -------
    (demos, model, sim_time): the recorded demonstrations (arrays (T_d, 4): t, x, y, z), the
    ``HMM`` and the simulated time the teaching took (s).
    """
    from liveteach.models.datasets import kinesthetic_demos
    from liveteach.models.hmm import HMM

    paths = kinesthetic_demos(N_DEMOS, start=arm.ee_position(), goal=GOAL,
                              duration=DEMO_DURATION, seed=seed)
    demos = kinesthetic_teaching(arm, paths, seed=seed, progress=progress)
    sim_time = sum(float(p[-1, 0]) + SETTLE for p in paths)
    model = HMM(N_STATES, topology="left-right", reg_covar=1e-5).fit(demos)
    return demos, model, sim_time


def generated_reference(generated: np.ndarray) -> Reference:
    """The reference of a trajectory an HMM generated (columns t, x, y, z), from t = 0."""
    return Reference(generated[:, 0] - generated[0, 0], generated[:, 1:])
