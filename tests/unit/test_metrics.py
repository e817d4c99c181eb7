"""Tests of repro.core.metrics on hand-computed cases (docs/model.md#metrics)."""

import numpy as np
import pytest

from repro.core import metrics
from repro.errors import ShapeError

THETA = np.array([0.6, 0.6, 0.72])


def test_two_uavs_at_known_positions():
    # Separated by 1.2 m in x (2 semi-axes) at t0, by 1.44 m in z (2 semi-axes) at t1,
    # by (0.6, 0.6, 0.72) at t2: ||(1, 1, 1)|| = sqrt(3).
    p = np.zeros((3, 2, 3))
    p[:, 0] = [1.0, -2.0, 0.5]
    p[:, 1] = p[:, 0] + np.array([[1.2, 0.0, 0.0], [0.0, 0.0, 1.44], [0.6, 0.6, 0.72]])
    d = metrics.pairwise_ellipsoidal_distance(p, THETA)
    assert d.shape == (3, 2, 2)
    assert np.all(np.isinf(d[:, [0, 1], [0, 1]]))
    # Scaled differences of O(1) coordinates: a few ulps.
    np.testing.assert_allclose(d[:, 0, 1], [2.0, 2.0, np.sqrt(3.0)], rtol=1e-14)
    np.testing.assert_array_equal(d[:, 0, 1], d[:, 1, 0])
    np.testing.assert_allclose(metrics.min_pair_distance(p, THETA), [2.0, 2.0, np.sqrt(3.0)], rtol=1e-14)


def test_min_pair_and_closest_pair_against_loops():
    rng = np.random.default_rng(0)
    p = rng.normal(scale=3.0, size=(7, 5, 3))
    dmin = metrics.min_pair_distance(p, THETA)
    pairs = metrics.closest_pair(p, THETA)
    for t in range(7):
        pairs_t = [(i, j) for i in range(5) for j in range(i + 1, 5)]
        vals = {(i, j): np.linalg.norm((p[t, i] - p[t, j]) / THETA) for i, j in pairs_t}
        best = min(vals, key=vals.get)
        assert dmin[t] == pytest.approx(vals[best], rel=1e-14)  # same arithmetic, different order
        assert tuple(pairs[t]) == best
    assert pairs.dtype.kind == "i"


def test_obstacle_distance_known_cylinder():
    # UAV at (3, 4, z): horizontal distance 5 to a cylinder at the origin with R = 1; z ignored.
    p = np.array([[[3.0, 4.0, 7.0]], [[3.0, 4.0, -2.0]]])
    obstacles = np.array([[0.0, 0.0, 1.0], [3.0, 10.0, 0.5]])
    d = metrics.obstacle_distance(p, obstacles, r_uav=0.3)
    assert d.shape == (2, 1, 2)
    np.testing.assert_allclose(d[:, 0, 0], 5.0 - 1.3, rtol=1e-15)
    np.testing.assert_allclose(d[:, 0, 1], 6.0 - 0.8, rtol=1e-15)
    np.testing.assert_allclose(metrics.min_obstacle_distance(p, obstacles, 0.3), [3.7, 3.7], rtol=1e-15)
    np.testing.assert_allclose(metrics.obstacle_clearance(p, obstacles)[:, 0, 0], 4.0, rtol=1e-15)
    np.testing.assert_allclose(metrics.min_obstacle_clearance(p, obstacles), [4.0, 4.0], rtol=1e-15)


def test_no_obstacles_gives_infinite_distance():
    p = np.zeros((4, 2, 3))
    assert metrics.obstacle_distance(p, np.zeros((0, 3)), 0.3).shape == (4, 2, 0)
    assert np.all(np.isinf(metrics.min_obstacle_distance(p, [], 0.3)))


# Chain 1 -> 2 -> 3: UAV 2 receives from 1, UAV 3 from 2, so a[1, 0] = a[2, 1] = 1.
CHAIN = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float)
OFFSETS = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])


def test_formation_at_offsets_has_zero_error():
    shift = np.array([[5.0, -3.0, 1.0], [6.5, 2.0, 0.0]])[:, None, :]  # any common translation
    p = OFFSETS + shift
    np.testing.assert_allclose(metrics.formation_error(p, OFFSETS, CHAIN), 0.0, atol=1e-14)  # ulps of 6.5
    np.testing.assert_allclose(metrics.max_pair_offset_error(p, OFFSETS), 0.0, atol=1e-14)


