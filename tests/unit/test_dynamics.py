"""Tests of repro.core.dynamics: eq. (1) with ZYX rotation (docs/model.md#dynamics, A1) and its discretisations
(docs/model.md#euler)."""

import numpy as np
import pytest
from oracles import f_eq1, rot_zyx
from scipy.integrate import solve_ivp

from repro.core import dynamics
from repro.core.dynamics import QuadrotorParams
from repro.errors import ConfigError, ShapeError

PARAMS = QuadrotorParams()


def random_states(rng, n):
    """States and inputs inside the operating envelope (angles within the ±0.4 box and beyond)."""
    x = np.concatenate(
        [
            rng.normal(scale=5.0, size=(n, 3)),
            rng.normal(scale=2.0, size=(n, 3)),
            rng.uniform(-0.6, 0.6, (n, 3)),
        ],
        axis=1,
    )
    x[:, 8] = rng.uniform(-np.pi, np.pi, n)  # yaw over the full circle
    u = np.column_stack(
        [
            rng.uniform(5.0, 15.0, n),
            rng.uniform(-0.4, 0.4, n),
            rng.uniform(-0.4, 0.4, n),
            rng.uniform(-0.1, 0.1, n),
        ]
    )
    return x, u


def central_differences(fun, z, step):
    """Jacobian of fun at each row of z (shape (m, k)) by central differences, shape (m, out, k)."""
    cols = []
    for k in range(z.shape[1]):
        e = np.zeros(z.shape[1])
        e[k] = step
        cols.append((fun(z + e) - fun(z - e)) / (2 * step))
    return np.stack(cols, axis=-1)


# Central differences with step 1e-6: truncation error ~ step^2 |f'''| / 6 < 1e-10 here, and
# rounding error ~ eps * max|f| / step ~ 2.2e-16 * 100 / 1e-6 = 2e-8 (|f| reaches ~100 in the
# attitude rows, (0.4 + 0.6) / 0.116 ~ 9 times K). So 1e-7 separates a correct Jacobian from a
# wrong entry (wrong entries are O(1)).
FD_STEP = 1e-6
FD_ATOL = 1e-7


def test_params_table_one_and_input_bounds():
    np.testing.assert_array_equal(PARAMS.u_min, [5.0, -0.4, -0.4, -0.1])
    np.testing.assert_array_equal(PARAMS.u_max, [15.0, 0.4, 0.4, 0.1])
    assert PARAMS.drag == (0.1, 0.1, 0.2)


@pytest.mark.parametrize(
    "kwargs", [{"tau_phi": 0.0}, {"thrust_min": 16.0}, {"drag": (0.1, 0.2)}, {"k_theta": 0.0}]
)
def test_params_reject_invalid_values(kwargs):
    with pytest.raises(ConfigError):
        QuadrotorParams(**kwargs)


def test_rotation_matches_elementary_product_and_is_orthonormal():
    rng = np.random.default_rng(0)
    ang = rng.uniform(-np.pi, np.pi, (50, 3))
    r = dynamics.rotation_zyx(ang[:, 0], ang[:, 1], ang[:, 2])
    expected = np.stack([rot_zyx(*a) for a in ang])
    # Same products in a different order of operations: agreement to a few ulps of O(1) entries.
    np.testing.assert_allclose(r, expected, atol=1e-14)
    np.testing.assert_allclose(r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), r.shape), atol=1e-14)
    re3 = dynamics.thrust_direction(ang[:, 0], ang[:, 1], ang[:, 2])
    np.testing.assert_allclose(re3, r[:, :, 2], atol=1e-15)


