"""The slow tier (``make test-all``): the full-length paper runs of ``configs/figures.toml`` must reproduce the
paper's simulation claims C6-C11 and C15, and their summary numbers must match the stored ones.

Each claim is asserted twice: through the claim evaluator (what ``paper_check/REPORT.md`` prints) and
from the saved arrays with the paper's thresholds computed here from scratch (pair distances by scipy's
``pdist``, cylinder distances, formation and tracking errors by hand), so a wrong evaluator cannot hide a
regression of the closed loop.

The runs take about two minutes on one core. ``REPRO_RESULTS=DIR`` reuses (and completes) the runs of
``make figures`` in DIR instead of simulating them into a temporary directory.
"""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from repro.experiments import claims
from repro.io import results

pytestmark = pytest.mark.slow

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PAPER_RUNS = ("hexagon", "letters")
MEANT_TO_COLLIDE = ("letters_first", "crossing_first")
"""The runs flown with the paper's own first-collision check where it collides (C6's ablation, C12)."""
OVER_V_MAX = ("hardware",)
"""Runs known to exceed v_max: the hardware-like run passes the pole at up to 0.72 m/s against v_max = 0.5 (UAV 5,
t = 10.25-13.95 s, 16 samples; the speed constraint's slack is used while avoiding). C11 is claimed for the paper
runs only; this run's max_speed is held by the regression store, and the test below fails when it is fixed."""


def _regression_module():
    spec = importlib.util.spec_from_file_location("paper_check_regression", HERE / "regression.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


regression = _regression_module()


@pytest.fixture(scope="module")
def run_dirs(tmp_path_factory) -> dict[str, Path]:
    root = Path(os.environ["REPRO_RESULTS"]) if os.environ.get("REPRO_RESULTS") else tmp_path_factory.mktemp("paper")
    return regression.simulate_runs(root)


@pytest.fixture(scope="module")
def ctx(run_dirs) -> claims.ClaimContext:
    (root,) = {d.parent for d in run_dirs.values()}
    return claims.ClaimContext(config_root=ROOT / "configs", claims_path=HERE / "claims.toml", results_root=root)


ALL_RUNS = tuple(regression.manifest_runs())


@pytest.fixture(scope="module")
def runs(run_dirs):
    """name -> (Scenario from the run's own meta.json, SimResult), every run of configs/figures.toml."""
    from repro.io.config import scenario_from_dict

    out = {}
    for name in ALL_RUNS:
        res, meta = results.load_run(run_dirs[name])
        out[name] = (scenario_from_dict(meta["config"], source=name), res)
    return out


@pytest.mark.parametrize("cid", ["C6", "C7", "C8", "C9", "C10", "C11", "C15"])
def test_the_claim_holds_on_the_full_length_runs(ctx, cid):
    (r,) = claims.evaluate([cid], ctx)
    assert r.holds is True, f"{cid}: {r.code_gives}"


def _end_errors(s, res, k):
    """(eps_f / |E|, max pair offset error, max eps_v, max ||p - z||, max ||v - z_v||) at sample k, by hand."""
    ph = s.phases[int(res.phase[k])]
    off = ph.offsets_array()
    p, v = res.x[k, :, :3], res.x[k, :, 3:6]
    eps_f = sum(np.linalg.norm(p[d - 1] - p[src - 1] - (off[d - 1] - off[src - 1])) for src, d in ph.edges)
    n = s.n_agents
    pair = max(np.linalg.norm(p[i] - p[j] - (off[i] - off[j])) for i in range(n) for j in range(n))
    eps_v = np.linalg.norm(v - np.asarray(s.scenario.v_star), axis=1).max()
    track_p = np.linalg.norm(p - res.z[k], axis=1).max()
    track_v = np.linalg.norm(v - res.z_v[k], axis=1).max()
    return eps_f / len(ph.edges), pair, eps_v, track_p, track_v


def test_every_run_is_checked():
    assert set(MEANT_TO_COLLIDE) < set(ALL_RUNS) and set(PAPER_RUNS) < set(ALL_RUNS)


@pytest.mark.parametrize("name", ALL_RUNS)
def test_safety_and_constraints_from_the_arrays(runs, name):
    s, res = runs[name]
    p = res.x[..., :3]
    theta = np.asarray(s.nmpc.theta, float)
    d_ij = min(pdist(pk / theta).min() for pk in p)
    if name in MEANT_TO_COLLIDE:  # the paper's check misses a collision here (C6, C12): it must still show
        assert d_ij < 1.0
    else:
        assert d_ij > 1.0  # C6: every pair, every sample
    obs = np.asarray(s.scenario.obstacles, float).reshape(-1, 3)
    if obs.size:
        d_im = np.linalg.norm(p[:, :, None, :2] - obs[None, None, :, :2], axis=-1) - (obs[:, 2] + s.scenario.r_uav)
        assert d_im.min() > 0.0  # C7: outside every cylinder inflated by the UAV radius
    assert not res.failed.any()  # C16
    prm = s.model.params()
    assert (res.u >= np.asarray(prm.u_min)).all() and (res.u <= np.asarray(prm.u_max)).all()  # C11: inputs exact
    speed = float(np.linalg.norm(res.x[..., 3:6], axis=-1).max())
    over = speed > s.scenario.v_max + 1e-3  # C11's speed tolerance
    assert over == (name in OVER_V_MAX), f"{name}: max ||v|| {speed:.4f} against v_max {s.scenario.v_max}"
    assert (p >= np.asarray(s.scenario.p_min)).all() and (p <= np.asarray(s.scenario.p_max)).all()


@pytest.mark.parametrize("name", ALL_RUNS)
def test_convergence_from_the_arrays(runs, name):
    s, res = runs[name]
    eps_f, pair, eps_v, track_p, track_v = _end_errors(s, res, -1)
    assert eps_f < 0.05  # C8 at T_end [m per edge]
    assert pair < 0.1  # C10 [m]
    assert eps_v < 0.05  # C9 [m/s]
    assert track_p < 0.05 and track_v < 0.05  # C15 [m], [m/s]
    if len(s.phases) > 1:  # C8 per phase: the last sample before each switch, looser (the phases are short)
        for ph in s.phases[1:]:
            k = int(np.searchsorted(res.t, ph.t_start - 1e-9)) - 1
            assert _end_errors(s, res, k)[0] < 0.15, ph.name


def test_summary_numbers_match_the_stored_ones(run_dirs):
    stored = json.loads(regression.EXPECTED.read_text(encoding="utf-8"))["runs"]
    moved = regression.compare(stored, regression.summary_numbers(run_dirs))
    assert not moved, "; ".join(moved)
