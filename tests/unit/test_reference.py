"""Tests of repro.core.reference: formation law (E5), reference model (eq. 3) and horizon reference (docs/model.md#horizon).

Oracles: explicit double loops over (i, j) for the law, repeated single steps for the horizon,
and the docs/model.md#law numbers for the corrected and printed laws.
"""

import numpy as np
import pytest
from oracles import HEXAGON_EDGES, HEXAGON_OFFSETS

from repro.core.reference import (
    formation_input,
    formation_input_local,
    horizon_reference,
    reference_step,
    simulate_reference_model,
)
from repro.core.topology import Digraph
from repro.errors import ConfigError, ShapeError

LINE7 = np.column_stack([np.zeros(7), [4.5, 3.0, 1.5, 0.0, -1.5, -3.0, -4.5], np.full(7, 1.5)])
V_STAR = np.array([1.0, 0.0, 0.0])


def _loop_law(p, v, offsets, a, gamma, v_star, sign):
    """Eq. (4) term by term: sum_j a_ij (p_j - p_i + sign (delta_i - delta_j)) - 2 gamma (v_i - v*)."""
    n = len(p)
    u = np.zeros((n, 3))
    for i in range(n):
        for j in range(n):
            u[i] += a[i, j] * (p[j] - p[i] + sign * (offsets[i] - offsets[j]))
        u[i] -= 2 * gamma * (v[i] - v_star)
    return u


@pytest.fixture
def rng():
    return np.random.default_rng(7)


@pytest.fixture
def weighted_graph(rng):
    pairs = [(i, j) for i in range(1, 7) for j in range(1, 7) if i != j and rng.random() < 0.4]
    return Digraph.from_edges(6, pairs, weights=rng.uniform(0.3, 2.0, len(pairs)))


@pytest.mark.parametrize(("law", "sign"), [("corrected", 1.0), ("printed", -1.0)])
def test_formation_input_matches_term_by_term_law(law, sign, rng, weighted_graph):
    p, v, d = (rng.normal(size=(6, 3)) for _ in range(3))
    v_star = rng.normal(size=3)
    u = formation_input(p, v, d, weighted_graph, 1.7, v_star, law)
    # sums of ~20 O(1) products: rounding ~1e-15
    np.testing.assert_allclose(u, _loop_law(p, v, d, weighted_graph.adjacency, 1.7, v_star, sign), atol=1e-12)
    # adjacency array and Digraph give the same
    u_array = formation_input(p, v, d, weighted_graph.adjacency, 1.7, v_star, law)
    np.testing.assert_allclose(u_array, u, atol=1e-14)


def test_formation_input_vectorised_over_leading_axes(rng, weighted_graph):
    p, v = rng.normal(size=(2, 4, 6, 3)), rng.normal(size=(2, 4, 6, 3))
    d = rng.normal(size=(6, 3))
    u = formation_input(p, v, d, weighted_graph, 2.0, V_STAR)
    assert u.shape == (2, 4, 6, 3)
    single = formation_input(p[1, 2], v[1, 2], d, weighted_graph, 2.0, V_STAR)
    np.testing.assert_allclose(u[1, 2], single, atol=1e-14)


@pytest.mark.parametrize("law", ["corrected", "printed"])
def test_local_law_per_uav_equals_global(law, rng, weighted_graph):
    p, v, d = (rng.normal(size=(6, 3)) for _ in range(3))
    a = weighted_graph.adjacency
    u = formation_input(p, v, d, weighted_graph, 2.0, V_STAR, law)
    for i in range(6):
        nb = weighted_graph.neighbours(i)
        u_i = formation_input_local(p[nb] - p[i], a[i, nb], d[i] - d[nb], v[i], 2.0, V_STAR, law)
        np.testing.assert_allclose(u_i, u[i], atol=1e-12)  # same sums in another order


def test_local_law_without_neighbours_is_pure_damping():
    u = formation_input_local(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)), [0.5, 0, 0], 2.0, V_STAR)
    np.testing.assert_allclose(u, [2.0, 0.0, 0.0], atol=0)  # -2*2*(0.5-1) exactly


def test_unknown_law_lists_allowed_values():
    with pytest.raises(ConfigError, match=r"\['corrected', 'printed'\]"):
        zeros = np.zeros((2, 3))
        formation_input(zeros, zeros, zeros, np.zeros((2, 2)), 2.0, V_STAR, "mirror")
    with pytest.raises(ConfigError, match="corrected"):
        formation_input_local(np.zeros((1, 3)), [1.0], np.zeros((1, 3)), np.zeros(3), 2.0, V_STAR, law="+")


def test_shape_and_gain_errors():
    a = np.zeros((3, 3))
    with pytest.raises(ShapeError, match=r"\(\.\.\., 3, 3\)"):
        formation_input(np.zeros((2, 3)), np.zeros((3, 3)), np.zeros((3, 3)), a, 2.0, V_STAR)
    with pytest.raises(ShapeError):
        formation_input_local(np.zeros((2, 3)), [1.0], np.zeros((2, 3)), np.zeros(3), 2.0, V_STAR)
    with pytest.raises(ConfigError, match="gamma"):
        formation_input(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)), a, 0.0, V_STAR)


