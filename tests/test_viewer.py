"""The viewer seam with the real parts: MuJoCo Studio's web viewer in a real headless Chromium
(Debian's, driven by Selenium through Debian's chromedriver), and the desktop passive viewer under
Xvfb. A browser that cannot start FAILS these tests (``make browser`` installs what they need).

One module-scoped web viewer on the peg-in-hole rig's model and one browser serve all the web
tests; a thread plays the 1 kHz control loop (steps the rig, publishes its state, reads the
person's pull on the master handle), as ``liveteach teach`` will."""
import io
import json
import os
import shutil
import subprocess
import sys
import textwrap
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from liveteach.sim.rig import SimulatedRig
from liveteach.sim.viewer import (STATE_SIG, ViewerError, ViewerOptionError, WebViewer, _Guard,
                                  new_token, open_viewer)

# One xdist group, and the one the other wall-clock tests share (real-time pacing, kill timing):
# these measure latencies and keep a software-rendering browser busy, so they run neither beside
# each other nor beside those.
pytestmark = pytest.mark.xdist_group("wall_clock_timing")

from browser import launch
#: flags known to render MuJoCo Studio's page headless here (software WebGL)
CHROMIUM_FLAGS = ("--headless=new", "--no-sandbox", "--enable-unsafe-swiftshader",
                  "--use-angle=swiftshader", "--window-size=640,480", "--disable-dev-shm-usage")
CTRL = 2  # CDP modifier bit of the Control key
#: a pull crosses with the page's packet, not a frame or a tick later; the 50 ms budget itself is
#: measured by `make bench` (benchmarks/viewer_loop.py, bench_teach.py), not asserted by a test
LATENCY_S = 0.250


@pytest.fixture(scope="module")
def browser():
    driver = launch(CHROMIUM_FLAGS)
    yield driver
    driver.quit()


def test_options_are_checked():
    rig = SimulatedRig()
    with pytest.raises(ViewerOptionError, match="'0.0.0.0'.*token"):
        WebViewer(rig.model, host="0.0.0.0")
    with pytest.raises(ViewerOptionError, match="token"):
        WebViewer(rig.model, token="short")
    with pytest.raises(ViewerOptionError, match="'nope'"):
        open_viewer("nope", rig.model)
    with pytest.raises(ViewerOptionError, match="rate_hz"):
        WebViewer(rig.model, rate_hz=0)


def test_web_viewer_binds_the_asked_address_with_a_token():
    rig = SimulatedRig()
    token = new_token()
    with WebViewer(rig.model, host="0.0.0.0", token=token, quiet=True) as v:
        assert v._web.host == "0.0.0.0" and v.url.endswith(f"/?token={token}")
        with pytest.raises(urllib.error.HTTPError, match="403"):
            urllib.request.urlopen(f"http://127.0.0.1:{v.port}/", timeout=10)
        with urllib.request.urlopen(f"http://127.0.0.1:{v.port}/?token={token}", timeout=10) as r:
            assert r.status == 200
    with WebViewer(rig.model, quiet=True) as v:  # the default: this machine only, no token
        assert v._web.host == "127.0.0.1" and v.token is None
        # one page at a time, without a token too; the session passes on when the page leaves
        from websockets.exceptions import InvalidStatus
        from websockets.sync.client import connect
        state = f"ws://127.0.0.1:{v.port}/state?sid="
        with connect(state + "first"):
            with pytest.raises(InvalidStatus, match="409"):
                with connect(state + "second"):
                    pass
        time.sleep(_Guard.HOLD_S)
        with connect(state + "second"):
            with pytest.raises(InvalidStatus, match="409"):
                with connect(state + "first"):
                    pass
        with pytest.raises(ViewerError, match="already running"):  # Studio's UI is one per process
            WebViewer(rig.model, quiet=True)


class Loop:
    """The control loop's side of the seam, at ~1 kHz on a thread: step, publish, read."""

    def __init__(self, viewer, rig, body="master"):
        self.viewer, self.rig, self.body = viewer, rig, body
        self.onsets: list[float] = []   # time.monotonic() when the pull on body became nonzero
        self.releases: list[float] = []
        self.last = np.zeros(6)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        on = False
        while not self._stop.is_set():
            self.rig.step()
            self.viewer.publish(self.rig.data)
            w = self.viewer.wrench(self.body)
            now = time.monotonic()
            pulling = bool(np.abs(w).sum() > 0)
            if pulling:
                self.last = w
            if pulling != on:
                (self.onsets if pulling else self.releases).append(now)
                on = pulling
            time.sleep(0.0008)

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=5)


