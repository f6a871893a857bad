"""Timing scripts run on one source tree, or alternately on this tree and an older one.

A script (``sim_tick.py``, ``arm_tick.py``) prints one JSON line; it runs in a fresh interpreter
with ``PYTHONPATH`` naming the ``src`` folder to time. With a baseline (another tree's ``src``
folder, default the environment's ``BENCH_BASELINE_SRC``) the two trees run alternately, so the
machine's drift over minutes falls on both.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
THIS_SRC = str(HERE.parent / "src")


def run_script(script: str, src: str, *args: str) -> dict:
    """``script`` (a file of this folder) on the tree ``src``; its JSON line."""
    env = dict(os.environ, PYTHONPATH=src, OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, str(HERE / script), *args], env=env,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def alternate(script: str, repeats: int, baseline: str | None = None,
              *args: str) -> tuple[list[dict], list[dict], str | None]:
    """``repeats`` runs of ``script`` on this tree and, between them, on ``baseline`` (default
    ``BENCH_BASELINE_SRC``; none: this tree only). Returns (ours, the baseline's, baseline)."""
    baseline = baseline or os.environ.get("BENCH_BASELINE_SRC")
    ours, base = [], []
    for _ in range(max(1, repeats)):
        ours.append(run_script(script, THIS_SRC, *args))
        if baseline:
            base.append(run_script(script, baseline, *args))
    return ours, base, baseline


def tick_row(name: str, ours: list[dict], base: list[dict], baseline: str | None, note: str,
             peer: str, peer_ms: float, what: str = "records") -> dict:
    """The benchmark row of a tick script's runs: the best median of ``ours`` (µs; the machine's
    load only adds time) against the best of the baseline's, whose hashes must equal ours
    (``what`` are identical or DIFFER), or, without a baseline, against ``peer`` (``peer_ms``)."""
    best = min(ours, key=lambda r: r["median_us"])
    if base:
        b = min(base, key=lambda r: r["median_us"])
        same = all(r["hash"] == b["hash"] for r in ours + base)
        peer, peer_ms = f"the same tick of {baseline}", b["median_us"] * 1e-3
        wall = (f", wall {min(r['wall_us'] for r in base):.1f} µs per tick"
                if "wall_us" in b else "")
        note += (f"; baseline median {b['median_us']:.1f} µs, p10 {b['p10_us']:.1f} µs{wall}; "
                 f"{what} {'identical' if same else 'DIFFER'}")
    return {"name": name, "ours_ms_median": best["median_us"] * 1e-3, "ours_ms_spread": 0.0,
            "peer": peer, "peer_ms_median": peer_ms, "ratio": best["median_us"] * 1e-3 / peer_ms,
            "note": note}
