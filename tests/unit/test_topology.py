"""Tests of repro.core.topology: edge convention, matrices, validation, roots and SCCs (docs/model.md#graph).

networkx is the independent oracle for reachability, roots and strongly connected components.
"""

import networkx as nx
import numpy as np
import pytest
from oracles import HEXAGON_EDGES

from repro.core.topology import (
    Digraph,
    as_adjacency,
    parse_edges,
    source_components,
    strongly_connected_components,
)
from repro.errors import GraphError, ShapeError


def _nx_graph(g: Digraph) -> nx.DiGraph:
    """Oracle graph with the information-flow edges of docs/model.md#graph src -> dst (0-based)."""
    dg = nx.DiGraph()
    dg.add_nodes_from(range(g.n))
    dg.add_edges_from((s - 1, d - 1) for s, d in g.edges)
    return dg


def _nx_roots(g: Digraph) -> set[int]:
    dg = _nx_graph(g)
    return {r for r in dg.nodes if len(nx.descendants(dg, r)) == g.n - 1}


def _random_graph(rng, n, p):
    pairs = [(i, j) for i in range(1, n + 1) for j in range(1, n + 1) if i != j and rng.random() < p]
    return Digraph.from_edges(n, pairs)


def test_edge_convention_dst_receives_from_src():
    g = Digraph.from_edges(3, [(1, 2), (2, 3)], weights=[2.0, 0.5])
    expected = np.array([[0.0, 0, 0], [2.0, 0, 0], [0, 0.5, 0]])  # a[dst-1, src-1] = w
    np.testing.assert_array_equal(g.adjacency, expected)
    np.testing.assert_array_equal(g.in_degrees, [0.0, 2.0, 0.5])
    np.testing.assert_array_equal(g.laplacian, np.diag([0.0, 2.0, 0.5]) - expected)
    assert g.max_in_degree == 2.0  # weighted in-degree (Delta)


def test_hexagon_matrices_and_neighbours():
    g = Digraph.from_edges(7, HEXAGON_EDGES)
    np.testing.assert_array_equal(g.laplacian.sum(axis=1), np.zeros(7))  # L 1 = 0 exactly (small integers)
    np.testing.assert_array_equal(g.in_degrees, [2, 2, 2, 0, 2, 2, 2])
    assert g.max_in_degree == 2.0
    # E3: N_1 = {j : a_1j > 0} = the UAVs 1 hears: 2 (ring) and 4 (spoke), 0-based [1, 3]
    np.testing.assert_array_equal(g.neighbours(0), [1, 3])
    np.testing.assert_array_equal(g.neighbours(3), [])  # the root hears no one
    assert g.has_spanning_tree
    np.testing.assert_array_equal(g.roots(), [3])


def test_arrays_are_read_only():
    g = Digraph.from_edges(2, [(1, 2)])
    with pytest.raises(ValueError):
        g.adjacency[0, 0] = 1.0


@pytest.mark.parametrize(
    ("edges", "fragment"),
    [
        ([(0, 1)], "src UAV 0 does not exist; ids are 1..3"),
        ([(1, 4)], "edge (1, 4): dst UAV 4 does not exist"),
        ([(1, 2), (2, 3), (1, 2)], "edge (1, 2) appears twice"),
        ([(2, 2)], "self-loop; a_ii is forced to 0 (erratum E4, docs/errata.md#e4"),
        ([(1, 2, 3)], "is not a (src, dst) pair"),
    ],
)
def test_bad_edges_name_the_edge(edges, fragment):
    with pytest.raises(GraphError) as info:
        Digraph.from_edges(3, edges)
    assert fragment in str(info.value)


def test_self_loop_message_says_how_to_fix():
    with pytest.raises(GraphError, match="remove the self-loop"):
        Digraph.from_edges(3, [(1, 2), (3, 3)])


@pytest.mark.parametrize("weights", [[1.0, 0.0], [1.0, -2.0], [1.0, np.nan], [1.0]])
def test_bad_weights(weights):
    with pytest.raises(GraphError):
        Digraph.from_edges(3, [(1, 2), (2, 3)], weights=weights)


@pytest.mark.parametrize("n", [0, -1, 2.5, True])
def test_bad_node_count(n):
    with pytest.raises(GraphError):
        Digraph.from_edges(n, [])


def test_parse_edges():
    assert parse_edges("4>1,4>2,2>1") == [(4, 1), (4, 2), (2, 1)]
    assert parse_edges(" 4 > 1 , 2>1 ") == [(4, 1), (2, 1)]
    assert parse_edges("") == []


@pytest.mark.parametrize("text", ["4>1,", "4-1", "a>1", "4>>1", "1>2>3", "-1>2", "4>1;2>1"])
def test_parse_edges_rejects_bad_syntax(text):
    with pytest.raises(GraphError, match="SRC>DST"):
        parse_edges(text)


def test_from_adjacency_round_trip_and_rejects_self_loop():
    g = Digraph.from_edges(7, HEXAGON_EDGES)
    h = Digraph.from_adjacency(g.adjacency)
    np.testing.assert_array_equal(h.adjacency, g.adjacency)
    assert set(h.edges) == set(g.edges)
    a = np.array(g.adjacency)
    a[2, 2] = 1.0
    with pytest.raises(GraphError, match="E4"):
        Digraph.from_adjacency(a)
    with pytest.raises(GraphError, match="E4"):
        as_adjacency(a)
    with pytest.raises(ShapeError):
        as_adjacency(np.zeros((2, 3)))
    with pytest.raises(GraphError):
        as_adjacency(-g.adjacency)


def test_roots_and_sccs_match_networkx_on_random_graphs():
    rng = np.random.default_rng(1)
    seen_tree = seen_no_tree = 0
    for _ in range(300):
        n = int(rng.integers(1, 9))
        g = _random_graph(rng, n, float(rng.uniform(0.05, 0.5)))
        roots = _nx_roots(g)
        assert set(g.roots().tolist()) == roots
        assert g.has_spanning_tree == bool(roots)
        seen_tree += bool(roots)
        seen_no_tree += not roots
        oracle = {frozenset(c) for c in nx.strongly_connected_components(_nx_graph(g))}
        assert {frozenset(c.tolist()) for c in strongly_connected_components(g.adjacency)} == oracle
        # a source SCC has no edge entering it from outside in the oracle condensation
        cond = nx.condensation(_nx_graph(g))
        oracle_sources = {frozenset(cond.nodes[c]["members"]) for c in cond.nodes if cond.in_degree(c) == 0}
        assert {frozenset(c.tolist()) for c in source_components(g.adjacency)} == oracle_sources
    assert seen_tree > 30 and seen_no_tree > 30  # both outcomes exercised


def test_no_spanning_tree_is_reported_clearly():
    g = Digraph.from_edges(5, [(1, 2), (2, 3), (4, 5)])
    assert not g.has_spanning_tree
    assert g.roots().size == 0
    with pytest.raises(GraphError) as info:
        g.require_spanning_tree("phases[0].edges")
    msg = str(info.value)
    assert msg.startswith("phases[0].edges: ")
    assert "no directed spanning tree" in msg
    assert "nodes {4, 5} cannot be reached" in msg
    assert "strongly connected source components: {1}, {4}" in msg
    assert "\n" not in msg
    Digraph.from_edges(7, HEXAGON_EDGES).require_spanning_tree("ok")  # no error with a tree


def test_cycle_roots_are_every_node():
    g = Digraph.from_edges(4, [(1, 2), (2, 3), (3, 4), (4, 1)])
    np.testing.assert_array_equal(g.roots(), [0, 1, 2, 3])
