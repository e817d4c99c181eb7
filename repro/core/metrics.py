"""Evaluation metrics of the paper's figures, as pure functions of trajectory arrays (docs/model.md#metrics).

Positions ``p`` and velocities ``v`` have shape ``(T, n, 3)`` (time, UAV, xyz); every metric is
vectorised over time. The same functions serve simulated runs and replayed motion capture.

- inter-UAV ellipsoidal distance ``d_ij = ||Theta^-1 (p_i - p_j)||`` (threshold 1, all pairs);
- obstacle distance ``d_im = ||L_o p_i - p_o^m|| - (R_cyl^m + r_uav)`` (threshold 0, A7, E16);
- formation error ``eps_f = sum_i sum_j a_ij ||p_i - p_j - delta*_ij||``, ``delta*_ij = delta_i - delta_j``;
- velocity error ``eps_v^i = ||v_i - v*||``.

Pair metrics use a KD-tree (and max offset errors the convex hull) per time step, never a (T, n, n) array.

Numerical core: imports only numpy and scipy.spatial.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import ConvexHull, cKDTree

from repro.errors import ShapeError

__all__ = [
    "pairwise_ellipsoidal_distance",
    "min_pair_distance",
    "closest_pair",
    "colliding_pairs",
    "colliding_obstacles",
    "obstacle_distance",
    "obstacle_clearance",
    "min_obstacle_distance",
    "min_obstacle_clearance",
    "formation_error",
    "formation_error_edges",
    "max_pair_offset_error",
    "velocity_error",
    "tracking_errors",
]


def _traj(arr, name: str, where: str, min_agents: int = 1) -> np.ndarray:
    arr = np.asarray(arr, dtype=float)
    if arr.ndim != 3 or arr.shape[-1] != 3:
        raise ShapeError(f"metrics.{where}: {name} expected shape (T, n, 3), got {arr.shape}")
    if arr.shape[1] < min_agents:
        raise ShapeError(f"metrics.{where}: {name} needs at least {min_agents} UAVs, got shape {arr.shape}")
    return arr


def _per_time(arr, tail: tuple[int, ...], n_steps: int, name: str, where: str) -> np.ndarray:
    """Accept ``tail`` (constant) or ``(T,) + tail`` (piecewise constant over time)."""
    arr = np.asarray(arr, dtype=float)
    if arr.shape == tail:
        return arr[None]
    if arr.shape == (n_steps,) + tail:
        return arr
    raise ShapeError(f"metrics.{where}: {name} expected shape {tail} or {(n_steps,) + tail}, got {arr.shape}")


def _obstacles(obstacles, where: str) -> np.ndarray:
    obs = np.asarray(obstacles, dtype=float)
    if obs.size == 0:
        return obs.reshape(0, 3)
    if obs.ndim != 2 or obs.shape[1] != 3:
        raise ShapeError(
            f"metrics.{where}: obstacles expected shape (m, 3) rows (x, y, R_cyl), got {obs.shape}"
        )
    return obs


def pairwise_ellipsoidal_distance(p, theta) -> np.ndarray:
    """All inter-UAV ellipsoidal distances ``d_ij = ||Theta^-1 (p_i - p_j)||``.

    Parameters
    ----------
    p : array_like, shape (T, n, 3)
        Positions [m].
    theta : array_like, shape (3,)
        Semi-axes of the collision ellipsoid [m].

    Returns
    -------
    ndarray, shape (T, n, n)
        Symmetric; the diagonal is ``inf`` so that minima skip self-pairs.
    """
    p = _traj(p, "p", "pairwise_ellipsoidal_distance")
    theta = np.asarray(theta, dtype=float)
    if theta.shape != (3,):
        raise ShapeError(
            f"metrics.pairwise_ellipsoidal_distance: theta expected shape (3,), got {theta.shape}"
        )
    scaled = p / theta
    d = np.linalg.norm(scaled[:, :, None, :] - scaled[:, None, :, :], axis=-1)
    n = p.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    return d


def _nearest_pairs(p, theta) -> tuple[np.ndarray, np.ndarray]:
    """Per time step the nearest pair in the scaled metric: distances (T,) and 0-based (i, j), i < j, (T, 2).

    One KD-tree per step, O(T n log n): never the (T, n, n) distance array. A step with a missing
    (non-finite) position gives NaN and the pair (-1, -1), as the all-pairs minimum would give NaN.
    """
    scaled = p / np.asarray(theta, dtype=float)
    dmin = np.full(scaled.shape[0], np.nan)
    pairs = np.full((scaled.shape[0], 2), -1, dtype=np.int64)
    for k, q in enumerate(scaled):
        if not np.all(np.isfinite(q)):
            continue
        dist, idx = cKDTree(q).query(q, k=2)
        i = int(np.argmin(dist[:, 1]))
        j = int(idx[i, 1]) if idx[i, 1] != i else int(idx[i, 0])  # coincident points: self may come second
        dmin[k], pairs[k] = dist[i, 1], (min(i, j), max(i, j))
    return dmin, pairs


def _theta(theta, where: str) -> np.ndarray:
    theta = np.asarray(theta, dtype=float)
    if theta.shape != (3,):
        raise ShapeError(f"metrics.{where}: theta expected shape (3,), got {theta.shape}")
    return theta


def min_pair_distance(p, theta) -> np.ndarray:
    """Minimum ellipsoidal distance over all pairs i < j, per time step (`fig:safe_distance`).

    A KD-tree on ``Theta^-1 p`` per step (O(n log n)), so large swarms need no n x n array.

    Parameters
    ----------
    p : array_like, shape (T, n, 3), n >= 2
        Positions [m].
    theta : array_like, shape (3,)
        Semi-axes [m].

    Returns
    -------
    ndarray, shape (T,)
    """
    p = _traj(p, "p", "min_pair_distance", min_agents=2)
    return _nearest_pairs(p, _theta(theta, "min_pair_distance"))[0]


def closest_pair(p, theta) -> np.ndarray:
    """0-based indices ``(i, j)``, ``i < j``, of the pair attaining :func:`min_pair_distance`.

    Parameters
    ----------
    p : array_like, shape (T, n, 3), n >= 2
        Positions [m].
    theta : array_like, shape (3,)
        Semi-axes [m].

    Returns
    -------
    ndarray of int, shape (T, 2)
    """
    p = _traj(p, "p", "closest_pair", min_agents=2)
    return _nearest_pairs(p, _theta(theta, "closest_pair"))[1]


def colliding_pairs(p, theta) -> list[tuple[int, int]]:
    """Distinct 0-based pairs ``(i, j)``, i < j, with ``d_ij <= 1`` at some time step (sorted).

    Parameters
    ----------
    p : array_like, shape (T, n, 3)
        Positions [m].
    theta : array_like, shape (3,)
        Semi-axes [m].
    """
    p = _traj(p, "p", "colliding_pairs")
    scaled = p / _theta(theta, "colliding_pairs")
    found: set[tuple[int, int]] = set()
    if p.shape[1] < 2:
        return []
    for k in np.flatnonzero(_nearest_pairs(p, theta)[0] <= 1.0):
        found |= {(int(i), int(j)) for i, j in cKDTree(scaled[k]).query_pairs(1.0)}
    return sorted(found)


def colliding_obstacles(p, obstacles, r_uav: float) -> list[tuple[int, int]]:
    """Distinct 0-based ``(uav, cylinder)`` with ``d_im <= 0`` at some time step (sorted).

    Parameters
    ----------
    p : array_like, shape (T, n, 3)
        Positions [m].
    obstacles : array_like, shape (m, 3)
        Rows ``(x_o, y_o, R_cyl)`` [m].
    r_uav : float
        UAV radius [m].
    """
    p = _traj(p, "p", "colliding_obstacles")
    obs = _obstacles(obstacles, "colliding_obstacles")
    found: set[tuple[int, int]] = set()
    for k in range(p.shape[0]):  # one step at a time: (n, m) memory, not (T, n, m)
        i, m = np.nonzero(obstacle_distance(p[k : k + 1], obs, r_uav)[0] <= 0.0)
        found |= {(int(a), int(b)) for a, b in zip(i, m, strict=True)}
    return sorted(found)


def obstacle_clearance(p, obstacles) -> np.ndarray:
    """Horizontal distance from each UAV centre to each cylinder surface, ``||L_o p_i - p_o|| - R_cyl``.

    This is the physical clearance ``d_im + r_uav`` (A7); ``L_o = [I_2 0]`` (E16), cylinders are
    infinite in z.

    Parameters
    ----------
    p : array_like, shape (T, n, 3)
        Positions [m].
    obstacles : array_like, shape (m, 3)
        Rows ``(x_o, y_o, R_cyl)`` [m].

    Returns
    -------
    ndarray, shape (T, n, m)
    """
    p = _traj(p, "p", "obstacle_clearance")
    obs = _obstacles(obstacles, "obstacle_clearance")
    horiz = np.linalg.norm(p[:, :, None, :2] - obs[:, :2], axis=-1)
    return horiz - obs[:, 2]


def obstacle_distance(p, obstacles, r_uav: float) -> np.ndarray:
    """Obstacle distance ``d_im = ||L_o p_i - p_o^m|| - (R_cyl^m + r_uav)``, eq. (12) with A7.

    Parameters
    ----------
    p : array_like, shape (T, n, 3)
        Positions [m].
    obstacles : array_like, shape (m, 3)
        Rows ``(x_o, y_o, R_cyl)`` [m].
    r_uav : float
        UAV radius [m] (0.30 in simulation, 0.15 hardware-like).

    Returns
    -------
    ndarray, shape (T, n, m)
        ``> 0`` means the constraint holds.
    """
    return obstacle_clearance(p, obstacles) - r_uav


def min_obstacle_distance(p, obstacles, r_uav: float) -> np.ndarray:
    """Minimum of :func:`obstacle_distance` over UAVs and cylinders, per time step.

    Parameters
    ----------
    p : array_like, shape (T, n, 3)
        Positions [m].
    obstacles : array_like, shape (m, 3)
        Rows ``(x_o, y_o, R_cyl)`` [m].
    r_uav : float
        UAV radius [m].

    Returns
    -------
    ndarray, shape (T,)
        ``inf`` at every step when there are no obstacles.
    """
    p = _traj(p, "p", "min_obstacle_distance")
    obs = _obstacles(obstacles, "min_obstacle_distance")
    if obs.shape[0] == 0:
        return np.full(p.shape[0], np.inf)
    # chunks of time steps keep the (chunk, n, m) distances small for large swarms and long runs
    chunk = max(1, _CHUNK_ENTRIES // max(p.shape[1] * obs.shape[0], 1))
    return np.concatenate([obstacle_distance(p[k:k + chunk], obs, r_uav).min(axis=(1, 2))
                           for k in range(0, p.shape[0], chunk)])


_CHUNK_ENTRIES = 2**22
"""Entries of one chunk of (time, UAV, cylinder) distances (32 MiB of float64)."""


def min_obstacle_clearance(p, obstacles) -> np.ndarray:
    """Minimum physical clearance ``d_im + r_uav`` to the cylinder surfaces, per time step.

    Parameters
    ----------
    p : array_like, shape (T, n, 3)
        Positions [m].
    obstacles : array_like, shape (m, 3)
        Rows ``(x_o, y_o, R_cyl)`` [m].

    Returns
    -------
    ndarray, shape (T,)
        ``inf`` when there are no obstacles.
    """
    return min_obstacle_distance(p, obstacles, 0.0)


def formation_error(p, offsets, adjacency) -> np.ndarray:
    """Formation error ``eps_f = sum_i sum_j a_ij ||p_i - p_j - delta*_ij||`` (`fig:formation_error`).

    Parameters
    ----------
    p : array_like, shape (T, n, 3)
        Positions [m].
    offsets : array_like, shape (n, 3) or (T, n, 3)
        Offsets ``delta_i`` [m]; ``delta*_ij = delta_i - delta_j``. Per-step values follow
        formation switches.
    adjacency : array_like, shape (n, n) or (T, n, n)
        ``a[i, j] = 1`` when UAV i receives from j (j in N_i); per-step values follow graph
        switches.

    Returns
    -------
    ndarray, shape (T,)
        [m].
    """
    p = _traj(p, "p", "formation_error")
    n_steps, n = p.shape[:2]
    delta = _per_time(offsets, (n, 3), n_steps, "offsets", "formation_error")
    adj = _per_time(adjacency, (n, n), n_steps, "adjacency", "formation_error")
    # p_i - p_j - (delta_i - delta_j) = (p_i - delta_i) - (p_j - delta_j), summed over the edges only
    q = p - delta
    a = np.asarray(adjacency, dtype=float)
    if a.ndim == 2:  # one graph: its edges once
        i, j = np.nonzero(a)
        return np.linalg.norm(q[:, i] - q[:, j], axis=-1) @ a[i, j]
    out = np.empty(n_steps)
    for k in range(n_steps):
        i, j = np.nonzero(adj[k])
        out[k] = np.sum(adj[k, i, j] * np.linalg.norm(q[k, i] - q[k, j], axis=-1))
    return out


def formation_error_edges(p, offsets, edges, weights=None) -> np.ndarray:
    """:func:`formation_error` from an edge list, without an (n, n) adjacency (large swarms).

    Parameters
    ----------
    p : array_like, shape (T, n, 3)
        Positions [m].
    offsets : array_like, shape (n, 3)
        Offsets ``delta_i`` [m].
    edges : array_like of int, shape (E, 2)
        1-based ``(src, dst)``: dst receives from src (``a[dst, src] = w``).
    weights : array_like, shape (E,), optional
        Edge weights (1 by default).

    Returns
    -------
    ndarray, shape (T,)
        [m].
    """
    p = _traj(p, "p", "formation_error_edges")
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2) - 1
    w = np.ones(len(e)) if weights is None else np.asarray(weights, dtype=float)
    q = p - _per_time(offsets, p.shape[1:], p.shape[0], "offsets", "formation_error_edges")
    return np.linalg.norm(q[:, e[:, 1]] - q[:, e[:, 0]], axis=-1) @ w


def max_pair_offset_error(p, offsets) -> np.ndarray:
    """Largest offset error ``max_ij ||p_i - p_j - delta*_ij||`` over all pairs, per time step.

    Graph-independent "is the shape formed" measure (docs/numerics.md#prototype, time to form).

    Parameters
    ----------
    p : array_like, shape (T, n, 3), n >= 2
        Positions [m].
    offsets : array_like, shape (n, 3) or (T, n, 3)
        Offsets ``delta_i`` [m].

    Returns
    -------
    ndarray, shape (T,)
        [m].
    """
    p = _traj(p, "p", "max_pair_offset_error", min_agents=2)
    n_steps, n = p.shape[:2]
    q = p - _per_time(offsets, (n, 3), n_steps, "offsets", "max_pair_offset_error")
    return np.array([_diameter(qk) for qk in q])


_DENSE_DIAMETER_MAX_N = 64
"""Up to this many points the diameter is the max of the n x n distances; beyond it, of the hull vertices."""


def _diameter(q: np.ndarray) -> float:
    """Largest distance between two of the points ``q`` (n, 3): attained by two vertices of their convex hull.

    ``QJ`` joggles degenerate (coplanar, collinear) sets so that qhull accepts them; the joggle (relative size
    about 1e-11) can only swap near-ties, so the result is exact to that relative size.
    """
    if not np.all(np.isfinite(q)):
        return math.nan  # a missing position: undefined, as the all-pairs maximum
    if q.shape[0] > _DENSE_DIAMETER_MAX_N:
        q = q[ConvexHull(q, qhull_options="QJ").vertices]
    return float(np.max(np.linalg.norm(q[:, None, :] - q[None, :, :], axis=-1)))


def velocity_error(v, v_star) -> np.ndarray:
    """Velocity error ``eps_v^i = ||v_i - v*||`` (`fig:velocity_tracking_error`).

    Parameters
    ----------
    v : array_like, shape (T, n, 3)
        Velocities [m/s].
    v_star : array_like, shape (3,) or (T, 3)
        Desired common velocity [m/s].

    Returns
    -------
    ndarray, shape (T, n)
        [m/s].
    """
    v = _traj(v, "v", "velocity_error")
    vs = _per_time(v_star, (3,), v.shape[0], "v_star", "velocity_error")
    return np.linalg.norm(v - vs[:, None, :], axis=-1)


def tracking_errors(p, v, z, z_v) -> tuple[np.ndarray, np.ndarray]:
    """Tracking errors of each UAV against its reference model, ``||p - z||`` and ``||v - z_v||``.

    Parameters
    ----------
    p, v : array_like, shape (T, n, 3)
        Positions [m] and velocities [m/s].
    z, z_v : array_like, shape (T, n, 3)
        Reference-model positions [m] and velocities [m/s] (eq. 3).

    Returns
    -------
    position_error : ndarray, shape (T, n)
        [m].
    velocity_error : ndarray, shape (T, n)
        [m/s].
    """
    p = _traj(p, "p", "tracking_errors")
    arrs = {"v": v, "z": z, "z_v": z_v}
    for name, arr in arrs.items():
        arrs[name] = _traj(arr, name, "tracking_errors")
        if arrs[name].shape != p.shape:
            raise ShapeError(
                f"metrics.tracking_errors: {name} expected the shape of p {p.shape}, got {arrs[name].shape}"
            )
    return (
        np.linalg.norm(p - arrs["z"], axis=-1),
        np.linalg.norm(arrs["v"] - arrs["z_v"], axis=-1),
    )
