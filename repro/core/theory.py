"""Theorem 3.1 checked: Xi, Psi, stochasticity, spectrum and the exact criterion (docs/model.md, docs/spectral.md).

Xi, Psi and the exact spectrum of Xi (eq. 5, the mu -> lambda map) are :mod:`repro.core.error_dynamics`; this
module checks the theorem's hypotheses on them (:func:`check`). The reference model converges iff ``mu = 0`` is
simple (a spanning tree) and every other eigenvalue has modulus < 1 (docs/spectral.md#converse); Theorem 3.1's
hypotheses (spanning tree, ``sqrt(Delta) <= gamma < 1/h``) are sufficient only.

The exact convergence criterion, gamma_min and the limit of Lemma 3.2 are :mod:`repro.core.convergence`; the
reference model as a python-control state-space system, and the cross-check of its poles that
``check(statespace=True)`` runs, are :mod:`repro.core.statespace`.

Numerical core: numpy and scipy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from repro.core.error_dynamics import _params, build_xi, exact_eigenvalues
from repro.core.statespace import statespace_poles_match
from repro.core.topology import Digraph, as_adjacency

__all__ = [
    "ENTRY_TOL",
    "UNIT_CIRCLE_TOL",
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
        statespace_poles_match=statespace_poles_match(a, g, hh) if statespace else None,
        xi_min_index=tuple(int(k) for k in np.unravel_index(int(np.argmin(xi)), xi.shape)),
    )
    return report

