"""Seeded scenario generators: start positions, cylinder fields, formation shapes and their graphs.

Every random generator takes a :class:`numpy.random.Generator` (never the global RNG), so a seed
fixes the result. :func:`random_scenario` turns a base :class:`~repro.io.config.Scenario` into config
*data* (a plain dict) for :func:`repro.io.config.scenario_from_dict`, so a generated scenario passes
the same single validator as a hand-written file.

- positions: :func:`line_positions` (a line along y with a minimum spacing) and
  :func:`box_positions` (random sequential addition in a box); both raise
  :class:`~repro.errors.ConfigError` when the request cannot be met;
- obstacles: :func:`obstacle_field`, vertical cylinders of a given density with a guaranteed free
  gap between inflated cylinders (and to the corridor walls), none before the field starts;
- formations: :func:`formation_shape` (ring, grid, wedge, the letters M, A, S of docs/scenarios.md#topologies) and
  :func:`formation_graph` (root broadcast plus the shape's stroke chain by default, in-degree <= 3),
  checked with :func:`repro.core.theory.check` and refused with a :class:`~repro.errors.GraphError`
  naming the failed hypothesis of Theorem 3.1.

Numerical core: numpy and scipy; no files, no prints.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from repro.core import preflight, theory
from repro.core.topology import Digraph
from repro.errors import ConfigError, GraphError

__all__ = [
    "SHAPES",
    "TOPOLOGIES",
    "Formation",
    "line_positions",
    "box_positions",
    "obstacle_field",
    "free_gaps",
    "formation_shape",
    "formation_graph",
    "assign_slots",
    "random_scenario",
]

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
# Start positions


def _count(n, where: str) -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ConfigError(f"{where}: expected the number of UAVs n >= 1 (an integer), got {n!r}")
    return int(n)


def _positive(x, name: str, where: str, allow_zero: bool = False) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: {name} expected a number, got {x!r}") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ConfigError(f"{where}: {name} expected a finite number {'>=' if allow_zero else '>'} 0, got "
                          f"{x!r}")
    return v


def line_positions(rng: np.random.Generator, n: int, min_spacing: float = 1.5, *, length: float | None = None,
                   x: float = 0.0, z: float = 1.5, y_center: float = 0.0, jitter: float = 0.0) -> np.ndarray:
    """n start positions on a line along y with consecutive gaps >= ``min_spacing``, uniformly at random.

    The y values are ``y_lo + u_(k) + k min_spacing`` with ``u_(k)`` sorted uniforms on
    ``[0, length - (n - 1) min_spacing]``: the uniform distribution over all admissible lines. UAV 1
    gets the largest y (as in the paper's start lines). ``jitter`` adds independent uniform offsets
    in ``[-jitter, jitter]`` to x and z, which never brings two UAVs closer than their y gap.

    Parameters
    ----------
    n : int
    min_spacing : float
        Minimum y gap [m].
    length : float, optional
        Length of the line [m]; default ``(n - 1) min_spacing`` (an evenly spaced line).
    x, z, y_center : float
        Where the line lies [m].
    jitter : float
        Half-width of the x and z jitter [m].

    Returns
    -------
    ndarray, shape (n, 3)
    """
    where = "line_positions"
    n = _count(n, where)
    s = _positive(min_spacing, "min_spacing", where)
    need = (n - 1) * s
    length = need if length is None else _positive(length, "length", where, allow_zero=True)
    slack = length - need
    if slack < -1e-9 * max(1.0, need):
        raise ConfigError(f"{where}: {n} UAVs at a minimum spacing of {s:g} m need a line of at least "
                          f"{need:g} m, got length = {length:g} m; lengthen the line or lower min_spacing")
    jitter = _positive(jitter, "jitter", where, allow_zero=True)
    u = np.sort(rng.uniform(0.0, max(slack, 0.0), n))
    y = (y_center - length / 2.0) + u + s * np.arange(n)
    p = np.column_stack([np.full(n, float(x)), y[::-1], np.full(n, float(z))])
    if jitter:
        p[:, [0, 2]] += rng.uniform(-jitter, jitter, (n, 2))
    return p


_PACKING_DENSITY = {1: 1.0, 2: math.pi / (2.0 * math.sqrt(3.0)), 3: math.pi / math.sqrt(18.0)}


def box_positions(rng: np.random.Generator, n: int, lo, hi, min_spacing: float, *,
                  max_attempts: int | None = None) -> np.ndarray:
    """n random positions in the box ``[lo, hi]`` (3,) with every pair at least ``min_spacing`` [m] apart.

    Random sequential addition: uniform candidates, each kept when it is far enough from those kept
    before. A flat box (``lo[k] == hi[k]``) places the points in a plane or on a line.

    Raises
    ------
    ConfigError
        If the box cannot hold n such points (a sphere-packing bound) or none was found after
        ``max_attempts`` candidates (default ``2000 n``).
    """
    where = "box_positions"
    n = _count(n, where)
    s = _positive(min_spacing, "min_spacing", where)
    lo, hi = np.asarray(lo, dtype=float).reshape(-1), np.asarray(hi, dtype=float).reshape(-1)
    if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ConfigError(f"{where}: lo and hi expected 3 finite numbers each, got {lo.tolist()} / "
                          f"{hi.tolist()}")
    if np.any(hi < lo):
        raise ConfigError(f"{where}: expected lo <= hi on every axis, got lo = {lo.tolist()}, hi = "
                          f"{hi.tolist()}")
    ext = hi - lo
    dims = int(np.sum(ext > 0))
    if dims == 0 and n > 1:
        raise ConfigError(f"{where}: a single point (lo == hi) cannot hold {n} UAVs {s:g} m apart")
    if dims:
        # balls of radius s/2 around the points lie in the box grown by s/2 and cannot overlap
        volume = float(np.prod(ext[ext > 0] + s))
        ball = math.pi ** (dims / 2) / math.gamma(dims / 2 + 1) * (s / 2) ** dims
        capacity = _PACKING_DENSITY[dims] * volume / ball
        if n > capacity:
            raise ConfigError(f"{where}: a box of extent {ext.tolist()} m holds at most {int(capacity)} "
                              f"points {s:g} m apart (sphere-packing bound), but {n} were asked; enlarge the "
                              f"box or lower min_spacing")
    max_attempts = 2000 * n if max_attempts is None else int(max_attempts)
    pts = np.empty((n, 3))
    m, tried = 0, 0
    while m < n and tried < max_attempts:
        for c in rng.uniform(lo, hi, (min(256, max_attempts - tried), 3)):
            tried += 1
            if m == 0 or np.min(np.sum((pts[:m] - c) ** 2, axis=1)) >= s * s:
                pts[m] = c
                m += 1
                if m == n:
                    break
    if m < n:
        raise ConfigError(f"{where}: placed only {m} of {n} UAVs {s:g} m apart in the box {lo.tolist()} .. "
                          f"{hi.tolist()} after {tried} random candidates; the box is too crowded for random "
                          "placement: enlarge it or lower min_spacing")
    return pts


# --------------------------------------------------------------------------------------------------
# Obstacle fields


def free_gaps(obstacles, inflation: float) -> np.ndarray:
    """Pairwise free gaps ``||c_a - c_b|| - (R_a + r) - (R_b + r)`` [m] of cylinders (m, 3) inflated by r."""
    obs = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    if obs.shape[0] < 2:
        return np.zeros(0)
    centre = pdist(obs[:, :2])
    r = obs[:, 2] + inflation
    ra, rb = np.triu_indices(obs.shape[0], 1)
    return centre - r[ra] - r[rb]


def obstacle_field(rng: np.random.Generator, density: float, x_range, y_range, *,
                   radius_range=(0.35, 0.5), inflation: float = 0.30, gap: float = 1.5,
                   max_attempts: int = 20000) -> np.ndarray:
    """Random vertical cylinders (x, y, R_cyl) with guaranteed free gaps (docs/scenarios.md#obstacles design rules).

    ``round(density * area)`` cylinders with radii uniform in ``radius_range`` are placed by random
    sequential addition inside the field ``x_range`` x ``y_range``. Every cylinder, inflated by
    ``inflation`` (the UAV radius r_UAV, A7), lies inside the field's x range, so the corridor
    before ``x_range[0]`` is clear, and keeps a free gap of at least ``gap`` to every other
    inflated cylinder and to the walls ``y_range``, so a UAV can pass between any two of them.

    Parameters
    ----------
    density : float
        Cylinders per square metre of the field (the paper-like hexagon field has about 0.05).
    x_range, y_range : (2,)
        The field [m]; ``y_range`` is the corridor between its walls.
    radius_range : (2,)
        Physical radii R_cyl [m].
    inflation : float
        Radius added to each cylinder for the gap rule [m].
    gap : float
        Minimum free gap [m].

    Returns
    -------
    ndarray, shape (m, 3)
        Sorted by x.

    Raises
    ------
    ConfigError
        On bad ranges, or when the field cannot hold that many cylinders with those gaps.
    """
    where = "obstacle_field"
    density = _positive(density, "density", where, allow_zero=True)
    gap = _positive(gap, "gap", where, allow_zero=True)
    inflation = _positive(inflation, "inflation", where, allow_zero=True)
    (x0, x1), (y0, y1), (r0, r1) = (tuple(float(v) for v in np.asarray(a, dtype=float).reshape(2))
                                    for a in (x_range, y_range, radius_range))
    if not (x0 < x1 and y0 < y1 and 0 < r0 <= r1):
        raise ConfigError(f"{where}: expected x_range, y_range increasing and 0 < radius_range[0] <= [1], "
                          f"got {[x0, x1]}, {[y0, y1]}, {[r0, r1]}")
    count = int(round(density * (x1 - x0) * (y1 - y0)))
    ro_max = r1 + inflation
    if count and (x1 - x0 < 2 * ro_max or y1 - y0 < 2 * (ro_max + gap)):
        raise ConfigError(f"{where}: the field {[x0, x1]} x {[y0, y1]} is too small for one inflated "
                          f"cylinder of radius {ro_max:g} m with a {gap:g} m gap to the walls")
    placed: list[tuple[float, float, float]] = []
    tried = 0
    while len(placed) < count and tried < max_attempts:
        tried += 1
        r = rng.uniform(r0, r1)
        ro = r + inflation
        c = np.array([rng.uniform(x0 + ro, x1 - ro), rng.uniform(y0 + ro + gap, y1 - ro - gap)])
        if all(math.hypot(c[0] - px, c[1] - py) - ro - (pr + inflation) >= gap for px, py, pr in placed):
            placed.append((float(c[0]), float(c[1]), float(r)))
    if len(placed) < count:
        raise ConfigError(f"{where}: placed only {len(placed)} of {count} cylinders (density {density:g} per "
                          f"m^2) with free gaps >= {gap:g} m after {tried} attempts; lower the density or "
                          f"the gap")
    out = np.array(sorted(placed), dtype=float).reshape(-1, 3)
    return out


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
        raise ConfigError(f"formation_shape: the letter {kind!r} exists for n = 9 UAVs (docs/scenarios.md#topologies), got n = "
                          f"{n}; use one of 'ring', 'grid', 'wedge' for other sizes")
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
    n = _count(n, "formation_shape")
    if kind not in SHAPES:
        raise ConfigError(f"formation_shape: kind expected one of {list(SHAPES)}, got {kind!r}")
    if spacing is not None:
        spacing = _positive(spacing, "spacing", "formation_shape")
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
    not_convergent = theory.convergence_problem(g, gamma, h)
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


# --------------------------------------------------------------------------------------------------
# Whole scenarios


def _settings(value, default_kind: str | None, where: str) -> dict | None:
    if value is None or value is False:
        return None
    if isinstance(value, str):
        return {"kind": value}
    if isinstance(value, dict):
        out = dict(value)
        if default_kind is not None:
            out.setdefault("kind", default_kind)
        return out
    raise ConfigError(f"{where}: expected a kind name or a table of settings, got {value!r}")


def _call(fn, rng, settings: dict, where: str, **fixed):
    try:
        return fn(rng, **fixed, **settings)
    except TypeError as exc:  # an unknown or missing setting in the generator table
        raise ConfigError(f"{where}: {exc}") from None


def _min_scaled_distance(p: np.ndarray, theta: np.ndarray) -> float:
    """min_ij ||Theta^-1 (p_i - p_j)|| by a KD-tree (pdist's n^2 / 2 distances would not fit for large n)."""
    if p.shape[0] < 2:
        return math.inf
    q = p / theta
    return float(cKDTree(q).query(q, k=2)[0][:, 1].min())


def random_scenario(base, rng: np.random.Generator, *, n: int | None = None, positions=None, obstacles=None,
                    formation=None, fit_box: bool = True) -> dict:
    """Config data (a plain dict) of a randomised variant of ``base``; feed it to ``scenario_from_dict``.

    Parameters
    ----------
    base : repro.io.config.Scenario
        What is not generated comes from here (model, law, NMPC, solver, faults, v*, bounds).
    rng : numpy.random.Generator
    n : int, optional
        Number of UAVs (default ``base.n_agents``); a different n needs generated positions and a
        formation (defaults ``"line"`` and ``"ring"``).
    positions : str or dict, optional
        ``"line"`` / ``{kind = "line", min_spacing, length, x, z, y_center, jitter}`` (defaults:
        1.5 m, ``1.25 (n - 1) min_spacing``, and the base line's mean x, z), ``{kind = "box",
        lo, hi, min_spacing}``, or ``{kind = "formed", x, y, z, jitter}`` (the formation's slots
        with the root at (x, y, z), each moved by a uniform horizontal jitter); None keeps the
        base start positions.
    obstacles : dict or False, optional
        ``{density, x_range, y_range, radius_range, gap}`` for :func:`obstacle_field` (y_range
        defaults to the position box, the inflation to ``scenario.r_uav``); False removes every
        cylinder; None keeps the base's.
    formation : str or dict, optional
        ``"ring"`` or ``{kind, spacing, topology}``: one phase with :func:`formation_shape`,
        :func:`formation_graph` (gamma, h from ``base``) and :func:`assign_slots`; None keeps the
        base phases.
    fit_box : bool
        Grow (never shrink) the position box to hold the start, the formation and the distance
        flown: ``p_max.x >= x_start + |v*| T_end + 6`` (the docs/scenarios.md#timeline rule).

    Raises
    ------
    ConfigError
        When a generator cannot meet its request, or the generated start or formation is already
        in collision (``||Theta^-1 (p_i - p_j)|| <= 1``, or a start inside an inflated cylinder).
    GraphError
        When the generated graph fails Theorem 3.1.
    """
    where = "random_scenario"
    data = json.loads(json.dumps(base.to_dict()))  # a deep copy of plain data
    info = data["scenario"]
    n_new = base.n_agents if n is None else _count(n, f"{where}: n")
    # refuse an impossible size before generating n positions and a graph (n = 1e6 would hang here)
    preflight.require_feasible_size(dataclasses.replace(base, scenario=dataclasses.replace(base.scenario,
                                                                                            n_agents=n_new)))
    theta = np.asarray(base.nmpc.theta, dtype=float)
    pos = _settings(positions, "line", f"{where}: positions")
    form = _settings(formation, None, f"{where}: formation")
    if n_new != base.n_agents:
        pos = pos or {"kind": "line"}
        form = form or {"kind": "ring"}
    notes = []

    formed = None
    if pos is not None and pos.get("kind") == "formed":
        if form is None:
            raise ConfigError(f"{where}: positions.kind = 'formed' starts the UAVs in their formation slots, "
                              "so it needs a formation (formation = {kind = ...})")
        formed, pos = dict(pos), None
        formed.pop("kind")
    if pos is not None:
        pos = dict(pos)
        kind = pos.pop("kind")
        if kind == "line":
            p_base = np.asarray(base.scenario.initial_positions, dtype=float)
            pos.setdefault("min_spacing", 1.5)
            pos.setdefault("length", 1.25 * (n_new - 1) * float(pos["min_spacing"]))
            pos.setdefault("x", float(p_base[:, 0].mean()))
            pos.setdefault("z", float(p_base[:, 2].mean()))
            p0 = _call(line_positions, rng, pos, f"{where}: positions (line)", n=n_new)
        elif kind == "box":
            p0 = _call(box_positions, rng, pos, f"{where}: positions (box)", n=n_new)
        else:
            raise ConfigError(f"{where}: positions.kind expected 'line' or 'box', got {kind!r}")
        info["initial_positions"] = p0.tolist()
        info["n_agents"] = n_new
        notes.append(f"{kind} start")

    if form is not None:
        form = dict(form)
        kind = form.pop("kind", "ring")
        topology = form.pop("topology", "broadcast_chain")
        spacing = form.pop("spacing", None)
        if form:
            raise ConfigError(f"{where}: formation: unknown settings {sorted(form)}; allowed: kind, spacing, "
                              f"topology")
        f = formation_shape(kind, n_new, spacing)
        edges = formation_graph(kind, n_new, gamma=base.law.gamma, h=base.nmpc.h, topology=topology)
        d_form = _min_scaled_distance(f.offsets, theta)
        if d_form <= 1.0:
            raise ConfigError(f"{where}: the {kind} formation is in collision when formed: min ||Theta^-1 "
                              f"delta*_ij|| = {d_form:.3g} <= 1 with nmpc.theta = {theta.tolist()}; raise "
                              f"spacing")
        if formed is not None:
            jitter = _positive(formed.pop("jitter", 0.0), "jitter", f"{where}: positions (formed)",
                               allow_zero=True)
            anchor = np.array([float(formed.pop(k, d)) for k, d in (("x", 0.0), ("y", 0.0), ("z", 1.5))])
            if formed:
                raise ConfigError(f"{where}: positions (formed): unknown settings {sorted(formed)}; allowed: "
                                  f"x, y, z, jitter")
            p_formed = anchor + f.offsets - f.offsets[f.root]
            p_formed[:, :2] += rng.uniform(-jitter, jitter, (n_new, 2))
            info["initial_positions"] = p_formed.tolist()
            info["n_agents"] = n_new
            notes.append("formed start")
    p0 = np.asarray(info["initial_positions"], dtype=float)
    if _min_scaled_distance(p0, theta) <= 1.0:
        raise ConfigError(f"{where}: the start positions are already in collision: min ||Theta^-1 (p_i - "
                          f"p_j)|| = {_min_scaled_distance(p0, theta):.3g} <= 1; raise min_spacing (or lower "
                          f"the jitter)")
    if p0.shape[0] != n_new:
        raise ConfigError(f"{where}: {p0.shape[0]} start positions for n = {n_new} UAVs; generate positions "
                          f"too")

    if form is not None:
        # a formed start is already in slot order; otherwise assign the slots from the start positions
        slot = np.arange(n_new) if formed is not None else assign_slots(p0, f)
        uav_of_slot = np.argsort(slot)
        offsets = f.offsets[slot] - f.offsets[f.root]
        data["phases"] = [{
            "name": kind,
            "t_start": 0.0,
            "offsets": offsets.tolist(),
            "edges": [[int(uav_of_slot[a - 1]) + 1, int(uav_of_slot[b - 1]) + 1] for a, b in edges],
            "polylines": [[int(uav_of_slot[k]) + 1 for k in line] for line in f.polylines],
        }]
        info["snapshot_times"] = [t for t in info["snapshot_times"] if t <= base.sim.duration]
        notes.append(f"{kind} formation ({topology})")

    if fit_box:
        lo, hi = np.asarray(info["p_min"], dtype=float), np.asarray(info["p_max"], dtype=float)
        extent = np.max([np.abs(np.asarray(ph["offsets"], dtype=float)).max(axis=0) for ph in data["phases"]],
                        axis=0)
        root_like = p0.mean(axis=0)
        v = np.asarray(info["v_star"], dtype=float)
        travel = v * base.sim.duration
        need_lo = np.minimum(p0.min(axis=0), root_like + np.minimum(travel, 0) - extent) - 1.0
        need_hi = np.maximum(p0.max(axis=0), root_like + np.maximum(travel, 0) + extent) + 1.0
        need_hi[0] = max(need_hi[0], root_like[0] + abs(v[0]) * base.sim.duration + 6.0)
        lo[:2], hi[:2] = np.minimum(lo[:2], need_lo[:2]), np.maximum(hi[:2], need_hi[:2])
        info["p_min"], info["p_max"] = lo.tolist(), hi.tolist()

    obs_settings = obstacles
    if obs_settings is False:
        info["obstacles"] = []
        notes.append("no obstacles")
    elif obs_settings is not None:
        if not isinstance(obs_settings, dict):
            raise ConfigError(f"{where}: obstacles expected a table of obstacle_field settings or false, got "
                              f"{obs_settings!r}")
        o = dict(obs_settings)
        o.setdefault("y_range", [info["p_min"][1], info["p_max"][1]])
        o.setdefault("inflation", float(base.scenario.r_uav))
        field = _call(obstacle_field, rng, o, f"{where}: obstacles")
        info["obstacles"] = field.tolist()
        notes.append(f"{field.shape[0]} random cylinders")
    obs = np.asarray(info["obstacles"], dtype=float).reshape(-1, 3)
    if obs.size:
        d = (np.linalg.norm(p0[:, None, :2] - obs[None, :, :2], axis=-1) - obs[None, :, 2]
             - float(info["r_uav"]))
        if d.min() <= 0:
            i, m = np.unravel_index(int(np.argmin(d)), d.shape)
            raise ConfigError(f"{where}: UAV {i + 1} starts inside inflated cylinder {m + 1} "
                              f"({obs[m].tolist()}); start the obstacle field further ahead")
    if notes:
        info["description"] = (info.get("description", "") + " [generated: " + ", ".join(notes) + "]").strip()
    return data
