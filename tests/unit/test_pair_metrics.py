"""The sparse pair metrics (KD-tree, convex hull, edge lists) against brute-force all-pairs loops.

Tolerance: the KD-tree and the loop compute the same Euclidean norms of the same differences, so they
agree to a few ulps (rtol 1e-12); the hull path is exact up to qhull's joggle (relative ~1e-11), so 1e-9.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from repro.core import metrics

THETA = np.array([0.6, 0.6, 0.72])


def brute_pairs(p, theta):
    n = p.shape[0]
    return {(i, j): float(np.linalg.norm((p[i] - p[j]) / theta)) for i in range(n) for j in range(i + 1, n)}


positions = st.integers(2, 30).flatmap(lambda n: st.lists(
    st.tuples(*[st.floats(-4, 4)] * 3), min_size=n, max_size=n))


@settings(max_examples=60, deadline=None)
@given(pts=positions, planar=st.booleans())
def test_min_pair_distance_closest_pair_and_collisions_match_all_pairs(pts, planar):
    p = np.array(pts)
    if planar:
        p[:, 2] = 1.5  # formations in a plane: the common degenerate case
    d = brute_pairs(p, THETA)
    dmin = min(d.values())
    got = metrics.min_pair_distance(p[None], THETA)
    assert got[0] == pytest.approx(dmin, rel=1e-12, abs=1e-15)
    i, j = metrics.closest_pair(p[None], THETA)[0]
    assert i < j and d[(i, j)] == pytest.approx(dmin, rel=1e-12, abs=1e-15)
    assert metrics.colliding_pairs(p[None], THETA) == sorted(k for k, v in d.items() if v <= 1.0)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 200), planar=st.booleans(), seed=st.integers(0, 2**31 - 1))
def test_max_pair_offset_error_is_the_diameter(n, planar, seed):
    rng = np.random.default_rng(seed)
    p = rng.normal(0, 3, (2, n, 3))
    if planar:
        p[..., 2] = 0.0
    offsets = rng.normal(0, 1, (n, 3))
    q = p - offsets
    want = [np.max(np.linalg.norm(qk[:, None] - qk[None], axis=-1)) for qk in q]
    np.testing.assert_allclose(metrics.max_pair_offset_error(p, offsets), want, rtol=1e-9)


def test_missing_positions_give_nan_as_all_pairs_would():
    p = np.zeros((2, 3, 3))
    p[:, 1, 0], p[:, 2, 0] = 2.0, 5.0
    p[1, 0, 0] = np.nan
    d = metrics.min_pair_distance(p, THETA)
    assert d[0] == pytest.approx(2.0 / 0.6) and np.isnan(d[1])
    assert metrics.closest_pair(p, THETA)[1].tolist() == [-1, -1]
    assert np.isnan(metrics.max_pair_offset_error(p, np.zeros((3, 3)))[1])


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 12), seed=st.integers(0, 2**31 - 1))
def test_formation_error_from_edges_equals_the_adjacency_sum(n, seed):
    rng = np.random.default_rng(seed)
    p = rng.normal(0, 2, (3, n, 3))
    offsets = rng.normal(0, 1, (n, 3))
    edges = [(s + 1, d + 1) for s in range(n) for d in range(n) if s != d and rng.random() < 0.4]
    w = rng.uniform(0.5, 2.0, len(edges))
    a = np.zeros((n, n))
    for (s, d), wk in zip(edges, w, strict=True):
        a[d - 1, s - 1] = wk
    q = p - offsets
    want = [sum(a[i, j] * np.linalg.norm(qk[i] - qk[j]) for i in range(n) for j in range(n)) for qk in q]
    np.testing.assert_allclose(metrics.formation_error_edges(p, offsets, edges, w), want, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(metrics.formation_error(p, offsets, a), want, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(metrics.formation_error(p, offsets, np.broadcast_to(a, (3, n, n))), want,
                               rtol=1e-12, atol=1e-14)


def test_colliding_obstacles_lists_each_uav_cylinder_pair_once():
    p = np.zeros((3, 2, 3))
    p[:, 1, 0] = 10.0
    p[1, 0, :2] = [2.1, 0.0]  # inside cylinder 1 (R 0.5 + r 0.3 around x = 2.5) at one step
    p[2, 0, :2] = [2.2, 0.0]  # and again
    obs = np.array([[2.5, 0.0, 0.5], [10.0, 0.7, 0.3]])  # UAV 2 at d_im = 0.7 - 0.6 = 0.1: no hit
    assert metrics.colliding_obstacles(p, obs, 0.3) == [(0, 0)]


@settings(max_examples=50, deadline=None)
@given(n=st.integers(1, 9), seed=st.integers(0, 2**31 - 1))
def test_swarm_neighbour_lists_from_edges_equal_the_adjacency_rows(n, seed):
    """Each UAV's N_i and a_ij, built from the edge list without an (n, n) array, as row i of the adjacency."""
    from repro.core.topology import Digraph
    from repro.sim.simulate import _neighbour_lists

    rng = np.random.default_rng(seed)
    edges = [(a, b) for a in range(1, n + 1) for b in range(1, n + 1) if a != b and rng.random() < 0.4]
    w = rng.uniform(0.5, 2.0, len(edges))
    a = np.zeros((n, n))
    for (s, d), wk in zip(edges, w, strict=True):
        a[d - 1, s - 1] = wk
    for i, (nb, wi) in enumerate(_neighbour_lists(Digraph.from_edges(n, edges, w))):
        np.testing.assert_array_equal(nb, np.flatnonzero(a[i]))
        np.testing.assert_array_equal(wi, a[i, np.flatnonzero(a[i])])


def test_min_obstacle_distance_in_chunks_equals_the_whole_array(monkeypatch):
    rng = np.random.default_rng(3)
    p = rng.normal(0, 3, (50, 7, 3))
    obs = np.c_[rng.normal(0, 3, (4, 2)), rng.uniform(0.2, 0.6, 4)]
    horiz = np.linalg.norm(p[:, :, None, :2] - obs[None, None, :, :2], axis=-1) - obs[:, 2] - 0.3
    monkeypatch.setattr(metrics, "_CHUNK_ENTRIES", 7 * 4 * 3)  # chunks of 3 steps, the last one short
    np.testing.assert_allclose(metrics.min_obstacle_distance(p, obs, 0.3), horiz.min(axis=(1, 2)), rtol=1e-14)
