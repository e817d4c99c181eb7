"""Tests of repro.core.rti and repro.core.agent: the NMPC in closed loop (eq. 18, docs/model.md, C11, C13).

Closed-loop cases are small purpose-built scenarios (1-3 UAVs, a few seconds) built on the shipped
``configs/base.toml``, so they use the paper's weights, bounds and margins. The full-SQP case is
compared with an independent solve of the same NLP by ``scipy.optimize.minimize(method="SLSQP")``
on a dynamics model written out here from eq. (1).
"""

import dataclasses
import inspect
import tomllib
from pathlib import Path

import numpy as np
import pytest
from oracles import f_eq1
from scipy.optimize import minimize

from repro.core import agent, metrics
from repro.core.dynamics import QuadrotorParams
from repro.core.rti import ControllerInput, RTIController
from repro.core.scenario import NMPCConfig, SolverConfig
from repro.core.status import STATUS_CODES, QPStatus
from repro.errors import SolverFailure
from repro.io.config import load_scenario, scenario_from_dict
from repro.sim.simulate import Swarm, simulate
from repro.solvers.osqp_backend import QPSolution, make_backend

ROOT = Path(__file__).resolve().parents[2]
with (ROOT / "configs" / "base.toml").open("rb") as _fh:
    BASE = tomllib.load(_fh)
THETA = np.array(BASE["nmpc"]["theta"])
PARAMS = QuadrotorParams()


def scenario(info: dict, phases: list[dict], **sections):
    """base.toml + the given [scenario], [[phases]] and section overrides."""
    data = {k: dict(v) for k, v in BASE.items()}
    for name, table in sections.items():
        data.setdefault(name, {}).update(table)
    data["scenario"] = info
    data["phases"] = phases
    return scenario_from_dict(data, source="<test_rti>")


# --------------------------------------------------------------------------------------------------
# (a) one UAV aimed at a cylinder

CYL = (3.0, 0.05, 0.5)  # centre x, y and radius R_cyl [m]; 5 cm off the flight line


@pytest.fixture(scope="module")
def single_run():
    s = scenario(
        dict(name="single", n_agents=1, initial_positions=[[-2.0, 0.0, 1.5]], v_star=[1.0, 0.0, 0.0],
             v_max=2.5, p_min=[-5.0, -5.0, 0.5], p_max=[20.0, 5.0, 3.5], obstacles=[list(CYL)]),
        [dict(name="hover", offsets=[[0.0, 0.0, 0.0]], edges=[])],
        sim=dict(duration=10.0),
    )
    return s, simulate(s, make_backend)


def test_single_uav_passes_a_cylinder_without_entering(single_run):
    """docs/model.md#obstacles: d_im = ||L_o p - c|| - r_o with r_o = R_cyl + r_UAV must stay > 0 on the plant.

    Observed (at the time of writing): the UAV cruises at 1.00 m/s, stalls about 2 s in front of
    the cylinder (the tangent half-space is almost perpendicular to the flight line), then slips
    round it. The measured-state reference (A3) keeps accelerating while the UAV is blocked (z_v
    peaks at 3.8-4.2 m/s, above v_max), so the UAV passes at 2.2-2.3 m/s and the closest approach
    is d_im = +0.015 m with the obstacle slack weight 10 (+0.0015 m with unit slack weights): much
    of the 0.03 m model-plant margin is used. The test holds the claim d_im > 0 itself.
    """
    s, r = single_run
    p = r.x[:, 0, :3]
    r_o = CYL[2] + s.scenario.r_uav
    d = np.linalg.norm(p[:, :2] - np.array(CYL[:2]), axis=1) - r_o
    # non-vacuous: the reference path alone would go straight through the cylinder
    assert np.min(np.linalg.norm(r.z[:, 0, :2] - np.array(CYL[:2]), axis=1)) < CYL[2]
    # flying +x at v* before the cylinder: 1 m/s at t = 3 s within 2 % (tracking of a constant v*)
    k3 = int(round(3.0 / s.nmpc.h))
    assert np.linalg.norm(r.x[k3, 0, 3:6]) == pytest.approx(1.0, abs=0.02)
    assert d.min() > 0.0  # the claim itself, on the RK4 plant at every sample
    assert p[-1, 0] > CYL[0] + r_o  # and it got past
    assert not r.failed.any()
    # the metric code gives the same distance
    d_metric = metrics.min_obstacle_distance(r.x[..., :3], s.obstacles_array(), s.scenario.r_uav)
    np.testing.assert_allclose(d_metric, d, atol=1e-12)


