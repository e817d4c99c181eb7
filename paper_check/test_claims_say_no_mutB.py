"""The theory claims (C1-C5, C17, C18) and the replay claim C19 say "no" where they must: cases for the mutants
that the tests of paper_check/test_claims_say_no.py leave alive (docs/mutation.md).

C5 builds its own two graphs without a spanning tree (docs/spectral.md#cases: 1->2->3 with 4->5, and the hexagon
without its spokes); their final pair errors are known by hand: each source component keeps the gap its start
gives (the consensus of a component is the mean of its (p_i - delta_i) over its nodes, here one node or a cycle of
equal weights), so the tests pin those numbers and then break one case at a time.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from repro.experiments import claims, claims_theory

ROOT = Path(__file__).resolve().parents[1]
CLAIMS_TOML = ROOT / "paper_check" / "claims.toml"


def _one(ctx, cid):  # as in test_claims_say_no.py (not importable under --import-mode=importlib)
    (r,) = claims.evaluate([cid], ctx)
    assert isinstance(r.paper_says, str) and r.paper_says and isinstance(r.code_gives, str) and r.code_gives, r.id
    return r

CHAIN = "1>2>3 + 4>5"
NO_SPOKES = "hexagon without spokes"


class _FixedDraw:
    """A stand-in generator: ``normal(loc, scale, size)`` is ``loc + scale * x`` for a fixed ``x``."""

    def __init__(self, x):
        self.x = np.asarray(x, float)

    def normal(self, loc, scale, size):
        assert tuple(size) == self.x.shape
        return loc + scale * self.x


@dataclasses.dataclass(frozen=True)
class _Streams(claims.ClaimContext):
    """A context that records the stream each evaluator asks for; ``draws`` fixes a stream's normal draws."""

    draws: dict = dataclasses.field(default_factory=dict)
    asked: list = dataclasses.field(default_factory=list)

    def rng(self, stream):
        self.asked.append(stream)
        if stream in self.draws:
            return _FixedDraw(self.draws[stream])
        return super().rng(stream)


@pytest.fixture(scope="module")
def paper_cases():
    ctx = claims.ClaimContext(config_root=ROOT / "configs", claims_path=CLAIMS_TOML)
    return {name: ctx.case(name) for name in claims.PAPER_FORMATIONS}


def _ctx(paper_cases, draws=None, **replace) -> _Streams:
    cases = dict(paper_cases)
    for name, fields in replace.items():
        cases[name] = dataclasses.replace(cases[name], **fields)
    return _Streams(config_root=ROOT / "configs", claims_path=CLAIMS_TOML, cases=cases, draws=draws or {})


# --------------------------------------------------------------------------------------------------
# C5


# UAV 4 (the hexagon's centre, alone without its spokes) is drawn 0.3 m along x and 0.4 m along y off its start;
# the ring's draws are zero
_P = np.zeros((7, 3))
_P[3] = (0.3, 0.4, 0.0)


def test_c5_the_final_errors_are_the_gaps_between_the_source_components(paper_cases):
    # chain: the sources 1 and 4 keep p_1 - p_4 = (0, 4.5, 0) [start 1.5 (2 - k) along y] against
    # delta_1 - delta_4 = (-4.5, 0, 0) [offsets 1.5 k along x]: gap ||(4.5, 4.5, 0)|| = 4.5 sqrt 2.
    # hexagon without spokes, UAV 4 started 0.6 m along x off its slot: the ring's consensus is its start's
    # (symmetric, the slot's centre), UAV 4's is its own: gap ||(0.6 + 0.3, 0.4, 0)||
    hexagon = paper_cases["hexagon"]
    p0 = hexagon.p0.copy()
    p0[3, 0] += 0.6
    ctx = _ctx(paper_cases, draws={5: _P}, hexagon={"p0": p0})
    r = _one(ctx, "C5")
    assert r.holds is True
    assert ctx.asked == [5]  # C5's own stream (ClaimContext.rng: stream = claim number)
    assert set(r.details) == {CHAIN, NO_SPOKES}
    for name in (CHAIN, NO_SPOKES):
        assert r.details[name]["eig1_multiplicity"] == 2  # two source components each (docs/spectral.md#cases)
        assert r.details[name]["converges"] is False
    assert r.details[CHAIN]["final_pair_error"] == pytest.approx(4.5 * math.sqrt(2.0), abs=1e-3)
    assert r.details[NO_SPOKES]["final_pair_error"] == pytest.approx(math.hypot(0.9, 0.4), abs=1e-2)
    assert "{1}, {4}" in r.details[CHAIN]["problem"]  # the source components of 1->2->3, 4->5


