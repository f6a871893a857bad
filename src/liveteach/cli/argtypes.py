"""Types for the command line's options: each turns the typed text into a value or raises
``argparse.ArgumentTypeError`` with what is wrong (argparse prints it after the option's name and
exits 2), so a bad value is refused before anything runs."""
from __future__ import annotations

import argparse


def int_range(lo: int, hi: int | None = None, note: str | None = None):
    """An integer in ``[lo, hi]`` (``hi`` None: no upper bound); ``note`` is added to the message
    (what the values mean)."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < lo or (hi is not None and v > hi):
            bound = f">= {lo}" if hi is None else f"in {lo}-{hi}"
            raise argparse.ArgumentTypeError(
                f"must be an integer {bound}{f' ({note})' if note else ''}, got {text}")
        return v
    return parse


#: an integer >= 1
positive_int = int_range(1)