def test_reference_step_is_forward_euler():
    z, zv = reference_step([1.0, 2.0, 3.0], [0.5, 0.0, -1.0], [2.0, 4.0, 0.0], 0.1)
    np.testing.assert_allclose(z, [1.05, 2.0, 2.9], rtol=1e-15)
    np.testing.assert_allclose(zv, [0.7, 0.4, -1.0], rtol=1e-15)


def test_horizon_reference_equals_repeated_steps(rng):
    z0, zv0, u = rng.normal(size=(3, 7, 3))
    pos, vel = horizon_reference(z0, zv0, u, 10, 0.05)
    assert pos.shape == vel.shape == (7, 11, 3)
    z, zv = z0, zv0
    for ell in range(11):
        # closed form vs 10 Euler steps: rounding only (~1e-15 on O(1) numbers)
        np.testing.assert_allclose(pos[:, ell], z, atol=1e-13)
        np.testing.assert_allclose(vel[:, ell], zv, atol=1e-13)
        z, zv = reference_step(z, zv, u, 0.05)
    np.testing.assert_array_equal(pos[:, 0], z0)  # l = 0 is the current reference, exactly


def test_horizon_reference_zero_horizon_and_bad_horizon():
    pos, vel = horizon_reference(np.ones(3), np.ones(3), np.ones(3), 0, 0.05)
    assert pos.shape == (1, 3)
    with pytest.raises(ConfigError):
        horizon_reference(np.ones(3), np.ones(3), np.ones(3), -1, 0.05)


def _max_pair(z, offsets, sign):
    q = z - sign * offsets
    return max(np.linalg.norm(q[i] - q[j]) for i in range(len(q)) for j in range(len(q)))


def test_simulation_initialises_per_a2_and_follows_eq3():
    g = Digraph.from_edges(7, HEXAGON_EDGES)
    v0 = np.tile([0.1, 0.0, 0.0], (7, 1))
    z, zv = simulate_reference_model(g, HEXAGON_OFFSETS, LINE7, v0, 2.0, 0.05, V_STAR, 5)
    assert z.shape == zv.shape == (6, 7, 3)
    np.testing.assert_array_equal(z[0], LINE7)
    np.testing.assert_array_equal(zv[0], v0)
    u = _loop_law(z[3], zv[3], HEXAGON_OFFSETS, g.adjacency, 2.0, V_STAR, 1.0)
    np.testing.assert_allclose(z[4], z[3] + 0.05 * zv[3], atol=1e-14)
    np.testing.assert_allclose(zv[4], zv[3] + 0.05 * u, atol=1e-13)


def test_corrected_law_reaches_offsets_and_printed_law_their_mirror():
    """docs/model.md#law table: hexagon, 60 s of ideal tracking."""
    g = Digraph.from_edges(7, HEXAGON_EDGES)
    runs = {
        law: simulate_reference_model(g, HEXAGON_OFFSETS, LINE7, np.zeros((7, 3)), 2.0, 0.05, V_STAR, 1200,
                                      law)
        for law in ("corrected", "printed")
    }
    z_c, zv_c = runs["corrected"]
    z_p, zv_p = runs["printed"]
    # SLEM 0.9866 over 1200 steps leaves ~1e-7 of the initial ~10 m error; docs/errata.md#e5 reached 3e-10
    assert _max_pair(z_c[-1], HEXAGON_OFFSETS, +1) < 1e-6
    assert _max_pair(z_p[-1], HEXAGON_OFFSETS, -1) < 1e-6
    # mirrored: the worst pair (1, 7) is 3 m apart the wrong way, an error of 6 m (docs/model.md#law)
    assert _max_pair(z_p[-1], HEXAGON_OFFSETS, +1) == pytest.approx(6.0, abs=1e-6)
    for zv in (zv_c, zv_p):
        np.testing.assert_allclose(zv[-1], np.tile(V_STAR, (7, 1)), atol=1e-6)
    # eps_f of the printed law -> sum a_ij 2 ||delta*_ij|| = 36 (12 edges of length 1.5)
    a = g.adjacency
    eps_f = sum(a[i, j] * np.linalg.norm(z_p[-1, i] - z_p[-1, j] - (HEXAGON_OFFSETS[i] - HEXAGON_OFFSETS[j]))
                for i in range(7) for j in range(7))
    assert eps_f == pytest.approx(36.0, abs=1e-5)  # offsets given to 7 digits: 1.2990381 vs 1.5 sqrt(3)/2


def test_simulation_rejects_bad_input():
    g = Digraph.from_edges(2, [(1, 2)])
    z2 = np.zeros((2, 3))
    with pytest.raises(ShapeError):
        simulate_reference_model(g, np.zeros((3, 3)), z2, z2, 2.0, 0.05, V_STAR, 3)
    with pytest.raises(ConfigError):
        simulate_reference_model(g, z2, z2, z2, 2.0, 0.0, V_STAR, 3)
    with pytest.raises(ConfigError):
        simulate_reference_model(g, z2, z2, z2, 2.0, 0.05, V_STAR, 3, law="other")
