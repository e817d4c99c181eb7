"""Tests of repro.sim.simulate: the closed loop (docs/model.md#reference-model, docs/model.md#law, A2, A3; measurement and
plant hooks).

One short hexagon_short run (2.5 s, 7 UAVs) is shared by the module; the hook tests use 15-step
runs. Eq. (1) and eq. (4) are written out here independently of the code under test.
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from oracles import f_eq1

from repro.io.config import load_scenario, scenario_from_dict
from repro.sim.simulate import SimResult, plant_params, simulate
from repro.solvers.osqp_backend import make_backend

ROOT = Path(__file__).resolve().parents[2]
STEPS = 50


@pytest.fixture(scope="module")
def hexagon():
    return load_scenario(ROOT / "configs" / "hexagon_short.toml")


@pytest.fixture(scope="module")
def run(hexagon):
    return simulate(hexagon, make_backend, steps=STEPS)


def with_faults(s, **kw):
    return dataclasses.replace(s, faults=dataclasses.replace(s.faults, **kw))


def adjacency_by_hand(n, edges):
    a = np.zeros((n, n))
    for src, dst in edges:
        a[dst - 1, src - 1] = 1.0  # dst receives from src
    return a


def formation_law(p, v, offsets, a, gamma, v_star):
    """Corrected eq. (4) (E5): u_f^i = sum_j a_ij ((p_j - delta_j) - (p_i - delta_i)) - 2 gamma (v_i - v*)."""
    q = p - offsets
    pair = q[..., None, :, :] - q[..., :, None, :]  # [i, j] = q_j - q_i
    return np.einsum("ij,...ijk->...ik", a, pair) - 2 * gamma * (v - v_star)


# --------------------------------------------------------------------------------------------------


def test_result_arrays_have_the_documented_shapes(run, hexagon):
    K, n = STEPS, hexagon.n_agents
    assert isinstance(run, SimResult)
    expected = {"t": (K + 1,), "x": (K + 1, n, 9), "u": (K, n, 4), "z": (K + 1, n, 3), "z_v": (K + 1, n, 3),
                "u_f": (K, n, 3), "phase": (K + 1,)}
    stats = {"status", "iterations", "sqp_iterations", "solve_time_s", "step_time_s", "max_slack",
             "slack_family", "n_reciprocal", "failed", "fallback"}
    arrays = run.arrays()
    assert set(arrays) == set(expected) | stats
    for name, shape in expected.items():
        assert arrays[name].shape == shape, name
    for name in stats:
        assert arrays[name].shape == (K, n), name
    assert run.failed.dtype == bool and run.status.dtype.kind == "i"
    assert all(np.all(np.isfinite(a)) for a in arrays.values())
    np.testing.assert_allclose(run.t, np.arange(K + 1) * hexagon.nmpc.h, rtol=0, atol=1e-12)
    assert np.all(run.phase == 0)
    assert not run.failed.any()


def test_initial_state_and_reference(run, hexagon):
    p0 = np.array(hexagon.scenario.initial_positions)
    np.testing.assert_array_equal(run.x[0, :, :3], p0)
    np.testing.assert_array_equal(run.x[0, :, 3:], 0.0)  # hover at rest, level, yaw 0 (docs/model.md#flatness)
    np.testing.assert_array_equal(run.z[0], run.x[0, :, :3])  # A2: z[0] = p[0]
    np.testing.assert_array_equal(run.z_v[0], 0.0)  # A2: z_v[0] = v[0] = 0


def test_reference_model_obeys_eq3_along_the_run(run, hexagon):
    h = hexagon.nmpc.h
    # the same two floating-point operations as eq. (3): exact up to one rounding of O(10) values
    np.testing.assert_allclose(run.z[1:], run.z[:-1] + h * run.z_v[:-1], rtol=0, atol=1e-13)
    np.testing.assert_allclose(run.z_v[1:], run.z_v[:-1] + h * run.u_f, rtol=0, atol=1e-13)


def test_formation_input_is_eq4_of_the_measured_states(run, hexagon):
    """A3: u_f[k] from the measured (here: true, no noise) p[k], v[k], corrected sign E5."""
    ph = hexagon.phases[0]
    a = adjacency_by_hand(hexagon.n_agents, ph.edges)
    expect = formation_law(run.x[:-1, :, :3], run.x[:-1, :, 3:6], ph.offsets_array(), a, hexagon.law.gamma,
                           np.array(hexagon.scenario.v_star))
    # sums of a few O(10) terms: rounding ~1e-14
    np.testing.assert_allclose(run.u_f, expect, rtol=0, atol=1e-12)


def test_the_run_makes_progress_towards_the_formation(run, hexagon):
    # 2.5 s in: the root has accelerated towards v* = 1 m/s and the hexagon is closing
    v_root = run.x[-1, 3, 3:6]
    assert 0.8 < v_root[0] < 1.2
    offs = hexagon.phases[0].offsets_array()
    err = lambda k: np.abs((run.x[k, :, :3] - offs) - (run.x[k, 3, :3] - offs[3])).max()  # noqa: E731
    assert err(STEPS) < 0.5 * err(0)


def test_phase_switch_uses_the_new_offsets_and_graph():
    """Letters with the switches moved to 0.5 s and 1.0 s: phase index and u_f follow the schedule."""
    s0 = load_scenario(ROOT / "configs" / "scenarios" / "letters.toml")
    d = s0.to_dict()
    d["phases"][1]["t_start"], d["phases"][2]["t_start"] = 0.5, 1.0
    d["scenario"]["snapshot_times"] = []
    s = scenario_from_dict(d)
    r = simulate(s, make_backend, steps=25)
    np.testing.assert_array_equal(r.phase, [0] * 10 + [1] * 10 + [2] * 6)  # t = k h; switch at t >= t_start
    for k in (0, 9, 10, 19, 20, 24):
        ph = s.phases[r.phase[k]]
        a = adjacency_by_hand(s.n_agents, ph.edges)
        expect = formation_law(r.x[k, :, :3], r.x[k, :, 3:6], ph.offsets_array(), a, s.law.gamma,
                               np.array(s.scenario.v_star))
        np.testing.assert_allclose(r.u_f[k], expect, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------------------------------
# Measurement hooks: only when enabled, and seeded


HOOK_STEPS = 15


@pytest.fixture(scope="module")
def clean(hexagon):
    return simulate(hexagon, make_backend, steps=HOOK_STEPS)


def test_hooks_off_do_not_change_the_run(hexagon, clean):
    # zero noise is off whatever the seed: the seed must not leak into a noise-free run
    s = dataclasses.replace(hexagon, scenario=dataclasses.replace(hexagon.scenario, seed=12345))
    s = with_faults(s, position_noise_std=0.0, velocity_noise_std=0.0, delay_steps=0)
    r = simulate(s, make_backend, steps=HOOK_STEPS)
    np.testing.assert_array_equal(r.x, clean.x)
    np.testing.assert_array_equal(r.u, clean.u)


def test_measurement_noise_is_seeded(hexagon, clean):
    noisy = with_faults(hexagon, position_noise_std=0.01, velocity_noise_std=0.01)
    a = simulate(noisy, make_backend, steps=HOOK_STEPS)
    b = simulate(noisy, make_backend, steps=HOOK_STEPS)
    np.testing.assert_array_equal(a.x, b.x)  # same seed -> identical run
    np.testing.assert_array_equal(a.u, b.u)
    assert np.abs(a.u - clean.u).max() > 1e-3  # the noise does act
    other = dataclasses.replace(noisy, scenario=dataclasses.replace(noisy.scenario, seed=1))
    c = simulate(other, make_backend, steps=HOOK_STEPS)
    assert np.abs(c.u - a.u).max() > 1e-3  # another seed, another noise sequence
    # the plant is noise-free: the first state is the true initial state in every run
    np.testing.assert_array_equal(a.x[0], clean.x[0])


def test_measurement_delay_acts_on_old_states(hexagon, clean):
    d = 2
    r = simulate(with_faults(hexagon, delay_steps=d), make_backend, steps=HOOK_STEPS)
    # the first d + 1 measurements are all x[0] (nothing older exists), so step 0 is unchanged
    np.testing.assert_array_equal(r.u[0], clean.u[0])
    assert np.abs(r.u[d + 1:] - clean.u[d + 1:]).max() > 1e-3
    # u_f[k] is eq. (4) of the state measured d steps earlier
    ph = hexagon.phases[0]
    a = adjacency_by_hand(hexagon.n_agents, ph.edges)
    for k in (0, 1, 5, HOOK_STEPS - 1):
        xm = r.x[max(k - d, 0)]
        expect = formation_law(xm[:, :3], xm[:, 3:6], ph.offsets_array(), a, hexagon.law.gamma,
                               np.array(hexagon.scenario.v_star))
        np.testing.assert_allclose(r.u_f[k], expect, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------------------------------
# Plant


def test_euler_plant_is_the_prediction_model(hexagon):
    """plant = "euler": x[k+1] = x[k] + h f(x[k], u[k]) exactly (eq. 2), with f written out here."""
    s = dataclasses.replace(hexagon, sim=dataclasses.replace(hexagon.sim, plant="euler"))
    r = simulate(s, make_backend, steps=10)
    prm, h = s.model.params(), s.nmpc.h
    for k in range(10):
        for i in range(s.n_agents):
            # one Euler step of O(10) quantities: rounding only
            np.testing.assert_allclose(r.x[k + 1, i], r.x[k, i] + h * f_eq1(r.x[k, i], r.u[k, i], prm),
                                       rtol=0, atol=1e-12)


def test_rk4_plant_differs_from_euler(run, hexagon):
    # the default plant is not the prediction model: the one-step Euler residual is O(h^2 f')
    prm, h = hexagon.model.params(), hexagon.nmpc.h
    res = max(np.abs(run.x[k + 1, i] - run.x[k, i] - h * f_eq1(run.x[k, i], run.u[k, i], prm)).max()
              for k in range(10) for i in range(hexagon.n_agents))
    assert res > 1e-4


def test_plant_mismatch_scales_the_plant_only(hexagon):
    s = with_faults(hexagon, mismatch_tau=0.05, mismatch_k=-0.1, mismatch_drag=0.2)
    prm = plant_params(s)
    m = s.model
    assert prm.tau_phi == pytest.approx(m.tau_phi * 1.05)
    assert prm.tau_theta == pytest.approx(m.tau_theta * 1.05)
    assert prm.k_phi == pytest.approx(0.9) and prm.k_theta == pytest.approx(0.9)
    np.testing.assert_allclose(prm.drag, np.array(m.drag) * 1.2, rtol=1e-15)
    assert plant_params(hexagon) == m.params()  # no mismatch: the plant is the model


def test_progress_callback_and_default_step_count(hexagon):
    calls = []
    s = dataclasses.replace(hexagon, sim=dataclasses.replace(hexagon.sim, duration=0.25))
    r = simulate(s, make_backend, progress=lambda k, K: calls.append((k, K)))
    assert r.u.shape[0] == 5  # duration / h
    assert calls == [(k, 5) for k in range(1, 6)]
