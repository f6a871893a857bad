"""Subcommands on motion models: fit, update, plot, and the demo job."""
from __future__ import annotations

import argparse
import sys

import numpy as np


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``fit``, ``update``, ``plot`` and ``demo``."""
    p = sub.add_parser("fit", help="fit a GMM to a demonstration (CSV with a header, or .npz)",
                       description="Fit a GMM by EM to DEMO (one row per sample; the first "
                                   "column is the phase, or time with --period).")
    p.add_argument("demo", help="demonstration file (.csv with a header row, or .npz)")
    p.add_argument("--components", "-k", type=int, required=True, help="number of Gaussians")
    p.add_argument("--rhythmic", action="store_true",
                   help="the first column is a rhythmic phase in radians, periodic in 2*pi")
    p.add_argument("--period", type=float, default=None,
                   help="the first column is time in seconds of a rhythmic skill with this "
                        "period; it is turned into the phase 2*pi*t/period (implies --rhythmic)")
    p.add_argument("--reg-covar", type=float, default=1e-6)
    p.add_argument("--tol", type=float, default=1e-5)
    p.add_argument("--max-iter", type=int, default=500)
    p.add_argument("-o", "--output", required=True, help="model file to write (.npz)")
    p.set_defaults(func=_fit)

    p = sub.add_parser("update", help="update a GMM with a batch of a partial demonstration",
                       description="One iteration of the modified EM (teleoperation paper, "
                                   "eq. 3 and its M-step) on BATCH.")
    p.add_argument("model", help="model file (.npz)")
    p.add_argument("batch", help="batch file, same columns as the model's data")
    p.add_argument("--alpha", type=float, default=10.0, help="weight of the old model (>= 0)")
    p.add_argument("--period", type=float, default=None,
                   help="the batch's first column is time in seconds; convert with this period")
    p.add_argument("-o", "--output", required=True, help="model file to write (.npz)")
    p.set_defaults(func=_update)

    p = sub.add_parser("plot", help="plot a model file (GMM or HMM) as PNG")
    p.add_argument("model", help="model file (.npz)")
    p.add_argument("--data", nargs="*", default=None,
                   help="demonstration file(s) to draw with the model")
    p.add_argument("-o", "--output", required=True, help="PNG to write")
    p.set_defaults(func=_plot)

    p = sub.add_parser("demo", help="the main job: the default peg-in-hole experiment and the "
                                     "library demo, into --out",
                       description="Runs `liveteach peg-in-hole` with its defaults into OUT "
                                   "(fig3-5, table1.md, summary.json, models) and the GMM "
                                   "library demo (fit, mini-batch updates) into OUT/model_demo.")
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_demo)


def _load_data(path, period):
    from ..io import load_demo
    from ..phase import RhythmicPhase
    X, cols = load_demo(path)
    if period is not None:
        X = X.copy()
        X[:, 0] = RhythmicPhase(period)(X[:, 0])
        cols = ["phase"] + cols[1:]
    return X, cols


def _fit(args) -> int:
    from ..gmm import GMM
    X, cols = _load_data(args.demo, args.period)
    periodic = {0: 2 * np.pi} if (args.rhythmic or args.period is not None) else {}
    m = GMM(args.components, periodic=periodic, reg_covar=args.reg_covar, tol=args.tol,
            max_iter=args.max_iter).fit(X)
    m.save(args.output)
    print(f"fitted {args.components} components to {len(X)} samples x {X.shape[1]} columns "
          f"({', '.join(cols)}): {m.n_iter_} EM iterations, converged={m.converged_}, "
          f"mean log-likelihood {m.score(X):.4f}; wrote {args.output}")
    return 0


def _update(args) -> int:
    from ..gmm import GMM
    from ..partial import partial_update
    m = GMM.load(args.model)
    X, _ = _load_data(args.batch, args.period)
    new = partial_update(m, X, alpha=args.alpha)
    new.save(args.output)
    shift = np.abs(new.means - m.means).max()
    print(f"updated with {len(X)} samples (alpha={args.alpha}): largest mean shift {shift:.4g}; "
          f"wrote {args.output}")
    return 0


def _plot(args) -> int:
    from ..io import load_arrays, load_demo
    header, _ = load_arrays(args.model)
    cls = header.get("class")
    data = [load_demo(p) for p in (args.data or [])]
    if cls == "GMM":
        from ..gmm import GMM
        from ..plots.gmm import plot_gmm
        m = GMM.load(args.model)
        X = np.vstack([d[0] for d in data]) if data else None
        labels = data[0][1] if data else None
        plot_gmm(m, args.output, data=X, labels=labels, title=str(args.model))
    elif cls == "HMM":
        from ..hmm import HMM
        from ..plots.hmm import plot_hmm
        plot_hmm(HMM.load(args.model), [d[0] for d in data], args.output)
    else:
        raise ValueError(f"{args.model}: cannot plot a model of class {cls!r}")
    print(f"wrote {args.output}")
    return 0


def _demo(args) -> int:
    from pathlib import Path

    from ..scenarios.model_demo import run_model_demo
    from ..scenarios.peg_in_hole import run_peg_in_hole
    out = Path(args.out)
    s = run_peg_in_hole(out, progress=not args.no_progress)
    lib = run_model_demo(out / "model_demo")
    def mm(v):
        return "n/a" if v is None else f"{v:.1f}"
    holes = ", ".join(f"hole {h['hole']}{' (blocked)' if h['blocked'] else ''}: "
                      f"{mm(h['depth_first_cycle_mm'])} -> {mm(h['depth_last_cycle_mm'])} mm"
                      for h in s["holes"])
    print(f"peg-in-hole: depth of the agent's reference below the plate, first -> last cycle: "
          f"{holes}; locality {s['locality_rms_mm']:.2f} mm RMS; {s['updates']} update(s), "
          f"median {s['update_ms']['median']:.2f} ms; "
          f"{s['timing']['faster_than_real_time']:.0f}x faster than real time")
    print(f"library demo: replay RMS {lib['replay_rms_mm']:.2f} mm; after 3 updates the rest of "
          f"the cycle moved {lib['updates']['update']['rms_change_outside_mm']:.2f} mm RMS "
          f"(seed M-step), {lib['updates']['keep']['rms_change_outside_mm']:.2f} mm "
          f"(input_marginal='keep')")
    print(f"wrote {out}/ (fig3.png, fig4.png, fig5.png, table1.md, summary.json, models/, and "
          f"the session: history.json, log/; see liveteach history {out}) and "
          f"{out / 'model_demo'}/", file=sys.stderr)
    return 0
