"""The CasADi NLP of repro.benchmarks.ipopt is the NLP our QP linearises, so the IPOPT comparison is fair.

Checks, independently of the benchmark loops: (1) the NLP's cost equals our QP's objective
(½wᵀPw + qᵀw + const from repro.core.qp) on random feasible trajectories; (2) its dynamics rows equal
repro.core.dynamics' Euler step; (3) its constraint residuals equal those of our QP rows linearised at
the same point (same constraints, same stages, same bounds); (4) one IPOPT solve of a tiny horizon
reaches the optimum our full SQP reaches on the same ControllerInput.
"""

from __future__ import annotations

import dataclasses

import casadi as ca  # in the [test] extra: these tests must run, not skip, wherever `make test` runs
import numpy as np
import pytest

from repro.benchmarks import ipopt as bench_ipopt
from repro.core import dynamics
from repro.core.qp import NS, NX, QPData, QPLayout, QPWeights, linearise
from repro.core.rti import ControllerInput, RTIController
from repro.core.scenario import NMPCConfig, SolverConfig

PARAMS = dynamics.QuadrotorParams()
H = 0.05


def _weights(rng) -> QPWeights:
    return QPWeights(q_diag=rng.uniform(0.0, 300.0, 9), qu_diag=rng.uniform(0.5, 2.0, 4), slack_l1=1e5,
                     slack_l2=1e3, slack_scale=0.1, slack_weights=rng.uniform(1.0, 10.0, NS))


def _feasible_trajectory(rng, N):
    """Random inputs inside the box and the Euler roll-out they produce (dynamically feasible)."""
    x = np.zeros((N + 1, NX))
    x[0, :3] = rng.normal(0.0, 1.0, 3)
    x[0, 3:6] = rng.normal(0.0, 0.5, 3)
    x[0, 6:] = rng.uniform(-0.2, 0.2, 3)
    u = rng.uniform(PARAMS.u_min, PARAMS.u_max, (N, 4))
    for l in range(N):
        x[l + 1] = dynamics.euler_step(x[l], u[l], H, PARAMS)
    return x, u


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_casadi_cost_equals_our_qp_objective(seed):
    rng = np.random.default_rng(seed)
    N = 6
    w = _weights(rng)
    x, u = _feasible_trajectory(rng, N)
    x_ref = x + rng.normal(0.0, 0.3, x.shape)
    u_ref = rng.uniform(PARAMS.u_min, PARAMS.u_max)
    s = rng.uniform(0.0, 0.05, (N, NS))
    # Tracking part alone (slacks zero), then with slacks (their penalty dominates the total, so it is
    # checked on its own too). Sums of O(1e3) double-precision terms; the cancellation of ½wᵀPw against
    # qᵀw + const loses ~1e-12 relative: 1e-9 relative is the bar and leaves a wide margin.
    for slacks in (None, s):
        a = bench_ipopt.ocp_cost(x, u, x_ref, u_ref, w, slacks, via="casadi")
        b = bench_ipopt.ocp_cost(x, u, x_ref, u_ref, w, slacks, via="qp")
        assert a == pytest.approx(b, rel=1e-9)
        assert a > 0.0


def test_casadi_euler_step_equals_numpy():
    rng = np.random.default_rng(3)
    xs = ca.SX.sym("x", NX)
    us = ca.SX.sym("u", 4)
    F = ca.Function("F", [xs, us], [bench_ipopt.euler_step_casadi(xs, us, H, PARAMS)])
    for _ in range(20):
        x = rng.normal(0.0, 1.0, NX)
        u = rng.uniform(PARAMS.u_min, PARAMS.u_max)
        # same closed-form expressions evaluated in a different order: agreement to a few ulp of |x| ~ 10
        np.testing.assert_allclose(np.array(F(x, u)).ravel(), dynamics.euler_step(x, u, H, PARAMS),
                                   rtol=0, atol=1e-13)


