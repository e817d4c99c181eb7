"""Run verdicts, blow-up aborts and exit codes of ``repro simulate`` (and the healthy-UAV metrics of fault runs).

Every class is driven through the real loop: any :class:`repro.core.plant.Plant` that returns a bad state,
a gust of 1e6 m/s^2 on the model plant, QPs that cannot be solved, a box violation under --strict.
"""

import functools
import json

import cli_runs
import numpy as np
import pytest

from repro.core import analysis
from repro.core.plant import ModelPlant
from repro.core.verdict import BOX_TOL_M, EXIT_FAILED, EXIT_UNSAFE, verdict
from repro.errors import PlantDiverged, ShapeError
from repro.io.config import load_scenario
from repro.sim.simulate import FAR_OUTSIDE_MIN_M, blow_up, make_plant, simulate
from repro.solvers.osqp_backend import make_backend

SHORT = cli_runs.SHORT


@pytest.fixture(scope="module")
def hexagon():
    return load_scenario(SHORT)


run_cli = functools.partial(cli_runs.run_simulate, duration=1.0)  # (capsys, tmp_path, *argv) -> code, out, err


SAFE = {"collisions_uav": 0, "collisions_obstacle": 0, "failed_solves": 0, "fallback_solves": 3, "solves": 70,
        "slack_steps": 2, "max_slack": 0.01, "box_violation_m": 0.0}


@pytest.mark.parametrize("change, label", [
    ({}, "safe"),
    ({"box_violation_m": BOX_TOL_M / 2}, "safe"),
    ({"collisions_uav": 3, "n_collision_pairs": 1}, "UNSAFE"),
    ({"collisions_obstacle": 1, "n_collision_obstacles": 1}, "UNSAFE"),
    ({"box_violation_m": 2 * BOX_TOL_M}, "UNSAFE"),
    ({"failed_solves": 1}, "UNSAFE"),
    ({"failed_solves": 70}, "FAILED"),
    ({"aborted": True, "abort_reason": "plant blew up"}, "FAILED"),
])
def test_verdict_labels_and_exit_codes(change, label):
    v = verdict(SAFE | change)
    assert v.label == label
    assert v.exit_code(strict=False) == (EXIT_FAILED if label == "FAILED" else 0)
    assert v.exit_code(strict=True) == {"safe": 0, "UNSAFE": EXIT_UNSAFE, "FAILED": EXIT_FAILED}[label]
    assert (v.problems() == []) == (label == "safe")
    assert v.line().startswith(f"verdict: {label}; collisions: ")


def test_the_verdict_reports_every_count_of_the_summary():
    """Each count reaches the line, the problems and the sweep columns as the summary gave it (distinct values,
    so a field read from the wrong key or dropped shows)."""
    summary = {"collisions_uav": 11, "collisions_obstacle": 13, "n_collision_pairs": 2, "n_collision_obstacles": 3,
               "failed_solves": 5, "fallback_solves": 7, "solves": 97, "slack_steps": 17, "max_slack": 0.25,
               "box_violation_m": 0.125, "aborted": False}
    v = verdict(summary)
    assert v.problems() == ["5 failed QPs", "2 colliding UAV pairs (d_ij <= 1)",
                            "3 UAV-cylinder collisions (d_im <= 0)", "box violation 0.125 m"]
    assert v.line() == ("verdict: UNSAFE; collisions: 2 pairs, 3 UAV-cylinder; failed QPs: 5/97; fallback QPs: 7; "
                        "slack: 17 steps (max 0.25); box violation: 0.125 m; aborted: no")
    assert v.columns() == {"verdict": "UNSAFE", "aborted": False, "all_qps_failed": False, "collision_pairs": 2,
                           "collision_obstacles": 3, "box_violation_m": 0.125}
    aborted = verdict(summary | {"aborted": True, "abort_reason": "UAV 2 left the box"})
    assert aborted.line().endswith("aborted: yes (UAV 2 left the box)")
    assert aborted.problems()[0] == "aborted: UAV 2 left the box"
    older = verdict({k: v for k, v in summary.items() if not k.startswith("n_") and k != "aborted"})  # older summaries
    assert (older.collision_pairs, older.collision_obstacles, older.aborted) == (0, 0, False)


