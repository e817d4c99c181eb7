"""Formation law and linear reference model of MRACon (eqs. 3-4, docs/model.md#reference-model, docs/model.md#law,
docs/model.md#horizon).

The formation law (eq. 4) computes the reference-model input ``u_f`` of every UAV from the
measured positions and velocities (A3). The law as printed reaches consensus on ``p + delta`` and
so flies the point-reflected formation (erratum E5); the corrected law is the default:

- ``law="corrected"``: ``u_f^i = sum_j a_ij (p_j - p_i + delta*_ij) - 2 gamma (v_i - v*)``;
- ``law="printed"``:   ``u_f^i = sum_j a_ij (p_j - p_i - delta*_ij) - 2 gamma (v_i - v*)``;

with ``delta*_ij = delta_i - delta_j``. In matrix form ``u_f = -L (p - s delta) - 2 gamma (v - v*)``,
``s = +1`` (corrected) or ``-1`` (printed).

The reference model (eq. 3) is the forward-Euler double integrator ``z+ = z + h z_v``,
``z_v+ = z_v + h u_f``.

Numerical core: imports only numpy.
"""

from __future__ import annotations

import functools

import numpy as np

from repro.core.topology import Digraph, as_adjacency
from repro.errors import ConfigError, ShapeError

__all__ = [
    "LAWS",
    "formation_input",
    "formation_input_local",
    "reference_step",
    "leash",
    "horizon_reference",
    "simulate_reference_model",
]

LAWS = {"corrected": 1.0, "printed": -1.0}
"""Allowed ``law`` values and the sign ``s`` they put on ``delta*_ij`` (E5)."""


def _sign(law: str, where: str) -> float:
    try:
        return LAWS[law]
    except (KeyError, TypeError):
        raise ConfigError(
            f"{where}: law expected one of {sorted(LAWS)} ('corrected' = erratum E5, docs/errata.md#e5, 'printed' = eq. 4 as in "
            f"the paper), got {law!r}"
        ) from None


def _gamma(gamma, where: str) -> float:
    g = float(gamma)
    if not (np.isfinite(g) and g > 0):
        raise ConfigError(f"{where}: gamma expected a finite value > 0, got {gamma!r}")
    return g


