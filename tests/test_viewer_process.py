"""The viewer in its own process (``liveteach.sim.viewer_process``) with the real parts: the web
viewer runs in a spawned child, a real headless Chromium drags the master handle (CDP Ctrl+drag,
the helpers of ``tests/test_viewer.py``), and a thread plays the 1 kHz loop through the shared
memory (publish, wrench). Errors cross the process boundary as the same classes; a parent killed
with SIGKILL leaves no child serving."""
import multiprocessing
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time

import mujoco
import numpy as np
import pytest

from liveteach.sim.rig import SimulatedRig
from liveteach.sim.viewer import Viewer, ViewerError, ViewerOptionError, new_token, open_viewer
from liveteach.sim.viewer_process import ProcessViewer, _forward_viewer_api, decode, encode
from test_viewer import (_RENDERED, LATENCY_S, Loop, _drag, _until_released,  # noqa: F401
                         _wait_rendered, browser)

pytestmark = pytest.mark.xdist_group("wall_clock_timing")


def _viewer_children() -> list:
    return [p for p in multiprocessing.active_children() if p.name.startswith("liveteach-")]


def _free_port() -> int:
    """A port the system has free now: not 8080 and up, where a page that an earlier, killed test
    run left open may still be knocking (it would count as a second browser)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def web(browser):
    rig = SimulatedRig()
    viewer = open_viewer("web", rig.model, port=_free_port(), token=new_token(), select="master",
                         quiet=True, process=True)
    viewer.look_at("master", 0.25)
    loop = Loop(viewer, rig)
    # test_viewer's helper remembers the first page it saw render (one viewer per run there):
    # this module's page has to render on its own
    _RENDERED.clear()
    browser.get(viewer.url)
    yield viewer, loop, browser
    loop.stop()
    viewer.close()
    assert not _viewer_children()


def test_ctrl_drag_through_the_child_reaches_wrench(web):
    """A real Ctrl + right drag in the page pulls the master handle in the child's viewer; the
    pull reaches the loop's ``wrench`` (shared memory) with the page's input packet (the 50 ms
    budget is `make bench`'s row),
    equals what the child's viewer holds, and falls to zero when the mouse lets go."""
    viewer, loop, driver = web
    assert isinstance(viewer, ProcessViewer) and isinstance(viewer, Viewer)
    assert viewer.pid != os.getpid() and viewer.url.endswith(f"/?token={viewer.token}")
    _wait_rendered(web)
    assert not viewer.refused  # forwarded: WebViewer's property, read in the child
    onset, moved, x, y = _drag(driver, viewer, loop)
    master = viewer.body_id("master")
    assert viewer.perturbation().body == "master"
    force = viewer.wrench("master")
    assert np.linalg.norm(force[:3]) > 1e-3
    for i in range(rig_nbody(viewer)):
        if i != master:
            assert not viewer.wrench(i).any()
    # the same pull on both sides of the pipe (the mouse holds still: the pull is steady)
    for _ in range(20):
        here, there = viewer.wrench("master"), viewer.call("wrench", "master")
        if np.array_equal(here, there):
            break
        time.sleep(0.02)
    np.testing.assert_array_equal(here, there)
    np.testing.assert_array_equal(viewer.mirror.xfrc_applied[master], here)
    packets = np.array(viewer.input_times)
    cause = max(t for t in moved if t <= onset)
    sent = packets[(packets >= cause) & (packets <= onset)]
    assert sent.size, "no input packet arrived between the drag and the force"
    seam = onset - sent[-1]
    print(f"\nprocess viewer: drag -> force {1e3 * seam:.1f} ms from the page's input packet to "
          f"the loop, {1e3 * (onset - cause):.1f} ms from the page's mouse event")
    assert seam < LATENCY_S, f"the drag took {1e3 * seam:.1f} ms from the server to the loop"

    n = len(loop.releases)
    driver.execute_cdp_cmd("Input.dispatchMouseEvent", {
        "type": "mouseReleased", "x": x, "y": y, "button": "right", "buttons": 0,
        "modifiers": 2})
    driver.execute_cdp_cmd("Input.dispatchKeyEvent", {
        "type": "keyUp", "key": "Control", "code": "ControlLeft", "windowsVirtualKeyCode": 17,
        "modifiers": 0})
    assert _until_released(loop, n, 5.0) and not viewer.wrench("master").any()
    assert viewer.perturbation().body == ""


def rig_nbody(viewer) -> int:
    return viewer.model.nbody


def test_forwarded_calls_and_errors_cross(web, monkeypatch):
    viewer, loop, driver = web
    # a method of the child's viewer, an attribute read and set there
    assert viewer.call("body_id", "master") == viewer.body_id("master")
    stale = viewer.stale_s
    viewer.stale_s = 0.4
    assert viewer.stale_s == 0.4
    viewer.stale_s = stale
    assert len(viewer.sync_seconds) > 10
    # errors in the child come back as the same class, with the child's message
    with pytest.raises(ViewerOptionError, match="no body 'nope'"):
        viewer.select("nope")
    with pytest.raises(AttributeError, match="no_such_method"):
        viewer.call("no_such_method")
    with pytest.raises(TypeError, match="MjData is not plain data"):
        viewer.call("publish", mujoco.MjData(viewer.model))
    # a method added to Viewer later is forwarded (not run on the parent's side)
    monkeypatch.setattr(Viewer, "shout", lambda self, text: text.upper(), raising=False)
    monkeypatch.setattr(ProcessViewer, "shout", None, raising=False)
    delattr(ProcessViewer, "shout")
    _forward_viewer_api()
    with pytest.raises(AttributeError, match="'WebViewer' object has no attribute 'shout'"):
        viewer.shout("hello")  # the child's viewer is the old class: the call did cross
    assert viewer.is_running()


def test_published_state_is_the_mirror_and_the_loop_path_is_cheap(web):
    """What the loop publishes is what the child's mirror shows (read back through the pipe);
    publish + wrench cost a few microseconds per tick. Stops the module's loop: keep it last."""
    viewer, loop, driver = web
    loop.stop()
    rig = loop.rig
    rng = np.random.default_rng(17)
    rig.data.qpos[:] = rig.data.qpos + rng.uniform(-0.01, 0.01, rig.model.nq)
    rig.data.qvel[:] = rng.uniform(-0.1, 0.1, rig.model.nv)
    rig.data.ctrl[:] = rng.uniform(-0.5, 0.5, rig.model.nu)
    rig.data.time = 123.456
    viewer.publish(rig.data)
    until = time.monotonic() + 3.0
    while True:
        mirror = viewer.mirror
        if mirror.time == rig.data.time or time.monotonic() > until:
            break
        time.sleep(0.02)
    assert mirror.time == 123.456
    np.testing.assert_array_equal(mirror.qpos, rig.data.qpos)
    np.testing.assert_array_equal(mirror.qvel, rig.data.qvel)
    np.testing.assert_array_equal(mirror.ctrl, rig.data.ctrl)
    np.testing.assert_array_equal(mirror.mocap_pos, rig.data.mocap_pos)

    n = 5000
    t0 = time.perf_counter()
    for _ in range(n):
        viewer.publish(rig.data)
        viewer.wrench("master")
    per_tick = (time.perf_counter() - t0) / n
    # (printed only: what it costs the loop is benchmarks/viewer_loop.py's, not a test's)
    print(f"\nprocess viewer: publish + wrench {1e6 * per_tick:.1f} us per tick")
    driver.get("about:blank")  # the page is done: spare the cores for the tests below


def test_start_errors_cross_and_the_child_is_reaped():
    model = SimulatedRig().model
    before = {p.pid for p in _viewer_children()}  # the module's viewer, if it runs
    with pytest.raises(ViewerOptionError, match="'0.0.0.0'.*token"):
        open_viewer("web", model, host="0.0.0.0", process=True)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ViewerError, match=f"Port {port} is already in use"):
            open_viewer("web", model, port=port, quiet=True, process=True)
    with pytest.raises(ViewerOptionError, match="plain data"):
        ProcessViewer("web", model, host=object())
    assert {p.pid for p in _viewer_children()} == before


