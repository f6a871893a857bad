"""The report of a sweep: success rate per experiment and condition with a 95 % Wilson interval,
the failure reasons counted, the measures' distributions, and figures.

A *condition* is every parameter of a cell except its seed: the rate over seeds of one condition
is the method's reliability over a population of simulated people and demonstrations.
"""
from __future__ import annotations

import json
import math
import re
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from liveteach.storage.files import atomic_write_text, write_json
from liveteach.sweeps.table import cell_params, read_rows

#: the measures whose distributions the report gives, where a table has them
MEASURES = ("locality_rms_mm", "locality_max_mm", "dominance_first_cycle",
            "dominance_last_cycle", "updates", "operator_time_s", "goal_error_final_mm",
            "clearance_after_mm")
_NUMBER = re.compile(r"-?\d+\.\d+")


def wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a proportion ``k / n`` (95 % by default); ``(0, 1)`` for n = 0."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    # exact at the ends (c - h = 0 for k = 0 and c + h = 1 for k = n in exact arithmetic)
    return (0.0 if k == 0 else max(0.0, c - h)), (1.0 if k == n else min(1.0, c + h))


def reason_kinds(reasons: str | None) -> list[str]:
    """The failed criteria of a row with their measured values (decimals) replaced by ``#``, so
    that the same criterion at the same hole counts together across cells."""
    if not reasons:
        return []
    return [_NUMBER.sub("#", r).strip() for r in reasons.split("; ") if r.strip()]


def condition_of(row: dict) -> str:
    """The cell's parameters except the seed, as ``"name=value, ..."`` (``"default"`` if none)."""
    p = {k: v for k, v in cell_params(row).items() if k != "seed"}
    if not p:
        return "default"
    return ", ".join(f"{k}={','.join(map(str, v)) if isinstance(v, list) else v}"
                     for k, v in sorted(p.items()))


def _distribution(values) -> dict | None:
    v = np.array([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return None
    q = np.percentile(v, [0, 5, 50, 95, 100])
    return {"n": int(v.size), "min": q[0], "p5": q[1], "median": q[2], "p95": q[3], "max": q[4],
            "mean": float(v.mean())}


def summarize(rows: list[dict]) -> dict:
    """The report's numbers: per experiment the overall and per-condition success (``k``, ``n``,
    ``rate``, ``ci95``), the failure reasons counted, crashed cells, and the distributions of
    :data:`MEASURES`."""
    out = {}
    by_exp = defaultdict(list)
    for r in rows:
        by_exp[r["experiment"]].append(r)
    for exp, rs in sorted(by_exp.items()):
        k = sum(bool(r["success"]) for r in rs)
        conds = defaultdict(list)
        for r in rs:
            conds[condition_of(r)].append(r)
        reasons = Counter(kind for r in rs for kind in reason_kinds(
            r["reasons"] if not r.get("error") else None))
        out[exp] = {
            "cells": len(rs), "k": k, "rate": k / len(rs), "ci95": wilson(k, len(rs)),
            "errors": [{"cell_id": r["cell_id"], "params": cell_params(r), "error": r["error"]}
                       for r in rs if r.get("error")],
            "conditions": {c: {"n": len(v), "k": sum(bool(r["success"]) for r in v),
                               "rate": sum(bool(r["success"]) for r in v) / len(v),
                               "ci95": wilson(sum(bool(r["success"]) for r in v), len(v))}
                           for c, v in sorted(conds.items())},
            "failure_reasons": dict(reasons.most_common()),
            "failed_cells": [{"cell_id": r["cell_id"], "params": cell_params(r),
                              "reasons": r["reasons"]} for r in rs if not r["success"]],
            "distributions": {m: d for m in MEASURES
                              if (d := _distribution(r.get(m) for r in rs)) is not None},
        }
    return out


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def markdown(summary: dict, table_name: str) -> str:
    """The report as Markdown (what ``liveteach sweep report`` writes and prints)."""
    lines = [f"# Sweep report: `{table_name}`", ""]
    for exp, s in summary.items():
        lo, hi = s["ci95"]
        lines += [f"## {exp}", "",
                  f"Success: **{s['k']} of {s['cells']} cells, {_pct(s['rate'])}** (95 % Wilson "
                  f"interval {_pct(lo)} to {_pct(hi)}); {len(s['errors'])} raised.", ""]
        if len(s["conditions"]) > 1:
            lines += ["| condition | cells | success | 95 % interval |", "|---|---|---|---|"]
            for c, v in s["conditions"].items():
                lines.append(f"| {c} | {v['n']} | {_pct(v['rate'])} | {_pct(v['ci95'][0])} - "
                             f"{_pct(v['ci95'][1])} |")
            lines.append("")
        if s["failure_reasons"]:
            lines += ["| failed criterion | cells |", "|---|---|"]
            lines += [f"| {r} | {n} |" for r, n in s["failure_reasons"].items()]
            lines.append("")
        if s["errors"]:
            lines += ["Cells that raised:", ""]
            lines += [f"- `{e['cell_id']}` {json.dumps(e['params'])}: {e['error']}"
                      for e in s["errors"]]
            lines.append("")
        if s["distributions"]:
            lines += ["| measure | n | min | 5 % | median | 95 % | max |",
                      "|---|---|---|---|---|---|---|"]
            for m, d in s["distributions"].items():
                lines.append(f"| {m} | {d['n']} | " + " | ".join(
                    f"{d[q]:.3g}" for q in ("min", "p5", "median", "p95", "max")) + " |")
            lines.append("")
    return "\n".join(lines)


def write_report(table_path, out_dir=None, figures: bool = True) -> dict:
    """Read a sweep table and write ``report.md``, ``report.json`` and the figures
    (``success_map_<experiment>.png``, ``measures_<experiment>.png``) into ``out_dir`` (default:
    beside the table: ``s.parquet`` -> ``s.report/``); returns the summary."""
    table_path = Path(table_path)
    rows = read_rows(table_path)
    out = Path(out_dir) if out_dir is not None else table_path.with_suffix(".report")
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(rows)
    write_json(out / "report.json", summary)
    atomic_write_text(out / "report.md", markdown(summary, table_path.name) + "\n")
    if figures:
        from liveteach.plots.sweep import plot_measures, plot_success_map
        for exp in summary:
            rs = [r for r in rows if r["experiment"] == exp]
            plot_success_map(rs, out / f"success_map_{exp}.png", title=exp)
            plot_measures(rs, [m for m in MEASURES if m in summary[exp]["distributions"]],
                          out / f"measures_{exp}.png", title=exp)
    return summary
