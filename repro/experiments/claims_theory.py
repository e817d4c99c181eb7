"""Evaluators of the claims about the theory: C1-C5, C17, C18 (the weight matrix Xi, its spectrum, spanning trees,
the reference model's convergence, the printed law, the gain bound), registered with
:func:`repro.experiments.claims.claim`.

They use only :mod:`repro.core.theory`, :mod:`repro.core.reference` and :mod:`repro.core.metrics` on the paper's
formations (:meth:`~repro.experiments.claims.ClaimContext.case`) and on seeded random digraphs.
"""

from __future__ import annotations

import math

import numpy as np

from repro.core import convergence, error_dynamics, theory
from repro.core.metrics import formation_error, max_pair_offset_error
from repro.core.reference import simulate_reference_model
from repro.core.topology import Digraph
from repro.experiments.claims import (
    PAPER_FORMATIONS,
    SETTLE_TIME_S,
    ClaimContext,
    ClaimResult,
    FormationCase,
    _result,
    _tol,
    claim,
)
from repro.io.tables import fmt

__all__ = ["reference_run", "pair_errors", "random_digraph"]


def _steps(case: FormationCase, seconds: float = SETTLE_TIME_S) -> int:
    return int(round(seconds / case.h))


def reference_run(case: FormationCase, law: str = "corrected", graph: Digraph | None = None, p0=None, offsets=None):
    """``(z, z_v)`` of the ideal reference model (law (4), ``law`` as printed or corrected) over
    :data:`~repro.experiments.claims.SETTLE_TIME_S` from the case's start."""
    graph = case.graph if graph is None else graph
    p0 = case.p0 if p0 is None else p0
    offsets = case.offsets if offsets is None else offsets
    return simulate_reference_model(graph, offsets, p0, np.zeros_like(p0), case.gamma, case.h, case.v_star,
                                    _steps(case), law)


def pair_errors(z: np.ndarray, offsets: np.ndarray, sign: float = 1.0) -> np.ndarray:
    """(T,) max over pairs of ||z_i - z_j - sign delta*_ij||."""
    return max_pair_offset_error(z, sign * offsets)


def random_digraph(rng: np.random.Generator, n: int, density: float, weighted: bool = False) -> Digraph:
    """Random digraph: each ordered pair (i != j) is an edge with probability ``density``."""
    mask = rng.random((n, n)) < density
    np.fill_diagonal(mask, False)
    dst, src = np.nonzero(mask)
    w = rng.uniform(0.2, 2.0, size=dst.size) if weighted else None
    return Digraph.from_edges(n, [(int(s) + 1, int(d) + 1) for s, d in zip(src, dst, strict=True)], w)


@claim("C1")
def _c1(ctx: ClaimContext) -> ClaimResult:
    tol = _tol(ctx, "C1")
    parts, ok, details = [], True, {}
    for name in PAPER_FORMATIONS:
        c = ctx.case(name)
        r = theory.check(c.graph, c.gamma, c.h)
        good = r.gamma_bound_ok and r.xi_nonnegative and r.xi_positive_diagonal and r.xi_row_sum_error <= tol
        ok &= good
        diag = float(np.diag(error_dynamics.build_xi(c.graph, c.gamma, c.h)).min())
        parts.append(f"{name} (Delta={r.delta:g}): min entry {fmt(r.xi_min_entry)}, min diag {diag:.3g}, "
                     f"max|Xi1-1| {fmt(r.xi_row_sum_error)}")
        details[name] = {"gamma_bound_ok": r.gamma_bound_ok, "min_entry": r.xi_min_entry, "min_diag": diag,
                         "row_sum_error": r.xi_row_sum_error}
    return _result(ctx, "C1", "Xi >= 0, diag(Xi) > 0 and Xi 1 = 1 for sqrt(Delta) <= gamma < 1/h",
                   "; ".join(parts), ok, **details)


