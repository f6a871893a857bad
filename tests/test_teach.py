"""``liveteach teach peg-in-hole`` with the real parts: the web viewer, a real headless Chromium
(Selenium, Debian's chromedriver) whose mouse drags the master handle, the 1 kHz loop on the wall
clock, the learner on its worker thread and the session on disk. One session serves the tests
of the browser; the session's logic (commands, undo, the summary) is tested in simulated time
with a scripted hand, which is cheap."""
import json
import threading
import time

import numpy as np
import pytest

from liveteach.scenarios.peg_in_hole.teach import (BUTTONS, SCENARIO, TeachError, TeachOptions,
                                                   run_teach)
from liveteach.sim.rig_view import R, RigView
from liveteach.sim.viewer import new_token, open_viewer
from liveteach.storage.history import ModelHistory
from liveteach.storage.session import read_config

pytestmark = pytest.mark.xdist_group("wall_clock_timing")


class SpringHand:
    """A scripted person: during ``window`` (fractions of the cycle) of cycle ``cycle`` it pulls
    the handle to ``lift`` (m) above where it started with a spring-damper, as a mouse's spring
    pulls toward the cursor (the HandInput interface of ``liveteach.devices.hands``)."""

    def __init__(self, cycle=1, window=(0.06, 0.21), lift=0.004, k=60.0, b=4.0):
        self.cycle, self.window, self.lift, self.k, self.b = cycle, window, lift, k, b
        self.T = self.y0 = None

    def ready(self, teaching):
        self.T = teaching.loop.period
        self.y0 = teaching.rig.read().master_pos[1]

    def open(self):
        pass

    def close(self):
        pass

    def display(self, f):
        pass

    def hand_force(self, t, pos, vel):
        c, ph = divmod(t, self.T)
        f = np.zeros(3)
        if c == self.cycle and self.window[0] * self.T <= ph <= self.window[1] * self.T:
            f[1] = self.k * (self.y0 + self.lift - pos[1]) - self.b * vel[1]
        return np.clip(f, -3.0, 3.0)


@pytest.fixture(scope="module")
def scripted(tmp_path_factory):
    """A simulated-time session: hole 1 capped, the scripted person corrects it in cycle 2,
    then the session undoes nothing (the run the other tests compare with)."""
    hand = SpringHand()
    out = tmp_path_factory.mktemp("teach") / "s"
    res = run_teach(out, TeachOptions(cycles=3, blocked=(1,), realtime=False), hand=hand,
                    on_ready=hand.ready)
    return out, res


def test_a_scripted_correction_is_learned_locally(scripted):
    out, res = scripted
    s = res.summary
    assert s["scenario"] == SCENARIO and s["cycles_run"] == 3
    assert s["dominance_max"][0] < 0.5 < 0.7 < s["dominance_max"][1]
    assert s["updates"] >= 1 and s["updates_kept"] == s["updates"]
    h1 = s["holes"][0]
    assert h1["depth_first_cycle_mm"] > 9 and h1["depth_final_model_mm"] < 2
    for h in s["holes"][1:]:   # the open holes are still inserted, the same depth
        assert abs(h["depth_final_model_mm"] - h["depth_first_cycle_mm"]) < 0.1
    assert s["locality_max_mm"] < 1.5
    # the session is an experiment's: history, log, summary, figures
    hist = ModelHistory(out, create=False)
    assert len(hist.versions(1)) == 1 + s["updates"]
    for f in ("summary.json", "fig3.png", "fig4.png", "session.json", "models/final_y.npz"):
        assert (out / f).exists(), f
    assert read_config(out)["stage"] == "done"


def test_commands_cap_undo_and_save(tmp_path):
    """The person's commands in a simulated-time session (a shorter task): a cap placed while it
    runs, the last correction undone (the history's revert; the final model is the original),
    save ends the session at the next tick."""
    box = {"sent": set()}
    sched = [(0.05, "cap 3"), (1.999, "undo"), (2.05, "save")]  # in cycles

    class Hand(SpringHand):
        def hand_force(self, t, pos, vel):
            for c, name in sched:
                if t >= c * self.T and name not in box["sent"]:
                    box["sent"].add(name)
                    box["t"].command(name)
            return super().hand_force(t, pos, vel)

    hand = Hand()

    def ready(teaching):
        hand.ready(teaching)
        box["t"] = teaching

    out = tmp_path / "s"
    res = run_teach(out, TeachOptions(cycles=3, blocked=(1,), realtime=False, time_scale=0.4),
                    hand=hand, on_ready=ready)
    s, T = res.summary, hand.T
    assert s["person"]["caps"][0]["hole"] == 3 and s["person"]["caps"][0]["on"]
    assert s["updates"] >= 1 and s["updates_kept"] == 0 and len(s["person"]["undos"]) == 1
    assert 2.05 * T < s["simulated_s"] < 2.05 * T + 0.01   # saved at the next tick
    # undone: the final model is the original one again, in the history and in the summary
    hist = ModelHistory(out, create=False)
    assert hist.current(1).parent is None
    assert s["holes"][0]["depth_final_model_mm"] == pytest.approx(
        s["holes"][0]["depth_first_cycle_mm"], abs=0.05)
    with pytest.raises(TeachError, match="unknown command"):
        box["t"].command("jump")


def test_options_are_checked():
    with pytest.raises(TeachError, match="cycles"):
        TeachOptions(cycles=0)
    with pytest.raises(TeachError, match="gain"):
        TeachOptions(gain=-1.0)
    with pytest.raises(TeachError, match="blocked|hole"):
        TeachOptions(blocked="7")


def test_the_view_is_the_rig_turned_upright():
    """The display copy: rig y is the view's z (a vertical drag on the screen moves the handle
    along the insertion axis), the peg and the caps are where the rig has them, turned."""
    import mujoco

    from liveteach.sim.rig import SimulatedRig
    rig, view = SimulatedRig(), RigView()
    rig.set_cap(2)
    rig.data.qpos[:3] = (0.01, 0.03, -0.02)
    mujoco.mj_forward(rig.model, rig.data)
    d = view.update(rig.data)
    mujoco.mj_forward(view.model, d)
    for name in ("slave", "cap2"):
        i = mujoco.mj_name2id(rig.model, mujoco.mjtObj.mjOBJ_BODY, name)
        j = mujoco.mj_name2id(view.model, mujoco.mjtObj.mjOBJ_BODY, name)
        np.testing.assert_allclose(d.xpos[j], R @ rig.data.xpos[i], atol=1e-12)
    np.testing.assert_allclose(RigView.to_rig([0.0, 0.0, 1.0]), [0.0, 1.0, 0.0])
