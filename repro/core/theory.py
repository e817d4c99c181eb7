"""Theorem 3.1 checked: Xi, Psi, stochasticity, spectrum and the exact criterion (docs/model.md, docs/spectral.md).

With ideal tracking the stacked error ``xi = [z~^1, y~^1, ..., z~^n, y~^n]`` obeys
``xi[k+1] = (Xi (x) I3) xi[k] + (Psi (x) I3) theta[k]`` (eq. 5, with the E7 drift-free z~), where

- ``A = [[1 - gamma h, gamma h], [gamma h, 1 - gamma h]]``, ``B = D = [[0, 0], [h / gamma, 0]]``,
  ``C = [[0, 0], [0, -2 h]]``;
- ``Xi = I (x) A - L (x) B`` and ``Psi = I (x) C - L (x) D`` (2n x 2n).

By the Schur form of L, ``eig(Xi) = {1 - h gamma +/- h sqrt(gamma^2 - mu) : mu in eig(L)}`` (docs/model.md#xi).
The eigenvalues of L are taken per strongly connected component (L is block-triangular in the
condensation order), which is exact for DAGs and avoids the eps^(1/m) scatter that Jordan chains
cause in a direct ``eig(Xi)``. The reference model converges iff ``mu = 0`` is simple (a spanning
tree) and every other eigenvalue has modulus < 1 (docs/spectral.md#converse); Theorem 3.1's hypotheses
(spanning tree, ``sqrt(Delta) <= gamma < 1/h``) are sufficient only.

The exact convergence criterion, gamma_min and the limit of Lemma 3.2 are :mod:`repro.core.convergence`; the
reference model as a python-control state-space system is :mod:`repro.core.statespace`.

Numerical core: numpy and scipy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from repro.core.topology import Digraph, as_adjacency, source_components, strongly_connected_components
from repro.errors import ConfigError

__all__ = [
    "ENTRY_TOL",
    "UNIT_CIRCLE_TOL",
    "paper_blocks",
    "build_xi",
    "build_psi",
    "laplacian_eigenvalues",
    "exact_eigenvalues",
    "xi_graph",
    "SpectralReport",
    "check",
]


ENTRY_TOL = 1e-12
"""Entries of Xi within this of 0 count as 0 (they are O(1) sums of a few products, rounding ~1e-16);
so gamma = sqrt(Delta) computed in floating point gives an exact-zero entry, as in docs/spectral.md#cases."""

UNIT_CIRCLE_TOL = 1e-12
"""An eigenvalue with modulus >= 1 - UNIT_CIRCLE_TOL counts as on or outside the unit circle
(a mode slower than that would need a time constant of order 1e10 steps)."""

# |lambda - 1| for the direct-eig count; lambda = 1 is semisimple, so a direct eig gets it to O(eps)
_EIG1_NUMERIC_TOL = 1e-8


def _params(gamma, h, where: str) -> tuple[float, float]:
    try:
        g, hh = float(gamma), float(h)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: gamma and h expected numbers, got gamma={gamma!r}, h={h!r}") from None
    if not (math.isfinite(g) and g > 0):
        raise ConfigError(f"{where}: gamma expected a finite value > 0 [1/s], got {gamma!r}")
    if not (math.isfinite(hh) and hh > 0):
        raise ConfigError(f"{where}: h expected a finite step > 0 [s], got {h!r}")
    return g, hh