def test_c5_the_unperturbed_hexagon_has_no_gap_so_the_start_must_be_perturbed(paper_cases):
    # from the symmetric start line the ring's consensus and UAV 4 coincide (final error ~0: C5 would say no);
    # the evaluator's perturbation is what opens the gap
    ctx = _ctx(paper_cases, draws={5: np.zeros((7, 3))})
    r = _one(ctx, "C5")
    assert r.details[NO_SPOKES]["final_pair_error"] < 1e-2
    assert r.holds is False


def _by_n(case_name: str) -> int:
    return {CHAIN: 5, NO_SPOKES: 7}[case_name]


@pytest.mark.parametrize("target", [CHAIN, NO_SPOKES])
def test_c5_a_case_in_formation_at_the_end_breaks_it(paper_cases, monkeypatch, target):
    """The reference run of one case reaches the formation at its last sample (only there): C5 must say no."""
    run = claims_theory.reference_run

    def reached(case, *a, **k):
        z, z_v = run(case, *a, **k)
        if case.name == target:
            z = z.copy()
            z[-1] = case.offsets + z[-1].mean(axis=0)  # exactly in formation
        return z, z_v

    monkeypatch.setattr(claims_theory, "reference_run", reached)
    r = _one(_ctx(paper_cases), "C5")
    assert r.details[target]["final_pair_error"] < 1e-9
    assert r.holds is False


@pytest.mark.parametrize("target", [CHAIN, NO_SPOKES])
@pytest.mark.parametrize("field, value", [("eig1_alg_multiplicity", 1), ("converges", True)])
def test_c5_each_premise_of_one_case_is_judged(paper_cases, monkeypatch, target, field, value):
    # without a spanning tree, mult(1) >= 2 and no convergence hold by the theorem: the evaluator is handed a
    # wrong analysis of one case and must notice it
    check = claims_theory.theory.check

    def wrong(graph, *a, **k):
        r = check(graph, *a, **k)
        return dataclasses.replace(r, **{field: value}) if graph.n == _by_n(target) else r

    monkeypatch.setattr(claims_theory.theory, "check", wrong)
    assert _one(_ctx(paper_cases), "C5").holds is False


@pytest.mark.parametrize("target", [CHAIN, NO_SPOKES])
@pytest.mark.parametrize("factor, holds", [(1.0, False), (0.999, False), (1.001, True)])
def test_c5_a_final_error_at_the_tolerance_is_not_enough(paper_cases, monkeypatch, target, factor, holds):
    """"The final pair error stays > 0.1 m" (docs/claims.md): exactly 0.1 m at the end is a formation reached."""
    tol = claims.ClaimContext(claims_path=CLAIMS_TOML).spec("C5").tolerance
    errors = claims_theory.pair_errors

    def at(z, offsets, sign=1.0):
        e = errors(z, offsets, sign)
        if len(offsets) == _by_n(target):
            e = e.copy()
            e[-1] = factor * tol
        return e

    monkeypatch.setattr(claims_theory, "pair_errors", at)
    assert _one(_ctx(paper_cases), "C5").holds is holds


# --------------------------------------------------------------------------------------------------
# The streams: each claim draws from its own (ClaimContext.rng: stream = claim number)


def test_each_random_claim_draws_from_its_own_stream(paper_cases):
    ctx = _ctx(paper_cases)
    for cid, stream in (("C3", 3), ("C4", 4), ("C18", 18)):
        ctx.asked.clear()
        assert _one(ctx, cid).holds is True
        assert ctx.asked == [stream], cid


# --------------------------------------------------------------------------------------------------
# C2


def test_c2_the_limit_is_the_4000th_power_it_quotes(paper_cases, monkeypatch):
    limit, powers = claims_theory.convergence.xi_limit_error, []

    def spy(*a, **k):
        powers.append(k.get("m"))
        return limit(*a, **k)

    monkeypatch.setattr(claims_theory.convergence, "xi_limit_error", spy)
    r = _one(_ctx(paper_cases), "C2")
    assert r.holds is True and "||Xi^4000 - 1w^T||" in r.code_gives  # docs/claims.md: ||Xi^4000 - 1w^T|| < 1e-8
    assert powers == [4000] * len(claims.PAPER_FORMATIONS)


