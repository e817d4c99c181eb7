"""Refusals before a run: divergent reference model, impossible starts, sizes beyond the limits.

Oracles are independent of the code under test: Xi is assembled here from the paper's 2x2 blocks and
its spectrum taken with numpy.linalg.eigvals, spanning trees come from networkx, start distances from
brute-force all-pairs loops.
"""

import functools
import math

import cli_runs
import networkx as nx
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from repro.core import convergence, preflight
from repro.errors import ConfigError
from repro.io.config import load_scenario, scenario_from_dict
from repro.sim.simulate import simulate
from repro.solvers.osqp_backend import make_backend

SHORT = cli_runs.SHORT


@pytest.fixture(scope="module")
def hexagon():
    return load_scenario(SHORT)


def with_data(s, edit):
    data = s.to_dict()
    edit(data)
    return scenario_from_dict(data, source="test")


run_cli = functools.partial(cli_runs.run_simulate, duration=0.15)  # (capsys, tmp_path, *argv) -> code, out, err


# --------------------------------------------------------------------------------------------------
# 1. divergent reference model


def xi_by_hand(a, gamma, h):
    """Xi = I (x) A - L (x) B with the paper's blocks (eq. 5), written out here."""
    blk_a = np.array([[1 - gamma * h, gamma * h], [gamma * h, 1 - gamma * h]])
    blk_b = np.array([[0.0, 0.0], [h / gamma, 0.0]])
    lap = np.diag(a.sum(axis=1)) - a
    return np.kron(np.eye(len(a)), blk_a) - np.kron(lap, blk_b)


@st.composite
def digraphs(draw):
    n = draw(st.integers(2, 6))
    pairs = [(i, j) for i in range(n) for j in range(n) if i != j]
    chosen = draw(st.lists(st.sampled_from(pairs), unique=True, max_size=len(pairs)))
    a = np.zeros((n, n))
    for i, j in chosen:
        a[i, j] = 1.0  # i hears j
    return a


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(a=digraphs(), gamma=st.floats(0.05, 30.0), h=st.sampled_from([0.02, 0.05, 0.1]))
def test_convergence_problem_matches_the_spectrum_of_xi(a, gamma, h):
    """None exactly when eigenvalue 1 of Xi is simple and every other |lambda| < 1 (direct eig of Xi)."""
    lam = np.linalg.eigvals(xi_by_hand(a, gamma, h))
    mods = np.sort(np.abs(lam))[::-1]
    g = nx.DiGraph([(j, i) for i, j in zip(*np.nonzero(a), strict=True)])  # edge j -> i: i hears j
    g.add_nodes_from(range(len(a)))
    tree = any(len(nx.descendants(g, r)) == len(a) - 1 for r in g.nodes)
    # Jordan chains scatter a direct eig by ~eps^(1/m): keep only cases whose verdict is clear by 1e-4
    assume(abs(mods[1] - 1.0) > 1e-4 or not tree)
    expected = tree and mods[1] < 1.0
    why = convergence.convergence_problem(a, gamma, h)
    assert (why is None) == expected, why
    if not tree:
        assert "spanning tree" in why


def test_each_divergence_class_gives_its_reason():
    chain = np.array([[0.0, 0.0], [1.0, 0.0]])  # UAV 2 hears UAV 1
    assert "spanning tree" in convergence.convergence_problem(np.zeros((2, 2)), 2.0, 0.05)
    assert "gamma h = 20 x 0.05 = 1 >= 1" in convergence.convergence_problem(chain, 20.0, 0.05)
    # UAV 1 hears six others (mu = 6): |lambda|^2 = 1 - 2 h gamma + h^2 mu > 1 when h mu > 2 gamma
    a = np.zeros((7, 7))
    a[0, 1:] = 1.0
    a[2:, 1] = 1.0  # UAV 2 is the root
    why = convergence.convergence_problem(a, 0.1, 0.05)
    assert why is not None and "|lambda| = " in why and ">= 1" in why
    assert abs(np.sqrt(1 - 2 * 0.05 * 0.1 + 0.05**2 * 6) - float(why.split("|lambda| = ")[1].split()[0])) < 1e-5


def test_a_graph_without_spanning_tree_loads_but_is_refused_in_flight(hexagon, capsys, tmp_path):
    def split(d):
        d["phases"][0]["edges"] = [[1, 2], [3, 4]]

    s = with_data(hexagon, split)  # valid data: repro check reports it
    with pytest.raises(ConfigError, match=r"phases\[0\].*spanning tree.*--allow-divergent"):
        simulate(s, make_backend, steps=1)
    res = simulate(s, make_backend, steps=2, allow_divergent=True)
    assert res.x.shape[0] == 3


