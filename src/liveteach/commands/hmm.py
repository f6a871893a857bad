"""Subcommands on HMM motion primitives: ``hmm-fit``, ``hmm-refine``, ``hmm-plot``."""
from __future__ import annotations

import argparse

import numpy as np


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``hmm-fit``, ``hmm-refine`` and ``hmm-plot``."""
    p = sub.add_parser("hmm-fit", help="fit an HMM motion primitive to demonstrations",
                       description="Baum-Welch over several demonstrations (CSV with a header "
                                   "row, or .npz; the first column is time in seconds, e.g. "
                                   "t,x,y,z).")
    p.add_argument("demos", nargs="+", help="demonstration files")
    p.add_argument("--states", "-s", type=int, required=True, help="number of hidden states")
    p.add_argument("--mix", "-m", type=int, default=1, help="Gaussians per state (default 1)")
    p.add_argument("--topology", choices=("left-right", "cyclic", "ergodic"),
                   default="left-right")
    p.add_argument("--reg-covar", type=float, default=1e-6)
    p.add_argument("--tol", type=float, default=1e-4)
    p.add_argument("--max-iter", type=int, default=100)
    p.add_argument("--align", choices=("joint", "time"), default="joint",
                   help="E-step of Baum-Welch: joint (plain maximum likelihood, default) or "
                        "time (states aligned by the time column)")
    p.add_argument("--no-time", action="store_true",
                   help="the files have no time column (generation by state occupancy)")
    p.add_argument("-o", "--output", required=True, help="model file to write (.npz)")
    p.set_defaults(func=_fit)

    p = sub.add_parser("hmm-refine", help="refine an HMM with a new demonstration",
                       description="One weighted re-estimation over the new demonstration "
                                   "(weight eta) and the model's generated trajectory "
                                   "(weight 1 - eta), the SAPHARI report's refinement.")
    p.add_argument("model", help="model file (.npz)")
    p.add_argument("demo", help="new demonstration, same columns as the model's")
    p.add_argument("--forgetting", "--eta", type=float, default=0.5,
                   help="forgetting factor eta in (0, 1] (default 0.5)")
    p.add_argument("--align", choices=("time", "joint"), default=None,
                   help="E-step alignment (default: time if the model has a time column)")
    p.add_argument("-o", "--output", required=True, help="model file to write (.npz)")
    p.set_defaults(func=_refine)

    p = sub.add_parser("hmm-plot", help="plot an HMM (demonstrations, generated trajectory, "
                                        "2-sigma band) as PNG")
    p.add_argument("model", help="model file (.npz)")
    p.add_argument("--demos", nargs="*", default=None, help="demonstration files to draw")
    p.add_argument("-o", "--output", required=True, help="PNG to write")
    p.set_defaults(func=_plot)


def _fit(args) -> int:
    from ..hmm import HMM
    from ..io import load_demo
    loaded = [load_demo(p) for p in args.demos]
    cols = loaded[0][1]
    model = HMM(args.states, n_mix=args.mix, topology=args.topology, reg_covar=args.reg_covar,
                tol=args.tol, max_iter=args.max_iter, time_dim=None if args.no_time else 0)
    model.fit([X for X, _ in loaded], align=args.align)
    model.save(args.output)
    ll = sum(model.score(X) for X, _ in loaded)
    print(f"fitted {args.states} states x {args.mix} Gaussians ({args.topology}) to "
          f"{len(loaded)} demonstrations of {len(cols)} columns ({', '.join(cols)}): "
          f"{model.n_iter_} Baum-Welch iterations, converged={model.converged_}, total "
          f"log-likelihood {ll:.2f}; wrote {args.output}")
    return 0


def _refine(args) -> int:
    from ..hmm import HMM
    from ..io import load_demo
    model = HMM.load(args.model)
    X, _ = load_demo(args.demo)
    new = model.refine(X, forgetting=args.forgetting, align=args.align)
    new.save(args.output)
    space = [d for d in range(model.n_dims) if d != model.time_dim]
    before, after = model.generate()[-1, space], new.generate()[-1, space]
    print(f"refined with {len(X)} samples (eta={args.forgetting}): generated end point "
          f"{np.array2string(before, precision=4)} -> {np.array2string(after, precision=4)} "
          f"(moved {np.linalg.norm(after - before):.4g}); wrote {args.output}")
    return 0


def _plot(args) -> int:
    from ..hmm import HMM
    from ..io import load_demo
    from ..plots.hmm import plot_hmm
    model = HMM.load(args.model)
    demos = [load_demo(p)[0] for p in (args.demos or [])]
    plot_hmm(model, demos, args.output, title=str(args.model))
    print(f"wrote {args.output}")
    return 0