def paper_blocks(gamma, h) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The paper's 2x2 matrices ``A, B, C, D`` (docs/model.md#xi).

    Returns
    -------
    A, B, C, D : ndarray, shape (2, 2)
    """
    g, hh = _params(gamma, h, "paper_blocks")
    a2 = np.array([[1.0 - g * hh, g * hh], [g * hh, 1.0 - g * hh]])
    b2 = np.array([[0.0, 0.0], [hh / g, 0.0]])
    c2 = np.array([[0.0, 0.0], [0.0, -2.0 * hh]])
    return a2, b2, c2, b2.copy()


def _laplacian(a: np.ndarray) -> np.ndarray:
    return np.diag(a.sum(axis=1)) - a


def build_xi(adjacency, gamma, h) -> np.ndarray:
    """``Xi = I_n (x) A - L (x) B``, the closed-loop matrix of eq. (5) (2n x 2n).

    Parameters
    ----------
    adjacency : Digraph or array_like, shape (n, n)
        ``a[i, j] > 0`` when UAV i receives from j; zero diagonal (E4).
    gamma : float
        Damping gain [1/s], > 0.
    h : float
        Step [s], > 0.
    """
    a = as_adjacency(adjacency, "build_xi: adjacency")
    a2, b2, _, _ = paper_blocks(gamma, h)
    return np.kron(np.eye(a.shape[0]), a2) - np.kron(_laplacian(a), b2)


def build_psi(adjacency, gamma, h) -> np.ndarray:
    """``Psi = I_n (x) C - L (x) D``, the input matrix of the tracking errors in eq. (5) (2n x 2n)."""
    a = as_adjacency(adjacency, "build_psi: adjacency")
    _, _, c2, d2 = paper_blocks(gamma, h)
    return np.kron(np.eye(a.shape[0]), c2) - np.kron(_laplacian(a), d2)


def laplacian_eigenvalues(adjacency) -> np.ndarray:
    """Eigenvalues of L computed per strongly connected component (docs/spectral.md#report).

    A singleton component gives its in-degree exactly; a source component contributes exactly
    one ``mu = 0`` (its block is a Laplacian of a strongly connected graph); other components'
    blocks are nonsingular.

    Returns
    -------
    ndarray of complex, shape (n,)
        Grouped by component (ordered by smallest node).
    """
    a = as_adjacency(adjacency, "laplacian_eigenvalues: adjacency")
    lap = _laplacian(a)
    sources = {int(c[0]) for c in source_components(a)}
    mus = []
    for comp in strongly_connected_components(a):
        if comp.size == 1:
            mu = np.array([lap[comp[0], comp[0]]], dtype=complex)
        else:
            mu = np.linalg.eigvals(lap[np.ix_(comp, comp)]).astype(complex)
        if int(comp[0]) in sources:
            mu[int(np.argmin(np.abs(mu)))] = 0.0  # exact: the block has zero row sums
        mus.append(mu)
    return np.concatenate(mus)


def _lambda_pairs(mu: np.ndarray, gamma: float, h: float) -> np.ndarray:
    """(len(mu), 2) array of ``1 - h gamma +/- h sqrt(gamma^2 - mu)``; mu = 0 gives {1, 1 - 2 gamma h} exactly."""
    root = np.sqrt(gamma * gamma - mu.astype(complex))
    lam = np.stack([1.0 - h * gamma + h * root, 1.0 - h * gamma - h * root], axis=-1)
    zero = mu == 0
    lam[zero, 0] = 1.0
    lam[zero, 1] = 1.0 - 2.0 * gamma * h
    return lam


def exact_eigenvalues(adjacency, gamma, h) -> np.ndarray:
    """Eigenvalues of Xi from the mu -> lambda map (docs/model.md#xi), mu per SCC of L.

    Returns
    -------
    ndarray of complex, shape (2n,)
        ``[lambda_+(mu_1), lambda_-(mu_1), lambda_+(mu_2), ...]``; ``mu = 0`` gives exactly 1.
    """
    g, hh = _params(gamma, h, "exact_eigenvalues")
    return _lambda_pairs(laplacian_eigenvalues(adjacency), g, hh).ravel()


def _slem(lam: np.ndarray, n_one: int) -> float:
    """Largest modulus after removing one eigenvalue 1 (if any)."""
    mods = np.abs(lam)
    if n_one >= 1:
        mods = np.delete(mods, int(np.argmin(np.abs(lam - 1.0))))
    return float(mods.max()) if mods.size else 0.0


def xi_graph(adjacency, gamma, h) -> Digraph:
    """The 2n-node digraph G-bar of Xi's positive off-diagonal entries (Lemma 3.1).

    Node ``2i`` is z~^i and ``2i+1`` is y~^i (0-based); row r receives from column c when
    ``Xi[r, c] > ENTRY_TOL``.
    """
    xi = build_xi(adjacency, gamma, h)
    mask = xi > ENTRY_TOL
    np.fill_diagonal(mask, False)
    return Digraph.from_adjacency(mask.astype(float))


@dataclass(frozen=True)
class SpectralReport:
    """Everything Theorem 3.1 and the exact criterion say about one (graph, gamma, h) (docs/spectral.md#report).

    Roots are 0-based here and 1-based in :meth:`to_json_dict`.
    """

    n: int
    delta: float
    """Delta = max weighted in-degree."""
    gamma: float
    h: float
    gamma_min_bound: float
    """sqrt(Delta), the theorem's lower bound."""
    gamma_max: float
    """1 / h, the theorem's (strict) upper bound."""
    digraph_spanning_tree: bool
    digraph_roots: tuple[int, ...]
    spanning_tree_problem: str | None
    """Why G has no spanning tree (:meth:`Digraph.spanning_tree_problem`), None when it has one."""
    xi_graph_spanning_tree: bool
    xi_nonnegative: bool
    xi_min_entry: float
    xi_positive_diagonal: bool
    xi_row_sums_one: bool
    xi_row_sum_error: float
    """max_i |(Xi 1)_i - 1|."""
    gamma_bound_ok: bool
    eig1_alg_multiplicity: int
    """Exact: the number of source SCCs = n - rank(L) (lambda = 1 iff mu = 0, semisimple)."""
    eig1_alg_multiplicity_numeric: int
    """Cross-check from a direct eig(Xi): eigenvalues within 1e-8 of 1."""
    others_inside_unit_circle: bool
    slem: float
    """Second-largest eigenvalue modulus (exact map); 1 when lambda = 1 is repeated."""
    slem_direct: float
    """The same from a direct eig(Xi) (inexact with Jordan chains, docs/spectral.md#report)."""
    convergence_time_constant_s: float
    """-h / ln(SLEM) [s]; inf when SLEM >= 1."""
    theorem_hypotheses_hold: bool
    """Assumption 3.1 (spanning tree) and sqrt(Delta) <= gamma < 1/h."""
    converges: bool
    """Exact criterion: eigenvalue 1 simple and all others strictly inside the unit circle."""
    eigenvalues: tuple[complex, ...]
    """Exact eigenvalues of Xi (:func:`exact_eigenvalues`)."""
    statespace_poles_match: bool | None = None
    """python-control cross-check (:func:`statespace_poles_match`), when requested."""
    xi_min_index: tuple[int, int] = (0, 0)
    """0-based (row, column) of Xi's smallest entry ``xi_min_entry``."""

    def xi_negative_entry(self) -> str | None:
        """Where Xi >= 0 fails (one line, 1-based indices and the state each names), None when it holds."""
        if self.xi_nonnegative:
            return None
        r, c = self.xi_min_index

        def state(k: int) -> str:
            return f"{'z~' if k % 2 == 0 else 'y~'} of UAV {k // 2 + 1}"

        return (f"Xi >= 0 fails: Xi[{r + 1}, {c + 1}] = {self.xi_min_entry:.6g} (row {state(r)}, column "
                f"{state(c)}; 1-based)")

    def to_json_dict(self) -> dict:
        """JSON-ready dict with the keys of ``repro check --json`` (roots 1-based; inf -> null)."""

        def num(x: float):
            return float(x) if math.isfinite(x) else None

        return {
            "n": self.n,
            "delta": self.delta,
            "gamma": self.gamma,
            "h": self.h,
            "gamma_min_bound": self.gamma_min_bound,
            "gamma_max": self.gamma_max,
            "spanning_tree": self.digraph_spanning_tree,
            "roots": [r + 1 for r in self.digraph_roots],
            "spanning_tree_problem": self.spanning_tree_problem,
            "xi_graph_spanning_tree": self.xi_graph_spanning_tree,
            "nonnegative": self.xi_nonnegative,
            "min_entry": self.xi_min_entry,
            "min_entry_index": [k + 1 for k in self.xi_min_index],
            "positive_diagonal": self.xi_positive_diagonal,
            "row_sums_one": self.xi_row_sums_one,
            "row_sum_error": self.xi_row_sum_error,
            "eig1_multiplicity": self.eig1_alg_multiplicity,
            "eig1_multiplicity_numeric": self.eig1_alg_multiplicity_numeric,
            "others_inside": self.others_inside_unit_circle,
            "slem": self.slem,
            "slem_direct": self.slem_direct,
            "time_constant_s": num(self.convergence_time_constant_s),
            "gamma_bound_ok": self.gamma_bound_ok,
            "theorem_hypotheses_hold": self.theorem_hypotheses_hold,
            "converges": self.converges,
            "statespace_poles_match": self.statespace_poles_match,
        }


def _time_constant(slem: float, h: float) -> float:
    if slem >= 1.0 - UNIT_CIRCLE_TOL:
        return math.inf
    if slem == 0.0:
        return 0.0
    return -h / math.log(slem)


def check(adjacency, gamma, h, *, statespace: bool = False) -> SpectralReport:
    """Run every Theorem 3.1 check on one graph (docs/spectral.md#report).

    Parameters
    ----------
    adjacency : Digraph or array_like, shape (n, n)
    gamma : float
        Damping gain [1/s], > 0.
    h : float
        Step [s], > 0.
    statespace : bool
        Also cross-check python-control poles (imports control, which loads matplotlib).

    Returns
    -------
    SpectralReport
    """
    g, hh = _params(gamma, h, "check")
    a = as_adjacency(adjacency, "check: adjacency")
    graph = adjacency if isinstance(adjacency, Digraph) else Digraph.from_adjacency(a)
    n = a.shape[0]
    xi = build_xi(a, g, hh)
    delta = float(a.sum(axis=1).max())
    min_entry = float(xi.min())
    row_err = float(np.abs(xi.sum(axis=1) - 1.0).max())
    row_scale = max(1.0, float(np.abs(xi).sum(axis=1).max()))
    lam = exact_eigenvalues(a, g, hh)
    mult = len(graph.sources)
    slem = _slem(lam, mult)
    direct = np.linalg.eigvals(xi)
    slem_direct = _slem(direct, mult)
    gamma_bound_ok = bool(g >= math.sqrt(delta) * (1.0 - ENTRY_TOL) and g * hh < 1.0)
    others_inside = bool(slem < 1.0 - UNIT_CIRCLE_TOL)
    report = SpectralReport(
        n=n,
        delta=delta,
        gamma=g,
        h=hh,
        gamma_min_bound=math.sqrt(delta),
        gamma_max=1.0 / hh,
        digraph_spanning_tree=graph.has_spanning_tree,
        digraph_roots=tuple(int(r) for r in graph.roots()),
        spanning_tree_problem=graph.spanning_tree_problem("G"),
        xi_graph_spanning_tree=xi_graph(a, g, hh).has_spanning_tree,
        xi_nonnegative=bool(min_entry >= -ENTRY_TOL),
        xi_min_entry=min_entry,
        xi_positive_diagonal=bool(np.all(np.diag(xi) > 0)),
        xi_row_sums_one=bool(row_err <= ENTRY_TOL * row_scale),
        xi_row_sum_error=row_err,
        gamma_bound_ok=gamma_bound_ok,
        eig1_alg_multiplicity=mult,
        eig1_alg_multiplicity_numeric=int(np.sum(np.abs(direct - 1.0) < _EIG1_NUMERIC_TOL)),
        others_inside_unit_circle=others_inside,
        slem=slem,
        slem_direct=slem_direct,
        convergence_time_constant_s=_time_constant(slem, hh),
        theorem_hypotheses_hold=bool(graph.has_spanning_tree and gamma_bound_ok),
        converges=bool(mult == 1 and others_inside),
        eigenvalues=tuple(complex(x) for x in lam),
        statespace_poles_match=_poles_match(a, g, hh) if statespace else None,
        xi_min_index=tuple(int(k) for k in np.unravel_index(int(np.argmin(xi)), xi.shape)),
    )
    return report


def _poles_match(a: np.ndarray, gamma: float, h: float) -> bool:
    from repro.core.statespace import statespace_poles_match  # deferred: it builds on this module

    return statespace_poles_match(a, gamma, h)
