"""Margins and errors over time: `fig:safe_distance`, `fig:formation_error`, `fig:velocity_tracking_error` and the
hardware-like `fig:formation_error_real`, with contact windows and phase switches marked."""

from __future__ import annotations

import math
from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np

from repro.core.analysis import RunMetrics
from repro.core.scenario import Scenario
from repro.plotting import style  # noqa: I001  (forces the Agg backend before pyplot)
from repro.plotting.events import mark_events
from repro.plotting.plot import (
    THRESHOLD_COLOR,
    Plot,
    annotate_min,
    case_title,
    legend_above,
    legend_right,
    log_axis,
    new_axes,
    time_axis,
    unique_handles,
)
from repro.sim.simulate import SimResult

__all__ = ["FORMATION_TOL_PER_EDGE_M", "VELOCITY_TOL_MPS", "safe_distance", "formation_error", "velocity_error",
           "paper_safe_distance", "paper_formation_error", "paper_velocity_error", "paper_error_real"]

FORMATION_TOL_PER_EDGE_M = 0.05
"""C8: eps_f / |E| < 0.05 m at the end of a run (docs/claims.md)."""
VELOCITY_TOL_MPS = 0.05
"""C9: max_i ||v_i - v*|| < 0.05 m/s at the end of a run (docs/claims.md)."""


def safe_distance(s: Scenario, res: SimResult, m: RunMetrics, ax_pair=None, ax_obs=None, *,
                  legend: bool = True, obs_ylim_top: float = 3.0, contact: float | None = None) -> Plot:
    """`fig:safe_distance`: min_{i<j} d_ij(t) (upper, threshold 1) and min_{i,m} d_im(t) (lower, threshold 0).

    The lower panel also shows the physical clearance d_im + r_UAV (centre to cylinder surface,
    C7) as a thin line, and is cut at ``obs_ylim_top`` [m] (the UAVs are far from every obstacle
    most of the time; what matters is the approach to 0). Obstacle-contact windows are shaded and
    phase switches drawn on both panels.
    """
    del res
    if ax_pair is None and ax_obs is None:
        fig, (ax_pair, ax_obs) = style.new_figure(style.SINGLE_COLUMN_IN, 3.2, nrows=2, sharex=True)
    fig = (ax_pair or ax_obs).figure
    plot = Plot(fig, [a for a in (ax_pair, ax_obs) if a is not None])
    t = m.t
    if ax_pair is not None:
        plot.add("pair", *ax_pair.plot(t, m.min_dij, color="k", lw=0.9, label="min$_{i<j}\\,d_{ij}$"))
        plot.add("pair_threshold", ax_pair.axhline(1.0, color=THRESHOLD_COLOR, ls="--", lw=0.9,
                                                   label="threshold $d_{ij} = 1$"))
        plot.add("pair_min", *annotate_min(ax_pair, t, m.min_dij, ".3f", ""))
        ev = mark_events(ax_pair, s, m, contact=contact)
        plot.add("windows", *ev["windows"])
        plot.add("switches", *ev["switches"])
        ax_pair.set_ylabel("$\\min\\, d_{ij}$ [–]")
        lo = min(0.8, float(np.min(m.min_dij)) - 0.1)
        ax_pair.set_ylim(lo, float(np.max(m.min_dij)) * 1.08)
        time_axis(ax_pair, m, label=ax_obs is None)
        if legend:
            legend_above(ax_pair, ncol=4)
    if ax_obs is not None:
        finite = np.isfinite(m.min_dim)
        if finite.any():
            plot.add("obs", *ax_obs.plot(t, m.min_dim, color="k", lw=0.9, label="min$_{i,m}\\,d_{im}$"))
            plot.add("clearance", *ax_obs.plot(t, m.min_clearance, color="0.45", lw=0.5,
                                               label="clearance $d_{im} + r_{UAV}$"))
            plot.add("obs_min", *annotate_min(ax_obs, t, np.where(finite, m.min_dim, np.inf), ".3f", " m",
                                                            label_height=0.5))
            lo = min(-0.1, float(np.min(m.min_dim[finite])) - 0.1)
            ax_obs.set_ylim(lo, min(obs_ylim_top, float(np.max(m.min_clearance[finite])) * 1.05))
        else:
            plot.add("obs", ax_obs.text(0.5, 0.5, "no obstacles in this scenario", transform=ax_obs.transAxes,
                                        ha="center", va="center", fontsize=7))
        plot.add("obs_threshold", ax_obs.axhline(0.0, color=THRESHOLD_COLOR, ls="--", lw=0.9,
                                                 label="threshold $d_{im} = 0$"))
        ev = mark_events(ax_obs, s, m, names=ax_pair is None, contact=contact)
        plot.add("windows", *ev["windows"])
        plot.add("switches", *ev["switches"])
        ax_obs.set_ylabel("$\\min\\, d_{im}$ [m]")
        time_axis(ax_obs, m)
        if legend:
            handles, labels = ax_obs.get_legend_handles_labels()
            keep = [k for k, lab in enumerate(labels)  # the marks are already in the upper legend
                    if not lab.startswith(("obstacle contact", "phase switch"))]
            legend_above(ax_obs, ncol=3, handles=[handles[k] for k in keep],
                          labels=[labels[k] for k in keep])
    return plot


