"""``liveteach teach peg-in-hole`` with the real parts: the web viewer, a real headless Chromium
(Selenium, Debian's chromedriver) whose mouse drags the master handle, the 1 kHz loop on the wall
clock, the learner on its worker thread and the session on disk. One session serves the tests
of the browser; the session's logic (commands, undo, the summary) is tested in simulated time
with a scripted hand, which is cheap."""
import json
import os
import threading
import time

import numpy as np
import pytest

from liveteach.scenarios.peg_in_hole.teach import (BUTTONS, SCENARIO, TeachError, TeachOptions,
                                                   run_teach)
from liveteach.sim.rig_view import R, RigView
from liveteach.sim.viewer import new_token, open_viewer
from liveteach.storage.history import ModelHistory
from liveteach.storage.session import read_config, read_log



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
    res = run_teach(out, TeachOptions(cycles=2, blocked=(1,), realtime=False), hand=hand,
                    on_ready=hand.ready)
    return out, res


def test_a_scripted_correction_is_learned_locally(scripted):
    out, res = scripted
    s = res.summary
    assert s["scenario"] == SCENARIO and s["cycles_run"] == 2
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

    hand = Hand(window=(0.06, 0.12))  # lets go while it holds the authority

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
    # the scripted hand lets go at the end of its window (zero force, as a mouse that lets go)
    # while it holds the authority: DAD's release hands it back under 0.5 within a second
    log = res.log
    pulled = np.flatnonzero(np.abs(log.hand[:, 1]) > 0)
    let_go = pulled[-1]
    back = let_go + np.flatnonzero(log.gamma[let_go:, 1] < 0.5)[0]
    print(f"\nscripted drag: authority {log.gamma[let_go, 1]:.2f} at letting go, under 0.5 "
          f"{log.t[back] - log.t[let_go]:.3f} s later")
    assert log.gamma[let_go, 1] > 0.7 and log.t[back] - log.t[let_go] < 1.0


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


# ---------------------------------------------------------------------------- the real browser
from test_viewer import CTRL, _key, _screenshot, _scene, _yellow, browser  # noqa: E402,F401


#: the panel's pause button on the test's 640 x 480 page: ImGui places the panel at (10, 40) and
#: lays the buttons out first (cap 1-4, then pause, undo, save; docs/teach.png)
PAUSE_BUTTON = (35, 108)