@pytest.mark.parametrize("field, value", [("eig1_alg_multiplicity", 2), ("others_inside_unit_circle", False)])
def test_c2_each_spectral_property_is_judged(paper_cases, monkeypatch, field, value):
    check = claims_theory.theory.check
    monkeypatch.setattr(claims_theory.theory, "check",
                        lambda *a, **k: dataclasses.replace(check(*a, **k), **{field: value}))
    assert _one(_ctx(paper_cases), "C2").holds is False


@pytest.mark.parametrize("factor, holds", [(1.0, False), (0.999, True)])
def test_c2_a_limit_error_of_exactly_the_tolerance_fails(paper_cases, monkeypatch, factor, holds):
    tol = claims.ClaimContext(claims_path=CLAIMS_TOML).spec("C2").tolerance
    monkeypatch.setattr(claims_theory.convergence, "xi_limit_error", lambda *a, **k: factor * tol)
    assert _one(_ctx(paper_cases), "C2").holds is holds


def test_c2_on_a_strongly_connected_graph_w_lives_everywhere(paper_cases):
    # the hexagon with an edge 1 -> 4 back to the centre: strongly connected, every node is a root, w has no
    # entry off the root set
    from repro.core.topology import Digraph

    hexagon = paper_cases["hexagon"]
    strong = Digraph.from_edges(7, list(hexagon.graph.edges) + [(1, 4)])
    r = _one(_ctx(paper_cases, hexagon={"graph": strong}), "C2")
    assert r.holds is True
    assert r.details["hexagon"]["roots"] == list(range(1, 8))
    assert r.details["hexagon"]["w_off_root_scc"] == 0.0


def test_c2_names_the_roots_of_the_paper_formations(paper_cases):
    r = _one(_ctx(paper_cases), "C2")
    # docs/spectral.md#cases: hexagon root 4, M, A and S root 5 (1-based)
    assert {name: r.details[name]["roots"] for name in claims.PAPER_FORMATIONS} == {
        "hexagon": [4], "M": [5], "A": [5], "S": [5]}


# --------------------------------------------------------------------------------------------------
# C3


def test_c3_draws_its_gains_in_the_admissible_range(paper_cases, monkeypatch):
    xi_graph, seen = claims_theory.theory.xi_graph, []

    def spy(g, gamma, h):
        if hasattr(g, "max_in_degree"):  # the random digraphs (theory.check passes the paper's as arrays)
            seen.append((g.max_in_degree, gamma, h))
        return xi_graph(g, gamma, h)

    monkeypatch.setattr(claims_theory.theory, "xi_graph", spy)
    r = _one(_ctx(paper_cases), "C3")
    assert r.holds is True
    random = seen[: r.details["random_graphs"]]
    assert len(random) == r.details["random_graphs"] == 300
    h = paper_cases["hexagon"].h
    assert all(math.sqrt(d) <= gamma < 1.0 / h for d, gamma, hh in random if hh == h)
    assert all(hh == h for _, _, hh in random)
    assert min(g for _, g, _ in random) < 2.0 and max(g for _, g, _ in random) > 15.0  # the range is spanned


def _graphs_with_trees(which):
    """A random_digraph stand-in: graph k (0-based) has a spanning tree (a chain) iff which(k), else no edge."""
    from repro.core.topology import Digraph

    count = [0]

    def draw(rng, n, density, weighted=False):
        k = count[0]
        count[0] += 1
        rng.random((n, n))  # keep the stream moving as the real one does
        edges = [(i, i + 1) for i in range(1, n)] if which(k) else []
        return Digraph.from_edges(n, edges)

    return draw


@pytest.mark.parametrize("which, holds", [(lambda k: False, False), (lambda k: True, False),
                                          (lambda k: k == 7, True), (lambda k: k != 7, True)])
def test_c3_both_directions_must_be_exercised(paper_cases, monkeypatch, which, holds):
    """Lemma 3.1 is an equivalence: a sample without a graph that has a tree (or without one that has none) does
    not test it; one of each is enough."""
    monkeypatch.setattr(claims_theory, "random_digraph", _graphs_with_trees(which))
    r = _one(_ctx(paper_cases), "C3")
    assert r.details["agreements"] == 300  # the lemma holds on each graph drawn
    assert r.holds is holds


# --------------------------------------------------------------------------------------------------
# C4


