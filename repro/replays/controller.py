"""Open-loop controller replay: what every UAV's controller would have commanded at every logged step.

At every grid step the logged states of all UAVs go into :class:`repro.sim.simulate.Swarm` exactly
as simulated measurements would (each UAV perceives its neighbours, computes its own u_f, builds its
horizon reference from its own reference model and solves its NMPC, warm-started from its previous
plan); each reference model then advances with its own u_f. What the controller *would have
commanded* is recorded with its solver statistics and the number of active constraints per family
(QP duals above :data:`ACTIVE_DUAL_TOL`), and the commanded tilt is compared with the logged
attitude (and with the attitude reference the logged attitude implies through (1c)-(1d)). In an
open loop an error in the reference velocity never decays (z_v integrates u_f, and the logged
velocities do not respond to z): an estimate whose integral is off by 1 mm puts z_v off by
2 gamma x 1 mm = 4 mm/s, and z then drifts 0.12 m in 30 s away from a flight that followed its own
reference. Hence:

- ``reference_init = "fit"`` (default): z[0], z_v[0] are fitted so that the replayed references
  follow the logged positions best over the first ``reference_fit_s`` seconds
  (:func:`fit_reference_start`); a start found to within one frame (10 ms) would otherwise already
  put z_v[0] off by each UAV's start-up acceleration x 10 ms. ``"rest"``: z = p, z_v = 0 (A2, exact
  when the start is exact); ``"logged"``: z = p, z_v = v.
- ``reference_resync_s`` > 0 re-anchors every reference model to the logged state every so many
  seconds (0 = never, the literal open loop). The summary reports the drift max ||z - p||.
- A step at which some UAV's state is missing is skipped (no NMPC solve, NaN in the outputs); over
  it the reference models advance with u_f from states bridged linearly across the gap.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from repro.core import reference
from repro.core.scenario import Scenario
from repro.io.replay_config import ReplayConfig
from repro.replays.nanstats import last_finite, nan_max, nan_median, nan_pct
from repro.replays.states import ReplayStates

__all__ = ["ACTIVE_DUAL_TOL", "CONSTRAINT_FAMILIES", "ControllerReplay", "controller_replay", "controller_summary",
           "fit_reference_start", "reference_drift", "reference_init_mode", "tilt"]

ACTIVE_DUAL_TOL = 10.0
"""A QP row counts as active when its OSQP dual |y| exceeds this many times ``solver.eps_abs``
(1e-4 with the default 1e-5). OSQP stops when the dual residual is about eps_abs, so a smaller
dual cannot be told from zero. On 120 steps of the hardware-like run, of the input-bound duals 91 %
were below 1e-9, 6.6 % in (1e-9, 1e-6], 0.6 % in (1e-6, 1e-3] and 1.7 % (the clearly active ones)
above 1e-3."""

CONSTRAINT_FAMILIES = ("inputs", "area", "speed", "obstacle", "reciprocal")
"""QP row blocks of :mod:`repro.core.qp` whose activity the controller replay counts."""


@dataclass
class ControllerReplay:
    """What each UAV's controller would have commanded at every logged step (open loop).

    ``t`` (K,); per step and UAV: ``u`` (K, n, 4), ``u_f`` (K, n, 3), the reference model ``z``,
    ``z_v`` (K+1, n, 3), ``status`` (K, n) int codes of :class:`repro.solvers.QPStatus` (-1: step
    skipped), ``iterations``, ``solve_time_s``, ``max_slack``, ``n_reciprocal``, ``failed``,
    ``fallback``, ``active`` (K, n, 5) active rows per :data:`CONSTRAINT_FAMILIES` (-1 where the
    duals are unknown: skipped steps and fallback solves), ``skipped`` (K,) bool.
    """

    t: np.ndarray
    u: np.ndarray
    u_f: np.ndarray
    z: np.ndarray
    z_v: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    solve_time_s: np.ndarray
    max_slack: np.ndarray
    n_reciprocal: np.ndarray
    failed: np.ndarray
    fallback: np.ndarray
    active: np.ndarray
    skipped: np.ndarray

    @property
    def commanded_tilt(self) -> np.ndarray:
        """(K, n) angle of the commanded thrust axis from vertical, acos(cos phi_ref cos theta_ref) [rad]."""
        return tilt(self.u[..., 1], self.u[..., 2])


def reference_drift(c: ControllerReplay, states: ReplayStates) -> np.ndarray:
    """(K+1, n) distance ||z_i - p_i|| [m] between each replayed reference model and the logged position."""
    return np.linalg.norm(c.z - states.x[: c.z.shape[0], :, :3], axis=-1)


def tilt(phi, theta) -> np.ndarray:
    """Angle [rad] of the thrust axis from vertical for roll phi and pitch theta [rad]: acos(cos phi cos theta)."""
    return np.arccos(np.clip(np.cos(phi) * np.cos(theta), -1.0, 1.0))


def _active_counts(controller, b: int, tol: float) -> np.ndarray:
    """Active rows per constraint family of batch member ``b``'s last QP, from its OSQP duals."""
    y = controller._y[b]  # RTIController keeps the duals for its warm start; None after a fallback
    if y is None:
        return np.full(len(CONSTRAINT_FAMILIES), -1)
    blocks = controller.layout.row_blocks
    return np.array([int(np.sum(np.abs(y[blocks[f]]) > tol)) for f in CONSTRAINT_FAMILIES])


