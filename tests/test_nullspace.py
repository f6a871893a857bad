"""Null-space learning on the LWR4: the elbow avoids an obstacle while the end effector keeps its path."""
import json

import numpy as np
import pytest

from liveteach.models.hmm import HMM
from liveteach.scenarios.arm.nullspace import run_nullspace

# one xdist worker for the whole module: its module-scoped scenario runs are made once
pytestmark = pytest.mark.xdist_group("test_nullspace")


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("nullspace")
    return out, run_nullspace(out, seed=0, progress=False)


def test_push_moves_elbow_not_end_effector(result):
    _, s = result
    assert s["elbow_displacement_mm_during_push"] >= 50.0
    assert s["ee_error_max_mm_during_push"] <= 5.0
    # The push stays gentle: the interaction task only ever enters at low priority.
    for free, low, high in s["time_in_levels_during_push"]:
        assert low > 0.1 and high == 0.0
    assert s["push_force_max_n"] < 6.0


def test_learned_elbow_task_avoids_obstacle(result):
    _, s = result
    c = s["obstacle_clearance_mm"]
    assert c["before_learning"] < 0.0            # the elbow would run into the obstacle
    assert c["after_learning"] > 0.0
    assert s["ee_error_max_mm_after_learning"] <= 5.0
    assert s["max_abs_q_over_limit"] < 1.0
    assert s["max_qdot_jump_rad_s"] <= s["qdot_jump_bound_rad_s"]


def test_outputs(result):
    out, s = result
    on_disk = json.loads((out / "summary.json").read_text())["obstacle_clearance_mm"]
    assert on_disk["after_learning"] == pytest.approx(s["obstacle_clearance_mm"]["after_learning"])
    for name in ("nullspace_elbow.png", "nullspace_learning.png"):
        assert (out / name).stat().st_size > 10_000
    elbow = HMM.load(out / "models" / "elbow_hmm.npz")
    z = np.load(out / "executions.npz")
    # The elbow primitive reproduces the pushed elbow paths (within a few cm), not the nominal one.
    gen = elbow.generate(n_steps=len(z["pushed_0_elbow"]))[:, 1:]
    assert np.abs(gen - z["pushed_0_elbow"]).max() < 0.02
    assert np.abs(gen - z["nominal_elbow"]).max() > 0.05
    # The speed itself depends on the machine's load (0.55x on a loaded 2-core VM running two
    # test processes): checked here, it is what it says.
    assert s["faster_than_real_time"] == pytest.approx(s["simulated_time_s"] / s["wall_time_s"])
