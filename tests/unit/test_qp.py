"""Tests of repro.core.qp (one agent's OCP, eq. 18, linearised into a sparse QP) and its OSQP solve.

The constraint matrix is rebuilt here from the documented layout and the constraint formulas of
docs/model.md#collision-check, docs/model.md#obstacles, docs/model.md#limits (dynamics by central differences, tangent
half-spaces by hand), and the tangent
half-spaces are checked by sampling against the true non-convex sets.
"""

import numpy as np
import pytest

from repro.core import dynamics, ellipsoid
from repro.core.dynamics import QuadrotorParams
from repro.core.qp import NS, NU, NX, QPData, QPLayout, QPWeights, linearise
from repro.core.scenario import NMPCConfig, SolverConfig
from repro.core.status import QPStatus
from repro.solvers.osqp_backend import make_backend

PARAMS = QuadrotorParams()
H = 0.05
N, M, J = 6, 2, 2
NMPC = NMPCConfig()  # the shipped defaults (base.toml repeats them)
WEIGHTS = QPWeights(q_diag=np.asarray(NMPC.q_diag, float), qu_diag=np.asarray(NMPC.qu_diag, float),
                    slack_l1=NMPC.slack_l1, slack_l2=NMPC.slack_l2, slack_scale=NMPC.slack_scale,
                    slack_weights=np.asarray(NMPC.slack_weights, float))
THETA = np.asarray(NMPC.theta, float)


@pytest.fixture(scope="module")
def layout():
    return QPLayout(N, M, J, WEIGHTS)


def col_x(l, a=0):
    return NX * l + a


def col_u(l, a=0):
    return NX * (N + 1) + NU * l + a


def col_s(l, fam):  # stage l = 1..N, family 0 area, 1 speed, 2 obstacle, 3 reciprocal
    return NX * (N + 1) + NU * N + NS * (l - 1) + fam


def cruise_state(v=1.0):
    """Local-frame state at the origin flying +x at v with the steady drag-compensating pitch (claim C20,
    docs/claims.md)."""
    x = np.zeros(NX)
    x[3] = v
    x[7] = np.arctan(PARAMS.drag[0] * v / PARAMS.g)
    return x


def make_data(rng) -> QPData:
    """A batch of one agent, in its local frame, with one live obstacle and one live neighbour slot.

    The obstacle sits just left of the straight reference path, so its row binds; the neighbour
    hovers above the path near stage 3, which is the only stage flagged (as "first" would do).
    """
    x0 = cruise_state()
    l = np.arange(N + 1)
    x_ref = np.tile(x0, (N + 1, 1))
    x_ref[:, 0] = l * H * 1.0
    obstacles = np.array([[0.32, 0.39, 0.40], [1e3, 1e3, 1.0]])
    neighbours = np.zeros((J, N + 1, 3))
    neighbours[0] = [0.15, 0.0, 0.78]
    neighbours[1] = [1e3, 1e3, 1e3]
    rec_active = np.zeros((J, N + 1), bool)
    rec_active[0, 3] = True
    r_hat = ellipsoid.error_ball_radius(l, H, PARAMS.thrust_max, 2)
    return QPData(
        x0=x0[None], x_ref=x_ref[None], u_ref=np.array([[PARAMS.g, 0.0, x0[7], 0.0]]),
        p_min=np.array([[-2.0, -7.0, -1.0]]), p_max=np.array([[45.0, 7.0, 2.0]]), v_limit=2.48,
        obstacles=obstacles[None], obstacle_used=np.array([[True, False]]),
        neighbours=neighbours[None], rec_active=rec_active[None],
        theta_tilde=ellipsoid.outer_semi_axes(THETA, r_hat),
    )


def lin_point(rng, data, scale=1.0):
    """A dynamically consistent linearisation point: an Euler roll-out of perturbed inputs."""
    u = data.u_ref[0] + scale * rng.normal(0.0, [1.0, 0.1, 0.1, 0.05], (N, NU))
    x = np.empty((N + 1, NX))
    x[0] = data.x0[0]
    for k in range(N):
        x[k + 1] = dynamics.euler_step(x[k], u[k], H, PARAMS)
    x[1:, :3] += scale * rng.normal(0.0, 0.05, (N, 3))  # and off the roll-out in position
    return x[None], u[None]


