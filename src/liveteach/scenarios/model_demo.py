"""The library's smallest end-to-end job: fit a GMM to a bundled rhythmic demonstration, correct
one phase region with mini-batch partial updates, and write a figure and a JSON summary."""
from __future__ import annotations

import time
from importlib import resources
from pathlib import Path

import numpy as np

from liveteach.models.gmm import GMM
from liveteach.storage.files import load_demo, write_json
from liveteach.models.partial import partial_update
from liveteach.numerics.phase import TWO_PI, RhythmicPhase


def bundled_demo() -> tuple[np.ndarray, list[str]]:
    """The bundled teleoperated demonstration of one rhythmic cycle: columns (t in s, y in m)."""
    with resources.as_file(resources.files("liveteach") / "data" / "rhythmic_demo.csv") as p:
        return load_demo(p)


def run_model_demo(out_dir, n_components: int = 15, alpha: float = 10.0, batch_size: int = 3000,
                   seed: int = 0) -> dict:
    """Fit, correct the region of the first insertion (stay above the hole), and report.

    Parameters
    ----------
    out_dir : folder for ``model_demo.png``, ``model_demo.json`` and the models
    n_components, alpha, batch_size, seed : as in the teleoperation paper (K = 15, alpha = 10,
        batches of 3000 samples)

    Returns
    -------
    dict, the summary written to ``model_demo.json``.
    """
    from liveteach.plots.gmm import plot_gmm
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    X, cols = bundled_demo()
    period = float(X[-1, 0] - X[0, 0] + (X[1, 0] - X[0, 0]))
    phase = RhythmicPhase(period)
    data = np.c_[phase(X[:, 0]), X[:, 1]]
    t0 = time.perf_counter()
    model = GMM(n_components, periodic={0: TWO_PI}).fit(data)
    fit_s = time.perf_counter() - t0
    grid = np.linspace(0, TWO_PI, 2000, endpoint=False)
    before = model.predict(grid)[:, 0]
    # The correction: the first hole is blocked, so over its phase range the peg stays at the
    # travel height (the median height of the demonstration) instead of going down.
    lo, hi = 0.3, 1.3
    travel = float(np.median(data[:, 1]))
    rng = np.random.default_rng(seed)
    batches = []
    for _ in range(3):
        s = np.sort(rng.uniform(lo, hi, batch_size))
        batches.append(np.c_[s, travel + 2e-4 * rng.standard_normal(batch_size)])
    inside = (grid > lo) & (grid < hi)
    outside = (grid < lo - 0.5) | (grid > hi + 0.5)
    variants = {}
    # the seed's M-step (the paper's), the variant that keeps the phase marginals, and the
    # default ("local"); the summary's keys stay "update" (the seed's, its name before issue 14)
    # and "keep", "local" is added beside them
    for key, name in (("update", "seed"), ("keep", "keep"), ("local", "local")):
        models, update_ms = [model], []
        for batch in batches:
            t0 = time.perf_counter()
            models.append(partial_update(models[-1], batch, alpha=alpha, input_marginal=name))
            update_ms.append((time.perf_counter() - t0) * 1e3)
        after = models[-1].predict(grid)[:, 0]
        change = (after - before) * 1e3
        variants[key] = dict(models=models, update_ms=update_ms, input_marginal=name,
                              mean_change_inside_mm=float(np.mean(change[inside])),
                              rms_change_outside_mm=float(np.sqrt(np.mean(change[outside] ** 2))),
                              max_change_outside_mm=float(np.abs(change[outside]).max()))
    model.save(out / "model_original.npz")
    variants["update"]["models"][-1].save(out / "model_updated_seed.npz")
    variants["keep"]["models"][-1].save(out / "model_updated_keep_phase.npz")
    variants["local"]["models"][-1].save(out / "model_updated_local.npz")
    plot_gmm(model, out / "model_demo.png", data=data,
             labels=["phase s (rad)", f"{cols[1]} (m)"],
             highlight=(lo, hi, f"corrected phase range ({lo}-{hi} rad)"),
             updated=[("3 updates, input_marginal='seed' (the paper's M-step)",
                       variants["update"]["models"][-1]),
                      ("3 updates, input_marginal='local' (the default)",
                       variants["local"]["models"][-1])],
             title=f"Fit ({n_components} components) and three mini-batch updates keeping the "
                   f"peg up over phase {lo}-{hi} rad")
    summary = {
        "n_samples": len(data), "n_components": n_components, "em_iterations": model.n_iter_,
        "fit_s": fit_s, "replay_rms_mm": float(np.sqrt(np.mean(
            (model.predict(data[:, 0])[:, 0] - data[:, 1]) ** 2)) * 1e3),
        "corrected_phase_range": [lo, hi], "batch_size": batch_size, "alpha": alpha,
        "updates": {name: {k: v for k, v in var.items() if k != "models"}
                    for name, var in variants.items()},
        "files": ["model_demo.png", "model_demo.json", "model_original.npz",
                  "model_updated_seed.npz", "model_updated_keep_phase.npz",
                  "model_updated_local.npz"],
    }
    write_json(out / "model_demo.json", summary)
    return summary
