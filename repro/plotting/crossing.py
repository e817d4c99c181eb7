"""The reciprocal-constraint ablation on the crossing swap (docs/scenarios.md#crossing, claim C12)."""

from __future__ import annotations

from collections.abc import Mapping

import matplotlib.pyplot as plt
import numpy as np

from repro.core.analysis import RunMetrics
from repro.core.scenario import Scenario
from repro.plotting import style  # noqa: I001  (forces the Agg backend before pyplot)
from repro.plotting.plot import Plot, legend_right
from repro.sim.simulate import SimResult

__all__ = ["crossing_finding", "crossing_ablation"]

_MODE_COLORS = ("#b2182b", "#2166ac", "#4d9221", "#762a83")


def _mode_stats(s: Scenario, res: SimResult, m: RunMetrics) -> dict:
    return {
        "min_dij": float(np.min(m.min_dij)),
        "t_min_dij": float(m.t[np.argmin(m.min_dij)]),
        "mean_rec": float(np.mean(res.n_reciprocal)),
        "max_rec": int(np.max(res.n_reciprocal)),
        "failed": int(np.sum(res.failed)),
        "median_ms": float(1e3 * np.median(res.solve_time_s)),
        "p95_ms": float(1e3 * np.percentile(res.solve_time_s, 95)),
    }


def crossing_finding(runs: Mapping[str, tuple[Scenario, SimResult, RunMetrics]]) -> str:
    """The finding of the reciprocal-mode ablation, computed from the runs (two lines of title text)."""
    st = {k: _mode_stats(*v) for k, v in runs.items()}
    if not {"first", "all"} <= set(st):
        return "\n".join(f'"{k}": min $d_{{ij}}$ {v["min_dij"]:.2f} '
                         f'({"collides" if v["min_dij"] <= 1.0 else "safe"}), {v["mean_rec"]:.2f} constr./QP'
                         for k, v in st.items())
    f, a = st["first"]["min_dij"], st["all"]["min_dij"]
    mf, ma = st["first"]["mean_rec"], st["all"]["mean_rec"]
    ratio = f"{ma / mf:.1f}× fewer" if mf > 0 else "no"
    name = next(iter(runs.values()))[0].name
    head = f'{name}: "first" (the paper) uses {ratio} reciprocal constraints than "all"'
    if f <= 1.0 < a:
        tail = f'but collides (min $d_{{ij}}$ {f:.2f}); "all" stays safe ({a:.2f})'
    elif f > 1.0 and a > 1.0:
        tail = f"and both modes stay safe (min $d_{{ij}}$ {f:.2f} / {a:.2f})"
    elif f <= 1.0 and a <= 1.0:
        tail = f"and both modes collide (min $d_{{ij}}$ {f:.2f} / {a:.2f})"
    else:
        tail = f'and stays safe ({f:.2f}) while "all" collides ({a:.2f})'
    return head + "\n" + tail


def crossing_ablation(runs: Mapping[str, tuple[Scenario, SimResult, RunMetrics]], fig=None) -> Plot:
    """Reciprocal-constraint ablation on the crossing swap (docs/scenarios.md#crossing, C12): ``reciprocal_mode`` per
    run.

    Upper: min d_ij(t) of each mode with the threshold 1. Lower: reciprocal constraints per QP
    (mean over the UAVs at each step). The title states the finding computed from the runs.

    Parameters
    ----------
    runs : mapping mode -> (Scenario, SimResult, RunMetrics)
        E.g. ``{"first": ..., "all": ...}``.
    """
    if fig is None:
        style.apply_style()
        fig = plt.figure(figsize=(style.DOUBLE_COLUMN_IN, 3.2))
    ax_d, ax_n = fig.subplots(2, 1, sharex=True)
    plot = Plot(fig, [ax_d, ax_n])
    n_modes = len(runs)
    for c, (mode, (s, res, m)) in enumerate(runs.items()):
        color = _MODE_COLORS[c % len(_MODE_COLORS)]
        st = _mode_stats(s, res, m)
        z = 3 + n_modes - c  # the first mode on top: where the modes agree, the paper's line stays visible
        plot.add("min_dij", *ax_d.plot(m.t, m.min_dij, color=color, lw=0.9, zorder=z,
                                       label=f'"{mode}": min {st["min_dij"]:.3f} at {st["t_min_dij"]:.1f} s'))
        plot.add("min_marks", *ax_d.plot([st["t_min_dij"]], [st["min_dij"]], "o", ms=3.5, color=color,
                                         zorder=z + 5))
        per_qp = res.n_reciprocal.mean(axis=1)
        label = (f'"{mode}": mean {st["mean_rec"]:.3g}, max {st["max_rec"]} per QP; '
                 f'median solve {st["median_ms"]:.2f} ms')
        plot.add("reciprocal", *ax_n.plot(res.t[1:], per_qp, color=color, lw=0.7, drawstyle="steps-pre",
                                          zorder=z, label=label))
    plot.add("threshold", ax_d.axhline(1.0, color="k", ls="--", lw=0.8, label="threshold $d_{ij} = 1$"))
    ax_d.set_ylabel("min$_{i<j}\\,d_{ij}$ [–]")
    ax_n.set_ylabel("reciprocal constraints\nper QP (UAV mean)")
    ax_n.set_xlabel("time $t$ [s]")
    t_end = max(float(v[2].t[-1]) for v in runs.values())
    ax_d.set_xlim(0, t_end)
    legend_right(ax_d, fontsize=6)
    legend_right(ax_n, fontsize=6)
    plot.add("title", ax_d.set_title(crossing_finding(runs), fontsize=7, loc="left"))
    fig.tight_layout(h_pad=0.5)
    return plot
