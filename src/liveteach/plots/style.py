"""Shared figure helpers: headless backend, consistent size, atomic PNG writes."""
from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ..io import atomic_write_bytes  # noqa: E402


def new_figure(rows: int = 1, cols: int = 1, width: float = 8.0, height: float = 4.0, **kw):
    """A figure and its axes (``plt.subplots``), sized in inches."""
    return plt.subplots(rows, cols, figsize=(width, height), **kw)


def save_figure(fig, path, dpi: int = 120) -> Path:
    """Write the figure as PNG to ``path`` atomically and close it; returns the path."""
    path = Path(path)
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
    return path
