"""What one UAV knows and computes each step.

:class:`Observation` is UAV i's whole view of the world at step k: its own measured state, the
relative positions of its *graph* neighbours (for the formation law, eq. 4), the relative position
and velocity of the UAVs inside its *sensing* range (for avoidance, eq. 13-14: constant-velocity
prediction from current values only, no trajectory exchange, claim C13) and the cylinders it
perceives. :func:`perceive` builds it from the measured swarm state; nothing else about other
UAVs reaches UAV i's controller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from repro.core import flatness, reference
from repro.core.rti import ControllerInput


@dataclass(frozen=True)
class Observation:
    """UAV i's knowledge at step k (arrays are this UAV's own; relative quantities are j minus i).

    Attributes
    ----------
    own_state : (9,)          measured own state x_i
    neighbour_rel_p : (m, 3)  p_j - p_i for graph neighbours j in N_i [m]
    neighbour_weights : (m,)  a_ij
    neighbour_rel_offsets : (m, 3)  delta_i - delta_j (mission data) [m]
    sensed_rel_p : (J_i, 3)   p_j - p_i of UAVs in sensing range, nearest first [m]
    sensed_v : (J_i, 3)       their velocities [m/s]
    obstacles : (M_i, 3)      perceived cylinders: centre relative to p_i (x, y) [m], constraint radius [m]
    neighbour_rel_ref : (m, 3) or None   z_j - z_i, only for the ``law.source = "reference"`` ablation
    """

    own_state: np.ndarray
    neighbour_rel_p: np.ndarray
    neighbour_weights: np.ndarray
    neighbour_rel_offsets: np.ndarray
    sensed_rel_p: np.ndarray
    sensed_v: np.ndarray
    obstacles: np.ndarray
    neighbour_rel_ref: np.ndarray | None = None


def sensing_sets(p: np.ndarray, radius: float, max_count: int, rows: np.ndarray | None = None) -> np.ndarray:
    """Indices (n, max_count) of the nearest other UAVs within ``radius`` [m]; -1 pads.

    ``rows`` (m,) int, if given, limits the answer to those UAVs (m, max_count), each row equal to
    its row of the whole answer. A KD-tree keeps this O(n log n) for large swarms.
    """
    n = p.shape[0]
    q = np.arange(n) if rows is None else np.asarray(rows, dtype=np.int64)
    out = np.full((q.size, max_count), -1, dtype=np.int64)
    if n < 2 or max_count == 0:
        return out
    k = min(max_count + 1, n)
    dist, idx = cKDTree(p).query(p if rows is None else p[q], k=k, distance_upper_bound=radius)
    idx = np.where(np.isfinite(dist), idx.reshape(q.size, k), -1)
    # drop self by identity (ties at distance 0 need care), then move the valid entries to the front
    # keeping their nearest-first order: a stable sort on "is invalid" does both for every row at once
    idx[idx == q[:, None]] = -1
    idx = np.take_along_axis(idx, np.argsort(idx < 0, axis=1, kind="stable"), axis=1)
    m = min(max_count, k)
    out[:, :m] = idx[:, :m]
    return out


def perceived_obstacles(p: np.ndarray, obstacles: np.ndarray, radius: float, max_count: int) -> np.ndarray:
    """Indices (n, max_count) of the nearest cylinders whose centre is within ``radius`` horizontally; -1 pads."""
    n = p.shape[0]
    out = np.full((n, max_count), -1, dtype=np.int64)
    if obstacles.shape[0] == 0 or max_count == 0:
        return out
    d = np.linalg.norm(p[:, None, :2] - obstacles[None, :, :2], axis=-1)  # (n, m)
    order = np.argsort(d, axis=1)[:, :max_count]
    near = np.take_along_axis(d, order, axis=1) <= radius
    out[:, : order.shape[1]] = np.where(near, order, -1)
    return out


def perceive(i: int, p: np.ndarray, v: np.ndarray, x_own: np.ndarray, neighbours: np.ndarray,
             weights: np.ndarray, offsets: np.ndarray, sensed: np.ndarray, obstacles: np.ndarray,
             obstacle_idx: np.ndarray, z: np.ndarray | None = None) -> Observation:
    """Build UAV i's :class:`Observation` from the measured swarm state.

    Parameters
    ----------
    i : int
        0-based UAV index.
    p, v : (n, 3)
        Measured positions and velocities of all UAVs (what sensors report).
    x_own : (9,)
        UAV i's own measured state.
    neighbours, weights : (m,)
        Graph neighbours N_i (0-based) and a_ij.
    offsets : (n, 3)
        Formation offsets delta (mission data).
    sensed : (J,) int
        UAVs in sensing range (-1 pads), from :func:`sensing_sets`.
    obstacles : (m_obs, 3)
        Cylinders (x, y, r_o) with the constraint radius; ``obstacle_idx`` (M,) selects the perceived ones.
    z : (n, 3) or None
        Reference positions, only for the reference-driven ablation.
    """
    pi = p[i]
    s = sensed[sensed >= 0]
    o = obstacles[obstacle_idx[obstacle_idx >= 0]].copy()
    o[:, :2] -= pi[:2]
    return Observation(
        own_state=x_own,
        neighbour_rel_p=p[neighbours] - pi,
        neighbour_weights=weights,
        neighbour_rel_offsets=offsets[i] - offsets[neighbours],
        sensed_rel_p=p[s] - pi,
        sensed_v=v[s],
        obstacles=o,
        neighbour_rel_ref=None if z is None else z[neighbours] - z[i],
    )


def formation_input(obs: Observation, z_v_own: np.ndarray, gamma: float, v_star: np.ndarray, law: str,
                    source: str) -> np.ndarray:
    """u_f of one UAV from its observation (eq. 4, E5); ``source="reference"`` uses z, z_v instead (A3)."""
    if source == "reference":
        return reference.formation_input_local(obs.neighbour_rel_ref, obs.neighbour_weights,
                                               obs.neighbour_rel_offsets, z_v_own, gamma, v_star, law)
    return reference.formation_input_local(obs.neighbour_rel_p, obs.neighbour_weights, obs.neighbour_rel_offsets,
                                           obs.own_state[3:6], gamma, v_star, law)


def tracking_reference(z: np.ndarray, z_v: np.ndarray, u_f: np.ndarray, horizon: int, h: float, params,
                       thrust_ref: str, lead: float = 0.0):
    """Horizon reference x_r[l|k] (B, N+1, 9) and u_r (B, 4) from the reference models (eq. 11, docs/model.md#flatness,
    docs/model.md#horizon).

    The flat attitude references are computed once from u_f[k] and z_v[k] and held over the horizon.

    Parameters
    ----------
    z, z_v, u_f : (B, 3)
        Each UAV's own reference position [m], velocity [m/s] and formation input [m/s^2] at step k
        (eq. 3); row b uses row b only.
    horizon : int
        N.
    h : float
        Step [s].
    params : QuadrotorParams
        The prediction model (for the flat attitude references).
    thrust_ref : {"g", "flat"}
    lead : float
        How far ahead of step k the horizon starts [s]: the vehicle dead time that the UAV predicts
        its own state through (``nmpc.input_delay``), 0 <= lead <= h. The reference positions are
        moved along the UAV's own reference velocity, ``z + lead z_v``: the reference model's
        straight line between its samples k and k+1 (eq. 3 moves z by h z_v[k] per step), so the
        state at ``t_k + lead`` is compared with the reference of the same instant. The velocity
        reference is left at z_v[k] on purpose: advancing it too (by ``lead u_f``) pushed the swap
        of the crossing scenario, where ``|u_f|`` reaches 10 m/s^2, into collisions in 3 of 4 flights
        on RotorPy's Crazyflie (0 of 4 without, 0 of 2 with positions only; docs/vehicle.md), and in
        steady flight, where u_f -> 0, it changes nothing. ``lead = 0`` is the paper's horizon, untouched.
    """
    if lead:  # plan the state at t_k + lead against the reference position of the same instant, not of t_k
        z = z + lead * z_v
    pos, vel = reference.horizon_reference(z, z_v, u_f, horizon, h)
    att, u_ref = flatness.reference_attitude(u_f, z_v, np.zeros(z.shape[0]), params, thrust_ref=thrust_ref)
    x_ref = np.concatenate([pos, vel, np.broadcast_to(att[:, None, :], pos.shape[:-1] + (3,))], axis=-1)
    return x_ref, u_ref


def controller_input(observations: list[Observation], x_ref: np.ndarray, u_ref: np.ndarray, n_obstacles: int,
                     n_neighbours: int) -> ControllerInput:
    """Stack observations into the padded arrays of a (batched) controller, back in absolute coordinates
    anchored at each UAV's own measured position."""
    B = len(observations)
    x = np.stack([o.own_state for o in observations])
    obst = np.zeros((B, n_obstacles, 3))
    obst_used = np.zeros((B, n_obstacles), dtype=bool)
    op = np.zeros((B, n_neighbours, 3))
    ov = np.zeros((B, n_neighbours, 3))
    o_used = np.zeros((B, n_neighbours), dtype=bool)
    for b, o in enumerate(observations):
        m = o.obstacles.shape[0]
        obst[b, :m] = o.obstacles
        obst[b, :m, :2] += x[b, :2]
        obst_used[b, :m] = True
        j = o.sensed_rel_p.shape[0]
        op[b, :j] = o.sensed_rel_p + x[b, :3]
        op[b, j:] = x[b, :3] + 1e3  # far away: unused slots never flag
        ov[b, :j] = o.sensed_v
        o_used[b, :j] = True
        obst[b, m:, :2] = x[b, :2] + 1e3
        obst[b, m:, 2] = 1.0
    return ControllerInput(x=x, x_ref=x_ref, u_ref=u_ref, obstacles=obst, obstacle_used=obst_used, others_p=op,
                           others_v=ov, others_used=o_used)


def members_controller_input(members: tuple[int, int], x_meas: np.ndarray, sensed: np.ndarray,
                             obstacles: np.ndarray, obstacle_idx: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray,
                             n_obstacles: int, n_neighbours: int, views: tuple | None = None) -> ControllerInput:
    """:func:`controller_input` of the :func:`perceive` observations of UAVs ``lo..hi-1``, without building them.

    The same numbers to the bit, by the same elementwise operations (each sensed UAV's position taken
    relative to the member and moved back by the member's own measured position, as the two functions
    do one after the other), on whole arrays instead of one observation at a time: at n = 1000 the
    per-UAV objects cost more than the arithmetic.

    Parameters
    ----------
    members : (lo, hi)
        The UAVs (0-based slice) of the batch.
    x_meas : (n, 9)
        Measured states of all UAVs.
    sensed : (hi - lo, J) int
        Their sensing sets (:func:`sensing_sets`; -1 pads, valid entries first).
    obstacles : (m_obs, 3)
        Cylinders with the constraint radius; ``obstacle_idx`` (hi - lo, M) int selects the perceived ones
        (:func:`perceived_obstacles`; -1 pads, valid first).
    x_ref, u_ref : (hi - lo, N+1, 9), (hi - lo, 4)
    n_obstacles, n_neighbours : int
        Slots M and J of the controller.
    views : (p_view, v_view) or None
        As for :func:`perceive`: row i of each (n, n, 3) is UAV i's knowledge of the others.
    """
    lo, hi = members
    B = hi - lo
    x = x_meas[lo:hi].copy()
    J, M = n_neighbours, n_obstacles
    s = np.full((B, J), -1, dtype=np.int64)
    s[:, : min(J, sensed.shape[1])] = sensed[:, :J]
    s_ok = s >= 0
    s_i = np.where(s_ok, s, 0)
    if views is None:
        p_i = x_meas[lo:hi, :3]
        p_s, v_s = x_meas[s_i, :3], x_meas[s_i, 3:6]
    else:
        b = np.arange(B)[:, None]
        p_i = views[0][np.arange(lo, hi), np.arange(lo, hi)]
        p_s, v_s = views[0][lo + b, s_i], views[1][lo + b, s_i]
    op = np.where(s_ok[..., None], (p_s - p_i[:, None, :]) + x[:, None, :3], x[:, None, :3] + 1e3)
    ov = np.where(s_ok[..., None], v_s, 0.0)
    obst = np.zeros((B, M, 3))
    o_ok = np.zeros((B, M), dtype=bool)
    if M:
        oi = np.full((B, M), -1, dtype=np.int64)
        oi[:, : min(M, obstacle_idx.shape[1])] = obstacle_idx[:, :M]
        o_ok = oi >= 0
        c = obstacles[np.where(o_ok, oi, 0)]  # (B, M, 3)
        near = (c[..., :2] - p_i[:, None, :2]) + x[:, None, :2]
        obst[..., :2] = np.where(o_ok[..., None], near, x[:, None, :2] + 1e3)
        obst[..., 2] = np.where(o_ok, c[..., 2], 1.0)
    return ControllerInput(x=x, x_ref=x_ref, u_ref=u_ref, obstacles=obst, obstacle_used=o_ok, others_p=op,
                           others_v=ov, others_used=s_ok)
