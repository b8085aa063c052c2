"""The one figure set-up every plot of the package uses (matplotlib, off-screen).

Computing stays apart from drawing: the modules that plot take computed data and call
:func:`new_figure` and :func:`save`, which returns what was drawn (so a test can check the axes
without parsing pixels).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypedDict


class AxisInfo(TypedDict):
    """What one axes of a figure shows (labels, limits, lines), for tests to read back."""
    title: str
    xlabel: str
    ylabel: str
    covered_points: int  # plotted data points (of lines) hidden under the axis's legend, in the saved layout
    lines: list[dict[str, Any]]  # every labelled line: label, zorder, linestyle (what is drawn over what)


class FigureInfo(TypedDict):
    """What a written figure shows: its file and its axes."""
    path: str
    axes: list[AxisInfo]


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (no display needed), imported on first use."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def cell_edges(lo: float, hi: float, count: int) -> tuple[float, float]:
    """The outer edges of ``count`` heatmap cells centred on the grid points from ``lo`` to ``hi``."""
    half = 0.5 * (hi - lo) / (count - 1) if count > 1 else 0.05 * max(abs(lo), 1e-3)
    return lo - half, hi + half


def new_figure(rows: int = 1, cols: int = 1, **kwargs: Any) -> tuple[Any, Any]:
    """``plt.subplots(rows, cols, squeeze=False, ...)``: the figure and a 2-D array of axes."""
    return pyplot().subplots(rows, cols, squeeze=False, **kwargs)


def _covered_points(ax: Any) -> int:
    """How many data points of the axis's lines fall inside its legend's box (0: the legend hides no data)."""
    import numpy as np

    legend = ax.get_legend()
    if legend is None:
        return 0
    box = legend.get_window_extent()
    count = 0
    for line in ax.get_lines():
        xy = np.column_stack([np.asarray(line.get_xdata(), dtype=float), np.asarray(line.get_ydata(), dtype=float)])
        if xy.size == 0:
            continue
        disp = ax.transData.transform(xy)
        inside = (disp[:, 0] >= box.x0) & (disp[:, 0] <= box.x1) & (disp[:, 1] >= box.y0) & (disp[:, 1] <= box.y1)
        count += int(inside.sum())
    return count


def save(fig: Any, path: Path, dpi: int = 110) -> FigureInfo:
    """Lay out, write a PNG, close; the title and labels of every axis."""
    fig.tight_layout()
    fig.canvas.draw()
    axes: list[AxisInfo] = [{"title": ax.get_title(), "xlabel": ax.get_xlabel(), "ylabel": ax.get_ylabel(),
                             "covered_points": _covered_points(ax),
                             "lines": [{"label": ln.get_label(), "zorder": ln.get_zorder(), "linestyle": ln.get_linestyle()}
                                       for ln in ax.get_lines() if not ln.get_label().startswith("_")]}
                            for ax in fig.axes]
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return {"path": str(path), "axes": axes}
