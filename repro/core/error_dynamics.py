"""The error dynamics of the reference model, eq. (5): Xi, Psi and the exact spectrum of Xi (docs/model.md#xi).

With ideal tracking the stacked error ``xi = [z~^1, y~^1, ..., z~^n, y~^n]`` obeys
``xi[k+1] = (Xi (x) I3) xi[k] + (Psi (x) I3) theta[k]`` (eq. 5, with the E7 drift-free z~), where

- ``A = [[1 - gamma h, gamma h], [gamma h, 1 - gamma h]]``, ``B = D = [[0, 0], [h / gamma, 0]]``,
  ``C = [[0, 0], [0, -2 h]]``;
- ``Xi = I (x) A - L (x) B`` and ``Psi = I (x) C - L (x) D`` (2n x 2n).

By the Schur form of L, ``eig(Xi) = {1 - h gamma +/- h sqrt(gamma^2 - mu) : mu in eig(L)}`` (docs/model.md#xi).
The eigenvalues of L are taken per strongly connected component (L is block-triangular in the
condensation order), which is exact for DAGs and avoids the eps^(1/m) scatter that Jordan chains
cause in a direct ``eig(Xi)``.

The matrices every reader of eq. (5) builds on: the checks of Theorem 3.1 (:mod:`repro.core.theory`), the exact
criterion (:mod:`repro.core.convergence`) and the python-control system (:mod:`repro.core.statespace`) all import
them from here, so none of those imports another to get them.

Numerical core: numpy.
"""

from __future__ import annotations

import math

import numpy as np

from repro.core.topology import as_adjacency, source_components, strongly_connected_components
from repro.errors import ConfigError

__all__ = ["paper_blocks", "build_xi", "build_psi", "laplacian_eigenvalues", "exact_eigenvalues"]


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
