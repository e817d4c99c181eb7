"""`fig:Topology`: the directed communication graphs of the formations, drawn at their offsets."""

from __future__ import annotations

import math
from collections.abc import Iterable

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import FancyArrowPatch

from repro.core.scenario import Phase, Scenario
from repro.core.topology import Digraph
from repro.plotting import style  # noqa: I001  (forces the Agg backend before pyplot)
from repro.plotting.plot import Plot

__all__ = ["draw_topology", "topology"]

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
