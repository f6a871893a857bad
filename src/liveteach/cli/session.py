"""``liveteach history``, ``liveteach revert`` and ``liveteach resume``: a teaching session's
model versions, undo, and continuing it."""
from __future__ import annotations

import argparse
import time

from liveteach.cli.argtypes import positive_int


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
    p = subparsers.add_parser(
        "resume", help="continue a recorded peg-in-hole session from its current versions",
        description="Run more supervised cycles of the session in SESSION_DIR (written by "
                    "'liveteach peg-in-hole --out SESSION_DIR') from the current model of each "
                    "axis, with the session's settings and faults; new versions go into the same "
                    "history, the log continues, the measures go to resume_NN.json and its "
                    "figures to resume_NN_fig3.png and resume_NN_fig4.png. A session stopped "
                    "during the fit is fitted from its recorded demonstration and continues.")
    p.add_argument("session", metavar="SESSION_DIR", help="session folder")
    p.add_argument("--cycles", type=positive_int, default=None,
                   help="supervised cycles to run (default 2; a session stopped before its "
                        "supervised execution runs the cycles it planned)")
    p.add_argument("--realtime", action="store_true", help="pace the cycles on the wall clock")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=resume)


def format_history(h) -> str:
    """The version table of a :class:`liveteach.storage.session.ModelHistory` as text."""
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
    from liveteach.storage.session import ModelHistory
    h = ModelHistory(args.session, create=False)
    print(format_history(h))
    return 0


def revert(args: argparse.Namespace) -> int:
    """Make a version current (a version that is already current: says so, changes nothing);
    returns 0."""
    from liveteach.storage.session import ModelHistory, SessionLock
    h = ModelHistory(args.session, create=False)
    with SessionLock(args.session):  # not while a session runs there (it writes the history)
        return _revert(h, args)


def _revert(h, args) -> int:
    rec = h.get(args.version)
    axis = "xyz"[rec.axis] if 0 <= rec.axis < 3 else rec.axis
    before = h.current_ids.get(rec.axis)
    if before == rec.id:  # nothing to do: no revert event, history.json untouched
        print(f"axis {axis}: version {rec.id} is already current; nothing changed")
        return 0
    r = h.revert(args.version)
    print(f"axis {axis}: current version {before} -> {r.id}")
    return 0


def resume(args: argparse.Namespace) -> int:
    """Resume a session; prints what it started from and the measures; 0, or 3 after a safe
    stop."""
    import json
    import sys

    from liveteach.scenarios.peg_in_hole.resume import resume_session
    s = resume_session(args.session, cycles=args.cycles, progress=not args.no_progress,
                       realtime=args.realtime)
    print(json.dumps({k: s[k] for k in ("resume", "started_from", "new_versions", "current",
                                        "holes", "locality_outside_interventions_mm",
                                        "stopped")}, indent=1))
    if s["stopped"]:
        print(f"liveteach resume: stopped safely: {s['stopped']['reason']}", file=sys.stderr)
        return 3
    return 0