def _vec3(x, name: str, where: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim < 1 or x.shape[-1] != 3:
        raise ShapeError(f"{where}: {name} expected shape (..., 3), got {x.shape}")
    return x


def formation_input(p, v, offsets, adjacency, gamma, v_star, law: str = "corrected") -> np.ndarray:
    """Formation-law input ``u_f`` of every UAV (eq. 4 with the E5 sign by default).

    Parameters
    ----------
    p, v : array_like, shape (..., n, 3)
        Measured positions [m] and velocities [m/s]; leading axes broadcast.
    offsets : array_like, shape (n, 3) or (..., n, 3)
        Desired offsets ``delta_i`` [m] (only ``delta_i - delta_j`` matters).
    adjacency : Digraph or array_like, shape (n, n)
        ``a[i, j] > 0`` when UAV i receives from j.
    gamma : float
        Velocity damping gain [1/s], > 0.
    v_star : array_like, shape (3,) or (..., 3)
        Desired group velocity [m/s].
    law : {"corrected", "printed"}
        Sign of ``delta*_ij`` (docs/model.md#law).

    Returns
    -------
    ndarray, shape (..., n, 3)
        ``u_f`` [m/s^2].
    """
    s = _sign(law, "formation_input")
    g = _gamma(gamma, "formation_input")
    a = as_adjacency(adjacency, "formation_input: adjacency")
    n = a.shape[0]
    p = _vec3(p, "p", "formation_input")
    v = _vec3(v, "v", "formation_input")
    offsets = _vec3(offsets, "offsets", "formation_input")
    v_star = _vec3(v_star, "v_star", "formation_input")
    for name, arr in (("p", p), ("v", v), ("offsets", offsets)):
        if arr.ndim < 2 or arr.shape[-2] != n:
            raise ShapeError(
                f"formation_input: {name} expected shape (..., {n}, 3) for {n} UAVs, got {arr.shape}"
            )
    lap = adjacency.laplacian if isinstance(adjacency, Digraph) else np.diag(a.sum(axis=1)) - a
    # sum_j a_ij (p_j - p_i + s (delta_i - delta_j)) = -(L (p - s delta))_i
    return -(lap @ (p - s * offsets)) - 2.0 * g * (v - v_star[..., None, :])


def _rows3(x) -> np.ndarray | None:
    """(m, 3) array, or None on a wrong shape; an empty list is (0, 3) (a UAV that hears no one)."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return x.reshape(0, 3)
    return x if x.ndim == 2 and x.shape[1] == 3 else None


def formation_input_local(rel_positions, weights, rel_offsets, v_own, gamma, v_star, law: str = "corrected"):
    """Formation-law input of ONE UAV from what it can know (eq. 4, E5).

    Parameters
    ----------
    rel_positions : array_like, shape (m, 3)
        ``p_j - p_i`` for its ``m`` graph neighbours ``j in N_i`` [m] (relative measurements).
    weights : array_like, shape (m,)
        ``a_ij`` of those neighbours.
    rel_offsets : array_like, shape (m, 3)
        ``delta*_ij = delta_i - delta_j`` [m].
    v_own : array_like, shape (3,)
        Its own velocity ``v_i`` [m/s].
    gamma : float
        Velocity damping gain [1/s].
    v_star : array_like, shape (3,)
        Desired group velocity [m/s].
    law : {"corrected", "printed"}

    Returns
    -------
    ndarray, shape (3,)
        ``u_f^i`` [m/s^2]; with no neighbours (the root) only the damping term remains.
    """
    s = _sign(law, "formation_input_local")
    g = _gamma(gamma, "formation_input_local")
    rel_p, rel_d = (_rows3(x) for x in (rel_positions, rel_offsets))
    w = np.asarray(weights, dtype=float).ravel()
    if rel_p is None or rel_d is None or not (rel_p.shape[0] == rel_d.shape[0] == w.shape[0]):
        raise ShapeError(
            f"formation_input_local: expected rel_positions (m, 3), weights (m,), rel_offsets (m, 3) with "
            f"the same m, got {np.shape(rel_positions)}, {np.shape(weights)}, {np.shape(rel_offsets)}"
        )
    v_own = _vec3(v_own, "v_own", "formation_input_local")
    v_star = _vec3(v_star, "v_star", "formation_input_local")
    return w @ (rel_p + s * rel_d) - 2.0 * g * (v_own - v_star)


def neighbour_groups(neighbour_lists, members: range) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The ``members`` grouped by their number of graph neighbours, for :func:`formation_input_groups`.

    ``neighbour_lists[i] = (j (m_i,) int, a_ij (m_i,))``. Returns ``(rows (G,), j (G, m), a (G, m))`` per
    neighbour count m: the members (0-based UAV indices) with m neighbours, their neighbours and weights.
    """
    by_m: dict[int, list[int]] = {}
    for i in members:
        by_m.setdefault(len(neighbour_lists[i][0]), []).append(i)
    out = []
    for m, rows in sorted(by_m.items()):
        j = np.array([neighbour_lists[i][0] for i in rows], dtype=np.int64).reshape(len(rows), m)
        a = np.array([neighbour_lists[i][1] for i in rows], dtype=float).reshape(len(rows), m)
        out.append((np.asarray(rows, dtype=np.int64), j, a))
    return out


def formation_input_groups(groups, p, v_own, offsets, gamma, v_star, law: str = "corrected") -> np.ndarray:
    """:func:`formation_input_local` of many UAVs at once, the same numbers to the bit.

    ``groups`` from :func:`neighbour_groups`; ``p`` (n, 3) the positions the UAVs measure, ``v_own`` (n, 3)
    the velocity each UAV damps (its own, row i for UAV i), ``offsets`` (n, 3). Returns u_f (n, 3), filled at
    the groups' rows (others zero). Each UAV's ``a_i @ (p_j - p_i + s (delta_i - delta_j))`` is one
    vector-matrix product, as in :func:`formation_input_local`; the group's products are one stacked matmul,
    which numpy evaluates item by item with the same kernel.
    """
    s = _sign(law, "formation_input_groups")
    g = _gamma(gamma, "formation_input_groups")
    v_star = _vec3(v_star, "v_star", "formation_input_groups")
    out = np.zeros((p.shape[0], 3))
    for rows, j, a in groups:
        rel_p = p[j] - p[rows][:, None, :]
        rel_d = offsets[rows][:, None, :] - offsets[j]
        out[rows] = np.matmul(a[:, None, :], rel_p + s * rel_d)[:, 0] - 2.0 * g * (v_own[rows] - v_star)
    return out


def reference_step(z, z_v, u_f, h) -> tuple[np.ndarray, np.ndarray]:
    """One step of the reference model (eq. 3): ``(z + h z_v, z_v + h u_f)``.

    Parameters
    ----------
    z, z_v, u_f : array_like, shape (..., 3)
        Reference position [m], velocity [m/s] and input [m/s^2]; leading axes broadcast.
    h : float
        Step [s].
    """
    z = np.asarray(z, dtype=float)
    z_v = np.asarray(z_v, dtype=float)
    return z + h * z_v, z_v + h * np.asarray(u_f, dtype=float)


def leash(z, z_v, p, v, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Anti-windup of the reference model (``law.leash``): each UAV's reference kept within reach of itself.

    Eq. (3) integrates u_f, which is computed from the measured states; a UAV that cannot follow its
    reference (held back by an obstacle constraint, or by its own actuators) leaves u_f non-zero, so z_v
    grows without bound and z runs away from the vehicle (measured on RotorPy's hardware scenario: UAV 5,
    held by the pole, had z 0.55 m ahead after 2 s and z_z at 10 m later). Where ``||z - p|| > radius`` the
    reference is moved back onto the sphere of that radius around p, and the part of ``z_v - v`` that
    points outward along ``d = (z - p) / ||z - p||`` is removed, ``z_v -= max(0, (z_v - v).d) d``: the
    reference then waits for the vehicle at the radius and keeps its tangential motion. Inside the radius
    nothing changes (eq. 3 exactly).

    Parameters
    ----------
    z, z_v : (n, 3) reference position [m] and velocity [m/s]; p, v : (n, 3) each UAV's own measured position
    and velocity (locality: UAV i uses only its own); radius : float > 0 [m].
    """
    z, z_v = np.array(z, dtype=float), np.array(z_v, dtype=float)
    gap = z - np.asarray(p, float)
    dist = np.linalg.norm(gap, axis=-1)
    out = dist > radius
    if np.any(out):
        d = gap[out] / dist[out, None]
        z[out] = np.asarray(p, float)[out] + radius * d
        away = np.maximum(np.einsum("ij,ij->i", z_v[out] - np.asarray(v, float)[out], d), 0.0)
        z_v[out] -= away[:, None] * d
    return z, z_v


def horizon_reference(z, z_v, u_f, horizon: int, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Reference over the NMPC horizon with ``u_f`` held constant (docs/model.md#horizon, eq. 11).

    ``z[k+l] = z[k] + l h z_v[k] + l (l - 1) h^2 u_f[k] / 2`` and ``z_v[k+l] = z_v[k] + l h u_f[k]``,
    ``l = 0..N``: the exact result of ``l`` steps of eq. (3).

    Parameters
    ----------
    z, z_v, u_f : array_like, shape (..., 3)
        Current reference position [m], velocity [m/s] and input [m/s^2] (leading UAV axes).
    horizon : int
        ``N`` >= 0.
    h : float
        Step [s].

    Returns
    -------
    positions, velocities : ndarray, shape (..., N+1, 3)
    """
    if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer) or horizon < 0:
        raise ConfigError(f"horizon_reference: horizon expected an integer >= 0, got {horizon!r}")
    lh, half = _horizon_coefficients(int(horizon), float(h))
    z = np.asarray(z, dtype=float)[..., None, :]
    z_v = np.asarray(z_v, dtype=float)[..., None, :]
    u_f = np.asarray(u_f, dtype=float)[..., None, :]
    return z + lh * z_v + half * u_f, z_v + lh * u_f


@functools.lru_cache(maxsize=32)
def _horizon_coefficients(horizon: int, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Read-only ``(N+1, 1)`` columns ``l h`` and ``l (l - 1) h^2 / 2`` (called every control step)."""
    ell = np.arange(horizon + 1, dtype=float)
    lh = (ell * h)[:, None]
    half = (0.5 * ell * (ell - 1.0) * h * h)[:, None]
    lh.flags.writeable = False
    half.flags.writeable = False
    return lh, half


def simulate_reference_model(
    graph_or_adjacency, offsets, p0, v0, gamma, h, v_star, steps: int, law: str = "corrected"
) -> tuple[np.ndarray, np.ndarray]:
    """Reference model under ideal tracking (``p = z``, ``v = z_v``; Theorem 3.1 with ``e = 0``).

    Parameters
    ----------
    graph_or_adjacency : Digraph or array_like, shape (n, n)
    offsets : array_like, shape (n, 3)
        ``delta_i`` [m].
    p0, v0 : array_like, shape (n, 3)
        Initial positions [m] and velocities [m/s]; ``z[0] = p0``, ``z_v[0] = v0`` (A2).
    gamma : float
        Damping gain [1/s].
    h : float
        Step [s], > 0.
    v_star : array_like, shape (3,)
        Desired group velocity [m/s].
    steps : int
        Number of steps K.
    law : {"corrected", "printed"}

    Returns
    -------
    z, z_v : ndarray, shape (K+1, n, 3)
    """
    a = as_adjacency(graph_or_adjacency, "simulate_reference_model: adjacency")
    n = a.shape[0]
    _sign(law, "simulate_reference_model")
    if not (np.isfinite(h) and h > 0):
        raise ConfigError(f"simulate_reference_model: h expected a finite step > 0 [s], got {h!r}")
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 0:
        raise ConfigError(f"simulate_reference_model: steps expected an integer >= 0, got {steps!r}")
    arrays = {}
    for name, arr in (("offsets", offsets), ("p0", p0), ("v0", v0)):
        arr = np.asarray(arr, dtype=float)
        if arr.shape != (n, 3):
            raise ShapeError(f"simulate_reference_model: {name} expected shape ({n}, 3), got {arr.shape}")
        arrays[name] = arr
    z = np.empty((steps + 1, n, 3))
    z_v = np.empty((steps + 1, n, 3))
    z[0], z_v[0] = arrays["p0"], arrays["v0"]
    for k in range(steps):
        u_f = formation_input(z[k], z_v[k], arrays["offsets"], a, gamma, v_star, law)
        z[k + 1], z_v[k + 1] = reference_step(z[k], z_v[k], u_f, h)
    return z, z_v