# --------------------------------------------------------------------------------------------------
# (b) two UAVs head-on


def head_on(mode: str, turn_deg: float = 10.0):
    """Two UAVs 5 m apart swap places; targets turned by ``turn_deg`` (the docs/scenarios.md#crossing crossing, n = 2).

    UAV 1 starts at (-2.5, 0) and goes to R(turn) (2.5, 0); UAV 2 does the opposite. With a 10°
    turn the ideal relative path misses by 0.43 m, inside the 0.6 m semi-axis: the reciprocal
    constraints must bind for the pair to stay apart.
    """
    c, s_ = np.cos(np.radians(turn_deg)), np.sin(np.radians(turn_deg))
    goal = [2.5 * c, 2.5 * s_, 0.0]
    return scenario(
        dict(name="head_on", n_agents=2, initial_positions=[[-2.5, 0.0, 1.5], [2.5, 0.0, 1.5]],
             v_star=[0.0, 0.0, 0.0], v_max=2.5, p_min=[-5.0, -5.0, 0.5], p_max=[5.0, 5.0, 3.5], obstacles=[]),
        [dict(name="swap", offsets=[goal, [-goal[0], -goal[1], 0.0]], edges=[[1, 2], [2, 1]])],
        sim=dict(duration=4.0), nmpc=dict(reciprocal_mode=mode),
    )


@pytest.fixture(scope="module")
def head_on_runs():
    return {mode: (head_on(mode), simulate(head_on(mode), make_backend)) for mode in ("first", "all")}


@pytest.mark.parametrize("mode", ["first", "all"])
def test_two_uavs_head_on_pass_each_other(head_on_runs, mode):
    """C6 in the paper-relevant geometry (docs/scenarios.md#crossing scale and 10° turn). Observed min d_ij:
    1.05 ("first") and 1.11 ("all"). In near-exact head-on geometries (relative miss <= 0.2 m)
    "first" does collide (min d_ij 0.07-0.6) and even "all" can (0.017 for an exact head-on
    from ±1.5 m): see the report; the paper's scenarios are not of that kind."""
    s, r = head_on_runs[mode]
    p = r.x[..., :3]
    d = metrics.min_pair_distance(p, THETA)
    assert d.min() >= 1.0
    assert p[-1, 0, 0] > 1.5 and p[-1, 1, 0] < -1.5  # they did swap sides
    assert r.n_reciprocal.max() >= 1  # the constraint was used (the test is not vacuous)
    assert not r.failed.any()


def test_head_on_reference_alone_would_collide():
    """The ideal (reference-only) paths of the head-on case come closer than d_ij = 1."""
    from repro.core.reference import simulate_reference_model

    s = head_on("first")
    ph = s.phases[0]
    p0 = np.array(s.scenario.initial_positions)
    z, _ = simulate_reference_model(ph.adjacency(2), ph.offsets_array(), p0, np.zeros((2, 3)), s.law.gamma,
                                    s.nmpc.h, np.zeros(3), 80)
    assert metrics.min_pair_distance(z, THETA).min() < 0.8


def test_first_mode_adds_at_most_one_reciprocal_constraint_per_neighbour(head_on_runs):
    _, r_first = head_on_runs["first"]
    _, r_all = head_on_runs["all"]
    assert r_first.n_reciprocal.max() <= 1  # n - 1 = 1 neighbour
    assert r_all.n_reciprocal.max() > 1


# --------------------------------------------------------------------------------------------------
# (c) batched = per-UAV


@pytest.fixture(scope="module")
def hexagon_short():
    return load_scenario(ROOT / "configs" / "hexagon_short.toml")


def test_batched_equals_per_uav_controls(hexagon_short, head_on_runs):
    """The batched path vectorises the linearisation but keeps one OSQP object per UAV with the
    same data, so the controls must agree to rounding. Observed: bitwise equal. 1e-9 leaves room
    for a different summation order in a vectorised einsum, far below OSQP's 1e-5 tolerance."""
    a = simulate(hexagon_short, make_backend, steps=40, batched=True)
    b = simulate(hexagon_short, make_backend, steps=40, batched=False)
    assert a.info["batched"] and not b.info["batched"]
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(a.iterations, b.iterations)
    # and with reciprocal constraints binding
    s, r = head_on_runs["all"]
    r_per = simulate(s, make_backend, batched=False)
    np.testing.assert_allclose(r.u, r_per.u, rtol=0, atol=1e-9)


