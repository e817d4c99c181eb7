"""Top and side views of the UAV paths: `fig:UAV_Traj`, and the hardware-like `fig:formation_traj_real` and
`fig:formation_scenario` (the formation at snapshot times)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Ellipse, FancyArrowPatch, Patch
from matplotlib.transforms import ScaledTranslation

from repro.core.analysis import RunMetrics
from repro.core.scenario import Scenario
from repro.plotting import style  # noqa: I001  (forces the Agg backend before pyplot)
from repro.plotting.events import phase_switches
from repro.plotting.plot import DASHED, LABEL_BOX, SWITCH_COLOR, Plot, case_title, index_at, legend_above, new_axes
from repro.sim.simulate import SimResult

__all__ = ["draw_obstacles", "trajectory_handles", "view_limits", "has_z_offsets", "side_view", "trajectories",
           "snapshot", "paper_trajectories", "paper_traj_real", "paper_formation_scenario"]

_MAX_ROW_LENGTH_M = 50.0


def draw_obstacles(ax, s: Scenario, plot: Plot) -> None:
    r_uav = s.scenario.r_uav
    for x, y, r in s.obstacles_array():
        body = Circle((x, y), r, fc=style.OBSTACLE_COLOR, ec="none", zorder=2)
        ring = Circle((x, y), r + r_uav, fill=False, ec=style.OBSTACLE_COLOR, ls=DASHED, lw=0.6, zorder=2)
        ax.add_patch(body)
        ax.add_patch(ring)
        plot.add("obstacles", body)
        plot.add("inflated", ring)


def _draw_formation(ax, s: Scenario, res: SimResult, k: int, plot: Plot, body_scale: float,
                    label_time: bool = True, edges: bool = False) -> None:
    """Shape polylines and UAV bodies of step ``k``, in the phase active at that step."""
    ph = s.phases[int(res.phase[k])]
    p = res.x[k, :, :2]
    a, b = np.asarray(s.nmpc.theta[:2], float) * body_scale
    for line in ph.polylines:
        pts = p[np.asarray(line) - 1]
        plot.add("shapes", *ax.plot(pts[:, 0], pts[:, 1], color=style.SHAPE_COLOR, lw=3.0, alpha=0.95,
                                    solid_capstyle="round", solid_joinstyle="round", zorder=4))
    if edges:
        for src, dst in ph.edges:
            arrow = FancyArrowPatch(tuple(p[src - 1]), tuple(p[dst - 1]), arrowstyle="-|>", mutation_scale=5,
                                    lw=0.5, color="0.35", shrinkA=3, shrinkB=3, zorder=4)
            ax.add_patch(arrow)
            plot.add("edges", arrow)
    for i in range(s.n_agents):
        body = Ellipse(tuple(p[i]), 2 * a, 2 * b, fc=style.uav_color(i), ec="k", lw=0.5, zorder=5)
        ax.add_patch(body)
        plot.add("bodies", body)
    if label_time:  # along the bottom edge, clear of the paths and of the axes title
        plot.add("snapshot_labels", ax.text(p[:, 0].mean(), 0.02, f"{res.t[k]:g} s", ha="center", va="bottom",
                                            fontsize=6, clip_on=True, zorder=6, bbox=LABEL_BOX,
                                            transform=ax.get_xaxis_transform()))


def trajectory_handles(n: int, body: bool = True, obstacles: bool = True) -> list:
    hs = [Line2D([], [], color=style.uav_color(i), lw=1.2, label=f"UAV {i + 1}") for i in range(n)]
    if obstacles:
        hs += [Patch(fc=style.OBSTACLE_COLOR, ec="none", label="obstacle ($R_{cyl}$)"),
               Line2D([], [], color=style.OBSTACLE_COLOR, ls=DASHED, lw=0.8, label="$R_{cyl} + r_{UAV}$")]
    hs.append(Line2D([], [], color=style.SHAPE_COLOR, lw=3, label="formation shape"))
    if body:
        hs.append(Line2D([], [], ls="none", marker="o", mfc="0.7", mec="k", mew=0.5, ms=5,
                         label="UAV ($\\Theta/2$ ellipse)"))
    return hs


def view_limits(s: Scenario, res: SimResult, margin: float = 1.0):
    p = res.x[..., :2].reshape(-1, 2)
    lo, hi = p.min(axis=0), p.max(axis=0)
    obs = s.obstacles_array()
    if obs.size:
        r = obs[:, 2] + s.scenario.r_uav
        lo = np.minimum(lo, (obs[:, :2] - r[:, None]).min(axis=0))
        hi = np.maximum(hi, (obs[:, :2] + r[:, None]).max(axis=0))
    box_lo, box_hi = np.asarray(s.scenario.p_min[:2]), np.asarray(s.scenario.p_max[:2])
    return np.maximum(lo - margin, box_lo), np.minimum(hi + margin, box_hi)


def has_z_offsets(s: Scenario, tol: float = 1e-9) -> bool:
    """Whether any phase's formation places UAVs at different heights (offsets' z spread > tol [m])."""
    return any(np.ptp(ph.offsets_array()[:, 2]) > tol for ph in s.phases)


def side_view(s: Scenario, res: SimResult, ax=None, *, snapshot_times: Sequence[float] | None = None,
              body_scale: float = 0.5, xlim: tuple[float, float] | None = None) -> Plot:
    """Side view (x right, z up, equal aspect) of the UAV paths, with the Theta/2 bodies at the snapshots.

    The bodies are the x-z sections of the ellipsoids with semi-axes ``body_scale * (theta_a,
    theta_c)``. Two UAVs are apart (d_ij >= 1) whenever their bodies are apart in *either* view:
    a projection of overlapping ellipsoids always overlaps, so a gap in one view proves a gap in
    3-D. For a formation stacked in z the top view overlaps although the pair is safe; this view
    shows the vertical separation that keeps it safe.
    """
    fig, ax = new_axes(ax, style.DOUBLE_COLUMN_IN, 1.6)
    plot = Plot(fig, [ax])
    x, z = res.x[..., 0], res.x[..., 2]
    for i in range(s.n_agents):
        plot.add("side_paths", *ax.plot(x[:, i], z[:, i], color=style.uav_color(i), lw=0.7, zorder=3))
    a, c = float(s.nmpc.theta[0]) * body_scale, float(s.nmpc.theta[2]) * body_scale
    times = snapshot_times if snapshot_times is not None else (s.scenario.snapshot_times
                                                                or (0.0, float(res.t[-1])))
    for tk in times:
        if res.t[0] - 1e-9 <= tk <= res.t[-1] + 1e-9:
            k = index_at(res.t, tk)
            for i in range(s.n_agents):
                body = Ellipse((x[k, i], z[k, i]), 2 * a, 2 * c, fc=style.uav_color(i), ec="k", lw=0.5, zorder=5)
                ax.add_patch(body)
                plot.add("side_bodies", body)
    lo, hi = view_limits(s, res)
    z_lo = max(float(np.nanmin(z)) - 2 * c, float(s.scenario.p_min[2]))
    z_hi = min(float(np.nanmax(z)) + 2 * c, float(s.scenario.p_max[2]))
    ax.set_xlim(*(xlim if xlim is not None else (lo[0], hi[0])))
    ax.set_ylim(z_lo, z_hi)
    ax.set_aspect("equal")
    ax.set_xlabel("$x$ [m]")
    ax.set_ylabel("$z$ [m]")
    ax.grid(True, lw=0.3, alpha=0.25)
    return plot


def trajectories(s: Scenario, res: SimResult, m: RunMetrics | None = None, ax=None, *,
                 snapshot_times: Sequence[float] | None = None, body_scale: float = 0.5,
                 xlim: tuple[float, float] | None = None, ylim: tuple[float, float] | None = None,
                 legend: bool = True, edges: bool = False) -> Plot:
    """`fig:UAV_Traj` for one run: top view (x right, y up, equal aspect) of the UAV paths.

    Cylinders are filled at their physical radius R_cyl with a dashed circle at the inflated
    radius R_cyl + r_UAV that the obstacle constraint keeps the UAV centres out of (A7). At each of
    the scenario's snapshot times the UAVs are drawn as ellipses with semi-axes
    ``body_scale * (theta_a, theta_b)``: with the default 1/2 two bodies overlap exactly when
    d_ij = ||Theta^-1 (p_i - p_j)|| < 1, so a gap between drawn bodies means a safe pair. The thick
    light-blue polylines are the shape of the phase active at that snapshot; phase switches are
    marked at the formation's mean x at the switch time.

    Parameters
    ----------
    m : RunMetrics, optional
        Unused (accepted so every figure function has the same signature).
    snapshot_times : sequence of float, optional
        Times [s] of the snapshots (default: ``scenario.snapshot_times``, else start and end).
    edges : bool
        Also draw the communication graph's arrows at each snapshot.

    A formation with z offsets (:func:`has_z_offsets`) gets a :func:`side_view` (x-z) below the
    top view when this function makes the figure (``ax=None``).
    """
    del m
    side_ax = None
    if ax is None and has_z_offsets(s):
        style.apply_style()
        # rows as tall as their data at one scale, so both equal-aspect views span the same x range
        lo, hi = view_limits(s, res)
        c = float(s.nmpc.theta[2])
        ranges = [hi[1] - lo[1], float(np.nanmax(res.x[..., 2]) - np.nanmin(res.x[..., 2])) + 4 * c]
        axis_w = style.DOUBLE_COLUMN_IN - 0.55
        height = min(9.0, axis_w * sum(ranges) / max(hi[0] - lo[0], 1e-9) + 1.2)
        fig, (ax, side_ax) = plt.subplots(2, 1, figsize=(style.DOUBLE_COLUMN_IN, height),
                                          gridspec_kw={"height_ratios": ranges})
    fig, ax = new_axes(ax, style.DOUBLE_COLUMN_IN, 2.4)
    plot = Plot(fig, [ax])
    p = res.x[..., :2]
    draw_obstacles(ax, s, plot)
    for i in range(s.n_agents):
        plot.add("paths", *ax.plot(p[:, i, 0], p[:, i, 1], color=style.uav_color(i), lw=0.7, zorder=3,
                                   label=f"UAV {i + 1}"))
    times = snapshot_times if snapshot_times is not None else (s.scenario.snapshot_times
                                                                or (0.0, float(res.t[-1])))
    for tk in times:
        if res.t[0] - 1e-9 <= tk <= res.t[-1] + 1e-9:
            _draw_formation(ax, s, res, index_at(res.t, tk), plot, body_scale, edges=edges)
    for ts, a, b in phase_switches(s, float(res.t[-1])):
        xs = float(p[index_at(res.t, ts), :, 0].mean())
        plot.add("switches", ax.axvline(xs, color=SWITCH_COLOR, ls=(0, (4, 2)), lw=0.8, zorder=1))
        plot.add("switches", ax.text(xs, 0.98, f" {a}$\\rightarrow${b} ({ts:g} s)", ha="left", va="top",
                                     fontsize=6, color=SWITCH_COLOR, clip_on=True,
                                     transform=ax.get_xaxis_transform()))
    lo, hi = view_limits(s, res)
    ax.set_xlim(*(xlim if xlim is not None else (lo[0], hi[0])))
    ax.set_ylim(*(ylim if ylim is not None else (lo[1], hi[1])))
    ax.set_aspect("equal")
    ax.set_xlabel("$x$ [m]")
    ax.set_ylabel("$y$ [m]")
    ax.grid(True, lw=0.3, alpha=0.25)
    if legend:
        handles = trajectory_handles(s.n_agents, obstacles=bool(s.obstacles_array().size))
        legend_above(ax, ncol=math.ceil(len(handles) / 2), handles=handles, labels=[h.get_label() for h in handles])
    if side_ax is not None:
        plot.merge(side_view(s, res, side_ax, snapshot_times=times, body_scale=body_scale, xlim=ax.get_xlim()))
        plot.axes.append(side_ax)
        ax.set_xlabel("")
    return plot


def snapshot(s: Scenario, res: SimResult, when: float, ax=None, *, body_scale: float = 0.5,
             edges: bool = True, trail_s: float | None = None) -> Plot:
    """The formation at time ``when`` [s] in the whole position box: bodies, shape, graph arrows, obstacles.

    ``trail_s`` draws each UAV's path over the preceding seconds (the whole past by default).
    """
    fig, ax = new_axes(ax, style.SINGLE_COLUMN_IN, 3.0)
    plot = Plot(fig, [ax])
    k = index_at(res.t, when)
    draw_obstacles(ax, s, plot)
    k0 = 0 if trail_s is None else index_at(res.t, res.t[k] - trail_s)
    for i in range(s.n_agents):
        plot.add("paths", *ax.plot(res.x[k0:k + 1, i, 0], res.x[k0:k + 1, i, 1], color=style.uav_color(i),
                                   lw=0.7, zorder=3))
    _draw_formation(ax, s, res, k, plot, body_scale, label_time=False, edges=edges)
    lo, hi = np.asarray(s.scenario.p_min[:2]), np.asarray(s.scenario.p_max[:2])
    room = plt.Rectangle(tuple(lo), *(hi - lo), fill=False, ec="0.3", lw=0.8, zorder=1)
    ax.add_patch(room)
    plot.add("box", room)
    pad = 0.05 * float((hi - lo).max())
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("$x$ [m]")
    ax.set_ylabel("$y$ [m]")
    ax.set_title(f"t = {res.t[k]:g} s")
    return plot


def _row_spans(lo: float, hi: float) -> list[tuple[float, float]]:
    rows = max(1, math.ceil((hi - lo) / _MAX_ROW_LENGTH_M))
    edges = np.linspace(lo, hi, rows + 1)
    overlap = 1.0  # each row repeats 1 m of its neighbour so no snapshot is cut in half unseen
    return [(float(a - (overlap if k else 0)), float(b)) for k, (a, b) in enumerate(zip(edges[:-1], edges[1:],
                                                                                      strict=True))]


def paper_trajectories(cases: Sequence[tuple[Scenario, SimResult, RunMetrics]], fig=None) -> Plot:
    """`fig:UAV_Traj`: each case's top view, stacked (hexagon upper, letters lower).

    Runs longer than 50 m are wrapped into several rows so that the equal-aspect view stays
    readable at double-column width; one legend on top serves all rows (UAV colours are global).
    """
    rows = []
    for s, res, m in cases:
        lo, hi = view_limits(s, res)
        spans = _row_spans(lo[0], hi[0])
        for k, span in enumerate(spans):
            rows.append((s, res, m, span, (lo[1], hi[1]), k, len(spans)))
            if has_z_offsets(s):  # stacked in z: the top view alone shows bodies overlapping that are apart
                c = float(s.nmpc.theta[2])
                z = res.x[..., 2]
                rows.append((s, res, m, span, (float(np.nanmin(z)) - c, float(np.nanmax(z)) + c), "side",
                             len(spans)))
    width = style.DOUBLE_COLUMN_IN
    axis_w = width - 0.55
    longest = max(r[3][1] - r[3][0] for r in rows)
    heights = [axis_w * (r[4][1] - r[4][0]) / longest for r in rows]
    if fig is None:
        style.apply_style()
        fig = plt.figure(figsize=(width, sum(heights) + 0.42 * len(rows) + 0.5))
    axes = fig.subplots(len(rows), 1, gridspec_kw={"height_ratios": heights}, squeeze=False)[:, 0]
    plot = Plot(fig, list(axes))
    n_max = max(s.n_agents for s, _, _ in cases)
    for ax, (s, res, m, span, ylim, k, nrows) in zip(axes, rows, strict=True):
        if k == "side":
            plot.merge(side_view(s, res, ax, xlim=(span[0], span[0] + longest)))
            ax.set_title("side view", loc="left", fontsize=7, pad=2)
            continue
        sub = trajectories(s, res, m, ax=ax, xlim=(span[0], span[0] + longest), ylim=ylim, legend=False)
        plot.merge(sub)
        part = f" (part {k + 1}/{nrows})" if nrows > 1 else ""
        ax.set_title(case_title(s) + part, loc="left", fontsize=7, pad=2)
        if k + 1 < nrows:
            ax.set_xlabel("")
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.42 / fig.get_figheight()), h_pad=0.4)
    # the legend rides 11 pt above the top axes (whose equal-aspect box may sit lower than its cell)
    handles = trajectory_handles(n_max, obstacles=any(s.obstacles_array().size for s, _, _ in cases))
    above = axes[0].transAxes + ScaledTranslation(0, 11 / 72, fig.dpi_scale_trans)
    plot.add("legend", axes[0].legend(handles=handles, labels=[h.get_label() for h in handles],
                                      loc="lower center", ncol=math.ceil(len(handles) / 2), frameon=False,
                                      bbox_to_anchor=(0.5, 1.0), bbox_transform=above, columnspacing=1.2,
                                      handletextpad=0.5))
    return plot



def paper_traj_real(cases, fig=None) -> Plot:
    """`fig:formation_traj_real` on the hardware-like run: top view of the room with the paths."""
    (s, res, m), = cases
    if fig is None:
        fig, ax = style.new_figure(style.SINGLE_COLUMN_IN, 3.6)
    else:
        ax = fig.subplots()
    plot = trajectories(s, res, m, ax=ax, legend=False)
    plot.figure = fig
    handles = trajectory_handles(s.n_agents, obstacles=bool(s.obstacles_array().size))
    plot.add("legend", ax.legend(handles=handles, labels=[h.get_label() for h in handles], loc="lower center",
                                 bbox_to_anchor=(0.5, 1.01), ncol=4, frameon=False, fontsize=6))
    fig.tight_layout()
    return plot


def paper_formation_scenario(cases, fig=None, times: Sequence[float] | None = None) -> Plot:
    """`fig:formation_scenario` on the hardware-like run: the formation at the snapshot times (0, 28 s)."""
    (s, res, m), = cases
    times = list(times if times is not None else (s.scenario.snapshot_times or (0.0, float(res.t[-1]))))
    if fig is None:
        style.apply_style()
        fig = plt.figure(figsize=(style.SINGLE_COLUMN_IN, 1.95))
    axes = fig.subplots(1, len(times), squeeze=False)[0]
    plot = Plot(fig, list(axes))
    for k, (ax, tk) in enumerate(zip(axes, times, strict=True)):
        plot.merge(snapshot(s, res, tk, ax=ax, trail_s=None))
        if k:
            ax.set_ylabel("")
            ax.tick_params(labelleft=False)
    fig.tight_layout(w_pad=0.5)
    return plot
