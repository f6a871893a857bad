"""``liveteach sweep``: run an experiment over a grid of seeds, conditions and metaparameters on
Dask, and report its success rate (parses and calls :mod:`liveteach.sweeps`)."""
from __future__ import annotations

import sys

EXPERIMENT_NAMES = ("peg-in-hole", "faults", "goal-refinement", "nullspace")


def register(subparsers) -> None:
    """Add the ``sweep`` command with one subcommand per experiment and ``report``."""
    p = subparsers.add_parser(
        "sweep", help="an experiment over many seeds and conditions on Dask, and its report",
        description="Runs an experiment over a grid (seeds x blocked-hole sets x faults x "
                    "metaparameters) on a Dask cluster, writing one row per cell to a Parquet "
                    "table (CSV beside it) as cells finish; `liveteach sweep report TABLE` gives "
                    "the success rate with its 95 % interval, the failure reasons and figures.")
    sub = p.add_subparsers(dest="sweep_command", metavar="EXPERIMENT")
    for name in EXPERIMENT_NAMES:
        q = sub.add_parser(name, help=f"sweep {name}")
        q.add_argument("--seeds", default=None,
                       help="seeds, e.g. 0-49, 0:50 or 1,4,7 (default: peg-in-hole 0-49, "
                            "goal-refinement 0-99, nullspace 0-19, faults 0)")
        if name in ("peg-in-hole", "faults"):
            q.add_argument("--blocked", action="append", default=None, metavar="HOLES",
                           help="a blocked-hole set such as 1 or 1,3 (repeatable; 'all' for the "
                                "14 sets that leave a hole open, peg-in-hole's default)")
            q.add_argument("--fault", action="append", default=None, metavar="SPEC",
                           help="a fault spec per cell, e.g. dropout:0.05 or "
                                "'delay:0.02,jitter:0.02' (repeatable; faults' default: the "
                                "fault table's 22 specs)")
        q.add_argument("--param", action="append", default=[], metavar="NAME=V1,V2",
                       help="a metaparameter axis, e.g. alpha=5,10,20 or batch_size=1000,3000 "
                            "(repeatable; peg-in-hole takes alpha, batch_size, threshold, "
                            "n_components, coupling, cycles, time_scale, input_marginal, "
                            "power_deadband, outflow_deadband (W), coupling_gain (N s/m))")
        q.add_argument("--config", default=None,
                       help="a TOML grid file ([grid] table of axes); the options above add to "
                            "or override its axes")
        q.add_argument("--out", required=True, help="the table (a .parquet file; CSV beside it)")
        q.add_argument("--resume", action="store_true",
                       help="run only the cells not yet in --out")
        q.add_argument("--retry-errors", action="store_true",
                       help="with --resume: run again the cells that raised")
        q.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="an existing Dask scheduler, e.g. tcp://HOST:8786 (default: a local "
                            "cluster of --workers processes on 127.0.0.1)")
        q.add_argument("--workers", type=int, default=None,
                       help="worker processes of the local cluster (default: one per core; 0: "
                            "run the cells one after another in this process)")
        q.add_argument("--keep-runs", action="store_true",
                       help="keep the run folders of cells that met the criteria too (those that "
                            "failed are always kept)")
        q.add_argument("--no-progress", action="store_true", help="no progress bar")
        q.set_defaults(func=run, experiment=name)
    q = sub.add_parser("report", help="success rate, failure reasons and figures of a table")
    q.add_argument("table", help="a table written by liveteach sweep")
    q.add_argument("--out", default=None, help="folder of the report (default: beside the table, s.parquet -> s.report/)")
    q.add_argument("--no-figures", action="store_true", help="only report.md and report.json")
    q.set_defaults(func=report)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    p = subparsers.add_parser(
        "tune", help="Optuna over the metaparameters of DAD and learning (multi-objective)",
        description="Each trial runs peg-in-hole over --seeds x --blocked with metaparameters "
                    "drawn by Optuna (alpha, batch size, threshold, components, the two DAD "
                    "power deadbands, the coupling gain) and scores the "
                    "success rate (maximised), the operator's time in control and the change "
                    "outside the correction (minimised). The study is stored in --storage "
                    "(SQLite by default; any RDB URL) and resumes where it stopped. Writes the "
                    "Pareto front and the parameters' importances to --out.")
    p.add_argument("experiment", choices=["peg-in-hole"], help="the experiment tuned")
    p.add_argument("--seeds", default="0-4", help="seeds of every trial (default 0-4)")
    p.add_argument("--blocked", action="append", default=None, metavar="HOLES",
                   help="blocked-hole sets of every trial (repeatable; default 1 and 2,4)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="a parameter held fixed in every trial, e.g. time_scale=0.5")
    p.add_argument("--trials", type=int, default=20, help="trials to add to the study (20)")
    p.add_argument("--out", required=True, help="folder of the cells' table and the report")
    p.add_argument("--storage", default=None,
                   help="Optuna storage: a file (SQLite) or an RDB URL such as "
                        "postgresql://user@host/db (default OUT/study.db)")
    p.add_argument("--study", default="peg-in-hole", help="study name (peg-in-hole)")
    p.add_argument("--sampler-seed", type=int, default=0, help="seed of Optuna's sampler (0)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://HOST:8786")
    p.add_argument("--workers", type=int, default=None,
                   help="processes of the local cluster (default one per core; 0: in-process)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=tune)


def _axes(args) -> dict:
    from liveteach.sweeps.experiments import BLOCKED_SETS, convert, default_axes
    from liveteach.sweeps.grid import GridError, parse_range, read_toml

    axes = default_axes(args.experiment)
    if args.config:
        exp, file_axes = read_toml(args.config)
        if exp is not None and exp != args.experiment:
            raise GridError(f"{args.config} is a grid for {exp}, not {args.experiment}")
        axes.update(file_axes)
    if args.seeds is not None:
        axes["seed"] = parse_range(args.seeds)
    if getattr(args, "blocked", None):
        axes["blocked"] = (list(BLOCKED_SETS) if args.blocked == ["all"] else
                           [[int(h) for h in b.split(",")] for b in args.blocked])
    if getattr(args, "fault", None):
        axes["faults"] = list(args.fault)
    for item in args.param:
        name, sep, values = item.partition("=")
        if not sep or not values:
            raise GridError(f"--param {item!r}: give NAME=V1,V2,...")
        axes[name.strip().replace("-", "_")] = [v.strip() for v in values.split(",")]
    if "seeds" in axes:
        axes["seed"] = axes.pop("seeds")
    return convert(args.experiment, axes)


def run(args) -> int:
    """Exit 0 when every cell ran (whether or not it met the criteria), 1 when a cell raised (the
    first errors are printed; each is a row of the table), 130 when interrupted."""
    from liveteach.sweeps.experiments import check_cells
    from liveteach.sweeps.grid import expand
    from liveteach.sweeps.run import run_sweep
    from liveteach.sweeps.table import SweepTable

    cells = expand(args.experiment, _axes(args))
    check_cells(cells)  # a bad value is refused now, not raised by every cell in a worker
    table = SweepTable(args.out)
    scheduler = "in-process" if args.workers == 0 else args.scheduler
    print(f"liveteach sweep: {len(cells)} cells of {args.experiment} -> {table.path}",
          file=sys.stderr)
    try:
        stats = run_sweep(cells, table, runs_dir=table.path.with_suffix(".runs"),
                          scheduler=scheduler, n_workers=args.workers or None,
                          resume=args.resume, retry_errors=args.retry_errors,
                          keep_runs=args.keep_runs, progress=not args.no_progress)
    except KeyboardInterrupt:
        ids = {c.id for c in cells}
        done = sum(1 for r in table.rows if r["cell_id"] in ids)
        print(f"\nliveteach sweep: interrupted; {done} of {len(cells)} cells are in "
              f"{table.path}. Run the same command with --resume to run the rest.",
              file=sys.stderr)
        return 130
    print(f"ran {stats['ran']} cells ({stats['skipped']} already in the table) in "
          f"{stats['wall_s']:.0f} s: {stats['ran'] - stats['failed']} met the criteria, "
          f"{stats['failed']} failed ({stats['errors']} raised); table {table.path}, "
          f"CSV {table.path.with_suffix('.csv')}")
    if stats["errors"]:
        ids = {c.id for c in cells}
        errors = sorted({r["error"] for r in table.rows if r["cell_id"] in ids and r.get("error")})
        print(f"liveteach sweep: {stats['errors']} cells raised, with "
              + "; ".join(errors[:3]) + (f" and {len(errors) - 3} other errors"
                                          if len(errors) > 3 else "")
              + f". Each is a row of the table (its traceback too); `liveteach sweep report "
              f"{table.path}` counts them, and --resume --retry-errors runs them again.",
              file=sys.stderr)
        return 1
    return 0


def report(args) -> int:
    from liveteach.sweeps.report import markdown, write_report

    summary = write_report(args.table, args.out, figures=not args.no_figures)
    print(markdown(summary, args.table))
    return 0


def tune(args) -> int:
    from liveteach.sweeps.experiments import check_cells, convert
    from liveteach.sweeps.grid import GridError, expand, parse_range
    from liveteach.sweeps.tune import tune_in_folder

    if args.trials < 1:
        raise GridError(f"--trials must be >= 1, got {args.trials}")
    axes = {"seed": parse_range(args.seeds),
            "blocked": [[int(h) for h in b.split(",")] for b in (args.blocked or ["1", "2,4"])]}
    for item in args.param:
        name, sep, value = item.partition("=")
        if not sep:
            raise GridError(f"--param {item!r}: give NAME=VALUE")
        axes[name.strip().replace("-", "_")] = [value.strip()]
    axes = convert(args.experiment, axes)
    check_cells(expand(args.experiment, axes))  # the fixed values, with the space's defaults
    report = tune_in_folder(args.experiment, axes, args.out,
                            storage=args.storage, study_name=args.study, n_trials=args.trials,
                            scheduler="in-process" if args.workers == 0 else args.scheduler,
                            n_workers=args.workers or None, seed=args.sampler_seed,
                            progress=not args.no_progress)
    print(f"study {report['study']}: {report['complete']} complete trials of {report['trials']}; "
          f"Pareto front ({len(report['pareto'])} trials):")
    for r in report["pareto"]:
        print(f"  trial {r['trial']}: success {100 * r['success_rate']:.0f} %, operator "
              f"{r['operator_time_s']:.2f} s, locality {r['locality_rms_mm']:.2f} mm; " +
              ", ".join(f"{k}={v:.4g}" for k, v in r.items() if k not in (
                  "trial", "success_rate", "operator_time_s", "locality_rms_mm")))
    print(f"wrote {report['folder']}/pareto.json, pareto.png, importances.png; cells in "
          f"{report['cells']}")
    return 0
