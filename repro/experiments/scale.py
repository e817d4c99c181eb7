"""Swarm-size benchmark (``repro bench scale``): wall time per control step for n UAVs in a cylinder field.

For each n a seeded scenario is generated (:mod:`repro.experiments.generators`): a grid formation of n UAVs
(1.5 m spacing; root broadcast + breadth-first chain, Theorem 3.1 checked), each UAV starting
within 0.2 m of its slot, accelerating from hover to +x at 1 m/s towards a random cylinder field
that starts 3 m ahead of the front row (inside the 6 m sensing range). The batched NMPC path runs
the closed loop for ``warmup + steps`` control steps; each step is timed end to end (measurement,
perception with the KD-tree sensing sets, formation law, horizon references, linearisation of all
UAVs, one OSQP solve per UAV, plant integration) and the NMPC part alone is taken from the run's
``step_time_s``.

Every number is measured in one run of this function, side by side; nothing is asserted. The
real-time target is 100 UAVs at >= 3x real time: <= 16.7 ms per 50 ms control step, on one core,
linear in n. ``backend`` picks the QP backend (``solver.backend``) of every run.

Its figure is :func:`repro.plotting.bench.scale_figure`, drawn from the numbers this returns.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import time
from pathlib import Path

import numpy as np

from repro.experiments import generators
from repro.io.config import load_scenario, scenario_from_dict

__all__ = ["BASE_SCENARIO", "TARGET_MS_PER_STEP", "scale_scenario", "scale_benchmark", "growth"]

BASE_SCENARIO = Path(__file__).resolve().parents[2] / "configs" / "scenarios" / "hexagon.toml"
"""Model, law, NMPC and solver settings of the benchmark: the paper's (Table I) via the hexagon scenario."""
TARGET_MS_PER_STEP = 50.0 / 3.0
"""The target: 100 UAVs at >= 3x real time, i.e. <= 16.7 ms per 50 ms control step."""
SPACING_M = 1.5
"""Grid spacing of the formation [m] (the hexagon's)."""
JITTER_M = 0.2
"""Start positions: each UAV within +-0.2 m of its slot, so min d_ij >= (1.5 - 0.4) / 0.6 > 1 at t = 0."""
OBSTACLE_DENSITY = 0.03
"""Cylinders per m^2 of the field (the hexagon field has about 0.05 over its corridor)."""


def scale_scenario(n: int, seed: int = 0, steps: int = 40, base=None):
    """The benchmark scenario of ``n`` UAVs (validated :class:`~repro.core.scenario.Scenario`)."""
    base = base or load_scenario(BASE_SCENARIO, {"sim.duration": max(steps, 1) * 0.05,
                                                 "scenario.snapshot_times": []})
    rng = np.random.default_rng([seed, n])
    half = (math.ceil(math.sqrt(n)) - 1) * SPACING_M / 2  # half-width of the grid formation
    field_y = half + 4.0
    data = generators.random_scenario(
        base, rng, n=n,
        positions={"kind": "formed", "jitter": JITTER_M},
        formation={"kind": "grid", "spacing": SPACING_M},
        obstacles={"density": OBSTACLE_DENSITY, "x_range": [half + 3.0, half + 33.0],
                   "y_range": [-field_y, field_y]},
    )
    data["scenario"]["name"] = f"scale_{n}"
    data["scenario"]["p_min"][1] = min(data["scenario"]["p_min"][1], -field_y)
    data["scenario"]["p_max"][1] = max(data["scenario"]["p_max"][1], field_y)
    data["scenario"]["snapshot_times"] = []
    return scenario_from_dict(data, source=f"scale_scenario(n={n}, seed={seed})")