@claim("C2")
def _c2(ctx: ClaimContext) -> ClaimResult:
    tol = _tol(ctx, "C2")
    parts, ok, details = [], True, {}
    for name in PAPER_FORMATIONS:
        c = ctx.case(name)
        r = theory.check(c.graph, c.gamma, c.h)
        lim = convergence.xi_limit_error(c.graph, c.gamma, c.h, m=4000)
        w = convergence.xi_left_eigenvector(c.graph, c.gamma, c.h)
        roots = np.asarray(r.digraph_roots)
        on_root = np.zeros(w.size, dtype=bool)
        on_root[np.concatenate([2 * roots, 2 * roots + 1])] = True
        w_off_root = float(np.abs(w[~on_root]).max()) if (~on_root).any() else 0.0
        good = r.eig1_alg_multiplicity == 1 and r.others_inside_unit_circle and lim < tol
        ok &= good
        parts.append(f"{name}: mult(1) {r.eig1_alg_multiplicity}, SLEM {r.slem:.5f}, "
                     f"||Xi^4000 - 1w^T|| {fmt(lim)}")
        details[name] = {"eig1_multiplicity": r.eig1_alg_multiplicity, "slem": r.slem, "limit_error": lim,
                         "w_off_root_scc": w_off_root, "roots": [int(x) + 1 for x in roots]}
    paper = "lambda = 1 simple, |lambda| < 1 otherwise, lim Xi^m = 1_n (E11: read 1_{2n} w^T)"
    return _result(ctx, "C2", paper, "; ".join(parts), ok, **details)


@claim("C3")
def _c3(ctx: ClaimContext) -> ClaimResult:
    rng = ctx.rng(3)
    h = ctx.case("hexagon").h
    n_graphs, agree, with_tree = 300, 0, 0
    for _ in range(n_graphs):
        n, density = int(rng.integers(2, 10)), float(rng.uniform(0.1, 0.6))
        g = random_digraph(rng, n, density, weighted=bool(rng.random() < 0.5))
        gamma = float(rng.uniform(math.sqrt(g.max_in_degree), 1.0 / h))
        tree = g.has_spanning_tree
        with_tree += tree
        agree += tree == theory.xi_graph(g, gamma, h).has_spanning_tree
    paper_cases = [theory.check(c.graph, c.gamma, c.h) for c in map(ctx.case, PAPER_FORMATIONS)]
    paper_agree = sum(r.digraph_spanning_tree == r.xi_graph_spanning_tree for r in paper_cases)
    holds = agree == n_graphs and 0 < with_tree < n_graphs and paper_agree == len(paper_cases)
    return _result(
        ctx, "C3", "G has a spanning tree <=> G-bar (2n nodes) has one",
        f"agreement on {agree}/{n_graphs} random digraphs ({with_tree} with a tree, {n_graphs - with_tree} "
        f"without; gamma in [sqrt(Delta), 1/h)) and on {paper_agree}/{len(paper_cases)} paper topologies",
        holds, random_graphs=n_graphs, agreements=agree, with_tree=with_tree,
        paper_topologies_agree=paper_agree,
    )


def _decay_rate(err: np.ndarray) -> float:
    """Per-step decay factor of ``err`` between 1/2 and 3/4 of the run (there err >> rounding ~1e-14 m)."""
    k1, k2 = len(err) // 2, 3 * len(err) // 4
    return float((err[k2] / err[k1]) ** (1.0 / (k2 - k1)))


@claim("C4")
def _c4(ctx: ClaimContext) -> ClaimResult:
    tol = _tol(ctx, "C4")
    rng = ctx.rng(4)
    parts, ok, details = [], True, {}
    for name in PAPER_FORMATIONS:
        c = ctx.case(name)
        z, z_v = reference_run(c)
        pair = pair_errors(z, c.offsets)
        vel = float(np.linalg.norm(z_v[-1] - c.v_star, axis=-1).max())
        rate = _decay_rate(pair)
        # The symmetric start line may not excite the slowest mode (hexagon: the ring-mean mode), so the
        # rate from it is only bounded by SLEM; from a generic (perturbed) start it equals SLEM.
        z_g, _ = reference_run(c, p0=c.p0 + rng.normal(0.0, 1.0, c.p0.shape))
        rate_generic = _decay_rate(pair_errors(z_g, c.offsets))
        slem = theory.check(c.graph, c.gamma, c.h).slem
        # subdominant modes (|lambda| <= 0.981 here) fade as (0.981/0.987)^600 ~ 0.03 by the window,
        # which biases the estimate by ~1e-4: 1e-3 slack
        good = pair[-1] < tol and vel < tol and rate <= slem + 1e-3 and abs(rate_generic - slem) < 1e-3
        ok &= good
        parts.append(f"{name}: max||z_i-z_j-d*_ij|| {fmt(pair[-1])}, max||z_v-v*|| {fmt(vel)}, "
                     f"decay {rate_generic:.5f}/step from a generic start (SLEM {slem:.5f}), {rate:.5f} from "
                     f"the config start")
        details[name] = {"pair_error": float(pair[-1]), "velocity_error": vel, "decay_rate": rate,
                         "decay_rate_generic": rate_generic, "slem": slem}
    return _result(ctx, "C4", f"z_i - z_j -> delta*_ij, z_v -> v* (ideal tracking, {SETTLE_TIME_S:g} s)",
                   "; ".join(parts), ok, **details)


