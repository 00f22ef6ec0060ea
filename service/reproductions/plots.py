"""Figures of the validation report: made without pyplot (no backend chosen, no figure
registered process-wide), rendered to PNG bytes by matplotlib's Agg canvas."""
from __future__ import annotations

import io
from typing import Any


def figure(*args: int, figsize: tuple[float, float], **kw: Any) -> tuple[Any, Any]:
    """A matplotlib Figure and its axes (Figure.subplots(*args, **kw))."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.subplots(*args, **kw)


def png(fig: Any) -> bytes:
    """The figure as PNG bytes (100 dpi)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()