def scale_benchmark(ns=(7, 25, 50, 100), steps: int = 40, seed: int = 0, *, warmup: int = 10,
                    one_core: bool = True, backend: str = "osqp", workers: int = 1) -> dict:
    """Time the batched closed loop for every swarm size in ``ns``.

    Parameters
    ----------
    ns : sequence of int
        Swarm sizes.
    steps : int
        Measured control steps per size (after ``warmup`` unmeasured ones).
    seed : int
        Seed of the generated scenarios.
    one_core : bool
        Pin this process to one CPU while measuring (restored afterwards; Linux only).
    backend : {"osqp", "daqp"}
        The QP backend of every run.
    workers : int
        Processes of the on-board step (``simulate(..., workers=...)``); with more than one, ``one_core``
        is ignored (the processes are to use the cores).

    Returns
    -------
    dict
        ``rows``: one dict per n (median / p95 ms per control step, ms per UAV, NMPC-only ms, the
        real-time factor h / median step, obstacles, failed and fallback solves); ``loglog_slope``
        of median step time against n (1 = linear); ``linear_fit_ms`` (intercept, per-UAV slope);
        ``target`` (the 100-UAV check against :data:`TARGET_MS_PER_STEP`).
    """
    from repro.sim.simulate import simulate
    from repro.solvers import make_backend

    affinity = None
    if one_core and workers <= 1 and hasattr(os, "sched_setaffinity"):
        affinity = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {min(affinity)})
    rows = []
    try:
        for n in ns:
            total = warmup + steps
            s = scale_scenario(int(n), seed=seed, steps=total)
            s = dataclasses.replace(s, solver=dataclasses.replace(s.solver, backend=backend))
            stamps = []
            t_start = time.perf_counter()
            res = simulate(s, make_backend, steps=total, batched=True, workers=workers,
                           progress=lambda k, K: stamps.append(time.perf_counter()))  # noqa: B023
            step_s = np.diff(np.concatenate([[t_start], stamps]))[warmup:]
            nmpc_s = res.step_time_s[warmup:].sum(axis=1)  # step_time_s is the controller wall / n
            h = s.nmpc.h
            med = float(np.median(step_s))
            rows.append({
                "n": int(n),
                "median_ms_per_step": 1e3 * med,
                "p95_ms_per_step": 1e3 * float(np.percentile(step_s, 95)),
                "max_ms_per_step": 1e3 * float(step_s.max()),
                "median_ms_per_uav": 1e3 * med / n,
                "median_nmpc_ms_per_step": 1e3 * float(np.median(nmpc_s)),
                "realtime_factor": h / med,
                "obstacles": int(s.obstacles_array().shape[0]),
                "mean_neighbours_in_range": float(np.mean(_neighbours_in_range(res.x,
                                                                                s.nmpc.sensing_radius))),
                "failed_solves": int(res.failed[warmup:].sum()),
                "fallback_solves": int(res.fallback[warmup:].sum()),
                "inputs_sha256": hashlib.sha256(np.ascontiguousarray(res.u).tobytes()).hexdigest(),
            })
    finally:
        if affinity is not None:
            os.sched_setaffinity(0, affinity)
    out = {"steps": steps, "warmup": warmup, "seed": seed, "one_core": bool(affinity is not None),
           "backend": backend, "workers": int(workers), "rows": rows} | growth(rows)
    big = [r for r in rows if r["n"] == 100]
    if big:
        out["target"] = {"n": 100, "target_ms_per_step": TARGET_MS_PER_STEP,
                         "median_ms_per_step": big[0]["median_ms_per_step"],
                         "realtime_factor": big[0]["realtime_factor"],
                         "met": bool(big[0]["median_ms_per_step"] <= TARGET_MS_PER_STEP)}
    return out


def growth(rows: list[dict]) -> dict:
    """How the median step time grows with n: ``loglog_slope`` (1 = linear) and ``linear_fit_ms``
    (intercept, per-UAV slope), least squares over ``rows`` (empty with fewer than two sizes)."""
    if len(rows) < 2:
        return {}
    n_arr = np.array([r["n"] for r in rows], dtype=float)
    t_arr = np.array([r["median_ms_per_step"] for r in rows])
    slope, intercept = np.polyfit(n_arr, t_arr, 1)
    return {"loglog_slope": float(np.polyfit(np.log(n_arr), np.log(t_arr), 1)[0]),
            "linear_fit_ms": {"intercept": float(intercept), "per_uav": float(slope)}}


def _neighbours_in_range(x: np.ndarray, radius: float) -> np.ndarray:
    """Mean number of other UAVs within ``radius`` per UAV, at each sample (the QP's neighbour load)."""
    from scipy.spatial import cKDTree

    counts = []
    for p in x[:, :, :3]:
        tree = cKDTree(p)
        counts.append(np.mean([len(c) - 1 for c in tree.query_ball_point(p, radius)]))
    return np.asarray(counts)
