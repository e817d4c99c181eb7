"""Property tests of Theorem 3.1's machinery on random digraphs (hypothesis; docs/model.md#stochastic,
docs/model.md#theorem-31, docs/spectral.md#converse).

Oracles: networkx for spanning trees of G and of the 2n-node graph of Xi, numpy.linalg.eigvals
for the spectrum, numpy.linalg.matrix_rank for the multiplicity. Small n and bounded examples keep
the file to a few seconds.
"""

import math

import networkx as nx
import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from repro.core import error_dynamics, theory
from repro.core.topology import Digraph

SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def digraphs(draw, max_n=7, weighted=None):
    n = draw(st.integers(1, max_n))
    pairs = [(i, j) for i in range(1, n + 1) for j in range(1, n + 1) if i != j]
    edges = draw(st.lists(st.sampled_from(pairs), unique=True, max_size=len(pairs))) if pairs else []
    use_w = draw(st.booleans()) if weighted is None else weighted
    weights = draw(st.lists(st.floats(0.2, 2.0), min_size=len(edges), max_size=len(edges))) if use_w else None
    return Digraph.from_edges(n, edges, weights)


def has_spanning_tree_nx(adj: np.ndarray) -> bool:
    """Oracle: some node reaches all others along src -> dst (adj[dst, src] > 0)."""
    dg = nx.DiGraph()
    dg.add_nodes_from(range(adj.shape[0]))
    dst, src = np.nonzero(adj)
    dg.add_edges_from(zip(src.tolist(), dst.tolist(), strict=True))
    return any(len(nx.descendants(dg, r)) == adj.shape[0] - 1 for r in dg.nodes)


def admissible_gamma(draw, g: Digraph, h: float) -> float:
    """gamma in [sqrt(Delta), 1/h), staying 1e-9 (relative) below 1/h.

    At gamma -> 1/h the mode 1 - 2 gamma h tends to -1; within ~1e-12 of the circle the code counts it
    as not converging (theory.UNIT_CIRCLE_TOL), which is a floating-point call, not the theorem's.
    """
    lo = max(math.sqrt(g.max_in_degree), 0.1)  # gamma > 0 is needed even when Delta = 0 (no edges)
    return draw(st.floats(lo, (1.0 / h) * (1.0 - 1e-9)))


@SETTINGS
@given(data=st.data(), g=digraphs(), h=st.sampled_from([0.02, 0.05, 0.08]))
def test_xi_is_stochastic_for_admissible_gamma(data, g, h):
    gamma = admissible_gamma(data.draw, g, h)
    xi = error_dynamics.build_xi(g, gamma, h)
    # entries are O(1) (at most 2 * 2 h / gamma * Delta): rounding is ~1e-16
    np.testing.assert_allclose(xi.sum(axis=1), 1.0, atol=1e-12)
    assert xi.min() >= -1e-12
    assert np.all(np.diag(xi) > 0)
    r = theory.check(g, gamma, h)
    assert r.xi_nonnegative and r.xi_positive_diagonal and r.xi_row_sums_one and r.gamma_bound_ok


@SETTINGS
@given(data=st.data(), g=digraphs())
def test_lemma_3_1_both_ways(data, g):
    h = 0.05
    gamma = admissible_gamma(data.draw, g, h)
    xi = error_dynamics.build_xi(g, gamma, h)
    xi_adj = (xi > 1e-12).astype(float)  # Lemma 3.1's graph G-bar: positive off-diagonal entries
    np.fill_diagonal(xi_adj, 0.0)
    tree_g = has_spanning_tree_nx(g.adjacency)
    assert tree_g == has_spanning_tree_nx(xi_adj)  # the lemma, with the oracle on both sides
    assert g.has_spanning_tree == tree_g
    assert theory.xi_graph(g, gamma, h).has_spanning_tree == tree_g


@SETTINGS
@given(g=digraphs(weighted=True), gamma=st.floats(0.3, 15.0))
def test_exact_eigenvalues_match_direct_eig_when_well_separated(g, gamma):
    h = 0.05
    exact = error_dynamics.exact_eigenvalues(g, gamma, h)
    gaps = np.abs(exact[:, None] - exact[None, :]) + np.eye(exact.size)
    assume(gaps.min() > 1e-4)  # simple eigenvalues: direct eig is then accurate to ~cond * eps
    direct = np.linalg.eigvals(error_dynamics.build_xi(g, gamma, h))
    dist = np.abs(direct[:, None] - exact[None, :])
    # each direct eigenvalue has its own exact partner (gaps > 1e-4 >> error ~1e-10 make the matching unique)
    assert dist.min(axis=1).max() < 1e-8
    assert sorted(dist.argmin(axis=1).tolist()) == list(range(exact.size))


@SETTINGS
@given(data=st.data(), g=digraphs())
def test_theorem_hypotheses_imply_convergence(data, g):
    h = 0.05
    assume(g.has_spanning_tree)
    gamma = admissible_gamma(data.draw, g, h)
    r = theory.check(g, gamma, h)
    assert r.theorem_hypotheses_hold
    assert r.converges
    assert r.eig1_alg_multiplicity == 1
    # direct eig agrees that everything else is strictly inside (Jordan scatter is << 1 - SLEM here)
    lam = np.sort(np.abs(np.linalg.eigvals(error_dynamics.build_xi(g, gamma, h))))[::-1]
    assert abs(lam[0] - 1) < 1e-8
    assert lam.size == 2 or lam[1] < 1.0


@SETTINGS
@given(g=digraphs(), gamma=st.floats(0.2, 19.0))
def test_multiplicity_of_one_is_n_minus_rank_and_counts_source_components(g, gamma):
    r = theory.check(g, gamma, 0.05)
    assert r.eig1_alg_multiplicity == g.n - np.linalg.matrix_rank(g.laplacian)
    assert r.digraph_spanning_tree == (r.eig1_alg_multiplicity == 1)
    assert r.converges == (r.eig1_alg_multiplicity == 1 and r.slem < 1 - theory.UNIT_CIRCLE_TOL)