def _c4_perturbed(monkeypatch, edit):
    run = claims_theory.reference_run

    def perturbed(case, *a, **k):
        z, z_v = run(case, *a, **k)
        z, z_v = z.copy(), z_v.copy()
        edit(case, z, z_v)
        return z, z_v

    monkeypatch.setattr(claims_theory, "reference_run", perturbed)


def test_c4_a_velocity_error_of_exactly_the_tolerance_fails(paper_cases, monkeypatch):
    tol = claims.ClaimContext(claims_path=CLAIMS_TOML).spec("C4").tolerance
    assert all(c.v_star[1] == 0.0 for c in paper_cases.values())  # along y, v* + tol - v* is tol exactly

    def edit(case, z, z_v):
        z_v[-1] = case.v_star
        z_v[-1, 0, 1] = case.v_star[1] + tol

    _c4_perturbed(monkeypatch, edit)
    r = _one(_ctx(paper_cases), "C4")
    assert r.details["hexagon"]["velocity_error"] == tol
    assert r.holds is False


def test_c4_a_pair_error_of_exactly_the_tolerance_fails(paper_cases, monkeypatch):
    tol = claims.ClaimContext(claims_path=CLAIMS_TOML).spec("C4").tolerance
    errors = claims_theory.pair_errors

    def at(z, offsets, sign=1.0):
        e = errors(z, offsets, sign).copy()
        e[-1] = tol
        return e

    monkeypatch.setattr(claims_theory, "pair_errors", at)
    assert _one(_ctx(paper_cases), "C4").holds is False


def test_c4_a_config_start_rate_of_exactly_slem_plus_the_slack_holds(paper_cases, monkeypatch):
    rate, calls = claims_theory._decay_rate, []
    slems = {len(c.offsets) * 100 + c.graph.max_in_degree: claims_theory.theory.check(c.graph, c.gamma, c.h).slem
             for c in paper_cases.values()}
    assert len(set(slems.values())) == 1  # docs/spectral.md: SLEM 0.98660 on every scenario topology
    slem = next(iter(slems.values()))

    def at_slack(err):
        calls.append(1)
        return slem + 1e-3 if len(calls) % 2 == 1 else rate(err)  # the first call per formation: config start

    monkeypatch.setattr(claims_theory, "_decay_rate", at_slack)
    assert _one(_ctx(paper_cases), "C4").holds is True


def test_c4_reports_the_last_samples_pair_error(paper_cases, monkeypatch):
    def edit(case, z, z_v):
        z[-1, 0, 2] += 2e-6  # UAV 1 2 um above its slot at the end only

    _c4_perturbed(monkeypatch, edit)
    r = _one(_ctx(paper_cases), "C4")
    assert r.holds is False
    for name in claims.PAPER_FORMATIONS:
        assert r.details[name]["pair_error"] == pytest.approx(2e-6, rel=0.05)


# --------------------------------------------------------------------------------------------------
# C19: the replay's result as the claim row gives it, a missing log, a log with a gap at 28 s


def _log_copy(tmp_path, edit=None) -> tuple[claims.ClaimContext, Path]:
    """A copy of the configs and of the shipped log under tmp_path/repo, each data row through ``edit(t, cells)``."""
    import shutil

    root = tmp_path / "repo"
    shutil.copytree(ROOT / "configs", root / "configs")
    (root / "data").mkdir()
    log = root / "data" / "simulated_hardware_tracker.csv"
    src = (ROOT / "data" / "simulated_hardware_tracker.csv").read_text().splitlines()
    rate, out = float(src[1]), src[:5]
    for line in src[5:]:
        cells = line.split(",")
        if edit is not None and cells and cells[0].isdigit():
            edit((int(cells[0]) - 1) / rate, cells)
        out.append(",".join(cells))
    log.write_text("\n".join(out) + "\n")
    return claims.ClaimContext(config_root=root / "configs", claims_path=CLAIMS_TOML), log


def _c19(ctx):
    """C19's row, its id, place, statement and 'paper says' those of claims.toml."""
    spec = ctx.spec("C19")
    r = _one(ctx, "C19")
    assert (r.id, r.where, r.statement) == (spec.id, spec.where, spec.statement)
    assert r.paper_says.startswith("by 28 s the 7 UAVs fly the hexagon")
    return r


