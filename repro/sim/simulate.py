"""Closed-loop swarm simulation -> :class:`SimResult` (arrays plus per-step solver statistics).

Each control step k, synchronously: every UAV measures what it may know (:func:`repro.core.agent.perceive`),
computes its own formation input u_f[k], builds its horizon reference from its own reference model,
solves its NMPC and applies the first input; then every reference model advances with its own
u_f[k] and the plant integrates the nonlinear model (RK4 + ZOH, or the paper's Euler model).
Formation phases (offsets and graph together) switch on the configured schedule.

Faults (:mod:`repro.core.faults`, all off by default): measurement noise and delay (:func:`_measure`,
optionally compensated by each UAV's own prediction), plant/model mismatch (:func:`plant_params`),
lost neighbour measurements (each UAV then acts on its own aged estimates), a UAV that stops (hover
hold or dropout) and a wind gust on the plant. With every fault off the loop is exactly the
fault-free one.

Before the loop, a reference model that provably does not converge is refused
(:func:`repro.core.preflight.require_convergent`); in the loop, every state the plant returns is checked
(:func:`blow_up`) and the run stops at the first non-finite one or one far outside the box.

No files, no prints: a progress callback may be passed in by the caller.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from repro.core import agent, faults, preflight, reference
from repro.core.dynamics import QuadrotorParams
from repro.core.plant import ModelPlant, Plant
from repro.core.rti import RTIController
from repro.core.scenario import Scenario
from repro.core.status import STATUS_CODES
from repro.core.topology import Digraph
from repro.core.wind import Wind
from repro.errors import PlantDiverged, ShapeError

#: largest number of obstacle / neighbour slots in one QP (nearest first beyond that)
MAX_OBSTACLE_SLOTS = 8
MAX_NEIGHBOUR_SLOTS = 8

FAR_OUTSIDE_MIN_M = 10.0
"""A UAV is "far outside the box" when it is farther from the position box than the box's diagonal, and at
least this far [m]: a controlled UAV that leaves the box by a whole box size has lost control (the plant
blew up, or a disturbance beat the thrust), and the run stops there (:func:`blow_up`)."""


@dataclass
class SimResult:
    """Arrays of one closed-loop run (conventions of :mod:`repro`): K steps, n UAVs.

    ``t`` (K+1,), ``x`` (K+1, n, 9), ``u`` (K, n, 4), reference ``z``, ``z_v`` (K+1, n, 3),
    ``u_f`` (K, n, 3), ``phase`` (K+1,) index of the active phase, and per step and UAV the solver
    statistics ``status`` (int codes of :class:`repro.solvers.QPStatus`), ``iterations``,
    ``sqp_iterations``, ``solve_time_s`` (OSQP), ``step_time_s`` (whole controller step divided
    evenly over the batch), ``max_slack``, ``slack_family``, ``n_reciprocal``, ``failed`` and
    ``fallback`` (solved by the fallback solver after OSQP's max_iter); ``trace`` optional per-step arrays
    (:data:`TRACE_PREFIX`). ``info["aborted"]`` says whether
    the loop stopped early (:func:`blow_up`; ``info["abort_reason"]`` then names the UAV, time and cause,
    and the arrays hold the steps before it).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    z: np.ndarray
    z_v: np.ndarray
    u_f: np.ndarray
    phase: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    sqp_iterations: np.ndarray
    solve_time_s: np.ndarray
    step_time_s: np.ndarray
    max_slack: np.ndarray
    slack_family: np.ndarray
    n_reciprocal: np.ndarray
    failed: np.ndarray
    fallback: np.ndarray
    info: dict = field(default_factory=dict)
    trace: dict = field(default_factory=dict)

    def arrays(self) -> dict[str, np.ndarray]:
        """Every array, the optional ``trace`` ones as ``trace_<name>`` (what run.npz holds)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in ("info", "trace")}
        return out | {TRACE_PREFIX + k: v for k, v in self.trace.items()}


TRACE_PREFIX = "trace_"
"""Optional per-step arrays (K, n, ...) of a run: what the plant reports beyond the state
(``Plant.telemetry``, e.g. RotorPy's rotor speeds) and, with ``sim.trace``, the controller's
:meth:`repro.core.rti.RTIController.step_trace`."""


def plant_params(s: Scenario) -> QuadrotorParams:
    """The simulated plant: the model with the configured mismatch (faults.mismatch_*)."""
    m, f = s.model, s.faults
    return dataclasses.replace(
        m.params(),
        tau_phi=m.tau_phi * (1 + f.mismatch_tau),
        tau_theta=m.tau_theta * (1 + f.mismatch_tau),
        k_phi=m.k_phi * (1 + f.mismatch_k),
        k_theta=m.k_theta * (1 + f.mismatch_k),
        drag=tuple(d * (1 + f.mismatch_drag) for d in m.drag),
    )


def make_plant(s: Scenario, h: float | None = None, n_agents: int | None = None) -> Plant:
    """The plant of scenario ``s`` (``[plant] kind``), with the configured gust and wind.

    Parameters
    ----------
    s : Scenario
        The scenario (its ``plant``, ``model``, ``faults``, ``sim`` and ``nmpc.h`` are read).
    h : float, optional
        Step of the plant [s] (default ``s.nmpc.h``; the step test samples faster).
    n_agents : int, optional
        Number of vehicles (default ``s.n_agents``).

    Returns
    -------
    Plant
        ``"model"``: :class:`repro.core.plant.ModelPlant`, eq. (1) with the configured mismatch;
        ``"rotorpy"``: :class:`repro.sim.rotorpy_plant.RotorPyPlant`, RotorPy's ``plant.airframe`` with
        ``plant.params`` (the ``[vehicle]`` extra).
    """
    gust, air = faults.Gust.from_scenario(s), Wind.from_scenario(s)
    h = s.nmpc.h if h is None else h
    n = s.n_agents if n_agents is None else n_agents
    if s.plant.kind == "rotorpy":
        from repro.sim.rotorpy_plant import RotorPyPlant, airframe_params

        return RotorPyPlant(h, n, dt=s.plant.dt, aero=s.plant.aero, wind=air, gust=gust,
                            params=airframe_params(s.plant.airframe, s.plant.params))
    return ModelPlant(plant_params(s), h, n, integrator=s.sim.plant, substeps=s.sim.substeps, gust=gust, wind=air)


class Swarm:
    """The n UAVs' on-board logic: reference models, perception and NMPC controllers.

    ``batched=True`` linearises all UAVs in one vectorised call (one QP backend per UAV);
    ``batched=False`` runs one controller per UAV (the distributed reference semantics). Both give
    the same controls. ``members = (lo, hi)`` keeps only UAVs lo..hi-1 on board (0-based; default all):
    their perception, formation inputs, references and controllers, from the whole swarm's
    measurements, as on a computer that flies those UAVs (:mod:`repro.sim.parallel` runs the slices of
    a swarm on several processes this way; every UAV's numbers are those of the whole-swarm step, to the
    bit).
    """

    def __init__(self, s: Scenario, backend_factory, batched: bool | None = None,
                 members: tuple[int, int] | None = None):
        self.s = s
        n = s.n_agents
        self.members = (0, n) if members is None else (int(members[0]), int(members[1]))
        lo, hi = self.members
        if not 0 <= lo < hi <= n:
            raise ValueError(f"Swarm: members {self.members} is not a slice of the {n} UAVs")  # programming error
        self.params = s.model.params()
        info = s.scenario
        self.obstacles = s.obstacles_array().copy()
        if self.obstacles.size:
            self.obstacles[:, 2] += info.r_uav + s.nmpc.obstacle_margin  # constraint radius r_o^ctrl (A7)
        self.M = min(self.obstacles.shape[0], MAX_OBSTACLE_SLOTS)
        self.J = min(n - 1, MAX_NEIGHBOUR_SLOTS)
        batched = s.sim.batched if batched is None else batched
        make = lambda b: RTIController(batch=b, params=self.params, nmpc=s.nmpc, solver=s.solver,  # noqa: E731
                                       p_min=info.p_min, p_max=info.p_max, v_max=info.v_max, n_obstacles=self.M,
                                       n_neighbours=self.J, backend_factory=backend_factory, trace=s.sim.trace)
        self.controllers = [make(hi - lo)] if batched else [make(1) for _ in range(lo, hi)]
        self.batched = batched
        self._set_graphs([Digraph.from_edges(n, ph.edges) for ph in s.phases])
        self.offsets = [ph.offsets_array() for ph in s.phases]
        self.v_star = np.asarray(info.v_star, float)
        self.trace: dict[str, np.ndarray] = {}  # the last step's controller trace (sim.trace), (n, ...) per name

    def _set_graphs(self, graphs: list[Digraph]) -> None:
        """The phases' graphs, and each UAV's N_i with its a_ij, found once from the edge lists (no (n, n) array)."""
        self.graphs = graphs
        self.neighbour_sets = [_neighbour_lists(g) for g in graphs]
        lo, hi = self.members
        self.neighbour_groups = [reference.neighbour_groups(ns, range(lo, hi)) for ns in self.neighbour_sets]

    def remove_from_formation(self, idx: int) -> None:
        """Nobody listens to UAV ``idx`` (0-based) any more, in every phase (the dropout fault)."""
        self._set_graphs([faults.without_uav(g, idx) for g in self.graphs])

    def step(self, k: int, phase: int, x_meas: np.ndarray, z: np.ndarray, z_v: np.ndarray,
             views: tuple[np.ndarray, np.ndarray] | None = None, lead: float = 0.0):
        """One control step of the members from measured states (n, 9): (u (m, 4), u_f (m, 3), stats list,
        wall time) for the m = hi - lo members (every UAV by default).

        ``z``, ``z_v`` (n, 3) are every UAV's reference model (row i is UAV i's own; a member reads only its
        row). ``views = (p_view, v_view)``, each (n, n, 3), gives what every UAV believes about every other
        one (row i is UAV i's knowledge, :class:`repro.core.faults.NeighbourEstimator`); None means every
        UAV has this step's measurements of all others. ``lead`` [s]: the dead time every UAV predicted
        its own state through; its horizon reference starts that far ahead too
        (:func:`repro.core.agent.tracking_reference`).
        """
        s = self.s
        n = s.n_agents
        lo, hi = self.members
        rows = None if (lo, hi) == (0, n) else np.arange(lo, hi)
        offs = self.offsets[phase]
        p, v = x_meas[:, :3], x_meas[:, 3:6]
        if views is None:
            sensed = agent.sensing_sets(p, s.nmpc.sensing_radius, self.J, rows=rows)
        else:
            sensed = faults.view_sensing_sets(views[0], s.nmpc.sensing_radius, self.J)[lo:hi]
        seen_obs = agent.perceived_obstacles(p[lo:hi], self.obstacles, s.nmpc.obstacle_sensing_radius, self.M)
        nsets = self.neighbour_sets[phase]
        if self.batched and views is None:  # perceive's observations as arrays (agent.members_controller_input)
            p_law, v_law = (z, z_v) if s.law.source == "reference" else (p, v)
            u_f = reference.formation_input_groups(self.neighbour_groups[phase], p_law, v_law, offs, s.law.gamma,
                                                   self.v_star, s.law.law)[lo:hi]
        elif self.batched:  # each UAV's own view of the others (lost measurements)
            u_f = np.empty((hi - lo, 3))
            for i in range(lo, hi):
                nb, w = nsets[i]
                if s.law.source == "reference":
                    u_f[i - lo] = reference.formation_input_local(z[nb] - z[i], w, offs[i] - offs[nb], z_v[i],
                                                                  s.law.gamma, self.v_star, s.law.law)
                else:
                    pv = views[0][i]
                    u_f[i - lo] = reference.formation_input_local(pv[nb] - pv[i], w, offs[i] - offs[nb],
                                                                  x_meas[i][3:6], s.law.gamma, self.v_star, s.law.law)
        else:
            obs = []
            for i in range(lo, hi):
                nb, w = nsets[i]
                pi, vi = (p, v) if views is None else (views[0][i], views[1][i])
                obs.append(agent.perceive(i, pi, vi, x_meas[i], nb, w, offs, sensed[i - lo], self.obstacles,
                                          seen_obs[i - lo], z if s.law.source == "reference" else None))
            u_f = np.stack([agent.formation_input(o, z_v[lo + b], s.law.gamma, self.v_star, s.law.law,
                                                  s.law.source) for b, o in enumerate(obs)])
        x_ref, u_ref = agent.tracking_reference(z[lo:hi], z_v[lo:hi], u_f, s.nmpc.horizon, s.nmpc.h, self.params,
                                                s.nmpc.thrust_ref, lead)
        t0 = time.perf_counter()
        if self.batched:
            ci = agent.members_controller_input(self.members, x_meas, sensed, self.obstacles, seen_obs, x_ref, u_ref,
                                                self.M, self.J, views)
            outs = [self.controllers[0].step(ci)]
        else:
            outs = [c.step(agent.controller_input([obs[b]], x_ref[b : b + 1], u_ref[b : b + 1], self.M, self.J))
                    for b, c in enumerate(self.controllers)]
        wall = time.perf_counter() - t0
        u = np.concatenate([o.u for o in outs])
        self.trace = {k: np.concatenate([o.trace[k] for o in outs]) for k in outs[0].trace}
        return u, u_f, [o.stats for o in outs], wall


def _neighbour_lists(g: Digraph) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per UAV i (0-based): the 0-based j it hears, ascending, and the weights a_ij; O(E log E)."""
    e = np.asarray(g.edges, dtype=np.int64).reshape(-1, 2) - 1
    w = np.asarray(g.weights, dtype=float)
    order = np.lexsort((e[:, 0], e[:, 1]))  # by receiver, then sender
    src, dst, w = e[order, 0], e[order, 1], w[order]
    cut = np.searchsorted(dst, np.arange(g.n + 1))
    return [(src[a:b], w[a:b]) for a, b in zip(cut[:-1], cut[1:], strict=True)]


def _measure(x_hist: list[np.ndarray], k: int, s: Scenario, rng: np.random.Generator) -> np.ndarray:
    """Measured states at step k: delayed by faults.delay_steps and with Gaussian noise on p and v."""
    f = s.faults
    x = x_hist[max(k - f.delay_steps, 0)].copy()
    if f.position_noise_std:
        x[:, :3] += rng.normal(0.0, f.position_noise_std, x[:, :3].shape)
    if f.velocity_noise_std:
        x[:, 3:6] += rng.normal(0.0, f.velocity_noise_std, x[:, 3:6].shape)
    return x


def _plant_state(x, n: int, call: str) -> np.ndarray:
    """The state a plant returned, checked against the protocol's (n, 9) (any plant may be passed in)."""
    x = np.asarray(x, dtype=float)
    if x.shape != (n, 9):
        raise ShapeError(f"plant.{call}: expected states of shape ({n}, 9) = [p, v, phi, theta, psi] per UAV, "
                         f"got {x.shape}")
    return x


def blow_up(x: np.ndarray, u: np.ndarray | None, p_min, p_max) -> tuple[int, str] | None:
    """The first UAV (0-based) whose state ``x`` (n, 9) is non-finite or far outside the box, with the cause.

    "Far" is :data:`FAR_OUTSIDE_MIN_M` or the box diagonal, whichever is larger. ``u`` (n, 4), the input
    that led to ``x``, is checked for non-finite entries too (a controller that returned NaN).
    """
    lo, hi = np.asarray(p_min, float), np.asarray(p_max, float)
    bad_u = np.zeros(x.shape[0], bool) if u is None else ~np.all(np.isfinite(u), axis=1)
    bad_x = ~np.all(np.isfinite(x), axis=1)
    if bad_u.any() or bad_x.any():
        i = int(np.argmax(bad_u | bad_x))
        what = "input" if bad_u[i] else "state"
        return i, f"non-finite {what} {np.array2string(u[i] if bad_u[i] else x[i], precision=3)}"
    far = max(FAR_OUTSIDE_MIN_M, float(np.linalg.norm(hi - lo)))
    outside = np.linalg.norm(np.maximum(lo - x[:, :3], 0.0) + np.maximum(x[:, :3] - hi, 0.0), axis=1)
    if outside.max() > far:
        i = int(np.argmax(outside))
        return i, (f"position {np.array2string(x[i, :3], precision=4)} m is {outside[i]:.4g} m outside the box "
                   f"(far = {far:.4g} m)")
    return None


def simulate(s: Scenario, backend_factory: Callable | None = None, *, steps: int | None = None,
             batched: bool | None = None, progress: Callable[[int, int], None] | None = None,
             plant: Plant | None = None, allow_divergent: bool = False, workers: int = 1) -> SimResult:
    """Run the closed loop of scenario ``s``.

    Parameters
    ----------
    s : Scenario
    backend_factory : callable, optional
        QP backend factory; default :func:`repro.solvers.make_backend`, which builds the backend named
        by ``s.solver.backend`` (OSQP unless configured; imported only when this default is used, so
        the loop itself never imports a solver).
    steps : int, optional
        Number of control steps (default: ``sim.duration / nmpc.h``).
    batched : bool, optional
        Override ``sim.batched``.
    progress : callable ``(k, K)``, optional
        Called after every step (the CLI draws a progress bar with it).
    plant : Plant, optional
        The vehicles (:class:`repro.core.plant.Plant`); default :func:`make_plant` of ``s``. The loop
        resets it to the scenario's initial state and closes it at the end.
    allow_divergent : bool
        Fly a scenario whose reference model provably does not converge (a demonstration); refused by
        default with the reason of :func:`repro.core.preflight.require_convergent`.
    workers : int
        Processes for the swarm's on-board step (batched path only; :class:`repro.sim.parallel.ParallelSwarm`):
        1 (default) steps every UAV in this process; W > 1 cuts the UAVs into W slices stepped at once, with
        bit-identical results. ``backend_factory`` must then be picklable.

    Returns
    -------
    SimResult
        ``x`` (K+1, n, 9), ``u`` (K, n, 4) and the other arrays of one run, SI units. The loop stops at
        the first state the plant returns that is non-finite or far outside the box (:func:`blow_up`); the
        result then holds the steps before it and ``info["aborted"] = True`` with ``info["abort_reason"]``
        naming the UAV, the time and the cause. A plant state of another shape than (n, 9) raises
        :class:`~repro.errors.ShapeError`.

    Raises
    ------
    ConfigError
        When the reference model diverges and ``allow_divergent`` is False.
    """
    preflight.require_convergent(s, allow_divergent)
    if backend_factory is None:
        from repro.solvers import make_backend as backend_factory
    h, n = s.nmpc.h, s.n_agents
    K = int(round(s.sim.duration / h)) if steps is None else int(steps)
    rng = np.random.default_rng(s.scenario.seed)
    plant = make_plant(s) if plant is None else plant
    if workers > 1 and (s.sim.batched if batched is None else batched) and n > 1:
        from repro.sim.parallel import ParallelSwarm

        swarm = ParallelSwarm(s, backend_factory, workers, Swarm)
    else:
        swarm = Swarm(s, backend_factory, batched)

    x = np.zeros((K + 1, n, 9))
    x[0, :, :3] = np.asarray(s.scenario.initial_positions, float)
    z = np.zeros((K + 1, n, 3))
    z_v = np.zeros((K + 1, n, 3))
    z[0] = x[0, :, :3]  # A2: z[0] = p[0], z_v[0] = v[0] = 0
    u = np.zeros((K, n, 4))
    u_f = np.zeros((K, n, 3))
    t = np.arange(K + 1) * h
    phase = np.array([s.phase_at(tk) for tk in t])
    stat = {name: np.zeros((K, n), dtype=dt) for name, dt in (
        ("status", np.int8), ("iterations", np.int64), ("sqp_iterations", np.int64), ("solve_time_s", float),
        ("step_time_s", float), ("max_slack", float), ("slack_family", np.int8), ("n_reciprocal", np.int64),
        ("failed", bool), ("fallback", bool))}
    drops = None
    if s.faults.drop_probability > 0 and n > 1:
        drops = faults.NeighbourEstimator(n, h, s.faults.drop_probability,
                                          np.random.default_rng([s.scenario.seed, faults.DROP_STREAM]))
    stop = faults.StopFault.from_scenario(s)
    trace: dict[str, np.ndarray] = {}  # (K, n, ...) per name, filled by _loop
    x[0] = _plant_state(plant.reset(x[0]), n, "reset")
    hist = [x[0]]
    abort = None if (bad := blow_up(x[0], None, s.scenario.p_min, s.scenario.p_max)) is None else (0, *bad)
    try:
        if abort is None:
            abort = _loop(s, K, plant, swarm, x, z, z_v, u, u_f, t, phase, stat, drops, stop, rng, hist, progress,
                          trace)
    finally:
        plant.close()
        if hasattr(swarm, "close"):
            swarm.close()
    info = {"batched": swarm.batched, "aborted": abort is not None}
    if hasattr(swarm, "slices"):
        info["workers"] = len(swarm.slices)
    if abort is not None:
        k, i, cause = abort
        info["abort_reason"] = f"run stopped at t = {t[k]:.4g} s (step {k}): UAV {i + 1}: {cause}"
        if k == 0:
            raise PlantDiverged(f"the plant's initial state is unusable: {info['abort_reason']}")
        # the state of step k is the first bad one: keep the samples 0..k-1 and the inputs between them
        x, z, z_v, t, phase = x[:k], z[:k], z_v[:k], t[:k], phase[:k]
        u, u_f = u[:k - 1], u_f[:k - 1]
        stat = {name: a[:k - 1] for name, a in stat.items()}
        trace = {name: a[:k - 1] for name, a in trace.items()}
    if drops is not None:
        info.update(drops.info())
    if stop is not None:
        info.update(stopped_uav=stop.uav + 1, stop_step=stop.step, stop_mode=stop.mode)
    return SimResult(t=t, x=x, u=u, z=z, z_v=z_v, u_f=u_f, phase=phase, info=info, trace=trace, **stat)


def _loop(s, K, plant, swarm, x, z, z_v, u, u_f, t, phase, stat, drops, stop, rng, hist,
          progress, trace) -> tuple[int, int, str] | None:
    """The K control steps of :func:`simulate`, writing into its preallocated arrays.

    Returns None, or ``(k, uav, cause)`` when the state of step k is the first bad one (:func:`blow_up`).
    """
    h = s.nmpc.h
    n = s.n_agents
    compensate = bool(faults.fault_setting(s.faults, "delay_compensation")) and s.faults.delay_steps > 0
    dead_time = float(s.nmpc.input_delay)  # the vehicle's own dead time, known to its controller
    hold = None  # (9,) state where the stopped UAV failed
    for k in range(K):
        xm = _measure(hist, k, s, rng)
        views = None if drops is None else drops.update(xm[:, :3], xm[:, 3:6])
        d = min(s.faults.delay_steps, k) if compensate else 0
        lag = dead_time if k > 0 else 0.0
        if d or lag:  # each UAV predicts its own state and the others' forward over the delay
            x_own = faults.predict_own_states(xm, u[k - d:k], h, swarm.params)
            x_own = faults.predict_through_dead_time(x_own, u[k - 1], lag, swarm.params)
            p_rx, v_rx = (xm[:, :3], xm[:, 3:6]) if views is None else views
            views = faults.delay_views(p_rx, v_rx, x_own, d * h + lag)
            xm = x_own
        if stop is not None and k == stop.step:
            hold = x[k, stop.uav].copy()
            if stop.mode == "dropout":
                swarm.remove_from_formation(stop.uav)
                plant.freeze(stop.uav, hold)  # frozen where it failed: a static obstacle
        u[k], u_f[k], stats, wall = swarm.step(k, phase[k], xm, z[k], z_v[k], views, lag)
        stat["status"][k] = [STATUS_CODES[st] for sts in stats for st in sts.status]
        for name in ("iterations", "sqp_iterations", "solve_time_s", "max_slack", "slack_family", "n_reciprocal",
                     "failed", "fallback"):
            stat[name][k] = np.concatenate([getattr(sts, name) for sts in stats])
        stat["step_time_s"][k] = wall / n
        z[k + 1], z_v[k + 1] = reference.reference_step(z[k], z_v[k], u_f[k], h)  # eq. (3), own u_f only
        if s.law.leash > 0:  # anti-windup: each reference within reach of its own UAV (own measurement only)
            z[k + 1], z_v[k + 1] = reference.leash(z[k + 1], z_v[k + 1], xm[:, :3], xm[:, 3:6], s.law.leash)
        if hold is not None:
            _stopped_uav(stop, hold, k, xm, u, z, z_v, stat, swarm.params)
        x[k + 1] = _plant_state(plant.step(u[k], t[k]), n, "step")
        telemetry = getattr(plant, "telemetry", None)
        for name, a in (getattr(swarm, "trace", {}) | ({} if telemetry is None else telemetry())).items():
            if name not in trace:
                trace[name] = np.full((K,) + np.shape(a), np.nan)
            trace[name][k] = a
        for i in getattr(plant, "departed", _nobody)():  # a plant's vehicle that left the formation (real flights)
            swarm.remove_from_formation(i)
        if bad := blow_up(x[k + 1], u[k], s.scenario.p_min, s.scenario.p_max):
            return k + 1, *bad
        hist.append(x[k + 1])
        if progress is not None:
            progress(k + 1, K)
    return None


def _nobody() -> list[int]:
    return []


def _stopped_uav(stop, hold: np.ndarray, k: int, xm: np.ndarray, u, z, z_v, stat: dict, model) -> None:
    """Replace the failed UAV's step k: hover-hold input from its own measurement (with the prediction
    ``model``), reference frozen at the hold point, and its discarded NMPC's statistics zeroed (they
    describe no applied control)."""
    i = stop.uav
    if stop.mode == "hover":
        u[k, i] = faults.hover_hold_input(xm[i], hold[:3], model)
    else:
        u[k, i] = np.array([model.g, 0.0, 0.0, 0.0])  # irrelevant: the state is frozen after the step
    z[k + 1, i], z_v[k + 1, i] = hold[:3], 0.0
    for name in ("status", "iterations", "sqp_iterations", "max_slack", "n_reciprocal"):
        stat[name][k, i] = 0
    stat["slack_family"][k, i] = -1
    stat["failed"][k, i] = stat["fallback"][k, i] = False
