"""One function per simulation figure of the paper, drawn from a run's arrays (never simulating).

Every function takes a :class:`~repro.io.config.Scenario`, a :class:`~repro.sim.simulate.SimResult` and
its :class:`~repro.core.analysis.RunMetrics` (or, for `fig:Topology`, scenarios and phases only),
draws into the axes it is given (or a new styled figure) and returns a :class:`Plot`: the figure,
its axes and the artists grouped by name, so tests can check structure rather than pixels.

Paper figure (label) -> function; the ``paper_*`` functions stack two scenarios (hexagon upper,
letters lower) the way the captions describe:

============================== ========================= ==================================
label                          one run / axes            paper layout
============================== ========================= ==================================
``fig:Topology``               :func:`draw_topology`     :func:`topology`
``fig:UAV_Traj``               :func:`trajectories`      :func:`paper_trajectories`
``fig:safe_distance``          :func:`safe_distance`     :func:`paper_safe_distance`
``fig:formation_error``        :func:`formation_error`   :func:`paper_formation_error`
``fig:velocity_tracking_error`` :func:`velocity_error`   :func:`paper_velocity_error`
``fig:formation_error_real``   (hardware-like run)       :func:`paper_error_real`
``fig:formation_traj_real``    :func:`trajectories`      :func:`paper_traj_real`
``fig:formation_scenario``     :func:`snapshot`          :func:`paper_formation_scenario`
(ablation, docs/scenarios.md#crossing, C12)     -                         :func:`crossing_ablation`
(animation)                    -                         :func:`animate`
============================== ========================= ==================================

Edge module: imports matplotlib (through :mod:`repro.plotting.style`, which forces Agg).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Ellipse, FancyArrowPatch, Patch
from matplotlib.transforms import ScaledTranslation

from repro.core.analysis import RunMetrics
from repro.core.topology import Digraph
from repro.io.atomic import atomic_path
from repro.io.config import Phase, Scenario
from repro.plotting import style  # noqa: I001  (forces the Agg backend before pyplot)
from repro.sim.simulate import SimResult

__all__ = [
    "CONTACT_DISTANCE_M",
    "Plot",
    "contact_distance",
    "contact_windows",
    "phase_switches",
    "mark_events",
    "draw_topology",
    "topology",
    "trajectories",
    "snapshot",
    "safe_distance",
    "formation_error",
    "velocity_error",
    "crossing_finding",
    "crossing_ablation",
    "animate",
    "paper_trajectories",
    "paper_safe_distance",
    "paper_formation_error",
    "paper_velocity_error",
    "paper_error_real",
    "paper_traj_real",
    "paper_formation_scenario",
]

CONTACT_DISTANCE_M = 1.5
"""A UAV closer than this to an inflated cylinder surface (d_im < 1.5 m) is "in obstacle contact".