def test_c19_row_carries_the_replay_result(tmp_path):
    ctx, log = _log_copy(tmp_path)
    r = _c19(ctx)
    assert r.holds is True
    assert r.code_gives.startswith(f"replay of {log.name} (simulated")
    d = r.details
    assert "tolerances" not in d
    assert d["log"] == str(log) and d["config"] == str(ctx.config_root / "replay" / "hardware.toml")
    assert d["simulated"] is True and isinstance(d["alignment"], str) and d["alignment"]
    assert d["evaluated_at_s"] == pytest.approx(28.0, abs=0.5)
    assert d["eps_f_per_edge_m"] < 0.05 and d["max_eps_v_mps"] < 0.02 and d["min_dim_m"] > 0.0 and d["holds"]


def test_c19_without_the_log_is_not_evaluated(tmp_path):
    ctx, log = _log_copy(tmp_path)
    log.unlink()
    r = _c19(ctx)
    assert r.holds is None
    assert r.code_gives.startswith(f"not evaluated: {log} is missing")
    assert r.details == {"log": str(log)}


def test_c19_a_log_without_a_complete_sample_at_28_s_fails(tmp_path):
    def edit(t, cells):
        if 25.0 < t < 31.0:
            cells[5:8] = ["", "", ""]  # cf1 occluded for 6 s around the check time

    ctx, _ = _log_copy(tmp_path, edit)
    r = _c19(ctx)
    assert r.holds is False
    assert r.code_gives.startswith("fails: no complete sample")
    assert r.details["evaluated_at_s"] is None and "tolerances" in r.details


def test_c19_a_log_that_ends_before_28_s_is_not_evaluated(tmp_path):
    """The replay cannot decide C19 on a log that ends before the check time: neither yes nor no (a 10 s flight
    log used to be reported as failing it)."""
    ctx, log = _log_copy(tmp_path)
    lines = log.read_text().splitlines()
    rate = float(lines[1])
    keep = [ln for ln in lines if not (ln.split(",")[0].isdigit() and (int(ln.split(",")[0]) - 1) / rate > 20.0)]
    log.write_text("\n".join(keep) + "\n")  # the log ends 20 s in
    r = _one(ctx, "C19")
    assert r.holds is None and r.code_gives.startswith("not evaluated: the log ends") and "not evaluated: not" \
        not in r.code_gives


# --------------------------------------------------------------------------------------------------
# C18: the documented cases (docs/spectral.md#cases, #converse) and the gains drawn on each side of sqrt(Delta)


def _spy_checks(monkeypatch, replace=None):
    """Record (n, Delta, gamma, h, report) of every theory.check on a Digraph; ``replace(n, gamma, r)`` may alter
    the report."""
    check, seen = claims_theory.theory.check, []

    def spy(g, gamma, h, **k):
        r = check(g, gamma, h, **k)
        if hasattr(g, "max_in_degree"):
            if replace is not None:
                r = replace(g.n, gamma, r)
            seen.append((g.n, g.max_in_degree, gamma, h, r))
        return r

    monkeypatch.setattr(claims_theory.theory, "check", spy)
    return seen


def test_c18_judges_the_documented_cases_and_gains_on_each_side_of_the_bound(paper_cases, monkeypatch):
    seen = _spy_checks(monkeypatch)
    r = _one(_ctx(paper_cases), "C18")
    assert r.holds is True
    h = paper_cases["hexagon"].h
    # docs/spectral.md#cases: Delta = 3 DAG at 1.2, K6 at 2, cycle n = 30 at 0.8 (below sqrt(Delta), converge);
    # the cycle n = 30 at 0.6 diverges (SLEM 1.00153)
    fixed = [(n, d, g) for n, d, g, _, _ in seen[:4]]
    assert fixed == [(4, 3, 1.2), (6, 5, 2.0), (30, 1, 0.8), (30, 1, 0.6)]
    assert all(rep.converges for *_, rep in seen[:3])
    assert r.details["cycle30_slem_at_0_6"] == pytest.approx(1.00153, abs=5e-6)
    # the exact gamma_min of the 30-cycle lies between those of n = 20 and n = 50 (0.712, 0.719), above 0.6
    assert 0.712 <= r.details["cycle30_gamma_min"] <= 0.719
    assert r.details["sqrt_delta"] == pytest.approx(
        {"hexagon": math.sqrt(2), "M": math.sqrt(2), "A": math.sqrt(3), "S": math.sqrt(2)})
    random = seen[4:]
    trials = r.details["trials"]
    assert len(random) == 2 * trials and r.details["sufficient"] == trials
    for (n1, d1, g1, h1, _), (n2, d2, g2, h2, _) in zip(random[::2], random[1::2], strict=True):
        assert (n1, d1, h1) == (n2, d2, h2) and h1 == h
        assert math.sqrt(d1) <= g1 < 1.0 / h  # the theorem's range: must converge
        assert 0.05 <= g2 < math.sqrt(d1)  # below the bound: may or may not
    # every graph with a spanning tree has an edge, so sqrt(Delta) >= 1 and each gets a gain below its bound
    below_conv, below = r.details["random_below_bound"]
    assert below == trials
    assert below_conv == sum(rep.converges for *_, rep in random[1::2])