def test_f_matches_independent_implementation():
    rng = np.random.default_rng(1)
    x, u = random_states(rng, 40)
    prm = QuadrotorParams(k_phi=0.9, k_theta=1.1, tau_theta=0.2)  # distinct values catch swapped constants
    got = dynamics.f(x, u, prm)
    expected = np.stack([f_eq1(xi, ui, prm) for xi, ui in zip(x, u, strict=True)])
    # Same formula, different floating-point evaluation order: |f| <= ~100, so 1e-12 is ~50 ulps.
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_hover_is_equilibrium_for_any_position_and_yaw():
    rng = np.random.default_rng(2)
    x = np.zeros((20, 9))
    x[:, :3] = rng.normal(size=(20, 3))
    x[:, 8] = rng.uniform(-np.pi, np.pi, 20)
    u = np.array([PARAMS.g, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(dynamics.f(x, u, PARAMS), 0.0)  # sin(0) = 0 exactly: no rounding


def test_sign_conventions_at_zero_yaw():
    x = np.zeros((2, 9))
    x[0, 7] = 0.2  # positive pitch
    x[1, 6] = 0.2  # positive roll
    acc = dynamics.f(x, [PARAMS.g, 0.0, 0.0, 0.0], PARAMS)[:, 3:6]
    assert acc[0, 0] > 0 and acc[0, 1] == 0.0  # pitch accelerates +x
    assert acc[1, 1] < 0 and acc[1, 0] == 0.0  # roll accelerates -y
    # At psi = 0, R e3 = [s_theta c_phi, -s_phi, c_theta c_phi]: g sin(0.2) on the driven axis.
    expected = [PARAMS.g * np.sin(0.2), -PARAMS.g * np.sin(0.2)]
    np.testing.assert_allclose([acc[0, 0], acc[1, 1]], expected, rtol=1e-15)


def test_continuous_jacobians_match_central_differences():
    rng = np.random.default_rng(3)
    x, u = random_states(rng, 30)
    prm = QuadrotorParams(k_phi=0.9, k_theta=1.1, tau_theta=0.2)
    a, b = dynamics.jacobians(x, u, prm)
    assert a.shape == (30, 9, 9) and b.shape == (30, 9, 4)
    fd_a = central_differences(lambda z: dynamics.f(z, u, prm), x, FD_STEP)
    fd_b = central_differences(lambda w: dynamics.f(x, w, prm), u, FD_STEP)
    np.testing.assert_allclose(a, fd_a, atol=FD_ATOL)
    np.testing.assert_allclose(b, fd_b, atol=FD_ATOL)


def test_discrete_jacobians_match_central_differences_of_euler_step():
    rng = np.random.default_rng(4)
    x, u = random_states(rng, 30)
    h = 0.05
    a_d, b_d = dynamics.euler_jacobians(x, u, h, PARAMS)
    fd_a = central_differences(lambda z: dynamics.euler_step(z, u, h, PARAMS), x, FD_STEP)
    fd_b = central_differences(lambda w: dynamics.euler_step(x, w, h, PARAMS), u, FD_STEP)
    # The Euler step is x + h f: its rounding error is ~ eps * max|x| / step ~ 2.2e-16 * 20 / 1e-6.
    np.testing.assert_allclose(a_d, fd_a, atol=FD_ATOL)
    np.testing.assert_allclose(b_d, fd_b, atol=FD_ATOL)


def test_jacobians_broadcast_over_leading_axes():
    rng = np.random.default_rng(5)
    x, u = random_states(rng, 12)
    xs, us = x[:3].reshape(3, 1, 9), u[:4]  # (3, 1, 9) with (4, 4) -> (3, 4)
    a, b = dynamics.jacobians(xs, us, PARAMS)
    assert a.shape == (3, 4, 9, 9) and b.shape == (3, 4, 9, 4)
    for i in range(3):
        for j in range(4):
            ai, bi = dynamics.jacobians(x[i], u[j], PARAMS)
            np.testing.assert_array_equal(a[i, j], ai)  # elementwise numpy ops: bitwise identical
            np.testing.assert_array_equal(b[i, j], bi)
    assert dynamics.f(xs, us, PARAMS).shape == (3, 4, 9)
    assert dynamics.rk4_step(xs, us, 0.05, PARAMS).shape == (3, 4, 9)


def test_euler_step_is_eq_2():
    rng = np.random.default_rng(6)
    x, u = random_states(rng, 10)
    h = 0.05
    expected = x + h * np.stack([f_eq1(xi, ui, PARAMS) for xi, ui in zip(x, u, strict=True)])
    # Oracle f agrees to 1e-12 (see above), times h = 0.05.
    np.testing.assert_allclose(dynamics.euler_step(x, u, h, PARAMS), expected, atol=1e-13)
    np.testing.assert_array_equal(dynamics.euler_step(x, u, h, PARAMS), x + h * dynamics.f(x, u, PARAMS))


def test_rk4_is_fourth_order_against_tight_ode_solution():
    rng = np.random.default_rng(7)
    x0 = np.concatenate([rng.normal(size=6), [0.3, -0.2, 0.1]])
    u = np.array([12.0, -0.35, 0.4, 0.1])
    horizon = 0.5  # long enough that the attitude transient (tau = 0.116) is well resolved by each step
    ref = solve_ivp(
        lambda t, y: dynamics.f(y, u, PARAMS), (0.0, horizon), x0, method="DOP853", rtol=1e-13, atol=1e-13
    ).y[:, -1]
    errors = np.array(
        [np.abs(dynamics.rk4_step(x0, u, horizon, PARAMS, n) - ref).max() for n in (16, 32, 64)]
    )
    orders = np.log2(errors[:-1] / errors[1:])
    # Halving the step divides a 4th-order global error by 16 (order 4); the higher-order terms
    # still visible at 16 sub-steps shift the estimate by < 0.2. Errors (>1e-7) dwarf the
    # reference's 1e-13 tolerance, so the reference does not pollute the estimate.
    np.testing.assert_allclose(orders, 4.0, atol=0.2)
    assert errors[-1] < 1e-6


def test_rk4_holds_input_and_one_substep_is_classical_rk4():
    rng = np.random.default_rng(8)
    x, u = random_states(rng, 5)
    h = 0.05
    k1 = dynamics.f(x, u, PARAMS)
    k2 = dynamics.f(x + h / 2 * k1, u, PARAMS)
    k3 = dynamics.f(x + h / 2 * k2, u, PARAMS)
    k4 = dynamics.f(x + h * k3, u, PARAMS)
    # Same arithmetic up to association: a few ulps of |x| <= ~20.
    np.testing.assert_allclose(
        dynamics.rk4_step(x, u, h, PARAMS, substeps=1), x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), atol=1e-13
    )


def test_shape_and_argument_errors():
    with pytest.raises(ShapeError, match=r"\(\.\.\., 9\)"):
        dynamics.f(np.zeros(8), np.zeros(4), PARAMS)
    with pytest.raises(ShapeError, match=r"\(\.\.\., 4\)"):
        dynamics.jacobians(np.zeros(9), np.zeros(3), PARAMS)
    with pytest.raises(ShapeError, match="broadcast"):
        dynamics.f(np.zeros((2, 9)), np.zeros((3, 4)), PARAMS)
    with pytest.raises(ConfigError, match="substeps"):
        dynamics.rk4_step(np.zeros(9), np.zeros(4), 0.05, PARAMS, substeps=0)
