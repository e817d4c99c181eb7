"""The reference model as a python-control state-space system, and the cross-check of its poles against eig(Xi).

``xi[k+1] = (Xi (x) I3) xi[k] + (Psi (x) I3) theta[k]`` (eq. 5) in the error coordinates, or the same system in
physical coordinates (:func:`reference_statespace`); :func:`statespace_poles_match` checks that python-control's
poles equal the spectrum of :func:`repro.core.error_dynamics.exact_eigenvalues`.

Numerical core: numpy and scipy; python-control is imported lazily in :func:`reference_statespace`.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from repro.core.error_dynamics import _laplacian, _params, build_psi, build_xi, exact_eigenvalues
from repro.core.topology import as_adjacency
from repro.errors import ConfigError

__all__ = ["reference_statespace", "statespace_poles_match"]


def reference_statespace(adjacency, gamma, h, coordinates: str = "xi"):
    """The closed-loop reference model as a python-control discrete-time ``StateSpace`` (dt = h).

    Parameters
    ----------
    adjacency : Digraph or array_like, shape (n, n)
    gamma, h : float
    coordinates : {"xi", "physical"}
        ``"xi"``: eq. (5), ``A = Xi (x) I3``, ``B = Psi (x) I3``, state xi, input the tracking
        errors ``theta = [e^1, e_v^1, ..., e^n, e_v^n]``, output xi (6n).
        ``"physical"``: eqs. (3)-(4) corrected with ``p = z + e``, ``v = z_v + e_v``; state
        ``[z^1, z_v^1, ..., z^n, z_v^n]``, input per UAV ``[e^i, e_v^i, f^i]`` (9n) with the constant
        forcing ``f^i = sum_j a_ij delta*_ij + 2 gamma v*`` [m/s^2], output the state.

    Returns
    -------
    control.StateSpace
    """
    import control  # lazy: python-control imports matplotlib

    g, hh = _params(gamma, h, "reference_statespace")
    a = as_adjacency(adjacency, "reference_statespace: adjacency")
    n = a.shape[0]
    eye3 = np.eye(3)
    if coordinates == "xi":
        amat = np.kron(build_xi(a, g, hh), eye3)
        bmat = np.kron(build_psi(a, g, hh), eye3)
    elif coordinates == "physical":
        lap = _laplacian(a)
        a_p = np.array([[1.0, hh], [0.0, 1.0 - 2.0 * g * hh]])
        b_p = np.array([[0.0, 0.0], [hh, 0.0]])
        amat = np.kron(np.kron(np.eye(n), a_p) - np.kron(lap, b_p), eye3)
        b_axis = np.zeros((2 * n, 3 * n))
        # z_v^i+ gets h (-(L e)_i - 2 gamma e_v^i + f^i)
        b_axis[1::2, 0::3] = -hh * lap
        b_axis[2 * np.arange(n) + 1, 3 * np.arange(n) + 1] = -2.0 * g * hh
        b_axis[2 * np.arange(n) + 1, 3 * np.arange(n) + 2] = hh
        bmat = np.kron(b_axis, eye3)
    else:
        raise ConfigError(
            f"reference_statespace: coordinates expected 'xi' or 'physical', got {coordinates!r}"
        )
    cmat = np.eye(amat.shape[0])
    dmat = np.zeros((amat.shape[0], bmat.shape[1]))
    return control.ss(amat, bmat, cmat, dmat, dt=hh)


def _spectra_match(computed: np.ndarray, exact: np.ndarray) -> bool:
    """Whether two eigenvalue multisets agree, allowing Jordan-chain scatter.

    A cluster of k equal exact eigenvalues may be split by O(eps^(1/k)) in a computed spectrum,
    but the cluster mean is perturbed only by O(eps) (trace of the invariant subspace); so each
    computed value must be within ``max(1e-9, 10 eps^(1/k))`` and each cluster mean within 1e-8.
    """
    if computed.shape != exact.shape:
        return False
    rows, cols = linear_sum_assignment(np.abs(computed[:, None] - exact[None, :]))
    matched = np.empty_like(exact)
    matched[cols] = computed[rows]
    eps = np.finfo(float).eps
    done = np.zeros(exact.size, dtype=bool)
    for i in range(exact.size):
        if done[i]:
            continue
        cluster = np.abs(exact - exact[i]) < 1e-9
        done |= cluster
        k = int(cluster.sum())
        if np.abs(matched[cluster] - exact[i]).max() > max(1e-9, 10.0 * eps ** (1.0 / k)):
            return False
        if abs(matched[cluster].mean() - exact[cluster].mean()) > 1e-8:
            return False
    return True


def statespace_poles_match(adjacency, gamma, h, coordinates=("xi", "physical")) -> bool:
    """Cross-check: python-control poles of :func:`reference_statespace` equal eig(Xi) (x3 axes).

    Compared with both the exact map and a direct ``eig(Xi)``, in each coordinate system given.
    """
    lam = np.repeat(exact_eigenvalues(adjacency, gamma, h), 3)
    direct = np.repeat(np.linalg.eigvals(build_xi(adjacency, gamma, h)), 3)
    for coords in (coordinates,) if isinstance(coordinates, str) else coordinates:
        poles = np.asarray(reference_statespace(adjacency, gamma, h, coords).poles(), dtype=complex)
        if not (_spectra_match(poles, lam) and _spectra_match(direct, lam)):
            return False
    return True
