"""The experiments a sweep can run, each as a function of one cell's parameters that returns one
flat row: the cell's measures, whether the run meets the experiment's criteria and, if not, why.

Every run writes its session into a folder of its own (the experiments' usual outputs, without
figures); the sweep keeps or removes it (``keep_runs``).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

#: Every set of blocked holes that leaves at least one hole open (the 14 non-empty proper
#: subsets of {1, 2, 3, 4}), smallest first: peg-in-hole's default ``blocked`` axis.
BLOCKED_SETS = tuple(list(c) for n in (1, 2, 3) for c in itertools.combinations((1, 2, 3, 4), n))

#: goal refinement's criterion (issue 18): the end point within 10 mm of the new goal after the
#: 4th guided execution.
GOAL_TOLERANCE_MM = 10.0


@dataclass(frozen=True)
class Experiment:
    """A runnable experiment: its parameters (name -> converter of a grid value) with defaults for
    the axes a sweep varies when none is given, the function that runs one cell, and ``check``:
    one cell's parameters checked as the run will check them (raises ``ValueError``), so that a
    bad value is refused before the sweep starts."""

    name: str
    run: Callable[[dict, Path], dict]
    params: dict[str, Callable[[Any], Any]]
    default_axes: dict[str, list]
    check: Callable[[dict], None] | None = None


def _blocked(v) -> list[int]:
    holes = [int(h) for h in (str(v).replace("+", ",").split(",") if isinstance(v, str) else
                              ([v] if isinstance(v, int) else v))]
    if not holes or len(set(holes)) != len(holes) or not all(1 <= h <= 4 for h in holes) \
            or len(holes) == 4:
        raise ValueError(f"blocked {v!r}: give 1 to 3 distinct holes of 1-4, e.g. [1, 3]")
    return sorted(holes)


def _faults(v) -> str:
    from liveteach.sim.faults import parse_faults
    spec = "" if v in (None, "", "none") else str(v)
    parse_faults(spec.split(",") if spec else None)  # refuses a bad spec now, not in a worker
    return spec


def _bool(v) -> bool:
    if isinstance(v, bool):
        return v
    if str(v).lower() in ("1", "true", "yes", "on"):
        return True
    if str(v).lower() in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"{v!r} is not a yes/no value")


def _nonnegative(unit: str) -> Callable[[Any], float]:
    """A converter to a finite float >= 0 (``unit`` for its message), refusing others now rather
    than in a worker."""
    def convert(v) -> float:
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"{v!r} is not a number ({unit}, >= 0)") from None
        if not (x >= 0 and x != float("inf")):
            raise ValueError(f"{v!r} must be a finite number >= 0 ({unit})")
        return x
    return convert


def _peg_options(params: dict) -> tuple[dict, list | None]:
    """A peg-in-hole cell's parameters as the run takes them: the rest, and the fault specs."""
    p = dict(params)
    faults = p.pop("faults", "")
    return p, (faults.split(",") if faults else None)


def _peg_in_hole(params: dict, folder: Path) -> dict:
    from liveteach.scenarios.peg_in_hole.criteria import judge
    from liveteach.scenarios.peg_in_hole import run_peg_in_hole

    p, faults = _peg_options(params)
    s = run_peg_in_hole(folder, faults=faults, workload=False, figures=False, progress=False, **p)
    fails = judge(s, p.get("threshold", 0.7))
    row = {"success": not fails, "reasons": "; ".join(fails),
           "locality_rms_mm": s["locality_rms_mm"], "locality_max_mm": s["locality_max_mm"],
           "dominance_first_cycle": s["dominance_max"]["first_cycle"],
           "dominance_last_cycle": s["dominance_max"]["last_cycle"],
           "updates": s["updates"], "rejected_batches": len(s["rejected_batches"]),
           "stopped": bool(s["stopped"]),
           "operator_time_s": sum(i[1] - i[0] for i in s["operator"]["interventions"]),
           "fault_episodes": len(s["fault_episodes"]),
           "simulated_s": s["timing"]["simulated_s"]}
    for h in s["holes"]:
        for key in ("depth_first_cycle_mm", "depth_last_cycle_mm", "depth_final_model_mm"):
            row[f"hole{h['hole']}_{key}"] = h[key]
    return row


def _check_peg_in_hole(params: dict) -> None:
    """The run's own checks (:class:`~liveteach.scenarios.peg_in_hole.config.PegInHoleConfig`)."""
    from liveteach.scenarios.peg_in_hole.config import PegInHoleConfig

    p, faults = _peg_options(params)
    PegInHoleConfig(faults=faults, workload=False, progress=False, figures=False, **p)


def _check_goal_refinement(params: dict) -> None:
    from liveteach.numerics.validation import check_int

    check_int("seed", params.get("seed", 0), min=0)
    check_int("refinements", params.get("refinements", 4), min=1)


