"""Tests of repro.core.theory: Xi and Psi (docs/model.md#xi), the docs/spectral.md#cases table, the exact eigenvalue map,
gamma_min
(docs/spectral.md#converse), Xi^m -> 1 w^T (E11), the xi recursion (E7) and the python-control cross-check.

Oracles: Xi built block by block from the paper's Gamma_ii / Gamma_ij; numpy.linalg.eigvals and
scipy.linalg.eig; the reference model simulated step by step; closed forms for chains and DAGs.
"""

import json
import math

import numpy as np
import pytest
import scipy.linalg
from oracles import paper_digraph

from repro.core import convergence, error_dynamics, statespace, theory
from repro.core.reference import formation_input, reference_step, simulate_reference_model
from repro.core.topology import Digraph
from repro.errors import ConfigError, GraphError

H = 0.05


def chain(n):
    return Digraph.from_edges(n, [(i, i + 1) for i in range(1, n)])


def cycle(n):
    return Digraph.from_edges(n, [(i, i % n + 1) for i in range(1, n + 1)])


def complete(n):
    return Digraph.from_edges(n, [(i, j) for i in range(1, n + 1) for j in range(1, n + 1) if i != j])


def dag_delta3():
    """A DAG with in-degrees 0, 1, 2, 3 (the 'Delta = 3' rows of docs/spectral.md#cases do not name their graph; any
    DAG with a
    mu = 1 node and Delta = 3 gives the printed SLEM, 1 - h gamma + h sqrt(gamma^2 - 1))."""
    return Digraph.from_edges(4, [(i, j) for i in range(1, 5) for j in range(i + 1, 5)])


HEXAGON, M, A, S = (paper_digraph(name) for name in ("hexagon", "M", "A", "S"))


def xi_from_blocks(adj, gamma, h):
    """Xi assembled from the paper's Gamma_ii and Gamma_ij (proof of Theorem 3.1), independent of np.kron."""
    n = adj.shape[0]
    d = adj.sum(axis=1)
    xi = np.zeros((2 * n, 2 * n))
    for i in range(n):
        xi[2 * i:2 * i + 2, 2 * i:2 * i + 2] = [[1 - gamma * h, gamma * h],
                                                [gamma * h - d[i] * h / gamma, 1 - gamma * h]]
        for j in range(n):
            if j != i:
                xi[2 * i + 1, 2 * j] = adj[i, j] * h / gamma
    return xi


def test_xi_equals_the_papers_gamma_blocks():
    rng = np.random.default_rng(2)
    for g in (HEXAGON, M, chain(4)):
        expected = xi_from_blocks(g.adjacency, 2.0, H)
        np.testing.assert_allclose(error_dynamics.build_xi(g, 2.0, H), expected, atol=1e-15)  # same products
    w = rng.uniform(0.2, 3.0, len(A.edges))
    ga = Digraph.from_edges(9, A.edges, w)
    expected = xi_from_blocks(ga.adjacency, 1.3, 0.07)
    np.testing.assert_allclose(error_dynamics.build_xi(ga, 1.3, 0.07), expected, atol=1e-15)


def test_psi_blocks():
    g = HEXAGON
    psi = error_dynamics.build_psi(g, 2.0, H)
    d = g.in_degrees
    for i in range(7):
        # I (x) C - L (x) D: diagonal block [[0, 0], [-d_i h / gamma, -2h]],
        # off-diagonal [[0, 0], [a_ij h / gamma, 0]]; one product each, so exact up to 1 ulp
        block = psi[2 * i:2 * i + 2, 2 * i:2 * i + 2]
        np.testing.assert_allclose(block, [[0, 0], [-d[i] * H / 2.0, -2 * H]], atol=1e-16)
        for j in range(7):
            if j != i:
                np.testing.assert_allclose(psi[2 * i:2 * i + 2, 2 * j:2 * j + 2],
                                           [[0, 0], [g.adjacency[i, j] * H / 2.0, 0]], atol=1e-16)