def test_cli_refuses_gamma_h_at_least_one_and_flies_it_when_allowed(capsys, tmp_path):
    code, _, err = run_cli(capsys, tmp_path, "--set", "law.gamma=20")
    assert code == 2 and err.count("\n") == 1 and "gamma h = 20 x 0.05 = 1 >= 1" in err
    assert not (tmp_path / "run").exists()  # refused before anything is written
    code, out, err = run_cli(capsys, tmp_path, "--set", "law.gamma=20", "--allow-divergent")
    assert code == 0 and out.strip().splitlines()[-1].startswith("verdict: ")


# --------------------------------------------------------------------------------------------------
# 2. impossible starts


def test_start_inside_a_cylinder_names_uav_and_cylinder(hexagon):
    def inside(d):
        d["scenario"]["obstacles"] = [[30.0, 0.0, 0.4], [d["scenario"]["initial_positions"][3][0] + 0.5,
                                                        d["scenario"]["initial_positions"][3][1], 0.4]]

    with pytest.raises(ConfigError, match=r"UAV 4 starts at .* inside cylinder 2 .*d_im = -0.2 m < 0"):
        with_data(hexagon, inside)


def test_start_outside_the_box_names_the_uav(hexagon):
    def outside(d):
        d["scenario"]["initial_positions"][5][2] = d["scenario"]["p_max"][2] + 0.1

    with pytest.raises(ConfigError, match=r"impossible start: UAV 6 at .* outside the position box"):
        with_data(hexagon, outside)


@settings(max_examples=100, deadline=None)
@given(pts=st.lists(st.tuples(*[st.floats(-3, 3)] * 3), min_size=2, max_size=25))
def test_start_pair_check_agrees_with_all_pairs(pts):
    p = np.array(pts)
    theta = np.array([0.6, 0.6, 0.72])
    d = {(i, j): np.linalg.norm((p[i] - p[j]) / theta) for i in range(len(p)) for j in range(i + 1, len(p))}
    (i, j), dmin = min(d.items(), key=lambda kv: kv[1])
    assume(abs(dmin - 1.0) > 1e-9)
    why = preflight.start_problem(p, theta, np.zeros((0, 3)), 0.3)
    if dmin >= 1.0:
        assert why is None
    else:
        ids = why.split("UAVs ")[1].split(" start")[0].split(" and ")
        a, b = int(ids[0]) - 1, int(ids[1]) - 1
        assert d[(a, b)] == pytest.approx(dmin, abs=1e-12)  # the named pair attains the minimum (or ties)


def test_coincident_starts_name_two_different_uavs():
    why = preflight.start_problem(np.zeros((3, 3)), [0.6, 0.6, 0.72], np.zeros((0, 3)), 0.3)
    assert "UAVs 1 and 2" in why or "UAVs 1 and 3" in why or "UAVs 2 and 3" in why


# --------------------------------------------------------------------------------------------------
# 7. sizes


@pytest.mark.parametrize("override, fragment", [
    ("nmpc.h=1e-9", "control steps per run"),
    ("sim.duration=1e308", "control steps per run"),
    ("nmpc.horizon=9223372036854775807", "nmpc.horizon: expected an integer in 1..200, got 9223372036854775807"),
    ("nmpc.horizon=3000", "nmpc.horizon: expected an integer in 1..200, got 3000"),
    ("sim.substeps=1000000", "sim.substeps: expected an integer in 1..1000, got 1000000"),
    ("model.drag=[1e6, 1e6, 1e6]", "model.drag"),
    ("solver.eps_abs=1e308", "solver.eps_abs: expected a number in [1e-12, 1], got 1e+308"),
    ("nmpc.q_diag=[1e200, 1, 1, 1, 1, 1, 1, 1, 1]", "nmpc.q_diag"),
    # each was a traceback (KD-tree on non-finite data, OSQP data error, distance overflow)
    ("nmpc.theta=[1e-310, 1e-310, 1e-310]", "nmpc.theta[0]: expected a number in [0.01, 100], got 1e-310"),
    ("nmpc.theta=[1e300, 1, 1]", "nmpc.theta[0]: expected a number in [0.01, 100], got 1e+300"),
    ("scenario.obstacles=[[1e308, 0, 1]]",
     "scenario.obstacles[0][0]: expected a number in [-1e+06, 1e+06], got 1e+308"),
])
def test_impossible_sizes_and_settings_fail_in_one_line(override, fragment, capsys, tmp_path):
    code, _, err = run_cli(capsys, tmp_path, "--set", override)
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert fragment in err
    assert not (tmp_path / "run").exists()


