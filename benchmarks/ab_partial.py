"""A/B timing of ``partial_update``: a git revision against the working tree, in one process.

Usage: ``.venv/bin/python benchmarks/ab_partial.py [REV] [2,4]`` (default ``HEAD``, D = 2 and 4).
The revision's ``src/liveteach`` is unpacked under a temporary folder and imported as
``liveteach_old`` (a revision that had the compiled kernels runs without them, its numpy path);
both versions fit the same demonstrations (``bench_gmm.demonstration``) and update the same
batches (the rows of ``make bench``), every call on a model with nothing computed on it yet, in
alternating order for ``ROUNDS`` rounds (environment, default 40). This VM's speed drifts by
10-20 % within minutes, so compare the ratio printed, not the times across runs.
"""
from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
TWO_PI = 2 * np.pi


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path / "__init__.py",
                                                  submodule_search_locations=[str(path)])
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def main(rev: str = "HEAD", dims=(2, 4)) -> int:
    tmp = Path(tempfile.mkdtemp(prefix="ab_partial_"))
    try:
        subprocess.run(f"git -C {ROOT} archive {rev} | tar -x -C {tmp}", shell=True, check=True)
        (tmp / "src" / "liveteach").rename(tmp / "liveteach_old")
        old = _load("liveteach_old", tmp / "liveteach_old")
        sys.path.insert(0, str(ROOT / "src"))
        sys.path.insert(0, str(HERE))
        import liveteach as new
        from bench_gmm import demonstration
        cases = []
        for D in dims:
            X = demonstration(10.0, D=D)
            for label, lo, hi in (("fifth", 0.5, 0.5 + TWO_PI / 5), ("whole", 0.0, TWO_PI),
                                  ("across 0", -TWO_PI / 10, TWO_PI / 10)):
                s = np.sort(np.random.default_rng(1).uniform(lo, hi, 3000)) % TWO_PI
                models = {k: lt.GMM(15, periodic={0: TWO_PI}).fit(X)
                          for k, lt in (("old", old), ("new", new))}
                batch = np.c_[s, models["new"].predict(s) + 0.01]
                cases.append((f"D={D} {label}", models, batch))

        def timed(lt, model, batch, n=10):
            # models with nothing computed on them yet, as the learner's (from_params: in every
            # revision)
            fresh = [lt.GMM.from_params(model.priors, model.means, model.covariances,
                                        periodic=model.periodic) for _ in range(n)]
            t0 = time.perf_counter()
            for m in fresh:
                # the learner's update, the seed's formula ("update": its name in every revision)
                lt.partial_update(m, batch, alpha=10.0, input_marginal="update")
            return (time.perf_counter() - t0) / n * 1e3

        res: dict = {}
        for r in range(int(os.environ.get("ROUNDS", "40"))):
            for name, models, batch in cases:
                order = (("old", old), ("new", new)) if r % 2 else (("new", new), ("old", old))
                for which, lt in order:
                    res.setdefault((name, which), []).append(timed(lt, models[which], batch))
        print(f"partial_update, median ms over rounds: {rev} (old) against the working tree (new)")
        for name, _, _ in cases:
            o, n = np.median(res[(name, "old")]), np.median(res[(name, "new")])
            print(f"{name:12s} old {o:.3f}  new {n:.3f}  ({100 * (n / o - 1):+.1f} %)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    dims = tuple(int(d) for d in sys.argv[2].split(",")) if len(sys.argv) > 2 else (2, 4)
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "HEAD", dims))
