"""``liveteach teach goal-refinement`` in simulated time: a scripted push on link 7 (the
experiment's simulated hand, through the same hand interface the viewer's pull uses) guides the
first execution to the new goal; the session learns it at the end of that execution, an
unguided execution learns nothing, undo goes back to the model before, save ends the session."""
import numpy as np
import pytest

from liveteach.models.hmm import HMM
from liveteach.scenarios.arm.goal_refinement import NEW_GOAL_OFFSET, _guide_intent
from liveteach.scenarios.arm.teach import (SCENARIO, ArmTeachError, ArmTeachOptions,
                                           run_arm_teach)
from liveteach.scenarios.arm.teaching import GOAL
from liveteach.sim.arm import Hand
from liveteach.storage.session import read_config


def test_a_guided_execution_is_learned_and_undone(tmp_path):
    new_goal = GOAL + NEW_GOAL_OFFSET
    hands = {0: Hand("link7", _guide_intent(new_goal, 1.2, 2.4), seed=100)}
    box = {}

    def script(k, t, p, v):
        if k == 2 and t > 0.5 and "undo" not in box:   # during execution 3: undo, then save
            box["undo"] = True
            box["t"].command("undo")
            box["t"].command("save")
        h = hands.get(k)
        return h.force(t, p, v, 1e-3) if h else np.zeros(3)

    out = tmp_path / "arm"
    s = run_arm_teach(out, ArmTeachOptions(executions=5, realtime=False), script=script,
                      on_ready=lambda t: box.update(t=t), progress=False)
    ex = s["executions"]
    assert s["scenario"] == SCENARIO and len(ex) == 3      # saved after the third execution
    first, second = ex[0], ex[1]
    assert first["refined"] and first["guided_s"] > 0.5 and first["max_force_est_n"] > 5.0
    err = [1000 * np.linalg.norm(np.array(e["end_m"]) - new_goal) for e in ex]
    assert err[0] < 10.0                                   # the person brought it there
    assert not second["refined"] and second["model"] == 1
    assert err[1] < 0.5 * 1000 * np.linalg.norm(NEW_GOAL_OFFSET)  # the refined model moved
    # undo: back to the original model; its file is kept, the current one named
    assert s["refinements_kept"] == 0 and s["current_model_file"] == "models/hmm_0.npz"
    assert len(s["undos"]) == 1 and (out / "models" / "hmm_1.npz").exists()
    HMM.load(out / "models" / "hmm_1.npz")
    assert read_config(out)["stage"] == "done"


def test_arm_options_are_checked():
    with pytest.raises(ArmTeachError, match="executions"):
        ArmTeachOptions(executions=0)
    with pytest.raises(ArmTeachError, match="forgetting"):
        ArmTeachOptions(forgetting=1.5)