# --------------------------------------------------------------------------------------------------
# (d) locality: what is outside the graph neighbourhood and the sensing range does not matter


@pytest.fixture(scope="module")
def three_uavs():
    # UAV 1 hears UAV 2 only; UAV 3 hears UAV 2. Sensing radius 6 m (base.toml).
    return scenario(
        dict(name="three", n_agents=3, initial_positions=[[0, 0, 1.5], [0, 2.5, 1.5], [0, -10, 1.5]],
             v_star=[1.0, 0.0, 0.0], v_max=2.5, p_min=[-30, -30, 0.5], p_max=[30, 30, 3.5], obstacles=[]),
        [dict(name="p", offsets=[[0, 0, 0], [0, 2.5, 0], [0, -2.5, 0]], edges=[[1, 2], [2, 1], [2, 3]])],
        sim=dict(duration=5.0),
    )


def _control_of_uav1(s, p3, batched):
    swarm = Swarm(s, make_backend, batched=batched)  # fresh controllers: no history
    x = np.zeros((3, 9))
    x[:, :3] = np.array(s.scenario.initial_positions, float)
    x[2, :3] = p3
    u, _, stats, _ = swarm.step(0, 0, x, x[:, :3].copy(), np.zeros((3, 3)))
    n_rec = stats[0].n_reciprocal[0]
    return u[0], n_rec


@pytest.mark.parametrize("batched", [False, True])
def test_uav_outside_graph_and_sensing_range_does_not_change_control(three_uavs, batched):
    assert 2 not in three_uavs.phases[0].adjacency(3)[0].nonzero()[0]  # UAV 3 is not in N_1
    u_far, _ = _control_of_uav1(three_uavs, [0.0, -10.0, 1.5], batched)
    u_farther, _ = _control_of_uav1(three_uavs, [0.0, -20.0, 1.5], batched)
    u_behind, _ = _control_of_uav1(three_uavs, [6.5, 0.0, 1.5], batched)  # just outside 6 m, ahead
    np.testing.assert_array_equal(u_far, u_farther)  # exactly: UAV 1's QP data are identical
    np.testing.assert_array_equal(u_far, u_behind)
    # inside the sensing range and in UAV 1's way: it must react
    u_near, n_rec = _control_of_uav1(three_uavs, [0.7, 0.0, 1.5], batched)
    assert n_rec == 1 and np.abs(u_near - u_far).max() > 1e-2
    # inside the range but never flagged by the collision check: no constraint, so the control
    # is unchanged up to OSQP's tolerance (the unbounded row's values still enter OSQP's scaling;
    # observed 1.3e-7, bound 1e-5 = eps_abs)
    u_side, n_rec = _control_of_uav1(three_uavs, [0.0, -5.0, 1.5], batched)
    assert n_rec == 0 and np.abs(u_side - u_far).max() < 1e-5


# --------------------------------------------------------------------------------------------------
# (e) full SQP against an independent NLP solve

N_SQP = 5
H = BASE["nmpc"]["h"]
TH_C = np.arctan(PARAMS.drag[0] * 1.0 / PARAMS.g)  # cruise pitch at 1 m/s (claim C20, docs/claims.md)
X0 = np.array([0.0, 0.0, 1.5, 1.0, 0.0, 0.0, 0.0, TH_C, 0.0])
U_REF = np.array([PARAMS.g, 0.0, TH_C, 0.0])
OBST = np.array([0.32, 0.39, 0.40])  # centre x, y and constraint radius r_o: cuts stage 5's reference
P_J = np.array([0.2, 0.0, 1.5 + 0.79])  # a hovering neighbour just above stages 3-5
BOX = (np.array([-10.0, -10.0, 0.5]), np.array([10.0, 10.0, 3.5]))
V_MAX = 2.5


