"""The web viewer page's frame interval in headless Chromium (software WebGL), and what changes
it: the overlay's segments and their style, the render flags, a moving scene.

    PYTHONPATH=src python benchmarks/page_frames.py [--size 640,480] [--geoms N]
        [--style line|tube] [--flags-off] [--move HZ]

Prints the median and 90th percentile of ``requestAnimationFrame`` intervals over 6 s, after
the page rendered for 6 s. Needs Debian's chromium and chromedriver (``make browser``) and
selenium. The figures of 2026-12-25 are in ``docs/teaching.md``.
"""
from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "tests"))


def main(argv=None) -> None:
    import mujoco

    from browser import launch  # tests/browser.py: the tests' one launch of Chromium
    from test_viewer import CHROMIUM_FLAGS
    from liveteach.sim.rig import SimulatedRig
    from liveteach.sim.rig_view import RigView
    from liveteach.sim.viewer import new_token, open_viewer

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="640,480", help="the browser window, W,H (px)")
    ap.add_argument("--geoms", type=int, default=0, help="overlay segments (a 10 cm circle)")
    ap.add_argument("--style", default="line", choices=("line", "tube"))
    ap.add_argument("--flags-off", action="store_true",
                    help="shadow, reflection, skybox, haze and post-processing off")
    ap.add_argument("--move", type=float, default=0.0, metavar="HZ",
                    help="step the rig and publish its state HZ times a second")
    args = ap.parse_args(argv)

    view = RigView()
    v = open_viewer("web", view.model, token=new_token(), quiet=True, select="master")
    if args.flags_off:
        rf = v._web.render_flags
        flags = list(rf.flags)
        for f in ("SHADOW", "REFLECTION", "SKYBOX", "HAZE", "POST_PROCESSING"):
            flags[int(getattr(mujoco.mjtRndFlag, f"mjRND_{f}"))] = 0
        rf.flags = flags
    if args.geoms:
        th = np.linspace(0, 2 * np.pi, args.geoms + 1)
        pts = np.column_stack([0.1 * np.cos(th), 0.1 * np.sin(th), np.full_like(th, 0.05)])
        v.show([{"points": pts, "rgba": (0, 1, 0, 1), "width": 0.001, "tolerance": 0,
                 "style": args.style}])
    stop = threading.Event()
    if args.move:
        rig = SimulatedRig()

        def mover():
            k = 0
            while not stop.is_set():
                for _ in range(max(1, int(1000 / args.move))):
                    rig.command(np.array([0.05 * np.sin(k / 500), 0, 0]), np.zeros(3))
                    rig.step()
                    k += 1
                v.publish(view.update(rig.data))
                time.sleep(1 / args.move)
        threading.Thread(target=mover, daemon=True).start()
    d = launch(tuple(f for f in CHROMIUM_FLAGS if not f.startswith("--window-size="))
               + (f"--window-size={args.size}",))
    try:
        d.get(v.url)
        time.sleep(6)
        d.execute_script("window.__f = []; const f = t => { window.__f.push(t); "
                         "requestAnimationFrame(f); }; requestAnimationFrame(f);")
        time.sleep(6)
        dt = np.diff(d.execute_script("return window.__f"))
        print(f"{args.size} geoms={args.geoms} style={args.style} flags_off={args.flags_off} "
              f"move={args.move:g}: {len(dt)} frames, median {np.median(dt):.0f} ms, "
              f"p90 {np.percentile(dt, 90):.0f} ms")
    finally:
        stop.set()
        d.quit()
        v.close()


if __name__ == "__main__":
    main()
