"""Figures of the teleoperation experiment (the seed's Fig. 3, 4 and 5), as PNG (Agg backend).

All inputs are arrays measured in the run; positions in m are drawn in mm. Legends and the label
of the plate line sit outside the axes (right), so that they never cover a trajectory; each figure
carries its caption under the axes.
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
from matplotlib.transforms import blended_transform_factory  # noqa: E402

from liveteach.numerics.phase import RhythmicPhase
from liveteach.plots.style import add_caption, save_figure

TWO_PI = 2.0 * np.pi
DPI = 110
BLOCKED_COLOUR = "C3"
#: legends outside the axes, top right
_LEGEND = dict(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)


def _ellipse(ax, mean, cov, scale_y=1000.0, **kw):
    """Draw the 2-sigma ellipse of a (phase, position) Gaussian; position scaled to mm."""
    S = np.array(cov, dtype=float) * np.array([[1.0, scale_y], [scale_y, scale_y ** 2]])
    vals, vecs = np.linalg.eigh(S)
    vals = np.maximum(vals, 1e-12)
    angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
    w, h = 2 * 2 * np.sqrt(vals[1]), 2 * 2 * np.sqrt(vals[0])
    ax.add_patch(Ellipse((mean[0], mean[1] * scale_y), w, h, angle=angle, **kw))


def _plate_line(ax) -> None:
    """The plate top (y = 0): a thin line, labelled in the right margin."""
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.text(1.005, 0.0, "plate top\n(y = 0)", transform=blended_transform_factory(
        ax.transAxes, ax.transData), ha="left", va="center", fontsize=7, color="0.35",
        gid="plate-label")


def hole_dips(phase, y) -> list[tuple[float, float]]:
    """Phase ranges (rad) where a one-cycle demonstration is below the plate top, in time order.

    The demonstration visits the holes in order 1-4 (:class:`liveteach.sim.operator.TaskPlan`),
    so the k-th range is the insertion into hole k.

    Parameters
    ----------
    phase, y : arrays (N,)
        Phase (rad) and height (m) of the demonstration, in time order.
    """
    below = np.asarray(y) < 0.0
    edges = np.flatnonzero(np.diff(np.r_[0, below.astype(int), 0]))
    phase = np.asarray(phase)
    return [(float(phase[a]), float(phase[b - 1])) for a, b in zip(edges[::2], edges[1::2])]


def fig3(path, t_demo, y_demo, period, model, phases, y_ref0, y_refs_updates,
         blocked=()) -> None:
    """Demonstration, fitted model with its reproduction, reproductions after each update.

    Parameters
    ----------
    path : path of the PNG
    t_demo, y_demo : arrays (N,)
        Demonstration time (s) and slave y (m).
    period : float
        Demonstration duration, s.
    model : GMM over (phase, y)
    phases : array (M,)
        Phase grid, rad.
    y_ref0 : array (M,)
        Reproduction (GMR) of the original model, m.
    y_refs_updates : list of arrays (M,)
        Reproduction after each update, m.
    blocked : sequence of int
        Holes (1-4) blocked in the modified task: their insertions are marked in red.
    """
    blocked = {int(b) for b in blocked}
    fig, axs = plt.subplots(3, 1, figsize=(10, 9.5), sharex=True)
    s_demo = RhythmicPhase(period)(np.asarray(t_demo, dtype=float))
    axs[0].plot(s_demo, np.asarray(y_demo) * 1000, color="k", lw=1)
    axs[0].set_title("Teleoperated demonstration (y axis, original task)", fontsize=10)
    axs[1].plot(s_demo, np.asarray(y_demo) * 1000, color="0.7", lw=1, label="demonstration")
    for k in range(model.n_components):
        _ellipse(axs[1], model.means[k], model.covariances[k], facecolor="C0", alpha=0.25,
                 edgecolor="C0", label="components (2 sd)" if k == 0 else None)
    axs[1].plot(phases, y_ref0 * 1000, color="C3", lw=2, label="reproduction (GMR)")
    axs[1].set_title(f"Learned model ({model.n_components} components, 2-sigma) and "
                     "reproduction", fontsize=10)
    axs[2].plot(phases, y_ref0 * 1000, color="k", lw=1.5, ls="--", label="original")
    n = len(y_refs_updates)
    cmap = plt.get_cmap("RdYlGn_r")
    for i, r in enumerate(y_refs_updates):
        # with many updates only the first and the last are named (the colour runs between them)
        name = f"after update {i + 1}" if n <= 6 or i in (0, n - 1) else None
        axs[2].plot(phases, r * 1000, color=cmap(0.1 + 0.8 * i / max(n - 1, 1)), lw=1.5,
                    label=name)
    axs[2].set_title(f"Behaviour after each incremental update ({n} updates; green: first, red: "
                     "last)", fontsize=10)
    dips = hole_dips(s_demo, y_demo)
    for ax in axs:
        ax.set_ylabel("y (mm)")
        ax.set_xlim(0, TWO_PI)
        _plate_line(ax)
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, hi + 0.18 * (hi - lo))  # room for the hole labels above the curves
        top = blended_transform_factory(ax.transData, ax.transAxes)
        for k, (a, b) in enumerate(dips, start=1):
            is_blocked = k in blocked
            if is_blocked:
                ax.axvspan(a, b, color=BLOCKED_COLOUR, alpha=0.08, lw=0, zorder=0)
            ax.text(0.5 * (a + b), 0.97, f"hole {k}" + ("\nblocked" if is_blocked else ""),
                    transform=top, ha="center", va="top", fontsize=8,
                    color=BLOCKED_COLOUR if is_blocked else "0.2", gid=f"hole-{k}")
    for ax in axs[1:]:
        ax.legend(**_LEGEND)
    axs[2].set_xlabel("phase s (rad)")
    caption = ("Fig. 3. Top: the operator's single teleoperated demonstration of the original "
               "task (y, vertical), one dip per hole, holes visited in order 1-4. Middle: the "
               "GMM fitted to it and its reproduction by GMR. Bottom: the agent's behaviour "
               "after each mini-batch update of the correction (dashed: the original model).")
    if blocked:
        caption += (" Red: the insertions into the hole(s) blocked in the modified task ("
                    + ", ".join(str(b) for b in sorted(blocked)) + ").")
    h = add_caption(fig, caption)
    fig.tight_layout(rect=(0, h, 1, 1))
    save_figure(fig, path, dpi=DPI, tight=False)


def master_slave_offset_mm(t, y_op, y_slave, period) -> float:
    """Median of master minus slave y over the last cycle that ran (mm)."""
    t = np.asarray(t)
    last = t >= (np.ceil(t[-1] / period - 1e-9) - 1) * period - 1e-9
    return float(np.median((np.asarray(y_op) - np.asarray(y_slave))[last]) * 1000)


def fig4(path, t, gamma, y_op, y_agent, y_slave, period, cycles, threshold, arcs,
         cap_time=None) -> None:
    """Dominance with the threshold; operator, agent and slave y over all cycles.

    Parameters
    ----------
    path : path of the PNG
    t, gamma, y_op, y_agent, y_slave : arrays (N,)
        Time (s), operator dominance on y, handle y mapped to slave coordinates (m), agent
        reference (m), slave (m).
    period : float
    cycles : int
    threshold : float
    arcs : list of (start, end)
        The regions of interest: the phase ranges (rad) where the operator's dominance exceeded
        the threshold, shaded at the same phase in every cycle and numbered in time order.
    cap_time : float, optional
        When the caps went on (s).
    """
    t = np.asarray(t)
    fig, axs = plt.subplots(2, 1, figsize=(12, 7.5), sharex=True,
                            gridspec_kw={"height_ratios": [1, 2]})
    axs[0].plot(t, gamma, color="k", lw=1, label="operator dominance")
    axs[0].axhline(threshold, color="C3", ls="--", lw=1, label=f"threshold {threshold:g}")
    axs[0].set_ylim(0, 1)
    axs[0].set_ylabel("operator dominance")
    axs[1].plot(t, y_op * 1000, color="C3", lw=1, label="operator (master)")
    axs[1].plot(t, y_agent * 1000, color="C2", lw=1, label="agent (reference)")
    axs[1].plot(t, y_slave * 1000, color="C0", lw=1, label="slave")
    _plate_line(axs[1])
    axs[1].set_ylabel("y (mm)")
    axs[1].set_xlabel("time (s)")
    t_end = float(t[-1]) if len(t) else cycles * period
    bands = []  # (start, end) of each region of interest in time, spilling over a boundary
    for c in range(cycles):
        for a, b in arcs:
            t0, t1 = c * period + a / TWO_PI * period, c * period + b / TWO_PI * period
            if t0 < t_end:
                bands.append((t0, min(t1, cycles * period)))
    bands.sort()
    for ax in axs:
        for c in range(1, cycles):
            ax.axvline(c * period, color="k", ls="--", lw=0.8,
                       label="cycle boundary" if c == 1 and ax is axs[1] else None)
        if cap_time is not None:
            ax.axvline(cap_time, color="C1", ls=":", lw=1.2,
                       label="caps placed" if ax is axs[1] else None)
        for i, (t0, t1) in enumerate(bands):
            ax.axvspan(t0, t1, color="0.85", zorder=0, lw=0,
                       label="region of interest" if i == 0 and ax is axs[1] else None)
    lo, hi = axs[1].get_ylim()
    axs[1].set_ylim(lo, hi + 0.08 * (hi - lo))
    top = blended_transform_factory(axs[1].transData, axs[1].transAxes)
    for i, (t0, t1) in enumerate(bands, start=1):
        axs[1].text(0.5 * (t0 + t1), 0.98, str(i), transform=top, ha="center", va="top",
                    fontsize=10, fontweight="bold", gid=f"region-{i}")
    off = master_slave_offset_mm(t, y_op, y_slave, period)
    if abs(off) >= 2.0:  # show the offset after the end of the run, clear of the curves
        x0, x1 = axs[1].get_xlim()
        xa = t_end + 0.015 * (x1 - x0)
        axs[1].set_xlim(x0, t_end + 0.09 * (x1 - x0))
        ya = y_slave[-1] * 1000
        yb = ya + off  # the median offset, drawn from the slave's last position
        axs[1].annotate("", xy=(xa, ya), xytext=(xa, yb),
                        arrowprops=dict(arrowstyle="<->", color="0.3", lw=1))
        axs[1].text(xa + 0.005 * (x1 - x0), 0.5 * (ya + yb), f"offset\n{off:.0f} mm",
                    ha="left", va="center", fontsize=8, color="0.3", gid="offset-label")
    for ax in axs:
        ax.legend(**_LEGEND)
    axs[0].set_title("Operator dominance (top) and the y trajectories of operator, agent and "
                     "slave over consecutive cycles (bottom)", fontsize=10)
    caption = (f"Fig. 4. Top: the operator's dominance on y; dashed red: the threshold "
               f"({threshold:g}) above which samples are learned. Bottom: operator (master "
               "handle, in slave coordinates), agent (its reference) and slave. Grey regions "
               f"1-{len(bands)}: the regions of interest, i.e. the phase ranges where the "
               "operator took over in this run (dominance above the threshold), drawn at the "
               "same phase in every cycle as in the paper: in the first cycle the original "
               "behaviour there, in the correction cycle the operator's correction, afterwards "
               "what the agent learned. Dashed vertical lines: boundaries of consecutive cycles."
               if bands else
               f"Fig. 4. Top: the operator's dominance on y; dashed red: the threshold "
               f"({threshold:g}) above which samples are learned. Bottom: operator (master "
               "handle, in slave coordinates), agent (its reference) and slave; the dominance "
               "never exceeded the threshold (no region of interest). Dashed vertical lines: "
               "boundaries of consecutive cycles.")
    if cap_time is not None:
        caption += " Dotted orange: the caps are placed."
    if abs(off) >= 2.0:
        caption += (f" After the correction the master stays {off:.0f} mm above the slave "
                    "(median over the last cycle): the slave follows a dominance-weighted blend "
                    "of the master's and the agent's velocities, so what the handle moved while "
                    "the agent still held part of the authority remains as a position offset "
                    "between master and slave. Real teleoperation systems re-index (clutch) or "
                    "compensate it; this simulation leaves it: the control loop uses only the "
                    "master's velocity, and the offset matters only when the handle reaches the "
                    "end of its workspace.")
    h = add_caption(fig, caption)
    fig.tight_layout(rect=(0, h, 1, 1))
    save_figure(fig, path, dpi=DPI, tight=False)


CONDITION_LABELS = {"shared_teleoperation": "shared teleop.\n(no learning)",
                    "incremental_no_coupling": "incremental,\nno coupling",
                    "incremental_coupling": "incremental +\ncoupling\n(proposed)"}


def fig5(path, workload: dict, n_operators: int, n_cycles: int, blocked=()) -> None:
    """Workload of the three conditions: mean and min/max over the simulated operators.

    Parameters
    ----------
    path : path of the PNG
    workload : dict condition -> measure -> {"mean", "min", "max"}
        As :func:`liveteach.scenarios.peg_in_hole.run_workload` returns it; the time in control
        is counted above ``time_in_control_threshold`` (the run's learning threshold).
    n_operators, n_cycles : int
        For the caption.
    blocked : sequence of int
        The blocked holes, for the title.
    """
    conds = list(workload)
    measures = [("operator_work_J", "positive work on the handle (J)"),
                ("time_in_control_s", "time in control (s)"),
                ("peak_force_N", "peak hand force (N)"),
                ("interventions", "interventions")]
    first = workload[conds[0]] if conds else {}
    thr = first.get("time_in_control_threshold", {}).get("mean")
    fig, axs = plt.subplots(2, 2, figsize=(10, 8.5))
    x = np.arange(len(conds))
    for ax, (key, name) in zip(axs.flat, measures):
        mean = np.array([workload[c][key]["mean"] for c in conds])
        lo = mean - np.array([workload[c][key]["min"] for c in conds])
        hi = np.array([workload[c][key]["max"] for c in conds]) - mean
        ax.bar(x, mean, yerr=[lo, hi], capsize=5, color=["C7", "C1", "C2"][:len(conds)])
        ax.set_xticks(x)
        ax.set_xticklabels([CONDITION_LABELS.get(c, c) for c in conds], fontsize=8)
        if key == "interventions":
            ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title(name if key != "time_in_control_s" or thr is None
                     else f"time in control, dominance > {thr:g} (s)", fontsize=10)
    holes = sorted(int(b) for b in blocked)
    what = ("holes " + " and ".join(map(str, holes)) if len(holes) > 1 else
            f"hole {holes[0]}" if holes else "a hole")
    fig.suptitle(f"Operator workload, modified task ({what} blocked), physical measures",
                 fontsize=11)
    thr_text = f"{thr:g}, the learning threshold of Fig. 4" if thr is not None else \
        "the learning threshold"
    who = (f"Mean and min/max over {n_operators} simulated operators" if n_operators != 1
           else "One simulated operator")
    caption = (f"Fig. 5. {who}, {n_cycles} cycles each, caps on from the start. These physical measures of the operator's "
               "effort replace the paper's NASA-TLX questionnaire: the positive mechanical work "
               f"of the hand on the handle, the time with the operator's dominance above "
               f"{thr_text}, the peak hand force and the number of interventions (pushes the "
               "person decided on). A peak force near the person's force limit (6 N +-25 %) is "
               "the hand pressing the handle against the end of the master's workspace: the "
               "master drifts above the slave with every correction (the offset of Fig. 4) and, "
               "after enough corrections (in shared teleoperation, one per cycle), reaches the "
               "top of its range.")
    h = add_caption(fig, caption)
    fig.tight_layout(rect=(0, h, 1, 0.96))
    save_figure(fig, path, dpi=DPI, tight=False)
