"""Formation shapes and their graphs: slot offsets (ring, grid, wedge, the letters M, A, S) and a directed graph
that satisfies Theorem 3.1.

- :func:`formation_shape` (ring, grid, wedge, the letters M, A, S of docs/scenarios.md#topologies);
- :func:`formation_graph` (root broadcast plus the shape's stroke chain by default, in-degree <= 3), checked with
  :func:`repro.core.theory.check` and refused with a :class:`~repro.errors.GraphError` naming the failed
  hypothesis of Theorem 3.1;
- :func:`assign_slots`, the start-to-slot assignment of least total distance.

Numerical core: numpy and scipy; no files, no prints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import pdist

from repro.core import convergence, theory
from repro.core.topology import Digraph
from repro.errors import ConfigError, GraphError
from repro.experiments.placement import check_count, check_positive

__all__ = ["SHAPES", "TOPOLOGIES", "Formation", "formation_shape", "formation_graph", "assign_slots"]

SHAPES = ("ring", "grid", "wedge", "M", "A", "S")
"""Formation kinds of :func:`formation_shape`; the letters exist for n = 9 only."""
TOPOLOGIES = ("broadcast_chain", "star", "chain")
"""Graph constructions of :func:`formation_graph`: root broadcast + stroke chain, root broadcast only,
stroke chain only."""

WEDGE_HALF_ANGLE = math.radians(45.0)
"""Half-angle of the wedge's arms from the flight axis: the two arms' first UAVs are
2 sin(45 deg) = 1.41 spacings apart, so the spacing along an arm is the minimum distance."""

# docs/scenarios.md#topologies letters, UAVs 1..9 (0-based rows here), root UAV 5; stroke edges (src, dst) 1-based,
# without the
# root broadcast (which formation_graph adds); polylines for drawing.
_LETTERS = {
    "M": ([(-2.5, 2.25), (2.5, 2.25), (-1.25, 1.125), (1.25, 1.125), (0, 0), (2.5, 0), (-2.5, 0),
           (-2.5, -2.25), (2.5, -2.25)],
          [(5, 3), (3, 1), (1, 7), (7, 8), (5, 4), (4, 2), (2, 6), (6, 9)],
          [(8, 7, 1, 3, 5, 4, 2, 6, 9)]),
    "A": ([(-0.6, 2.6666667), (0.6, 2.6666667), (-1.0666667, 1.3333333), (1.0666667, 1.3333333), (0, 0),
           (1.5333333, 0), (-1.5333333, 0), (-2.0, -1.3333333), (2.0, -1.3333333)],
          [(5, 7), (7, 3), (3, 1), (7, 8), (5, 6), (6, 4), (4, 2), (6, 9), (1, 2), (2, 1)],
          [(8, 7, 3, 1, 2, 4, 6, 9), (7, 5, 6)]),
    "S": ([(-1.1907849, 1.65), (0, 2.2), (-1.1907849, 0.55), (1.1907849, 1.65), (0, 0), (1.1907849, -0.55),
           (-1.1907849, -1.65), (0, -2.2), (1.1907849, -1.65)],
          [(5, 3), (3, 1), (1, 2), (2, 4), (5, 6), (6, 9), (9, 8), (8, 7)],
          [(4, 2, 1, 3, 5, 6, 9, 8, 7)]),
}


# --------------------------------------------------------------------------------------------------
# Formation shapes and graphs


@dataclass(frozen=True)
class Formation:
    """A formation shape: slot offsets, the root slot and the stroke chain the graph follows.

    Attributes
    ----------
    kind : str
    offsets : ndarray, shape (n, 3)
        Slot offsets relative to the root slot [m] (z = 0: the horizontal plane, docs/scenarios.md#plane).
    root : int
        0-based root slot (offset 0).
    links : tuple of (int, int)
        0-based ``(src, dst)`` slot pairs of the stroke chain (dst listens to src), without the root
        broadcast.
    polylines : tuple of tuple of int
        0-based slots along the drawn strokes.
    """

    kind: str
    offsets: np.ndarray
    root: int
    links: tuple[tuple[int, int], ...]
    polylines: tuple[tuple[int, ...], ...]

    @property
    def n(self) -> int:
        return int(self.offsets.shape[0])


def _ring(n: int, s: float) -> Formation:
    m = n - 1
    xy = [(0.0, 0.0)]
    if m:
        r = s if m <= 6 else s / (2.0 * math.sin(math.pi / m))  # chord 2 r sin(pi/m) >= r for m <= 6
        for k in range(m):
            # anticlockwise from +y (docs/scenarios.md#topologies: vertex on +y)
            a = math.pi / 2 + 2.0 * math.pi * k / m
            xy.append((r * math.cos(a), r * math.sin(a)))
    # each ring slot listens to its clockwise neighbour: information runs anticlockwise (the hexagon ring of
    # docs/scenarios.md#topologies)
    links = tuple((k - 1, k) for k in range(2, m + 1)) + (((m, 1),) if m >= 2 else ())
    poly = (tuple(range(1, m + 1)) + (1,),) if m >= 2 else ()
    return Formation("ring", _xyz(xy), 0, links, poly)


def _grid(n: int, s: float) -> Formation:
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    xy = []
    for r in range(rows):
        count = min(cols, n - r * cols)
        shift = (cols - count) / 2.0  # a short last row is centred
        xy += [(-r * s, (c + shift - (cols - 1) / 2.0) * s) for c in range(count)]
    xy = np.asarray(xy)
    xy[:, 0] -= xy[:, 0].mean()
    root = int(np.argmin(np.sum(xy * xy, axis=1)))
    # breadth-first tree from the root over nearest grid neighbours (a centred short row sits 1.12 s away)
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    adjacent = (d > 0) & (d <= 1.5 * s)
    parent = {root: -1}
    frontier = [root]
    while frontier:
        nxt = []
        for a in frontier:
            for b in np.flatnonzero(adjacent[a]):
                if int(b) not in parent:
                    parent[int(b)] = a
                    nxt.append(int(b))
        frontier = sorted(nxt)
    links = tuple(sorted((p, c) for c, p in parent.items() if p >= 0))
    starts = np.cumsum([0] + [min(cols, n - r * cols) for r in range(rows)])
    poly = tuple(tuple(range(starts[r], starts[r + 1])) for r in range(rows) if starts[r + 1] - starts[r] > 1)
    return Formation("grid", _xyz(xy - xy[root]), root, links, poly)


def _wedge(n: int, s: float) -> Formation:
    xy = [(0.0, 0.0)]
    arms: dict[int, list[int]] = {1: [0], -1: [0]}
    for j in range(1, n):
        side = 1 if j % 2 else -1
        k = (j + 1) // 2
        xy.append((-k * s * math.cos(WEDGE_HALF_ANGLE), side * k * s * math.sin(WEDGE_HALF_ANGLE)))
        arms[side].append(j)
    links = tuple((arm[q - 1], arm[q]) for arm in arms.values() for q in range(1, len(arm)))
    poly = (tuple(arms[1][::-1]) + tuple(arms[-1][1:]),) if n > 1 else ()
    return Formation("wedge", _xyz(xy), 0, links, poly)


def _letter(kind: str, n: int, spacing: float | None) -> Formation:
    if n != 9:
        raise ConfigError(f"formation_shape: the letter {kind!r} exists for n = 9 UAVs (docs/scenarios.md#topologies), "
                          f"got n = {n}; use one of 'ring', 'grid', 'wedge' for other sizes")
    xy, strokes, poly = _LETTERS[kind]
    off = _xyz(xy)
    if spacing is not None:
        off *= spacing / float(pdist(off).min())
    links = tuple((a - 1, b - 1) for a, b in strokes)
    return Formation(kind, off, 4, links, tuple(tuple(u - 1 for u in line) for line in poly))


def _xyz(xy) -> np.ndarray:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return np.column_stack([xy, np.zeros(xy.shape[0])])


def formation_shape(kind: str, n: int, spacing: float | None = None) -> Formation:
    """Slot offsets of a formation of n UAVs whose closest two slots are ``spacing`` [m] apart.

    - ``"ring"``: the root at the centre, n - 1 slots on a circle starting on +y (n = 7 is the
      hexagon of docs/scenarios.md#topologies); radius ``spacing`` up to 6 ring slots, larger beyond so neighbours stay
      ``spacing`` apart;
    - ``"grid"``: rows of ``ceil(sqrt(n))`` across the flight direction, a short last row centred,
      the root nearest the centre;
    - ``"wedge"``: the root at the front tip, UAVs alternating onto two arms 45 deg off the flight
      axis (-x), ``spacing`` apart along each arm;
    - ``"M"``, ``"A"``, ``"S"`` (n = 9): the docs/scenarios.md#topologies letters, root UAV 5; ``spacing`` rescales
      them (default: the sizes of docs/scenarios.md#topologies).

    Parameters
    ----------
    spacing : float, optional
        Minimum slot distance [m]; default 1.5 (and the letter sizes of docs/scenarios.md#topologies).

    Raises
    ------
    ConfigError
        On an unknown kind, n < 1, a letter with n != 9, or a non-positive spacing.
    """
    n = check_count(n, "formation_shape")
    if kind not in SHAPES:
        raise ConfigError(f"formation_shape: kind expected one of {list(SHAPES)}, got {kind!r}")
    if spacing is not None:
        spacing = check_positive(spacing, "spacing", "formation_shape")
    if kind in _LETTERS:
        return _letter(kind, n, spacing)
    s = 1.5 if spacing is None else spacing
    return {"ring": _ring, "grid": _grid, "wedge": _wedge}[kind](n, s)


def _graph_edges(f: Formation, topology: str) -> list[tuple[int, int]]:
    """1-based slot edges of ``topology`` over formation ``f``."""
    links = [(a + 1, b + 1) for a, b in f.links]
    broadcast = [(f.root + 1, k + 1) for k in range(f.n) if k != f.root]
    if topology == "chain":
        return links
    if topology == "star":
        return broadcast
    return links + [e for e in broadcast if e not in set(links)]


def formation_graph(kind: str, n: int, *, gamma: float = 2.0, h: float = 0.05,
                    topology: str = "broadcast_chain") -> tuple[tuple[int, int], ...]:
    """Directed formation graph over the slots of ``formation_shape(kind, n)``, checked against Theorem 3.1.

    ``"broadcast_chain"`` (default): every slot hears the root and its predecessor along the
    shape's stroke chain (docs/scenarios.md#topologies: the root broadcast keeps the transient short and collision
    free; Delta = 2, 3 for the A); ``"star"``: the root only (Delta = 1); ``"chain"``: the strokes only.

    Parameters
    ----------
    kind, n : as :func:`formation_shape`
    gamma : float
        Damping gain [1/s]; Theorem 3.1 needs sqrt(Delta) <= gamma < 1/h.
    h : float
        Control period [s].
    topology : {"broadcast_chain", "star", "chain"}

    Returns
    -------
    tuple of (int, int)
        1-based ``(src, dst)`` slot pairs (dst receives from src).

    Raises
    ------
    GraphError
        If the graph has no directed spanning tree or violates sqrt(Delta) <= gamma < 1/h, naming the
        hypothesis that fails (a graph the theorem does not cover is refused, not repaired).
    """
    if topology not in TOPOLOGIES:
        raise ConfigError(f"formation_graph: topology expected one of {list(TOPOLOGIES)}, got {topology!r}")
    f = formation_shape(kind, n)
    edges = _graph_edges(f, topology)
    g = Digraph.from_edges(f.n, edges)
    # the hypotheses and the exact criterion only: theory.check's direct eig(Xi) is O(n^3) (minutes at n = 3000)
    delta = g.max_in_degree
    gamma_ok = gamma >= math.sqrt(delta) * (1 - theory.ENTRY_TOL)
    not_convergent = convergence.convergence_problem(g, gamma, h)
    if not (g.has_spanning_tree and gamma_ok and gamma * h < 1 and not_convergent is None):
        failed = []
        if not g.has_spanning_tree:
            failed.append(f"Assumption 3.1 (a directed spanning tree): {g.spanning_tree_problem('G')}")
        if not gamma_ok:
            failed.append(f"sqrt(Delta) <= gamma: Delta = {delta:g} needs gamma >= {math.sqrt(delta):.4g}, got "
                          f"gamma = {gamma:g}")
        if not gamma * h < 1:
            failed.append(f"gamma < 1/h: 1/h = {1 / h:g}, got gamma = {gamma:g}")
        if not failed:
            failed.append(f"convergence: {not_convergent}")
        raise GraphError(f"formation_graph({kind!r}, n={n}, topology={topology!r}): the generated graph "
                         f"fails Theorem 3.1: {'; '.join(failed)}. Try topology='star' (Delta = 1) or a "
                         f"larger gamma")
    return tuple(edges)


def assign_slots(p0, f: Formation) -> np.ndarray:
    """``slot_of_uav`` (n,): the slot of formation ``f`` each UAV flies to from start positions ``p0`` (n, 3).

    The root slot goes to the UAV nearest the start centroid (horizontally; the middle of a line);
    the other slots by a minimum-cost assignment (Hungarian) of squared horizontal distances from
    each UAV's start, relative to the root UAV, to its slot offset (docs/scenarios.md#topologies assigns the letters
    the same way).
    """
    p0 = np.asarray(p0, dtype=float)[:, :2]
    n = p0.shape[0]
    if n != f.n:
        raise ConfigError(f"assign_slots: {n} start positions for a formation of {f.n} slots")
    root_uav = int(np.argmin(np.sum((p0 - p0.mean(axis=0)) ** 2, axis=1)))
    slot_of_uav = np.empty(n, dtype=np.int64)
    slot_of_uav[root_uav] = f.root
    uavs = [i for i in range(n) if i != root_uav]
    slots = [k for k in range(n) if k != f.root]
    if uavs:
        rel = p0[uavs] - p0[root_uav]
        cost = np.sum((rel[:, None, :] - f.offsets[slots][None, :, :2]) ** 2, axis=-1)
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows, cols, strict=True):
            slot_of_uav[uavs[r]] = slots[c]
    return slot_of_uav