@claim("C5")
def _c5(ctx: ClaimContext) -> ClaimResult:
    tol = _tol(ctx, "C5")
    hexagon = ctx.case("hexagon")
    rng = ctx.rng(5)
    # (a) docs/spectral.md#cases: 1->2->3 and 4->5, two source components; offsets a line along x, start a line along y
    n = 5
    chain = FormationCase(
        "1>2>3 + 4>5", Digraph.from_edges(n, [(1, 2), (2, 3), (4, 5)]),
        np.column_stack([1.5 * np.arange(n), np.zeros(n), np.zeros(n)]), hexagon.gamma, hexagon.h,
        np.column_stack([np.zeros(n), 1.5 * (2 - np.arange(n)), np.full(n, 1.5)]), hexagon.v_star,
    )
    # (b) the hexagon without its spokes: the ring and the centre UAV 4 are two source components. From the
    # symmetric start line the two consensus points coincide by accident, so the start is perturbed.
    ring = [e for e in hexagon.graph.edges if e[0] != 4]
    no_spokes = FormationCase(
        "hexagon without spokes", Digraph.from_edges(hexagon.graph.n, ring), hexagon.offsets, hexagon.gamma,
        hexagon.h, hexagon.p0 + rng.normal(0.0, 1.0, hexagon.p0.shape), hexagon.v_star,
    )
    parts, ok, details = [], True, {}
    for c in (chain, no_spokes):
        r = theory.check(c.graph, c.gamma, c.h)
        z, _ = reference_run(c)
        final = float(pair_errors(z, c.offsets)[-1])
        good = r.eig1_alg_multiplicity >= 2 and not r.converges and final > tol
        ok &= good
        parts.append(f"{c.name}: mult(1) {r.eig1_alg_multiplicity}, converges {r.converges}, "
                     f"final max pair error {final:.3g} m")
        details[c.name] = {"eig1_multiplicity": r.eig1_alg_multiplicity, "converges": r.converges,
                           "final_pair_error": final, "problem": r.spanning_tree_problem}
    return _result(ctx, "C5", "without a spanning tree the formation is not guaranteed (assumed away)",
                   "; ".join(parts), ok, **details)


@claim("C17")
def _c17(ctx: ClaimContext) -> ClaimResult:
    tol = _tol(ctx, "C17")
    parts, details, reaches_delta = [], {}, True
    for name in ("hexagon", "M"):
        c = ctx.case(name)
        z_p, _ = reference_run(c, law="printed")
        z_c, _ = reference_run(c, law="corrected")
        a = c.graph.adjacency
        eps_f = float(formation_error(z_p[-1:], c.offsets, a)[0])
        d = c.offsets[:, None, :] - c.offsets[None, :, :]
        expected = float(np.sum(a * 2.0 * np.linalg.norm(d, axis=-1)))
        printed_vs_delta = float(pair_errors(z_p, c.offsets)[-1])
        printed_vs_minus = float(pair_errors(z_p, c.offsets, -1.0)[-1])
        corrected_vs_delta = float(pair_errors(z_c, c.offsets)[-1])
        reaches_delta &= printed_vs_delta < tol
        parts.append(f"{name}: printed law max||z_i-z_j+d*_ij|| {fmt(printed_vs_minus)} (reaches -d*), "
                     f"eps_f {eps_f:.4g} = sum a_ij 2||d*_ij|| {expected:.4g}; corrected law "
                     f"max||z_i-z_j-d*_ij|| {fmt(corrected_vs_delta)}")
        details[name] = {"printed_vs_delta": printed_vs_delta, "printed_vs_minus_delta": printed_vs_minus,
                         "eps_f_printed": eps_f, "eps_f_expected": expected,
                         "corrected_vs_delta": corrected_vs_delta}
    return _result(ctx, "C17", "law (4) with -delta*_ij gives z_i - z_j -> delta*_ij",
                   "; ".join(parts) + " (erratum E5: the printed law flies the point-reflected formation)",
                   reaches_delta, **details)


