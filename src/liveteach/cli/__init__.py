"""The ``liveteach`` command: parses arguments and calls the library and the scenarios.

Each group of subcommands lives in ``liveteach.cli.<name>`` and exposes
``register(subparsers)``, which adds its parsers and sets ``func`` (called with the parsed args and
returning an exit code).
"""
from __future__ import annotations

import argparse
import importlib
import sys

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


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError) as e:  # bad input: one clear line, no traceback
        print(f"liveteach {args.command}: error: {e}", file=sys.stderr)
        return 2
