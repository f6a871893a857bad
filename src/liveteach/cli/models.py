"""Subcommands on motion models: fit, update, plot, and the demo job.

How a file's first column is read
---------------------------------
``fit --period P`` turns the first column (time in s) into the phase ``2 pi t / P mod 2 pi`` and
stores the period, the column names and the time of phase 0 in the model file
(:class:`liveteach.models.gmm.DataInfo`). ``update`` and ``plot --data`` then read a file's first
column with the model's time base: a column named as the fitted file's time column is time and
is converted with the stored period; a column named ``phase`` is the phase in rad; any other
name is refused. A rhythmic model with no stored period (``fit --rhythmic``, or a file from
before the time base was stored) takes the first column as the phase and refuses values outside
``[0, 2 pi]`` unless ``--period`` says it is time: a time column is never guessed to be a phase.
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from liveteach.cli.argtypes import positive_int

TWO_PI = 2 * np.pi
# Fewer samples than this per component and EM fits the noise (a warning, not an error).
MIN_SAMPLES_PER_COMPONENT = 10


def _finite_float(minimum: float, strict: bool):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(v) or v < minimum or (strict and v == minimum):
            raise argparse.ArgumentTypeError(
                f"must be a finite number {'>' if strict else '>='} {minimum:g}, got {text}")
        return v
    return parse


_positive = _finite_float(0.0, strict=True)
_non_negative = _finite_float(0.0, strict=False)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``fit``, ``update``, ``plot`` and ``demo``."""
    p = sub.add_parser("fit", help="fit a GMM to a demonstration (CSV with a header, or .npz)",
                       description="Fit a GMM by EM to DEMO (one row per sample; the first "
                                   "column is the phase, or time with --period). A CSV file "
                                   "needs a header row naming the columns, e.g. t,x.")
    p.add_argument("demo", help="demonstration file (.csv with a header row, or .npz)")
    p.add_argument("--components", "-k", type=positive_int, required=True,
                   help=f"number of Gaussians (at least {MIN_SAMPLES_PER_COMPONENT} samples "
                        "per component advised)")
    p.add_argument("--rhythmic", action="store_true",
                   help="the first column is a rhythmic phase in radians, periodic in 2*pi")
    p.add_argument("--period", type=_positive, default=None,
                   help="the first column is time in seconds of a rhythmic skill with this "
                        "period; it is turned into the phase 2*pi*t/period (implies --rhythmic) "
                        "and the period is stored in the model file for update and plot")
    p.add_argument("--reg-covar", type=_non_negative, default=1e-6,
                   help="added to the diagonal of every covariance in every EM step, keeps "
                        "them positive definite (default: %(default)g)")
    p.add_argument("--tol", type=_non_negative, default=1e-5,
                   help="EM stops when the mean log-likelihood per sample changes by less "
                        "than this (default: %(default)g)")
    p.add_argument("--max-iter", type=positive_int, default=500,
                   help="at most this many EM iterations (default: %(default)s)")
    p.add_argument("-o", "--output", required=True,
                   help="model file to write (.npz appended if it has no suffix)")
    p.set_defaults(func=_fit)

    p = sub.add_parser("update", help="update a GMM with a batch of a partial demonstration",
                       description="One iteration of the modified EM (teleoperation paper, "
                                   "eq. 3 and its M-step) on BATCH. The batch's first column "
                                   "is read with the time base stored in the model (time in "
                                   "s in a column named as at fit, or 'phase' in rad).")
    p.add_argument("model", help="model file (.npz)")
    p.add_argument("batch", help="batch file, same columns as the model's data")
    p.add_argument("--alpha", type=_non_negative, default=10.0,
                   help="weight of the old model, >= 0: larger moves the model less; the "
                        "paper uses 10 (default: %(default)g)")
    p.add_argument("--input-marginal", choices=("local", "keep", "seed"), default="local",
                   help="local (default): a local correction, each component keeps its phase "
                        "extent and weighs the batch against its own data outside the batch's "
                        "range, so the rest of the skill stays as it was; keep: the phase "
                        "extents kept, the regression refitted to the batch alone; seed: the "
                        "paper's exact M-step, which moves every entry of the means (the rest "
                        "of the skill moves too)")
    p.add_argument("--period", type=_positive, default=None,
                   help="the batch's first column is time in seconds; convert with this "
                        "period (default: the period stored in the model file)")
    p.add_argument("-o", "--output", required=True,
                   help="model file to write (.npz appended if it has no suffix)")
    p.set_defaults(func=_update)

    p = sub.add_parser("plot", help="plot a model file (GMM or HMM) as PNG",
                       description="Draw a model file as PNG: for a GMM one panel per output "
                                   "column over the phase (rad; time in s on the top axis when "
                                   "the model stores its period), with the components, the "
                                   "GMR mean and its 2-sigma band and the --data points; for "
                                   "an HMM its generated trajectory over time, as hmm-plot.")
    p.add_argument("model", help="model file (.npz)")
    p.add_argument("--data", nargs="*", default=None,
                   help="demonstration file(s) to draw with the model, in the model's columns")
    p.add_argument("--period", type=_positive, default=None,
                   help="the data's first column is time in seconds; convert with this period "
                        "(default: the period stored in the model file)")
    p.add_argument("-o", "--output", required=True, help="PNG to write")
    p.set_defaults(func=_plot)

    p = sub.add_parser("demo", help="the main job: the default peg-in-hole experiment and the "
                                     "library demo, into --out",
                       description="Runs `liveteach peg-in-hole` with its defaults into OUT "
                                   "(fig3-5, table1.md, summary.json, models) and the GMM "
                                   "library demo (fit, mini-batch updates) into OUT/model_demo.")
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--force", action="store_true",
                   help="if OUT already holds a session (an earlier demo), move it aside to "
                        "OUT.old-<date-time> first (nothing is deleted)")
    p.set_defaults(func=_demo)


