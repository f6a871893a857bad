"""Shared figure helpers: headless backend, consistent size, captions, atomic PNG writes."""
from __future__ import annotations

import io
import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from liveteach.storage.files import atomic_write_bytes

#: average glyph width of the default font (DejaVu Sans) in ems: the first guess of a caption's
#: line length, which :func:`add_caption` then shortens until the caption fits
_EM_PER_CHAR = 0.5


def new_figure(rows: int = 1, cols: int = 1, width: float = 8.0, height: float = 4.0, **kw):
    """A figure and its axes (``plt.subplots``), sized in inches."""
    return plt.subplots(rows, cols, figsize=(width, height), **kw)


def add_caption(fig, text: str, fontsize: float = 8.0) -> float:
    """Put ``text`` under the axes, wrapped to the figure's width; returns the height it takes.

    Returns
    -------
    float, the fraction of the figure's height the caption occupies from the bottom: lay the axes
    out above it, e.g. ``fig.tight_layout(rect=(0, h, 1, 1))`` and save with ``tight=False``.
    """
    chars = max(int((fig.get_figwidth() - 0.3) * 72 / (_EM_PER_CHAR * fontsize)), 20)
    art = fig.text(0.01, 0.01, "", ha="left", va="bottom", fontsize=fontsize)
    renderer = fig.canvas.get_renderer()
    room = 0.97 * fig.bbox.width  # from x = 0.01 to 0.98 of the width
    while True:  # the longest wrapping that fits, measured with the figure's own renderer
        wrapped = "\n".join(textwrap.fill(p, chars, break_on_hyphens=False)
                            for p in text.split("\n"))
        art.set_text(wrapped)
        box = art.get_window_extent(renderer)
        if box.width <= room or chars <= 20:
            break
        chars = int(chars * room / box.width) if chars * room / box.width < chars - 1 \
            else chars - 1
    return (box.height + 0.02 * fig.bbox.height + 4 * fig.dpi / 72) / fig.bbox.height


def save_figure(fig, path, dpi: int = 120, tight: bool = True) -> Path:
    """Write the figure as PNG to ``path`` atomically and close it; returns the path.

    ``tight``: lay it out with ``tight_layout`` first (False when the caller laid it out around a
    caption, see :func:`add_caption`).
    """
    path = Path(path)
    buf = io.BytesIO()
    if tight:
        fig.tight_layout()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
    return path
