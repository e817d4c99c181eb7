"""Claims C6-C16 and C20 evaluated on saved runs (the evaluators of :mod:`repro.experiments.claims_sim`).

The default test run cannot afford the 90 s letters flight, so these tests save *short* runs of the
real scenarios (same configs, `sim.duration` shortened) under the run names the evaluators read and
check that each verdict is computed from those arrays: the numbers quoted equal the metrics
recomputed here, and a run built to break a claim makes it fail. The full-length verdicts are in
paper_check/REPORT.md, written by `make figures`.
"""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from repro.core import analysis
from repro.experiments import claims
from repro.io import results
from repro.io.config import load_scenario
from repro.sim.simulate import simulate
from repro.solvers.osqp_backend import make_backend

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "configs" / "scenarios"
SHORT = {  # run name -> (config, overrides): 1.5 s of each scenario the evaluators read
    "hexagon": ("hexagon.toml", {}),
    "letters": ("letters.toml", {}),
    "crossing_first": ("crossing.toml", {"nmpc.reciprocal_mode": "first"}),
    "crossing_all": ("crossing.toml", {"nmpc.reciprocal_mode": "all"}),
}


def _short(config, overrides, duration=1.5):
    over = {"sim.duration": duration, "scenario.snapshot_times": [0.0], **overrides}
    return load_scenario(SCEN / config, overrides=over)


@pytest.fixture(scope="module")
def ctx(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    for name, (config, over) in SHORT.items():
        s = _short(config, over)
        res = simulate(s, make_backend)
        results.save_run(root / name, res, s, summary=analysis.summarize(s, res))
    return claims.ClaimContext(config_root=ROOT / "configs", claims_path=ROOT / "paper_check" / "claims.toml",
                               results_root=root)


def _one(ctx, cid):
    (r,) = claims.evaluate([cid], ctx)
    return r


def _min_scaled_pair_distance(x, theta) -> float:
    """min over samples and pairs i < j of ||Theta^-1 (p_i - p_j)||, by scipy's pdist (not repro.core.metrics)."""
    p = np.asarray(x)[..., :3] / np.asarray(theta, float)
    return min(pdist(pk).min() for pk in p)


def test_c6_quotes_the_minimum_pair_distance_of_the_saved_runs(ctx):
    r = _one(ctx, "C6")
    for name in ("hexagon", "letters"):
        res, _ = results.load_run(Path(ctx.results_root) / name)
        s = _short(*SHORT[name])
        assert f"{name}: min d_ij = {_min_scaled_pair_distance(res.x, s.nmpc.theta):.3f}" in r.code_gives
    assert r.holds is True  # the start-up transient keeps d_ij >= 1.246 (docs/scenarios.md#ideal-tracking)


@pytest.mark.claim("C11", where="eqs. 15-17")
def test_c11_inputs_box_and_speed_hold_on_the_short_runs(ctx):
    r = _one(ctx, "C11")
    assert r.holds is True
    assert "inputs outside box by 0," in r.code_gives


@pytest.mark.claim("C12", where="contribution 2, eq. 14")
def test_c12_counts_constraints_per_qp_from_the_runs(ctx):
    r = _one(ctx, "C12")
    for name in ("crossing_first", "crossing_all"):
        res, _ = results.load_run(Path(ctx.results_root) / name)
        assert r.details[name]["mean"] == pytest.approx(res.n_reciprocal.mean(), abs=0)
    # "first" keeps at most one stage per neighbour, "all" every flagged one: never more constraints
    assert r.details["crossing_first"]["mean"] <= r.details["crossing_all"]["mean"]


@pytest.mark.claim("C16", where="Section III-D")
def test_c16_counts_failed_solves(ctx):
    r = _one(ctx, "C16")
    assert r.holds is True and "0 failed of" in r.code_gives


def test_convergence_claims_fail_on_runs_that_have_not_converged(ctx):
    # 1.5 s is far too short for the formation to settle (tau = 3.7 s): C8-C10 and C15 must say "no"
    for cid in ("C8", "C9", "C10", "C15"):
        r = _one(ctx, cid)
        assert r.holds is False, (cid, r.code_gives)


def test_c7_fails_when_a_run_enters_a_cylinder(ctx, tmp_path):
    # copy the hexagon run and move UAV 1 into a cylinder at one sample: the verdict must flip
    import shutil

    for name in SHORT:
        shutil.copytree(Path(ctx.results_root) / name, tmp_path / name)
    res, meta = results.load_run(tmp_path / "hexagon")
    s = _short(*SHORT["hexagon"])
    cyl = s.obstacles_array()[0]
    res.x[-1, 0, :2] = cyl[:2]
    results.save_run(tmp_path / "hexagon", res, s)
    bad = claims.ClaimContext(config_root=ROOT / "configs", claims_path=ROOT / "paper_check" / "claims.toml",
                              results_root=tmp_path)
    r = _one(bad, "C7")
    assert r.holds is False and "hexagon: min d_im = -" in r.code_gives


def test_missing_runs_are_reported_not_simulated(tmp_path):
    empty = claims.ClaimContext(config_root=ROOT / "configs", claims_path=ROOT / "paper_check" / "claims.toml",
                                results_root=tmp_path)
    r = _one(empty, "C6")
    assert r.holds is None and r.code_gives.startswith("not evaluated yet (needs")
    assert not any(tmp_path.iterdir())


@pytest.mark.claim("C20", where="Section III-C")
def test_c20_flatness_at_cruise():
    r = claims.evaluate(["C20"], claims.ClaimContext(config_root=ROOT / "configs",
                                                     claims_path=ROOT / "paper_check" / "claims.toml"))[0]
    assert r.holds is True and "theta_r = 0.010193" in r.code_gives  # docs/model.md#flatness's cruise value, computed
