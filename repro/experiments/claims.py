"""The paper's checkable claims (docs/claims.md): registry, evaluators, errata and the Markdown report.

Claims are data in ``paper_check/claims.toml`` (id, where, statement, tolerance, needs). An
evaluator is a function ``(ctx: ClaimContext) -> ClaimResult`` registered with ``@claim("C<k>")``;
claims without an evaluator are still reported, as "not evaluated yet (needs ...)". Later issues
register more evaluators (C6-C16 from saved runs) in their own modules and list those modules in
:data:`EXTENSION_MODULES`, which :func:`evaluate` imports first.

The evaluators here (C1-C5, C17, C18) use only :mod:`repro.core.theory`, :mod:`repro.core.reference` and
:mod:`repro.core.metrics`; topologies, offsets, gains and initial positions come from the scenario
configs (hexagon; letters M, A, S) through :mod:`repro.io.config`.

Pure: reads claims.toml and configs, writes nothing, prints nothing (the CLI writes the report).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from repro.core import convergence, theory
from repro.core.metrics import formation_error, max_pair_offset_error
from repro.core.reference import formation_input, simulate_reference_model
from repro.core.topology import Digraph
from repro.errors import ConfigError
from repro.io.claims_config import ClaimSpec, load_claims

__all__ = [
    "ClaimSpec",
    "ClaimResult",
    "FormationCase",
    "ClaimContext",
    "Erratum",
    "ErratumResult",
    "ERRATA",
    "EXTENSION_MODULES",
    "claim",
    "erratum_demo",
    "registered_claims",
    "load_claims",
    "evaluate",
    "evaluate_errata",
    "render_report",
    "random_digraph",
    "PAPER_FORMATIONS",
    "SETTLE_TIME_S",
]

EXTENSION_MODULES: tuple[str, ...] = ("repro.experiments.claims_sim", "repro.experiments.claims_replay")
"""Modules that register further evaluators with :func:`claim`; imported by :func:`evaluate`."""

#: (scenario name, phase name) of each formation the claims use (docs/scenarios.md#topologies)
CASE_SOURCES = {
    "hexagon": ("hexagon", "hexagon"),
    "M": ("letters", "M"),
    "A": ("letters", "A"),
    "S": ("letters", "S"),
}
PAPER_FORMATIONS = ("hexagon", "M", "A", "S")

SETTLE_TIME_S = 60.0
"""Ideal-reference horizon of C4, C5, C17 and E5 (docs/claims.md: 60 s)."""


# --------------------------------------------------------------------------------------------------
# Data


@dataclass(frozen=True)
class ClaimResult:
    """What the paper says, what the code gives, and whether the paper's claim holds.

    ``holds`` is None when the claim was not evaluated. For claims where the paper is wrong
    (C17, erratum E5) ``holds`` is False and ``details`` carry the code's demonstration.
    """

    id: str
    where: str
    statement: str
    paper_says: str
    code_gives: str
    holds: bool | None
    details: Mapping[str, object] = field(default_factory=dict)


@dataclass(frozen=True)
class FormationCase:
    """A formation to check: graph, offsets and gains, plus initial state for the reference model."""

    name: str
    graph: Digraph
    offsets: np.ndarray
    """(n, 3) offsets delta_i [m]."""
    gamma: float
    h: float
    p0: np.ndarray
    """(n, 3) initial positions [m] (z[0] = p0, A2)."""
    v_star: np.ndarray
    """(3,) group velocity [m/s]."""
    source: str = ""


@dataclass(frozen=True)
class ClaimContext:
    """Where evaluators find their inputs.

    Parameters
    ----------
    config_root : path
        Directory holding ``scenarios/*.toml``.
    claims_path : path
        The claims table.
    results_root : path
        Saved runs (for later evaluators).
    seed : int
        Seed of the random graphs of C3 and C18 (each claim derives its own stream).
    cases : mapping of name -> FormationCase, optional
        Formations to use instead of reading the configs (tests).
    """

    config_root: Path | str = "configs"
    claims_path: Path | str = "paper_check/claims.toml"
    results_root: Path | str = "results"
    seed: int = 20240
    cases: Mapping[str, FormationCase] | None = None
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def rng(self, stream: int) -> np.random.Generator:
        """An independent generator for one claim (``stream`` = claim number)."""
        return np.random.default_rng([self.seed, stream])

    def specs(self) -> list[ClaimSpec]:
        if "specs" not in self._cache:
            self._cache["specs"] = load_claims(self.claims_path)
        return self._cache["specs"]

    def spec(self, claim_id: str) -> ClaimSpec:
        for s in self.specs():
            if s.id == claim_id:
                return s
        raise ConfigError(f"{self.claims_path}: no claim with id {claim_id!r}")

    def case(self, name: str) -> FormationCase:
        """The formation ``name`` (hexagon, M, A, S) from the scenario configs (docs/scenarios.md#topologies)."""
        if self.cases is not None:
            if name not in self.cases:
                raise ConfigError(f"claims: formation {name!r} not given; have {sorted(self.cases)}")
            return self.cases[name]
        key = ("case", name)
        if key not in self._cache:
            self._cache[key] = _case_from_configs(Path(self.config_root), name)
        return self._cache[key]


def _case_from_configs(root: Path, name: str) -> FormationCase:
    from repro.io.config import load_scenario, scenario_paths  # edge module: reads TOML

    if name not in CASE_SOURCES:
        raise ConfigError(f"claims: unknown formation {name!r}; known: {sorted(CASE_SOURCES)}")
    want_scenario, want_phase = CASE_SOURCES[name]
    found = []
    for path in scenario_paths(root):
        sc = load_scenario(path)
        for ph in sc.phases:
            found.append(f"{sc.name}/{ph.name}")
            if sc.name == want_scenario and ph.name == want_phase:
                info = sc.scenario
                return FormationCase(
                    name=name,
                    graph=Digraph.from_edges(sc.n_agents, ph.edges),
                    offsets=np.asarray(ph.offsets, dtype=float),
                    gamma=sc.law.gamma,
                    h=sc.nmpc.h,
                    p0=np.asarray(info.initial_positions, dtype=float),
                    v_star=np.asarray(info.v_star, dtype=float),
                    source=f"{path} [phase {ph.name}]",
                )
    raise ConfigError(
        f"claims: formation {name!r} needs phase {want_phase!r} of scenario {want_scenario!r} in "
        f"{root / 'scenarios'}/*.toml; found {found or 'no scenario files'}"
    )


# --------------------------------------------------------------------------------------------------
# Registry


_REGISTRY: dict[str, Callable[[ClaimContext], ClaimResult]] = {}


def claim(claim_id: str):
    """Register an evaluator ``(ctx) -> ClaimResult`` for ``claim_id`` (one per id)."""

    def deco(fn):
        old = _REGISTRY.get(claim_id)
        if old is not None and (old.__module__, old.__qualname__) != (fn.__module__, fn.__qualname__):
            raise ValueError(
                f"claim {claim_id} already has an evaluator: {old.__module__}.{old.__qualname__}"
            )
        _REGISTRY[claim_id] = fn
        return fn

    return deco


def registered_claims() -> list[str]:
    """Ids that have an evaluator."""
    return sorted(_REGISTRY, key=_id_key)


def _id_key(claim_id: str):
    return (claim_id[:1], int(claim_id[1:]) if claim_id[1:].isdigit() else math.inf, claim_id)


def evaluate(ids: Iterable[str] | None = None, ctx: ClaimContext | None = None) -> list[ClaimResult]:
    """Evaluate claims (all of ``claims.toml`` by default), in table order.

    Claims without a registered evaluator give ``holds=None`` and "not evaluated yet (needs ...)".

    Raises
    ------
    ConfigError
        On an id not in the claims table, or missing configs an evaluator needs.
    """
    ctx = ClaimContext() if ctx is None else ctx
    for module in EXTENSION_MODULES:
        importlib.import_module(module)
    specs = ctx.specs()
    if ids is not None:
        ids = list(ids)
        known = {s.id for s in specs}
        if unknown := [i for i in ids if i not in known]:
            raise ConfigError(f"claims: unknown ids {unknown}; known: {sorted(known, key=_id_key)}")
        specs = [s for s in specs if s.id in ids]
    results = []
    for spec in specs:
        fn = _REGISTRY.get(spec.id)
        if fn is None:
            results.append(ClaimResult(spec.id, spec.where, spec.statement, spec.statement,
                                       f"not evaluated yet (needs {spec.needs or 'an evaluator'})", None))
        else:
            results.append(fn(ctx))
    return results


def _result(
    ctx: ClaimContext, claim_id: str, paper_says: str, code_gives: str, holds: bool, **details
) -> ClaimResult:
    spec = ctx.spec(claim_id)
    return ClaimResult(spec.id, spec.where, spec.statement, paper_says, code_gives, bool(holds), details)


def _tol(ctx: ClaimContext, claim_id: str) -> float:
    tol = ctx.spec(claim_id).tolerance
    if not isinstance(tol, float):
        raise ConfigError(f"{ctx.claims_path}: claim {claim_id}.tolerance: expected a number, got {tol!r}")
    return tol


# --------------------------------------------------------------------------------------------------
# Helpers shared by evaluators


def _steps(case: FormationCase, seconds: float = SETTLE_TIME_S) -> int:
    return int(round(seconds / case.h))


def _run(case: FormationCase, law: str = "corrected", graph: Digraph | None = None, p0=None, offsets=None):
    graph = case.graph if graph is None else graph
    p0 = case.p0 if p0 is None else p0
    offsets = case.offsets if offsets is None else offsets
    return simulate_reference_model(graph, offsets, p0, np.zeros_like(p0), case.gamma, case.h, case.v_star,
                                    _steps(case), law)


def _pair_errors(z: np.ndarray, offsets: np.ndarray, sign: float = 1.0) -> np.ndarray:
    """(T,) max over pairs of ||z_i - z_j - sign delta*_ij||."""
    return max_pair_offset_error(z, sign * offsets)


def random_digraph(rng: np.random.Generator, n: int, density: float, weighted: bool = False) -> Digraph:
    """Random digraph: each ordered pair (i != j) is an edge with probability ``density``."""
    mask = rng.random((n, n)) < density
    np.fill_diagonal(mask, False)
    dst, src = np.nonzero(mask)
    w = rng.uniform(0.2, 2.0, size=dst.size) if weighted else None
    return Digraph.from_edges(n, [(int(s) + 1, int(d) + 1) for s, d in zip(src, dst, strict=True)], w)


def _fmt(x: float) -> str:
    return f"{x:.3g}" if x != 0 else "0"


# --------------------------------------------------------------------------------------------------
# Evaluators C1-C5, C17, C18


@claim("C1")
def _c1(ctx: ClaimContext) -> ClaimResult:
    tol = _tol(ctx, "C1")
    parts, ok, details = [], True, {}
    for name in PAPER_FORMATIONS:
        c = ctx.case(name)
        r = theory.check(c.graph, c.gamma, c.h)
        good = r.gamma_bound_ok and r.xi_nonnegative and r.xi_positive_diagonal and r.xi_row_sum_error <= tol
        ok &= good
        diag = float(np.diag(theory.build_xi(c.graph, c.gamma, c.h)).min())
        parts.append(f"{name} (Delta={r.delta:g}): min entry {_fmt(r.xi_min_entry)}, min diag {diag:.3g}, "
                     f"max|Xi1-1| {_fmt(r.xi_row_sum_error)}")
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
                     f"||Xi^4000 - 1w^T|| {_fmt(lim)}")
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
        z, z_v = _run(c)
        pair = _pair_errors(z, c.offsets)
        vel = float(np.linalg.norm(z_v[-1] - c.v_star, axis=-1).max())
        rate = _decay_rate(pair)
        # The symmetric start line may not excite the slowest mode (hexagon: the ring-mean mode), so the
        # rate from it is only bounded by SLEM; from a generic (perturbed) start it equals SLEM.
        z_g, _ = _run(c, p0=c.p0 + rng.normal(0.0, 1.0, c.p0.shape))
        rate_generic = _decay_rate(_pair_errors(z_g, c.offsets))
        slem = theory.check(c.graph, c.gamma, c.h).slem
        # subdominant modes (|lambda| <= 0.981 here) fade as (0.981/0.987)^600 ~ 0.03 by the window,
        # which biases the estimate by ~1e-4: 1e-3 slack
        good = pair[-1] < tol and vel < tol and rate <= slem + 1e-3 and abs(rate_generic - slem) < 1e-3
        ok &= good
        parts.append(f"{name}: max||z_i-z_j-d*_ij|| {_fmt(pair[-1])}, max||z_v-v*|| {_fmt(vel)}, "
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
        z, _ = _run(c)
        final = float(_pair_errors(z, c.offsets)[-1])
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
        z_p, _ = _run(c, law="printed")
        z_c, _ = _run(c, law="corrected")
        a = c.graph.adjacency
        eps_f = float(formation_error(z_p[-1:], c.offsets, a)[0])
        d = c.offsets[:, None, :] - c.offsets[None, :, :]
        expected = float(np.sum(a * 2.0 * np.linalg.norm(d, axis=-1)))
        printed_vs_delta = float(_pair_errors(z_p, c.offsets)[-1])
        printed_vs_minus = float(_pair_errors(z_p, c.offsets, -1.0)[-1])
        corrected_vs_delta = float(_pair_errors(z_c, c.offsets)[-1])
        reaches_delta &= printed_vs_delta < tol
        parts.append(f"{name}: printed law max||z_i-z_j+d*_ij|| {_fmt(printed_vs_minus)} (reaches -d*), "
                     f"eps_f {eps_f:.4g} = sum a_ij 2||d*_ij|| {expected:.4g}; corrected law "
                     f"max||z_i-z_j-d*_ij|| {_fmt(corrected_vs_delta)}")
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


# --------------------------------------------------------------------------------------------------
# Errata (docs/errata.md)


@dataclass(frozen=True)
class Erratum:
    """One erratum of docs/errata.md."""

    id: str
    where: str
    severity: str
    correction: str


@dataclass(frozen=True)
class ErratumResult:
    """An erratum with its one-line numeric demonstration ("" when text only)."""

    id: str
    where: str
    severity: str
    correction: str
    demonstration: str = ""


ERRATA: tuple[Erratum, ...] = (
    Erratum("E5", "formation law (4)", "major (it produces the mirrored formation)",
            "+delta*_ij (or -a_ij (p_i - p_j - delta*_ij))"),
    Erratum("E15", "Kurzhanski ellipsoid (13)", "major (inflates the safety ellipsoid about 3x)",
            "(1+1/beta) on r^2 I and (1+beta) on Theta^2, tr of shape matrices, r = 0 => Theta~ = Theta"),
    Erratum("E6", "error decomposition (6)", "medium", "drop delta*_ij and v* from the e-terms"),
    Erratum("E7", "z~ definition", "medium",
            "z~ = z - delta - k h v* (otherwise an affine term h (1 (x) v*))"),
    Erratum("E3", "N_i definition", "medium", "N_i = {j : (xi_j, xi_i) in E} = {j : a_ij > 0}"),
    Erratum("E4", "self-loops vs L = D - A", "medium", "a_ii = 0"),
    Erratum("E16", "L_o dimensions (12)", "minor", "L_o = [I_2 0]"),
    Erratum("E17", "OCP sum to N (18)", "minor", "stage sum to N-1 plus a terminal state cost"),
    Erratum("E18", "Assumption 3.3", "minor", "sigma^l"),
    Erratum("E14", "'T_max is max acceleration'", "minor",
            "it is the thrust bound; r_hat bounds the error only for l <= M_r"),
    Erratum("E11", "Theorem 3.1 proof, lim Xi^m", "cosmetic", "lim Xi^m = 1_{2n} w^T (not 1_n); I_p = I_3"),
    Erratum("E8-E13", "theta typo, xi~, dimensions, z_v dot, psi_ref/psi_rate, psi reference, l_g wording",
            "cosmetic", "as in docs/model.md, docs/errata.md"),
)

_DEMOS: dict[str, Callable[[ClaimContext], str]] = {}


def erratum_demo(erratum_id: str):
    """Register a one-line numeric demonstration ``(ctx) -> str`` for an erratum."""

    def deco(fn):
        _DEMOS[erratum_id] = fn
        return fn

    return deco


def evaluate_errata(ctx: ClaimContext | None = None) -> list[ErratumResult]:
    """Every erratum of :data:`ERRATA`, with its demonstration where one is registered."""
    ctx = ClaimContext() if ctx is None else ctx
    for module in EXTENSION_MODULES:
        importlib.import_module(module)
    return [
        ErratumResult(e.id, e.where, e.severity, e.correction, _DEMOS[e.id](ctx) if e.id in _DEMOS else "")
        for e in ERRATA
    ]


@erratum_demo("E5")
def _e5(ctx: ClaimContext) -> str:
    c = ctx.case("hexagon")
    z, _ = _run(c, law="printed")
    a = c.graph.adjacency
    eps_f = float(formation_error(z[-1:], c.offsets, a)[0])
    expected = float(np.sum(a * 2.0 * np.linalg.norm(c.offsets[:, None] - c.offsets[None], axis=-1)))
    mirrored = _pair_errors(z, c.offsets, -1)[-1]
    return (f"hexagon, printed law, {SETTLE_TIME_S:g} s: max||z_i-z_j+d*_ij|| = {_fmt(mirrored)}, "
            f"max||z_i-z_j-d*_ij|| = {_pair_errors(z, c.offsets)[-1]:.3f} m, eps_f = {eps_f:.3f} "
            f"(sum a_ij 2||d*_ij|| = {expected:.3f})")


@erratum_demo("E3")
def _e3(ctx: ClaimContext) -> str:
    g = ctx.case("hexagon").graph
    printed = sorted(d for s, d in g.edges if s == 1)
    correct = sorted(int(j) + 1 for j in g.neighbours(0))
    return (f"hexagon UAV 1: printed N_1 = {{j : (1, j) in E}} = {set(printed)} (its children); "
            f"it hears {set(correct)}")


@erratum_demo("E4")
def _e4(ctx: ClaimContext) -> str:
    c = ctx.case("hexagon")
    a = c.graph.adjacency.copy()
    a[0, 0] = 1.0
    lap = np.diag(a.sum(axis=1) - np.diag(a)) - a  # d_i = sum_{j != i} a_ij, L = D - A keeps a_ii
    a2, b2, _, _ = theory.paper_blocks(c.gamma, c.h)
    xi = np.kron(np.eye(a.shape[0]), a2) - np.kron(lap, b2)
    return (f"hexagon with a_11 = 1 kept in L = D - A: max|L 1| = {np.abs(lap.sum(axis=1)).max():g}, "
            f"max|Xi 1 - 1| = {np.abs(xi.sum(axis=1) - 1).max():.3g} (= h/gamma), so Xi is not stochastic")


@erratum_demo("E6")
def _e6(ctx: ClaimContext) -> str:
    c = ctx.case("hexagon")
    rng = ctx.rng(6)
    z, z_v, e, e_v = (rng.normal(size=c.p0.shape) for _ in range(4))
    a = c.graph.adjacency
    args = (c.offsets, a, c.gamma, c.v_star, "printed")
    # eq. (6) as printed = [law on (z, z_v)] + [the same expression on (e, e_v)]; eq. (4) is the law on (p, v)
    printed6 = formation_input(z, z_v, *args) + formation_input(e, e_v, *args)
    true4 = formation_input(z + e, z_v + e_v, *args)
    lap = c.graph.laplacian
    predicted = (lap @ c.offsets) * -1.0 + 2 * c.gamma * c.v_star  # -sum_j a_ij delta*_ij + 2 gamma v*
    resid = float(np.abs(printed6 - true4 - predicted).max())
    return (f"hexagon, random z, e: eq.(6) - eq.(4) = -sum_j a_ij d*_ij + 2 gamma v* to {_fmt(resid)} "
            f"(size {np.abs(predicted).max():.3g} m/s^2)")


@erratum_demo("E7")
def _e7(ctx: ClaimContext) -> str:
    c = ctx.case("hexagon")
    steps = 100
    z, z_v = simulate_reference_model(c.graph, c.offsets, c.p0, np.zeros_like(c.p0), c.gamma, c.h, c.v_star,
                                      steps)
    xi3 = np.kron(theory.build_xi(c.graph, c.gamma, c.h), np.eye(3))
    k = np.arange(steps + 1)[:, None, None]

    def stacked(zt):
        y = zt + (z_v - c.v_star) / c.gamma
        return np.stack([zt, y], axis=2).reshape(steps + 1, -1)  # [z~^1, y~^1, ..., z~^n, y~^n]

    res = {}
    variants = (("paper z~ = z - delta", z - c.offsets),
                ("z~ = z - delta - k h v*", z - c.offsets - k * c.h * c.v_star))
    for label, zt in variants:
        s = stacked(zt)
        res[label] = float(np.abs(s[1:] - s[:-1] @ xi3.T).max())
    return "; ".join(f"{k_}: max|xi[k+1] - (Xi (x) I3) xi[k]| = {_fmt(v)}" for k_, v in res.items()) + \
        f" (h |v*| = {c.h * np.linalg.norm(c.v_star):g})"


@erratum_demo("E11")
def _e11(ctx: ClaimContext) -> str:
    c = ctx.case("hexagon")
    w = convergence.xi_left_eigenvector(c.graph, c.gamma, c.h)
    support = sorted({int(i) // 2 + 1 for i in np.flatnonzero(np.abs(w) > 1e-12)})
    return (f"hexagon: ||Xi^4000 - 1_14 w^T||_inf = {_fmt(convergence.xi_limit_error(c.graph, c.gamma, c.h))}; "
            f"w is supported on UAV(s) {support} (the root SCC); Xi^m is 14x14, so '1_n' cannot be its limit")


# --------------------------------------------------------------------------------------------------
# Report


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _holds(value: bool | None) -> str:
    return {True: "yes", False: "**no**", None: "not evaluated"}[value]


VEHICLE_CLAIMS = ("C6", "C7", "C8", "C9", "C10", "C11", "C15")
"""Claims evaluated a second time on flights of a third-party vehicle model (saved runs under
``<results>/vehicle/``, written by ``make vehicle``)."""

VEHICLE_RESULTS = "vehicle"
"""Sub-directory of the results root holding the third-party vehicle runs (hexagon, letters, ...)."""


def render_vehicle_table(results: Iterable[ClaimResult]) -> str:
    """Markdown section: the flight claims on RotorPy's Crazyflie (a vehicle model this toolkit did not write)."""
    lines = ["", "## The same claims on a third-party vehicle model (RotorPy Crazyflie, simulated)", "",
             "The hexagon and letters flights of `configs/vehicle/` (`make vehicle`): RotorPy 3's Crazyflie with "
             "motor dynamics, aerodynamics and its own attitude loop as the plant, the NMPC with a model identified "
             "from it (`repro steptest`, `repro identify`), dead-time compensation and an input-rate weight. "
             "Measured on the plant's positions.", ""]
    results = list(results)
    if all(r.holds is None for r in results):
        lines += ["Not evaluated here: there are no saved vehicle runs. Run `make vehicle` (minutes of CPU: RotorPy "
                  "steps at 0.01 s), then `make figures` again.", ""]
    lines += ["| claim | where | paper says | code gives | holds |", "|---|---|---|---|---|"]
    lines += [f"| {r.id} | {_cell(r.where)} | {_cell(r.paper_says)} | {_cell(r.code_gives)} | {_holds(r.holds)} |"
              for r in results]
    return "\n".join(lines) + "\n"


def render_report(results: Iterable[ClaimResult], errata: Iterable[ErratumResult]) -> str:
    """Markdown: the claims table (claim / where / paper says / code gives / holds), then the errata table."""
    results, errata = list(results), list(errata)
    n_eval = sum(r.holds is not None for r in results)
    n_false = sum(r.holds is False for r in results)
    lines = [
        "# Paper check: what the paper says and what the code gives",
        "",
        f"{len(results)} claims (docs/claims.md), {n_eval} evaluated: {sum(r.holds is True for r in results)} hold, "
        f"{n_false} {'does' if n_false == 1 else 'do'} not. \"holds = **no**\" on C17 is the expected "
        "outcome: the paper's law as printed is wrong (erratum E5).",
        "",
        "| claim | where | paper says | code gives | holds |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {r.id} | {_cell(r.where)} | {_cell(r.paper_says)} | {_cell(r.code_gives)} | {_holds(r.holds)} |"
        for r in results
    ]
    lines += ["", "## Errata (docs/errata.md)", "",
              "| erratum | where | severity | correction | numeric demonstration |", "|---|---|---|---|---|"]
    lines += [f"| {e.id} | {_cell(e.where)} | {_cell(e.severity)} | {_cell(e.correction)} | "
              f"{_cell(e.demonstration) if e.demonstration else 'text only'} |" for e in errata]
    return "\n".join(lines) + "\n"