def writable_output(output) -> None:
    """``-o``: never a file of a recorded session (its history lists those)."""
    from liveteach.storage.files import model_path
    from liveteach.storage.session import refuse_session_file
    refuse_session_file(model_path(output))


def _warn(command: str, text: str) -> None:
    print(f"liveteach {command}: warning: {text}", file=sys.stderr)


def _in_phase_range(col: np.ndarray) -> bool:
    """Whether every value can be a phase in rad: in ``[0, 2 pi]`` (2 pi is phase 0 again)."""
    return bool(col.min() >= 0.0 and col.max() <= TWO_PI)


def _span(col: np.ndarray) -> str:
    return f"{col.min():.4g}..{col.max():.4g}"


def _model_columns(model) -> list[str]:
    """The model's column names as the fitted file had them (x0.. when not stored)."""
    info = model.data_info
    if info is not None and len(info.columns) == model.n_dims:
        return list(info.columns)
    return [f"x{d}" for d in range(model.n_dims)]


def _as_model_input(command: str, model, model_path, X: np.ndarray, cols: list[str], path,
                    period: float | None) -> np.ndarray:
    """A data file's rows in the model's columns: the first column as the model's input (the
    phase in rad for a rhythmic model), read with the model's stored time base or ``period``
    (see the module docstring). Raises ``ValueError`` naming the file and the fix."""
    from liveteach.models.gmm import DataInfo
    D = model.n_dims
    mcols = _model_columns(model)
    if X.shape[1] != D:
        raise ValueError(f"{path} has {X.shape[1]} column(s) ({', '.join(cols)}), the model "
                         f"{model_path} has {D} ({', '.join(mcols)}): give a file with the "
                         "model's columns, in its order")
    info = model.data_info
    stored = info.period if info is not None else None
    first = cols[0]
    if 0 not in model.periodic:  # not rhythmic: the first column is used as it is
        if period is not None:
            raise ValueError(f"--period is for rhythmic models; {model_path} is not periodic in "
                             f"its first column ({mcols[0]}): drop --period")
        _warn_names(command, path, cols, mcols, skip_first=False, known=info is not None)
        return X
    if period is not None and stored is not None and not math.isclose(period, stored,
                                                                       rel_tol=1e-9):
        raise ValueError(f"--period {period:g} disagrees with the period {stored:g} s stored in "
                         f"{model_path}: drop --period to use the stored one, or refit with "
                         "--period "f"{period:g}")
    X = X.copy()
    if period is not None or (stored is not None and first == info.time_column
                              and first != "phase"):
        tb = info if stored is not None else DataInfo(period=period)
        X[:, 0] = tb.phase_of(X[:, 0])
        _warn_names(command, path, cols, mcols, skip_first=True, known=info is not None)
        return X
    if stored is not None and first != "phase":
        raise ValueError(f"{path}: first column {first!r} is neither the time column "
                         f"{info.time_column!r} (s) that {model_path} was fitted with nor "
                         f"'phase' (rad): rename it {info.time_column!r} if it is time "
                         f"(period {stored:g} s), 'phase' if it is the phase in rad")
    if not _in_phase_range(X[:, 0]):
        if stored is None:
            raise ValueError(f"{path}: first column {first!r} runs {_span(X[:, 0])}, outside "
                             f"the phase range [0, 2*pi) rad, and {model_path} stores no period: "
                             "give --period SECONDS if it is time")
        raise ValueError(f"{path}: first column 'phase' runs {_span(X[:, 0])}, outside "
                         f"[0, 2*pi) rad: give the phase in rad, or time in s in a column named "
                         f"{info.time_column!r}")
    _warn_names(command, path, cols, mcols, skip_first=stored is not None,
                known=info is not None)
    return X