def fd_jacobian(fun, z, step=1e-6):
    """Central-difference Jacobian of fun at the vector z."""
    cols = []
    for k in range(z.size):
        e = np.zeros(z.size)
        e[k] = step
        cols.append((fun(z + e) - fun(z - e)) / (2 * step))
    return np.stack(cols, axis=-1)


def expected_A(layout, data, x_lin, u_lin):
    """The constraint matrix written out from the formulas, row block by row block (dense)."""
    A = np.zeros((layout.n_con, layout.n_var))
    rb = layout.row_blocks
    inv = 1.0 / WEIGHTS.slack_scale
    A[rb["init"], :NX] = np.eye(NX)
    r0 = rb["dyn"].start
    for l in range(N):
        # Euler step differentiated numerically: independent of dynamics.euler_jacobians
        z = np.concatenate([x_lin[0, l], u_lin[0, l]])
        jac = fd_jacobian(lambda z: dynamics.euler_step(z[:NX], z[NX:], H, PARAMS), z)
        rows = slice(r0 + NX * l, r0 + NX * (l + 1))
        A[rows, col_x(l + 1):col_x(l + 1) + NX] = np.eye(NX)
        A[rows, col_x(l):col_x(l) + NX] = -jac[:, :NX]
        A[rows, col_u(l):col_u(l) + NU] = -jac[:, NX:]
    for k in range(NU * N):
        A[rb["inputs"].start + k, col_u(0) + k] = 1.0
    for k in range(NS * N):
        A[rb["slack"].start + k, col_s(1, 0) + k] = 1.0
    for l in range(1, N + 1):
        for ax in range(3):
            for side, sign in ((0, +1.0), (1, -1.0)):
                r = rb["area"].start + 6 * (l - 1) + 2 * ax + side
                A[r, col_x(l, ax)] = 1.0
                A[r, col_s(l, 0)] = sign * inv
        v = x_lin[0, l, 3:6]
        r = rb["speed"].start + l - 1
        A[r, col_x(l, 3):col_x(l, 3) + 3] = v / np.linalg.norm(v)  # gradient of ||v|| at v_lin
        A[r, col_s(l, 1)] = -inv
        for m in range(M):
            d = x_lin[0, l, :2] - data.obstacles[0, m, :2]
            r = rb["obstacle"].start + M * (l - 1) + m
            A[r, col_x(l):col_x(l) + 2] = d / np.linalg.norm(d)  # gradient of ||L_o p - c||
            A[r, col_s(l, 2)] = inv
        for j in range(J):
            y = (x_lin[0, l, :3] - data.neighbours[0, j, l]) / data.theta_tilde[l]
            r = rb["reciprocal"].start + J * (l - 1) + j
            # gradient of ||Θ̃⁻¹(p - p_j)||
            A[r, col_x(l):col_x(l) + 3] = y / np.linalg.norm(y) / data.theta_tilde[l]
            A[r, col_s(l, 3)] = inv
    return A


# --------------------------------------------------------------------------------------------------
# Layout and sparsity pattern


def test_sizes_match_the_documented_layout(layout):
    assert layout.n_var == NX * (N + 1) + NU * N + NS * N
    assert layout.n_con == NX + NX * N + NU * N + NS * N + 6 * N + N + M * N + J * N
    blocks = sorted(layout.row_blocks.values(), key=lambda s: s.start)
    assert blocks[0].start == 0 and blocks[-1].stop == layout.n_con
    assert all(a.stop == b.start for a, b in zip(blocks, blocks[1:], strict=False))  # contiguous, no gaps


