"""Run every benchmark, print one table and write benchmarks/results.md and results.json.

The section of results.md under ``## Measured earlier, quoted in the README`` is kept as it is.

``make bench`` runs this. Every row times liveteach and its peer on identical data in this run;
``ratio`` is ours / peer (below 1: liveteach is faster). Not part of ``make test``.
"""
from __future__ import annotations

import datetime
import json
import os
import platform
import sys
from pathlib import Path

# One BLAS thread for every library: the products here are small, and on two shared cores
# OpenBLAS's thread hand-offs cost more than they save (measured: partial_update 3.0 ms with two
# threads against 1.1 ms with one while another process ran). A control loop runs this way too.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def _fmt(v, digits=3):
    return "-" if v is None else f"{v:.{digits}g}"


KEPT_HEADING = "## Measured earlier, quoted in the README"


def kept_section(path: Path) -> str:
    """The hand-written section of ``results.md`` that a new run keeps (figures the README
    quotes that ``make bench`` does not measure, each with its date and machine), or ''."""
    try:
        old = path.read_text()
    except OSError:
        return ""
    i = old.find(KEPT_HEADING)
    return "" if i < 0 else "\n" + old[i:]


def _cpu_name() -> str:
    """The processor's model name (Linux's /proc/cpuinfo), or the platform's word for it."""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown processor"


def main() -> int:
    import numpy as np
    import bench_arm
    import bench_gmm
    import bench_hmm
    import bench_sweep
    import bench_teach
    import bench_teleop
    repeats = int(os.environ.get("BENCH_REPEATS", "15"))
    rows = []
    for mod in (bench_gmm, bench_hmm, bench_teleop, bench_arm, bench_sweep, bench_teach):
        print(f"running {mod.__name__} ...", file=sys.stderr, flush=True)
        rows += mod.run(repeats)
    stamp = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    head = (f"# liveteach benchmarks\n\nMeasured {stamp} on {platform.machine()} ({_cpu_name()}), "
            f"{os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}, "
            f"by `make bench` ({repeats} repeats; median and inter-quartile spread in ms; "
            f"ratio = ours / peer, below 1 is faster; BLAS threads: "
            f"{os.environ.get('OPENBLAS_NUM_THREADS')}).\n\n")
    lines = ["| benchmark | liveteach ms | spread | peer | peer ms | ratio | note |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['name']} | {_fmt(r['ours_ms_median'])} | {_fmt(r['ours_ms_spread'], 2)} "
                     f"| {r['peer']} | {_fmt(r['peer_ms_median'])} | {_fmt(r['ratio'], 3)} "
                     f"| {r.get('note', '')} |")
    text = head + "\n".join(lines) + "\n"
    print(text)
    (HERE / "results.md").write_text(text + kept_section(HERE / "results.md"))
    (HERE / "results.json").write_text(json.dumps({"date": stamp, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