def _goal_refinement(params: dict, folder: Path) -> dict:
    from liveteach.scenarios.arm.goal_refinement import run_goal_refinement

    s = run_goal_refinement(folder, progress=False, **params)
    e = s["goal_error_mm"]
    k = min(4, len(e) - 1)
    ok = e[k] < GOAL_TOLERANCE_MM
    row = {"success": ok, "reasons": "" if ok else
           f"end point {e[k]:.1f} mm from the goal after refinement {k} (limit "
           f"{GOAL_TOLERANCE_MM:.0f} mm)", "goal_error_final_mm": e[-1],
           "simulated_s": s.get("simulated_time_s")}
    row.update({f"goal_error_{i}_mm": v for i, v in enumerate(e)})
    return row


def _nullspace(params: dict, folder: Path) -> dict:
    from liveteach.scenarios.arm.nullspace import run_nullspace

    s = run_nullspace(folder, progress=False, **params)
    c = s["obstacle_clearance_mm"]
    fails = []
    if not c["after_learning"] > 0.0:
        fails.append(f"the learned elbow path hits the obstacle (clearance "
                     f"{c['after_learning']:.1f} mm)")
    if not s["ee_error_max_mm_after_learning"] <= 5.0:
        fails.append(f"end effector off its path by {s['ee_error_max_mm_after_learning']:.1f} mm "
                     "after learning (limit 5 mm)")
    return {"success": not fails, "reasons": "; ".join(fails),
            "clearance_before_mm": c["before_learning"], "clearance_after_mm": c["after_learning"],
            "ee_error_max_after_mm": s["ee_error_max_mm_after_learning"],
            "elbow_displacement_mm": s["elbow_displacement_mm_during_push"],
            "simulated_s": s.get("simulated_time_s")}


_PEG = {"seed": int, "blocked": _blocked, "faults": _faults, "alpha": float,
        "batch_size": int, "threshold": float, "n_components": int, "coupling": _bool,
        "cycles": int, "time_scale": float, "input_marginal": str,
        "power_deadband": _nonnegative("W"), "outflow_deadband": _nonnegative("W"),
        "coupling_gain": _nonnegative("N s/m")}

EXPERIMENTS = {
    "peg-in-hole": Experiment("peg-in-hole", _peg_in_hole, _PEG,
                              {"seed": list(range(50)), "blocked": list(BLOCKED_SETS)},
                              _check_peg_in_hole),
    "faults": Experiment("faults", _peg_in_hole, _PEG, {"seed": [0], "faults": None},
                         _check_peg_in_hole),
    "goal-refinement": Experiment("goal-refinement", _goal_refinement,
                                  {"seed": int, "refinements": int}, {"seed": list(range(100))},
                                  _check_goal_refinement),
    "nullspace": Experiment("nullspace", _nullspace, {"seed": int}, {"seed": list(range(20))}),
}


def default_axes(name: str) -> dict[str, list]:
    """The axes a sweep of ``name`` varies when the command line gives none."""
    axes = dict(EXPERIMENTS[name].default_axes)
    if name == "faults":
        from liveteach.scenarios.peg_in_hole.faults import DEFAULT_GRID
        axes["faults"] = [spec for _, specs in DEFAULT_GRID for spec in specs]
    return axes


def check_cells(cells) -> None:
    """Every cell's parameters checked as its run will check them, before any cell starts: a bad
    value (a threshold above 0.9, a misspelt ``input_marginal``) is a
    :class:`~liveteach.sweeps.grid.GridError` naming it and the cell, instead of every cell of the
    sweep raising the same error in a worker."""
    from liveteach.sweeps.grid import GridError

    for c in cells:
        check = EXPERIMENTS[c.experiment].check
        if check is None:
            continue
        try:
            check(c.kwargs())
        except (TypeError, ValueError) as e:
            shown = ", ".join(f"{k}={v}" for k, v in c.params)
            raise GridError(f"{e} (cell {shown}); nothing was run") from None


def convert(name: str, axes: dict[str, list]) -> dict[str, list]:
    """The axes with every value converted by the experiment's parameter type; an unknown axis or a
    bad value is a :class:`~liveteach.sweeps.grid.GridError` naming it."""
    from liveteach.sweeps.grid import GridError

    if name not in EXPERIMENTS:
        raise GridError(f"unknown experiment {name!r}; choose one of {sorted(EXPERIMENTS)}")
    params = EXPERIMENTS[name].params
    out = {}
    for axis, values in axes.items():
        key = "seed" if axis == "seeds" else axis
        if key not in params:
            raise GridError(f"{name} has no parameter {axis!r}; it takes {sorted(params)}")
        try:
            out[key] = [params[key](v) for v in values]
        except (TypeError, ValueError) as e:
            raise GridError(f"{axis}: {e}") from None
    return out