def sqp_input() -> ControllerInput:
    l = np.arange(N_SQP + 1)
    x_ref = np.tile(X0, (N_SQP + 1, 1))
    x_ref[:, 0] = l * H * 1.0
    return ControllerInput(x=X0[None], x_ref=x_ref[None], u_ref=U_REF[None], obstacles=OBST[None, None],
                           obstacle_used=np.array([[True]]), others_p=P_J[None, None],
                           others_v=np.zeros((1, 1, 3)), others_used=np.array([[True]]))


def controller(solver: SolverConfig, horizon=N_SQP, backend_factory=make_backend, **nmpc):
    nm = NMPCConfig(horizon=horizon, **nmpc)
    return RTIController(batch=1, params=PARAMS, nmpc=nm, solver=solver, p_min=BOX[0], p_max=BOX[1], v_max=V_MAX,
                         n_obstacles=1, n_neighbours=1, backend_factory=backend_factory)


def rollout(U):
    X = [X0]
    for u in np.reshape(U, (N_SQP, 4)):
        X.append(X[-1] + H * f_eq1(X[-1], u, PARAMS))  # forward Euler, eq. (2)
    return np.array(X)


def nlp_cost(U, x_ref):
    """J of eq. (18) with E17: stage costs l = 0..N-1 plus the terminal state cost."""
    q, qu = np.array(BASE["nmpc"]["q_diag"], float), np.array(BASE["nmpc"]["qu_diag"], float)
    X = rollout(U)
    return float(np.sum((X - x_ref) ** 2 * q) + np.sum((np.reshape(U, (N_SQP, 4)) - U_REF) ** 2 * qu))


def theta_tilde(l):
    """docs/model.md#ellipsoid trace-optimal outer semi-axes with r̂ = ½ T_max min(lh, M_r h)²
    (docs/model.md#prediction)."""
    r = 0.5 * PARAMS.thrust_max * min(l * H, BASE["nmpc"]["m_r"] * H) ** 2
    s = np.sqrt(np.sum(THETA**2) / 3)
    return np.sqrt(THETA**2 + r**2 + r * (s + THETA**2 / s))


def first_flagged_stage():
    """docs/model.md#collision-check on the k = 0 plan (roll-out of u_ref): first l >= 2 with c_l < 1."""
    xb = rollout(np.tile(U_REF, N_SQP))
    c = [np.linalg.norm((xb[l, :3] - P_J) / theta_tilde(l)) for l in range(N_SQP + 1)]
    return next(l for l in range(2, N_SQP + 1) if c[l] < 1.0)


@pytest.fixture(scope="module")
def slsqp_solution():
    x_ref = sqp_input().x_ref[0]
    lc = first_flagged_stage()
    v_lim = V_MAX - NMPCConfig().speed_margin

    def ineq(U):  # >= 0; positions at l >= 2 (p_1 = p_0 + h v_0 is fixed), speeds at l >= 1
        X = rollout(U)
        return np.concatenate([
            np.linalg.norm(X[2:, :2] - OBST[:2], axis=1) - OBST[2],
            v_lim - np.linalg.norm(X[1:, 3:6], axis=1),
            (X[2:, :3] - BOX[0]).ravel(), (BOX[1] - X[2:, :3]).ravel(),
            [np.linalg.norm((X[lc, :3] - P_J) / theta_tilde(lc)) - 1.0],
        ])

    bounds = list(zip(np.tile(PARAMS.u_min, N_SQP), np.tile(PARAMS.u_max, N_SQP), strict=True))
    # same start as the controller's first iterate: the roll-out of u_ref
    res = minimize(nlp_cost, np.tile(U_REF, N_SQP), args=(x_ref,), method="SLSQP", bounds=bounds,
                   constraints=[{"type": "ineq", "fun": ineq}], options=dict(ftol=1e-14, maxiter=500))
    assert res.success, res.message
    assert ineq(res.x).min() > -1e-9  # SLSQP's own feasibility
    return res, lc


