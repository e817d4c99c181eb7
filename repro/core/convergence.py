"""When the reference model converges: the exact criterion, the smallest convergent gamma and the limit Xi^m -> 1 w'.

Theorem 3.1's hypotheses (a spanning tree, ``sqrt(Delta) <= gamma < 1/h``) are sufficient only. The reference model
converges iff ``mu = 0`` is a simple eigenvalue of L (a spanning tree) and every other eigenvalue of Xi has modulus
< 1 (docs/spectral.md#converse): :func:`convergence_problem` says why it does not, :func:`exact_gamma_min` finds
the smallest gamma for which it does, and :func:`xi_left_eigenvector`, :func:`xi_limit_error` give the limit of
Lemma 3.2. Xi and its spectrum are :mod:`repro.core.error_dynamics`, the report of every check :mod:`repro.core.theory`.

Numerical core: numpy and scipy.
"""

from __future__ import annotations

import math

import numpy as np

from repro.core.error_dynamics import _lambda_pairs, _params, build_xi, exact_eigenvalues, laplacian_eigenvalues
from repro.core.theory import ENTRY_TOL, UNIT_CIRCLE_TOL, _slem
from repro.core.topology import Digraph, as_adjacency, source_components

__all__ = ["convergence_problem", "exact_gamma_min", "xi_left_eigenvector", "xi_limit_error"]


def _converges_mu(mu: np.ndarray, n_sources: int, gamma: float, h: float) -> bool:
    if n_sources != 1 or gamma * h >= 1.0:
        return False
    return _slem(_lambda_pairs(mu, gamma, h).ravel(), 1) < 1.0 - UNIT_CIRCLE_TOL


def convergence_problem(adjacency, gamma, h) -> str | None:
    """Why the reference model provably does not converge (one line, 1-based ids), or None when it converges.

    The exact criterion of :func:`check` (``converges``), cheap enough to run before every simulation:

    1. a directed spanning tree (eigenvalue 1 of Xi simple), else the graph's problem is named;
    2. ``gamma h < 1`` (mu = 0 gives lambda = 1 - 2 gamma h, on or outside the unit circle otherwise);
    3. every other ``|lambda(mu)| < 1``. Theorem 3.1's hypotheses ``sqrt(Delta) <= gamma < 1/h`` are
       sufficient, so the spectrum (per strongly connected component of L) is computed only when they fail.

    Parameters
    ----------
    adjacency : Digraph or array_like, shape (n, n)
    gamma : float
        Damping gain [1/s], > 0.
    h : float
        Step [s], > 0.
    """
    g, hh = _params(gamma, h, "convergence_problem")
    graph = adjacency if isinstance(adjacency, Digraph) else Digraph.from_adjacency(adjacency)
    if not graph.has_spanning_tree:
        return graph.spanning_tree_problem("graph")
    if g * hh >= 1.0:
        return (f"gamma h = {g:g} x {hh:g} = {g * hh:.4g} >= 1, so Xi has the eigenvalue 1 - 2 gamma h = "
                f"{1 - 2 * g * hh:.4g} on or outside the unit circle; use gamma < 1/h = {1 / hh:.4g}")
    if g >= math.sqrt(graph.max_in_degree) * (1.0 - ENTRY_TOL):
        return None  # Theorem 3.1
    lam = exact_eigenvalues(graph, g, hh)
    slem = _slem(lam, 1)
    if slem < 1.0 - UNIT_CIRCLE_TOL:
        return None
    return (f"an eigenvalue of Xi other than the simple 1 has |lambda| = {slem:.6g} >= 1 (gamma = {g:g} below "
            f"sqrt(Delta) = {math.sqrt(graph.max_in_degree):.4g}); raise gamma (repro check gives gamma_min)")


def exact_gamma_min(adjacency, h, *, rtol: float = 1e-10, grid: int = 400) -> float:
    """Infimum of the damping gains gamma in (0, 1/h) for which the reference model converges
    (docs/spectral.md#converse).

    The exact criterion is scanned on a geometric grid of ``grid`` gains from ``1e-6/h`` to
    ``1/h``; the smallest convergent grid gain and its non-convergent predecessor are then bisected
    to relative accuracy ``rtol``. This assumes the convergent set does not have islands narrower
    than the grid spacing (about 3.5 %) below its infimum; for every case of docs/spectral.md#cases it is one interval
    reaching up to 1/h.

    Returns
    -------
    float
        gamma_min [1/s]; 0.0 when every grid gain converges (e.g. a single node); nan when none
        does (no spanning tree, or mu >= 2 gamma / h for all admissible gamma).
    """
    _, hh = _params(1.0, h, "exact_gamma_min")
    a = as_adjacency(adjacency, "exact_gamma_min: adjacency")
    mu = laplacian_eigenvalues(a)
    n_sources = len(source_components(a))
    gammas = np.geomspace(1e-6 / hh, (1.0 / hh) * (1.0 - 1e-9), grid)
    ok = np.array([_converges_mu(mu, n_sources, float(gm), hh) for gm in gammas])
    if not ok.any():
        return math.nan
    k = int(np.argmax(ok))
    lo, hi = (0.0 if k == 0 else float(gammas[k - 1])), float(gammas[k])
    for _ in range(200):
        if hi - lo <= rtol * hi:
            break
        mid = 0.5 * (lo + hi)
        if _converges_mu(mu, n_sources, mid, hh):
            hi = mid
        else:
            lo = mid
    return 0.0 if k == 0 and hi <= rtol else hi


def xi_left_eigenvector(adjacency, gamma, h) -> np.ndarray:
    """``w`` with ``w^T Xi = w^T`` and ``w^T 1 = 1`` (Lemma 3.2), by least squares.

    Unique iff the eigenvalue 1 is simple.

    Returns
    -------
    ndarray, shape (2n,)
    """
    xi = build_xi(adjacency, gamma, h)
    m = xi.shape[0]
    lhs = np.vstack([xi.T - np.eye(m), np.ones((1, m))])
    rhs = np.zeros(m + 1)
    rhs[-1] = 1.0
    return np.linalg.lstsq(lhs, rhs, rcond=None)[0]


def xi_limit_error(adjacency, gamma, h, m: int = 4000) -> float:
    """``||Xi^m - 1_{2n} w^T||_inf``: how far Xi^m is from its claimed limit (E11, Lemma 3.2).

    Returns
    -------
    float
        inf when Xi^m overflows (a diverging case).
    """
    xi = build_xi(adjacency, gamma, h)
    w = xi_left_eigenvector(adjacency, gamma, h)
    with np.errstate(over="ignore", invalid="ignore"):
        err = np.linalg.matrix_power(xi, int(m)) - np.outer(np.ones(xi.shape[0]), w)
        val = float(np.abs(err).sum(axis=1).max())
    return val if math.isfinite(val) else math.inf
