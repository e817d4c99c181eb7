"""The swarm's on-board step on several processes (repro.sim.parallel) and in slices: bit-identical to one process."""

from __future__ import annotations

import numpy as np
import pytest

from repro.core import agent
from repro.io.config import load_scenario
from repro.sim import parallel
from repro.sim.simulate import simulate

#: what differs between runs only by the clock
_CLOCK = ("step_time_s", "solve_time_s")


def _same(a, b):
    for name, arr in a.arrays().items():
        if name not in _CLOCK:
            assert np.array_equal(arr, getattr(b, name), equal_nan=True), name


def test_slices_cover_the_swarm_in_order():
    assert parallel.slices(7, 2) == [(0, 4), (4, 7)] or parallel.slices(7, 2) == [(0, 3), (3, 7)]
    for n, w in ((7, 2), (1000, 2), (5, 3), (3, 8)):
        cuts = parallel.slices(n, w)
        assert cuts[0][0] == 0 and cuts[-1][1] == n and all(a < b for a, b in cuts)
        assert all(cuts[k][1] == cuts[k + 1][0] for k in range(len(cuts) - 1))


@pytest.mark.parametrize("config, overrides, steps", [
    ("configs/scenarios/hexagon.toml", ['solver.backend="daqp"'], 40),
    ("configs/scenarios/crossing.toml", [], 60),  # OSQP with its condensed fallback, reciprocal constraints
    ("configs/scenarios/hexagon.toml", ["faults.stop_uav=3", "faults.stop_time=0.5", 'faults.stop_mode="dropout"',
                                        'solver.backend="daqp"'], 30),  # a UAV leaves every worker's graphs
])
def test_two_processes_fly_the_one_process_run_to_the_bit(config, overrides, steps):
    s = load_scenario(config, overrides=overrides)
    one = simulate(s, steps=steps)
    two = simulate(s, steps=steps, workers=2)
    assert two.info["workers"] == 2 and "workers" not in one.info
    _same(one, two)


def test_workers_refuse_the_per_uav_view_fault():
    from repro.errors import ConfigError

    s = load_scenario("configs/scenarios/hexagon.toml", overrides=["faults.drop_probability=0.2"])
    with pytest.raises(ConfigError, match="drop_probability"):
        simulate(s, steps=2, workers=2)


def _random_case(rng, n, M, J, n_obs):
    x = rng.normal(size=(n, 9)) * [30, 30, 2, 1, 1, 1, 0.1, 0.1, 0.1]
    obstacles = np.column_stack([rng.uniform(-40, 40, (n_obs, 2)), rng.uniform(0.3, 1.0, n_obs)])
    sensed = agent.sensing_sets(x[:, :3], 6.0, J)
    seen = agent.perceived_obstacles(x[:, :3], obstacles, 8.0, M)
    return x, obstacles, sensed, seen


@pytest.mark.parametrize("n_obs, views", [(12, False), (0, False), (12, True)])
def test_members_controller_input_is_perceive_then_controller_input_to_the_bit(n_obs, views):
    rng = np.random.default_rng(4)
    n, N, J = 60, 10, 8
    M = min(n_obs, 8)
    x, obstacles, sensed, seen = _random_case(rng, n, M, J, n_obs)
    view = None
    if views:  # every UAV's own (perturbed) estimates of the others
        view = (x[None, :, :3] + rng.normal(0, 0.05, (n, n, 3)), x[None, :, 3:6] + rng.normal(0, 0.05, (n, n, 3)))
    lo, hi = 13, 47
    x_ref, u_ref = rng.normal(size=(hi - lo, N + 1, 9)), rng.normal(size=(hi - lo, 4))
    obs = []
    for i in range(lo, hi):
        p, v = (x[:, :3], x[:, 3:6]) if view is None else (view[0][i], view[1][i])
        obs.append(agent.perceive(i, p, v, x[i], np.zeros(0, int), np.zeros(0), np.zeros((n, 3)), sensed[i],
                                  obstacles, seen[i]))
    want = agent.controller_input(obs, x_ref, u_ref, M, J)
    got = agent.members_controller_input((lo, hi), x, sensed[lo:hi], obstacles, seen[lo:hi], x_ref, u_ref, M, J,
                                         view)
    for f in ("x", "obstacles", "obstacle_used", "others_p", "others_v", "others_used"):
        assert np.array_equal(getattr(got, f), getattr(want, f)), f
    assert got.others_used.any() and (n_obs == 0 or got.obstacle_used.any())


def test_sensing_sets_of_some_rows_are_those_rows_of_the_whole():
    rng = np.random.default_rng(2)
    p = rng.uniform(-10, 10, (200, 3))
    whole = agent.sensing_sets(p, 4.0, 8)
    rows = np.arange(50, 120)
    assert np.array_equal(agent.sensing_sets(p, 4.0, 8, rows=rows), whole[rows])


def test_grouped_formation_inputs_are_the_per_uav_law_to_the_bit():
    from repro.core import reference

    rng = np.random.default_rng(3)
    for trial in range(40):
        n = int(rng.integers(2, 40))
        lists = []
        for i in range(n):
            m = min(int(rng.integers(0, 12)), n - 1)
            j = np.sort(rng.choice([k for k in range(n) if k != i], size=m, replace=False)).astype(np.int64)
            lists.append((j, rng.uniform(0.1, 3, size=m)))
        p, v, off = rng.normal(size=(n, 3)) * 50, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)) * 5
        law = ("corrected", "printed")[trial % 2]
        got = reference.formation_input_groups(reference.neighbour_groups(lists, range(n)), p, v, off, 0.7,
                                               np.array([1.0, 0.2, 0.0]), law)
        for i, (j, w) in enumerate(lists):
            want = reference.formation_input_local(p[j] - p[i], w, off[i] - off[j], v[i], 0.7, [1.0, 0.2, 0.0], law)
            assert np.array_equal(got[i], want)
