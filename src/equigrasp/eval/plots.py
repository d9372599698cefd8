"""PNG plots of a report (matplotlib Figure + Agg canvas; no pyplot, no global state)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from equigrasp._io import atomic_path

BAR_COLOUR = (0.30, 0.50, 0.75)
HIST_COLOUR = (0.85, 0.45, 0.25)


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: str | os.PathLike) -> Path:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return Path(path)


def plot_success_by_object(path: str | os.PathLike, names: Sequence[str],
                           rates: Sequence[float], *, title: str = "success rate by object") -> Path:
    """Horizontal bars of each object's success rate (%); NaN rates are drawn as empty bars."""
    fig = _figure(7.0, 1.2 + 0.28 * max(len(names), 1))
    ax = fig.add_subplot(1, 1, 1)
    values = 100 * np.nan_to_num(np.asarray(rates, dtype=float), nan=0.0)
    y = np.arange(len(names))
    ax.barh(y, values, color=BAR_COLOUR)
    ax.set_yticks(y, labels=list(names), fontsize=7)
    ax.invert_yaxis()
    ax.set_xlim(0, 100)
    ax.set_xlabel("success (%)")
    for yi, v in zip(y, values):
        ax.text(min(v + 1, 92), yi, f"{v:.0f}", va="center", fontsize=7)
    ax.set_title(title, fontsize=10)
    return _save(fig, path)


def plot_penetration_histogram(path: str | os.PathLike, depths_mm: Sequence[float], *,
                               title: str = "penetration depth per grasp") -> Path:
    """Histogram of per-grasp penetration depth (mm), with the mean marked."""
    fig = _figure(6.0, 4.0)
    ax = fig.add_subplot(1, 1, 1)
    depths = np.asarray(depths_mm, dtype=float)
    depths = depths[np.isfinite(depths)]
    if len(depths):
        top = max(float(depths.max()), 1.0)
        ax.hist(depths, bins=np.linspace(0.0, top, 31), color=HIST_COLOUR, edgecolor="black",
                linewidth=0.4)
        ax.axvline(float(depths.mean()), color="black", linestyle="--",
                   label=f"mean {depths.mean():.2f} mm")
        ax.legend(fontsize=8)
    ax.set_xlabel("penetration depth (mm)")
    ax.set_ylabel("grasps")
    ax.set_title(title, fontsize=10)
    return _save(fig, path)
