"""Figures of GMM motion models: data, component ellipses, GMR mean and its 2-sigma band."""
from __future__ import annotations

import re
import textwrap
from pathlib import Path
from typing import Sequence

import numpy as np

from liveteach.plots.style import new_figure, save_figure

TWO_PI = 2 * np.pi


def ellipse_points(mean2, cov2, n_sigma=2.0, n=64):
    """Points of the n-sigma ellipse of a 2-D Gaussian; shape (n, 2)."""
    vals, vecs = np.linalg.eigh(cov2)
    t = np.linspace(0, 2 * np.pi, n)
    circle = np.c_[np.cos(t), np.sin(t)] * (n_sigma * np.sqrt(np.maximum(vals, 0)))
    return mean2 + circle @ vecs.T


def axis_label(name: str) -> str:
    """A column name with its unit, for an axis label.

    A name that already ends in a unit (``"y [m]"``, ``"phase (rad)"``) is kept; ``t`` and
    ``time`` are seconds, ``phase`` radians; ``x``, ``y``, ``z`` and names ending in ``_m`` are
    metres (as ``hmm-plot`` labels them); any other name stays unit-less, since nothing says
    what it measures.
    """
    n = str(name).strip()
    if re.search(r"[\[(][^\[\]()]*[\])]$", n):
        return n
    low = n.lower()
    if low in ("t", "time"):
        return f"{n} [s]"
    if low == "phase":
        return f"{n} [rad]"
    if low in ("x", "y", "z") or low.endswith("_m"):
        return f"{n} [m]"
    return n


def model_labels(model) -> list[str]:
    """Names of a model's D dimensions: its ``data_info`` columns, else ``x0 .. x{D-1}``; a
    periodic dimension 0 is called ``phase`` (in rad, whatever the fitted file called it)."""
    D = model.n_dims
    info = getattr(model, "data_info", None)
    cols = (list(info.columns) if info is not None and len(info.columns) == D
            else [f"x{d}" for d in range(D)])
    if 0 in model.periodic:
        cols[0] = "phase"
    return cols


def plot_gmm(model, path, data=None, in_dim: int = 0, labels: Sequence[str] | None = None,
             updated: Sequence | None = None, title: str | None = None,
             period: float | None = None, t0: float | None = None,
             highlight: tuple | None = None) -> Path:
    """Plot a model over its input dimension: one panel per output dimension.

    The legend sits outside the axes (right), so that it covers no data.

    The data and the model share one x axis, the model's input: for a periodic input the phase
    in rad over ``[0, period)`` of that dimension, with a second axis on top in seconds when a
    time base is known (``period``/``t0``, default the model's ``data_info``), so a reader can
    find a moment of the demonstration.

    Parameters
    ----------
    model : GMM
    path : output PNG path
    data : array, shape (N, D), optional, in the model's columns (phase in rad, not time),
        plotted as points
    in_dim : int, the input (phase) dimension
    labels : names of the D dimensions, optional (default :func:`model_labels`); units are
        added by :func:`axis_label`
    updated : list of (label, GMM), optional, whose GMR means are overlaid
    title : str, optional (wrapped to the figure's width)
    period, t0 : float, optional
        Seconds per cycle and the time (s) of phase 0, for the time axis; default the model's
        ``data_info``.
    highlight : (start, end, label), optional
        A range of the input dimension to shade, e.g. the corrected phase range.

    Returns
    -------
    Path of the written figure.

    Raises
    ------
    ValueError
        The model has a single dimension (nothing to plot over its input), or ``data`` or
        ``labels`` do not have the model's D columns.
    """
    D = model.n_dims
    out_dims = [d for d in range(D) if d != in_dim]
    if not out_dims:
        raise ValueError(f"the model has a single dimension ({D} column): nothing to plot over "
                         "its input")
    labels = list(labels) if labels else model_labels(model)
    if len(labels) != D:
        raise ValueError(f"labels has {len(labels)} names for {D} dimensions")
    if data is not None:
        data = np.asarray(data, dtype=float)
        if data.ndim != 2 or data.shape[1] != D:
            raise ValueError(f"data has shape {data.shape}, expected (N, {D})")
    info = getattr(model, "data_info", None)
    if period is None and info is not None:
        period = info.period
        t0 = info.t0 if t0 is None else t0
    t0 = 0.0 if t0 is None else float(t0)
    fig, axes = new_figure(len(out_dims), 1, width=10.0, height=3.0 * len(out_dims) + 0.4)
    axes = np.atleast_1d(axes)
    if in_dim in model.periodic:
        grid = np.linspace(0, model.periodic[in_dim], 600)
    else:
        lo = (data[:, in_dim].min() if data is not None else model.means[:, in_dim].min())
        hi = (data[:, in_dim].max() if data is not None else model.means[:, in_dim].max())
        grid = np.linspace(lo, hi, 600)
    mean, cov = model.predict(grid, in_dims=(in_dim,), return_cov=True)
    for a, (ax, d) in enumerate(zip(axes, out_dims)):
        if data is not None:
            step = max(1, len(data) // 3000)
            ax.plot(data[::step, in_dim], data[::step, d], ".", ms=1.5, color="0.6",
                    label="data")
        for k in range(model.n_components):
            idx = [in_dim, d]
            pts = ellipse_points(model.means[k, idx], model.covariances[k][np.ix_(idx, idx)])
            ax.fill(pts[:, 0], pts[:, 1], alpha=0.18, color="tab:blue",
                    label="components (2 sd)" if k == 0 else None)
        sd = np.sqrt(np.maximum(cov[:, a, a], 0))
        ax.fill_between(grid, mean[:, a] - 2 * sd, mean[:, a] + 2 * sd, color="tab:red",
                        alpha=0.15, label="GMR 2 sd")
        ax.plot(grid, mean[:, a], color="tab:red", lw=1.5, label="GMR mean")
        for j, (name, m) in enumerate(updated or []):
            ax.plot(grid, m.predict(grid, in_dims=(in_dim,))[:, a], lw=1.2,
                    label=name, color=("tab:green", "tab:purple", "tab:orange", "tab:brown")[j % 4])
        if highlight is not None:
            ax.axvspan(highlight[0], highlight[1], color="gold", alpha=0.25, lw=0, zorder=0,
                       label=highlight[2])
        if in_dim in model.periodic:
            ax.set_xlim(0, model.periodic[in_dim])
        ax.set_xlabel(axis_label(labels[in_dim]))
        ax.set_ylabel(axis_label(labels[d]))
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0.0)
    if period is not None and in_dim in model.periodic:
        P = model.periodic[in_dim]
        top = axes[0].secondary_xaxis(
            "top", functions=(lambda s: t0 + s / P * period, lambda t: (t - t0) / period * P))
        top.set_xlabel(f"t [s] within a cycle (period {period:g} s"
                       + (f", phase 0 at t = {t0:g} s)" if t0 else ")"))
    if title:
        fig.suptitle(textwrap.fill(title, 90), fontsize=10)
    return save_figure(fig, path)