def _residuals_qp(layout, A, w, lo, hi):
    """Per family (N, k) residuals of the QP rows: A w - lo (lower bounds), hi - A w (upper); inf if free."""
    r = A @ w
    lo_r = np.where(np.isfinite(lo), r - lo, np.inf)
    hi_r = np.where(np.isfinite(hi), hi - r, np.inf)
    rb, N, M, J = layout.row_blocks, layout.N, layout.M, layout.J
    area = np.minimum(lo_r, hi_r)[rb["area"]].reshape(N, 6)  # rows 2*axis + side
    return {"dyn": (r - lo)[rb["dyn"]].reshape(N, NX), "area": area,
            "speed": hi_r[rb["speed"]].reshape(N, 1), "obstacle": lo_r[rb["obstacle"]].reshape(N, M),
            "reciprocal": lo_r[rb["reciprocal"]].reshape(N, J)}


def _residuals_nlp(ocp, g, lbg, ubg):
    N, M = ocp.layout.N, ocp.layout.M
    g, lbg, ubg = (a.reshape(N, ocp.n_g_stage) for a in (g, lbg, ubg))
    lo_r = np.where(np.isfinite(lbg), g - lbg, np.inf)
    hi_r = np.where(np.isfinite(ubg), ubg - g, np.inf)
    both = np.minimum(lo_r, hi_r)
    o = NX + 7
    return {"dyn": g[:, :NX], "area": both[:, NX : NX + 6], "speed": hi_r[:, NX + 6 : NX + 7],
            "obstacle": lo_r[:, o : o + M], "reciprocal": lo_r[:, o + M :]}


def test_nlp_constraints_match_qp_rows_at_the_linearisation_point():
    """At w = linearisation point each tangent QP row has its NLP constraint's residual, same stages."""
    rng = np.random.default_rng(4)
    N, M, J = 6, 2, 2
    w8 = _weights(rng)
    layout = QPLayout(N, M, J, w8)
    x, u = _feasible_trajectory(rng, N)
    x[:, :3] -= x[0, :3]  # local frame, as the controllers build it
    s = rng.uniform(0.0, 0.05, (N, NS))
    th = np.tile([0.6, 0.6, 0.72], (N + 1, 1)) * (1.0 + 0.1 * np.arange(N + 1))[:, None]
    act = rng.random((1, J, N + 1)) < 0.6
    act[..., :2] = False
    data = QPData(x0=x[None, 0], x_ref=x[None] + 0.1, u_ref=u[None, 0], p_min=np.array([[-1.0, -1.0, -0.5]]),
                  p_max=np.array([[1.0, 1.0, 0.5]]), v_limit=1.0,
                  obstacles=np.array([[[0.8, 0.1, 0.5], [-0.5, 0.4, 0.3]]]),
                  obstacle_used=np.array([[True, False]]),
                  neighbours=x[None, None, :, :3] + rng.normal(0.0, 0.5, (1, J, N + 1, 3)), rec_active=act,
                  theta_tilde=th)
    Ax, _, lo, hi = linearise(layout, data, x[None], u[None], PARAMS, H)
    A = layout.pattern(Ax[0])
    w = layout.join(x, u, s)
    ocp = bench_ipopt.IpoptOCP(layout, PARAMS, H)
    par, _, _, lbg, ubg = ocp.problem_data(data, 0)
    g = np.array(ocp.constraint_function(w, par)).ravel()
    rq, rn = _residuals_qp(layout, A, w, lo[0], hi[0]), _residuals_nlp(ocp, g, lbg, ubg)
    for family in rq:
        # the same rows are free (inf) in both; finite residuals agree up to the 1e-12 norm smoothing
        # and rounding of O(1) quantities
        np.testing.assert_array_equal(np.isinf(rq[family]), np.isinf(rn[family]), err_msg=family)
        fin = np.isfinite(rq[family])
        np.testing.assert_allclose(rn[family][fin], rq[family][fin], rtol=0, atol=1e-9, err_msg=family)
    assert np.isfinite(rq["reciprocal"]).sum() == act[0, :, 1:].sum()  # the test exercises reciprocal rows


