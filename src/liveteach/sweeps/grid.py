"""A sweep's grid: the cells (one experiment run each) from axes given on the command line or in
a TOML file, each with a stable id so that a resumed sweep knows which cells it has.

A grid is a mapping ``axis -> list of values``; its cells are the Cartesian product, in the order
the axes are given. ``seeds`` (the simulated person and demonstration of each run) and, for
peg-in-hole, ``blocked`` (the holes capped, all 14 sets that leave a hole open by default) are
axes like any metaparameter.
"""
from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib


class GridError(ValueError):
    """A grid that cannot be run: an unknown axis, a bad value, an empty axis."""


@dataclass(frozen=True)
class Cell:
    """One run of a sweep: an experiment and its parameters (JSON-ready values)."""

    experiment: str
    params: tuple[tuple[str, Any], ...]

    @property
    def id(self) -> str:
        """12 hex digits of the SHA-1 of the experiment and its sorted parameters: the same cell
        has the same id in every sweep and on every machine."""
        text = json.dumps([self.experiment, sorted(self.params)], sort_keys=True)
        return hashlib.sha1(text.encode()).hexdigest()[:12]

    def kwargs(self) -> dict:
        return dict(self.params)


def parse_range(text: str) -> list[int]:
    """``"0-49"`` -> 0..49, ``"0:50"`` -> 0..49, ``"1,4,7"`` -> [1, 4, 7] (mixable: ``"0-2,9"``)."""
    out = []
    for part in str(text).split(","):
        part = part.strip()
        try:
            if ":" in part:
                a, b = part.split(":")
                out.extend(range(int(a), int(b)))
            elif "-" in part:
                a, b = part.split("-")
                out.extend(range(int(a), int(b) + 1))
            else:
                out.append(int(part))
        except ValueError:
            raise GridError(f"seeds {text!r}: give integers as '0-49', '0:50' or '1,4,7'") from None
    if not out:
        raise GridError(f"seeds {text!r} is empty")
    return out


def expand(experiment: str, axes: Mapping[str, Sequence]) -> list[Cell]:
    """The cells of ``axes`` (Cartesian product, in the given order of axes and values)."""
    names = list(axes)
    for n in names:
        if len(axes[n]) == 0:
            raise GridError(f"axis {n!r} has no values")
    cells = [Cell(experiment, tuple(zip(names, values)))
             for values in itertools.product(*(list(axes[n]) for n in names))]
    ids = [c.id for c in cells]
    if len(set(ids)) != len(ids):
        raise GridError("the grid repeats a cell (a value given twice on one axis)")
    return cells


def read_toml(path) -> tuple[str | None, dict[str, list]]:
    """A grid file: ``experiment = "peg-in-hole"`` (optional) and a ``[grid]`` table of axes,
    each a list of values (``seeds`` may also be a range string such as ``"0-49"``; ``blocked``
    is a list of hole sets, each a list; any other key is refused)::

        experiment = "peg-in-hole"
        [grid]
        seeds = "0-49"
        blocked = [[1], [2], [1, 3]]
        alpha = [5.0, 10.0]
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise GridError(f"{path}: not a TOML file ({e})") from None
    unknown = sorted(set(data) - {"experiment", "grid"})
    if unknown:  # a misspelt key would otherwise be dropped without a word
        raise GridError(f"{path}: unknown key(s) {', '.join(map(repr, unknown))}; a grid file "
                        f"holds `experiment = \"...\"` and a [grid] table")
    grid = data.get("grid")
    if not isinstance(grid, dict) or not grid:
        raise GridError(f"{path}: needs a [grid] table with at least one axis")
    axes = {}
    for k, v in grid.items():
        if k in ("seeds", "seed") and isinstance(v, (str, int)):
            v = parse_range(str(v))
        if not isinstance(v, list):
            raise GridError(f"{path}: grid.{k} must be a list of values")
        if k == "blocked" and any(isinstance(b, int) for b in v):
            # [1, 3] could mean the sets {1} and {3} or the one set {1, 3}: say which
            raise GridError(f"{path}: grid.blocked is a list of hole sets, each a list: write "
                            f"{[[b] if isinstance(b, int) else b for b in v]} for "
                            f"{len(v)} cells, or {[[b for b in v if isinstance(b, int)]]} for "
                            f"one cell with those holes blocked")
        axes[k] = v
    exp = data.get("experiment")
    if exp is not None and not isinstance(exp, str):
        raise GridError(f"{path}: experiment must be a string")
    return exp, axes