def test_sqp_converges_and_matches_an_independent_nlp_solve(slsqp_solution):
    """mode = "sqp" iterates the QP to a KKT point of the NLP; it must be the SLSQP optimum.

    OSQP is run alone at eps = 1e-8 (its dual tolerance eps * ||q|| = 1e-5 against the 1e3 slack
    penalty per solver unit; at 1e-5 the SQP cost came out 1.6e-4 above the optimum), with
    sqp_tol = 1e-6. SLSQP gets ftol = 1e-14 and forward-difference gradients (error ~1e-8).
    Observed: cost within 3e-7 relative, first input within 4e-7. Tolerances: cost 1e-5
    relative and first input 1e-4 (the brief's 1e-4 / 1e-3 tightened, still 30-250 x the
    observation, so OSQP-version noise cannot trip them).
    """
    res, lc = slsqp_solution
    inp = sqp_input()
    solver = SolverConfig(mode="sqp", eps_abs=1e-8, eps_rel=1e-8, max_iter=100000, fallback="none",
                          sqp_tol=1e-6)
    out = controller(solver).step(inp)
    st = out.stats
    assert st.status[0] is QPStatus.SOLVED and not st.failed[0]
    assert st.sqp_iterations[0] < solver.sqp_max_iter  # stopped on the step criterion
    assert st.n_reciprocal[0] == 1 and st.max_slack[0] < 1e-6  # same constraint set; no slack needed
    U = out.u_plan[0].ravel()
    # at convergence the plan obeys the true nonlinear Euler dynamics (the linearisation is exact
    # at its own point): residual ~ the last SQP step
    np.testing.assert_allclose(out.x_plan[0], rollout(U), atol=1e-6)
    # the reciprocal constraint is active at the same stage l_c in both solutions
    for X in (out.x_plan[0], rollout(res.x)):
        assert np.linalg.norm((X[lc, :3] - P_J) / theta_tilde(lc)) == pytest.approx(1.0, abs=1e-6)
    cost_sqp = nlp_cost(U, inp.x_ref[0])
    assert cost_sqp == pytest.approx(res.fun, rel=1e-5)
    np.testing.assert_allclose(out.u[0], res.x[:4], atol=1e-4)


def test_one_rti_step_is_a_step_towards_the_sqp_solution(slsqp_solution):
    """RTI = the first SQP iteration: closer to the optimum than the initial guess u_ref."""
    res, _ = slsqp_solution
    out = controller(SolverConfig(max_iter=100000, fallback="none")).step(sqp_input())
    err_rti = np.abs(out.u_plan[0].ravel() - res.x).max()
    err_guess = np.abs(np.tile(U_REF, N_SQP) - res.x).max()
    assert err_rti < 0.1 * err_guess


# --------------------------------------------------------------------------------------------------
# (f) solver failure policy


class FlakyBackend:
    """Test double: the real OSQP backend, except that it reports MAX_ITER while ``fail`` is set."""

    def __init__(self, P, A, settings):
        self.inner = make_backend(P, A, settings)
        self.fail = False

    def solve(self, q, lo, hi, Ax, warm_x=None, warm_y=None):
        if self.fail:
            return QPSolution(x=np.full(q.shape, np.nan), y=None, status=QPStatus.MAX_ITER, iterations=1,
                              solve_time_s=0.0)
        return self.inner.solve(q, lo, hi, Ax, warm_x, warm_y)


def test_raise_policy_raises_solver_failure():
    solver = SolverConfig(max_iter=1, fallback="none", on_failure="raise")
    with pytest.raises(SolverFailure, match="max_iter"):
        controller(solver).step(sqp_input())


def test_hold_last_applies_the_shifted_previous_plan():
    made = []

    def factory(P, A, settings):
        made.append(FlakyBackend(P, A, settings))
        return made[-1]

    c = controller(SolverConfig(max_iter=100000, fallback="none"), backend_factory=factory)
    inp = sqp_input()
    first = c.step(inp)
    assert not first.stats.failed[0]
    x1 = X0 + H * f_eq1(X0, first.u[0], PARAMS)
    inp2 = dataclasses.replace(inp, x=x1[None])
    made[0].fail = True
    second = c.step(inp2)
    assert second.stats.failed[0] and second.stats.status[0] is QPStatus.MAX_ITER
    # the shifted previous plan: u[l] = u_prev[l+1], last input repeated; states shifted, x[0] measured
    np.testing.assert_array_equal(second.u[0], np.clip(first.u_plan[0, 1], PARAMS.u_min, PARAMS.u_max))
    np.testing.assert_array_equal(second.u_plan[0, :-1], first.u_plan[0, 1:])
    np.testing.assert_array_equal(second.u_plan[0, -1], first.u_plan[0, -1])
    # local-frame round trip (subtract and add the origin): a few ulps of O(1) positions
    np.testing.assert_allclose(second.x_plan[0, 1:-1], first.x_plan[0, 2:], rtol=0, atol=1e-14)
    np.testing.assert_allclose(second.x_plan[0, 0], x1, rtol=0, atol=1e-14)
    # and the controller recovers when the solver does
    made[0].fail = False
    third = c.step(dataclasses.replace(inp, x=(x1 + H * f_eq1(x1, second.u[0], PARAMS))[None]))
    assert not third.stats.failed[0] and np.all(np.isfinite(third.u))