def formation_error(s: Scenario, res: SimResult, m: RunMetrics, ax=None, *, log: bool = True,
                    legend: bool = True,
                    contact: float | None = None) -> Plot:
    """`fig:formation_error`: eps_f(t) = sum_i sum_j a_ij ||p_i - p_j - delta*_ij|| with the active graph.

    A log axis is used by default: eps_f falls by two to three orders of magnitude and its
    disturbance during avoidance is only visible on a log scale. The dotted line is C8's end
    tolerance 0.05 m x |E| of the active phase; contact windows and phase switches are marked.
    """
    fig, ax = new_axes(ax, style.SINGLE_COLUMN_IN, 1.9)
    plot = Plot(fig, [ax])
    plot.add("eps_f", *ax.plot(m.t, m.eps_f, color="k", lw=0.9, label="$\\varepsilon_f$"))
    n_edges = np.array([len(ph.edges) for ph in s.phases], float)[np.asarray(res.phase, int)]
    plot.add("tolerance", *ax.plot(m.t, FORMATION_TOL_PER_EDGE_M * n_edges, color=THRESHOLD_COLOR, ls=":",
                                   lw=0.9, label=f"C8 end tolerance {FORMATION_TOL_PER_EDGE_M:g} m × |E|"))
    return _finish_time_plot(plot, ax, s, m, m.eps_f, "$\\varepsilon_f$ [m]", contact=contact, log=log,
                             legend=(lambda a: legend_above(a, ncol=4)) if legend else None)


def velocity_error(s: Scenario, res: SimResult, m: RunMetrics, ax=None, *, log: bool = True,
                   legend: bool = True,
                   contact: float | None = None) -> Plot:
    """`fig:velocity_tracking_error`: eps_v^i(t) = ||v_i - v*|| of every UAV (one line each, UAV colours).

    Log axis by default (eps_v starts at |v*| and ends orders of magnitude lower); the dotted line
    is C9's end tolerance 0.05 m/s.
    """
    del res
    fig, ax = new_axes(ax, style.SINGLE_COLUMN_IN, 1.9)
    plot = Plot(fig, [ax])
    for i in range(m.eps_v.shape[1]):
        plot.add("uav_lines", *ax.plot(m.t, m.eps_v[:, i], color=style.uav_color(i), lw=0.7,
                                       label=f"UAV {i + 1}"))
    plot.add("tolerance", ax.axhline(VELOCITY_TOL_MPS, color=THRESHOLD_COLOR, ls=":", lw=0.9,
                                     label=f"C9 tolerance {VELOCITY_TOL_MPS:g} m/s"))
    return _finish_time_plot(plot, ax, s, m, m.eps_v, "$\\varepsilon_v^i$ [m/s]", contact=contact, log=log,
                             legend=legend_right if legend else None)


