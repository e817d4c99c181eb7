"""NMPC benchmark cases (``repro bench nmpc``): fixed closed loops measured per UAV step.

*single*: one UAV, Table I model, Euler plant = prediction model, flying a +x reference at 1 m/s
past two cylinders (radius used directly as r_o) and two UAVs that really fly at constant velocity;
r̂ = 0 and a reciprocal constraint at every horizon step; 30 warm-up steps, then 200 measured.
*hexagon*: the 7-UAV hexagon scenario, 200 steps, batched and per-UAV paths.
Every path runs with each QP backend (``solver.backend``: OSQP on the sparse QP, DAQP on the
input-condensed one). :func:`run_probe` runs an external yardstick script, not part of this
repository, in the same benchmark run when it is present, so times can be reported as ratios to it.

The functions return plain dicts of numbers; the CLI writes JSON and BENCHMARKS.md.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from pathlib import Path
from unittest import mock

import numpy as np

from repro.core import dynamics, metrics
from repro.core.rti import ControllerInput, RTIController
from repro.core.scenario import NMPCConfig, SolverConfig
from repro.io.config import load_scenario
from repro.sim.simulate import simulate

SINGLE = {
    "x0": [0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    "v_max": 2.0,
    "p_min": [-2.0, -3.0, 0.3],
    "p_max": [20.0, 3.0, 3.0],
    "cylinders": [[3.0, 0.15, 0.5], [6.5, -0.20, 0.6]],  # (x, y, r_o)
    "others_p0": [[0.0, -1.2, 1.0], [4.8, 3.84, 1.1]],
    "others_v": [[1.0, 0.0, 0.0], [0.0, -0.8, 0.0]],
    "warmup": 30,
    "steps": 200,
}


def single_nmpc(**changes) -> NMPCConfig:
    """The *single* case's NMPC settings: r̂ = 0 (M_r = 0), a reciprocal constraint at every stage, no
    speed margin (the exact constraint of the comparison runs), plus ``changes``."""
    return dataclasses.replace(NMPCConfig(), m_r=0, reciprocal_mode="horizon", speed_margin=0.0, **changes)


@contextlib.contextmanager
def single_steps(quick: bool):
    """Shorter *single* loop (5 warm-up and 25 measured steps) for ``quick``: a smoke test of a benchmark, not a
    measurement. Does nothing when ``quick`` is false."""
    if not quick:
        yield
        return
    with mock.patch.dict(SINGLE, {"warmup": 5, "steps": 25}):
        yield


def _stage_cost(x, u, x_ref, u_ref, q, qu):
    dx, du = x - x_ref, u - u_ref
    return float(np.sum(dx * dx * q) + np.sum(du * du * qu))


def warm_kernels() -> None:
    """Compile or load every compiled kernel of the controller once in this process, before anything is
    timed: a short closed loop of each backend, per UAV and batched (the condensed fallback of the OSQP
    path is first used at its first unfinished QP, which may come after a case's warm-up steps)."""
    global _WARM
    if _WARM:
        return
    _WARM = True
    for backend in ("daqp", "osqp"):
        run_single(solver=with_backend(None, backend), warmup=0, steps=1)
        run_hexagon(True, steps=2, overrides={"solver.backend": backend})


_WARM = False


def run_single(solver: SolverConfig | None = None, nmpc: NMPCConfig | None = None, backend_factory=None,
               params=None, *, warmup: int | None = None, steps: int | None = None) -> dict:
    """Closed loop of the *single* case; per-step wall time of the whole controller step.

    ``warmup`` and ``steps`` (unmeasured and measured steps) default to the case's 30 and 200. The
    compiled kernels are warmed first (:func:`warm_kernels`).
    """
    from repro.solvers import make_backend

    warm_kernels()

    c = SINGLE | {k: v for k, v in (("warmup", warmup), ("steps", steps)) if v is not None}
    solver = solver or SolverConfig()
    nmpc = nmpc or single_nmpc()
    params = params or dynamics.QuadrotorParams()
    ctrl = RTIController(batch=1, params=params, nmpc=nmpc, solver=solver, p_min=c["p_min"], p_max=c["p_max"],
                         v_max=c["v_max"], n_obstacles=len(c["cylinders"]), n_neighbours=len(c["others_p0"]),
                         backend_factory=backend_factory or make_backend)
    h, N = nmpc.h, nmpc.horizon
    q, qu = np.asarray(nmpc.q_diag, float), np.asarray(nmpc.qu_diag, float)
    u_ref = np.array([params.g, 0.0, 0.0, 0.0])
    x = np.asarray(c["x0"], float)
    op0, ov = np.asarray(c["others_p0"], float), np.asarray(c["others_v"], float)
    cyl = np.asarray(c["cylinders"], float)
    total = c["warmup"] + c["steps"]
    times, iters, costs, slack, fails, xs = [], [], [], [], [], [x.copy()]
    for k in range(total):
        t = k * h
        x_ref = np.zeros((1, N + 1, 9))
        x_ref[0, :, 0] = t + np.arange(N + 1) * h
        x_ref[0, :, 2] = 1.0
        x_ref[0, :, 3] = 1.0
        inp = ControllerInput(x=x[None], x_ref=x_ref, u_ref=u_ref[None], obstacles=cyl[None],
                              obstacle_used=np.ones((1, len(cyl)), bool), others_p=(op0 + t * ov)[None],
                              others_v=ov[None], others_used=np.ones((1, len(op0)), bool))
        t0 = time.perf_counter()
        out = ctrl.step(inp)
        wall = time.perf_counter() - t0
        u = out.u[0]
        if k >= c["warmup"]:
            times.append(wall)
            iters.append(int(out.stats.iterations[0]))
            costs.append(_stage_cost(x, u, x_ref[0, 0], u_ref, q, qu))
            slack.append(float(out.stats.max_slack[0]))
            fails.append(bool(out.stats.failed[0]))
        x = dynamics.euler_step(x, u, h, params)
        xs.append(x.copy())
    xs = np.asarray(xs)
    p = xs[:, None, :3]
    others = (op0[None] + np.arange(total + 1)[:, None, None] * h * ov[None])  # (T, 2, 3)
    dij = np.linalg.norm((p - others) / np.asarray(nmpc.theta), axis=-1).min()
    clearance = (np.linalg.norm(p[:, :, :2] - cyl[None, :, :2], axis=-1) - cyl[None, :, 2]).min()
    return _timing_summary(times, iters) | {
        "cost": float(np.sum(costs)),
        "failed_solves": int(np.sum(fails)),
        "max_slack": float(np.max(slack)),
        "min_clearance_m": float(clearance),
        "min_dij": float(dij),
        "max_speed": float(np.linalg.norm(xs[:, 3:6], axis=1).max()),
    }


def _timing_summary(times, iters) -> dict:
    t = 1e3 * np.asarray(times)
    return {
        "median_ms": float(np.median(t)),
        "p95_ms": float(np.percentile(t, 95)),
        "max_ms": float(np.max(t)),
        "median_iterations": float(np.median(iters)),
        "p95_iterations": float(np.percentile(iters, 95)),
        "max_iterations": int(np.max(iters)),
        "samples": int(len(t)),
    }


#: the yardstick probe (not part of the repository): ``$REPRO_PROBE`` if set, else this path relative to the
#: repository root, where the project's shared benchmark checkout sits beside it; absent means "skip with a note"
PROBE = Path("..", "shared", "bench", "osqp_rti_probe.py")
PROBE_ENV = "REPRO_PROBE"


def run_probe(root: str | Path = ".", timeout_s: float = 600.0) -> dict:
    """Run the yardstick probe (a plain one-UAV OSQP RTI, eps 1e-4) once; its per-step timing.

    Returns ``{"median_ms": ..., "p95_ms": ...}``, or ``{"note": ...}`` when the probe is absent or
    fails (the benchmark then reports absolute times only). The probe is run as a separate Python
    process of this benchmark run, on the same interpreter, and its JSON read back (data only).
    """
    import json
    import os
    import subprocess
    import sys
    import tempfile

    script = Path(os.environ[PROBE_ENV]).resolve() if os.environ.get(PROBE_ENV) else (Path(root) / PROBE).resolve()
    if not script.is_file():
        return {"note": f"yardstick probe not found at {script}: ratios to it skipped"}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "probe.json"
        try:
            subprocess.run([sys.executable, str(script), "--configs", "eps1e-4", "--json", str(out)], check=True,
                           capture_output=True, timeout=timeout_s, cwd=script.parent)
            res = json.loads(out.read_text())["results"][0]["per_step_total"]
        except (OSError, ValueError, KeyError, IndexError, subprocess.SubprocessError) as exc:
            return {"note": f"yardstick probe {script} failed ({type(exc).__name__}): ratios to it skipped"}
    return {"median_ms": float(res["median_ms"]), "p95_ms": float(res["p95_ms"]), "script": script.name}


#: a fresh interpreter's first use of the compiled kernels: one single-case step per backend and one plant step
_FIRST_USE = """
import sys, time
t0 = time.perf_counter()
from repro.benchmarks import nmpc
from repro.core import dynamics
for backend in ("daqp", "osqp"):
    nmpc.run_single(solver=nmpc.with_backend(None, backend), warmup=0, steps=1)
dynamics.rk4_step(dynamics.np.zeros(9), dynamics.np.array([9.81, 0.0, 0.0, 0.0]), 0.05, dynamics.QuadrotorParams())
sys.stdout.write(repr(time.perf_counter() - t0))
"""


def kernel_compile_time(timeout_s: float = 600.0) -> dict:
    """Seconds a fresh process needs for its first controller steps: ``compile_s`` with an empty numba
    cache (what a machine pays once: the kernels are compiled and written to the cache) and
    ``cached_s`` with that cache (what every later process pays: the kernels are loaded).

    Each is measured in a separate interpreter given its own cache directory (``NUMBA_CACHE_DIR``), so
    neither touches the package's cache; both include the imports. The benchmark's timed steps come
    after warm-up steps in an already warm process, so neither is part of its medians.
    """
    import os
    import subprocess
    import sys
    import tempfile

    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = os.environ | {"NUMBA_CACHE_DIR": cache}
        for key in ("compile_s", "cached_s"):
            try:
                done = subprocess.run([sys.executable, "-c", _FIRST_USE], env=env, capture_output=True, text=True,
                                      timeout=timeout_s, check=True)
                out[key] = float(done.stdout.strip())
            except (OSError, ValueError, subprocess.SubprocessError) as exc:
                return {"note": f"kernel compile time not measured ({type(exc).__name__})"}
    return out


def with_backend(solver: SolverConfig | None, backend: str) -> SolverConfig:
    """``solver`` (default settings if None) with ``backend`` as its QP backend."""
    return dataclasses.replace(solver or SolverConfig(), backend=backend)


def run_hexagon(batched: bool, config: str = "configs/scenarios/hexagon.toml", steps: int = 200,
                overrides=None) -> dict:
    """The hexagon scenario for ``steps`` steps; per-UAV step time = controller wall time / n (after
    :func:`warm_kernels`)."""
    from repro.solvers import make_backend

    warm_kernels()
    s = load_scenario(config, overrides=overrides)
    res = simulate(s, make_backend, steps=steps, batched=batched)
    p = res.x[..., :3]
    theta = np.asarray(s.nmpc.theta, float)
    obs = s.obstacles_array()
    q, qu = np.asarray(s.nmpc.q_diag, float), np.asarray(s.nmpc.qu_diag, float)
    # closed-loop cost against the reference model's own states (the NMPC's tracking target)
    dz = np.concatenate([p[:-1] - res.z[:-1], res.x[:-1, :, 3:6] - res.z_v[:-1]], axis=-1)
    cost = float(np.sum(dz * dz * q[:6]) + np.sum((res.u[..., 0] - s.model.g) ** 2 * qu[0]))
    out = _timing_summary(res.step_time_s.ravel(), res.iterations.ravel())
    return out | {
        "cost": cost,
        "failed_solves": int(res.failed.sum()),
        "max_slack": float(res.max_slack.max()),
        "min_clearance_m": float(metrics.min_obstacle_distance(p, obs, s.scenario.r_uav).min()) if obs.size else None,
        "min_dij": float(metrics.min_pair_distance(p, theta).min()),
        "n_agents": s.n_agents,
    }
