"""Tests of repro.core.flatness: reference angles and thrust by differential flatness (docs/model.md#flatness, A4)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles import acceleration_eq1b

from repro.core import dynamics, flatness
from repro.core.dynamics import QuadrotorParams
from repro.errors import ConfigError, ShapeError

PARAMS = QuadrotorParams()
E3 = np.array([0.0, 0.0, 1.0])


angle = st.floats(-0.39, 0.39)
vel = st.floats(-3.0, 3.0)


# Feasible cone by construction: a target acceleration produced by an admissible attitude
# (|phi|, |theta| < 0.4) and thrust in [5, 15], so no clipping acts.
@settings(max_examples=200, deadline=None)
@given(
    phi=angle,
    theta=angle,
    psi=st.floats(-np.pi, np.pi),
    thrust=st.floats(5.0, 15.0),
    v=st.tuples(vel, vel, vel),
)
def test_flat_round_trip_reproduces_acceleration(phi, theta, psi, thrust, v):
    v = np.array(v)
    a = acceleration_eq1b(phi, theta, psi, thrust, v, PARAMS)
    x_att, u_ref = flatness.reference_attitude(a, v, psi, PARAMS, thrust_ref="flat")
    a_back = acceleration_eq1b(x_att[0], x_att[1], x_att[2], u_ref[0], v, PARAMS)
    # |a| <= ~25 m/s^2; two passes of trig and a norm cost a few ulps each: 1e-12 is ~20 ulps.
    np.testing.assert_allclose(a_back, a, atol=1e-12)
    # The map is invertible inside the cone, so the generating attitude comes back too.
    np.testing.assert_allclose([x_att[0], x_att[1], u_ref[0]], [phi, theta, thrust], atol=1e-12)


def test_round_trip_through_dynamics_gives_zero_attitude_rate():
    rng = np.random.default_rng(0)
    prm = QuadrotorParams(k_phi=0.8, k_theta=1.25)  # non-unit gains exercise phi_ref = phi_bar / K
    n = 500
    phi, theta = rng.uniform(-0.39, 0.39, (2, n))
    psi = rng.uniform(-np.pi, np.pi, n)
    thrust = rng.uniform(5.0, 15.0, n)
    v = rng.normal(size=(n, 3))
    a = np.stack([acceleration_eq1b(*args, prm) for args in zip(phi, theta, psi, thrust, v, strict=True)])
    x_att, u_ref = flatness.reference_attitude(a, v, psi, prm, thrust_ref="flat")
    x = np.concatenate([np.zeros((n, 3)), v, x_att], axis=1)
    xdot = dynamics.f(x, u_ref, prm)
    np.testing.assert_allclose(xdot[:, 3:6], a, atol=1e-12)  # same 20-ulp budget as above
    # phi_dot = (K phi_ref - phi) / tau with phi_ref = phi / K: rounding of K (phi / K) - phi only.
    np.testing.assert_allclose(xdot[:, 6:9], 0.0, atol=1e-14)


def test_cruise_numbers():
    x_att, u_ref = flatness.reference_attitude(np.zeros(3), [1.0, 0.0, 0.0], 0.0, PARAMS, thrust_ref="flat")
    # docs/model.md#flatness quotes 0.01019 rad and 9.81051 m/s^2 (rounded to the last digit shown).
    assert x_att[1] == pytest.approx(0.01019, abs=5e-6)
    assert u_ref[0] == pytest.approx(9.81051, abs=5e-6)
    assert x_att[0] == 0.0 and u_ref[3] == 0.0
    # Hand check: f = [d_x v_x, 0, g] so theta = atan(0.1 / 9.81) and T = hypot(0.1, 9.81).
    assert x_att[1] == pytest.approx(np.arctan(0.1 / 9.81), rel=1e-14)
    assert u_ref[0] == pytest.approx(np.hypot(0.1, 9.81), rel=1e-14)


def test_default_thrust_reference_is_g():
    _, u_ref = flatness.reference_attitude([[0.0, 0.0, 0.0], [3.0, 0.0, 2.0]], [1.0, 0.0, 0.0], 0.0, PARAMS)
    np.testing.assert_array_equal(u_ref[:, 0], PARAMS.g)


def test_clipping_of_angles_and_thrust():
    a = np.array(
        [
            [20.0, 0.0, 0.0],  # pitch would be atan(20/9.81) = 1.11 rad
            [0.0, 20.0, 0.0],  # roll would be -1.11 rad
            [0.0, 0.0, 10.0],  # thrust would be 19.81
            [0.0, 0.0, -8.0],  # thrust would be 1.81
        ]
    )
    x_att, u_ref = flatness.reference_attitude(a, np.zeros(3), 0.0, PARAMS, thrust_ref="flat")
    assert x_att[0, 1] == 0.4 and u_ref[0, 2] == 0.4
    assert x_att[1, 0] == -0.4 and u_ref[1, 1] == -0.4
    assert u_ref[2, 0] == 15.0 and u_ref[3, 0] == 5.0
    raw = flatness.flat_attitude(a, np.zeros(3), 0.0, PARAMS)
    np.testing.assert_allclose(raw.theta[0], np.arctan2(20.0, 9.81), rtol=1e-14)
    np.testing.assert_allclose(raw.thrust[2:], [19.81, 1.81], rtol=1e-14)


def test_broadcasting_and_shapes():
    a = np.zeros((4, 5, 3))
    x_att, u_ref = flatness.reference_attitude(a, np.ones(3), np.zeros(5), PARAMS)
    assert x_att.shape == (4, 5, 3) and u_ref.shape == (4, 5, 4)
    with pytest.raises(ShapeError):
        flatness.reference_attitude(np.zeros(2), np.zeros(3), 0.0, PARAMS)


def test_unknown_thrust_ref_is_a_config_error_naming_the_choices():
    with pytest.raises(ConfigError, match=r"\['g', 'flat'\].*'Flat'") as info:
        flatness.reference_attitude(np.zeros(3), np.zeros(3), 0.0, PARAMS, thrust_ref="Flat")
    assert isinstance(info.value, ValueError)