# docs/spectral.md#cases (h = 0.05): graph, gamma, bound, tree G/Xi, Xi >= 0, min entry (None: not printed), diag > 0,
# rows, mult(1), others < 1, SLEM (5 digits), theorem, converges, direct-eig-safe
NO_TREE = Digraph.from_edges(5, [(1, 2), (2, 3), (4, 5)])
T, F = True, False
THEORY_CASES = [
    ("chain n=6", chain(6), 2.0, T, T, T, 0.0, T, 1, T, 0.98660, T, T, F),
    ("cycle n=6", cycle(6), 2.0, T, T, T, None, T, 1, T, 0.99431, T, T, T),
    ("no spanning tree", NO_TREE, 2.0, T, F, T, None, T, 2, F, 1.00000, F, F, F),
    ("gamma too small", dag_delta3(), 1.2, F, T, F, -0.065, T, 1, T, 0.97317, F, T, T),
    ("gamma = sqrt(3)", dag_delta3(), math.sqrt(3.0), T, T, T, 0.0, T, 1, T, 0.98411, T, T, T),
    ("gamma = 1/h, chain 5", chain(5), 20.0, F, T, T, None, F, 1, F, 1.00000, F, F, F),
    ("gamma = 1.2/h, chain 5", chain(5), 24.0, F, T, F, -0.2, F, 1, F, 1.40000, F, F, F),
    ("cycle n=30, gamma=0.6", cycle(30), 0.6, F, T, F, None, T, 1, F, 1.00153, F, F, T),
    ("cycle n=30, gamma=0.8", cycle(30), 0.8, F, T, F, None, T, 1, T, 0.99987, F, T, T),
    ("complete K6", complete(6), 2.0, F, T, F, -0.025, T, 1, T, 0.90277, F, T, F),
    ("hexagon", HEXAGON, 2.0, T, T, T, None, T, 1, T, 0.98660, T, T, T),
    ("M", M, 2.0, T, T, T, None, T, 1, T, 0.98660, T, T, F),
    ("A", A, 2.0, T, T, T, None, T, 1, T, 0.98660, T, T, F),
    ("S", S, 2.0, T, T, T, None, T, 1, T, 0.98660, T, T, F),
]


@pytest.mark.parametrize("row", THEORY_CASES, ids=[r[0] for r in THEORY_CASES])
def test_spec_2_2_table(row):
    (_, g, gamma, bound, tree, nonneg, min_entry, diag, mult, inside, slem, thm, conv, _) = row
    r = theory.check(g, gamma, H)
    assert r.gamma_bound_ok is bound
    assert r.digraph_spanning_tree is tree and r.xi_graph_spanning_tree is tree
    assert r.xi_nonnegative is nonneg
    if min_entry is not None:
        # closed forms gamma h - Delta h / gamma or 1 - gamma h of O(1) numbers
        assert r.xi_min_entry == pytest.approx(min_entry, abs=1e-12)
    assert r.xi_positive_diagonal is diag
    assert r.xi_row_sums_one
    assert r.eig1_alg_multiplicity == mult
    assert r.others_inside_unit_circle is inside
    assert round(r.slem, 5) == pytest.approx(slem, abs=1e-12)  # "to the printed 5 digits"
    assert r.theorem_hypotheses_hold is thm
    assert r.converges is conv


@pytest.mark.parametrize("row", [r for r in THEORY_CASES if r[-1]], ids=[r[0] for r in THEORY_CASES if r[-1]])
def test_exact_eigenvalues_match_direct_solvers_on_diagonalisable_cases(row):
    g, gamma = row[1], row[2]
    exact = error_dynamics.exact_eigenvalues(g, gamma, H)
    xi = xi_from_blocks(g.adjacency, gamma, H)
    for direct in (np.linalg.eigvals(xi), scipy.linalg.eig(xi, right=False)):
        # simple eigenvalues of an O(1) matrix: backward-stable eig is accurate to ~1e-14; match as multisets
        d = np.abs(np.sort_complex(np.round(direct, 9)) - np.sort_complex(np.round(exact, 9)))
        assert d.max() < 1e-8


def test_jordan_chain_case_uses_exact_slem():
    """docs/spectral.md#report: a 5-chain has a Jordan chain at mu = 1; direct eig scatters, the exact map does not."""
    g = chain(5)
    exact = 1 - H * (2.0 - math.sqrt(3.0))  # mu = 1: 1 - h gamma + h sqrt(gamma^2 - 1)
    r = theory.check(g, 2.0, H)
    assert r.slem == pytest.approx(exact, abs=1e-15)
    assert abs(r.slem_direct - exact) > 1e-7  # the eps^(1/4) scatter is real (docs/model.md#xi: 0.986607 vs 0.986603)
    assert r.eig1_alg_multiplicity_numeric == 1