def test_csc_permutation_is_a_bijection(layout):
    np.testing.assert_array_equal(np.sort(layout.csc_perm), np.arange(layout.nnz))
    A = layout.pattern()
    assert A.nnz == layout.nnz and A.has_sorted_indices
    coo = A.tocoo()
    assert len(set(zip(coo.row.tolist(), coo.col.tolist(), strict=True))) == layout.nnz  # no duplicates


def test_pattern_is_fixed_and_holds_every_nonzero(layout):
    rng = np.random.default_rng(1)
    data = make_data(rng)
    hover_x = np.tile(data.x0, (1, N + 1, 1))
    hover_x[..., 3:] = 0.0  # zero angles and thrust along z: many Jacobian entries vanish numerically
    hover_x[..., 3] = 1e-3  # (a tiny speed keeps the speed row's normal defined)
    hover_x[0, 1:, :3] = np.array([0.0, 0.0, 0.1])
    hover_u = np.tile(data.u_ref[:, None], (1, N, 1))
    hover_u[..., 2] = 0.0
    points = [lin_point(rng, data), lin_point(rng, data, scale=2.0), (hover_x, hover_u)]
    mats = []
    for x_lin, u_lin in points:
        vals, *_ = linearise(layout, data, x_lin, u_lin, PARAMS, H)
        assert vals.shape == (1, layout.nnz)
        A = layout.pattern(vals[0])
        # stored entries never disappear (explicit zeros are kept), so OSQP's update(Ax=...) stays valid
        assert A.nnz == layout.nnz
        np.testing.assert_array_equal(A.indices, layout.A_indices)
        np.testing.assert_array_equal(A.indptr, layout.A_indptr)
        # every true non-zero lies inside the fixed pattern
        dense = expected_A(layout, data, x_lin, u_lin)
        support = layout.pattern(np.ones(layout.nnz)).toarray() != 0
        assert not np.any((np.abs(dense) > 1e-9) & ~support)
        mats.append(A)
    assert np.abs(mats[0] - mats[1]).max() > 1e-3  # the values did change between the points


def test_linearised_rows_equal_the_constraint_gradients(layout):
    rng = np.random.default_rng(2)
    data = make_data(rng)
    x_lin, u_lin = lin_point(rng, data)
    vals, *_ = linearise(layout, data, x_lin, u_lin, PARAMS, H)
    A = layout.pattern(vals[0]).toarray()
    # Central differences with step 1e-6 on O(1..100) functions: truncation ~1e-12, rounding
    # ~1e-16 * 100 / 1e-6 = 1e-8; wrong entries would be O(0.01..1).
    np.testing.assert_allclose(A, expected_A(layout, data, x_lin, u_lin), atol=1e-7, rtol=0)


def test_dynamics_rows_use_euler_jacobians(layout):
    rng = np.random.default_rng(3)
    data = make_data(rng)
    x_lin, u_lin = lin_point(rng, data)
    vals, q, lo, hi = linearise(layout, data, x_lin, u_lin, PARAMS, H)
    A = layout.pattern(vals[0]).toarray()
    Ad, Bd = dynamics.euler_jacobians(x_lin[0, :N], u_lin[0], H, PARAMS)
    r0 = layout.row_blocks["dyn"].start
    for l in range(N):
        rows = slice(r0 + NX * l, r0 + NX * (l + 1))
        # linearise writes the thrust-direction block itself: the same formulas, so equal up to the
        # rounding of O(1) entries (observed 1e-18)
        np.testing.assert_allclose(A[rows, col_x(l):col_x(l) + NX], -Ad[l], rtol=0, atol=1e-15)
        np.testing.assert_allclose(A[rows, col_u(l):col_u(l) + NU], -Bd[l], rtol=0, atol=1e-15)
        np.testing.assert_array_equal(A[rows, col_x(l + 1):col_x(l + 1) + NX], np.eye(NX))
    # The affine term makes the linearisation exact at its own point: for a w whose states are
    # the Euler roll-out of its inputs, A_dyn w = f(x_l, u_l) - A x_l - B u_l + A x_l + B u_l.
    x_roll = np.empty((N + 1, NX))
    x_roll[0] = x_lin[0, 0]
    for k in range(N):
        x_roll[k + 1] = dynamics.euler_step(x_roll[k], u_lin[0, k], H, PARAMS)
    w = layout.join(x_roll[None], u_lin)[0]
    dyn = layout.row_blocks["dyn"]
    np.testing.assert_array_equal(lo[0, dyn], hi[0, dyn])
    # rounding of O(10) numbers summed over 13 terms
    np.testing.assert_allclose((A @ w)[dyn], lo[0, dyn], atol=1e-12)
    # and the affine term equals f(x̄, ū) h + x̄ - A x̄ - B ū computed from dynamics.euler_step
    xb, ub = x_lin[0, :N], u_lin[0]
    c = (dynamics.euler_step(xb, ub, H, PARAMS) - np.einsum("nij,nj->ni", Ad, xb)
         - np.einsum("nij,nj->ni", Bd, ub))
    np.testing.assert_allclose(lo[0, dyn], c.ravel(), rtol=0, atol=1e-12)


