"""Figures of GMM motion models: data, component ellipses, GMR mean and its 2-sigma band."""
from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Sequence

import numpy as np

from .style import new_figure, save_figure


def ellipse_points(mean2, cov2, n_sigma=2.0, n=64):
    """Points of the n-sigma ellipse of a 2-D Gaussian; shape (n, 2)."""
    vals, vecs = np.linalg.eigh(cov2)
    t = np.linspace(0, 2 * np.pi, n)
    circle = np.c_[np.cos(t), np.sin(t)] * (n_sigma * np.sqrt(np.maximum(vals, 0)))
    return mean2 + circle @ vecs.T


def plot_gmm(model, path, data=None, in_dim: int = 0, labels: Sequence[str] | None = None,
             updated: Sequence | None = None, title: str | None = None,
             highlight: tuple | None = None) -> Path:
    """Plot a model over its input dimension: one panel per output dimension.

    The legend sits outside the axes (right), so that it covers no data.

    Parameters
    ----------
    model : GMM
    path : output PNG path
    data : array, shape (N, D), optional, plotted as points
    in_dim : int, the input (phase) dimension
    labels : names of the D dimensions (with their units), optional
    updated : list of (label, GMM), optional, whose GMR means are overlaid
    title : str, optional (wrapped to the figure's width)
    highlight : (start, end, label), optional
        A range of the input dimension to shade, e.g. the corrected phase range.

    Returns
    -------
    Path of the written figure.
    """
    D = model.n_dims
    labels = list(labels) if labels else [f"x{d}" for d in range(D)]
    out_dims = [d for d in range(D) if d != in_dim]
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
        ax.set_xlabel(labels[in_dim])
        ax.set_ylabel(labels[d])
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0.0)
    if title:
        axes[0].set_title(textwrap.fill(title, 90), fontsize=10)
    return save_figure(fig, path)
