"""Figures of the arm experiments, like the SAPHARI report's Figs. 3, 4 and 5 (PNG, Agg backend)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from liveteach.plots.style import save_figure

AXES = ("x", "y", "z")
DPI = 110


def _save(fig, path) -> Path:
    """Write the figure, already laid out, atomically (see :func:`.style.save_figure`)."""
    return save_figure(fig, path, dpi=DPI, tight=False)


def plot_goal_refinement(path, demos, generated, guided, errors_mm, old_goal, new_goal) -> Path:
    """Fig. 3: the motion primitive refined toward a new goal.

    Parameters
    ----------
    path : path of the PNG
    demos : list of arrays (T, 4), columns t, x, y, z: the kinesthetic demonstrations
    generated : list of arrays (T, 4): the trajectory of each model version (0 = before refinement)
    guided : list of dicts with ``t`` (N,) and ``ee`` (N, 3): the guided executions
    errors_mm : sequence of float: executed end point to new goal, per model version
    old_goal, new_goal : arrays (3,), m
    """
    fig, ax = plt.subplots(2, 2, figsize=(12.5, 8))
    cmap = plt.get_cmap("viridis")
    n = len(generated)
    for i, name in enumerate(AXES):
        a = ax.flat[i]
        for j, d in enumerate(demos):
            a.plot(d[:, 0], d[:, 1 + i], color="0.55", lw=0.8,
                   label="demonstrations" if j == 0 else None)
        for j, g in enumerate(guided):
            a.plot(g["t"], g["ee"][:, i], color="m", lw=0.7, ls="--", alpha=0.7,
                   label="guided executions" if j == 0 else None)
        for k, g in enumerate(generated):
            a.plot(g[:, 0], g[:, 1 + i], color=cmap(k / max(n - 1, 1)), lw=2,
                   label="original model" if k == 0 else f"after refinement {k}")
        a.axhline(old_goal[i], color="r", lw=0.8, ls=":", label="old goal")
        a.axhline(new_goal[i], color="m", lw=0.8, ls=":", label="new goal")
        a.set_xlabel("t [s]")
        a.set_ylabel(f"{name} [m]")
    # one legend for the three trajectory panels, outside them (it covers no curve)
    handles, labels = ax.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper left", bbox_to_anchor=(0.83, 0.93), fontsize=8)
    a = ax.flat[3]
    a.plot(range(len(errors_mm)), errors_mm, "o-")
    a.set_xlabel("refinements (guided executions learned)")
    a.xaxis.set_major_locator(MaxNLocator(integer=True))
    a.set_ylabel("end point to new goal [mm]")
    a.set_ylim(bottom=0)
    a.grid(alpha=0.3)
    fig.suptitle("Goal refinement by kinesthetic teaching (cf. SAPHARI D5.2.1 Fig. 3)")
    fig.tight_layout(rect=(0, 0, 0.83, 0.96))
    return _save(fig, path)


def plot_nullspace_elbow(path, nominal, pushed, learned, centre, radius, clearance_before,
                         clearance_after) -> Path:
    """Fig. 4: elbow paths (nominal, pushed, learned) around the obstacle; end-effector error.

    Parameters
    ----------
    path : path of the PNG
    nominal, learned : dict with ``t`` (N,), ``elbow`` (N, 3), ``ee`` (N, 3), ``ee_ref`` (N, 3)
    pushed : list of such dicts (also ``ee_error`` (N,))
    centre : array (3,), radius : float (m): the obstacle
    clearance_before, clearance_after : arrays (N,), m
    """
    fig = plt.figure(figsize=(14, 8.5))
    # drawn in the order given (the pushed executions on top), not re-sorted by depth: they run
    # close to the learned elbow path and would otherwise vanish under it
    a = fig.add_subplot(2, 2, 1, projection="3d", computed_zorder=False)
    u, v = np.mgrid[0:2 * np.pi:20j, 0:np.pi:10j]
    a.plot_wireframe(centre[0] + radius * np.cos(u) * np.sin(v),
                     centre[1] + radius * np.sin(u) * np.sin(v),
                     centre[2] + radius * np.cos(v), color="r", lw=0.4, label="obstacle")
    a.plot(*nominal["elbow"].T, color="k", lw=2, label="elbow, nominal")
    a.plot(*learned["elbow"].T, color="g", lw=2, label="elbow, learned task")
    a.plot(*nominal["ee"].T, color="b", lw=2, label="end effector, nominal")
    for k, r in enumerate(pushed):
        a.plot(*r["elbow"].T, color="m", lw=1.2, ls="--",
               label="elbow, pushed (dashed)" if k == 0 else None)
    for k, r in enumerate(pushed):
        a.plot(*r["ee"].T, color="c", lw=1.2, ls="--",
               label="end effector, pushed (dashed)" if k == 0 else None)
    a.set_xlabel("x [m]")
    a.set_ylabel("y [m]")
    a.set_zlabel("z [m]")
    a.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.1, 1.0))
    a.set_title(f"elbow and end-effector paths; dashed: the {len(pushed)} executions with the "
                "elbow pushed", fontsize=9)
    b = fig.add_subplot(2, 2, 2)
    for i, name in enumerate(AXES):
        b.plot(nominal["t"], nominal["elbow"][:, i], color=f"C{i}", lw=2, label=f"{name} nominal")
        b.plot(learned["t"], learned["elbow"][:, i], color=f"C{i}", lw=1, ls="-.",
               label=f"{name} learned")
        for r in pushed:
            b.plot(r["t"], r["elbow"][:, i], color=f"C{i}", lw=0.8, ls="--")
    b.set_xlabel("t [s]")
    b.set_ylabel("elbow [m]")
    handles, labels = b.get_legend_handles_labels()
    if pushed:
        handles.append(Line2D([], [], color="0.3", lw=0.8, ls="--"))
        labels.append("pushed (dashed; the learned\nelbow runs along them)")
    b.legend(handles, labels, fontsize=7, ncol=1, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    c = fig.add_subplot(2, 2, 3)
    c.plot(nominal["t"], 1000 * clearance_before, "k", label="nominal (no learning)")
    for k, r in enumerate(pushed):
        c.plot(r["t"], 1000 * r["clearance"], "m--", lw=0.8, label="pushed" if k == 0 else None)
    c.plot(learned["t"], 1000 * clearance_after, "g", label="learned elbow task, no push")
    c.axhline(0, color="r", lw=0.8)
    c.set_xlabel("t [s]")
    c.set_ylabel("elbow clearance from the obstacle [mm]")
    c.legend(fontsize=7)
    d = fig.add_subplot(2, 2, 4)
    for k, r in enumerate(pushed):
        d.plot(r["t"], 1000 * r["ee_error"], "m--", lw=0.8, label="while pushed" if k == 0 else None)
    d.plot(learned["t"], 1000 * learned["ee_error"], "g", label="learned elbow task")
    d.set_xlabel("t [s]")
    d.set_ylabel("end-effector deviation from nominal path [mm]")
    d.legend(fontsize=7)
    fig.suptitle("Null-space elbow motion around an obstacle (cf. SAPHARI D5.2.1 Fig. 4)")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    # tight_layout leaves no room for the 3-D panel's legend beside it: widen the gap
    fig.subplots_adjust(wspace=0.55)
    return _save(fig, path)


def plot_nullspace_learning(path, elbow_demos, generated) -> Path:
    """Fig. 5: elbow demonstrations (black) and the HMM's regression (red), per axis.

    Parameters
    ----------
    path : path of the PNG
    elbow_demos : list of arrays (T, 4), columns t, x, y, z
    generated : array (T, 4)
    """
    fig, ax = plt.subplots(1, 3, figsize=(13, 4.3))
    for i, name in enumerate(AXES):
        for j, d in enumerate(elbow_demos):
            ax[i].plot(d[:, 0], d[:, 1 + i], "k", lw=0.8,
                       label=f"demonstrations ({len(elbow_demos)}, elbow pushed)" if j == 0
                       else None)
        ax[i].plot(generated[:, 0], generated[:, 1 + i], "r", lw=2,
                   label="HMM regression (learned elbow task)")
        ax[i].set_xlabel("t [s]")
        ax[i].set_ylabel(f"elbow {name} [m]")
    # one legend for the three panels, under them (it covers no curve)
    handles, labels = ax[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=8)
    fig.suptitle("Elbow motion learned from null-space demonstrations (cf. SAPHARI D5.2.1 Fig. 5)")
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    return _save(fig, path)
