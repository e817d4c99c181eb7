"""The merit function and line search of full SQP (repro.core.sqp), checked against repro.core.qp's own QP.

(1) At a dynamically consistent iterate the merit equals the QP's objective at that point with the
slacks at their smallest feasible value: the QP's tangent rows are exact at their own point, so the
two (one from norms, one from linearised rows) must agree. (2) The QP step is a descent direction
of the merit (finite differences). (3) Constraint violations are the hand-computed ones.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from repro.core import dynamics, sqp
from repro.core.qp import NX, QPData, QPLayout, QPWeights, linearise_coo
from repro.core.scenario import SolverConfig
from repro.solvers.osqp_backend import make_backend

PARAMS = dynamics.QuadrotorParams()
H = 0.05
N, M, J = 6, 1, 1


def _case(obstacle_y: float):
    """One UAV at 1.5 m/s towards a cylinder and a neighbour, speed limit binding: soft rows violated."""
    w = QPWeights(q_diag=np.array([50.0, 50, 50, 5, 5, 5, 1, 1, 1]), qu_diag=np.ones(4), slack_l1=1e4,
                  slack_l2=1e3, slack_scale=100.0, slack_weights=np.array([1.0, 2.0, 3.0, 4.0]))
    lay = QPLayout(N, M, J, w)
    x0 = np.array([0.0, 0.0, 0.0, 1.5, 0.0, 0.2, 0.05, 0.1, 0.0])
    u = np.tile([PARAMS.g + 1.0, 0.1, 0.2, 0.0], (N, 1))[None]
    x = sqp.rollout(x0[None], u, H, PARAMS)
    x_ref = np.zeros((1, N + 1, NX))
    x_ref[0, :, 0] = 2.0 * H * np.arange(N + 1)
    act = np.ones((1, J, N + 1), bool)
    act[..., :2] = False
    th = np.tile([0.3, 0.3, 0.4], (N + 1, 1))
    data = QPData(x0=x0[None], x_ref=x_ref, u_ref=np.array([[PARAMS.g, 0, 0, 0]]),
                  p_min=np.array([[-5.0, -5.0, -0.02]]), p_max=np.array([[5.0, 5.0, 5.0]]), v_limit=1.4,
                  obstacles=np.array([[[0.35, obstacle_y, 0.2]]]), obstacle_used=np.ones((1, 1), bool),
                  neighbours=np.tile([0.4, -0.2, 0.05], (1, J, N + 1, 1)), rec_active=act, theta_tilde=th)
    return lay, data, x, u


@pytest.mark.parametrize("obstacle_y", [0.05, 2.0])
def test_merit_equals_qp_objective_at_a_consistent_point(obstacle_y):
    lay, data, x, u = _case(obstacle_y)
    vals, q, lo, hi = linearise_coo(lay, data, x, u, PARAMS, H)
    w = lay.join(x, u)
    rows = sqp.constraint_rows(lay, vals, w)
    # the point's own QP: the dynamics rows hold (consistent point), to rounding of O(1) numbers
    dyn = lay.row_blocks["dyn"]
    np.testing.assert_allclose(rows[:, dyn], lo[:, dyn], rtol=0, atol=1e-12)
    phi = sqp.merit(lay, data, q, x, u)
    viol = sqp.violations(lay, data, x)
    assert viol.max() > 0.01  # soft rows are violated: the slack terms are exercised
    # QP objective with the smallest slacks for its rows: model_decrease against a point of objective 0
    zero_obj = np.zeros_like(w)
    m0 = sqp.model_decrease(lay, q, rows, lo, hi, w, zero_obj)
    # both are sums of O(1e4) double terms: agreement to 1e-9 relative is rounding with a wide margin
    assert phi[0] == pytest.approx(m0[0], rel=1e-9)


def test_violations_match_hand_computation():
    lay, data, x, _ = _case(0.05)
    v = sqp.violations(lay, data, x)[0]  # (N, 4), index l-1 for stage l
    p, vel = x[0, :, :3], x[0, :, 3:6]
    for l in range(1, N + 1):
        area = max(0.0, (data.p_min[0] - p[l]).max(), (p[l] - data.p_max[0]).max()) if l >= 2 else 0.0
        speed = max(0.0, np.linalg.norm(vel[l]) - data.v_limit)
        obs = max(0.0, 0.2 - np.linalg.norm(p[l, :2] - [0.35, 0.05])) if l >= 2 else 0.0
        rec = max(0.0, 1.0 - np.linalg.norm((p[l] - [0.4, -0.2, 0.05]) / data.theta_tilde[l])) if l >= 2 else 0.0
        np.testing.assert_allclose(v[l - 1], [area, speed, obs, rec], rtol=0, atol=1e-14)


def test_qp_step_is_a_descent_direction_of_the_merit():
    lay, data, x, u = _case(0.05)
    vals, q, lo, hi = linearise_coo(lay, data, x, u, PARAMS, H)
    settings = dataclasses.replace(SolverConfig(),
                                   eps_abs=1e-9, eps_rel=1e-9, max_iter=100000)
    be = make_backend(lay.P, lay.pattern(), settings)
    sol = be.solve(q[0], lo[0], hi[0], vals[0, lay.csc_perm])
    assert sol.status.usable
    du = lay.split(sol.x)[1][None] - u
    phi0 = sqp.merit(lay, data, q, x, u)[0]
    # one-sided difference at eps = 1e-6 (the merit is piecewise smooth): a clearly negative slope
    eps = 1e-6
    u_e = u + eps * du
    slope = (sqp.merit(lay, data, q, sqp.rollout(data.x0, u_e, H, PARAMS), u_e)[0] - phi0) / eps
    w = lay.join(x, u)
    dec = sqp.model_decrease(lay, q, sqp.constraint_rows(lay, vals, w), lo, hi, w, sol.x[None])[0]
    assert dec > 0.0
    # a convex model that is first-order exact bounds the directional derivative by -(its decrease)
    assert slope <= -dec * (1.0 - 1e-3)
    alpha, u_new, x_new, s_new = sqp.line_search(lay, data, q, u, du, np.array([dec]), H, PARAMS)
    np.testing.assert_array_equal(s_new, lay.weights.slack_scale * sqp.violations(lay, data, x_new).reshape(1, -1))
    assert 0.0 < alpha[0] <= 1.0
    assert sqp.merit(lay, data, q, x_new, u_new)[0] <= phi0 - sqp.ARMIJO * alpha[0] * dec


@pytest.mark.parametrize("seed", [0, 1])
def test_rollout_equals_repeated_euler_steps(seed):
    """The loop-free roll-out against N calls of dynamics.euler_step, for a batch of 3 and random
    states / inputs in the box. Same arithmetic reassociated: observed 9e-16 on |x| <= 3; 1e-12 is
    rounding with a wide margin, far below any effect on a line search."""
    rng = np.random.default_rng(seed)
    x0 = rng.normal(0.0, 1.0, (3, NX))
    u = rng.uniform(PARAMS.u_min, PARAMS.u_max, (3, 10, 4))
    ref = np.empty((3, 11, NX))
    ref[:, 0] = x0
    for l in range(10):
        ref[:, l + 1] = dynamics.euler_step(ref[:, l], u[:, l], H, PARAMS)
    np.testing.assert_allclose(sqp.rollout(x0, u, H, PARAMS), ref, rtol=0, atol=1e-12)