def test_bounds_follow_the_documented_constraints(layout):
    rng = np.random.default_rng(4)
    data = make_data(rng)
    x_lin, u_lin = lin_point(rng, data)
    _, q, lo, hi = linearise(layout, data, x_lin, u_lin, PARAMS, H)
    lo, hi, rb = lo[0], hi[0], layout.row_blocks
    np.testing.assert_array_equal(lo[rb["init"]], data.x0[0])
    np.testing.assert_array_equal(hi[rb["init"]], data.x0[0])
    np.testing.assert_array_equal(lo[rb["inputs"]], np.tile(PARAMS.u_min, N))
    np.testing.assert_array_equal(hi[rb["inputs"]], np.tile(PARAMS.u_max, N))
    assert np.all(lo[rb["slack"]] == 0) and np.all(np.isinf(hi[rb["slack"]]))
    # position rows of stage 1 are unbounded (p_1 = p_0 + h v_0 is fixed, see the next test)
    area_lo, area_hi = lo[rb["area"]].reshape(N, 3, 2), hi[rb["area"]].reshape(N, 3, 2)
    np.testing.assert_array_equal(area_lo[1:, :, 0], np.broadcast_to(data.p_min, (N - 1, 3)))
    np.testing.assert_array_equal(area_hi[1:, :, 1], np.broadcast_to(data.p_max, (N - 1, 3)))
    assert np.all(np.isinf(area_hi[..., 0])) and np.all(np.isinf(area_lo[..., 1]))
    assert np.all(np.isinf(area_lo[0])) and np.all(np.isinf(area_hi[0]))
    assert np.all(hi[rb["speed"]] == data.v_limit) and np.all(np.isinf(lo[rb["speed"]]))
    obs_lo = lo[rb["obstacle"]].reshape(N, M)
    assert np.all(np.isfinite(obs_lo[1:, 0])) and obs_lo[0, 0] == -np.inf
    assert np.all(obs_lo[:, 1] == -np.inf)  # unused slot: no constraint
    rec_lo = lo[rb["reciprocal"]].reshape(N, J)
    assert set(np.flatnonzero(np.isfinite(rec_lo[:, 0])) + 1) == {3}  # only the flagged stage 3
    assert np.all(rec_lo[:, 1] == -np.inf)
    # linear cost: -2 Q x_ref, -2 Q_u u_ref, L1 slack weight (with P = 2 diag(Q, Q_u, l2)); the slack
    # variable is s = scale v, so the weights per unit of v become l1 / scale and l2 / scale^2 per unit of s
    sc = WEIGHTS.slack_scale
    np.testing.assert_allclose(q[0, : layout.n_x], -2 * (data.x_ref[0] * WEIGHTS.q_diag).ravel(), rtol=1e-15)
    np.testing.assert_allclose(layout.pdiag[: layout.n_x], np.tile(2 * WEIGHTS.q_diag, N + 1), rtol=0)
    np.testing.assert_allclose(q[0, layout.s0:], np.tile(WEIGHTS.slack_l1 * WEIGHTS.slack_weights / sc, N),
                               rtol=1e-15)
    np.testing.assert_allclose(layout.pdiag[layout.s0:],
                               np.tile(2 * WEIGHTS.slack_l2 * WEIGHTS.slack_weights / sc**2, N), rtol=1e-15)


