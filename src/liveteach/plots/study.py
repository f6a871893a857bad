"""The workload study's figure (the teleoperation paper's Fig. 5 from people's answers), as PNG.

The paper's Fig. 5 shows the overall NASA-TLX workload of its three conditions with error bars
at the minimum and maximum over its nine participants. This figure shows the same per subscale
and overall (raw TLX, and the weighted TLX where participants made the pairwise comparisons):
bars at the mean, error bars from the minimum to the maximum, and every participant's answer as
a point (with few participants the points say more than the bars). Beside it, when the folder
holds a simulated run's ``workload``, the physical measures of that run.
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from liveteach.models import tlx  # noqa: E402
from liveteach.plots.style import add_caption, save_figure  # noqa: E402

DPI = 110
CONDITION_LABELS = {"shared_teleoperation": "shared teleoperation (no learning)",
                    "incremental_no_coupling": "incremental learning, no coupling",
                    "incremental_coupling": "incremental learning + coupling (proposed)"}
CONDITION_COLOURS = {"shared_teleoperation": "C7", "incremental_no_coupling": "C1",
                     "incremental_coupling": "C2"}
#: the physical measures of the simulated run's ``workload`` (``summary.json``), with titles
PHYSICAL = (("operator_work_J", "positive work on the handle (J)"),
            ("time_in_control_s", "time in control (s)"),
            ("peak_force_N", "peak hand force (N)"),
            ("interventions", "interventions"))
_LEGEND = dict(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)


def _groups(scores: dict) -> list[tuple[str, str]]:
    """(measure key, tick label) of the TLX panel: the six subscales, raw TLX, and the weighted
    TLX if any answer has it."""
    out = [(k, tlx.subscale_name(k).replace(" ", "\n")) for k in tlx.SUBSCALES]
    out.append(("raw_tlx", "overall\n(raw TLX)"))
    if any(m.get("weighted_tlx") for m in scores.values()):
        out.append(("weighted_tlx", "overall\n(weighted)"))
    return out


def fig5(path, scores: dict, n_participants: int, physical: dict | None = None) -> None:
    """Mean and min/max per condition per subscale of the participants' NASA-TLX answers.

    Parameters
    ----------
    path : path of the PNG
    scores : dict condition -> measure -> list of values, one per participant (0-100)
        Measures: the six subscales of :data:`liveteach.models.tlx.SUBSCALES`, ``raw_tlx`` and
        ``weighted_tlx`` (may be empty or shorter: only the answers with comparisons), as
        :func:`liveteach.scenarios.study.scores_by_condition` returns them.
    n_participants : int
        For the caption.
    physical : dict condition -> measure -> {"mean", "min", "max", "values"}, optional
        A simulated run's ``workload`` (``summary.json``); drawn in a row of panels below.

    Each bar's height is the mean of its values (gid ``"tlx:<condition>:<measure>"``), its
    error bar spans their minimum and maximum, its points (gid ``"tlx-points:..."``) are the
    values.
    """
    conds = list(scores)
    groups = _groups(scores)
    phys = [(k, t) for k, t in PHYSICAL
            if physical and all(k in physical[c] for c in physical)]
    if phys:
        fig = plt.figure(figsize=(11, 8.2))
        grid = fig.add_gridspec(2, len(phys), height_ratios=(1.35, 1.0))
        ax = fig.add_subplot(grid[0, :])
        paxs = [fig.add_subplot(grid[1, i]) for i in range(len(phys))]
    else:
        fig, ax = plt.subplots(figsize=(11, 5.2))
        paxs = []
    width = 0.8 / max(len(conds), 1)
    rng = np.random.default_rng(0)  # the points' horizontal jitter only
    for j, c in enumerate(conds):
        for g, (key, _) in enumerate(groups):
            v = np.asarray(scores[c].get(key, []), dtype=float)
            if not len(v):
                continue
            x = g - 0.4 + width * (j + 0.5)
            bar = ax.bar(x, v.mean(), width * 0.9, yerr=[[v.mean() - v.min()],
                                                         [v.max() - v.mean()]],
                         capsize=3, color=CONDITION_COLOURS.get(c, f"C{j}"), alpha=0.75,
                         error_kw=dict(lw=0.9), label=CONDITION_LABELS.get(c, c) if g == 0
                         else None)
            bar.patches[0].set_gid(f"tlx:{c}:{key}")
            jitter = rng.uniform(-0.25, 0.25, len(v)) * width
            pts = ax.scatter(x + jitter, v, s=10, color="k", zorder=3, linewidths=0)
            pts.set_gid(f"tlx-points:{c}:{key}")
    ax.set_xticks(np.arange(len(groups)))
    ax.set_xticklabels([label for _, label in groups], fontsize=8)
    ax.set_xlim(-0.6, len(groups) - 0.4)
    ax.set_ylim(0, 105)
    ax.set_ylabel("NASA-TLX rating (0-100)")
    if len(groups) > 6:
        ax.axvline(5.5, color="0.6", lw=0.6, ls=":")
    ax.set_title(f"NASA-TLX per subscale, {n_participants} participant"
                 f"{'s' if n_participants != 1 else ''}", fontsize=10)
    ax.legend(**_LEGEND)

    if phys:
        pconds = list(physical)
        x = np.arange(len(pconds))
        for pax, (key, title) in zip(paxs, phys):
            mean = np.array([physical[c][key]["mean"] for c in pconds], dtype=float)
            lo = mean - np.array([physical[c][key]["min"] for c in pconds], dtype=float)
            hi = np.array([physical[c][key]["max"] for c in pconds], dtype=float) - mean
            bars = pax.bar(x, mean, yerr=[lo, hi], capsize=4, color=[
                CONDITION_COLOURS.get(c, f"C{i}") for i, c in enumerate(pconds)], alpha=0.75)
            for c, b in zip(pconds, bars.patches):
                b.set_gid(f"physical:{c}:{key}")
            for i, c in enumerate(pconds):
                vals = physical[c][key].get("values")
                if vals:
                    pax.scatter(np.full(len(vals), float(i)), vals, s=8, color="k", zorder=3,
                                linewidths=0)
            pax.set_xticks([])  # the conditions by colour, as the legend above says
            if key == "interventions":
                pax.yaxis.set_major_locator(MaxNLocator(integer=True))
            thr = physical[pconds[0]].get("time_in_control_threshold", {}).get("mean")
            if key == "time_in_control_s" and thr is not None:
                title = f"time in control,\ndominance > {thr:g} (s)"
            pax.set_title(title, fontsize=9)
        ops = len(next(iter(physical.values()))[phys[0][0]].get("values") or [])
        paxs[0].annotate("simulated operators (summary.json)", (0, 1.18),
                         xycoords="axes fraction", fontsize=9, fontweight="bold")
    fig.suptitle("Operator workload of the modified peg-in-hole task, three conditions",
                 fontsize=11)
    caption = (f"Fig. 5. NASA-TLX answers of {n_participants} participant"
               f"{'s' if n_participants != 1 else ''} (each participant's latest answer per "
               "condition): bars at the mean, error bars from the minimum to the maximum (as in "
               "the paper), points the participants' answers. Performance is the reversed scale "
               "(0 = perfect, 100 = failure); raw TLX is the mean of the six ratings, the "
               "weighted TLX sum(weight x rating) / 15 over the answers with the 15 pairwise "
               "comparisons.")
    if phys:
        caption += (f" Below: the physical measures of the simulated run in the same folder "
                    f"({ops or 'its'} simulated operators, mean and min/max, colours as "
                    "above), not of the participants.")
    h = add_caption(fig, caption)
    fig.tight_layout(rect=(0, h, 1, 0.96))
    save_figure(fig, path, dpi=DPI, tight=False)
