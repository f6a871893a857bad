"""The ``liveteach`` command: parses arguments and calls the library and the scenarios.

Each group of subcommands lives in ``liveteach.cli.<name>`` and exposes
``register(subparsers)``, which adds its parsers and sets ``func`` (called with the parsed args and
returning an exit code).
"""
from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading

# Modules in liveteach.cli that add subcommands, in the order they appear in --help.
COMMAND_MODULES = ("models", "arm", "hmm", "teleop", "teach", "session", "sweep", "study")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="liveteach",
        description="Teach a robot while it works: fit, update and plot motion models, and run "
                    "the experiments of the teleoperation paper and the SAPHARI report.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"liveteach.cli.{name}").register(sub)
    return parser


def _stop_as_interrupt(signum, frame):
    """SIGTERM or SIGHUP (a terminal closed, a ``kill``): the same orderly end as Ctrl+C, so a
    run closes its session (log, versions, summary so far) instead of dying mid-write."""
    raise KeyboardInterrupt(signal.Signals(signum).name)


def _on_stop_signals():
    """Install :func:`_stop_as_interrupt` for SIGTERM and SIGHUP (main thread only); returns a
    function that puts the previous handlers back."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    names = [n for n in ("SIGTERM", "SIGHUP") if hasattr(signal, n)]
    before = {n: signal.signal(getattr(signal, n), _stop_as_interrupt) for n in names}

    def restore():
        for n, h in before.items():
            signal.signal(getattr(signal, n), h)
    return restore


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code (2: bad input, 130:
    interrupted by Ctrl+C, SIGTERM or SIGHUP, after the run has closed what it was writing)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    restore = _on_stop_signals()
    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError) as e:  # bad input: one clear line, no traceback
        print(f"liveteach {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:  # commands that handle it themselves never get here
        why = f" ({e.args[0]})" if e.args else ""
        out = getattr(args, "out", None)
        print(f"\nliveteach {args.command}: interrupted{why}"
              + (f"; what was written is kept in {out}" if out else ""), file=sys.stderr)
        return 130
    finally:
        restore()
