"""Goal refinement on the LWR4: the executed end point converges to the new goal."""
import json

import numpy as np
import pytest

from liveteach.cli import main
from liveteach.models.hmm import HMM
from liveteach.models.datasets import min_jerk_between
from liveteach.runtime.arm import ControlGains, Reference
from liveteach.scenarios.arm.goal_refinement import GUIDANCE_FLOOR_MM, run_goal_refinement
from liveteach.scenarios.arm.teaching import START_Q, execute
from liveteach.sim.arm import Hand, LWR4Arm

# one xdist worker for the whole module: its module-scoped scenario runs are made once
pytestmark = pytest.mark.xdist_group("test_goal_refinement")


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("goal_refinement")
    return out, run_goal_refinement(out, seed=0, refinements=4, progress=False)


def _check_refinement_claim(s):
    """The experiment's claim: from 100 mm to under 10 mm by the 4th refinement, decreasing at
    every step that starts above the person's guidance floor, and staying within it after."""
    e = s["goal_error_mm"]
    assert len(e) == 5
    assert 90.0 < e[0] < 110.0                 # the old goal is 100 mm from the new one
    assert e[4] <= 10.0
    for a, b in zip(e, e[1:]):
        if a > GUIDANCE_FLOOR_MM:
            assert b < a, e
        else:                                  # within the floor: no progress to measure
            assert b <= GUIDANCE_FLOOR_MM, e
    assert s["goal_shift_mm"] == pytest.approx(100.0)
    np.testing.assert_allclose(np.linalg.norm(np.subtract(s["new_goal_m"], s["old_goal_m"])), 0.1)


def test_goal_error_decreases_to_within_10_mm(result):
    _check_refinement_claim(result[1])


# (the claim on other seeds is the sweep's: `liveteach sweep goal-refinement`, docs/reliability.md)


def test_guidance_floor_is_the_person_against_the_transition_threshold():
    assert GUIDANCE_FLOOR_MM == pytest.approx(1000 * ControlGains().f_m / Hand("link7", None)
                                              .stiffness) == pytest.approx(6.0)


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
    # The speed itself (1.9x real time on an idle core) depends on the machine's load: a loaded
    # 2-core VM running two test processes measured 0.6x. Checked here: it is what it says.
    assert s["faster_than_real_time"] == pytest.approx(s["simulated_time_s"] / s["wall_time_s"])
    assert s["simulated_time_s"] > 40.0  # 4 demonstrations, 9 executions of over 3.5 s (50.3 s)
    assert (out / "demos" / "guided_3.csv").exists()


def test_person_guidance_moves_the_end_effector_and_returns_control():
    """A short guided execution: high priority while pulled, free again after release."""
    arm = LWR4Arm(q0=START_Q)
    x0 = arm.ee_position()
    t = np.arange(0, 1.0, 0.01)
    ref = Reference(t, min_jerk_between(x0, x0, t, 0, 1.0))       # hold still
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


def test_min_jerk_between_is_the_closed_form_held_outside_its_interval():
    """The guiding person's path: ``x0 + (x1 - x0)(10 u^3 - 15 u^4 + 6 u^5)``,
    ``u = (t - t0) / (t1 - t0)``, held at x0 before t0 and at x1 after t1; the dataset's
    minimum_jerk is the same path."""
    from liveteach.models.datasets import minimum_jerk
    x0, x1 = np.array([0.1, -0.2, 0.3]), np.array([0.4, 0.0, 0.25])
    t = np.linspace(0.5, 2.5, 41)
    u = (t - 1.0) / 1.2
    s = np.where(u < 0, 0.0, np.where(u > 1, 1.0, 10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5))
    np.testing.assert_allclose(min_jerk_between(x0, x1, t, 1.0, 2.2), x0 + np.outer(s, x1 - x0),
                               atol=1e-15)
    X = minimum_jerk(x0, x1, 1.2, rate=50.0)
    np.testing.assert_array_equal(X[:, 1:], min_jerk_between(x0, x1, X[:, 0], 0.0, 1.2))


@pytest.mark.parametrize("command", [["goal-refinement", "--refinements", "1"], ["nullspace"]])
def test_a_folder_with_an_earlier_run_is_refused(tmp_path, capsys, command):
    """A second run into the same --out would leave the first run's models and demonstrations
    beside its own summary: refused, before any work, naming --force."""
    (tmp_path / "summary.json").write_text("{}")
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "hmm_4.npz").write_bytes(b"earlier")
    assert main([command[0], "--out", str(tmp_path), "--quiet", *command[1:]]) == 2
    err = capsys.readouterr().err
    assert "already holds a session (summary.json)" in err and "--force" in err
    assert (tmp_path / "models" / "hmm_4.npz").read_bytes() == b"earlier"


def test_force_moves_the_earlier_run_aside(tmp_path, capsys):
    from liveteach.scenarios.arm.teaching import output_folder
    out = tmp_path / "goal"
    (out / "models").mkdir(parents=True)
    (out / "summary.json").write_text("{}")
    (out / "models" / "hmm_4.npz").write_bytes(b"earlier")
    assert output_folder(out, force=True) == out
    assert sorted(p.name for p in out.iterdir()) == ["demos", "models"]
    assert not any((out / "models").iterdir())
    old = [p for p in tmp_path.iterdir() if p.name.startswith("goal.old-")]
    assert len(old) == 1 and (old[0] / "models" / "hmm_4.npz").read_bytes() == b"earlier"
    assert "moved the earlier session" in capsys.readouterr().err
