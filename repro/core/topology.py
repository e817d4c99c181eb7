"""Communication digraphs: edge lists -> adjacency, Laplacian, in-degrees, spanning-tree roots (docs/model.md#graph).

Convention (paper §II-B, docs/model.md#graph): an edge ``(src, dst)`` with 1-based ids means "dst receives
from src", so ``a[dst-1, src-1] = w``. Row ``i`` of the adjacency lists what UAV ``i`` hears:
``N_i = {j : a_ij > 0}`` (E3), ``d_i = sum_j a_ij`` is its weighted in-degree and
``Delta = max_i d_i``. Self-loops are rejected: the paper's ``L = D - A`` needs ``a_ii = 0`` (E4).

A spanning tree exists iff some root reaches every node along src -> dst edges, iff the
condensation of the graph has exactly one source strongly connected component; the roots are
the nodes of that component.

Numerical core: imports only numpy and scipy (networkx is a test-only oracle).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from repro.errors import GraphError, ShapeError

__all__ = [
    "Digraph",
    "parse_edges",
    "as_adjacency",
    "strongly_connected_components",
    "source_components",
]

_EDGE_RE = re.compile(r"^\s*(\d+)\s*>\s*(\d+)\s*$")


def parse_edges(text: str) -> list[tuple[int, int]]:
    """Parse ``"4>1,4>2,2>1"`` into ``[(4, 1), (4, 2), (2, 1)]`` ((src, dst), 1-based).

    Whitespace around ids and commas is ignored; an empty string gives no edges.

    Raises
    ------
    GraphError
        On an item that is not ``SRC>DST`` with positive integer ids.
    """
    if not isinstance(text, str):
        raise GraphError(f"edges: expected a string like '4>1,4>2', got {text!r}")
    if not text.strip():
        return []
    edges = []
    for k, item in enumerate(text.split(",")):
        match = _EDGE_RE.match(item)
        if match is None:
            raise GraphError(
                f"edges: item {k + 1} {item.strip()!r} is not SRC>DST with integer UAV ids "
                f"(example: '4>1,4>2,2>1' means 1 and 2 hear 4, and 1 hears 2)"
            )
        edges.append((int(match.group(1)), int(match.group(2))))
    return edges


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr.flags.writeable = False
    return arr


def strongly_connected_components(adjacency) -> list[np.ndarray]:
    """Strongly connected components of the digraph of ``adjacency`` (0-based node arrays).

    Parameters
    ----------
    adjacency : array_like, shape (n, n)
        ``a[i, j] > 0`` when i receives from j (the SCCs do not depend on the direction).

    Returns
    -------
    list of ndarray of int
        Each component's sorted node indices; components ordered by their smallest node.
    """
    a = np.asarray(adjacency, dtype=float)
    _, labels = connected_components(csr_matrix(a > 0), directed=True, connection="strong")
    comps = [np.flatnonzero(labels == c) for c in np.unique(labels)]
    return sorted(comps, key=lambda c: int(c[0]))


def source_components(adjacency) -> list[np.ndarray]:
    """Source SCCs of the condensation: components that receive nothing from outside themselves.

    Parameters
    ----------
    adjacency : array_like, shape (n, n)
        ``a[i, j] > 0`` when i receives from j.

    Returns
    -------
    list of ndarray of int
        0-based node arrays, ordered by smallest node. A spanning tree exists iff there is exactly one.
    """
    a = np.asarray(adjacency, dtype=float) > 0
    sources = []
    for comp in strongly_connected_components(a):
        outside = np.ones(a.shape[0], dtype=bool)
        outside[comp] = False
        if not a[np.ix_(comp, outside)].any():
            sources.append(comp)
    return sources


def _reachable_from(a: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Boolean mask of nodes reachable from ``start`` along src -> dst (a[dst, src] > 0)."""
    seen = np.zeros(a.shape[0], dtype=bool)
    seen[start] = True
    frontier = seen.copy()
    while frontier.any():
        # dst is reached when it hears some frontier node: a[dst, frontier] > 0
        new = a[:, frontier].any(axis=1) & ~seen
        seen |= new
        frontier = new
    return seen


def _fmt_ids(nodes) -> str:
    return "{" + ", ".join(str(int(i) + 1) for i in nodes) + "}"


