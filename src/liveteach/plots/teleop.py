"""Figures of the teleoperation experiment (the seed's Fig. 3, 4 and 5), as PNG (Agg backend).

All inputs are arrays measured in the run; positions in m are drawn in mm.
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402

TWO_PI = 2.0 * np.pi


def _ellipse(ax, mean, cov, scale_y=1000.0, **kw):
    """Draw the 2-sigma ellipse of a (phase, position) Gaussian; position scaled to mm."""
    S = np.array(cov, dtype=float) * np.array([[1.0, scale_y], [scale_y, scale_y ** 2]])
    vals, vecs = np.linalg.eigh(S)
    vals = np.maximum(vals, 1e-12)
    angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
    w, h = 2 * 2 * np.sqrt(vals[1]), 2 * 2 * np.sqrt(vals[0])
    ax.add_patch(Ellipse((mean[0], mean[1] * scale_y), w, h, angle=angle, **kw))


def fig3(path, t_demo, y_demo, period, model, phases, y_ref0, y_refs_updates) -> None:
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
    """
    fig, axs = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    s_demo = np.mod(TWO_PI * np.asarray(t_demo) / period, TWO_PI)
    axs[0].plot(s_demo, np.asarray(y_demo) * 1000, color="k", lw=1)
    axs[0].set_title("Teleoperated demonstration (y axis, original task)")
    axs[1].plot(s_demo, np.asarray(y_demo) * 1000, color="0.7", lw=1, label="demonstration")
    for k in range(model.n_components):
        _ellipse(axs[1], model.means[k], model.covariances[k], facecolor="C0", alpha=0.25,
                 edgecolor="C0")
    axs[1].plot(phases, y_ref0 * 1000, color="C3", lw=2, label="reproduction (GMR)")
    axs[1].set_title(f"Learned model ({model.n_components} components, 2-sigma) and reproduction")
    axs[1].legend(loc="lower right", fontsize=8)
    axs[2].plot(phases, y_ref0 * 1000, color="k", lw=1.5, ls="--", label="original")
    n = len(y_refs_updates)
    cmap = plt.get_cmap("RdYlGn_r")
    for i, r in enumerate(y_refs_updates):
        axs[2].plot(phases, r * 1000, color=cmap(0.1 + 0.8 * i / max(n - 1, 1)), lw=1.5,
                    label=f"after update {i + 1}")
    axs[2].set_title(f"Behaviour after each incremental update ({n} updates)")
    axs[2].legend(loc="lower right", fontsize=8)
    for ax in axs:
        ax.set_ylabel("y (mm)")
        ax.axhline(0.0, color="0.5", lw=0.5)
        ax.set_xlim(0, TWO_PI)
    axs[2].set_xlabel("phase s (rad)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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
        Modified phase ranges (radians), shaded in every cycle.
    cap_time : float, optional
        When the caps went on (s).
    """
    fig, axs = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True,
                            gridspec_kw={"height_ratios": [1, 2]})
    axs[0].plot(t, gamma, color="k", lw=1)
    axs[0].axhline(threshold, color="C3", ls="--", lw=1, label=f"threshold {threshold:g}")
    axs[0].set_ylim(0, 1)
    axs[0].set_ylabel("operator dominance")
    axs[0].legend(loc="upper right", fontsize=8)
    axs[1].plot(t, y_op * 1000, color="C3", lw=1, label="operator (master)")
    axs[1].plot(t, y_agent * 1000, color="C2", lw=1, label="agent (reference)")
    axs[1].plot(t, y_slave * 1000, color="C0", lw=1, label="slave")
    axs[1].axhline(0.0, color="0.5", lw=0.5)
    axs[1].set_ylabel("y (mm)")
    axs[1].set_xlabel("time (s)")
    for ax in axs:
        for c in range(1, cycles):
            ax.axvline(c * period, color="k", ls="--", lw=0.8)
        if cap_time is not None:
            ax.axvline(cap_time, color="C1", ls=":", lw=1)
        for c in range(cycles):
            for a, b in arcs:
                t0 = c * period + a / TWO_PI * period
                t1 = c * period + b / TWO_PI * period
                ax.axvspan(t0, min(t1, (c + 1) * period), color="0.85", zorder=0)
                if t1 > (c + 1) * period and c + 1 < cycles:
                    ax.axvspan((c + 1) * period, t1, color="0.85", zorder=0)
    if arcs:
        a = arcs[0][0]
        for c in range(cycles):
            axs[1].text(c * period + a / TWO_PI * period, axs[1].get_ylim()[1], f" {c + 1}",
                        va="top", fontsize=9)
    axs[1].legend(loc="lower right", fontsize=8)
    title = ("Dominance and trajectories; grey: phase ranges the operator modified (dominance "
             "above the threshold)")
    if cap_time is not None:
        title += "; dotted: caps placed"
    axs[0].set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig5(path, workload: dict, n_operators: int, n_cycles: int) -> None:
    """Workload of the three conditions: mean and min/max over the simulated operators.

    Parameters
    ----------
    path : path of the PNG
    workload : dict condition -> measure -> {"mean", "min", "max"}
    n_operators, n_cycles : int
        For the caption.
    """
    conds = list(workload)
    labels = {"shared_teleoperation": "shared teleop.\n(no learning)",
              "incremental_no_coupling": "incremental,\nno coupling",
              "incremental_coupling": "incremental +\ncoupling (proposed)"}
    measures = [("operator_work_J", "positive work (J)"),
                ("time_in_control_s", "time in control (s)"),
                ("peak_force_N", "peak hand force (N)"),
                ("interventions", "interventions")]
    fig, axs = plt.subplots(1, 4, figsize=(13, 4.2))
    x = np.arange(len(conds))
    for ax, (key, name) in zip(axs, measures):
        mean = np.array([workload[c][key]["mean"] for c in conds])
        lo = mean - np.array([workload[c][key]["min"] for c in conds])
        hi = np.array([workload[c][key]["max"] for c in conds]) - mean
        ax.bar(x, mean, yerr=[lo, hi], capsize=5, color=["C7", "C1", "C2"][:len(conds)])
        ax.set_xticks(x)
        ax.set_xticklabels([labels.get(c, c) for c in conds], fontsize=7)
        ax.set_title(name, fontsize=10)
    fig.suptitle("Operator workload, modified task (blocked hole), physical measures", fontsize=11)
    fig.text(0.5, 0.01, f"Mean and min/max over {n_operators} simulated operators, {n_cycles} "
             "cycles each. These physical measures of the operator's effort (positive mechanical "
             "work on the handle, time with dominance > 0.5, peak hand force, number of "
             "interventions) replace the paper's NASA-TLX questionnaire.", ha="center",
             fontsize=8, wrap=True)
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)
