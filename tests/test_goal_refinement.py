"""Goal refinement on the LWR4: the executed end point converges to the new goal."""
import json

import numpy as np
import pytest

from liveteach.cli import main
from liveteach.hmm import HMM
from liveteach.scenarios.goal_refinement import (START_Q, Hand, Reference, execute, minimum_jerk,
                                                 run_goal_refinement)
from liveteach.sim.arm import LWR4Arm


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("goal_refinement")
    return out, run_goal_refinement(out, seed=0, refinements=4, progress=False)


def test_goal_error_decreases_to_within_10_mm(result):
    out, s = result
    e = s["goal_error_mm"]
    assert len(e) == 5
    assert 90.0 < e[0] < 110.0                 # the old goal is 100 mm from the new one
    assert all(b < a for a, b in zip(e, e[1:]))
    assert e[4] <= 10.0
    assert s["goal_shift_mm"] == pytest.approx(100.0)
    np.testing.assert_allclose(np.linalg.norm(np.subtract(s["new_goal_m"], s["old_goal_m"])), 0.1)


def test_files_and_limits(result):
    out, s = result
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["goal_error_mm"] == pytest.approx(s["goal_error_mm"])
    assert (out / "goal_refinement.png").stat().st_size > 10_000
    models = [HMM.load(out / "models" / f"hmm_{k}.npz") for k in range(5)]
    # The saved last model generates the trajectory whose execution was measured.
    end = models[-1].generate()[-1, 1:]
    assert 1000 * np.linalg.norm(end - np.asarray(s["new_goal_m"])) < 15.0
    assert s["max_abs_q_over_limit"] < 1.0            # joint limits never reached
    # Per-tick change of the joint-velocity command, transitions included, within the blend's
    # documented bound 2 omega dt max(qdot_max) (measured: ~0.07 rad/s for 0.096).
    assert s["max_qdot_jump_rad_s"] <= s["qdot_jump_bound_rad_s"]
    assert s["faster_than_real_time"] > 1.0
    assert (out / "demos" / "guided_3.csv").exists()


def test_person_guidance_moves_the_end_effector_and_returns_control():
    """A short guided execution: high priority while pulled, free again after release."""
    arm = LWR4Arm(q0=START_Q)
    x0 = arm.ee_position()
    t = np.arange(0, 1.0, 0.01)
    ref = Reference(t, minimum_jerk(x0, x0, t, 0, 1.0))           # hold still
    target = x0 + np.array([0.0, 0.05, 0.0])
    hand = Hand("link7", lambda tt, xs: target if tt < 1.2 else None, seed=0)
    rec = execute(arm, 2.0, ee_ref=ref, hand=hand)
    i_pull = int(1.1 / 0.01)
    assert 1000 * np.linalg.norm(rec["ee"][i_pull] - target) < 10.0
    assert rec["level"][:i_pull].max() == 2            # the pull took the first priority
    assert rec["level"][-1] == 0 and rec["weights"][-1, 0] > 0.99
    # Re-anchored: after release the arm stays near where the person left it.
    assert 1000 * np.linalg.norm(rec["ee"][-1] - target) < 15.0
    assert rec["max_abs_q_over_limit"] < 1.0


def test_bad_input(tmp_path):
    arm = LWR4Arm()
    with pytest.raises(ValueError, match="link9"):
        execute(arm, 0.01, ee_ref=Reference([0, 1], np.zeros((2, 3))),
                hand=Hand("link9", lambda t, x: None))
    with pytest.raises(ValueError, match="ee_ref"):
        execute(arm, 0.01)
    with pytest.raises(ValueError, match="refinements"):
        run_goal_refinement(tmp_path, refinements=0, progress=False)
    with pytest.raises(ValueError, match="increasing"):
        Reference([0, 0], np.zeros((2, 3)))
    assert main(["goal-refinement", "--out", str(tmp_path), "--refinements", "0", "--quiet"]) == 2
