"""Tests of repro.core.ellipsoid: error ball (docs/model.md#prediction) and outer ellipsoid of B ⊕ C
(docs/model.md#ellipsoid, E15)."""

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from repro.core import ellipsoid
from repro.errors import ConfigError, ShapeError

THETA = np.array([0.6, 0.6, 0.72])  # Table I
R1, R2 = 0.01875, 0.075  # r_hat at l = 1 and l >= 2 with Table I


def unit_directions(rng, n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def meridian(n=20001):
    """Directions in the x-z half-plane; Theta is symmetric about z, so these cover every case."""
    a = np.linspace(0.0, np.pi, n)
    return np.stack([np.sin(a), np.zeros(n), np.cos(a)], axis=-1)


def test_error_ball_radius_table_one():
    r = ellipsoid.error_ball_radius(np.arange(11), h=0.05, thrust_max=15.0, m_r=2)
    expected = np.r_[0.0, 0.5 * 15 * 0.05**2, np.full(9, 0.5 * 15 * 0.1**2)]
    np.testing.assert_allclose(r, expected, rtol=1e-15)  # same products, computed in another order
    np.testing.assert_allclose(r[:3], [0.0, 0.01875, 0.075], rtol=1e-12)  # docs/model.md#prediction (decimal literals)
    with pytest.raises(ConfigError):
        ellipsoid.error_ball_radius(-1, 0.05, 15.0, 2)


def test_outer_semi_axes_spec_table():
    got = ellipsoid.outer_semi_axes(THETA, [R1, R2])
    # docs/model.md#ellipsoid quotes four significant digits: half a unit of the last digit.
    np.testing.assert_allclose(got[0], [0.6188, 0.6188, 0.7389], atol=5e-5)
    np.testing.assert_allclose(got[1], [0.6752, 0.6752, 0.7954], atol=5e-5)


def test_printed_semi_axes_spec_table_and_undefined_at_zero():
    got = ellipsoid.printed_semi_axes(THETA, [0.0, R1, R2])
    assert np.isnan(got[0]).all()
    np.testing.assert_allclose(got[1], [3.563, 3.563, 4.276], atol=5e-4)  # four significant digits
    np.testing.assert_allclose(got[2], [1.857, 1.857, 2.228], atol=5e-4)


def test_outer_equals_theta_at_zero_radius_and_keeps_axis_order():
    np.testing.assert_array_equal(ellipsoid.outer_semi_axes(THETA, 0.0), THETA)
    got = ellipsoid.outer_semi_axes(THETA, np.linspace(0.0, 0.5, 11))
    assert got.shape == (11, 3)
    assert np.all(got[:, 0] == got[:, 1]) and np.all(got[:, 1] < got[:, 2])


def test_outer_is_the_trace_minimiser_of_kurzhanski_valyi():
    # E(r^2 I) ⊕ E(Theta^2) ⊆ E((1 + 1/b) r^2 I + (1 + b) Theta^2) for every b > 0; minimise the
    # trace numerically, independently of the closed form.
    for r in (R1, R2, 0.3):

        def trace(b, r=r):
            return np.sum((1 + 1 / b) * r**2 + (1 + b) * THETA**2)

        res = minimize_scalar(trace, bounds=(1e-6, 10.0), method="bounded", options={"xatol": 1e-12})
        kv = np.sqrt((1 + 1 / res.x) * r**2 + (1 + res.x) * THETA**2)
        # The trace is flat at its minimum: an optimiser error db moves the axes by O(db), with
        # db ~ 1e-8 from the bounded method's practical accuracy.
        np.testing.assert_allclose(ellipsoid.outer_semi_axes(THETA, r), kv, atol=1e-7)


@pytest.mark.parametrize("r_hat", [R1, R2, 0.3])
def test_outer_contains_minkowski_sum_by_support_function(r_hat):
    rng = np.random.default_rng(0)
    d = np.concatenate([unit_directions(rng, 20000), meridian()])
    outer = ellipsoid.outer_semi_axes(THETA, r_hat)
    margin = ellipsoid.support_margin(outer, THETA, r_hat, d)
    # Margin is a difference of O(1) norms: rounding is a few ulps, 1e-12 allows ~5000.
    assert margin.min() >= -1e-12
    # It touches: equality of the KV bound where ||Theta d|| = s, i.e. d_z^2 = 1/3 for this Theta.
    touch = np.array([np.sqrt(2 / 3), 0.0, np.sqrt(1 / 3)])
    assert abs(ellipsoid.support_margin(outer, THETA, r_hat, touch)) < 1e-12


@pytest.mark.parametrize("r_hat", [R1, R2])
def test_outer_contains_minkowski_sum_by_sampled_points(r_hat):
    rng = np.random.default_rng(1)
    n = 20000
    w = unit_directions(rng, n)
    c_surface = THETA * w  # on the boundary of E(Theta)
    normal = w / THETA  # outward normal at Theta w is Theta^-2 (Theta w) = Theta^-1 w
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    extreme = c_surface + r_hat * normal  # boundary points of B ⊕ C (the hardest ones)
    c_inside = c_surface * rng.uniform(0, 1, (n, 1)) ** (1 / 3)
    b = unit_directions(rng, n) * r_hat * rng.uniform(0, 1, (n, 1)) ** (1 / 3)
    s = np.concatenate([extreme, c_inside + b, c_surface + unit_directions(rng, n) * r_hat])
    outer = ellipsoid.outer_semi_axes(THETA, r_hat)
    q = np.sum((s / outer) ** 2, axis=1)
    assert q.max() <= 1 + 1e-12  # quadratic form of O(1) terms: a few ulps of rounding
    assert q.max() > 1 - 1e-6  # and the bound is tight (extreme points reach the boundary)


def test_shortcut_theta_plus_r_is_not_an_outer_bound():
    d = meridian()
    margin = ellipsoid.support_margin(THETA + R2, THETA, R2, d)
    # docs/model.md#ellipsoid reports -2.8e-4 at r_hat = 0.075; -1e-4 is far beyond rounding (1e-12).
    assert margin.min() < -1e-4
    # The same failure seen on points: some extreme point of B ⊕ C lies outside E(Theta + r I).
    w = meridian(2001)
    c = THETA * w
    n = w / THETA
    s = c + R2 * n / np.linalg.norm(n, axis=1, keepdims=True)
    assert np.max(np.sum((s / (THETA + R2)) ** 2, axis=1)) > 1 + 1e-5


def test_printed_formula_is_valid_but_looser():
    rng = np.random.default_rng(2)
    d = unit_directions(rng, 5000)
    for r in (R1, R2):
        printed = ellipsoid.printed_semi_axes(THETA, r)
        optimal = ellipsoid.outer_semi_axes(THETA, r)
        assert np.all(printed > optimal)
        assert ellipsoid.support_margin(printed, THETA, r, d).min() > 0.5  # grossly conservative


def test_ellipsoidal_distance_hand_values():
    dp = np.array([[0.6, 0.0, 0.0], [0.0, 0.6, 0.0], [0.0, 0.0, 0.72], [1.2, 0.0, 1.44], [0.0, 0.0, 0.0]])
    expected = [1.0, 1.0, 1.0, np.sqrt(8.0), 0.0]  # (2, 0, 2) after scaling
    np.testing.assert_allclose(ellipsoid.ellipsoidal_distance(dp, THETA), expected, rtol=1e-15)


def test_input_errors():
    with pytest.raises(ShapeError):
        ellipsoid.outer_semi_axes([0.6, 0.6], 0.1)
    with pytest.raises(ConfigError):
        ellipsoid.outer_semi_axes(THETA, -0.1)
    with pytest.raises(ConfigError):
        ellipsoid.ellipsoidal_distance(np.zeros(3), [0.6, 0.0, 0.72])
