"""``liveteach teach`` with a real headless browser on the page: the 1 kHz loop's missed
deadlines with the page open against the same session without a viewer, the time from a
Ctrl + drag's mouse event (dispatched through CDP) to the first tick with a hand force, and the
part of it from the page's input packet that carried the drag (what liveteach adds to the
browser's own frame). Three page sessions: the loop at normal priority, under SCHED_FIFO 10,
and under SCHED_FIFO 10 with the browser on the last CPU only.

The viewer runs in its own process (``open_viewer(process=True)``) when the library has it.
Needs Debian's chromium and chromedriver (``make browser``) and selenium (the test extra); a
missing browser gives a row that says so. Each session: the peg-in-hole task at 0.4 of its
durations, 3 cycles (about 22 s), started from the page (not paused).
"""
from __future__ import annotations

import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "tests"))

CYCLES, SCALE = 3, 0.4


def _session(out, viewer=None, during=None, rt_priority=None):
    from liveteach.scenarios.peg_in_hole.teach import TeachOptions, run_teach
    box, ready = {}, threading.Event()

    def on_ready(t):
        box["t"] = t
        ready.set()

    kw = {"rt_priority": rt_priority} if rt_priority is not None else {}
    th = threading.Thread(target=lambda: box.update(res=run_teach(
        out, TeachOptions(cycles=CYCLES, time_scale=SCALE, blocked=(1,), **kw), viewer=viewer,
        on_ready=on_ready, progress=False)), daemon=True)
    th.start()
    ready.wait(120)
    if during is not None:
        during(box["t"])
    th.join(120)
    return box["res"].summary, box["t"]


def _browser(cpus: set | None = None):
    """Headless Chromium; ``cpus``: the CPUs its processes may run on (they inherit this
    process's affinity, set only while it starts), as ``taskset -c 1 chromium`` would."""
    import os

    from browser import launch  # tests/browser.py: the tests' one launch of Chromium
    from test_viewer import CHROMIUM_FLAGS
    if cpus is None:
        return launch(CHROMIUM_FLAGS)
    mine = os.sched_getaffinity(0)
    os.sched_setaffinity(0, cpus)
    try:
        return launch(CHROMIUM_FLAGS)
    finally:
        os.sched_setaffinity(0, mine)


def _renice_browser(driver, nice: int = 10) -> None:
    """The browser's processes at a lower priority than the loop (a person's browser would run
    on their own machine; here it shares the loop's two cores)."""
    import os
    root = driver.service.process.pid
    kids, todo = set(), [root]
    while todo:
        p = todo.pop()
        try:
            for c in open(f"/proc/{p}/task/{p}/children").read().split():
                kids.add(int(c))
                todo.append(int(c))
        except OSError:
            pass
    for pid in kids | {root}:
        try:
            os.setpriority(os.PRIO_PROCESS, pid, nice)
        except OSError:
            pass


def _open_viewer():
    from liveteach.sim.rig_view import RigView
    from liveteach.sim.viewer import new_token, open_viewer
    kw = dict(token=new_token(), quiet=True, select="master")
    try:
        return open_viewer("web", RigView().model, process=True, **kw), "own process"
    except TypeError:  # a library without the process viewer
        return open_viewer("web", RigView().model, **kw), "loop's process"


#: the loop's SCHED_FIFO priority in the second page session (what `--rt-priority` gives)
TEACH_PRIORITY = 10