def test_displaced_formation_hand_computed():
    p = (OFFSETS + np.array([5.0, 0.0, 1.0]))[None].copy()
    p[0, 1] += [0.3, 0.4, 0.0]  # UAV 2 off by (0.3, 0.4, 0)
    p[0, 2] += [0.0, 0.5, 0.0]  # UAV 3 off by (0, 0.5, 0)
    # e_21 = (0.3, 0.4, 0) -> 0.5; e_32 = (0, 0.5, 0) - (0.3, 0.4, 0) = (-0.3, 0.1, 0) -> sqrt(0.1).
    np.testing.assert_allclose(metrics.formation_error(p, OFFSETS, CHAIN), [0.5 + np.sqrt(0.1)], rtol=1e-14)
    # Reversing every edge keeps the same unordered pairs, so the same value.
    np.testing.assert_allclose(metrics.formation_error(p, OFFSETS, CHAIN.T), [0.5 + np.sqrt(0.1)], rtol=1e-14)
    # Weighted: a_21 = 2 doubles that edge's term.
    weighted = CHAIN * np.array([[0, 0, 0], [2, 0, 0], [0, 1, 0]])
    got = metrics.formation_error(p, OFFSETS, weighted)
    np.testing.assert_allclose(got, [1.0 + np.sqrt(0.1)], rtol=1e-14)
    # All pairs: e_31 = (0, 0.5, 0) -> 0.5, so the max is 0.5.
    np.testing.assert_allclose(metrics.max_pair_offset_error(p, OFFSETS), [0.5], rtol=1e-14)


def test_formation_error_with_switching_graph_and_offsets():
    p = np.repeat(OFFSETS[None], 2, axis=0)
    offsets = np.stack([OFFSETS, OFFSETS[::-1]])  # formation switch at t1: UAV 1 and 3 swap slots
    adjacency = np.stack([CHAIN, np.array([[0, 0, 1], [0, 0, 0], [0, 0, 0]], dtype=float)])  # t1: 1 <- 3
    # t0 at its offsets; t1: e_13 = (p1 - p3) - (d1 - d3) = (-2, 0, 0) - (2, 0, 0) -> 4.
    np.testing.assert_allclose(metrics.formation_error(p, offsets, adjacency), [0.0, 4.0], atol=1e-15)


def test_velocity_and_tracking_errors():
    v = np.array([[[1.0, 0.0, 0.0], [1.0, 3.0, 4.0]]])
    np.testing.assert_allclose(metrics.velocity_error(v, [1.0, 0.0, 0.0]), [[0.0, 5.0]], rtol=1e-15)
    np.testing.assert_allclose(metrics.velocity_error(v, [[1.0, 0.0, 0.0]]), [[0.0, 5.0]], rtol=1e-15)
    p = np.array([[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]])
    z = p + np.array([[[0.0, 0.0, 2.0], [0.0, 0.0, 0.0]]])
    e_p, e_v = metrics.tracking_errors(p, v, z, np.zeros_like(v))
    np.testing.assert_allclose(e_p, [[2.0, 0.0]], rtol=1e-15)
    np.testing.assert_allclose(e_v, [[1.0, np.sqrt(26.0)]], rtol=1e-15)


def test_shape_errors():
    with pytest.raises(ShapeError, match=r"\(T, n, 3\)"):
        metrics.min_pair_distance(np.zeros((2, 3)), THETA)
    with pytest.raises(ShapeError, match="at least 2"):
        metrics.min_pair_distance(np.zeros((2, 1, 3)), THETA)
    with pytest.raises(ShapeError, match="adjacency"):
        metrics.formation_error(np.zeros((2, 3, 3)), OFFSETS, np.zeros((2, 2)))
    with pytest.raises(ShapeError, match="obstacles"):
        metrics.obstacle_distance(np.zeros((2, 3, 3)), np.zeros((2, 2)), 0.3)
    good, bad = np.zeros((2, 3, 3)), np.zeros((1, 3, 3))
    with pytest.raises(ShapeError, match="z_v"):
        metrics.tracking_errors(good, good, good, bad)
