"""Subcommands of the SAPHARI arm experiments: ``goal-refinement`` and ``nullspace``."""
from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``goal-refinement`` and ``nullspace``."""
    p = sub.add_parser("goal-refinement",
                       help="KUKA LWR4: refine a point-to-point goal by kinesthetic teaching",
                       description="Teach a point-to-point motion kinesthetically (HMM), then let a "
                                   "simulated person guide the end effector to a goal 100 mm away "
                                   "in each of --refinements executions; writes summary.json "
                                   "(goal_error_mm) and goal_refinement.png into --out.")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=int, default=0, help="seed of demonstrations and person (0)")
    p.add_argument("--refinements", type=int, default=4, help="guided executions (default 4)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--force", action="store_true",
                   help="move an earlier run in --out aside (nothing is deleted) instead of refusing")
    p.set_defaults(func=_goal_refinement)

    p = sub.add_parser("nullspace",
                       help="KUKA LWR4: learn an elbow motion in the null space around an obstacle",
                       description="A simulated person pushes the elbow away from an obstacle while "
                                   "the end effector keeps its path; the elbow paths train an "
                                   "elbow HMM inserted at low priority; writes summary.json and "
                                   "figures into --out.")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=int, default=0, help="seed of demonstrations and person (0)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--force", action="store_true",
                   help="move an earlier run in --out aside (nothing is deleted) instead of refusing")
    p.set_defaults(func=_nullspace)


def _goal_refinement(args) -> int:
    from liveteach.scenarios.arm.goal_refinement import run_goal_refinement
    run_goal_refinement(args.out, seed=args.seed, refinements=args.refinements,
                        progress=not args.quiet, force=args.force)
    return 0


def _nullspace(args) -> int:
    from liveteach.scenarios.arm.nullspace import run_nullspace
    run_nullspace(args.out, seed=args.seed, progress=not args.quiet, force=args.force)
    return 0