def _formation_input(s: Scenario, phase: int, x: np.ndarray) -> np.ndarray:
    ph = s.phases[phase]
    return reference.formation_input(x[:, :3], x[:, 3:6], ph.offsets_array(), ph.adjacency(s.n_agents),
                                     s.law.gamma, s.scenario.v_star, s.law.law)


def reference_init_mode(cfg: ReplayConfig) -> str:
    """The reference-model initialisation used: ``reference_init``, except that "fit" needs u_f to
    depend on measured states only (``law.source = "measured"``) and falls back to "rest"."""
    mode = cfg.options.reference_init
    return "rest" if mode == "fit" and cfg.scenario.law.source != "measured" else mode


def fit_reference_start(cfg: ReplayConfig, states: ReplayStates,
                        first: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Initial reference states ``(z0, z_v0)`` (n, 3) that make the replayed references follow the log best.

    With ``law.source = "measured"`` u_f[k] depends on the logged states only, so the reference
    model (eq. 3) started at step ``first`` from (z0, z_v0) is ``z_k = z0 + tau_k z_v0 + zeta_k``,
    tau_k = (k - first) h, where zeta is the model started from zero. Per UAV and axis, (z0, z_v0)
    is the least-squares fit of ``p_k - zeta_k`` over the first ``reference_fit_s`` seconds (up to
    the first incomplete step): the reference the flight tracked, assuming it tracked it (the
    NMPC's tracking error, a few mm here, is what the fit cannot see). Needed because an open-loop
    reference never forgets an error in z_v0, and a start found to within one frame (10 ms) already
    puts z_v0 off by a UAV's start-up acceleration x 10 ms.
    """
    s = cfg.scenario
    h = s.nmpc.h
    x = states.x_bridged
    K = x.shape[0] - 1
    last = min(K, first + max(2, int(round(cfg.options.reference_fit_s / h))))
    complete = np.isfinite(x[first:last + 1]).all(axis=(1, 2))
    if not complete.all():
        last = first + int(np.argmin(complete)) - 1
    if last - first < 2:
        return x[first, :, :3].copy(), np.zeros((x.shape[1], 3))
    u_f = np.empty((last - first, x.shape[1], 3))
    for k in range(first, last):
        u_f[k - first] = _formation_input(s, int(states.phase[k]), x[k])
    zeta = np.zeros((last - first + 1, x.shape[1], 3))
    zeta_v = np.zeros_like(zeta)
    for j in range(last - first):
        zeta[j + 1], zeta_v[j + 1] = reference.reference_step(zeta[j], zeta_v[j], u_f[j], h)
    tau = np.arange(last - first + 1) * h
    design = np.stack([np.ones_like(tau), tau], axis=1)  # (m, 2)
    target = (x[first:last + 1, :, :3] - zeta).reshape(tau.size, -1)
    coef, *_ = np.linalg.lstsq(design, target, rcond=None)
    return coef[0].reshape(-1, 3), coef[1].reshape(-1, 3)


def controller_replay(cfg: ReplayConfig, states: ReplayStates, backend_factory,
                      progress: Callable[[int, int], None] | None = None) -> ControllerReplay:
    """Feed the logged states into every UAV's reference model and NMPC (module docstring).

    Parameters
    ----------
    cfg : ReplayConfig
    states : ReplayStates
    backend_factory : callable
        QP backend factory (:func:`repro.solvers.make_backend`).
    progress : callable ``(k, K)``, optional
    """
    from repro.core.status import STATUS_CODES
    from repro.sim.simulate import Swarm

    s = cfg.scenario
    n, h, K = s.n_agents, s.nmpc.h, states.x.shape[0] - 1
    swarm = Swarm(s, backend_factory)
    x = states.x
    z = np.full((K + 1, n, 3), np.nan)
    z_v = np.full((K + 1, n, 3), np.nan)
    first = int(np.argmax(states.valid.all(axis=1))) if states.valid.all(axis=1).any() else K + 1
    init = reference_init_mode(cfg)
    if first <= K:  # the reference model starts at the first complete logged state
        if init == "fit":
            z[first], z_v[first] = fit_reference_start(cfg, states, first)
        else:
            z[first] = x[first, :, :3]
            z_v[first] = x[first, :, 3:6] if init == "logged" else 0.0
    u = np.full((K, n, 4), np.nan)
    u_f = np.full((K, n, 3), np.nan)
    stat = {"status": np.full((K, n), -1, np.int8), "iterations": np.zeros((K, n), np.int64),
            "solve_time_s": np.zeros((K, n)), "max_slack": np.full((K, n), np.nan),
            "n_reciprocal": np.zeros((K, n), np.int64), "failed": np.zeros((K, n), bool),
            "fallback": np.zeros((K, n), bool)}
    active = np.full((K, n, len(CONSTRAINT_FAMILIES)), -1, np.int64)
    skipped = np.ones(K, dtype=bool)
    resync = int(round(cfg.options.reference_resync_s / h)) if cfg.options.reference_resync_s > 0 else 0
    last_u_f = np.zeros((n, 3))
    dual_tol = ACTIVE_DUAL_TOL * s.solver.eps_abs
    bridged = states.x_bridged
    for k in range(K):
        if k < first:
            continue
        if resync and k > first and (k - first) % resync == 0 and np.isfinite(x[k]).all():
            z[k], z_v[k] = x[k, :, :3], x[k, :, 3:6]
        if not np.isfinite(x[k]).all():  # somebody occluded: no NMPC step; u_f from the bridged states
            uf = _formation_input(s, int(states.phase[k]), bridged[k]) if np.isfinite(bridged[k]).all() \
                else last_u_f
            z[k + 1], z_v[k + 1] = reference.reference_step(z[k], z_v[k], uf, h)
            last_u_f = uf
        else:
            u[k], u_f[k], stats, _ = swarm.step(k, int(states.phase[k]), x[k], z[k], z_v[k])
            skipped[k] = False
            stat["status"][k] = [STATUS_CODES[st] for sts in stats for st in sts.status]
            for name in ("iterations", "solve_time_s", "max_slack", "n_reciprocal", "failed", "fallback"):
                stat[name][k] = np.concatenate([getattr(sts, name) for sts in stats])
            if swarm.batched:
                active[k] = [_active_counts(swarm.controllers[0], i, dual_tol) for i in range(n)]
            else:
                active[k] = [_active_counts(c, 0, dual_tol) for c in swarm.controllers]
            z[k + 1], z_v[k + 1] = reference.reference_step(z[k], z_v[k], u_f[k], h)
            last_u_f = u_f[k]
        if progress is not None:
            progress(k + 1, K)
    return ControllerReplay(t=states.t[:-1].copy(), u=u, u_f=u_f, z=z, z_v=z_v, active=active,
                            skipped=skipped,
                            **stat)


def controller_summary(c: ControllerReplay, st: ReplayStates) -> dict:
    """The controller replay in numbers for ``summary.json`` (solves, saturation, slack, tilt differences, drift)."""
    run = ~c.skipped
    logged = tilt(st.x[:-1, :, 6], st.x[:-1, :, 7])
    diff = np.abs(c.commanded_tilt - logged)
    implied = tilt(st.implied_tilt_ref[:-1, :, 0], st.implied_tilt_ref[:-1, :, 1])
    diff_implied = np.abs(c.commanded_tilt - implied)
    act = np.where(c.active >= 0, c.active, 0)
    drift = reference_drift(c, st)
    return {
        "reference_resync_s": None,  # filled by the caller
        "max_reference_drift_m": nan_max(drift),
        "final_reference_drift_m": (last_finite(np.nanmax(drift, axis=1)) if np.isfinite(drift).any()
                                    else None),
        "steps": int(c.t.size),
        "skipped_steps": int(np.sum(c.skipped)),
        "failed_solves": int(np.sum(c.failed[run])),
        "fallback_solves": int(np.sum(c.fallback[run])),
        "median_solve_ms": float(1e3 * np.median(c.solve_time_s[run])) if run.any() else None,
        "steps_with_input_saturation": int(np.sum(act[..., 0].sum(axis=1) > 0)),
        "active_rows_per_qp": {f: float(np.mean(act[run][..., k])) if run.any() else None
                               for k, f in enumerate(CONSTRAINT_FAMILIES)},
        "max_slack": nan_max(c.max_slack),
        "tilt_cmd_minus_logged_rad": {"median": nan_median(diff), "p95": nan_pct(diff, 95),
                                      "max": nan_max(diff)},
        "tilt_cmd_minus_implied_rad": {"median": nan_median(diff_implied), "p95": nan_pct(diff_implied, 95),
                                       "max": nan_max(diff_implied)},
    }
