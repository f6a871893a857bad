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
