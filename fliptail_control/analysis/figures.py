"""The one figure set-up every plot of the package uses (matplotlib, off-screen).

Computing stays apart from drawing: the modules that plot take computed data and call
:func:`new_figure` and :func:`save`, which returns what was drawn (so a test can check the axes
without parsing pixels).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypedDict


class AxisInfo(TypedDict):
    title: str
    xlabel: str
    ylabel: str


class FigureInfo(TypedDict):
    path: str
    axes: list[AxisInfo]


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (no display needed), imported on first use."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def new_figure(rows: int = 1, cols: int = 1, **kwargs: Any) -> tuple[Any, Any]:
    """``plt.subplots(rows, cols, squeeze=False, ...)``: the figure and a 2-D array of axes."""
    return pyplot().subplots(rows, cols, squeeze=False, **kwargs)


def save(fig: Any, path: Path, dpi: int = 110) -> FigureInfo:
    """Lay out, write a PNG, close; the title and labels of every axis."""
    axes: list[AxisInfo] = [{"title": ax.get_title(), "xlabel": ax.get_xlabel(), "ylabel": ax.get_ylabel()} for ax in fig.axes]
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return {"path": str(path), "axes": axes}