def _chain(n: int) -> Digraph:
    return Digraph.from_edges(n, [(i, i + 1) for i in range(1, n)])


def _cycle(n: int) -> Digraph:
    return Digraph.from_edges(n, [(i, i % n + 1) for i in range(1, n + 1)])


def _complete(n: int) -> Digraph:
    return Digraph.from_edges(n, [(i, j) for i in range(1, n + 1) for j in range(1, n + 1) if i != j])


def _transitive_tournament(n: int) -> Digraph:
    return Digraph.from_edges(n, [(i, j) for i in range(1, n + 1) for j in range(i + 1, n + 1)])


@claim("C18")
def _c18(ctx: ClaimContext) -> ClaimResult:
    h = ctx.case("hexagon").h
    below_bound = {  # docs/spectral.md#cases rows with gamma < sqrt(Delta)
        "DAG Delta=3, gamma=1.2": (_transitive_tournament(4), 1.2),
        "K6, gamma=2": (_complete(6), 2.0),
        "cycle n=30, gamma=0.8": (_cycle(30), 0.8),
    }
    converging = {k: theory.check(g, gm, h).converges for k, (g, gm) in below_bound.items()}
    cyc = _cycle(30)
    cyc_min = convergence.exact_gamma_min(cyc, h)
    diverging = theory.check(cyc, 0.6, h)
    gamma_min = {c.name: convergence.exact_gamma_min(c.graph, c.h) for c in map(ctx.case, PAPER_FORMATIONS)}
    sqrt_delta = {name: math.sqrt(ctx.case(name).graph.max_in_degree) for name in PAPER_FORMATIONS}
    rng = ctx.rng(18)
    trials, sufficient, below, below_conv = 300, 0, 0, 0
    for _ in range(trials):
        n, density = int(rng.integers(2, 10)), float(rng.uniform(0.15, 0.7))
        g = random_digraph(rng, n, density, weighted=bool(rng.random() < 0.5))
        while not g.has_spanning_tree:
            g = random_digraph(rng, g.n, 0.7, False)
        lo = math.sqrt(g.max_in_degree)
        sufficient += theory.check(g, float(rng.uniform(lo, 1.0 / h)), h).converges
        if lo > 0.05:
            below += 1
            below_conv += theory.check(g, float(rng.uniform(0.05, lo)), h).converges
    holds = (sufficient == trials and any(converging.values()) and not diverging.converges
             and diverging.slem > 1.0 and all(gamma_min[n] < sqrt_delta[n] for n in PAPER_FORMATIONS))
    gm_text = ", ".join(f"{n} {gamma_min[n]:.3f} vs {sqrt_delta[n]:.3f}" for n in PAPER_FORMATIONS)
    return _result(
        ctx, "C18", "sqrt(Delta) <= gamma < 1/h (with a spanning tree) => formation (Thm 3.1)",
        f"sufficient: {sufficient}/{trials} random graphs in the range converge; not necessary: "
        f"{sum(converging.values())}/{len(converging)} cases of docs/spectral.md with gamma < sqrt(Delta) converge and "
        f"{below_conv}/{below} random graphs below sqrt(Delta); exact gamma_min vs sqrt(Delta): {gm_text}; "
        f"but a lower bound exists: cycle n=30 gamma_min {cyc_min:.3f}, gamma=0.6 diverges "
        f"(SLEM {diverging.slem:.5f})",
        holds, sufficient=sufficient, trials=trials, below_bound_converging=converging,
        random_below_bound=(below_conv, below), cycle30_gamma_min=cyc_min, cycle30_slem_at_0_6=diverging.slem,
        gamma_min=gamma_min, sqrt_delta=sqrt_delta,
    )
