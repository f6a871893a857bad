"""Figures of a sweep: success over conditions and seeds as a map, and the measures'
distributions."""
from __future__ import annotations

import json

import numpy as np

from liveteach.plots.style import add_caption, new_figure, save_figure


def _condition(row: dict) -> str:
    p = {k: v for k, v in json.loads(row["params"]).items() if k != "seed"}
    return ", ".join(f"{k}={','.join(map(str, v)) if isinstance(v, list) else v}"
                     for k, v in sorted(p.items())) or "default"


def success_grid(rows: list[dict]):
    """``(conditions, seeds, grid)``: grid[i, j] is 1 (met the criteria), 0 (failed), -1
    (raised) or NaN (not run) for condition i and seed j."""
    conds = sorted({_condition(r) for r in rows})
    seeds = sorted({json.loads(r["params"]).get("seed", 0) for r in rows})
    grid = np.full((len(conds), len(seeds)), np.nan)
    for r in rows:
        i = conds.index(_condition(r))
        j = seeds.index(json.loads(r["params"]).get("seed", 0))
        grid[i, j] = -1.0 if r.get("error") else float(bool(r["success"]))
    return conds, seeds, grid


def plot_success_map(rows: list[dict], path, title: str = ""):
    """A map of success (green), failure (red) and errors (black) over conditions (rows) and
    seeds (columns), with each condition's success rate at the right."""
    from matplotlib.colors import ListedColormap

    conds, seeds, grid = success_grid(rows)
    fig, ax = new_figure(width=min(3 + 0.18 * len(seeds), 16),
                         height=min(1.6 + 0.32 * len(conds), 12))
    cmap = ListedColormap(["black", "#d62728", "#2ca02c"]).with_extremes(bad="#dddddd")
    ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, vmin=-1.5, vmax=1.5, aspect="auto",
              interpolation="nearest")
    ax.set_yticks(range(len(conds)), conds, fontsize=7)
    step = max(1, len(seeds) // 25)
    ax.set_xticks(range(0, len(seeds), step), [str(s) for s in seeds[::step]], fontsize=7)
    ax.set_xlabel("seed")
    for i in range(len(conds)):
        row = grid[i][np.isfinite(grid[i])]
        rate = float(np.mean(row == 1.0)) if row.size else float("nan")
        ax.text(len(seeds) - 0.3, i, f" {100 * rate:.0f} %", va="center", fontsize=7,
                clip_on=False)
    n = int(np.isfinite(grid).sum())
    k = int((grid == 1.0).sum())
    ax.set_title(f"{title}: {k} of {n} cells meet the criteria" if title else
                 f"{k} of {n} cells meet the criteria", fontsize=9)
    h = add_caption(fig, "Green: the run met the experiment's criteria; red: it failed one; "
                         "black: the run raised; grey: not run. Right: each condition's rate.")
    fig.tight_layout(rect=(0, h, 0.94, 1))
    return save_figure(fig, path, tight=False)


def plot_measures(rows: list[dict], measures: list[str], path, title: str = ""):
    """One histogram per measure, cells that met the criteria and cells that did not stacked."""
    measures = list(measures) or ["wall_s"]
    cols = min(3, len(measures))
    nrows = (len(measures) + cols - 1) // cols
    fig, axes = new_figure(nrows, cols, width=4 * cols, height=2.8 * nrows, squeeze=False)
    for ax, m in zip(axes.flat, measures):
        ok = [r[m] for r in rows if r.get(m) is not None and r["success"]]
        bad = [r[m] for r in rows if r.get(m) is not None and not r["success"]]
        data = [np.asarray(ok, float), np.asarray(bad, float)]
        both = np.concatenate(data)
        if both.size:
            bins = np.histogram_bin_edges(both, bins=min(30, max(5, both.size // 3)))
            ax.hist(data, bins=bins, stacked=True, color=["#2ca02c", "#d62728"],
                    label=["met the criteria", "failed"])
        ax.set_xlabel(m, fontsize=8)
        ax.set_ylabel("cells", fontsize=8)
    for ax in list(axes.flat)[len(measures):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"{title}: distributions over {len(rows)} cells" if title else
                 f"distributions over {len(rows)} cells", fontsize=9)
    return save_figure(fig, path)


def plot_pareto(values, front, names, path, title: str = ""):
    """The trials of a tuning study: success rate against the operator's time, coloured by the
    change outside the correction; the Pareto front ringed.

    Parameters
    ----------
    values : (n_trials, 3) array of the objectives (success rate, operator time s, locality mm)
    front : indices of the trials on the Pareto front
    names : the objectives' names
    """
    v = np.asarray(values, dtype=float).reshape(-1, 3)
    fig, ax = new_figure(width=6.5, height=4.5)
    sc = ax.scatter(v[:, 1], v[:, 0], c=v[:, 2], cmap="viridis", s=28, zorder=2)
    if len(front):
        f = v[list(front)]
        ax.scatter(f[:, 1], f[:, 0], s=110, facecolors="none", edgecolors="#d62728",
                   linewidths=1.5, zorder=3, label="Pareto front")
        ax.legend(fontsize=8, loc="lower right")
    fig.colorbar(sc, ax=ax).set_label(names[2], fontsize=8)
    ax.set_xlabel(names[1], fontsize=8)
    ax.set_ylabel(names[0], fontsize=8)
    ax.set_title(f"{title}: {len(v)} trials" if title else f"{len(v)} trials", fontsize=9)
    return save_figure(fig, path)


def plot_importances(importances: dict, path, title: str = ""):
    """One bar chart per objective of the parameters' importances (each objective's sum is 1)."""
    names = list(importances) or ["(too few trials)"]
    fig, axes = new_figure(1, len(names), width=3.6 * len(names), height=3.2, squeeze=False)
    for ax, name in zip(axes.flat, names):
        imp = importances.get(name, {})
        ax.barh(list(imp)[::-1], list(imp.values())[::-1], color="#1f77b4")
        ax.set_title(name, fontsize=8)
        ax.set_xlim(0, 1)
        ax.tick_params(labelsize=7)
    fig.suptitle(f"{title}: parameter importances (PED-ANOVA)" if title else
                 "parameter importances (PED-ANOVA)", fontsize=9)
    return save_figure(fig, path)