def _finish_time_plot(plot: Plot, ax, s: Scenario, m: RunMetrics, values, ylabel: str, *, contact, log: bool,
                      legend) -> Plot:
    """Shared tail of the error-over-time figures: contact windows, switches, log axis, labels, legend."""
    ev = mark_events(ax, s, m, contact=contact)
    plot.add("windows", *ev["windows"])
    plot.add("switches", *ev["switches"])
    if log:
        log_axis(ax, values, floor=1e-4)
    ax.set_ylabel(ylabel)
    time_axis(ax, m)
    if legend is not None:
        legend(ax)
    return plot


def paper_safe_distance(cases: Sequence[tuple[Scenario, SimResult, RunMetrics]], fig=None) -> Plot:
    """`fig:safe_distance`: one column per scenario, min d_ij upper and min d_im lower."""
    if fig is None:
        style.apply_style()
        fig = plt.figure(figsize=(style.DOUBLE_COLUMN_IN, 3.5))
    axes = fig.subplots(2, len(cases), squeeze=False, sharex="col")
    plot = Plot(fig, list(axes.ravel()))
    for c, (s, res, m) in enumerate(cases):
        plot.merge(safe_distance(s, res, m, axes[0, c], axes[1, c], legend=False))
        axes[0, c].set_title(case_title(s), fontsize=7, pad=12)
        if c:
            axes[0, c].set_ylabel("")
            axes[1, c].set_ylabel("")
    handles, labels = unique_handles(axes.ravel())
    plot.add("legend", fig.legend(handles, labels, loc="upper center", ncol=math.ceil(len(handles) / 2),
                                  frameon=False, bbox_to_anchor=(0.5, 1.0)))
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.36 / fig.get_figheight()), h_pad=0.6, w_pad=1.0)
    return plot


def _stacked(fn, cases, row_height: float, legend: str, fig=None) -> Plot:
    if fig is None:
        style.apply_style()
        fig = plt.figure(figsize=(style.DOUBLE_COLUMN_IN, row_height * len(cases) + 0.3))
    axes = fig.subplots(len(cases), 1, squeeze=False)[:, 0]
    plot = Plot(fig, list(axes))
    for ax, (s, res, m) in zip(axes, cases, strict=True):
        plot.merge(fn(s, res, m, ax=ax, legend=legend == "each"))
        ax.set_title(case_title(s), loc="left", fontsize=7, pad=2)
    if legend == "right":
        for ax in axes:
            legend_right(ax)
    elif legend == "top":
        handles, labels = unique_handles(axes)
        plot.add("legend", fig.legend(handles, labels, loc="upper center", ncol=len(handles), frameon=False,
                                      bbox_to_anchor=(0.5, 1.0)))
    fig.tight_layout(rect=(0, 0, 1, 1 - (0.22 / fig.get_figheight() if legend == "top" else 0)), h_pad=0.6)
    return plot


def paper_formation_error(cases, fig=None) -> Plot:
    """`fig:formation_error`: eps_f(t) of each scenario, stacked (hexagon upper, letters lower)."""
    return _stacked(formation_error, cases, 1.55, "top", fig)


def paper_velocity_error(cases, fig=None) -> Plot:
    """`fig:velocity_tracking_error`: eps_v^i(t) of each scenario, stacked, legend of UAVs at the right."""
    return _stacked(velocity_error, cases, 1.65, "right", fig)



def paper_error_real(cases, fig=None) -> Plot:
    """`fig:formation_error_real` on the hardware-like run: eps_f upper, eps_v^i lower (single column)."""
    (s, res, m), = cases
    if fig is None:
        style.apply_style()
        fig = plt.figure(figsize=(style.SINGLE_COLUMN_IN, 3.3))
    ax_f, ax_v = fig.subplots(2, 1, sharex=True)
    plot = Plot(fig, [ax_f, ax_v])
    contact = 0.0  # the pole stays inside the hexagon (d_im < 0.3 m most of the run): shade only violations
    plot.merge(formation_error(s, res, m, ax=ax_f, legend=False, contact=contact))
    plot.merge(velocity_error(s, res, m, ax=ax_v, legend=False, contact=contact))
    ax_f.set_xlabel("")
    ax_f.set_title(f"{s.name} (hardware-like simulation, docs/scenarios.md#hardware-like)", fontsize=7, pad=2)
    legend_right(ax_f, fontsize=6)
    legend_right(ax_v, fontsize=6)
    fig.tight_layout(h_pad=0.5)
    return plot
