"""``liveteach peg-in-hole``: the teleoperation paper's experiment (parses and calls the scenario)."""
from __future__ import annotations

import argparse
import json
import sys

from liveteach.models.partial import INPUT_MARGINAL


def register(subparsers) -> None:
    """Add the ``peg-in-hole`` subcommand."""
    p = subparsers.add_parser(
        "peg-in-hole",
        help="supervisory teleoperation with online mini-batch learning (MuJoCo peg-in-hole)",
        description="Original teleoperated demonstration and fit, then supervised cycles: a cap "
                    "blocks holes near the end of cycle 1, the simulated operator corrects the "
                    "agent in cycle 2, later cycles show what it learned. Writes fig3.png, "
                    "fig4.png, table1.md, fig5.png, models/*.npz and summary.json to --out.")
    p.add_argument("--blocked", default="1",
                   help="holes blocked near the end of cycle 1, comma separated (1-4 in visiting "
                        "order; default 1)")
    p.add_argument("--cycles", type=int, default=3, help="supervised cycles (>= 3, default 3)")
    p.add_argument("--batch-size", type=int, default=3000, help="points per mini batch (3000)")
    p.add_argument("--alpha", type=float, default=10.0, help="weight of the old model (10)")
    p.add_argument("--threshold", type=float, default=0.7,
                   help="dominance above which samples are recorded, in (0.1, 0.9) (0.7)")
    p.add_argument("--input-marginal", choices=("seed", "keep", "local"),
                   default=INPUT_MARGINAL,
                   help="the learner's partial update: local (the library's local correction, "
                        "default; see liveteach update), seed (the paper's M-step) or keep")
    p.add_argument("--power-deadband", type=float, default=None, metavar="W",
                   help="DAD's inflow power deadband, W, >= 0 (default 5e-4)")
    p.add_argument("--outflow-deadband", type=float, default=None, metavar="W",
                   help="DAD's outflow power deadband, W, >= 0 (default 3e-4)")
    p.add_argument("--coupling-gain", type=float, default=None, metavar="N_S_PER_M",
                   help="the kinesthetic coupling's gain, N s/m, >= 0 (default 30)")
    p.add_argument("--no-coupling", action="store_true",
                   help="switch the kinesthetic coupling off in the main run")
    p.add_argument("--no-workload", action="store_true",
                   help="skip the three-condition workload comparison (fig5.png)")
    p.add_argument("--workload-operators", type=int, default=3,
                   help="simulated operators per workload condition (3)")
    p.add_argument("--workload-cycles", type=int, default=3,
                   help="cycles per workload run (3)")
    p.add_argument("--seed", type=int, default=0, help="random seed (0)")
    p.add_argument("--fault", action="append", default=None, metavar="SPEC",
                   help="inject a fault into the supervised execution, e.g. dropout:0.05, "
                        "stale:0.2, delay:0.05, jitter:0.02, spike:20, letgo:1.5 (repeatable); "
                        "if the master link becomes unusable the run stops safely, exit code 3")
    p.add_argument("--realtime", action="store_true",
                   help="pace the supervised execution on the wall clock at 1 kHz (learning on a "
                        "worker thread) and print its tick timing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--force", action="store_true",
                   help="if --out holds a session, move it aside to OUT.old-YYYYmmdd-HHMMSS "
                        "(nothing is deleted) instead of refusing")
    p.set_defaults(func=run)

    p = subparsers.add_parser(
        "faults", help="the peg-in-hole experiment under each injected fault (a measured table)",
        description="Runs the default experiment (hole 1 blocked, no workload) once per fault "
                    "kind and intensity and writes faults.md and faults.json to --out.")
    p.add_argument("--seed", type=int, default=0, help="random seed (0)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--force", action="store_true",
                   help="if --out holds runs of an earlier table, move its runs/ folder aside to "
                        "runs.old-YYYYmmdd-HHMMSS (nothing is deleted) instead of refusing")
    p.set_defaults(func=run_faults)


def run(args: argparse.Namespace) -> int:
    """Run the scenario with the parsed arguments; prints the main numbers; returns 0, or 3
    after a safe stop (the master link unusable under an injected fault; reason on stderr)."""
    from liveteach.scenarios.peg_in_hole import run_peg_in_hole

    given = {k: getattr(args, k) for k in ("power_deadband", "outflow_deadband", "coupling_gain")
             if getattr(args, k) is not None}  # the scenario's defaults otherwise
    s = run_peg_in_hole(args.out, blocked=args.blocked, cycles=args.cycles,
                        batch_size=args.batch_size, alpha=args.alpha, threshold=args.threshold,
                        coupling=not args.no_coupling, seed=args.seed,
                        workload=not args.no_workload, progress=not args.no_progress,
                        workload_operators=args.workload_operators,
                        workload_cycles=args.workload_cycles, realtime=args.realtime,
                        faults=args.fault, force=args.force,
                        input_marginal=args.input_marginal, **given)
    brief = {k: s[k] for k in ("holes", "locality_rms_mm", "updates", "update_ms",
                               "dominance_max", "timing", "stopped")}
    print(json.dumps(brief, indent=1))
    if args.realtime:
        print(format_realtime(s["realtime"]))
    if not s["stopped"]:  # the experiment's criteria (liveteach.scenarios.peg_in_hole.criteria)
        from liveteach.scenarios.peg_in_hole.criteria import judge
        fails = judge(s, args.threshold)
        print("liveteach peg-in-hole: " + ("meets the experiment's criteria" if not fails else
                                           "does not meet the experiment's criteria: "
                                           + "; ".join(fails)), file=sys.stderr)
    if s["stopped"]:
        st = s["stopped"]
        print(f"liveteach peg-in-hole: stopped safely at t = {st['t_s']:.2f} s (command at zero at "
              f"{st['halted_t_s']:.2f} s): {st['reason']}; outputs up to the stop in {args.out}",
              file=sys.stderr)
        return 3
    return 0


def format_realtime(r: dict) -> str:
    """The tick-timing table of a real-time run (``summary["realtime"]``)."""
    from liveteach.runtime.loop import format_tick_summary
    return (format_tick_summary({k: v for k, v in r.items() if k != "update_errors"})
            + f"; failed updates: {len(r.get('update_errors', []))}")


def run_faults(args: argparse.Namespace) -> int:
    """Run the fault table; prints where it is; returns 0."""
    from liveteach.scenarios.peg_in_hole.faults import run_fault_table
    rows = run_fault_table(args.out, seed=args.seed, force=args.force)
    ok = sum(r["outcome"] == "ok" for r in rows)
    stops = sum(r["outcome"].startswith("stopped safely") for r in rows)
    print(f"{len(rows)} fault cells: {ok} meet every criterion, {stops} stopped safely, "
          f"{len(rows) - ok - stops} failed; table in {args.out}/faults.md")
    return 0
