"""``liveteach history`` and ``liveteach revert``: a teaching session's model versions."""
from __future__ import annotations

import argparse
import time


def register(subparsers) -> None:
    """Add the ``history`` and ``revert`` subcommands."""
    p = subparsers.add_parser(
        "history", help="list the model versions of a teaching session",
        description="One row per model version of SESSION_DIR: id, parent, wall time, axis, "
                    "phase range and size of its batch, alpha; '*' marks each axis' current "
                    "version.")
    p.add_argument("session", metavar="SESSION_DIR", help="session folder")
    p.set_defaults(func=history)
    p = subparsers.add_parser(
        "revert", help="make an earlier model version current (nothing is deleted)",
        description="Make VERSION the current model of its axis in SESSION_DIR; the next update "
                    "on that axis is learned from it. Do not run it while the session runs.")
    p.add_argument("session", metavar="SESSION_DIR", help="session folder")
    p.add_argument("version", metavar="VERSION", type=int, help="version id (see history)")
    p.set_defaults(func=revert)


def format_history(h) -> str:
    """The version table of a :class:`liveteach.session.ModelHistory` as text."""
    rows = [("", "id", "parent", "time", "axis", "phase range (rad)", "points", "alpha", "note")]
    cur = set(h.current_ids.values())
    for r in h.versions():
        pr = "-" if r.phase_range is None else f"{r.phase_range[0]:.3f}-{r.phase_range[1]:.3f}"
        rows.append(("*" if r.id in cur else "", str(r.id), "-" if r.parent is None else
                     str(r.parent), time.strftime("%Y-%m-%d %H:%M:%S",
                                                  time.localtime(r.wall_time)),
                     "xyz"[r.axis] if 0 <= r.axis < 3 else str(r.axis), pr, str(r.n_points),
                     "-" if r.alpha is None else f"{r.alpha:g}", r.note))
    w = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w[i]) for i, c in enumerate(row)).rstrip() for row in rows)


def history(args: argparse.Namespace) -> int:
    """Print the version table; returns 0."""
    from ..session import ModelHistory
    h = ModelHistory(args.session, create=False)
    print(format_history(h))
    return 0


def revert(args: argparse.Namespace) -> int:
    """Make a version current; returns 0."""
    from ..session import ModelHistory
    h = ModelHistory(args.session, create=False)
    before = h.current_ids.get(h.get(args.version).axis)
    r = h.revert(args.version)
    print(f"axis {'xyz'[r.axis] if 0 <= r.axis < 3 else r.axis}: current version {before} -> "
          f"{r.id}")
    return 0
