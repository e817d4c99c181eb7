"""Metric time series and summary numbers of a run (docs/model.md#metrics), from arrays only.

Used alike for simulated runs and replayed logs, so "simulated" and "replayed" figures cannot
drift apart. Pure: no files, no plots.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from repro.core import metrics
from repro.core.scenario import Scenario
from repro.core.verdict import SLACK_TOL


@dataclass
class RunMetrics:
    """Time series (length K+1) of the paper's evaluation metrics."""

    t: np.ndarray
    min_dij: np.ndarray  # min over pairs of ||Θ^-1 (p_i - p_j)||
    min_dim: np.ndarray  # min over UAVs and cylinders of ||L_o p - p_o|| - (R_cyl + r_uav)  (inf if none)
    min_clearance: np.ndarray  # physical clearance d_im + r_uav
    eps_f: np.ndarray  # formation error with the active graph and offsets
    eps_f_per_edge: np.ndarray  # eps_f / |E|
    eps_v: np.ndarray  # (K+1, n) ||v_i - v*||
    track_p: np.ndarray  # (K+1, n) ||p_i - z_i||
    track_v: np.ndarray  # (K+1, n) ||v_i - z_v^i||
    max_pair_offset_error: np.ndarray  # max_ij ||p_i - p_j - δ*_ij||
    speed: np.ndarray  # (K+1, n) ||v_i||

    def as_arrays(self) -> dict[str, np.ndarray]:
        return dict(self.__dict__)


def run_metrics(s: Scenario, t, x, z, z_v, phase) -> RunMetrics:
    """Metrics of states ``x`` (K+1, n, 9) with reference states ``z``, ``z_v`` (K+1, n, 3) or None."""
    p, v = x[..., :3], x[..., 3:6]
    theta = np.asarray(s.nmpc.theta, float)
    obs = s.obstacles_array()
    phase = np.asarray(phase)
    offs = np.stack([ph.offsets_array() for ph in s.phases])[phase]
    n_edges = np.array([len(ph.edges) for ph in s.phases], dtype=float)[phase]
    eps_f = np.zeros(len(t))
    for k, ph in enumerate(s.phases):  # edge lists per phase: no (K+1, n, n) adjacency
        at = phase == k
        if at.any() and ph.edges:
            eps_f[at] = metrics.formation_error_edges(p[at], ph.offsets_array(), ph.edges)
    if z is None:
        tp = tv = np.full(p.shape[:2], np.nan)
    else:
        tp, tv = metrics.tracking_errors(p, v, z, z_v)
    single = s.n_agents == 1  # a lone UAV has no pairs and no formation edges
    return RunMetrics(
        t=np.asarray(t, float),
        min_dij=np.full(len(t), np.inf) if single else metrics.min_pair_distance(p, theta),
        min_dim=metrics.min_obstacle_distance(p, obs, s.scenario.r_uav),
        min_clearance=metrics.min_obstacle_clearance(p, obs),
        eps_f=eps_f,
        eps_f_per_edge=eps_f / np.maximum(n_edges, 1.0),
        eps_v=metrics.velocity_error(v, np.asarray(s.scenario.v_star, float)),
        track_p=tp,
        track_v=tv,
        max_pair_offset_error=np.zeros(len(t)) if single else metrics.max_pair_offset_error(p, offs),
        speed=np.linalg.norm(v, axis=-1),
    )


MAX_LISTED = 20
"""Colliding pairs / (UAV, cylinder) listed in a summary (all are counted)."""


def _finite(x) -> float | None:
    """A JSON-safe number: None where the metric is undefined (no pairs, no obstacles)."""
    return float(x) if np.isfinite(x) else None


def _agg(fn, a, empty=0.0) -> float:
    """``fn(a)`` as a float, ``empty`` for an empty array (a run aborted before its first control step)."""
    a = np.asarray(a)
    return float(fn(a)) if a.size else empty


def healthy_metrics(s: Scenario, result, m: RunMetrics) -> dict:
    """Final metrics of the UAVs that did not stop and of the edges between them (a stop-fault run).

    ``stopped_uav`` (1-based) comes from ``result.info``; empty dict when no UAV stopped. In hover mode the
    stopped UAV is still heard by its graph followers (``held_back_by_stopped``: the healthy UAVs that
    receive from it), so they are pulled towards the hold point; in dropout mode nobody listens to it.
    """
    sid = result.info.get("stopped_uav")
    if not sid:
        return {}
    i = int(sid) - 1
    ph = s.phases[int(result.phase[-1])]
    edges = [(a - 1, b - 1) for a, b in ph.edges if i not in (a - 1, b - 1)]
    q = result.x[-1, :, :3] - ph.offsets_array()
    err = [float(np.linalg.norm(q[b] - q[a])) for a, b in edges]
    healthy = np.delete(np.arange(s.n_agents), i)
    followers = sorted({b for a, b in ph.edges if a == sid})  # 1-based (src, dst): dst hears src
    if result.info.get("stop_mode") == "dropout":
        followers = []
    return {
        "stopped_uav": int(sid),
        "healthy_final_eps_f_per_edge": float(np.sum(err) / max(len(edges), 1)),
        "healthy_final_max_eps_v": _agg(np.max, m.eps_v[-1, healthy]),
        "held_back_by_stopped": followers,
    }