def test_plain_data_round_trip():
    from liveteach.sim.viewer import Perturbation
    value = {"a": [1, 2.5, "x", None, (True, b"raw")], "nd": np.arange(6.0).reshape(2, 3),
             "p": Perturbation("master", np.ones(6), 1.5), 3: {4, 5}}
    back = decode(encode(value))
    np.testing.assert_array_equal(back["nd"], value["nd"])
    assert back["nd"].dtype == np.float64 and back["a"] == value["a"] and back[3] == {4, 5}
    assert back["p"].body == "master" and back["p"].received == 1.5
    with pytest.raises(TypeError, match="not plain data"):
        encode({"f": open})


KILLED_PARENT = textwrap.dedent("""
    import sys, time
    from liveteach.sim.rig import SimulatedRig
    from liveteach.sim.viewer import open_viewer
    v = open_viewer("web", SimulatedRig().model, port=int(sys.argv[1]), quiet=True, process=True)
    print("viewer", v.pid, v.port, flush=True)
    time.sleep(60)
""")


def _gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")  # a zombie serves nothing
    except FileNotFoundError:
        return True


def test_a_parent_killed_with_sigkill_leaves_no_child():
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    parent = subprocess.Popen([sys.executable, "-c", KILLED_PARENT, str(_free_port())], stdout=subprocess.PIPE,
                              stderr=subprocess.DEVNULL, text=True, env=env)
    try:
        for line in parent.stdout:  # the child writes to the same stdout (Studio's lines)
            if line.startswith("viewer "):
                break
        else:
            pytest.fail("the parent process did not start its viewer")
        pid, port = map(int, line.split()[1:])
        assert not _gone(pid)
        socket.create_connection(("127.0.0.1", port), timeout=5).close()  # it serves
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=10)
        killed = time.monotonic()
        while not _gone(pid) and time.monotonic() - killed < 5.0:
            time.sleep(0.05)
        assert _gone(pid), "the viewer process outlived its killed parent by 5 s"
        print(f"\nprocess viewer: gone {1e3 * (time.monotonic() - killed):.0f} ms after its "
              "parent's SIGKILL")
        with pytest.raises(OSError):
            socket.create_connection(("127.0.0.1", port), timeout=2).close()
    finally:
        if parent.poll() is None:
            parent.kill()