def _require_outputs(model, model_path) -> None:
    """Refuse a model with a single column: there is nothing to update or plot over it."""
    if model.n_dims < 2:
        raise ValueError(f"{model_path} has a single column ({_model_columns(model)[0]}): "
                         "nothing to plot or update over it; fit the model to a file with a "
                         "position column too")


def _warn_names(command, path, cols, mcols, skip_first: bool, known: bool) -> None:
    """A warning when the file's column names are not the model's (matched by position)."""
    if not known:
        return
    a, b = (cols[1:], mcols[1:]) if skip_first else (cols, mcols)
    if a != b:
        _warn(command, f"{path}'s columns ({', '.join(cols)}) are not the model's "
                       f"({', '.join(mcols)}); read by position")


def _fit(args) -> int:
    from liveteach.models.gmm import GMM, DataInfo
    from liveteach.storage.files import load_demo
    X, cols = load_demo(args.demo)
    N, D = X.shape
    if D < 2:
        raise ValueError(f"{args.demo} has one column ({cols[0]}): a skill needs the phase (or "
                         "time) column and at least one position column")
    rhythmic = args.rhythmic or args.period is not None
    info = DataInfo(tuple(cols), period=args.period)
    if args.period is not None:
        X = X.copy()
        X[:, 0] = info.phase_of(X[:, 0])
    elif rhythmic and not _in_phase_range(X[:, 0]):
        raise ValueError(f"{args.demo}: first column {cols[0]!r} runs {_span(X[:, 0])}, outside "
                         "the phase range [0, 2*pi) rad of --rhythmic: give --period SECONDS "
                         "if it is time")
    K = args.components
    if K > N:
        raise ValueError(f"--components {K} is more than the {N} samples in {args.demo}: give "
                         f"at most {N} (at least {MIN_SAMPLES_PER_COMPONENT} samples per "
                         "component advised)")
    if N < MIN_SAMPLES_PER_COMPONENT * K:
        _warn("fit", f"{N} samples in {args.demo} for --components {K} is "
                     f"{N / K:.3g} per component, fewer than {MIN_SAMPLES_PER_COMPONENT}: the "
                     "model may fit the noise; --components "
                     f"{max(1, N // MIN_SAMPLES_PER_COMPONENT)} or fewer is safer")
    periodic = {0: TWO_PI} if rhythmic else {}
    try:
        m = GMM(K, periodic=periodic, reg_covar=args.reg_covar, tol=args.tol,
                max_iter=args.max_iter, data_info=info).fit(X)
    except ValueError as e:  # (numerics: a covariance not positive definite, ...)
        raise ValueError(f"{args.demo}: cannot fit --components {K}: {e}") from e
    writable_output(args.output)
    path = m.save(args.output)
    names = ([f"phase from {cols[0]} (period {args.period:g} s)"] if args.period is not None
             else cols[:1]) + cols[1:]
    print(f"fitted {K} components to {N} samples x {D} columns ({', '.join(names)}): "
          f"{m.n_iter_} EM iterations, converged={m.converged_}, mean log-likelihood "
          f"{m.score(X):.4f}; wrote {path}")
    return 0