def _green(img) -> int:
    """Pixels of the reference path's colour (rgba 0.1 0.8 0.2)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(np.sum((g > 110) & (g > 1.6 * r) & (g > 1.6 * b)))


def _wait(cond, what, timeout=30.0):
    """Wait (wall clock) until ``cond()``; fail naming ``what`` after ``timeout`` s."""
    until = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < until, f"{what} did not happen within {timeout:g} s"
        time.sleep(0.01)


def _pull_gone(viewer, timeout: float) -> bool:
    """True once the viewer's own perturbation (asked through its pipe: the shared memory's copy
    also reads zero while the viewer process is starved for a second) has been zero for 0.5 s."""
    until, since = time.monotonic() + timeout, None
    while time.monotonic() < until:
        if viewer.call("perturbation").wrench.any():
            since = None
        elif since is None:
            since = time.monotonic()
        elif time.monotonic() - since > 0.5:
            return True
        time.sleep(0.05)
    return False


def _pause_when(viewer, teach, cond, timeout: float = 60.0) -> threading.Thread:
    """Press pause (through the viewer's pipe) as soon as ``cond()`` holds, from a thread of its
    own: the test's CDP calls wait for the page's frames, seconds on a loaded machine, and the
    world must not run on meanwhile."""
    def watch():
        until = time.monotonic() + timeout
        while not cond() and time.monotonic() < until:
            time.sleep(0.002)
        viewer.press("pause")
    th = threading.Thread(target=watch, daemon=True)
    th.start()
    return th


def _retry(fn, tries=5):
    """A screenshot under load can time out in the renderer: try again."""
    for i in range(tries):
        try:
            return fn()
        except Exception:  # noqa: BLE001 - selenium's timeouts
            if i == tries - 1:
                raise
            time.sleep(1.0)


# with the other wall-clock tests (a software-rendering browser and the 1 kHz loop on the wall
# clock: they disturb each other); the simulated-time tests above run anywhere
@pytest.mark.xdist_group("wall_clock_timing")
def test_a_person_teaches_in_the_browser(browser, tmp_path):
    """``liveteach teach``'s parts with a real headless Chromium: the page shows the rig, the
    reference and the panel; a Ctrl + right drag of the real mouse (CDP events) upward over the
    capped hole 1 in cycle 2 raises the person's authority, a batch is learned and the reference
    changes only in the corrected phase range; letting go hands the authority back within a
    second, and so does closing the tab in the middle of a second pull (no mouse-up ever comes:
    the viewer's stale path ends the pull, and the session goes on); the log has every tick, on
    disk too; a real click on the panel's pause button starts the world; undo (the button's
    command) goes back one version; save ends the session."""
    viewer = open_viewer("web", RigView().model, token=new_token(), quiet=True, select="master",
                         process=True)  # as the CLI: the viewer in its own process
    viewer.look_at("upright", 0.4)
    box, ready = {}, threading.Event()

    def on_ready(teaching):
        box["t"] = teaching
        box["original"] = teaching.agent.table(1).copy()  # y reference over the phase grid
        ready.set()

    # the loop sleeps most of each slot: the software-rendering browser needs the cores
    opt = TeachOptions(cycles=6, blocked=(1, 4), time_scale=0.3, start_paused=True, spin_s=2e-4)
    out = tmp_path / "s"

    def run():
        try:
            box["res"] = run_teach(out, opt, viewer=viewer, on_ready=on_ready)
        except BaseException as e:  # noqa: BLE001 - reported by the test
            box["error"] = e
            ready.set()

    th = threading.Thread(target=run, daemon=True)
    th.start()
    try:
        assert ready.wait(120) and "error" not in box, box.get("error")
        teach = box["t"]
        browser.get(viewer.url)
        deadline = time.monotonic() + 40
        while True:  # the page shows the rig (handle) and the reference (green path)
            scene = _scene(_retry(lambda: _screenshot(browser)))
            # (the reference is a 1-pixel line on the page: 18 of its pixels on this view)
            if scene.std() > 8 and _yellow(scene) > 30 and _green(scene) > 10:
                break
            assert time.monotonic() < deadline, (
                f"the page shows no scene: std {scene.std():.1f}, {_yellow(scene)} handle and "
                f"{_green(scene)} reference pixels; refused {viewer.refused}")
            time.sleep(0.5)
        assert teach.shown.t == 0.0 and teach.paused   # waiting for the person
        # the person starts the world with the panel's pause button: a real click
        _retry(lambda: browser.execute_cdp_cmd("Input.dispatchMouseEvent", {
            "type": "mousePressed", "x": PAUSE_BUTTON[0], "y": PAUSE_BUTTON[1],
            "button": "left", "buttons": 1, "clickCount": 1}))
        _retry(lambda: browser.execute_cdp_cmd("Input.dispatchMouseEvent", {
            "type": "mouseReleased", "x": PAUSE_BUTTON[0], "y": PAUSE_BUTTON[1],
            "button": "left", "buttons": 0, "clickCount": 1}))
        until = time.monotonic() + 20
        while teach.paused and time.monotonic() < until:
            time.sleep(0.02)
        assert not teach.paused, "the click on the panel's pause button did not register"
        T = teach.loop.period
        # the person takes the handle at the end of cycle 1 (Ctrl + right button on it: the
        # page sends its input with its frames, so the grab lands a few frames later) ...
        _wait(lambda: teach.shown.t >= 0.97 * T or not th.is_alive(), "cycle 1's end")
        assert th.is_alive(), box.get("error")
        viewer.press("pause")  # (the person pauses to take the handle at leisure)
        _wait(lambda: teach.paused, "the pause")
        def cdp(*a):
            return _retry(lambda: browser.execute_cdp_cmd(*a))

        w, h = browser.execute_script("return [window.innerWidth, window.innerHeight]")
        # right of the panel (its size is ImGui's, not ours): the handle is selected already,
        # so a Ctrl + right drag anywhere in the scene pulls it. The pointer goes there first
        # (from the pause button: a press where the panel last saw the pointer is the panel's)
        x, y0 = 3 * w // 4, 2 * h // 3

        def grab(what: str) -> int:
            """Ctrl + right press at (x, y0) and up until the loop sees the pull (the world
            paused), then the world resumes; the pointer's y."""
            cdp("Input.dispatchMouseEvent", {"type": "mouseMoved", "x": x, "y": y0,
                                             "button": "none", "buttons": 0})
            time.sleep(1.0)
            _key(browser, True)
            cdp("Input.dispatchMouseEvent", {"type": "mousePressed", "x": x, "y": y0,
                                             "button": "right", "buttons": 2, "clickCount": 1,
                                             "modifiers": CTRL})
            y, until = y0, time.monotonic() + 30
            while not viewer.wrench("master").any() and time.monotonic() < until:
                y -= 1
                cdp("Input.dispatchMouseEvent", {"type": "mouseMoved", "x": x, "y": y,
                                                 "button": "right", "buttons": 2,
                                                 "modifiers": CTRL})
                time.sleep(0.1)
            assert viewer.wrench("master").any(), f"the {what} never reached the handle"
            viewer.press("pause")
            _wait(lambda: not teach.paused, "the resume")
            return y

        def pull(y: int, until, reach: int, step: int) -> int:
            """Drag up by ``step`` px per 50 ms, at most ``reach`` px above y0, until the world
            is paused, which ``until()`` does (from a thread: CDP calls wait for frames)."""
            _pause_when(viewer, teach, until)
            while not teach.paused:
                if y > y0 - reach:
                    y -= step
                    cdp("Input.dispatchMouseEvent", {"type": "mouseMoved", "x": x, "y": y,
                                                     "button": "right", "buttons": 2,
                                                     "modifiers": CTRL})
                time.sleep(0.05)
            return y

        y = grab("drag")
        # ... and over hole 1 in cycle 2 pulls it up, letting go once it has the authority or
        # hole 1's slot is over (the first quarter of the cycle; longer pulls on a slow page
        # would correct the whole cycle, leaving no phase outside the corrections to compare).
        # The world is held while the page takes the mouse-up (seconds on a loaded machine)
        y = pull(y, lambda: teach.shown.t >= 1.3 * T
                 or (teach.shown.gamma[1] > 0.75 and teach.shown.t > 1.1 * T), 80, 6)
        cdp("Input.dispatchMouseEvent", {"type": "mouseReleased", "x": x, "y": y,
                                         "button": "right", "buttons": 0, "modifiers": CTRL})
        _key(browser, False)
        # (the release reaches the viewer with the page's next frame)
        assert _pull_gone(viewer, 20), "the mouse-up did not end the pull in 20 s"
        viewer.press("pause")
        _wait(lambda: not teach.paused, "the resume")
        t_release = teach.shown.t
        while th.is_alive() and (teach.shown.t < t_release + 1.5
                                 or (teach.shown.updates < 1 and teach.shown.t < 2.2 * T)):
            time.sleep(0.05)
        assert teach.shown.updates >= 1, "no batch was learned from the drag"
        shot = os.environ.get("LIVETEACH_TEACH_SCREENSHOT")  # the README's docs/teach.png
        if shot:  # a wider page for the README, then the test's size again
            size = browser.get_window_size()
            browser.set_window_size(960, 640)
            time.sleep(4.0)  # the overlay's next drawing, the page's next frames
            browser.save_screenshot(shot)
            browser.set_window_size(size["width"], size["height"])
            time.sleep(2.0)
        # a second pull, over hole 4, and the tab closed in the middle of it (no mouse-up ever
        # comes): the pull ends with the page (the viewer's stale path), the authority goes
        # back, and the session goes on and loses nothing (undo and save come through the
        # viewer's pipe)
        k = teach.shown.t // T  # ... over the capped hole 4 (its slot starts at 3 T / 4)
        t_pause = (k + 0.72) * T if teach.shown.t < (k + 0.7) * T else (k + 1.72) * T
        while teach.shown.t < t_pause and th.is_alive():
            time.sleep(0.01)
        viewer.press("pause")  # (taken at leisure again)
        _wait(lambda: teach.paused, "the pause")
        t_second = teach.shown.t
        y = grab("second drag")
        # the person pulls until they have the authority (or for a second) and the page goes,
        # as a closed tab (the world held meanwhile: the page takes seconds to go)
        t_pull = teach.shown.t
        y = pull(y, lambda: teach.shown.gamma[1] > 0.6 or teach.shown.t > t_pull + 1.0, 60, 3)
        browser.execute_cdp_cmd("Page.navigate", {"url": "about:blank"})
        assert _pull_gone(viewer, 10), "the pull outlived the page by 10 s"
        viewer.press("pause")
        _wait(lambda: not teach.paused, "the resume")
        t_gone = teach.shown.t
        while teach.shown.t < t_gone + 1.5 and th.is_alive():
            time.sleep(0.05)
        assert th.is_alive(), ("the session ended before the test did: give it more cycles "
                               f"(t {teach.shown.t:.1f} s of {opt.cycles * T:.1f}; second pull "
                               f"at {t_second:.1f} s, page gone at {t_gone:.1f} s; "
                               f"{box.get('error') or box['res'].summary['person']})")
        box["learned"] = teach.agent.table(1).copy()  # (the person's corrections, all in)
        viewer.press("undo")
        _wait(lambda: teach.shown.undos >= 1, "the undo")
        viewer.press("save")
        th.join(60)
    finally:
        viewer.close()
    assert "error" not in box, box.get("error")
    s, log = box["res"].summary, box["res"].log
    # letting go (the mouse, then the closed tab), from the log: the last tick with the person's
    # force, then the first tick the authority is back under 0.5
    pulled = np.flatnonzero(np.abs(log.hand[:, 1]) > 0)
    assert pulled.size, "no hand force reached the loop"
    backs = []
    for ticks in (pulled[log.t[pulled] < t_second], pulled[log.t[pulled] >= t_second]):
        assert ticks.size, "a pull did not reach the loop"
        let_go = ticks[-1]
        under = np.flatnonzero(log.gamma[let_go:, 1] < 0.5)
        assert under.size, (f"the authority stayed with the person after letting go: "
                            f"{log.gamma[let_go, 1]:.2f} then, {log.t[-1] - log.t[let_go]:.2f} s")
        backs.append((log.gamma[let_go, 1], log.t[let_go + under[0]] - log.t[let_go]))
    n_up = s["updates"]  # (the second pull may have been learned too)
    print(f"\nteach: authority {backs[0][0]:.2f} at letting go, under 0.5 {backs[0][1]:.2f} s "
          f"later; {backs[1][0]:.2f} when the tab closed, under 0.5 {backs[1][1]:.2f} s later; "
          f"{n_up} updates; locality max {s['locality_max_mm']} mm; arcs "
          f"{s['modified_phase_ranges']}; ticks missed {s['realtime']['missed_deadlines']} of "
          f"{s['ticks_run']}")
    assert s["dominance_max"][1] > opt.threshold, s["dominance_max"]
    assert backs[0][1] < 1.0  # (from a high authority: the scripted drag's test above)
    assert backs[1][1] < 1.0  # (the authority when the tab closed: the page's frames decide)
    # nothing lost: every tick up to the save is in the log, contiguous, and on disk
    np.testing.assert_allclose(np.diff(log.t), np.diff(log.t)[0], rtol=1e-6)
    assert read_log(out).rows == len(log.t) == s["ticks_run"]
    assert n_up >= 1 and s["updates_kept"] == n_up - 1
    assert len(s["person"]["undos"]) == 1
    # what was learned changed the reference only in the corrected phase range (the session's
    # locality is the final model's, and undo took the last update back). The deliberate
    # correction over hole 1 (the first update) is held to the experiment's criterion: under
    # 1 mm beyond 0.3 rad of its arc. An update of the interrupted pull over hole 4 (the tab
    # closed mid-pull; learned only when the page's frames let the authority pass the threshold)
    # to the RMS criterion (2 mm outside the arcs): once, on a loaded machine, it changed the
    # reference by up to 1.76 mm beyond 0.3 rad of its arc
    from liveteach.learning.learner import in_arcs
    from liveteach.scenarios.peg_in_hole.criteria import (LOCALITY_MAX_MARGIN_RAD,
                                                          LOCALITY_MAX_MM, LOCALITY_RMS_MM)
    assert s["modified_phase_ranges"], "no corrected phase range"
    hist = ModelHistory(out, create=False)
    assert len(hist.versions(1)) == 1 + n_up and hist.current(1).id != hist.versions(1)[-1].id
    grid = teach.agent.phases

    def away_from(arcs, margin):
        return ~in_arcs(grid, [(lo - margin, hi + margin) for lo, hi in arcs])

    # the updates of the first pull (swapped in before the second began; one or more batches)
    first = [v for v in hist.versions(1)[1:] if v.t is not None and v.t < t_second]
    assert first, "the first pull was not learned before the second began"
    learned1 = (box["learned"] if len(first) == n_up
                else teach.agent.tabulate(hist.model(first[-1].id))[0])
    change1 = np.abs(learned1 - box["original"]) * 1e3  # mm
    away1 = away_from([tuple(v.phase_range) for v in first], LOCALITY_MAX_MARGIN_RAD)
    change = np.abs(box["learned"] - box["original"]) * 1e3  # every update, before undo
    away = away_from(s["modified_phase_ranges"], 0.0)
    rms_away = float(np.sqrt(np.mean(change[away] ** 2)))
    print(f"learned: up to {change1.max():.1f} mm by the first correction, "
          f"{change1[away1].max():.2f} mm beyond 0.3 rad of it ({away1.mean():.0%} of the "
          f"cycle); all updates {rms_away:.2f} mm RMS outside the arcs, "
          f"{change[away_from(s['modified_phase_ranges'], LOCALITY_MAX_MARGIN_RAD)].max():.2f} "
          f"mm beyond 0.3 rad")
    assert away1.mean() > 0.3 and change1[away1].max() < LOCALITY_MAX_MM
    assert change1.max() > 5.0  # (the correction itself: over hole 1, upward)
    assert rms_away < LOCALITY_RMS_MM
    assert s["locality_max_mm"] is None or s["locality_max_mm"] < 2.0


def test_the_presenter_outlives_a_failing_step_and_ends_with_the_viewer(capsys):
    """``sim.viewer.present``: a step that raises (a viewer process slow to answer) is reported
    once and the next steps still run (they forward the person's buttons); once the viewer has
    stopped, one line says so and the loop ends."""
    from liveteach.sim.viewer import present

    class _Viewer:
        running = True

        def is_running(self):
            return self.running

    v, stop, steps = _Viewer(), threading.Event(), []

    def step(n):
        steps.append(n)
        if 2 <= n < 5:
            raise TimeoutError("the viewer process did not answer within 30 s")
        if n == 8:
            v.running = False
            raise OSError("pipe closed")

    th = threading.Thread(target=present, args=(v, stop, step), kwargs={"period": 0.001})
    th.start()
    th.join(5.0)
    alive = th.is_alive()
    stop.set()
    assert not alive and steps == list(range(9))
    err = capsys.readouterr().err.splitlines()
    assert err == ["liveteach: the view is not updated: TimeoutError: the viewer process did "
                   "not answer within 30 s",
                   "liveteach: the view is not updated: OSError: pipe closed",
                   "liveteach: the viewer has stopped; the session goes on without it"]


def test_viewer_keys_reach_a_keyboard_device():
    """The page's arrow and page keys (``key NAME down|up``) and the desktop window's presses
    (``press NAME``) go to a keyboard input device; the session's own commands are queued."""
    from liveteach.devices.hands import KeyboardHand
    from liveteach.scenarios.peg_in_hole.teach import Teaching

    t = Teaching.__new__(Teaching)
    t.hand = KeyboardHand(force=2.0, ramp=0.25)
    import collections
    t._queue = collections.deque()
    t._from_viewer("key pageup down")
    t.hand.hand_force(0.0)
    np.testing.assert_allclose(t.hand.hand_force(0.25), [0.0, 2.0, 0.0])  # lifts, ramped
    t._from_viewer("key pageup up")
    np.testing.assert_allclose(t.hand.hand_force(0.5), [0.0, 0.0, 0.0])
    t._from_viewer("press left")
    t.hand.hand_force(0.5)
    np.testing.assert_allclose(t.hand.hand_force(0.75), [-2.0, 0.0, 0.0])
    t._from_viewer("undo")
    t._from_viewer("key nonsense")  # ignored
    assert list(t._queue) == ["undo"]


def test_cli_refuses_bad_options_in_one_line(tmp_path, capsys):
    from liveteach.cli import main
    out = str(tmp_path / "s")
    cases = [(["peg-in-hole", "--host", "0.0.0.0"], ("0.0.0.0", "token")),
             (["peg-in-hole", "--cycles", "0"], ("cycles",)),
             (["peg-in-hole", "--device", "trackball"], ("trackball", "keyboard")),
             (["goal-refinement", "--device", "keyboard"], ("--device keyboard",)),
             (["peg-in-hole", "--rt-priority", "100"], ("rt_priority",)),
             (["nullspace", "--rt-priority", "100"], ("rt_priority", "1", "99"))]
    for (task, *opts), words in cases:
        assert main(["teach", task, "--out", out, *opts]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and all(w in err[0] for w in words), (task, opts, err)
    assert not (tmp_path / "s").exists()   # nothing started


def test_a_device_unplugged_stops_safely(tmp_path, capsys):
    """An input device that goes away mid-session (``DeviceLost``) is a safe stop with a
    one-line message: the slave brought to rest, the session saved with the reason."""
    from liveteach.devices.hands import DeviceLost

    class Unplugged(SpringHand):
        def hand_force(self, t, pos, vel):
            if t >= 1.0:
                raise DeviceLost("SpaceMouse unplugged: plug it back in and restart "
                                 "`liveteach teach`, or use --device mouse")
            return np.zeros(3)

    hand = Unplugged()
    res = run_teach(tmp_path / "s", TeachOptions(cycles=1, time_scale=0.4, realtime=False),
                    hand=hand, on_ready=hand.ready)
    s = res.summary
    assert s["stopped"]["reason"].startswith("input device lost: SpaceMouse unplugged")
    assert s["person"]["stopped"] == s["stopped"]["reason"]
    assert 1.0 <= s["stopped"]["t_s"] < 1.002 and s["stopped"]["halted_t_s"] < 1.5
    assert s["simulated_s"] < s["stopped"]["halted_t_s"] + 0.21   # settled, then ended
    assert np.abs(np.diff(res.log.slave[-20:], axis=0) / 1e-3).max() < 1e-3  # at rest (m/s)
    assert "SpaceMouse unplugged" in capsys.readouterr().err


@pytest.mark.xdist_group("wall_clock_timing")
def test_ctrl_c_of_the_teach_command_keeps_the_session(tmp_path):
    """``liveteach teach`` as a person runs it, stopped with Ctrl + C (SIGINT) in the middle of
    the supervised execution on the wall clock: it says where the session is and exits 130; the
    folder keeps what was done (the log on disk up to the interrupt, the history the
    `liveteach history` command reads)."""
    import os
    import signal
    import subprocess
    import sys

    out = tmp_path / "s"
    env = dict(os.environ, PYTHONUNBUFFERED="1", MPLBACKEND="Agg")
    cmd = [sys.executable, "-m", "liveteach.cli", "teach", "peg-in-hole", "--viewer", "none",
           "--out", str(out), "--time-scale", "0.3", "--cycles", "3", "--rt-priority", "0"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + 90
        while not (out / "log" / "chunk_000001.npz").exists():  # 2 s of the execution on disk
            assert p.poll() is None and time.monotonic() < deadline, p.communicate()
            time.sleep(0.05)
        # a child started with SIGINT ignored or blocked (both are inherited from the test's
        # process) cannot be stopped this way: say so instead of a bare exit code
        status = {line.split(":")[0]: line.split()[1] for line in open(f"/proc/{p.pid}/status")
                  if line.startswith(("SigIgn:", "SigBlk:"))}
        for what, mask in status.items():
            assert not int(mask, 16) & (1 << (signal.SIGINT - 1)), f"SIGINT in the command's {what}"
        sent = time.monotonic()
        p.send_signal(signal.SIGINT)
        stdout, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, (err, stdout[:300], f"exited {time.monotonic() - sent:.1f} s "
                                 f"after the SIGINT", read_log(out).rows)
    assert err.strip().splitlines()[-1] == ("liveteach teach: interrupted; the session so far is "
                                            f"in {out}")
    assert stdout == ""  # no summary of a session that did not end
    log = read_log(out)
    T = 18.63 * 0.3  # the cycle at this time scale, s (about)
    # every tick up to the interrupt (the last part flushed at the interrupt), under 3 cycles;
    # how many ticks ran by the second flush depends on the machine's load (1,382 once in CI)
    assert log.chunks >= 2 and 500 <= log.rows < 3 * T * 1000
    np.testing.assert_allclose(np.diff(log["t"]), 1e-3, atol=1e-9)
    hist = subprocess.run([sys.executable, "-m", "liveteach.cli", "history", str(out)],
                          capture_output=True, text=True, env=env, timeout=60)
    assert hist.returncode == 0, hist.stderr
    assert [line.split()[-1] for line in hist.stdout.splitlines()[1:]] == ["x", "y", "z"]


def test_undo_mid_correction_then_the_session_is_resumed_from_its_current_versions(tmp_path):
    """A session where the person presses undo in the middle of a correction, then its resume.
    The session goes on where it was: --resume starts from the versions current in its history,
    without a new demonstration; the person's new corrections become versions after the old
    ones, and the first session's summary and figures stay."""
    out = tmp_path / "s"
    box = {"sent": False}

    class Hand(SpringHand):  # presses undo in the middle of its pull
        def hand_force(self, t, pos, vel):
            if t >= 1.15 * self.T and not box["sent"]:
                box["sent"] = True
                box["t"].command("undo")
            return super().hand_force(t, pos, vel)

    hand = Hand(cycle=1, window=(0.06, 0.30))  # undo at 0.15: the pull goes on after it

    def ready(teaching):
        hand.ready(teaching)
        box["t"] = teaching

    first = run_teach(out, TeachOptions(cycles=2, blocked=(1,), realtime=False, time_scale=0.4),
                      hand=hand, on_ready=ready).summary
    # Undo while the person still corrects (the samples being buffered) undoes that correction:
    # it is dropped, nothing landed is reverted, the log says how many points were dropped; the
    # rest of the pull after the undo is learned on release.
    (undo,) = first["person"]["undos"]
    assert undo["version"] is None and undo["dropped_in_progress"] > 0
    hist = ModelHistory(out, create=False)
    assert not any(e["kind"] == "revert" for e in hist.events)
    events = [e for e in read_log(out).events if e["kind"] == "undo"]
    assert [e["dropped_points"] for e in events] == [undo["dropped_in_progress"]]
    before = [r.id for r in hist.versions()]
    current_y = hist.current(1).id
    assert first["updates"] >= 1 and current_y > 2
    summary_json = (out / "summary.json").read_bytes()
    demo_chunks = sorted(p.name for p in (out / "demo").iterdir())
    hand2 = SpringHand(cycle=0, window=(0.06, 0.21))
    res = run_teach(out, TeachOptions(cycles=1, blocked=(1,), realtime=False, time_scale=0.4),
                    hand=hand2, on_ready=hand2.ready, resume=True)
    s = res.summary
    assert s["resume"] == 1 and (out / "resume_01.json").exists()
    assert (out / "resume_01_fig4.png").exists() and (out / "summary.json").read_bytes() == \
        summary_json
    assert sorted(p.name for p in (out / "demo").iterdir()) == demo_chunks  # no new demonstration
    hist = ModelHistory(out, create=False)
    new = [r for r in hist.versions() if r.id not in before]
    assert [r.id for r in hist.versions()][:len(before)] == before  # the old versions kept
    print(f"\nresumed from y v{current_y}: new versions {[(r.id, r.parent) for r in new]}, "
          f"updates {s['updates']}")
    # the resumed session's correction descends from the version it started from
    assert s["updates"] >= 1 and new[0].parent == current_y and hist.current(1).id == new[-1].id
    events = [e for e in read_log(out).events if e["kind"] == "resume"]
    assert events[0]["from_versions"]["y"] == current_y
    assert read_config(out)["resumes"] == 1 and read_config(out)["stage"] == "done"
    with pytest.raises(TeachError, match="give one of them"):
        run_teach(out, TeachOptions(realtime=False), resume=True, force=True)
    with pytest.raises(TeachError, match="not a teaching session"):
        other = tmp_path / "o"
        from liveteach.storage.session import write_config
        write_config(other, {"scenario": "peg-in-hole", "period_s": 18.0})
        run_teach(other, TeachOptions(realtime=False), resume=True)