def test_a_box_violation_of_exactly_the_tolerance_is_not_judged():
    v = verdict(SAFE | {"box_violation_m": BOX_TOL_M})
    assert v.label == "safe" and v.problems() == []
    assert verdict(SAFE | {"box_violation_m": BOX_TOL_M * (1 + 1e-12)}).problems() == [f"box violation {BOX_TOL_M:.3g} m"]


def test_blow_up_definition():
    lo, hi = [0.0, 0.0, 0.0], [3.0, 4.0, 0.0]  # diagonal 5 m, so "far" is FAR_OUTSIDE_MIN_M
    x = np.zeros((2, 9))
    assert blow_up(x, None, lo, hi) is None
    x[1, 0] = 3.0 + FAR_OUTSIDE_MIN_M * 0.99
    assert blow_up(x, None, lo, hi) is None
    x[1, 0] = 3.0 + FAR_OUTSIDE_MIN_M * 1.01
    assert blow_up(x, None, lo, hi)[0] == 1
    x[1, 0], x[0, 4] = 1.0, np.nan
    i, cause = blow_up(x, None, lo, hi)
    assert i == 0 and "non-finite state" in cause
    u = np.zeros((2, 4))
    u[1, 2] = np.inf
    assert blow_up(np.zeros((2, 9)), u, lo, hi) == (1, blow_up(np.zeros((2, 9)), u, lo, hi)[1])
    assert "non-finite input" in blow_up(np.zeros((2, 9)), u, lo, hi)[1]


class BadPlant:
    """A Plant (the protocol) that wraps the model plant and returns ``bad(x)`` for UAV 5 from step 4 on."""

    def __init__(self, inner, bad):
        self.inner, self.bad, self.k = inner, bad, 0
        self.n_agents, self.h = inner.n_agents, inner.h
        self.closed = False

    def reset(self, x0):
        return self.inner.reset(x0)

    def step(self, u, t):
        x = self.inner.step(u, t).copy()
        self.k += 1
        if self.k >= 4:
            x[4] = self.bad(x[4])
        return x

    def freeze(self, i, x):
        self.inner.freeze(i, x)

    def close(self):
        self.closed = True


@pytest.mark.parametrize("bad, cause", [
    (lambda x: np.full(9, np.nan), "non-finite state"),
    (lambda x: x + np.r_[1e4, np.zeros(8)], "outside the box"),
])
def test_any_plant_that_blows_up_stops_the_loop(hexagon, bad, cause):
    plant = BadPlant(make_plant(hexagon), bad)
    res = simulate(hexagon, make_backend, steps=10, plant=plant)
    assert plant.closed
    assert res.info["aborted"] is True
    assert "UAV 5" in res.info["abort_reason"] and "t = 0.2 s (step 4)" in res.info["abort_reason"]
    assert cause in res.info["abort_reason"]
    # the steps before the bad state are kept, finite; arrays stay consistent (u one shorter than x)
    assert res.x.shape[0] == 4 and res.u.shape[0] == 3 and res.status.shape[0] == 3
    assert np.all(np.isfinite(res.x))
    s = analysis.summarize(hexagon, res)
    assert s["aborted"] is True and s["steps"] == 3


def test_a_plant_state_of_the_wrong_shape_is_an_error(hexagon):
    plant = BadPlant(make_plant(hexagon), lambda x: x)
    plant.step = lambda u, t: np.zeros((hexagon.n_agents, 8))
    with pytest.raises(ShapeError, match=r"plant.step: expected states of shape \(7, 9\).*got \(7, 8\)"):
        simulate(hexagon, make_backend, steps=3, plant=plant)
    assert plant.closed