def test_hold_last_counts_failures_in_a_run(single_run):
    s, _ = single_run
    s_fail = dataclasses.replace(s, solver=dataclasses.replace(s.solver, max_iter=1, fallback="none"))
    r = simulate(s_fail, make_backend, steps=10)
    assert r.failed.all() and np.all(r.status == STATUS_CODES[QPStatus.MAX_ITER])
    assert np.all(np.isfinite(r.x))
    # with the interior-point fallback the same QPs are solved, not failed
    s_fb = dataclasses.replace(s, solver=dataclasses.replace(s.solver, max_iter=1, fallback="clarabel"))
    r_fb = simulate(s_fb, make_backend, steps=10)
    assert not r_fb.failed.any() and r_fb.fallback.all()


# --------------------------------------------------------------------------------------------------
# (g) applied inputs lie exactly inside the input box (C11)


def test_applied_inputs_lie_in_the_input_box(single_run, head_on_runs):
    for s, r in [single_run, *head_on_runs.values()]:
        lo, hi = s.model.params().u_min, s.model.params().u_max
        assert np.all(r.u >= lo) and np.all(r.u <= hi)  # exactly: no tolerance
    # non-vacuous: the box is reached (the head-on manoeuvre saturates thrust or tilt)
    _, r = head_on_runs["first"]
    assert np.any(np.isclose(r.u, PARAMS.u_min) | np.isclose(r.u, PARAMS.u_max))


# --------------------------------------------------------------------------------------------------
# (h) C13: only the current p, v of the other UAVs reach a controller


def test_controller_input_carries_only_current_states():
    names = {f.name for f in dataclasses.fields(ControllerInput)}
    assert names == {"x", "x_ref", "u_ref", "obstacles", "obstacle_used",
                     "others_p", "others_v", "others_used"}
    assert list(inspect.signature(RTIController.step).parameters) == ["self", "inp"]
    inp = sqp_input()
    assert inp.others_p.shape == (1, 1, 3) and inp.others_v.shape == (1, 1, 3)  # (B, J, 3): no horizon axis


def test_perceive_returns_current_relative_positions_and_velocities():
    rng = np.random.default_rng(0)
    n = 5
    p, v = rng.normal(0, 2, (n, 3)), rng.normal(0, 1, (n, 3))
    x_own = np.concatenate([p[1], v[1], np.zeros(3)])
    sensed = agent.sensing_sets(p, 6.0, 4)
    obs = agent.perceive(1, p, v, x_own, np.array([0, 3]), np.ones(2), np.zeros((n, 3)), sensed[1],
                         np.zeros((0, 3)), np.array([], dtype=int))
    s = sensed[1][sensed[1] >= 0]
    assert 1 not in s
    np.testing.assert_array_equal(obs.sensed_rel_p, p[s] - p[1])
    np.testing.assert_array_equal(obs.sensed_v, v[s])
    np.testing.assert_array_equal(obs.neighbour_rel_p, p[[0, 3]] - p[1])
    for f in dataclasses.fields(obs):
        val = getattr(obs, f.name)
        if isinstance(val, np.ndarray):
            assert val.ndim <= 2, f.name  # per-UAV rows at most: no predicted trajectories
    # perceive is given the swarm's *current* measured p and v and nothing plan-like
    params = set(inspect.signature(agent.perceive).parameters)
    assert not {name for name in params if "plan" in name or "traj" in name}
    ci = agent.controller_input([obs], np.zeros((1, 11, 9)), np.zeros((1, 4)), 1, 4)
    np.testing.assert_allclose(ci.others_p[0, : s.size], p[s], atol=1e-15)  # back to absolute
    np.testing.assert_array_equal(ci.others_v[0, : s.size], v[s])