def test_stage_one_position_is_fixed_by_the_measured_state():
    """Why stage-1 position rows may be left unbounded: under Euler, p_1 = p_0 + h v_0 for any u_0,
    so no input can act on them (and bounding them would only force slacks after model mismatch)."""
    rng = np.random.default_rng(10)
    x0 = cruise_state() + rng.normal(0, 0.1, NX)
    u = rng.uniform(PARAMS.u_min, PARAMS.u_max, (50, NU))
    p1 = dynamics.euler_step(np.broadcast_to(x0, (50, NX)), u, H, PARAMS)[:, :3]
    np.testing.assert_allclose(p1, np.broadcast_to(x0[:3] + H * x0[3:6], (50, 3)), rtol=0, atol=1e-15)


# --------------------------------------------------------------------------------------------------
# Tangent half-spaces against the true sets


def _row(layout, vals, block, index):
    A = layout.pattern(vals[0]).tocsr()
    return A[layout.row_blocks[block].start + index].toarray()[0]


def test_obstacle_half_space_is_inside_the_true_feasible_set(layout):
    """docs/model.md#obstacles: n·(L_o p - c) >= r_o with n the unit normal at p_lin implies ||L_o p - c|| >= r_o."""
    rng = np.random.default_rng(5)
    data = make_data(rng)
    x_lin, u_lin = lin_point(rng, data)
    vals, _, lo, _ = linearise(layout, data, x_lin, u_lin, PARAMS, H)
    c, r_o = data.obstacles[0, 0, :2], data.obstacles[0, 0, 2]
    for l in range(2, N + 1):  # stage 1 is unbounded (fixed position)
        k = M * (l - 1)
        row, bound = _row(layout, vals, "obstacle", k), lo[0, layout.row_blocks["obstacle"].start + k]
        assert row[col_s(l, 2)] == 1.0 / WEIGHTS.slack_scale
        w_xy = row[col_x(l):col_x(l) + 2]
        # sample points around the disc; keep those satisfying the half-space with zero slack
        pts = c + rng.uniform(-3 * r_o, 3 * r_o, (20000, 2))
        inside_hs = pts @ w_xy >= bound
        assert inside_hs.sum() > 1000  # the test sees many points
        dist = np.linalg.norm(pts[inside_hs] - c, axis=1)
        assert dist.min() >= r_o - 1e-12  # rounding only
        # and it is the tangent: the boundary touches the disc at c + r_o n
        n = w_xy / np.linalg.norm(w_xy)
        assert (c + r_o * n) @ w_xy == pytest.approx(bound, abs=1e-12)


def test_reciprocal_half_space_is_inside_the_true_feasible_set(layout):
    """docs/model.md#collision-check: a·(p - p_j) >= 1 with a = ŷ/Θ̃ implies ||Θ̃⁻¹(p - p_j)|| >= 1 (Cauchy-Schwarz)."""
    rng = np.random.default_rng(6)
    data = make_data(rng)
    x_lin, u_lin = lin_point(rng, data)
    vals, _, lo, _ = linearise(layout, data, x_lin, u_lin, PARAMS, H)
    l = 3
    k = J * (l - 1)
    row, bound = _row(layout, vals, "reciprocal", k), lo[0, layout.row_blocks["reciprocal"].start + k]
    a = row[col_x(l):col_x(l) + 3]
    pj, th = data.neighbours[0, 0, l], data.theta_tilde[l]
    pts = pj + rng.uniform(-3, 3, (40000, 3)) * th
    keep = pts @ a >= bound
    assert keep.sum() > 1000
    assert np.linalg.norm((pts[keep] - pj) / th, axis=1).min() >= 1 - 1e-12  # rounding only
    # tangency at the point of the ellipsoid surface with outward normal along a
    y_hat = a * th / np.linalg.norm(a * th)
    assert (pj + th * y_hat) @ a == pytest.approx(bound, abs=1e-12)
    # Θ̃ of this stage is the trace-optimal outer ellipsoid of docs/model.md#ellipsoid, written out independently
    r = 0.5 * PARAMS.thrust_max * min(l * H, 2 * H) ** 2
    s = np.sqrt(np.sum(THETA**2) / 3)
    np.testing.assert_allclose(th, np.sqrt(THETA**2 + r**2 + r * (s + THETA**2 / s)), rtol=1e-14)