Scaled down with the UAV size for small rooms: see :func:`contact_distance`."""

FORMATION_TOL_PER_EDGE_M = 0.05
"""C8: eps_f / |E| < 0.05 m at the end of a run (docs/claims.md)."""
VELOCITY_TOL_MPS = 0.05
"""C9: max_i ||v_i - v*|| < 0.05 m/s at the end of a run (docs/claims.md)."""

_THRESHOLD_COLOR = "#c0392b"
_WINDOW_COLOR = "#f4c27a"
_SWITCH_COLOR = "0.25"
_MODE_COLORS = ("#b2182b", "#2166ac", "#4d9221", "#762a83")
_DASHED = (0, (2.5, 1.5))
_LABEL_BOX = {"fc": "white", "ec": "none", "pad": 0.3, "alpha": 0.8}
#: a run too long to read in one equal-aspect row is wrapped into rows of at most this length [m]
_MAX_ROW_LENGTH_M = 50.0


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


# --------------------------------------------------------------------------------------------------
# Shared helpers


def _new(ax, width: float, height: float):
    if ax is not None:
        return ax.figure, ax
    fig, ax = style.new_figure(width, height)
    return fig, ax


def _index_at(t: np.ndarray, when: float) -> int:
    return int(np.argmin(np.abs(np.asarray(t) - when)))


def phase_switches(s: Scenario, t_end: float | None = None) -> list[tuple[float, str, str]]:
    """``(t_switch [s], from name, to name)`` of every phase switch up to ``t_end``."""
    t_end = s.sim.duration if t_end is None else t_end
    return [(ph.t_start, s.phases[k - 1].name, ph.name) for k, ph in enumerate(s.phases)
            if k and ph.t_start <= t_end]


def contact_distance(s: Scenario) -> float:
    """Contact distance [m] of a scenario: 1.5 m, or 5 UAV radii if smaller (0.75 m in the hardware room)."""
    return min(CONTACT_DISTANCE_M, 5.0 * s.scenario.r_uav) if s.scenario.r_uav > 0 else CONTACT_DISTANCE_M


def contact_windows(m: RunMetrics, distance: float = CONTACT_DISTANCE_M) -> list[tuple[float, float]]:
    """Time intervals [s] in which some UAV is within ``distance`` [m] of an inflated cylinder surface.

    Uses ``m.min_dim`` (min over UAVs and cylinders of d_im, docs/model.md#metrics); none without obstacles.
    """
    close = np.asarray(m.min_dim) < distance
    if not close.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], close.astype(int), [0]])))
    t = np.asarray(m.t)
    return [(float(t[a]), float(t[b - 1])) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def mark_events(ax, s: Scenario, m: RunMetrics, *, windows: bool = True, switches: bool = True,
                names: bool = True, contact: float | None = None) -> dict[str, list]:
    """Shade the obstacle-contact windows and draw the phase switches as vertical lines on a time axis.

    ``contact`` is the contact distance [m] (default :func:`contact_distance`).
    """
    out: dict[str, list] = {"windows": [], "switches": []}
    if windows:
        dist = contact_distance(s) if contact is None else contact
        for k, (a, b) in enumerate(contact_windows(m, dist)):
            out["windows"].append(ax.axvspan(a, b, color=_WINDOW_COLOR, alpha=0.35, lw=0, zorder=0,
                                             label=f"obstacle contact ($d_{{im}}$ < {dist:g} m)"
                                             if k == 0 else None))
    if switches:
        for k, (ts, a, b) in enumerate(phase_switches(s, float(m.t[-1]))):
            out["switches"].append(ax.axvline(ts, color=_SWITCH_COLOR, ls=(0, (4, 2)), lw=0.8, zorder=1,
                                              label="phase switch" if k == 0 else None))
            if names:
                out["switches"].append(ax.text(ts, 0.97, f" {a}$\\rightarrow${b}", ha="left", va="top",
                                               fontsize=6, color=_SWITCH_COLOR,
                                               transform=ax.get_xaxis_transform()))
    return out


def _legend_above(ax, ncol: int, handles=None, labels=None, **kw):
    """A one-row legend just above the axes: it never covers data."""
    if handles is None:
        handles, labels = ax.get_legend_handles_labels()
    return ax.legend(handles, labels, loc="lower left", bbox_to_anchor=(0.0, 1.01), ncol=ncol, frameon=False,
                     borderaxespad=0.0, columnspacing=1.2, handletextpad=0.5, **kw)


def _legend_right(ax, **kw):
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, borderaxespad=0.0,
                     handletextpad=0.5, labelspacing=0.2, **kw)


def _log_axis(ax, values, floor: float) -> None:
    """Log y axis whose lower limit ignores numerical zeros below ``floor``."""
    ax.set_yscale("log")
    v = np.asarray(values, float)
    pos = v[np.isfinite(v) & (v > 0)]
    if pos.size:
        ax.set_ylim(max(pos.min(), floor) / 1.5, pos.max() * 1.5)


def _annotate_min(ax, t, y, fmt: str, unit: str, label_height: float | None = None):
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


def _time_axis(ax, m: RunMetrics, label: bool = True):
    ax.set_xlim(float(m.t[0]), float(m.t[-1]))
    if label:
        ax.set_xlabel("time $t$ [s]")


def _case_title(s: Scenario) -> str:
    shapes = " $\\rightarrow$ ".join(ph.name for ph in s.phases)
    return f"{s.name}: {shapes} ({s.n_agents} UAVs)" if len(s.phases) > 1 else f"{s.name} ({s.n_agents} UAVs)"


# --------------------------------------------------------------------------------------------------
# fig:Topology


def _bends_through(pa, pb, others, clearance: float) -> bool:
    """Whether the segment pa-pb passes within ``clearance`` of a point of ``others``."""
    d = pb - pa
    L2 = float(d @ d)
    if L2 == 0.0 or len(others) == 0:
        return False
    s = np.clip((others - pa) @ d / L2, 0.0, 1.0)
    dist = np.linalg.norm(pa + s[:, None] * d - others, axis=1)
    return bool(np.any((dist < clearance) & (s > 0.0) & (s < 1.0)))


def _free_direction(xy: np.ndarray, node: int, edges) -> float:
    """Angle [rad] of the middle of the widest empty sector around ``node`` (no edge leaves it there)."""
    others = {b if a == node else a for a, b in edges if node in (a, b)}
    angles = np.sort([math.atan2(*(xy[o] - xy[node])[::-1]) for o in others])
    if angles.size == 0:
        return -math.pi / 2
    gaps = np.diff(np.concatenate([angles, angles[:1] + 2 * math.pi]))
    k = int(np.argmax(gaps))
    return float(angles[k] + gaps[k] / 2)


def _expand_cases(items) -> list[tuple[Scenario, Phase]]:
    out = []
    for item in items:
        if isinstance(item, Scenario):
            out += [(item, ph) for ph in item.phases]
        else:
            sc, ph = item
            out.append((sc, sc.phases[ph] if isinstance(ph, int) else ph))
    return out


def draw_topology(ax, s: Scenario, phase: Phase, *, half_range: float | None = None,
                  node_size_pt: float = 10.0) -> Plot:
    """One directed topology: UAVs at their offsets, shape polylines, one arrow per edge src → dst.

    An edge (src, dst) means dst receives from src (the conventions of docs/model.md), drawn as an arrow from src
    to dst. Edges whose straight line would pass through another UAV, and the two directions of a
    reciprocal pair, are drawn as arcs so that every arrow stays visible. The root (the UAV every
    other UAV is reachable from, Assumption 3.1) is drawn larger with a thick outline.
    """
    n = s.n_agents
    g = Digraph.from_edges(n, phase.edges)
    xy = phase.offsets_array()[:, :2]
    roots = {int(r) for r in g.roots()}
    plot = Plot(ax.figure, [ax])
    for line in phase.polylines:
        pts = xy[np.asarray(line) - 1]
        plot.add("shape", *ax.plot(pts[:, 0], pts[:, 1], color=style.SHAPE_COLOR, lw=7, zorder=1,
                                   solid_capstyle="round", solid_joinstyle="round"))
    spacing = min(np.linalg.norm(xy[i] - xy[j]) for i in range(n) for j in range(i + 1, n)) if n > 1 else 1.0
    edge_set = {(int(a), int(b)) for a, b in phase.edges}
    shrink = node_size_pt / 2 + 1.0
    for src, dst in phase.edges:
        src, dst = int(src), int(dst)
        pa, pb = xy[src - 1], xy[dst - 1]
        others = np.delete(xy, [src - 1, dst - 1], axis=0)
        rad = 0.0
        if (dst, src) in edge_set:
            rad = 0.2  # arc3 bends each direction to its own side: the pair separates
        elif _bends_through(pa, pb, others, 0.3 * spacing):
            rad = 0.3
        arrow = FancyArrowPatch(tuple(pa), tuple(pb), arrowstyle="-|>", mutation_scale=7, lw=0.7,
                                color="0.2", shrinkA=shrink, shrinkB=shrink + 0.5,
                                connectionstyle=f"arc3,rad={rad}", zorder=3)
        arrow.set_gid(f"edge {src}->{dst}")
        ax.add_patch(arrow)
        plot.add("arrows", arrow)
    for i in range(n):
        root = i in roots
        (node,) = ax.plot(*xy[i], "o", ms=node_size_pt * (1.25 if root else 1.0), color=style.uav_color(i),
                          mec="k", mew=1.6 if root else 0.5, zorder=4)
        label = ax.text(*xy[i], str(i + 1), ha="center", va="center", fontsize=6.5, color="white",
                        fontweight="bold", zorder=5)
        plot.add("roots" if root else "nodes", node)
        plot.add("labels", label)
    for r in sorted(roots) if len(roots) == 1 else ():  # a strongly connected graph: every UAV is a root
        ang = _free_direction(xy, r, [(int(a) - 1, int(b) - 1) for a, b in phase.edges])
        off = node_size_pt * 0.65 + 9.0  # points from the node centre to the label centre
        plot.add("root_labels", ax.annotate("root", xy[r], xytext=(off * np.cos(ang), off * np.sin(ang)),
                                            textcoords="offset points", ha="center", va="center", fontsize=6,
                                            style="italic", zorder=6))
    ax.set_aspect("equal")
    c = (xy.max(axis=0) + xy.min(axis=0)) / 2
    hr = half_range if half_range is not None else 0.6 * float(np.ptp(xy, axis=0).max()) + 0.6
    ax.set_xlim(c[0] - hr, c[0] + hr)
    ax.set_ylim(c[1] - hr, c[1] + hr)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.grid(False)
    for side in ax.spines.values():
        side.set_visible(False)
    delta = g.max_in_degree
    ax.set_title(f"{phase.name}  ({n} UAVs, {len(phase.edges)} edges, $\\Delta$ = {delta:g})")
    # 1 m scale bar, bottom left
    x0, y0 = c[0] - hr + 0.15, c[1] - hr + 0.2
    plot.add("scale", *ax.plot([x0, x0 + 1.0], [y0, y0], color="k", lw=1.2, solid_capstyle="butt"))
    plot.add("scale", ax.text(x0 + 0.5, y0 + 0.08, "1 m", ha="center", va="bottom", fontsize=6))
    return plot


def topology(scenarios_phases: Iterable, fig=None) -> Plot:
    """`fig:Topology`: the directed topologies side by side (hexagon, M, A, S), at one common scale.

    Parameters
    ----------
    scenarios_phases : iterable of Scenario or (Scenario, Phase | int)
        A Scenario stands for all its phases, in order.
    fig : Figure, optional
        Figure to draw into (one axes per topology is added); a double-column figure otherwise.
    """
    cases = _expand_cases(scenarios_phases)
    if fig is None:
        style.apply_style()
        fig = plt.figure(figsize=(style.DOUBLE_COLUMN_IN, 2.25))
    axes = fig.subplots(1, len(cases), squeeze=False)[0]
    hr = max(0.55 * float(np.ptp(ph.offsets_array()[:, :2], axis=0).max()) + 0.55 for _, ph in cases)
    plot = Plot(fig, list(axes))
    for ax, (sc, ph) in zip(axes, cases, strict=True):
        plot.merge(draw_topology(ax, sc, ph, half_range=hr))
    fig.subplots_adjust(left=0.01, right=0.99, top=0.88, bottom=0.1, wspace=0.04)
    note = ("Topologies and offsets proposed in docs/scenarios.md#topologies (the paper gives none). "
            "Arrow src $\\rightarrow$ dst: dst receives from src; light-blue lines: the drawn shape.")
    plot.add("note", fig.text(0.5, 0.015, note, ha="center", va="bottom", fontsize=6, style="italic"))
    return plot


# --------------------------------------------------------------------------------------------------
# fig:UAV_Traj and the hardware-like snapshots


def _draw_obstacles(ax, s: Scenario, plot: Plot) -> None:
    r_uav = s.scenario.r_uav
    for x, y, r in s.obstacles_array():
        body = Circle((x, y), r, fc=style.OBSTACLE_COLOR, ec="none", zorder=2)
        ring = Circle((x, y), r + r_uav, fill=False, ec=style.OBSTACLE_COLOR, ls=_DASHED, lw=0.6, zorder=2)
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
                                            fontsize=6, clip_on=True, zorder=6, bbox=_LABEL_BOX,
                                            transform=ax.get_xaxis_transform()))


def _traj_handles(n: int, body: bool = True, obstacles: bool = True) -> list:
    hs = [Line2D([], [], color=style.uav_color(i), lw=1.2, label=f"UAV {i + 1}") for i in range(n)]
    if obstacles:
        hs += [Patch(fc=style.OBSTACLE_COLOR, ec="none", label="obstacle ($R_{cyl}$)"),
               Line2D([], [], color=style.OBSTACLE_COLOR, ls=_DASHED, lw=0.8, label="$R_{cyl} + r_{UAV}$")]
    hs.append(Line2D([], [], color=style.SHAPE_COLOR, lw=3, label="formation shape"))
    if body:
        hs.append(Line2D([], [], ls="none", marker="o", mfc="0.7", mec="k", mew=0.5, ms=5,
                         label="UAV ($\\Theta/2$ ellipse)"))
    return hs


def _view_limits(s: Scenario, res: SimResult, margin: float = 1.0):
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
    fig, ax = _new(ax, style.DOUBLE_COLUMN_IN, 1.6)
    plot = Plot(fig, [ax])
    x, z = res.x[..., 0], res.x[..., 2]
    for i in range(s.n_agents):
        plot.add("side_paths", *ax.plot(x[:, i], z[:, i], color=style.uav_color(i), lw=0.7, zorder=3))
    a, c = float(s.nmpc.theta[0]) * body_scale, float(s.nmpc.theta[2]) * body_scale
    times = snapshot_times if snapshot_times is not None else (s.scenario.snapshot_times
                                                                or (0.0, float(res.t[-1])))
    for tk in times:
        if res.t[0] - 1e-9 <= tk <= res.t[-1] + 1e-9:
            k = _index_at(res.t, tk)
            for i in range(s.n_agents):
                body = Ellipse((x[k, i], z[k, i]), 2 * a, 2 * c, fc=style.uav_color(i), ec="k", lw=0.5, zorder=5)
                ax.add_patch(body)
                plot.add("side_bodies", body)
    lo, hi = _view_limits(s, res)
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
        lo, hi = _view_limits(s, res)
        c = float(s.nmpc.theta[2])
        ranges = [hi[1] - lo[1], float(np.nanmax(res.x[..., 2]) - np.nanmin(res.x[..., 2])) + 4 * c]
        axis_w = style.DOUBLE_COLUMN_IN - 0.55
        height = min(9.0, axis_w * sum(ranges) / max(hi[0] - lo[0], 1e-9) + 1.2)
        fig, (ax, side_ax) = plt.subplots(2, 1, figsize=(style.DOUBLE_COLUMN_IN, height),
                                          gridspec_kw={"height_ratios": ranges})
    fig, ax = _new(ax, style.DOUBLE_COLUMN_IN, 2.4)
    plot = Plot(fig, [ax])
    p = res.x[..., :2]
    _draw_obstacles(ax, s, plot)
    for i in range(s.n_agents):
        plot.add("paths", *ax.plot(p[:, i, 0], p[:, i, 1], color=style.uav_color(i), lw=0.7, zorder=3,
                                   label=f"UAV {i + 1}"))
    times = snapshot_times if snapshot_times is not None else (s.scenario.snapshot_times
                                                                or (0.0, float(res.t[-1])))
    for tk in times:
        if res.t[0] - 1e-9 <= tk <= res.t[-1] + 1e-9:
            _draw_formation(ax, s, res, _index_at(res.t, tk), plot, body_scale, edges=edges)
    for ts, a, b in phase_switches(s, float(res.t[-1])):
        xs = float(p[_index_at(res.t, ts), :, 0].mean())
        plot.add("switches", ax.axvline(xs, color=_SWITCH_COLOR, ls=(0, (4, 2)), lw=0.8, zorder=1))
        plot.add("switches", ax.text(xs, 0.98, f" {a}$\\rightarrow${b} ({ts:g} s)", ha="left", va="top",
                                     fontsize=6, color=_SWITCH_COLOR, clip_on=True,
                                     transform=ax.get_xaxis_transform()))
    lo, hi = _view_limits(s, res)
    ax.set_xlim(*(xlim if xlim is not None else (lo[0], hi[0])))
    ax.set_ylim(*(ylim if ylim is not None else (lo[1], hi[1])))
    ax.set_aspect("equal")
    ax.set_xlabel("$x$ [m]")
    ax.set_ylabel("$y$ [m]")
    ax.grid(True, lw=0.3, alpha=0.25)
    if legend:
        handles = _traj_handles(s.n_agents, obstacles=bool(s.obstacles_array().size))
        _legend_above(ax, ncol=math.ceil(len(handles) / 2), handles=handles, labels=[h.get_label() for h in handles])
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
    fig, ax = _new(ax, style.SINGLE_COLUMN_IN, 3.0)
    plot = Plot(fig, [ax])
    k = _index_at(res.t, when)
    _draw_obstacles(ax, s, plot)
    k0 = 0 if trail_s is None else _index_at(res.t, res.t[k] - trail_s)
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
        lo, hi = _view_limits(s, res)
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
        ax.set_title(_case_title(s) + part, loc="left", fontsize=7, pad=2)
        if k + 1 < nrows:
            ax.set_xlabel("")
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.42 / fig.get_figheight()), h_pad=0.4)
    # the legend rides 11 pt above the top axes (whose equal-aspect box may sit lower than its cell)
    handles = _traj_handles(n_max, obstacles=any(s.obstacles_array().size for s, _, _ in cases))
    above = axes[0].transAxes + ScaledTranslation(0, 11 / 72, fig.dpi_scale_trans)
    plot.add("legend", axes[0].legend(handles=handles, labels=[h.get_label() for h in handles],
                                      loc="lower center", ncol=math.ceil(len(handles) / 2), frameon=False,
                                      bbox_to_anchor=(0.5, 1.0), bbox_transform=above, columnspacing=1.2,
                                      handletextpad=0.5))
    return plot


# --------------------------------------------------------------------------------------------------
# fig:safe_distance, fig:formation_error, fig:velocity_tracking_error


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
        plot.add("pair_threshold", ax_pair.axhline(1.0, color=_THRESHOLD_COLOR, ls="--", lw=0.9,
                                                   label="threshold $d_{ij} = 1$"))
        plot.add("pair_min", *_annotate_min(ax_pair, t, m.min_dij, ".3f", ""))
        ev = mark_events(ax_pair, s, m, contact=contact)
        plot.add("windows", *ev["windows"])
        plot.add("switches", *ev["switches"])
        ax_pair.set_ylabel("$\\min\\, d_{ij}$ [–]")
        lo = min(0.8, float(np.min(m.min_dij)) - 0.1)
        ax_pair.set_ylim(lo, float(np.max(m.min_dij)) * 1.08)
        _time_axis(ax_pair, m, label=ax_obs is None)
        if legend:
            _legend_above(ax_pair, ncol=4)
    if ax_obs is not None:
        finite = np.isfinite(m.min_dim)
        if finite.any():
            plot.add("obs", *ax_obs.plot(t, m.min_dim, color="k", lw=0.9, label="min$_{i,m}\\,d_{im}$"))
            plot.add("clearance", *ax_obs.plot(t, m.min_clearance, color="0.45", lw=0.5,
                                               label="clearance $d_{im} + r_{UAV}$"))
            plot.add("obs_min", *_annotate_min(ax_obs, t, np.where(finite, m.min_dim, np.inf), ".3f", " m",
                                                            label_height=0.5))
            lo = min(-0.1, float(np.min(m.min_dim[finite])) - 0.1)
            ax_obs.set_ylim(lo, min(obs_ylim_top, float(np.max(m.min_clearance[finite])) * 1.05))
        else:
            plot.add("obs", ax_obs.text(0.5, 0.5, "no obstacles in this scenario", transform=ax_obs.transAxes,
                                        ha="center", va="center", fontsize=7))
        plot.add("obs_threshold", ax_obs.axhline(0.0, color=_THRESHOLD_COLOR, ls="--", lw=0.9,
                                                 label="threshold $d_{im} = 0$"))
        ev = mark_events(ax_obs, s, m, names=ax_pair is None, contact=contact)
        plot.add("windows", *ev["windows"])
        plot.add("switches", *ev["switches"])
        ax_obs.set_ylabel("$\\min\\, d_{im}$ [m]")
        _time_axis(ax_obs, m)
        if legend:
            handles, labels = ax_obs.get_legend_handles_labels()
            keep = [k for k, lab in enumerate(labels)  # the marks are already in the upper legend
                    if not lab.startswith(("obstacle contact", "phase switch"))]
            _legend_above(ax_obs, ncol=3, handles=[handles[k] for k in keep],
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
    fig, ax = _new(ax, style.SINGLE_COLUMN_IN, 1.9)
    plot = Plot(fig, [ax])
    plot.add("eps_f", *ax.plot(m.t, m.eps_f, color="k", lw=0.9, label="$\\varepsilon_f$"))
    n_edges = np.array([len(ph.edges) for ph in s.phases], float)[np.asarray(res.phase, int)]
    plot.add("tolerance", *ax.plot(m.t, FORMATION_TOL_PER_EDGE_M * n_edges, color=_THRESHOLD_COLOR, ls=":",
                                   lw=0.9, label=f"C8 end tolerance {FORMATION_TOL_PER_EDGE_M:g} m × |E|"))
    return _finish_time_plot(plot, ax, s, m, m.eps_f, "$\\varepsilon_f$ [m]", contact=contact, log=log,
                             legend=(lambda a: _legend_above(a, ncol=4)) if legend else None)


def velocity_error(s: Scenario, res: SimResult, m: RunMetrics, ax=None, *, log: bool = True,
                   legend: bool = True,
                   contact: float | None = None) -> Plot:
    """`fig:velocity_tracking_error`: eps_v^i(t) = ||v_i - v*|| of every UAV (one line each, UAV colours).

    Log axis by default (eps_v starts at |v*| and ends orders of magnitude lower); the dotted line
    is C9's end tolerance 0.05 m/s.
    """
    del res
    fig, ax = _new(ax, style.SINGLE_COLUMN_IN, 1.9)
    plot = Plot(fig, [ax])
    for i in range(m.eps_v.shape[1]):
        plot.add("uav_lines", *ax.plot(m.t, m.eps_v[:, i], color=style.uav_color(i), lw=0.7,
                                       label=f"UAV {i + 1}"))
    plot.add("tolerance", ax.axhline(VELOCITY_TOL_MPS, color=_THRESHOLD_COLOR, ls=":", lw=0.9,
                                     label=f"C9 tolerance {VELOCITY_TOL_MPS:g} m/s"))
    return _finish_time_plot(plot, ax, s, m, m.eps_v, "$\\varepsilon_v^i$ [m/s]", contact=contact, log=log,
                             legend=_legend_right if legend else None)


def _finish_time_plot(plot: Plot, ax, s: Scenario, m: RunMetrics, values, ylabel: str, *, contact, log: bool,
                      legend) -> Plot:
    """Shared tail of the error-over-time figures: contact windows, switches, log axis, labels, legend."""
    ev = mark_events(ax, s, m, contact=contact)
    plot.add("windows", *ev["windows"])
    plot.add("switches", *ev["switches"])
    if log:
        _log_axis(ax, values, floor=1e-4)
    ax.set_ylabel(ylabel)
    _time_axis(ax, m)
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
        axes[0, c].set_title(_case_title(s), fontsize=7, pad=12)
        if c:
            axes[0, c].set_ylabel("")
            axes[1, c].set_ylabel("")
    handles, labels = _unique_handles(axes.ravel())
    plot.add("legend", fig.legend(handles, labels, loc="upper center", ncol=math.ceil(len(handles) / 2),
                                  frameon=False, bbox_to_anchor=(0.5, 1.0)))
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.36 / fig.get_figheight()), h_pad=0.6, w_pad=1.0)
    return plot


def _unique_handles(axes):
    seen, handles, labels = set(), [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in seen and not lab.startswith("_"):
                seen.add(lab)
                handles.append(h)
                labels.append(lab)
    return handles, labels


def _stacked(fn, cases, row_height: float, legend: str, fig=None) -> Plot:
    if fig is None:
        style.apply_style()
        fig = plt.figure(figsize=(style.DOUBLE_COLUMN_IN, row_height * len(cases) + 0.3))
    axes = fig.subplots(len(cases), 1, squeeze=False)[:, 0]
    plot = Plot(fig, list(axes))
    for ax, (s, res, m) in zip(axes, cases, strict=True):
        plot.merge(fn(s, res, m, ax=ax, legend=legend == "each"))
        ax.set_title(_case_title(s), loc="left", fontsize=7, pad=2)
    if legend == "right":
        for ax in axes:
            _legend_right(ax)
    elif legend == "top":
        handles, labels = _unique_handles(axes)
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


# --------------------------------------------------------------------------------------------------
# Hardware-like scenario: fig:formation_error_real, fig:formation_traj_real, fig:formation_scenario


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
    _legend_right(ax_f, fontsize=6)
    _legend_right(ax_v, fontsize=6)
    fig.tight_layout(h_pad=0.5)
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
    handles = _traj_handles(s.n_agents, obstacles=bool(s.obstacles_array().size))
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


# --------------------------------------------------------------------------------------------------
# Crossing ablation (docs/scenarios.md#crossing, claim C12)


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
    _legend_right(ax_d, fontsize=6)
    _legend_right(ax_n, fontsize=6)
    plot.add("title", ax_d.set_title(crossing_finding(runs), fontsize=7, loc="left"))
    fig.tight_layout(h_pad=0.5)
    return plot


# --------------------------------------------------------------------------------------------------
# Animation


def _write_movie(fig, draw, frames, path: Path, writer, dpi: float) -> Path:
    """Draw ``frames`` through ``writer`` into a temporary file, then rename it to ``path``.

    One canvas draw per frame (``writer.grab_frame``); FuncAnimation would draw each frame two
    or three times.
    """
    with atomic_path(path) as tmp, plt.rc_context({"savefig.bbox": None}), writer.saving(fig, str(tmp), dpi):
        for k in frames:  # fixed frame size
            draw(int(k))
            writer.grab_frame()
    return path


def animate(s: Scenario, res: SimResult, out_path: str | Path, *, fps: int = 12, max_frames: int = 150,
            window_m: float = 26.0, dpi: float = 100, body_scale: float = 0.5) -> list[Path]:
    """Top-view animation of a run: GIF (PillowWriter), plus MP4 when ffmpeg is available.

    At most ``max_frames`` evenly spaced steps are drawn at ``fps`` frames per second. A run wider
    than ``window_m`` [m] is followed by a camera window of that width centred ahead of the UAVs.

    Returns
    -------
    list of Path
        The files written (``out_path`` with suffix ``.gif``, and ``.mp4`` if written).
    """
    from matplotlib import animation

    out = Path(out_path).with_suffix(".gif")
    out.parent.mkdir(parents=True, exist_ok=True)
    K = res.t.size - 1
    frames = np.unique(np.linspace(0, K, min(max_frames, K + 1)).round().astype(int))
    lo, hi = _view_limits(s, res)
    width = min(window_m, float(hi[0] - lo[0]))
    height = float(hi[1] - lo[1])
    style.apply_style()
    ax_w = 5.4  # axes size [in] fixed by the equal aspect; fixed margins keep labels and title inside
    ax_h = ax_w * height / width
    left, right, bottom, top = 0.5, 0.1, 0.42, 0.25
    fig, ax = plt.subplots(figsize=(ax_w + left + right, ax_h + bottom + top))
    fig.subplots_adjust(left=left / fig.get_figwidth(), right=1 - right / fig.get_figwidth(),
                        bottom=bottom / fig.get_figheight(), top=1 - top / fig.get_figheight())
    plot = Plot(fig, [ax])
    _draw_obstacles(ax, s, plot)
    p = res.x[..., :2]
    a, b = np.asarray(s.nmpc.theta[:2], float) * body_scale
    trails = [ax.plot([], [], color=style.uav_color(i), lw=0.8, zorder=3)[0] for i in range(s.n_agents)]
    bodies = []
    for i in range(s.n_agents):
        e = Ellipse(tuple(p[0, i]), 2 * a, 2 * b, fc=style.uav_color(i), ec="k", lw=0.5, zorder=5)
        ax.add_patch(e)
        bodies.append(e)
    n_lines = max(len(ph.polylines) for ph in s.phases)
    shapes = [ax.plot([], [], color=style.SHAPE_COLOR, lw=3.0, zorder=4, solid_capstyle="round")[0]
              for _ in range(n_lines)]
    ax.set_aspect("equal")
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel("$x$ [m]")
    ax.set_ylabel("$y$ [m]")
    title = ax.set_title("")

    def draw(k):
        for i in range(s.n_agents):
            trails[i].set_data(p[: k + 1, i, 0], p[: k + 1, i, 1])
            bodies[i].set_center(tuple(p[k, i]))
        ph = s.phases[int(res.phase[k])]
        for j, line in enumerate(shapes):
            if j < len(ph.polylines):
                pts = p[k, np.asarray(ph.polylines[j]) - 1]
                line.set_data(pts[:, 0], pts[:, 1])
            else:
                line.set_data([], [])
        cx = float(p[k, :, 0].mean())
        x0 = min(max(cx - 0.4 * width, lo[0]), hi[0] - width)
        ax.set_xlim(x0, x0 + width)
        title.set_text(f"{s.name}   t = {res.t[k]:5.1f} s   phase {ph.name}")

    try:
        written = [_write_movie(fig, draw, frames, out, animation.PillowWriter(fps=fps), dpi)]
        if animation.FFMpegWriter.isAvailable():
            mp4 = animation.FFMpegWriter(fps=fps)
            written.append(_write_movie(fig, draw, frames, out.with_suffix(".mp4"), mp4, dpi))
    finally:
        plt.close(fig)
    return written
