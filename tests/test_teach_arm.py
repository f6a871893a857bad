"""The arm's teaching sessions in simulated time, the experiments' simulated hands pushing through
the same hand interface the viewer's pull uses.

``liveteach teach goal-refinement``: a scripted push on link 7 guides the first execution to the
new goal; the session learns it at the end of that execution, an unguided execution learns
nothing, undo goes back to the model before, save ends the session.

``liveteach teach nullspace``: scripted pushes on the elbow; see its test."""
import os
import time

import numpy as np
import pytest

from liveteach.models.hmm import HMM
from liveteach.scenarios.arm.goal_refinement import NEW_GOAL_OFFSET, _guide_intent
from liveteach.runtime.arm import Reference
from liveteach.runtime.loop import RT_SPIN_S, SimClock
from liveteach.scenarios.arm.teach import (SCENARIO, ArmTeachError, ArmTeachOptions,
                                           realtime_summary, run_arm_teach)
from liveteach.scenarios.arm.nullspace import pushing_hand
from liveteach.scenarios.arm.teach_nullspace import SCENARIO as NS_SCENARIO
from liveteach.scenarios.arm.teach_nullspace import NullspaceTeachOptions, run_nullspace_teach
from liveteach.scenarios.arm.teaching import GOAL, START_Q, execute, teach_primitive
from liveteach.sim.arm import Hand, LWR4Arm
from liveteach.storage.session import read_config


def test_a_guided_execution_is_learned_and_undone(tmp_path, primitive):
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
                      on_ready=lambda t: box.update(t=t), progress=False, primitive=primitive)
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
    for bad in (0, 100):
        with pytest.raises(ArmTeachError, match="rt_priority"):
            NullspaceTeachOptions(rt_priority=bad)


@pytest.mark.xdist_group("wall_clock_timing")
def test_an_arm_execution_on_the_wall_clock_under_the_sessions_priority():
    """``--rt-priority`` of the arm's sessions: the execution's loop runs under SCHED_FIFO where
    the machine allows it (else the summary says why not), spinning only part of each slot, and
    the session's real-time record sums its executions."""
    opt = ArmTeachOptions(rt_priority=10)
    assert opt.settings()["rt_priority"] == 10
    clock = opt.clock(1e-3)
    assert (clock.priority, clock.spin_s) == (10, RT_SPIN_S)
    assert ArmTeachOptions().clock(1e-3).spin_s == 1e-3  # normal priority: the whole slot
    assert isinstance(ArmTeachOptions(realtime=False).clock(1e-3), SimClock)
    arm = LWR4Arm(q0=START_Q)
    hold = Reference(np.array([0.0, 1.0]), np.repeat(arm.ee_position()[None], 2, axis=0))
    t0 = time.perf_counter()
    recs = [execute(arm, 0.15, ee_ref=hold, clock=opt.clock(arm.dt))["tick_stats"]
            for _ in range(2)]
    assert time.perf_counter() - t0 >= 0.3  # paced: 2 x 150 ticks of 1 ms
    rt = realtime_summary(recs)
    assert rt["ticks"] == sum(len(r.compute_s) for r in recs) >= 290
    assert rt["missed_deadlines"] == sum(int(r.missed.sum()) for r in recs)
    # granted (root on this machine's CI) or refused (a container without CAP_SYS_NICE): the
    # summary says which, and a refusal says why
    assert rt["scheduling"] == "SCHED_FIFO 10" or rt["scheduling"].startswith(
        "normal (SCHED_FIFO 10 refused")
    assert all(r.scheduling == rt["scheduling"] for r in recs)
    assert os.sched_getscheduler(0) != os.SCHED_FIFO  # back to normal after the run


@pytest.fixture(scope="module")
def primitive():
    """The end-effector primitive both sessions start from (taught once: it is the same for a
    seed, and teaching it is most of a session's cost)."""
    demos, model, _ = teach_primitive(LWR4Arm(q0=START_Q), seed=0)
    return demos, model


def test_nullspace_pushes_are_learned_and_the_elbow_avoids_the_obstacle(tmp_path, primitive):
    """The experiment's simulated person pushes the elbow in the first two executions (through
    the viewer's hand interface); the session records their elbow paths and learns the elbow
    model after the second (``pushes=2`` to keep the test short; the experiment has 3); the
    third, unguided, keeps the elbow off the obstacle with the end effector on its path. Then
    undo, undo (the model, then the second demonstration: one step each), learn (from the first
    demonstration), save."""
    box, hands = {}, {}

    def script(k, t, p, v):
        if k < 2:
            h = hands.setdefault(k, pushing_hand(box["t"].centre, 200 + k))
            return h.force(t, p, v, 1e-3)
        if t > 0.5 and "undo" not in box:     # during execution 3
            box["undo"] = True
            for c in ("undo", "undo", "learn", "save"):
                box["t"].command(c)
        return np.zeros(3)

    out = tmp_path / "ns"
    s = run_nullspace_teach(out, NullspaceTeachOptions(executions=6, realtime=False, pushes=2),
                            script=script, on_ready=lambda t: box.update(t=t), progress=False,
                            primitive=primitive)
    ex = s["executions"]
    assert s["scenario"] == NS_SCENARIO and len(ex) == 3   # saved after the third
    assert [e["pushed"] for e in ex] == [True, True, False]
    for e in ex[:2]:   # gentle pushes: low priority only, the elbow moved, the hand did not
        assert e["low_s"] > 1.0 and e["high_s"] == 0.0 and e["max_force_est_n"] < 6.0
        assert e["elbow_displacement_max_mm"] > 100.0 and e["ee_error_max_mm"] < 1.0
        assert (out / e["demo_file"]).exists()
    assert ex[2]["elbow_model_file"] == "models/elbow_hmm_0.npz"
    c = s["obstacle_clearance_mm"]
    assert c["before_learning"] == pytest.approx(-82.9, abs=1.0)   # into the ball
    assert c["after_learning"] == pytest.approx(18.9, abs=3.0)     # around it, on its own
    assert s["ee_error_max_mm_after_learning"] < 1.0
    assert s["ee_error_max_mm_during_push"] < 1.0
    assert s["elbow_displacement_mm_during_push"] > 100.0
    # the commands after the third execution, one step each
    assert s["undos"] == [
        {"execution": 3, "undone": "the elbow model models/elbow_hmm_0.npz", "demos": 2,
         "model_file": None},
        {"execution": 3, "undone": "the elbow path of execution 2", "demos": 1,
         "model_file": None}]
    assert s["learned"] == [
        {"execution": 2, "model_file": "models/elbow_hmm_0.npz", "demos": 2, "how": "pushes"},
        {"execution": 3, "model_file": "models/elbow_hmm_1.npz", "demos": 1, "how": "learn"}]
    assert s["elbow_demos_kept"] == 1
    assert s["current_elbow_model_file"] == "models/elbow_hmm_1.npz"
    for j in (0, 1):
        HMM.load(out / "models" / f"elbow_hmm_{j}.npz")
    assert read_config(out)["stage"] == "done"


def test_nullspace_options_and_cli_are_checked(tmp_path, capsys):
    from liveteach.cli import main

    with pytest.raises(ArmTeachError, match="pushes"):
        NullspaceTeachOptions(pushes=0)
    out = str(tmp_path / "s")
    assert main(["teach", "nullspace", "--out", out, "--device", "keyboard"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--device keyboard" in err[0] and "nullspace" in err[0]
    assert not (tmp_path / "s").exists()   # nothing started
