"""One test per evaluated paper claim (docs/claims.md): "paper says X, code gives Y".

Each test asserts on the evaluator's result from :mod:`repro.experiments.claims`; where the paper is wrong
(C17, erratum E5) it asserts that the code demonstrates what docs/errata.md says instead.
"""

from pathlib import Path

import pytest

from repro.errors import ConfigError
from repro.experiments import claims, claims_report, errata

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ctx():
    return claims.ClaimContext(config_root=ROOT / "configs", claims_path=ROOT / "paper_check" / "claims.toml")


def _one(ctx, claim_id):
    (result,) = claims.evaluate([claim_id], ctx)
    assert result.id == claim_id
    return result


@pytest.mark.claim("C1", where="Theorem 3.1, proof")
def test_c1_xi_stochastic_with_positive_diagonal(ctx):
    r = _one(ctx, "C1")
    assert r.holds is True
    for name in claims.PAPER_FORMATIONS:
        assert r.details[name]["gamma_bound_ok"]  # the premise: gamma = 2 >= sqrt(Delta) for Delta <= 3


@pytest.mark.claim("C2", where="Theorem 3.1 proof via Lemmas 3.2-3.3")
def test_c2_simple_unit_eigenvalue_and_power_limit(ctx):
    r = _one(ctx, "C2")
    assert r.holds is True
    for name in claims.PAPER_FORMATIONS:
        assert r.details[name]["w_off_root_scc"] < 1e-12  # E11: w lives on the root SCC only


@pytest.mark.claim("C3", where="Lemma 3.1")
def test_c3_lemma_3_1_both_ways(ctx):
    r = _one(ctx, "C3")
    assert r.holds is True
    assert 0 < r.details["with_tree"] < r.details["random_graphs"]  # both directions were exercised


@pytest.mark.claim("C4", where="Theorem 3.1")
def test_c4_ideal_reference_reaches_the_formation(ctx):
    r = _one(ctx, "C4")
    assert r.holds is True


@pytest.mark.claim("C5", where="Assumption 3.1")
def test_c5_no_spanning_tree_no_formation(ctx):
    r = _one(ctx, "C5")
    assert r.holds is True


@pytest.mark.claim("C17", where="eq. 4 (formation law), erratum E5, docs/errata.md#e5")
def test_c17_printed_law_flies_the_mirrored_formation(ctx):
    r = _one(ctx, "C17")
    assert r.holds is False  # the paper's printed sign is wrong
    tol = ctx.spec("C17").tolerance
    for name in ("hexagon", "M"):
        d = r.details[name]
        assert d["printed_vs_minus_delta"] < tol  # z_i - z_j -> -delta*_ij
        assert d["corrected_vs_delta"] < tol  # the corrected law reaches delta*_ij
        assert d["eps_f_printed"] == pytest.approx(d["eps_f_expected"], rel=1e-6)
    assert r.details["hexagon"]["eps_f_expected"] == pytest.approx(36.0, abs=1e-5)  # docs/model.md#law
    assert r.details["M"]["eps_f_expected"] == pytest.approx(68.36, abs=5e-3)  # docs/errata.md prints 2 decimals


@pytest.mark.claim("C18", where="Theorem 3.1 (condition sqrt(Delta) <= gamma < 1/h), docs/spectral.md#converse")
def test_c18_condition_sufficient_not_necessary(ctx):
    r = _one(ctx, "C18")
    assert r.holds is True
    assert all(r.details["below_bound_converging"].values())
    expected = {"hexagon": 0.394, "M": 0.050, "A": 0.100, "S": 0.050}  # docs/spectral.md#converse table, 3 decimals
    for name, value in expected.items():
        assert round(r.details["gamma_min"][name], 3) == pytest.approx(value, abs=1e-12)


def test_report_lists_every_claim_and_the_errata(ctx):
    results = claims.evaluate(ctx=ctx)
    assert [r.id for r in results] == [f"C{k}" for k in range(1, 21)]
    pending = [r for r in results if r.holds is None]
    assert all(r.code_gives.startswith("not evaluated yet (needs") for r in pending)
    demos = errata.evaluate_errata(ctx)
    e5 = next(e for e in demos if e.id == "E5")
    assert "eps_f = 36.000" in e5.demonstration
    text = claims_report.render_report(results, demos)
    assert text.count("\n| C") == 20
    assert "| E5 |" in text and "text only" in text


def test_claims_table_is_validated(tmp_path):
    bad = tmp_path / "claims.toml"
    bad.write_text('[[claim]]\nid = "C1"\nwhere = "x"\nstatement = "y"\nunit = "m"\n')
    with pytest.raises(ConfigError, match="claim\\[0\\]: unknown key 'unit'; allowed: id, needs"):
        claims.load_claims(bad)
    bad.write_text('[[claim]]\nid = "C1"\nwhere = "x"\nstatement = "y"\n' * 2)
    with pytest.raises(ConfigError, match=r"claim\[1\]\.id: expected each claim id once, got 'C1'"):
        claims.load_claims(bad)
    with pytest.raises(ConfigError, match="not found"):
        claims.load_claims(tmp_path / "missing.toml")


def test_unknown_id_and_missing_configs_are_explicit_errors(ctx, tmp_path):
    with pytest.raises(ConfigError, match="unknown ids"):
        claims.evaluate(["C99"], ctx)
    empty = claims.ClaimContext(config_root=tmp_path, claims_path=ctx.claims_path)
    with pytest.raises(ConfigError, match="needs phase 'hexagon' of scenario 'hexagon'"):
        claims.evaluate(["C1"], empty)