def test_c18_a_slem_of_exactly_one_is_not_divergence(paper_cases, monkeypatch):
    def marginal(n, gamma, r):
        return dataclasses.replace(r, slem=1.0) if (n, gamma) == (30, 0.6) else r

    _spy_checks(monkeypatch, marginal)
    assert _one(_ctx(paper_cases), "C18").holds is False


@pytest.mark.parametrize("which", ["DAG", "K6", "cycle"])
def test_c18_needs_only_one_case_below_the_bound_that_converges(paper_cases, monkeypatch, which):
    # "not necessary" needs one convergent case with gamma < sqrt(Delta); a (false) analysis leaves only one
    keep = {"DAG": 4, "K6": 6, "cycle": 30}[which]
    fixed = {(4, 1.2), (6, 2.0), (30, 0.8)}

    def only_one(n, gamma, r):
        return dataclasses.replace(r, converges=False) if (n, gamma) in fixed and n != keep else r

    _spy_checks(monkeypatch, only_one)
    assert _one(_ctx(paper_cases), "C18").holds is True

    def none(n, gamma, r):
        return dataclasses.replace(r, converges=False) if (n, gamma) in fixed else r

    _spy_checks(monkeypatch, none)
    assert _one(_ctx(paper_cases), "C18").holds is False


def test_c18_the_cycle_must_diverge(paper_cases, monkeypatch):
    def converging(n, gamma, r):
        return dataclasses.replace(r, converges=True) if (n, gamma) == (30, 0.6) else r

    _spy_checks(monkeypatch, converging)
    assert _one(_ctx(paper_cases), "C18").holds is False


# --------------------------------------------------------------------------------------------------
# The random samples of C3 and C18: a smaller or narrower sample would be weaker evidence for the same verdict


def _spy_draws(monkeypatch):
    draw, seen = claims_theory.random_digraph, []

    def spy(rng, n, density, weighted=False):
        g = draw(rng, n, density, weighted)
        seen.append((n, density, weighted, g.has_spanning_tree))
        return g

    monkeypatch.setattr(claims_theory, "random_digraph", spy)
    return seen


def test_c3_sample_300_digraphs_of_2_to_9_uavs(paper_cases, monkeypatch):
    seen = _spy_draws(monkeypatch)
    r = _one(_ctx(paper_cases), "C3")
    assert r.holds is True and len(seen) == r.details["random_graphs"] == 300
    ns, dens, weighted = [s[0] for s in seen], [s[1] for s in seen], [s[2] for s in seen]
    assert set(ns) == set(range(2, 10))
    assert all(0.1 <= d < 0.6 for d in dens) and min(dens) < 0.11 and max(dens) > 0.59
    assert 0.4 < np.mean(weighted) < 0.6  # half weighted, half unit weights
    assert r.details["with_tree"] == sum(s[3] for s in seen)


def test_c18_sample_300_digraphs_with_a_spanning_tree(paper_cases, monkeypatch):
    seen = _spy_draws(monkeypatch)
    r = _one(_ctx(paper_cases), "C18")
    assert r.holds is True
    first, k = [], 0
    while k < len(seen):  # a first draw, then redraws of the same size at density 0.7 until it has a tree
        first.append(seen[k])
        k += 1
        while not seen[k - 1][3]:
            assert seen[k][0] == first[-1][0] and seen[k][1] == 0.7 and seen[k][2] is False
            k += 1
    assert len(first) == r.details["trials"] == 300
    ns, dens, weighted = [s[0] for s in first], [s[1] for s in first], [s[2] for s in first]
    assert set(ns) == set(range(2, 10))
    assert all(0.15 <= d < 0.7 for d in dens) and min(dens) < 0.16 and max(dens) > 0.69
    assert 0.4 < np.mean(weighted) < 0.6