@dataclass(frozen=True)
class Digraph:
    """A weighted communication digraph on UAVs ``1..n`` (docs/model.md#graph).

    Build with :meth:`from_edges` (validated) or :meth:`from_adjacency`. Array properties are
    read-only and use 0-based indices.

    Attributes
    ----------
    n : int
        Number of nodes (UAVs).
    edges : tuple of (int, int)
        1-based ``(src, dst)`` pairs: dst receives from src.
    weights : tuple of float
        ``a[dst-1, src-1]`` of each edge (positive).
    """

    n: int
    edges: tuple[tuple[int, int], ...]
    weights: tuple[float, ...]

    @classmethod
    def from_edges(cls, n: int, edges, weights=None) -> Digraph:
        """Validated digraph from 1-based ``(src, dst)`` edges.

        Parameters
        ----------
        n : int
            Number of UAVs, ids ``1..n``.
        edges : iterable of (int, int)
            ``(src, dst)``: dst receives from src, ``a[dst-1, src-1] = weight``.
        weights : sequence of float, optional
            Positive edge weights; unit weights by default (the scenarios of docs/scenarios.md).

        Raises
        ------
        GraphError
            On ``n < 1``, ids outside ``1..n``, duplicate edges, self-loops (E4) or non-positive weights.
        """
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise GraphError(f"graph: expected the number of UAVs n >= 1 (an integer), got {n!r}")
        n = int(n)
        pairs = []
        for k, e in enumerate(edges):
            try:
                src, dst = (int(x) for x in e)
                if any(float(x) != int(x) for x in e):
                    raise ValueError
            except (TypeError, ValueError):
                raise GraphError(
                    f"graph: edge #{k + 1} {e!r} is not a (src, dst) pair of integer ids"
                ) from None
            for role, uid in (("src", src), ("dst", dst)):
                if not 1 <= uid <= n:
                    raise GraphError(
                        f"graph: edge ({src}, {dst}): {role} UAV {uid} does not exist; ids are 1..{n}"
                    )
            if src == dst:
                raise GraphError(
                    f"graph: edge ({src}, {dst}) is a self-loop; a_ii is forced to 0 (erratum E4, docs/errata.md#e4: L = D - A "
                    f"needs a_ii = 0 for L1 = 0, and a self-loop carries no information); remove the self-loop"
                )
            pairs.append((src, dst))
        seen: dict[tuple[int, int], int] = {}
        for k, e in enumerate(pairs):
            if e in seen:
                raise GraphError(
                    f"graph: edge {e} appears twice (edges #{seen[e] + 1} and #{k + 1}); give each (src, dst) "
                    f"once and use a weight for a stronger link"
                )
            seen[e] = k
        if weights is None:
            w = (1.0,) * len(pairs)
        else:
            w = tuple(float(x) for x in np.asarray(weights, dtype=float).ravel())
            if len(w) != len(pairs):
                raise GraphError(f"graph: expected one weight per edge ({len(pairs)}), got {len(w)}")
            for e, x in zip(pairs, w, strict=True):
                if not (np.isfinite(x) and x > 0):
                    raise GraphError(f"graph: edge {e} has weight {x!r}; expected a finite weight > 0")
        return cls(n=n, edges=tuple(pairs), weights=w)

    @classmethod
    def from_adjacency(cls, adjacency) -> Digraph:
        """Digraph of a nonnegative ``(n, n)`` adjacency with zero diagonal (``a[i, j]``: i hears j).

        Raises
        ------
        ShapeError
            If ``adjacency`` is not square 2-D.
        GraphError
            On negative or non-finite entries, or a nonzero diagonal (E4).
        """
        a = np.asarray(adjacency, dtype=float)
        if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] < 1:
            raise ShapeError(f"adjacency: expected a square (n, n) array with n >= 1, got shape {a.shape}")
        if not np.all(np.isfinite(a)) or np.any(a < 0):
            raise GraphError("adjacency: expected finite entries a_ij >= 0")
        if np.any(np.diag(a) != 0):
            i = int(np.flatnonzero(np.diag(a))[0])
            raise GraphError(
                f"adjacency: a[{i}, {i}] = {a[i, i]!r} is a self-loop on UAV {i + 1}; a_ii is forced to 0 "
                f"(erratum E4, docs/errata.md#e4); remove the self-loop"
            )
        dst, src = np.nonzero(a)
        edges = [(int(s) + 1, int(d) + 1) for s, d in zip(src, dst, strict=True)]
        return cls.from_edges(a.shape[0], edges, weights=a[dst, src])

    # ------------------------------------------------------------------ matrices
    @cached_property
    def adjacency(self) -> np.ndarray:
        """(n, n) weighted adjacency, ``a[dst-1, src-1] = w`` (row i: whom UAV i hears)."""
        a = np.zeros((self.n, self.n))
        for (src, dst), w in zip(self.edges, self.weights, strict=True):
            a[dst - 1, src - 1] = w
        return _readonly(a)

    @cached_property
    def in_degrees(self) -> np.ndarray:
        """(n,) weighted in-degrees ``d_i = sum_j a_ij``."""
        return _readonly(self.adjacency.sum(axis=1))

    @cached_property
    def laplacian(self) -> np.ndarray:
        """(n, n) Laplacian ``L = D - A`` with ``D = diag(d_i)``; ``L 1 = 0``."""
        return _readonly(np.diag(self.in_degrees) - self.adjacency)

    @property
    def max_in_degree(self) -> float:
        """``Delta = max_i d_i``, the maximum weighted in-degree (Theorem 3.1)."""
        return float(self.in_degrees.max())

    def neighbours(self, i: int) -> np.ndarray:
        """0-based indices of ``N_i = {j : a_ij > 0}``, the UAVs that ``i`` (0-based) hears (E3)."""
        if not 0 <= int(i) < self.n:
            raise GraphError(f"graph: node index {i} out of range 0..{self.n - 1} (0-based)")
        return np.flatnonzero(self.adjacency[int(i)] > 0)

    # ------------------------------------------------------------------ structure
    @cached_property
    def components(self) -> tuple[np.ndarray, ...]:
        """Strongly connected components (0-based node arrays, ordered by smallest node)."""
        return tuple(strongly_connected_components(self.adjacency))

    @cached_property
    def sources(self) -> tuple[np.ndarray, ...]:
        """Source components of the condensation (receive nothing from outside)."""
        return tuple(source_components(self.adjacency))

    def roots(self) -> np.ndarray:
        """0-based nodes that reach every node along src -> dst edges (empty without a spanning tree)."""
        if len(self.sources) != 1:
            return np.array([], dtype=int)
        return self.sources[0].copy()

    @property
    def has_spanning_tree(self) -> bool:
        """Whether a directed spanning tree exists (Assumption 3.1)."""
        return len(self.sources) == 1

    def spanning_tree_problem(self, where: str = "graph") -> str | None:
        """Why the graph has no directed spanning tree (a one-line message), or None when it has one.

        Lists the nodes that the best root candidate cannot reach and every source strongly
        connected component (a spanning tree needs exactly one). Ids in the message are 1-based.
        """
        if self.has_spanning_tree:
            return None
        a = self.adjacency > 0
        best = max(self.sources, key=lambda c: int(_reachable_from(a, c).sum()))
        unreached = np.flatnonzero(~_reachable_from(a, best))
        comps = ", ".join(_fmt_ids(c) for c in self.sources)
        return (
            f"{where}: the graph has no directed spanning tree: nodes {_fmt_ids(unreached)} cannot be reached "
            f"from any single root (best candidate root set {_fmt_ids(best)}); strongly connected source "
            f"components: {comps} (a spanning tree needs exactly one: add an edge from one of them into the others)"
        )

    def require_spanning_tree(self, where: str) -> None:
        """Raise :class:`GraphError` naming ``where`` unless the graph has a directed spanning tree.

        The message is :meth:`spanning_tree_problem`'s.
        """
        problem = self.spanning_tree_problem(where)
        if problem is not None:
            raise GraphError(problem)


def as_adjacency(graph_or_adjacency, where: str = "adjacency") -> np.ndarray:
    """Validated ``(n, n)`` adjacency from a :class:`Digraph` or an array (nonnegative, zero diagonal).

    Raises
    ------
    ShapeError, GraphError
        As :meth:`Digraph.from_adjacency`, with ``where`` prefixed.
    """
    if isinstance(graph_or_adjacency, Digraph):
        return graph_or_adjacency.adjacency
    a = np.asarray(graph_or_adjacency, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] < 1:
        raise ShapeError(f"{where}: expected a square (n, n) adjacency with n >= 1, got shape {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise GraphError(f"{where}: expected finite entries a_ij >= 0")
    diag = np.diag(a)
    if np.any(diag != 0):
        i = int(np.flatnonzero(diag)[0])
        raise GraphError(
            f"{where}: a[{i}, {i}] = {diag[i]!r} is a self-loop on UAV {i + 1}; a_ii is forced to 0 "
            f"(erratum E4, docs/errata.md#e4); remove the self-loop"
        )
    return a