def _tiny_case(obstacle_y: float):
    """N = 5, one cylinder and one oncoming UAV, speed limit binding (constraints active at the optimum)."""
    N = 5
    x0 = np.array([0.0, 0.0, 1.0, 1.5, 0.0, 0.2, 0.0, 0.0, 0.0])
    x_ref = np.zeros((1, N + 1, NX))
    x_ref[0, :, 0] = 2.0 * H * np.arange(N + 1)
    x_ref[0, :, 2] = 1.0
    x_ref[0, :, 3] = 2.0
    inp = ControllerInput(x=x0[None], x_ref=x_ref, u_ref=np.array([[PARAMS.g, 0.0, 0.0, 0.0]]),
                          obstacles=np.array([[[0.5, obstacle_y, 0.5]]]), obstacle_used=np.ones((1, 1), bool),
                          others_p=np.array([[[0.9, -0.75, 1.0]]]), others_v=np.array([[[-1.0, 0.0, 0.0]]]),
                          others_used=np.ones((1, 1), bool))
    nmpc = dataclasses.replace(NMPCConfig(), horizon=N, m_r=0, reciprocal_mode="horizon", speed_margin=0.0)
    return inp, nmpc, ([-5.0, -5.0, 0.3], [5.0, 5.0, 1.05], 1.6)


# obstacle_y 0.45: constraints bind without slack; 0.40: a slack is needed
@pytest.mark.parametrize("obstacle_y", [0.45, 0.40])
def test_ipopt_reaches_our_full_sqp_optimum(obstacle_y):
    from repro.solvers.osqp_backend import make_backend

    inp, nmpc, (p_min, p_max, v_max) = _tiny_case(obstacle_y)
    # tight OSQP (polished) and SQP tolerances so that the SQP is converged, not a benchmark setting
    solver = dataclasses.replace(SolverConfig(), mode="sqp", eps_abs=1e-9, eps_rel=1e-9, polishing=True,
                                 max_iter=20000, sqp_tol=1e-9, sqp_max_iter=100)
    box = {"p_min": p_min, "p_max": p_max, "v_max": v_max, "n_obstacles": 1, "n_neighbours": 1}
    sqp = RTIController(batch=1, params=PARAMS, nmpc=nmpc, solver=solver, backend_factory=make_backend, **box)
    tight = {"tol": 1e-10, "constr_viol_tol": 1e-10, "bound_relax_factor": 0.0}
    ip = bench_ipopt.IpoptController(batch=1, params=PARAMS, nmpc=nmpc, solver=solver, ipopt_options=tight, **box)
    a, b = sqp.step(inp), ip.step(inp)
    assert a.stats.status[0].usable and b.stats.status[0].usable
    assert a.stats.sqp_iterations[0] < solver.sqp_max_iter  # the SQP converged (step < sqp_tol)
    weights = sqp.layout.weights
    origin = np.concatenate([inp.x[0, :3], np.zeros(6)])

    def cost(out, slack):
        return bench_ipopt.ocp_cost(out.x_plan[0] - origin, out.u_plan[0], inp.x_ref[0] - origin,
                                    inp.u_ref[0], weights, slack)

    # RTIController does not expose its slacks: compare the tracking cost and, separately, the largest
    # violation either leaves (0 for y = 0.45, ~0.02 m for y = 0.40); both are solved to ~1e-9, so 1e-6 m
    np.testing.assert_allclose(a.stats.max_slack, b.stats.max_slack, rtol=0, atol=1e-6)
    c_sqp, c_ip = cost(a, None), cost(b, None)
    # both solvers stop at ~1e-9 primal/dual accuracy; multipliers are <= ~1e4, so the optimal cost agrees
    # to ~1e-5 absolute on a cost of ~2e2: 1e-6 relative has a 20x margin over that
    assert c_ip == pytest.approx(c_sqp, rel=1e-6)
    # The yaw-rate input is nearly flat in the cost (Q_u = 1, psi enters f only at second order), so inputs
    # are fixed only to ~sqrt(cost tol / (2 min Q_u)) = sqrt(1e-5 / 2) ~ 3e-3; the applied u_0 is far tighter.
    np.testing.assert_allclose(b.u_plan, a.u_plan, rtol=0, atol=3e-3)
    np.testing.assert_allclose(b.u[0], a.u[0], rtol=0, atol=1e-4)


def test_the_ipopt_controller_flies_the_bench_hexagon_through_the_swarm():
    """make bench's CasADi + IPOPT row: the controller is built by the same Swarm as the RTI (with every keyword the
    RTI controller takes, sim.trace's included) and flies three steps."""
    from repro.benchmarks import ipopt

    r = ipopt.run_hexagon(steps=3)
    assert r["median_ms"] > 0 and r["median_iterations"] >= 1