def test_a_plant_that_starts_bad_is_an_error(hexagon):
    class Nan(ModelPlant):
        def reset(self, x0):
            return np.full_like(x0, np.nan)

    plant = Nan(hexagon.model.params(), hexagon.nmpc.h, hexagon.n_agents)
    with pytest.raises(PlantDiverged, match="initial state"):
        simulate(hexagon, make_backend, steps=3, plant=plant)


def test_gust_of_1e6_is_aborted_saved_and_exits_4(capsys, tmp_path):
    code, out, err = run_cli(capsys, tmp_path, "--set", "faults.gust_accel=[1e6, 0, 0]",
                             "--set", "faults.gust_duration=0.5")
    assert code == EXIT_FAILED
    assert err.count("\n") == 1 and "FAILED: aborted: run stopped at t = " in err and "UAV " in err
    assert out.strip().splitlines()[-1].startswith("verdict: FAILED") and "aborted: yes" in out
    meta = json.loads((tmp_path / "run" / "meta.json").read_text())
    assert meta["summary"]["aborted"] is True and "outside the box" in meta["summary"]["abort_reason"]
    with np.load(tmp_path / "run" / "run.npz", allow_pickle=False) as z:
        assert z["x"].shape[0] == meta["summary"]["steps"] + 1 < 21
        assert np.all(np.isfinite(z["x"]))


def test_every_qp_failing_exits_4(capsys, tmp_path):
    code, out, err = run_cli(capsys, tmp_path, "--set", "solver.max_iter=1", "--set", "solver.fallback='none'",
                             "--set", "solver.check_termination=1", "--set", "sim.duration=0.25")
    assert code == EXIT_FAILED
    assert err.count("\n") == 1 and "every QP failed (35/35)" in err


def test_strict_exits_3_on_a_box_violation(capsys, tmp_path):
    gust = ["--set", "faults.gust_accel=[0, 60, 0]", "--set", "faults.gust_duration=0.6"]
    code, out, err = run_cli(capsys, tmp_path, *gust)
    assert code == 0 and "verdict: UNSAFE" in out and err == ""
    code, out, err = run_cli(capsys, tmp_path, *gust, "--strict")
    assert code == EXIT_UNSAFE and err.count("\n") == 1 and "box violation" in err


def test_stop_fault_reports_healthy_uavs_apart(hexagon):
    """By hand: UAV 3 stopped; eps_f over the edges that avoid it, eps_v over the others, and its followers."""
    n = hexagon.n_agents
    ph = hexagon.phases[0]
    rng = np.random.default_rng(1)
    x = np.zeros((2, n, 9))
    x[:, :, :3] = ph.offsets_array() + rng.normal(0, 0.1, (2, n, 3))
    x[:, 2, :3] += 5.0  # the stopped UAV is far from its slot
    x[-1, :, 3:6] = hexagon.scenario.v_star
    x[-1, 2, 3:6] = 0.0
    res = type("R", (), {})()
    res.t, res.x, res.z, res.z_v, res.phase = np.array([0.0, 0.05]), x, None, None, np.zeros(2, int)
    res.info = {"stopped_uav": 3, "stop_mode": "hover"}
    m = analysis.run_metrics(hexagon, res.t, x, None, None, res.phase)
    out = analysis.healthy_metrics(hexagon, res, m)
    q = x[-1, :, :3] - ph.offsets_array()
    healthy_edges = [(a, b) for a, b in ph.edges if 3 not in (a, b)]
    want = np.mean([np.linalg.norm(q[b - 1] - q[a - 1]) for a, b in healthy_edges])
    assert out["healthy_final_eps_f_per_edge"] == pytest.approx(want, rel=1e-12)
    assert out["healthy_final_max_eps_v"] == pytest.approx(0.0, abs=1e-12)  # only UAV 3 is slow
    assert out["held_back_by_stopped"] == sorted(b for a, b in ph.edges if a == 3)
    assert m.eps_v[-1, 2] == pytest.approx(np.linalg.norm(hexagon.scenario.v_star))  # all-UAV metric mixes it
    res.info["stop_mode"] = "dropout"
    assert analysis.healthy_metrics(hexagon, res, m)["held_back_by_stopped"] == []