def test_speed_row_is_an_outer_approximation(layout):
    """docs/model.md#limits: n·v <= v_lim is tangent to the ball ||v|| <= v_lim, so it *contains* the ball.

    Points of the half-space may exceed the speed limit (by up to a second-order amount near the
    tangent point): the linearised constraint is an outer approximation, which is why the QP uses
    ``v_max - speed_margin`` and why C11 is checked on the plant.
    """
    rng = np.random.default_rng(7)
    data = make_data(rng)
    x_lin, u_lin = lin_point(rng, data)
    vals, _, _, hi = linearise(layout, data, x_lin, u_lin, PARAMS, H)
    l = 2
    row = _row(layout, vals, "speed", l - 1)
    n_v = row[col_x(l, 3):col_x(l, 3) + 3]
    vlim = hi[0, layout.row_blocks["speed"].start + l - 1]
    assert np.linalg.norm(n_v) == pytest.approx(1.0, abs=1e-14)
    ball = rng.normal(size=(20000, 3))
    ball *= vlim * rng.uniform(0, 1, (20000, 1)) ** (1 / 3) / np.linalg.norm(ball, axis=1, keepdims=True)
    assert np.all(ball @ n_v <= vlim + 1e-12)  # the true set lies inside the half-space
    tangent = np.cross(n_v, [0.0, 0.0, 1.0])
    tangent /= np.linalg.norm(tangent)
    v_out = vlim * n_v + 0.5 * tangent  # on the half-space boundary, outside the ball
    assert v_out @ n_v <= vlim + 1e-12 and np.linalg.norm(v_out) > vlim + 0.04


# --------------------------------------------------------------------------------------------------
# OSQP solution: feasibility and KKT conditions at the solver's own tolerances


def _solve(layout, data, x_lin, u_lin, eps, fallback="none"):
    # OSQP alone (no fallback), with room to converge: this QP takes ~370 ADMM iterations at
    # eps = 1e-5 and ~650 at 1e-8 (~3e3 and ~6.5e3 before the slacks were put in solver units)
    cfg = SolverConfig(eps_abs=eps, eps_rel=eps, max_iter=50000, fallback=fallback)
    vals, q, lo, hi = linearise(layout, data, x_lin, u_lin, PARAMS, H)
    backend = make_backend(layout.P, layout.pattern(), cfg)
    sol = backend.solve(q[0], lo[0], hi[0], vals[0])
    return sol, layout.pattern(vals[0]), q[0], lo[0], hi[0]