def _update(args) -> int:
    from liveteach.models.gmm import GMM
    from liveteach.storage.files import load_demo
    from liveteach.models.partial import partial_update
    m = GMM.load(args.model)
    _require_outputs(m, args.model)
    X, cols = load_demo(args.batch)
    X = _as_model_input("update", m, args.model, X, cols, args.batch, args.period)
    try:
        new = partial_update(m, X, alpha=args.alpha,
                             input_marginal=args.input_marginal)
    except ValueError as e:
        raise ValueError(f"cannot update {args.model} with {args.batch}: {e}") from e
    writable_output(args.output)
    path = new.save(args.output)
    shift = np.abs(new.means - m.means).max()
    print(f"updated with {len(X)} samples (alpha={args.alpha:g}, input marginal "
          f"{args.input_marginal}): largest mean shift {shift:.4g}; wrote {path}")
    return 0


def _plot(args) -> int:
    from liveteach.storage.files import load_arrays, load_demo
    header, _ = load_arrays(args.model)
    cls = header.get("class")
    data = [(p, *load_demo(p)) for p in (args.data or [])]
    if cls == "GMM":
        from liveteach.models.gmm import GMM
        from liveteach.plots.gmm import model_labels, plot_gmm
        m = GMM.load(args.model)
        _require_outputs(m, args.model)
        X = (np.vstack([_as_model_input("plot", m, args.model, x, c, p, args.period)
                        for p, x, c in data]) if data else None)
        labels = model_labels(m)
        if m.data_info is None and data:  # an older file: the data's names
            labels = list(data[0][2])
            if 0 in m.periodic:
                labels[0] = "phase"
        plot_gmm(m, args.output, data=X, labels=labels, title=str(args.model),
                 period=args.period)
    elif cls == "HMM":
        from liveteach.models.hmm import HMM
        from liveteach.plots.hmm import plot_hmm
        h = HMM.load(args.model)
        for p, x, c in data:
            if x.shape[1] != h.n_dims:
                raise ValueError(f"{p} has {x.shape[1]} column(s) ({', '.join(c)}), the model "
                                 f"{args.model} has {h.n_dims}: give a file with the model's "
                                 "columns, in its order")
        plot_hmm(h, [x for _, x, _ in data], args.output, title=str(args.model))
    else:
        raise ValueError(f"{args.model}: cannot plot a model of class {cls!r}")
    print(f"wrote {args.output}")
    return 0


def _demo(args) -> int:
    from pathlib import Path

    from liveteach.scenarios.model_demo import run_model_demo
    from liveteach.scenarios.peg_in_hole import run_peg_in_hole
    out = Path(args.out)
    s = run_peg_in_hole(out, progress=not args.no_progress, force=args.force)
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
          f"(seed M-step), {lib['updates']['local']['rms_change_outside_mm']:.2f} mm "
          f"(input_marginal='local', the default)")
    print(f"wrote {out}/ (fig3.png, fig4.png, fig5.png, table1.md, summary.json, models/, and "
          f"the session: history.json, log/; see liveteach history {out}) and "
          f"{out / 'model_demo'}/", file=sys.stderr)
    return 0