@pytest.fixture(scope="module")
def web(browser):
    rig = SimulatedRig()
    token = new_token()
    viewer = WebViewer(rig.model, token=token, quiet=True)
    viewer.select("master")
    viewer.look_at("master", 0.25)
    loop = Loop(viewer, rig)
    browser.get(viewer.url)
    yield viewer, loop, browser
    loop.stop()
    viewer.close()


def _screenshot(driver) -> np.ndarray:
    from PIL import Image
    return np.asarray(Image.open(io.BytesIO(driver.get_screenshot_as_png())).convert("RGB"),
                      dtype=float)


def _scene(img):
    """The middle of the page (inside the toolbar and the status bar): where the scene is."""
    h, w, _ = img.shape
    return img[int(0.2 * h):int(0.8 * h), int(0.15 * w):int(0.85 * w)]


def _yellow(img) -> int:
    """Pixels of the master handle's colour (rgba 0.9 0.9 0.2, lit)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(np.sum((r > 120) & (g > 120) & (b < 0.6 * r)))


def _wait_packets(viewer, n, timeout=5.0):
    """Wait until the server has received ``n`` more input packets from the page."""
    start = len(viewer.input_times) and viewer.input_times[-1]
    until = time.monotonic() + timeout
    while time.monotonic() < until:
        if sum(1 for t in list(viewer.input_times) if t > start) >= n:
            return
        time.sleep(0.005)


_RENDERED: list = []  # the first screenshot that showed the scene (the page stays open)


def _wait_rendered(web):
    """Wait until the page shows the scene: the middle of the page varies and shows the master
    handle (the camera looks at it)."""
    viewer, loop, driver = web
    if _RENDERED and driver.current_url == viewer.url:
        return _RENDERED[0]
    deadline = time.monotonic() + 25
    while True:
        scene = _scene(_screenshot(driver))
        if scene.std() > 8.0 and _yellow(scene) > 100:
            _RENDERED[:] = [scene]
            return scene
        if time.monotonic() > deadline:
            pytest.fail(f"the page shows no scene after 25 s: pixel std {scene.std():.1f}, "
                        f"{_yellow(scene)} handle-coloured pixels; refused: {viewer.refused}")
        time.sleep(0.5)


def test_page_renders_the_rig(web):
    viewer, loop, driver = web
    scene = _wait_rendered(web)
    print(f"\nscene: pixel std {scene.std():.1f}, {_yellow(scene)} handle-coloured pixels")
    # the real page went through the token: the URL's token became the cookie that let the
    # model, the scripts and both WebSockets through
    assert not viewer.refused


def _key(driver, down):
    driver.execute_cdp_cmd("Input.dispatchKeyEvent", {
        "type": "rawKeyDown" if down else "keyUp", "key": "Control", "code": "ControlLeft",
        "windowsVirtualKeyCode": 17, "modifiers": CTRL if down else 0})


def _drag(driver, viewer, loop):
    """Ctrl + right drag from the middle of the page (real mouse events, through CDP) until the
    loop sees a pull; returns (onset, the times the page handled each move, last x, last y)."""
    cdp = driver.execute_cdp_cmd
    # page-side clock of the mouse events the page handled (epoch ms)
    driver.execute_script("""window.__lt = [];
        window.addEventListener('mousemove', e => { if (e.ctrlKey && e.buttons)
            window.__lt.push(performance.timeOrigin + performance.now()); }, true);""")
    w, h = driver.execute_script("return [window.innerWidth, window.innerHeight]")
    x, y = w // 2, h // 2
    _key(driver, True)
    cdp("Input.dispatchMouseEvent", {"type": "mousePressed", "x": x, "y": y, "button": "right",
                                     "buttons": 2, "clickCount": 1, "modifiers": CTRL})
    # the page sends its input with its frames, and ImGui takes one input event per UI frame
    # (its trickled event queue): let the key and the press land before moving
    _wait_packets(viewer, 2)
    n0 = len(loop.onsets)
    moved = []  # time.monotonic() at which the page had handled each move
    offset = time.time() - time.monotonic()
    for k in range(1, 9):
        x, y = x + 12, y - 6
        cdp("Input.dispatchMouseEvent", {"type": "mouseMoved", "x": x, "y": y,
                                         "button": "right", "buttons": 2, "modifiers": CTRL})
        handled = driver.execute_script("return window.__lt")
        moved.append(handled[-1] / 1e3 - offset if handled else time.monotonic())
        until = time.monotonic() + 1.5
        while len(loop.onsets) == n0 and time.monotonic() < until:
            time.sleep(0.002)
        if len(loop.onsets) > n0:
            return loop.onsets[n0], moved, x, y
    pytest.fail("no force reached the master handle after 8 Ctrl+drag moves")


def _until_released(loop, n, timeout):
    until = time.monotonic() + timeout
    while len(loop.releases) == n and time.monotonic() < until:
        time.sleep(0.005)
    return len(loop.releases) > n


def test_ctrl_drag_reaches_the_named_body(web):
    """A Ctrl + right drag of the real mouse pulls the preselected master handle; the pull
    reaches the control loop as a nonzero force on ``master`` with the page's packet that
    carried the drag (the budget, 50 ms, is `make bench`'s row), and falls to zero when the
    mouse lets go."""
    viewer, loop, driver = web
    _wait_rendered(web)
    onset, moved, x, y = _drag(driver, viewer, loop)
    force = loop.last.copy()
    # the pull is on the named body, and on no other body
    assert viewer.perturbation().body == "master"
    assert np.linalg.norm(force[:3]) > 1e-3
    others = np.delete(viewer.mirror.xfrc_applied, viewer.body_id("master"), axis=0)
    assert not others.any()

    # which move did it: the last one the page handled before the force appeared
    cause = max(t for t in moved if t <= onset)
    packets = np.array(viewer.input_times)
    sent = packets[(packets >= cause) & (packets <= onset)]
    assert sent.size, "no input packet arrived between the drag and the force"
    # the packet whose UI frame computed the pull: the last one before the force appeared
    seam = onset - sent[-1]
    end_to_end = onset - cause
    print(f"\ndrag -> force: {1e3 * seam:.1f} ms from the page's input packet to the loop; "
          f"{1e3 * end_to_end:.1f} ms from the page's mouse event ({sent.size} packets, page "
          f"frames {1e3 * np.median(np.diff(packets[-20:])):.0f} ms apart); force {force[:3]} N")
    assert seam < LATENCY_S, f"the drag took {1e3 * seam:.1f} ms from the server to the loop"

    # letting go: a mouse that lets go pulls nothing
    n1 = len(loop.releases)
    let_go = time.monotonic()
    driver.execute_cdp_cmd("Input.dispatchMouseEvent", {
        "type": "mouseReleased", "x": x, "y": y, "button": "right", "buttons": 0,
        "modifiers": CTRL})
    _key(driver, False)
    assert _until_released(loop, n1, 5.0) and not viewer.wrench("master").any()
    print(f"let go -> zero force in the loop after {1e3 * (loop.releases[n1] - let_go):.0f} ms")


def test_second_browser_refused_and_token_checked(web):
    viewer, loop, driver = web
    _wait_rendered(web)
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect
    base = f"127.0.0.1:{viewer.port}"
    cookie = {"Cookie": f"liveteach_token={viewer.token}"}
    # a second page (another session id), with the right token, while the first is connected
    for path in ("/state", "/ui"):
        with pytest.raises(InvalidStatus, match="409"):
            with connect(f"ws://{base}{path}?sid=second-browser", additional_headers=cookie):
                pass
    # no token, a wrong token: nothing is served, not even the page
    for url in (f"http://{base}/", f"http://{base}/model", f"http://{base}/?token={'x' * 32}"):
        with pytest.raises(urllib.error.HTTPError, match="403"):
            urllib.request.urlopen(url, timeout=10)
    with pytest.raises(InvalidStatus, match="403"):
        with connect(f"ws://{base}/state?sid=no-token"):
            pass
    # the token in the URL opens the page and sets the cookie
    with urllib.request.urlopen(f"http://{base}/?token={viewer.token}", timeout=10) as r:
        assert r.status == 200
        assert r.headers["Set-Cookie"].startswith(f"liveteach_token={viewer.token};")
        assert "HttpOnly" in r.headers["Set-Cookie"]
    # the first page still drives the view (its pulls still arrive)
    assert viewer.is_running()
    assert "second browser /state" in viewer.refused and "second browser /ui" in viewer.refused


def test_publish_is_a_copy_and_sync_is_off_the_loop(web):
    viewer, loop, driver = web
    rig = SimulatedRig()
    n = 5000
    t0 = time.perf_counter()
    for _ in range(n):
        viewer.publish(rig.data)
        viewer.wrench("master")
    per_tick = (time.perf_counter() - t0) / n
    syncs = np.array(viewer.sync_seconds)
    print(f"\npublish + wrench {1e6 * per_tick:.1f} us per tick; viewer sync median "
          f"{1e3 * np.median(syncs):.2f} ms, p99 {1e3 * np.percentile(syncs, 99):.2f} ms "
          f"({syncs.size} syncs)")
    # (what publish + wrench cost the loop is measured by benchmarks/viewer_loop.py, not here)
    assert syncs.size > 10
    # what publish copies is the state the mirror gets: qpos, qvel, mocap, time, ctrl
    import mujoco
    assert STATE_SIG & int(mujoco.mjtState.mjSTATE_QPOS)
    assert not STATE_SIG & int(mujoco.mjtState.mjSTATE_XFRC_APPLIED)


def test_tab_closed_mid_drag_lets_go(web):
    """The page goes away in the middle of a drag (no mouse-up ever comes): the pull falls to
    zero soon after leaving the page (no UI frame refreshes it; ``WebViewer.stale_s``)."""
    viewer, loop, driver = web
    _wait_rendered(web)
    _drag(driver, viewer, loop)
    n = len(loop.releases)
    closed = time.monotonic()
    driver.get("about:blank")
    assert _until_released(loop, n, 5.0), "the pull outlived the page by 5 s"
    gone = [t for t, what, path, _ in viewer.sockets if what == "close" and path == "/ui"
            and t >= closed]
    assert gone, "the page's /ui socket did not close"
    print(f"\npage closed mid-drag: its /ui socket closed {1e3 * (gone[0] - closed):.0f} ms "
          f"after leaving the page, the pull fell to zero {1e3 * (loop.releases[n] - gone[0]):.0f}"
          " ms later")
    # once the page is gone, the pull lasts at most stale_s and one refresh
    assert loop.releases[n] - gone[0] < viewer.stale_s + 0.2
    _key(driver, False)


DESKTOP_CHECK = textwrap.dedent("""
    import json, time
    import mujoco, numpy as np
    from liveteach.sim.rig import SimulatedRig
    from liveteach.sim.viewer import open_viewer
    rig = SimulatedRig()
    v = open_viewer("desktop", rig.model, select="master")
    v.look_at("master", 0.25)
    for _ in range(50):
        rig.step(); v.publish(rig.data); time.sleep(0.001)
    time.sleep(0.2)
    m, p = rig.model, v.perturb
    # what a Ctrl + right drag does in the window: start a translation at the selected body
    # (mjv_initPerturb) and move its reference point (here 20 mm along x, 10 mm along z)
    scn, cam, opt = mujoco.MjvScene(m, 100), mujoco.MjvCamera(), mujoco.MjvOption()
    with v._handle.lock():
        mujoco.mjv_updateScene(m, v.mirror, opt, None, cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
        mujoco.mjv_initPerturb(m, v.mirror, scn, p)
        p.active = int(mujoco.mjtPertBit.mjPERT_TRANSLATE)
        p.refselpos[:] = p.refselpos + [0.02, 0.0, 0.01]
        t0 = time.monotonic()
    while not v.wrench("master").any() and time.monotonic() - t0 < 2:
        rig.step(); v.publish(rig.data); time.sleep(0.001)
    latency = time.monotonic() - t0
    force = v.wrench("master").tolist()
    body = v.perturbation().body
    with v._handle.lock():
        p.active = 0
    time.sleep(0.3)
    released = v.wrench("master").tolist()
    v.close()
    print(json.dumps(dict(force=force, body=body, latency=latency, released=released,
                          mass=float(m.body_subtreemass[v.body_id("master")]))))
""")


def test_desktop_viewer_under_xvfb():
    """launch_passive in a window on Xvfb (its own process, as GLFW wants): a perturbation of
    the preselected master handle comes back as the spring force MuJoCo computes for it."""
    xvfb_run = shutil.which("xvfb-run")
    if xvfb_run is None:
        pytest.fail("xvfb-run not found: run `make browser` (apt-get install xvfb)",
                    pytrace=False)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    env.pop("DISPLAY", None)
    out = subprocess.run([xvfb_run, "-a", "-s", "-screen 0 800x600x24", sys.executable, "-c",
                          DESKTOP_CHECK], capture_output=True, text=True, timeout=60, env=env)
    assert out.returncode == 0, f"the desktop viewer failed under Xvfb:\n{out.stderr[-2000:]}"
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["body"] == "master"
    # mjv_applyPerturbForce's translation spring: f = 100 * mass * (reference - point)
    np.testing.assert_allclose(r["force"][:3], 100 * r["mass"] * np.array([0.02, 0.0, 0.01]),
                               rtol=1e-6)
    print(f"\ndesktop: perturbation -> force in the loop after {1e3 * r['latency']:.1f} ms")
    assert r["latency"] < LATENCY_S
    assert not any(r["released"])