def input_saturation_fraction(u: np.ndarray, angle_max: float, tol: float = 1e-6) -> float:
    """Fraction of UAV-steps of inputs ``u`` (K, n, 4) with phi_ref or theta_ref at its limit ``angle_max`` [rad]
    (within ``tol``): the signature of a bang-bang attitude limit cycle."""
    if u.shape[0] == 0:
        return 0.0
    return float(np.mean(np.any(np.abs(u[..., 1:3]) >= angle_max - tol, axis=-1)))


def summarize(s: Scenario, result, m: RunMetrics | None = None) -> dict:
    """Summary numbers of a finished simulation (what the sweep table and the claims read).

    Parameters
    ----------
    s : Scenario
        The scenario that was simulated.
    result : SimResult
        Its run (:func:`repro.sim.simulate.simulate` or :func:`repro.io.results.load_run`).
    m : RunMetrics, optional
        Precomputed metrics of the run; computed from ``result`` when omitted.

    Returns
    -------
    dict
        JSON-safe numbers: ``min_dij`` (scaled pair distance, safe above 1), ``min_dim`` [m] (to the
        inflated cylinders, safe above 0), final formation and velocity errors, solver counts and timings;
        ``aborted`` / ``abort_reason`` say whether the run stopped early (:func:`repro.sim.simulate.blow_up`), the
        numbers then describing the steps before it; a stop-fault run adds :func:`healthy_metrics`.
    """
    m = m or run_metrics(s, result.t, result.x, result.z, result.z_v, result.phase)
    info = s.scenario
    u = result.u
    p = result.x[..., :3]
    umin, umax = s.model.params().u_min, s.model.params().u_max
    solved = result.status == 0
    out = {
        "plant": s.plant.kind,
        "input_saturation_fraction": input_saturation_fraction(u, s.model.params().angle_max),
        "steps": int(u.shape[0]),
        "n_agents": int(s.n_agents),
        "min_dij": _finite(np.min(m.min_dij)),
        "t_min_dij": float(m.t[np.argmin(m.min_dij)]),
        "min_dim": _finite(np.min(m.min_dim)),
        "t_min_dim": float(m.t[np.argmin(m.min_dim)]) if np.isfinite(np.min(m.min_dim)) else None,
        "min_clearance": _finite(np.min(m.min_clearance)),
        "collisions_uav": int(np.sum(m.min_dij <= 1.0)),
        "collisions_obstacle": int(np.sum(m.min_dim <= 0.0)),  # samples with d_im <= 0
        "final_eps_f": float(m.eps_f[-1]),
        "final_eps_f_per_edge": float(m.eps_f_per_edge[-1]),
        "max_eps_f": float(np.max(m.eps_f)),
        "final_max_eps_v": float(np.max(m.eps_v[-1])),
        "final_max_track_p": float(np.nanmax(m.track_p[-1])),
        "final_max_track_v": float(np.nanmax(m.track_v[-1])),
        "final_max_pair_offset_error": float(m.max_pair_offset_error[-1]),
        "max_speed": float(np.max(m.speed)),
        "v_max": float(info.v_max),
        "box_violation_m": float(max(np.max(np.asarray(info.p_min) - p), np.max(p - np.asarray(info.p_max)), 0.0)),
        "input_box_violation": max(_agg(np.max, umin - u), _agg(np.max, u - umax), 0.0),
        "failed_solves": int(np.sum(result.failed)),
        "inaccurate_solves": int(np.sum(result.status == 1)),
        "fallback_solves": int(np.sum(result.fallback)),
        "solves": int(result.failed.size),
        "solved_fraction": _agg(np.mean, solved, 1.0),
        "max_slack": _agg(np.max, result.max_slack),
        "slack_steps": int(np.sum(result.max_slack > SLACK_TOL)),
        "mean_reciprocal_per_qp": _agg(np.mean, result.n_reciprocal),
        "max_reciprocal_per_qp": int(_agg(np.max, result.n_reciprocal)),
        "median_step_ms": 1e3 * _agg(np.median, result.step_time_s),
        "p95_step_ms": 1e3 * _agg(lambda a: np.percentile(a, 95), result.step_time_s),
        "median_solve_ms": 1e3 * _agg(np.median, result.solve_time_s),
        "p95_solve_ms": 1e3 * _agg(lambda a: np.percentile(a, 95), result.solve_time_s),
        "median_osqp_iterations": _agg(np.median, result.iterations),
        "p95_osqp_iterations": _agg(lambda a: np.percentile(a, 95), result.iterations),
    }
    pairs = metrics.colliding_pairs(p, s.nmpc.theta)
    hits = metrics.colliding_obstacles(p, s.obstacles_array(), info.r_uav) if out["collisions_obstacle"] else []
    out.update(collision_pairs=[[i + 1, j + 1] for i, j in pairs[:MAX_LISTED]], n_collision_pairs=len(pairs),
               collision_obstacles=[[i + 1, m_ + 1] for i, m_ in hits[:MAX_LISTED]], n_collision_obstacles=len(hits))
    out.update(healthy_metrics(s, result, m))
    out.update(aborted=bool(result.info.get("aborted", False)), abort_reason=result.info.get("abort_reason"))
    return out
