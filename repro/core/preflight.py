"""What must hold before a run starts: a convergent reference model, a possible start, a feasible size.

Three classes of problem are refused here, each with a one-line reason:

- **divergence**: the reference model (eq. 3-5) provably does not converge for a phase's graph,
  ``gamma`` and ``h`` (no directed spanning tree, ``gamma h >= 1``, or an eigenvalue of Xi other
  than the simple 1 with ``|lambda| >= 1``). The reason is :func:`repro.core.convergence.convergence_problem`'s,
  the same criterion ``repro check`` prints. An explicit ``allow_divergent`` flies it anyway.
- **impossible start**: two UAVs with ``d_ij = ||Theta^-1 (p_i - p_j)|| < 1`` at t = 0, or a UAV
  inside an inflated cylinder (``d_im < 0``, radius ``R_cyl + r_uav``). Found with KD-trees in
  O(n log n), never with an n x n distance matrix.
- **size**: the memory and work of the run are estimated from n, N, duration / h and the plant
  sub-steps before anything is allocated (:func:`estimate`), and refused beyond
  :data:`MEMORY_LIMIT_BYTES`, :data:`WORK_LIMIT_S` or :data:`MAX_STEPS` with the estimate and what
  to change. The controller's compute rate is not a constant of this module: the caller passes the one
  ``repro bench scale`` measured (:func:`repro.io.bench_rates.seconds_per_uav_step`), and without a
  measurement the work is not estimated (nor judged).

Pure: numpy and scipy only; no files, no prints. Errors are :class:`~repro.errors.ConfigError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from repro.core.convergence import convergence_problem
from repro.core.topology import Digraph
from repro.errors import ConfigError

__all__ = [
    "MAX_STEPS",
    "MEMORY_LIMIT_BYTES",
    "WORK_LIMIT_S",
    "SizeEstimate",
    "estimate",
    "require_feasible_size",
    "start_problem",
    "divergence_problem",
    "require_convergent",
]

MAX_STEPS = 2_000_000
"""Largest number of control steps ``sim.duration / nmpc.h`` of one run (about 28 h of flight at 50 ms)."""

MEMORY_LIMIT_BYTES = 8 * 2**30
"""Largest estimated memory of one run, 8 GiB: a third of the 24 GB machine the toolkit is tested on."""

WORK_LIMIT_S = 24 * 3600.0
"""Largest estimated compute of one run on one core, 24 h."""

COLD_START_S_PER_UAV = 0.04
"""Extra controller time per UAV of the first control steps at N = 10 [s]: OSQP starts cold (770 iterations on
average at step 1, 17 from step 15 on). Measured with ``scale_scenario(100)`` over 30 steps on this 2-core
machine under load (the first ten steps took 39 ms per UAV more than ten steady ones); a 3000-UAV run of 10
steps took 178-194 s of wall time at ~40 % of a core (estimate: 130 s of compute)."""

SECONDS_PER_PLANT_SUBSTEP = 2e-6
"""Plant time per UAV and RK4 sub-step [s] (four vectorised right-hand sides of the 9-state model)."""

_BYTES_PER_UAV_STEP = 8 * (9 + 3 + 3 + 4 + 3 + 10 + 4)
"""Recorded arrays per UAV and step: x, z, z_v, u, u_f, ten solver statistics, four metric series."""

_BYTES_PER_UAV_STAGE = 32 * 2**10
"""Controller memory per UAV and horizon stage: the QP's sparse matrices, OSQP's workspace and the
linearisation buffers. Measured: a 3000-UAV run (N = 10, 10 steps) peaked at 1.05-1.26 GiB resident."""
_BYTES_BASE = 200 * 2**20
"""The interpreter with numpy, scipy and OSQP loaded."""


@dataclass(frozen=True)
class SizeEstimate:
    """Estimated size of one run (before it starts).

    Attributes
    ----------
    steps : float
        Control steps ``duration / h`` (a float: it may be astronomically large).
    memory_bytes : float
        Recorded arrays + controllers + the dense n x n graph matrices that remain (one per phase) +
        the per-UAV neighbour views when measurement drops are on.
    work_s : float
        Compute on one core [s] (:data:`COLD_START_S_PER_UAV`, the measured controller time per UAV-step,
        :data:`SECONDS_PER_PLANT_SUBSTEP`); NaN when no controller rate was measured.
    """

    steps: float
    memory_bytes: float
    work_s: float

    def describe(self) -> str:
        work = ("compute not estimated (no `repro bench scale` measurement)" if math.isnan(self.work_s)
                else f"{_duration(self.work_s)} of compute on one core")
        return f"{_count(self.steps)} control steps, about {_bytes(self.memory_bytes)} of memory and {work}"


def estimate(n: int, horizon: int, duration: float, h: float, substeps: int, n_phases: int = 1,
             drops: bool = False, seconds_per_uav_step: float | None = None) -> SizeEstimate:
    """Memory and work of a run of ``n`` UAVs, horizon ``N``, ``duration / h`` steps, ``substeps`` RK4 sub-steps.

    work = n (c_cold N/10 + steps (s_uav N/10 + s_plant substeps)), with ``s_uav`` the measured controller time
    per UAV-step at N = 10, scaled linearly in N (the QP has 13 N variables and the solvers' work per
    iteration is linear in its nonzeros): an order of magnitude, not a promise.

    Parameters
    ----------
    n, horizon, substeps : int
    duration, h : float
        [s].
    n_phases : int
        Formation phases (each keeps one dense (n, n) adjacency).
    drops : bool
        Measurement drops on: every UAV keeps a (n, 3) view of the others (two (n, n, 3) arrays).
    seconds_per_uav_step : float, optional
        Measured controller time per UAV and control step at N = 10 [s]; None: the work is NaN (not estimated).
    """
    steps = float(duration) / float(h)
    nf, hf, sf = float(n), float(horizon), float(substeps)
    dense = 8.0 * nf * nf * (n_phases + 1)  # adjacency per phase + the Laplacian of the convergence check
    if drops:
        dense += 8.0 * nf * nf * 3 * 3  # p, v views and the view distances
    memory = _BYTES_BASE + (steps + 1.0) * nf * _BYTES_PER_UAV_STEP + nf * hf * _BYTES_PER_UAV_STAGE + dense
    per_stage = max(hf, 1.0) / 10.0
    if seconds_per_uav_step is None:
        work = math.nan
    else:
        work = nf * (COLD_START_S_PER_UAV * per_stage
                     + steps * (float(seconds_per_uav_step) * per_stage + SECONDS_PER_PLANT_SUBSTEP * sf))
    return SizeEstimate(steps=steps, memory_bytes=memory, work_s=work)


def require_feasible_size(s, seconds_per_uav_step: float | None = None) -> SizeEstimate:
    """Raise :class:`ConfigError` when scenario ``s`` is beyond :data:`MAX_STEPS`, the memory or the work limit.

    The message gives the estimate and what to change (n_agents, nmpc.horizon, sim.duration, nmpc.h,
    sim.substeps). ``seconds_per_uav_step`` as in :func:`estimate` (the work limit is judged only with it).
    """
    e = estimate(s.n_agents, s.nmpc.horizon, s.sim.duration, s.nmpc.h, s.sim.substeps, len(s.phases),
                 s.faults.drop_probability > 0, seconds_per_uav_step)
    fix = ("reduce scenario.n_agents, nmpc.horizon, sim.duration or sim.substeps, or raise nmpc.h")
    if not e.steps <= MAX_STEPS:
        raise ConfigError(f"sim.duration / nmpc.h = {s.sim.duration:g} / {s.nmpc.h:g}: {e.describe()}; the "
                          f"limit is {_count(MAX_STEPS)} control steps per run; shorten sim.duration or raise "
                          f"nmpc.h")
    if not e.memory_bytes <= MEMORY_LIMIT_BYTES:
        raise ConfigError(f"run size: {e.describe()}; the memory limit is {_bytes(MEMORY_LIMIT_BYTES)}; {fix}")
    if not math.isnan(e.work_s) and not e.work_s <= WORK_LIMIT_S:
        raise ConfigError(f"run size: {e.describe()}; the compute limit is {_duration(WORK_LIMIT_S)}; {fix}")
    return e


def start_problem(p0, theta, obstacles, r_uav: float) -> str | None:
    """Why the start positions are impossible (one line, 1-based UAV ids), or None when they are possible.

    Parameters
    ----------
    p0 : array_like, shape (n, 3)
        Initial positions [m].
    theta : array_like, shape (3,)
        Safety ellipsoid semi-axes [m]: a pair collides when ``||Theta^-1 (p_i - p_j)|| < 1``.
    obstacles : array_like, shape (m, 3)
        Cylinders ``(x, y, R_cyl)`` [m]; a UAV collides when ``||L_o p_i - p_o|| < R_cyl + r_uav``.
    r_uav : float
        UAV radius [m].
    """
    p0 = np.asarray(p0, dtype=float).reshape(-1, 3)
    obs = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    if obs.size:
        reach = obs[:, 2] + r_uav
        near = cKDTree(obs[:, :2]).query_ball_point(p0[:, :2], r=float(reach.max()))
        for i, cand in enumerate(near):
            if not cand:
                continue
            cand = np.asarray(cand)
            d = np.linalg.norm(p0[i, :2] - obs[cand, :2], axis=1) - reach[cand]
            if d.min() < 0:
                m = int(cand[np.argmin(d)])
                return (f"UAV {i + 1} starts at {_xyz(p0[i])} inside cylinder {m + 1} (centre ({obs[m, 0]:g}, "
                        f"{obs[m, 1]:g}), R_cyl + r_uav = {reach[m]:g} m): d_im = {d.min():.3g} m < 0")
    if p0.shape[0] >= 2:
        scaled = p0 / np.asarray(theta, dtype=float)
        dist, idx = cKDTree(scaled).query(scaled, k=2)
        i = int(np.argmin(dist[:, 1]))
        d_min = float(dist[i, 1])
        if d_min < 1.0:
            other = int(idx[i, 1]) if idx[i, 1] != i else int(idx[i, 0])  # duplicates: self may come second
            i, j = sorted((i, other))
            return (f"UAVs {i + 1} and {j + 1} start at {_xyz(p0[i])} and {_xyz(p0[j])}: d_ij = "
                    f"||Theta^-1 (p_i - p_j)|| = {d_min:.3g} < 1, a collision at t = 0")
    return None


def divergence_problem(s) -> str | None:
    """Why the reference model of some phase of ``s`` provably does not converge, or None (first phase found)."""
    for k, ph in enumerate(s.phases):
        why = convergence_problem(Digraph.from_edges(s.n_agents, ph.edges), s.law.gamma, s.nmpc.h)
        if why is not None:
            return f"phases[{k}] ({ph.name}): the reference model does not converge: {why}"
    return None


def require_convergent(s, allow_divergent: bool = False) -> None:
    """Raise :class:`ConfigError` with :func:`divergence_problem`'s reason unless ``allow_divergent``."""
    if not allow_divergent and (why := divergence_problem(s)):
        raise ConfigError(f"{s.source or s.name}: {why}; refused (pass --allow-divergent, or allow_divergent = "
                          f"true in a sweep, to fly it anyway)")


def _xyz(p) -> str:
    return "(" + ", ".join(f"{x:g}" for x in p) + ")"


def _count(x: float) -> str:
    return f"{x:.3g}" if x >= 1e6 else f"{int(x)}"


def _bytes(b: float) -> str:
    if not math.isfinite(b):
        return "inf bytes"
    for unit, size in (("PiB", 2**50), ("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if b >= size:
            return f"{b / size:.3g} {unit}"
    return f"{b:.0f} bytes"


def _duration(s: float) -> str:
    if not math.isfinite(s):
        return "inf s"
    for unit, size in (("years", 365.25 * 86400), ("days", 86400), ("h", 3600), ("min", 60)):
        if s >= size:
            return f"{s / size:.3g} {unit}"
    return f"{s:.3g} s"