@pytest.mark.parametrize("eps", [1e-5, 1e-8])
def test_osqp_solution_satisfies_its_constraints_and_kkt(layout, eps):
    """OSQP stops when (unscaled residuals, ``scaled_termination`` off, its default)

        ||A x - z||_inf <= eps_abs + eps_rel max(||A x||, ||z||)                  (primal)
        ||P x + q + A^T y||_inf <= eps_abs + eps_rel max(||P x||, ||A^T y||, ||q||)   (dual)

    with z in [l, u] and y in the normal cone of [l, u] at z. So the distance of A x to [l, u] is
    at most the primal tolerance, stationarity holds to the dual tolerance, and a multiplier
    y_i > 0 (< 0) means row i is at its upper (lower) bound to the primal tolerance. Note that
    ||q||_inf = slack_l1 x max(slack_weights) / slack_scale = 1e3 with the shipped weights, so the
    dual tolerance is eps_rel * 1e3 (1e-2 at eps = 1e-5).
    """
    rng = np.random.default_rng(8)
    data = make_data(rng)
    x_lin, u_lin = lin_point(rng, data, scale=0.3)
    sol, A, q, lo, hi = _solve(layout, data, x_lin, u_lin, eps)
    assert sol.status is QPStatus.SOLVED
    x, y = sol.x, sol.y
    Ax = A @ x
    z = np.clip(Ax, lo, hi)
    # the tolerance OSQP used, computed from its own formula (||z|| <= ||Ax|| + prim tol; the extra
    # eps_abs covers it)
    tol_p = eps + eps * (np.abs(Ax).max() + eps)
    viol = np.max(np.maximum(lo - Ax, Ax - hi))
    assert viol <= tol_p, (viol, tol_p)
    Px = layout.P @ x  # P is diagonal: its upper triangle is the whole matrix
    ATy = A.T @ y
    tol_d = eps + eps * max(np.abs(Px).max(), np.abs(ATy).max(), np.abs(q).max())
    assert np.abs(Px + q + ATy).max() <= tol_d
    # complementarity and multiplier signs; |y| below 1e-10 ||y|| is rounding noise of the ADMM
    # updates (seen: 1e-14 of either sign on unbounded rows, against ||y|| ~ 1e2-1e3 on the slack rows)
    big = np.abs(y) > 1e-10 * np.abs(y).max()
    y = np.where(big, y, 0.0)
    assert np.all(np.isfinite(hi[y > 0])) and np.all(np.isfinite(lo[y < 0]))
    assert np.all(hi[y > 0] - Ax[y > 0] <= tol_p)
    assert np.all(Ax[y < 0] - lo[y < 0] <= tol_p)
    assert not np.any(big[np.isinf(lo) & np.isinf(hi)])  # unused rows carry no multiplier
    # the case is not trivial: the obstacle row and the reciprocal row bind
    rb = layout.row_blocks
    assert np.any(big[rb["obstacle"]]) and np.any(big[rb["reciprocal"]])
    assert np.all(np.abs(Ax - z)[big] <= tol_p)
    # slacks are not needed here (the constraints are satisfiable): the exact penalty keeps them at 0
    _, _, s = layout.split(x)
    assert np.abs(s).max() <= 10 * tol_p  # a slack row's own tolerance (slack = 100 x violation: 1e-2 tol_p in m)


@pytest.mark.parametrize(("eps", "bound"), [(1e-5, 0.1), (1e-8, 1e-4)])
def test_osqp_tolerance_controls_the_error(layout, eps, bound):
    """How far the applied input is from the exact QP solution (a 1e-10 solve) at a given eps.

    OSQP's dual tolerance is eps_rel * ||q||_inf, and ||q||_inf is the slack penalty
    slack_l1 x max(slack_weights) / slack_scale = 1e3: 1e-2 at eps = 1e-5, in cost-gradient units.
    The cheapest direction is the thrust (Hessian 2 Q_u = 2), so the thrust carries most of the
    error: observed 1.9e-3 m/s^2 at eps = 1e-5 and 1.4e-5 at 1e-8 (with the slacks in solver units of
    100 x the violation; 5.5e-3 and 5e-6 with the former 0.1 x).
    The bounds sit a factor 3-20 above, and scale with eps as the tolerance does.
    """
    rng = np.random.default_rng(9)
    data = make_data(rng)
    x_lin, u_lin = lin_point(rng, data, scale=0.3)
    loose, *_ = _solve(layout, data, x_lin, u_lin, eps)
    tight, *_ = _solve(layout, data, x_lin, u_lin, 1e-10)
    _, u_loose, _ = layout.split(loose.x)
    _, u_tight, _ = layout.split(tight.x)
    assert np.abs(u_loose[0] - u_tight[0]).max() < bound


