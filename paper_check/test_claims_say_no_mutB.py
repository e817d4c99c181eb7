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