def test_eigenvalue_map_for_a_dag_is_the_in_degrees():
    lam = error_dynamics.exact_eigenvalues(dag_delta3(), 1.2, H)
    for k, mu in enumerate([0, 1, 2, 3]):  # mu = in-degrees of the DAG
        root = np.sqrt(complex(1.44 - mu))
        expected = {1 - H * 1.2 + H * root, 1 - H * 1.2 - H * root}
        got = {lam[2 * k], lam[2 * k + 1]}
        assert all(min(abs(x - y) for y in got) < 1e-15 for x in expected)


def test_multiplicity_is_n_minus_rank_of_laplacian():
    rng = np.random.default_rng(3)
    for _ in range(100):
        n = int(rng.integers(1, 8))
        pairs = [(i, j) for i in range(1, n + 1) for j in range(1, n + 1) if i != j and rng.random() < 0.25]
        g = Digraph.from_edges(n, pairs)
        r = theory.check(g, 2.0, H)
        assert r.eig1_alg_multiplicity == n - np.linalg.matrix_rank(g.laplacian)
        assert r.eig1_alg_multiplicity_numeric == r.eig1_alg_multiplicity


@pytest.mark.parametrize(
    ("g", "expected"),
    [(HEXAGON, 0.394), (M, 0.050), (A, 0.100), (S, 0.050),
     (cycle(3), 0.394), (cycle(4), 0.531), (cycle(6), 0.634), (cycle(10), 0.689), (cycle(20), 0.712),
     # docs/spectral.md#converse prints 0.719 for n = 50; the exact value is 0.71846 (see the analytic-spectrum test
     # below)
     (cycle(50), 0.718)],
)
def test_exact_gamma_min_matches_spec_2_3(g, expected):
    gm = convergence.exact_gamma_min(g, H)
    assert round(gm, 3) == pytest.approx(expected, abs=1e-12)  # docs/spectral.md prints 3 decimals
    # bracket: just above converges, just below does not (criterion resolution ~1e-12 / h)
    assert theory.check(g, gm * (1 + 1e-6), H).converges
    assert not theory.check(g, gm * (1 - 1e-6), H).converges


@pytest.mark.parametrize("n", [6, 20, 50])
def test_cycle_gamma_min_against_analytic_spectrum(n):
    """Independent: mu_k = 1 - exp(2 pi i k / n) in closed form, max |lambda| < 1 bisected here."""
    mu = 1 - np.exp(2j * np.pi * np.arange(1, n) / n)

    def converges(g):
        r = np.sqrt(g * g - mu)
        return max(np.abs(1 - H * g + H * r).max(), np.abs(1 - H * g - H * r).max()) < 1

    lo, hi = 0.3, 0.9  # docs/spectral.md: gamma_min of cycles lies in (0.39, 0.71]
    for _ in range(60):
        lo, hi = (lo, (lo + hi) / 2) if converges((lo + hi) / 2) else ((lo + hi) / 2, hi)
    # the code's criterion keeps a margin UNIT_CIRCLE_TOL = 1e-12 on |lambda|; at the critical mode of a long
    # cycle d|lambda|/d gamma is only ~1e-3, so gamma_min moves by ~1e-9: 1e-8 covers it
    assert convergence.exact_gamma_min(cycle(n), H) == pytest.approx(hi, abs=1e-8)


def test_gamma_min_of_unit_dags_is_h_delta_over_2():
    # DAG with unit weights: converges iff Delta < 2 gamma / h (docs/spectral.md#converse)
    g = dag_delta3()
    assert convergence.exact_gamma_min(g, H) == pytest.approx(H * 3 / 2, rel=1e-8)
    assert convergence.exact_gamma_min(Digraph.from_edges(1, []), H) == 0.0
    assert math.isnan(convergence.exact_gamma_min(Digraph.from_edges(3, [(1, 2)]), H))


