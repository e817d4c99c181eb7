"""The sweep figures, drawn from a sweep's summary table and its worst run (handed in, never simulated).

- ``sweep_success``: per parameter, the fraction of safe runs (no d_ij <= 1, no d_im <= 0) and of successful
  runs (safe and converged, C8/C9 tolerances) at each level;
- ``sweep_margins``: per parameter, every run's UAV margin min d_ij - 1 and obstacle margin min d_im [m];
- ``sweep_worst_run``: trajectories of the run with the smallest margin.

Edge module: imports matplotlib (through :mod:`repro.plotting.style`, which forces Agg).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from repro.plotting import style  # noqa: I001  (forces the Agg backend before pyplot)
from repro.plotting.trajectories import trajectories

__all__ = ["success_rates", "margins", "worst_run", "sweep_figures"]

_WIDTH_IN = style.DOUBLE_COLUMN_IN


def _grid(n_panels: int):
    ncol = min(3, n_panels)
    nrow = math.ceil(n_panels / ncol)
    style.apply_style()
    return plt.subplots(nrow, ncol, figsize=(_WIDTH_IN, 1.9 * nrow), squeeze=False)


def _finish(fig, axs, n_panels: int, legend_loc: str):
    """Hide the grid's unused panels, put the legend in the first, lay out; the figure."""
    for ax in list(axs.flat)[n_panels:]:
        ax.set_visible(False)
    axs.flat[0].legend(loc=legend_loc, fontsize=5.5)
    fig.tight_layout()
    return fig


def success_rates(df, axes: Sequence[str], bins: Mapping[str, list]):
    """Bars of the safe and the safe-and-converged rate at each level of each parameter.

    ``bins[name]`` lists ``(label, mask)`` pairs over the rows of ``df`` (the levels of that parameter).
    Returns the figure.
    """
    fig, axs = _grid(len(axes))
    for ax, name in zip(axs.flat, axes, strict=False):
        levels = bins[name]
        xs = np.arange(len(levels))
        safe = [df["safe"][m].mean() for _, m in levels]
        succ = [df["success"][m].mean() for _, m in levels]
        ax.bar(xs - 0.2, safe, 0.4, label="safe", color="#4d9221")
        ax.bar(xs + 0.2, succ, 0.4, label="safe and converged", color="#2166ac")
        for x, (_, m) in zip(xs, levels, strict=True):
            ax.text(x, 1.02, f"n={int(m.sum())}", ha="center", va="bottom", fontsize=5.5)
        ax.set_xticks(xs, [lab for lab, _ in levels], rotation=30, ha="right", fontsize=5.5)
        ax.set_ylim(0, 1.15)
        ax.set_title(name, fontsize=7)
        ax.set_ylabel("rate")
    return _finish(fig, axs, len(axes), legend_loc="lower left")


def margins(df, axes: Sequence[str], positions: Mapping[str, tuple]):
    """Every run's UAV margin min d_ij - 1 and obstacle margin min d_im [m] against each parameter; the figure.

    ``positions[name]`` is ``(x, categories)``: each row's x position and the tick labels of a categorical
    parameter (None for a numeric one).
    """
    fig, axs = _grid(len(axes))
    for ax, name in zip(axs.flat, axes, strict=False):
        x, cats = positions[name]
        ax.scatter(x, df["min_dij"] - 1.0, s=5, label="UAV margin min $d_{ij}$ - 1", color="#b2182b")
        if df["min_dim"].notna().any():
            ax.scatter(x, df["min_dim"], s=5, marker="x", label="obstacle margin min $d_{im}$ [m]",
                       color="#2166ac")
        ax.axhline(0.0, color="k", lw=0.6)
        if cats is not None:
            ax.set_xticks(range(len(cats)), cats, rotation=30, ha="right", fontsize=5.5)
        elif np.all(np.mod(x, 1) == 0) and len(np.unique(x)) <= 10:  # a few integer levels: tick each
            ax.set_xticks(np.unique(x))
        ax.set_title(name, fontsize=7)
        ax.set_ylabel("margin")
    return _finish(fig, axs, len(axes), legend_loc="upper right")


def worst_run(s, res, title: str):
    """Top view of one run (:func:`repro.plotting.trajectories.trajectories`) with ``title`` under the x label."""
    plot = trajectories(s, res)
    plot.axes[0].set_xlabel(f"$x$ [m]\n{title}")  # the legend sits above the axes
    return plot.figure


def sweep_figures(df, axes: Sequence[str], bins: Mapping[str, list], positions: Mapping[str, tuple], worst,
                  out_dir: str | Path) -> list[Path]:
    """Write ``sweep_success``, ``sweep_margins`` and ``sweep_worst_run`` (PDF + PNG) into ``out_dir``.

    ``bins`` and ``positions`` are as :func:`success_rates` and :func:`margins` take them; ``worst`` is
    ``(Scenario, SimResult, title)`` of the run to draw, or None to skip that figure.
    """
    paths = style.save(success_rates(df, axes, bins), out_dir, "sweep_success", close=True)
    paths += style.save(margins(df, axes, positions), out_dir, "sweep_margins", close=True)
    if worst is not None:
        paths += style.save(worst_run(*worst), out_dir, "sweep_worst_run", close=True)
    return paths
