"""Metric time series and summary numbers of a run (SPEC §1.19), from arrays only.

Used alike for simulated runs and replayed logs, so "simulated" and "replayed" figures cannot
drift apart. Pure: no files, no plots.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from repro import metrics
from repro.config import Scenario
from repro.topology import Digraph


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


def phase_arrays(s: Scenario, phase: np.ndarray):
    """Per-sample offsets (K+1, n, 3), adjacency (K+1, n, n) and edge counts (K+1,) of the active phase."""
    n = s.n_agents
    offs = np.stack([ph.offsets_array() for ph in s.phases])
    adj = np.stack([Digraph.from_edges(n, ph.edges).adjacency for ph in s.phases])
    n_edges = np.array([len(ph.edges) for ph in s.phases], dtype=float)
    return offs[phase], adj[phase], n_edges[phase]


def run_metrics(s: Scenario, t, x, z, z_v, phase) -> RunMetrics:
    """Metrics of states ``x`` (K+1, n, 9) with reference states ``z``, ``z_v`` (K+1, n, 3) or None."""
    p, v = x[..., :3], x[..., 3:6]
    theta = np.asarray(s.nmpc.theta, float)
    obs = s.obstacles_array()
    offs, adj, n_edges = phase_arrays(s, np.asarray(phase))
    eps_f = metrics.formation_error(p, offs, adj)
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


def _finite(x) -> float | None:
    """A JSON-safe number: None where the metric is undefined (no pairs, no obstacles)."""
    return float(x) if np.isfinite(x) else None


def summarize(s: Scenario, result, m: RunMetrics | None = None) -> dict:
    """Summary numbers of a finished simulation (what the sweep table and the claims read).

    Parameters
    ----------
    s : Scenario
        The scenario that was simulated.
    result : SimResult
        Its run (:func:`repro.simulate.simulate` or :func:`repro.results.load_run`).
    m : RunMetrics, optional
        Precomputed metrics of the run; computed from ``result`` when omitted.

    Returns
    -------
    dict
        JSON-safe numbers: ``min_dij`` (scaled pair distance, safe above 1), ``min_dim`` [m] (to the
        inflated cylinders, safe above 0), final formation and velocity errors, solver counts and timings.
    """
    m = m or run_metrics(s, result.t, result.x, result.z, result.z_v, result.phase)
    info = s.scenario
    u = result.u
    p = result.x[..., :3]
    umin, umax = s.model.params().u_min, s.model.params().u_max
    solved = result.status == 0
    return {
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
        "input_box_violation": float(max(np.max(umin - u), np.max(u - umax), 0.0)),
        "failed_solves": int(np.sum(result.failed)),
        "inaccurate_solves": int(np.sum(result.status == 1)),
        "fallback_solves": int(np.sum(result.fallback)),
        "solves": int(result.failed.size),
        "solved_fraction": float(np.mean(solved)),
        "max_slack": float(np.max(result.max_slack)),
        "slack_steps": int(np.sum(result.max_slack > 1e-4)),
        "mean_reciprocal_per_qp": float(np.mean(result.n_reciprocal)),
        "max_reciprocal_per_qp": int(np.max(result.n_reciprocal)),
        "median_step_ms": float(1e3 * np.median(result.step_time_s)),
        "p95_step_ms": float(1e3 * np.percentile(result.step_time_s, 95)),
        "median_solve_ms": float(1e3 * np.median(result.solve_time_s)),
        "p95_solve_ms": float(1e3 * np.percentile(result.solve_time_s, 95)),
        "median_osqp_iterations": float(np.median(result.iterations)),
        "p95_osqp_iterations": float(np.percentile(result.iterations, 95)),
    }