@pytest.mark.parametrize(("delta", "converges"), [(79, True), (80, False), (81, False)])
def test_unit_dag_converges_iff_delta_below_2_gamma_over_h(delta, converges):
    """docs/spectral.md#converse: at gamma = 2, h = 0.05 a unit-weight DAG converges iff Delta < 2 gamma / h = 80."""
    n = delta + 2  # root 1; UAVs 2..delta+1 hear the root; the last UAV hears all of them
    edges = [(1, j) for j in range(2, delta + 2)] + [(j, n) for j in range(1, delta + 2) if j != 1][: delta - 1]
    edges.append((1, n))
    g = Digraph.from_edges(n, edges)
    assert g.max_in_degree == delta
    r = theory.check(g, 2.0, H)
    assert r.converges is converges
    if converges:
        # sqrt(1 - 2 gamma h + h^2 Delta), docs/spectral.md
        assert round(r.slem, 5) == pytest.approx(0.99875, abs=1e-12)
    else:
        assert r.slem >= 1.0 - theory.UNIT_CIRCLE_TOL


def test_xi_power_limit_is_one_w_transpose():
    """E11: Xi^4000 -> 1_{2n} w^T with w >= 0 supported on the root SCC."""
    for g, root_scc in ((HEXAGON, [3]), (M, [4]), (cycle(5), [0, 1, 2, 3, 4])):
        w = convergence.xi_left_eigenvector(g, 2.0, H)
        xi = xi_from_blocks(g.adjacency, 2.0, H)
        np.testing.assert_allclose(w @ xi, w, atol=1e-13)  # left eigenvector, O(1) entries
        assert w.sum() == pytest.approx(1.0, abs=1e-13)
        assert w.min() > -1e-13
        support = sorted({int(i) // 2 for i in np.flatnonzero(np.abs(w) > 1e-12)})
        assert support == root_scc
        # independent power: SLEM^4000 = 0.9866^4000 ~ 1e-23, so only rounding remains
        lim = np.linalg.matrix_power(xi, 4000)
        np.testing.assert_allclose(lim, np.outer(np.ones(len(w)), w), atol=1e-10)
        assert convergence.xi_limit_error(g, 2.0, H) < 1e-8
    assert convergence.xi_limit_error(Digraph.from_edges(5, [(1, 2), (2, 3), (4, 5)]), 2.0, H) > 0.1


def _stack(z_tilde, zv_tilde, gamma):
    y = z_tilde + zv_tilde / gamma
    return np.stack([z_tilde, y], axis=2).reshape(z_tilde.shape[0], -1)  # [z~^1, y~^1, ..., z~^n, y~^n]


def test_xi_recursion_of_the_reference_model_e7():
    """xi[k+1] = (Xi (x) I3) xi[k] with z~ = z - delta - k h v* (E7); without k h v* the residual is h v*."""
    rng = np.random.default_rng(4)
    g = HEXAGON
    offsets = rng.normal(size=(7, 3))
    v_star = np.array([1.0, -0.5, 0.2])
    p0, v0 = rng.normal(size=(2, 7, 3))
    z, zv = simulate_reference_model(g, offsets, p0, v0, 2.0, H, v_star, 60)
    xi3 = np.kron(xi_from_blocks(g.adjacency, 2.0, H), np.eye(3))
    k = np.arange(61)[:, None, None]
    good = _stack(z - offsets - k * H * v_star, zv - v_star, 2.0)
    np.testing.assert_allclose(good[1:], good[:-1] @ xi3.T, atol=1e-12)  # O(10) states, 60 steps of rounding
    paper = _stack(z - offsets, zv - v_star, 2.0)
    resid = paper[1:] - paper[:-1] @ xi3.T
    np.testing.assert_allclose(resid, np.tile(H * v_star, (60, 14)), atol=1e-12)


def test_psi_drives_the_tracking_errors():
    """Corrected law on p = z + e, v = z_v + e_v: xi[k+1] = (Xi (x) I3) xi + (Psi (x) I3) theta (E8 order)."""
    rng = np.random.default_rng(5)
    g = M
    gamma, v_star = 2.0, np.array([1.0, 0.0, 0.0])
    offsets, z, zv, e, ev = (rng.normal(size=(9, 3)) for _ in range(5))
    u = formation_input(z + e, zv + ev, offsets, g, gamma, v_star)
    z1, zv1 = reference_step(z, zv, u, H)
    xi0 = _stack((z - offsets)[None], (zv - v_star)[None], gamma)[0]
    xi1 = _stack((z1 - offsets - H * v_star)[None], (zv1 - v_star)[None], gamma)[0]
    theta = np.stack([e, ev], axis=1).reshape(-1)  # [e^1, e_v^1, ..., e^n, e_v^n]
    xi3 = np.kron(error_dynamics.build_xi(g, gamma, H), np.eye(3))
    psi3 = np.kron(error_dynamics.build_psi(g, gamma, H), np.eye(3))
    pred = xi3 @ xi0 + psi3 @ theta
    np.testing.assert_allclose(xi1, pred, atol=1e-13)


def test_lemma_3_1_on_paper_topologies_and_without_tree():
    for g in (HEXAGON, M, A, S, chain(6), cycle(6)):
        assert theory.xi_graph(g, 2.0, H).has_spanning_tree
    assert not theory.xi_graph(Digraph.from_edges(5, [(1, 2), (2, 3), (4, 5)]), 2.0, H).has_spanning_tree


def test_statespace_poles_match_eig_xi():
    for g in (HEXAGON, chain(6), Digraph.from_edges(5, [(1, 2), (2, 3), (4, 5)])):
        assert statespace.statespace_poles_match(g, 2.0, H)
    ss = statespace.reference_statespace(HEXAGON, 2.0, H)
    assert ss.dt == H and ss.nstates == 42
    np.testing.assert_array_equal(ss.A, np.kron(error_dynamics.build_xi(HEXAGON, 2.0, H), np.eye(3)))


def test_physical_statespace_reproduces_the_reference_model():
    rng = np.random.default_rng(6)
    g, gamma = S, 2.0
    offsets, p0 = rng.normal(size=(2, 9, 3))
    v_star = np.array([1.0, 0.3, 0.0])
    z, zv = simulate_reference_model(g, offsets, p0, np.zeros((9, 3)), gamma, H, v_star, 40)
    ss = statespace.reference_statespace(g, gamma, H, coordinates="physical")
    f = g.laplacian @ offsets + 2 * gamma * v_star  # sum_j a_ij delta*_ij + 2 gamma v*
    u = np.concatenate([np.zeros((9, 6)), f], axis=1).reshape(-1)  # per UAV [e, e_v, f], e = 0
    x = np.concatenate([p0, np.zeros((9, 3))], axis=1).reshape(-1)
    for _ in range(40):
        x = ss.A @ x + ss.B @ u
    np.testing.assert_allclose(x.reshape(9, 2, 3)[:, 0], z[-1], atol=1e-12)
    np.testing.assert_allclose(x.reshape(9, 2, 3)[:, 1], zv[-1], atol=1e-12)
    with pytest.raises(ConfigError):
        statespace.reference_statespace(g, gamma, H, coordinates="polar")


def test_json_dict_has_the_issue_keys_and_is_json_safe():
    r = theory.check(Digraph.from_edges(5, [(1, 2), (2, 3), (4, 5)]), 2.0, H)
    d = r.to_json_dict()
    for key in ("spanning_tree", "roots", "nonnegative", "min_entry", "positive_diagonal", "row_sums_one",
                "eig1_multiplicity", "others_inside", "slem", "gamma_bound_ok", "theorem_hypotheses_hold",
                "converges", "time_constant_s"):
        assert key in d
    assert d["time_constant_s"] is None  # inf is not JSON
    assert "no directed spanning tree" in d["spanning_tree_problem"]
    json.dumps(d, allow_nan=False)
    d2 = theory.check(HEXAGON, 2.0, H).to_json_dict()
    assert d2["roots"] == [4]  # 1-based
    assert d2["time_constant_s"] == pytest.approx(-H / math.log(1 - H * (2 - math.sqrt(3))), rel=1e-12)
    assert round(d2["time_constant_s"], 2) == 3.71  # docs/spectral.md#cases


@pytest.mark.parametrize(("gamma", "h"), [(0.0, H), (-1.0, H), (2.0, 0.0), (math.nan, H), (2.0, math.inf)])
def test_bad_gains_raise_config_error(gamma, h):
    with pytest.raises(ConfigError):
        theory.check(HEXAGON, gamma, h)


def test_self_loop_adjacency_is_rejected():
    a = np.array(HEXAGON.adjacency)
    a[0, 0] = 1
    with pytest.raises(GraphError, match="E4"):
        error_dynamics.build_xi(a, 2.0, H)