def test_estimate_is_linear_in_steps_and_uavs():
    rate = 0.3e-3  # a controller rate handed in (the caller reads the measured one)
    base = preflight.estimate(10, 10, 10.0, 0.05, 5, seconds_per_uav_step=rate)
    twice = preflight.estimate(10, 10, 20.0, 0.05, 5, seconds_per_uav_step=rate)
    assert twice.steps == 2 * base.steps == 400
    # work at N = 10: a cold start per UAV, then the measured controller time plus 5 plant sub-steps per step
    per_step = 10 * (rate + 5 * preflight.SECONDS_PER_PLANT_SUBSTEP)
    assert twice.work_s - base.work_s == pytest.approx(200 * per_step, rel=1e-12)
    assert base.work_s == pytest.approx(10 * preflight.COLD_START_S_PER_UAV + 200 * per_step, rel=1e-12)
    unknown = preflight.estimate(10, 10, 10.0, 0.05, 5)
    assert math.isnan(unknown.work_s) and "compute not estimated" in unknown.describe()
    assert unknown.memory_bytes == base.memory_bytes


def test_the_compute_rate_is_the_one_make_bench_measured(tmp_path):
    from repro.io import bench_rates

    f = tmp_path / "benchmarks.json"
    f.write_text('{"scale": {"rows": [{"n": 7, "median_ms_per_uav": 0.5}, {"n": 100, "median_ms_per_uav": 0.25}]}}')
    assert bench_rates.seconds_per_uav_step("daqp", f) == pytest.approx(0.25e-3, rel=1e-15)  # the largest n
    assert bench_rates.seconds_per_uav_step("osqp", f) is None  # no OSQP section: no made-up number
    assert bench_rates.seconds_per_uav_step("daqp", tmp_path / "absent.json") is None
    # the shipped file's number, if it has one, is the one its own rows give
    import json

    if (rate := bench_rates.seconds_per_uav_step("daqp")) is not None:
        rows = json.loads(bench_rates.BENCHMARKS_JSON.read_text())["scale"]["rows"]
        assert rate == pytest.approx(1e-3 * max(rows, key=lambda r: r["n"])["median_ms_per_uav"], rel=1e-15)


def test_large_swarms_are_estimated_and_refused_beyond_the_limit():
    rate = 0.4e-3  # the slowest measured rate of the bench (OSQP at n = 100)
    e3k = preflight.estimate(3000, 10, 40.0, 0.05, 5, seconds_per_uav_step=rate)
    assert e3k.memory_bytes < preflight.MEMORY_LIMIT_BYTES and e3k.work_s < preflight.WORK_LIMIT_S
    e30k = preflight.estimate(30000, 10, 40.0, 0.05, 5)
    assert e30k.memory_bytes > preflight.MEMORY_LIMIT_BYTES
    # the dense (n, n) graph matrices alone of 30000 UAVs are 2 x 7.2 GB
    assert e30k.memory_bytes > 2 * 8 * 30000**2


def test_a_30000_uav_scenario_is_refused_with_the_estimate(hexagon):
    n = 30000
    side = math.ceil(math.sqrt(n))
    grid = [[1.5 * (k % side), 1.5 * (k // side), 1.5] for k in range(n)]

    def big(d):
        d["scenario"].update(n_agents=n, initial_positions=grid, obstacles=[], p_min=[-1.0, -1.0, 0.5],
                             p_max=[1.5 * side + 50, 1.5 * side + 1, 3.0])
        d["phases"] = [dict(d["phases"][0], offsets=grid, edges=[[1, k] for k in range(2, n + 1)])]

    with pytest.raises(ConfigError, match=r"run size: .* GiB of memory .* the memory limit is 8 GiB"):
        with_data(hexagon, big)


def test_feasible_scenarios_pass_unchanged(hexagon):
    e = preflight.require_feasible_size(hexagon)
    assert e.steps == pytest.approx(hexagon.sim.duration / hexagon.nmpc.h)


def test_a_generated_swarm_of_a_million_is_refused_before_generation(hexagon):
    from repro.experiments import generators

    with pytest.raises(ConfigError, match=r"run size: .* TiB of memory"):
        generators.random_scenario(hexagon, np.random.default_rng(0), n=10**6)