def test_fallback_solution_is_feasible_and_agrees_with_osqp(layout):
    """With max_iter too small for OSQP, the Clarabel fallback solves the same QP (tol 1e-8)."""
    rng = np.random.default_rng(8)
    data = make_data(rng)
    x_lin, u_lin = lin_point(rng, data, scale=0.3)
    vals, q, lo, hi = linearise(layout, data, x_lin, u_lin, PARAMS, H)
    backend = make_backend(layout.P, layout.pattern(), SolverConfig(max_iter=50, fallback="clarabel"))
    sol = backend.solve(q[0], lo[0], hi[0], vals[0])
    assert sol.fallback and sol.status.usable
    A = layout.pattern(vals[0])
    Ax = A @ sol.x
    # Clarabel's feasibility tolerance 1e-8 is relative to max(1, ||b||) with ||b|| <= 45 (the box)
    assert np.max(np.maximum(lo[0] - Ax, Ax - hi[0])) <= 1e-8 * 50
    # its multipliers are returned in OSQP's convention (they warm-start OSQP): stationarity to the
    # same relative tolerance on the scale of q (||q|| = 1e3 slack penalty)
    assert np.abs(layout.P @ sol.x + q[0] + A.T @ sol.y).max() <= 1e-8 * np.abs(q[0]).max()
    y = np.where(np.abs(sol.y) > 1e-10 * np.abs(sol.y).max(), sol.y, 0.0)
    assert np.all(np.isfinite(hi[0][y > 0])) and np.all(np.isfinite(lo[0][y < 0]))
    tight, *_ = _solve(layout, data, x_lin, u_lin, 1e-10)
    # both solve the strictly convex QP to ~1e-8: the first inputs agree far inside 1e-5
    _, u_fb, _ = layout.split(sol.x)
    _, u_t, _ = layout.split(tight.x)
    np.testing.assert_allclose(u_fb[0], u_t[0], atol=1e-5)


@pytest.mark.parametrize("fallback", ["daqp", "none"])
def test_budget_after_an_unsolved_qp(fallback):
    """After a QP OSQP leaves unsolved, the next solve gets max_iter_after_fallback iterations (only where a fallback
    takes the unsolved ones), and max_iter again after a solved one. Three variables in a box with a sum row."""
    import scipy.sparse as sp

    P = sp.csc_matrix(np.diag([2.0, 2.0, 2.0]))
    A = sp.csc_matrix(np.vstack([np.eye(3), np.ones((1, 3))]))
    q, lo, hi = np.array([-4.0, 1.0, -2.0]), np.array([-1.0, -1.0, -1.0, -np.inf]), np.array([1.0, 1.0, 1.0, 0.5])
    infeasible_hi = np.array([1.0, 1.0, 1.0, -5.0])  # the sum of three boxed variables is at least -3
    settings = SolverConfig(max_iter=200, max_iter_after_fallback=10, check_termination=1, eps_abs=1e-9,
                            eps_rel=1e-9, fallback=fallback)
    backend = make_backend(P, A, settings)
    far = np.array([5.0, -5.0, 5.0])
    assert backend.solve(q, lo, infeasible_hi, A.data).status is QPStatus.INFEASIBLE
    after = backend.solve(q, lo, hi, A.data, warm_x=far, warm_y=np.zeros(4))  # needs 58 iterations from here
    if fallback == "none":  # no short budget without a fallback
        assert after.status is QPStatus.SOLVED and after.iterations > 10
        return
    assert after.status is QPStatus.MAX_ITER and after.iterations == 10
    exact = make_backend(P, A, SolverConfig(check_termination=1, eps_abs=1e-9, eps_rel=1e-9,
                                            max_iter=1000)).solve(q, lo, hi, A.data)
    near = backend.solve(q, lo, hi, A.data, warm_x=exact.x, warm_y=exact.y)
    assert near.status is QPStatus.SOLVED and near.iterations <= 10
    again = backend.solve(q, lo, hi, A.data, warm_x=far, warm_y=np.zeros(4))
    assert again.status is QPStatus.SOLVED and again.iterations > 10  # max_iter again
