"""What a figure function returns (:class:`Plot`) and the axes helpers every figure family shares.

The helpers draw legends beside or above the data, log axes that ignore numerical zeros, a marked minimum, a time
axis and a run's title; the colours of thresholds, contact windows and phase switches are defined once here.

Edge module: imports matplotlib only through :mod:`repro.plotting.style` (which forces Agg).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from repro.core.analysis import RunMetrics
from repro.core.scenario import Scenario
from repro.plotting import style

__all__ = ["Plot", "THRESHOLD_COLOR", "WINDOW_COLOR", "SWITCH_COLOR", "DASHED", "LABEL_BOX", "new_axes",
           "index_at", "legend_above", "legend_right", "log_axis", "annotate_min", "time_axis", "case_title",
           "unique_handles"]

THRESHOLD_COLOR = "#c0392b"
WINDOW_COLOR = "#f4c27a"
SWITCH_COLOR = "0.25"
DASHED = (0, (2.5, 1.5))
LABEL_BOX = {"fc": "white", "ec": "none", "pad": 0.3, "alpha": 0.8}


@dataclass
class Plot:
    """What a figure function drew: the figure, its axes and named groups of artists."""

    figure: object
    axes: list
    artists: dict[str, list] = field(default_factory=dict)

    def add(self, name: str, *artists) -> None:
        self.artists.setdefault(name, []).extend(artists)

    def merge(self, other: Plot, prefix: str = "") -> None:
        for name, arts in other.artists.items():
            self.add(prefix + name, *arts)


def new_axes(ax, width: float, height: float):
    """``(figure, ax)``: the axes given, or a new styled figure of ``width`` x ``height`` [in] with one axes."""
    if ax is not None:
        return ax.figure, ax
    fig, ax = style.new_figure(width, height)
    return fig, ax


def index_at(t: np.ndarray, when: float) -> int:
    """Index of the sample of ``t`` [s] nearest to ``when`` [s]."""
    return int(np.argmin(np.abs(np.asarray(t) - when)))



def legend_above(ax, ncol: int, handles=None, labels=None, **kw):
    """A one-row legend just above the axes: it never covers data."""
    if handles is None:
        handles, labels = ax.get_legend_handles_labels()
    return ax.legend(handles, labels, loc="lower left", bbox_to_anchor=(0.0, 1.01), ncol=ncol, frameon=False,
                     borderaxespad=0.0, columnspacing=1.2, handletextpad=0.5, **kw)


def legend_right(ax, **kw):
    """A one-column legend just right of the axes: it never covers data."""
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, borderaxespad=0.0,
                     handletextpad=0.5, labelspacing=0.2, **kw)


def log_axis(ax, values, floor: float) -> None:
    """Log y axis whose lower limit ignores numerical zeros below ``floor``."""
    ax.set_yscale("log")
    v = np.asarray(values, float)
    pos = v[np.isfinite(v) & (v > 0)]
    if pos.size:
        ax.set_ylim(max(pos.min(), floor) / 1.5, pos.max() * 1.5)


def annotate_min(ax, t, y, fmt: str, unit: str, label_height: float | None = None):
    """Mark the minimum of ``y`` with its value and time; the label sits on the side with more room.

    ``label_height`` (axes fraction) lifts the label to that height with a leader line, for
    minima that sit in a dense band of data near the axis.
    """
    k = int(np.argmin(y))
    (dot,) = ax.plot([t[k]], [y[k]], "o", ms=3, color="k", zorder=5)
    right_half = t[k] > t[0] + 0.6 * (t[-1] - t[0])
    label = f"min {y[k]:{fmt}}{unit} at {t[k]:.1f} s"
    common = {"fontsize": 6, "ha": "right" if right_half else "left", "zorder": 6,
              "bbox": {"fc": "white", "ec": "none", "pad": 0.4, "alpha": 0.8}}
    if label_height is None:
        text = ax.annotate(label, xy=(t[k], y[k]), xytext=(-5 if right_half else 5, 3),
                           textcoords="offset points", va="bottom", **common)
    else:
        leader = {"arrowstyle": "-", "lw": 0.5, "color": "0.3", "shrinkA": 0, "shrinkB": 2}
        text = ax.annotate(label, xy=(t[k], y[k]), xytext=(t[k], label_height),
                           textcoords=("data", "axes fraction"), va="center", arrowprops=leader, **common)
    return [dot, text]


def time_axis(ax, m: RunMetrics, label: bool = True):
    """x limits from the run's first to its last sample, and the time label unless ``label`` is false."""
    ax.set_xlim(float(m.t[0]), float(m.t[-1]))
    if label:
        ax.set_xlabel("time $t$ [s]")


def case_title(s: Scenario) -> str:
    """A run's title: scenario name, its phase shapes in order and the number of UAVs."""
    shapes = " $\\rightarrow$ ".join(ph.name for ph in s.phases)
    return f"{s.name}: {shapes} ({s.n_agents} UAVs)" if len(s.phases) > 1 else f"{s.name} ({s.n_agents} UAVs)"


def unique_handles(axes):
    """Legend handles and labels of several axes, each label once (for one figure legend)."""
    seen, handles, labels = set(), [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in seen and not lab.startswith("_"):
                seen.add(lab)
                handles.append(h)
                labels.append(lab)
    return handles, labels