def _page_session(out, driver, rt_priority):
    """One session with the page open and three drags; (realtime summary, drag latencies from
    the mouse event (s), from the page's input packet that carried the pull (s), the intervals
    between the page's input packets (its frames, s), where the viewer runs, the loop's
    scheduling)."""
    from test_viewer import CTRL, _key
    viewer, where = _open_viewer()
    lat, seam, frames = [], [], []

    def during(t):
        driver.get(viewer.url)
        _renice_browser(driver)  # its page's processes exist now
        time.sleep(6.0)  # the page renders (software WebGL) while the loop runs
        cdp = driver.execute_cdp_cmd
        w, h = driver.execute_script("return [window.innerWidth, window.innerHeight]")
        for _ in range(3):  # three drags: mouse event -> first tick with a hand force
            x, y = 3 * w // 4, 2 * h // 3  # right of the panel; the handle is selected
            cdp("Input.dispatchMouseEvent", {"type": "mouseMoved", "x": x, "y": y,
                                             "button": "none", "buttons": 0})
            _key(driver, True)
            cdp("Input.dispatchMouseEvent", {"type": "mousePressed", "x": x, "y": y,
                                             "button": "right", "buttons": 2,
                                             "clickCount": 1, "modifiers": CTRL})
            time.sleep(0.6)
            n0 = len(t.pull_onsets)
            for _ in range(6):
                y -= 5
                sent = time.monotonic()
                cdp("Input.dispatchMouseEvent", {"type": "mouseMoved", "x": x, "y": y,
                                                 "button": "right", "buttons": 2,
                                                 "modifiers": CTRL})
                # the move is in the page's next input packet, and its pull in the viewer's
                # next UI frame: wait for three packets (the page's frames are slow under
                # software WebGL on the loop's cores), at most 15 s
                # (the packets are asked for through the viewer's pipe, so only every 0.25 s:
                # this thread shares the loop's GIL; the onset is the loop's own time stamp)
                until, ask = time.monotonic() + 15.0, time.monotonic() + 0.25
                while len(t.pull_onsets) == n0 and time.monotonic() < until:
                    time.sleep(0.002)
                    if time.monotonic() > ask:
                        if sum(1 for p in list(viewer.input_times)[-8:] if p > sent) >= 3:
                            break
                        ask = time.monotonic() + 0.25
                if len(t.pull_onsets) > n0:
                    onset = t.pull_onsets[n0]
                    lat.append(onset - sent)
                    # the page's input packet that carried the pull: the last one before it
                    packets = np.array(viewer.input_times)
                    before = packets[(packets >= sent) & (packets <= onset)]
                    if before.size:
                        seam.append(onset - before[-1])
                    break
            cdp("Input.dispatchMouseEvent", {"type": "mouseReleased", "x": x, "y": y,
                                             "button": "right", "buttons": 0,
                                             "modifiers": CTRL})
            _key(driver, False)
            time.sleep(0.8)
        packets = np.array(viewer.input_times)
        frames.extend(np.diff(packets[packets > packets[-1] - 8.0]).tolist())

    try:
        summary, _ = _session(out, viewer, during, rt_priority=rt_priority)
    finally:
        viewer.close()
        driver.get("about:blank")
    rt = summary["realtime"]
    return rt, lat, seam, frames, where, rt.get("scheduling", "normal")


def run(repeats: int = 1) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as d:
        base, _ = _session(Path(d) / "none")
        rt0 = base["realtime"]
        try:
            driver = _browser()
        except Exception as e:  # noqa: BLE001 - the row says why
            return [{"name": "teach with a browser page", "ours_ms_median": None,
                     "ours_ms_spread": None, "peer": "no viewer", "peer_ms_median": None,
                     "ratio": None, "note": f"no browser: {type(e).__name__}: {e}"[:120]}]
        pct = lambda rt: 100.0 * rt["missed_deadlines"] / max(rt["ticks"], 1)
        import os
        last = max(os.sched_getaffinity(0))
        try:
            # at normal priority, then under SCHED_FIFO 10 (`liveteach teach`'s default; a
            # machine that refuses it says so in the row), then SCHED_FIFO 10 with the browser
            # kept off the loop's core (on the last CPU; its page otherwise competes with the
            # loop's own threads, which share the loop's GIL: docs/teaching.md)
            for prio, pinned in ((None, False), (TEACH_PRIORITY, False), (TEACH_PRIORITY, True)):
                if pinned:
                    driver.quit()
                    driver = _browser({last})
                rt1, lat, seam, frames, where, sched = _page_session(
                    Path(d) / f"page{prio}{pinned}", driver, prio)
                how = "normal priority" if prio is None else f"loop at {sched}"
                if pinned:
                    how += f", the browser on CPU {last} only"
                rows.append({"name": f"teach, 1 kHz loop with a headless browser page (viewer in "
                                     f"the {where}, {how}): missed deadlines (%)",
                             "ours_ms_median": pct(rt1), "ours_ms_spread": None,
                             "peer": "no viewer", "peer_ms_median": pct(rt0), "ratio": None,
                             "note": f"target < 0.05 %; {rt1['missed_deadlines']} of "
                                     f"{rt1['ticks']} ticks (no viewer: {rt0['missed_deadlines']}"
                                     f" of {rt0['ticks']})"})
                rows.append({"name": f"teach: Ctrl + drag mouse event -> hand force in the loop "
                                     f"({how}, ms)",
                             "ours_ms_median": 1e3 * float(np.median(lat)) if lat else None,
                             "ours_ms_spread": None, "peer": "-", "peer_ms_median": None,
                             "ratio": None, "note": f"target < 50 ms; {len(lat)} drags: "
                             + ", ".join(f"{1e3 * v:.0f}" for v in lat)
                             + (f"; the page's frames (input packets) {1e3 * np.median(frames):.0f}"
                                f" ms apart (median; software WebGL)" if frames else "")})
                rows.append({"name": f"teach: the page's input packet carrying the drag -> hand "
                                     f"force in the loop ({how}, ms)",
                             "ours_ms_median": 1e3 * float(np.median(seam)) if seam else None,
                             "ours_ms_spread": None, "peer": "-", "peer_ms_median": None,
                             "ratio": None, "note": f"target < 50 ms (liveteach's part of the "
                             f"drag: server, viewer process, loop); {len(seam)} drags: "
                             + ", ".join(f"{1e3 * v:.1f}" for v in seam)})
        finally:
            driver.quit()
    return rows


if __name__ == "__main__":
    for row in run():
        print(row)
