"""The 1 kHz loop beside a viewer: how late its ticks start (docs/teaching.md, issue 17).

Usage: ``PYTHONPATH=src .venv/bin/python benchmarks/viewer_loop.py CONDITION [SECONDS] [rt]`` with
CONDITION one of ``none``, ``process``, ``process-page``, ``inproc``, ``inproc-page`` (the web
viewer in its own process or in this one; ``-page``: a headless Chromium on the same machine
shows the page). The loop sleeps to absolute 1 ms deadlines (no re-anchoring: a late tick makes
the ticks after it late until the loop has caught up), steps the peg-in-hole rig and calls
``publish`` and ``wrench``. Prints one JSON line: the load average, the share of ticks that
started more than 1 ms late, the p99 and max lateness, and what publish + wrench cost per tick.
``rt``: the loop's thread (only it: the viewer, its threads, its process and the browser
started before) runs at ``SCHED_FIFO`` priority 10 while it loops (Linux; needs the right to),
as a real-time loop would, so that the machine's other load mostly stops delaying it and what
remains is what the viewer itself costs the loop. A diagnostic, not part of ``make bench``.
"""
import json
import os
import sys
import time

import numpy as np

from liveteach.sim.rig import SimulatedRig
from liveteach.sim.viewer import new_token, open_viewer

FLAGS = ("--headless=new", "--no-sandbox", "--enable-unsafe-swiftshader",
         "--use-angle=swiftshader", "--window-size=640,480", "--disable-dev-shm-usage")


def _browser(url):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    opts = webdriver.ChromeOptions()
    opts.binary_location = "/usr/bin/chromium"
    for flag in FLAGS:
        opts.add_argument(flag)
    driver = webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=opts)
    driver.get(url)
    return driver


def main(condition: str, seconds: float = 5.0, realtime: bool = False) -> None:
    rig = SimulatedRig()
    viewer = driver = None
    if condition != "none":
        viewer = open_viewer("web", rig.model, token=new_token(), select="master", quiet=True,
                             process=condition.startswith("process"))
        viewer.look_at("master", 0.25)
    if condition.endswith("-page"):
        driver = _browser(viewer.url)
        until = time.monotonic() + 60
        while len(viewer.input_times) < 10 and time.monotonic() < until:  # the page runs
            time.sleep(0.2)
        time.sleep(1.0)
    n = int(seconds * 1000)
    late = np.empty(n)
    cost = np.empty(n)
    if realtime:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))  # this thread only
    t0 = time.perf_counter() + 0.01
    for k in range(n):
        deadline = t0 + 1e-3 * k
        delay = deadline - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        now = time.perf_counter()
        late[k] = now - deadline
        rig.step()
        if viewer is not None:
            c0 = time.perf_counter()
            viewer.publish(rig.data)
            viewer.wrench("master")
            cost[k] = time.perf_counter() - c0
        else:
            cost[k] = 0.0
    if realtime:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    load = os.getloadavg()[0]
    frames = None
    if driver is not None:
        times = np.array(viewer.input_times)
        frames = float(np.median(np.diff(times[-50:]))) if times.size > 2 else None
        driver.quit()
    if viewer is not None:
        viewer.close()
    print(json.dumps({
        "condition": condition, "realtime": realtime, "load": round(load, 1),
        "late_over_1ms_pct": round(100 * float(np.mean(late > 1e-3)), 2),
        "p99_ms": round(1e3 * float(np.percentile(late, 99)), 2),
        "max_ms": round(1e3 * float(late.max()), 1),
        "publish_wrench_us_median": round(1e6 * float(np.median(cost)), 1),
        "publish_wrench_us_p99": round(1e6 * float(np.percentile(cost, 99)), 1),
        "page_frames_ms": None if frames is None else round(1e3 * frames)}))


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]) if len(sys.argv) > 2 else 5.0, sys.argv[3:] == ["rt"])
