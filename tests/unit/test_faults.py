"""Tests of repro.core.faults and their hooks in repro.sim.simulate: each fault has the effect it names on a tiny case,
and with every fault off the loop is, bit for bit, the fault-free loop as it was before the hooks.

Oracles: the plant step, reference model and formation law written from the paper's equations; the broadcast of fresh
measurements as "views"; sample
statistics of the noise; constant-velocity prediction by hand; the formation law evaluated by hand
from the logged states; scipy's solve_ivp for the gust-driven plant; the 1 - cos gust's closed-form
integral.
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from oracles import HEXAGON_OFFSETS, PAPER_GRAPHS, f_eq1
from scipy.integrate import solve_ivp

from repro.core import dynamics, faults, reference
from repro.core.topology import Digraph
from repro.errors import ConfigError
from repro.io.config import load_scenario, scenario_from_dict
from repro.sim.simulate import Swarm, _measure, plant_params, simulate
from repro.solvers.osqp_backend import make_backend

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "configs" / "hexagon_short.toml"


def with_faults(s, **kw):
    """``s`` with fault settings ``kw``, including ones FaultConfig does not declare yet (read by getattr)."""
    declared = {f.name for f in dataclasses.fields(s.faults)}
    f = dataclasses.replace(s.faults, **{k: v for k, v in kw.items() if k in declared})
    extra = {k: v for k, v in kw.items() if k not in declared}
    if extra:
        cls = dataclasses.make_dataclass("FaultsPlus", [(k, object, dataclasses.field(default=v)) for k, v in
                                                        extra.items()], bases=(type(s.faults),), frozen=True)
        f = cls(**dataclasses.asdict(f))
    return dataclasses.replace(s, faults=f)


def tiny(positions, offsets, edges, *, v_star=(0.0, 0.0, 0.0), duration=2.0, obstacles=(), **fault_settings):
    """A small free-space scenario from hexagon_short's settings (Table I), validated by the one validator."""
    data = load_scenario(SHORT).to_dict()
    n = len(positions)
    data["scenario"].update(n_agents=n, initial_positions=[list(p) for p in positions], v_star=list(v_star),
                            obstacles=[list(o) for o in obstacles], snapshot_times=[],
                            p_min=[-10.0, -10.0, 0.5], p_max=[30.0, 10.0, 3.5])
    data["phases"] = [{"name": "tiny", "t_start": 0.0, "offsets": [list(o) for o in offsets],
                       "edges": [list(e) for e in edges]}]
    data["sim"]["duration"] = duration
    s = scenario_from_dict(data, source="tiny")
    return with_faults(s, **fault_settings) if fault_settings else s


# ---------------------------------------------------------------------------------- faults off


def rk4_oracle(x, u, h, prm, substeps):
    """Classical RK4 of the eq. (1) oracle over ``h`` in ``substeps`` steps, input held (zero-order hold)."""
    dt = h / substeps
    for _ in range(substeps):
        k1 = f_eq1(x, u, prm)
        k2 = f_eq1(x + dt / 2 * k1, u, prm)
        k3 = f_eq1(x + dt / 2 * k2, u, prm)
        k4 = f_eq1(x + dt * k3, u, prm)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def law_by_hand(x_meas, offsets, edges, gamma, v_star):
    """Corrected eq. (4) for every UAV, summed edge by edge from the typed-in graph (dst listens to src)."""
    p, v = x_meas[:, :3], x_meas[:, 3:6]
    u_f = -2.0 * gamma * (v - v_star)
    for src, dst in edges:
        i, j = dst - 1, src - 1
        u_f[i] += (p[j] - offsets[j]) - (p[i] - offsets[i])
    return u_f


@pytest.mark.parametrize("overrides,delay", [
    ([], 0),
    (["faults.delay_steps=1", "faults.mismatch_tau=0.05", "faults.mismatch_k=0.1", "faults.mismatch_drag=-0.1"], 1),
])
def test_the_loop_obeys_the_plant_reference_model_and_law_written_independently(overrides, delay):
    # Every logged step is checked against the paper's equations written here from scratch: the plant step
    # (RK4 of eq. (1) with the configured mismatch), the reference model (eq. (3)) and the corrected law
    # (eq. (4)) on the delayed measurement. Tolerance: each step starts from the logged state, so the two
    # sides differ only by rounding in a different operation order (~1e-15 relative); 1e-10 leaves wide
    # headroom, while a wrong sign, a missing drag term or a one-step-off delay changes a step by > 1e-4.
    s = load_scenario(SHORT, overrides)
    res = simulate(s, steps=30)
    m, f = s.model, s.faults
    prm = dataclasses.replace(m.params(), tau_phi=m.tau_phi * (1 + f.mismatch_tau),
                              tau_theta=m.tau_theta * (1 + f.mismatch_tau), k_phi=m.k_phi * (1 + f.mismatch_k),
                              k_theta=m.k_theta * (1 + f.mismatch_k),
                              drag=tuple(d * (1 + f.mismatch_drag) for d in m.drag))
    h = s.nmpc.h
    n, edges = PAPER_GRAPHS["hexagon"]
    assert s.n_agents == n and sorted(map(tuple, s.phases[0].edges)) == sorted(edges)
    np.testing.assert_allclose(s.phases[0].offsets_array(), HEXAGON_OFFSETS, atol=1e-7)  # printed to 7 decimals
    for k in range(30):
        for i in range(n):
            np.testing.assert_allclose(res.x[k + 1, i], rk4_oracle(res.x[k, i], res.u[k, i], h, prm, s.sim.substeps),
                                       rtol=0, atol=1e-10, err_msg=f"plant, step {k}, UAV {i + 1}")
        np.testing.assert_allclose(res.z[k + 1], res.z[k] + h * res.z_v[k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(res.z_v[k + 1], res.z_v[k] + h * res.u_f[k], rtol=0, atol=1e-12)
        x_meas = res.x[max(k - delay, 0)]
        np.testing.assert_allclose(res.u_f[k], law_by_hand(x_meas, HEXAGON_OFFSETS, edges, s.law.gamma,
                                                           np.asarray(s.scenario.v_star)),
                                   rtol=0, atol=1e-6, err_msg=f"law, step {k}")  # offsets typed to 1e-7 m
    np.testing.assert_array_equal(res.z[0], res.x[0, :, :3])  # z[0] = p[0], z_v[0] = 0
    np.testing.assert_array_equal(res.z_v[0], 0.0)


def test_the_independent_loop_check_fails_on_a_one_step_delay_it_was_not_told_about():
    # the oracle above can fail: a 1-step delayed run does not match the law on the undelayed states
    s = load_scenario(SHORT, ["faults.delay_steps=1"])
    res = simulate(s, steps=6)
    n, edges = PAPER_GRAPHS["hexagon"]
    k = 5
    undelayed = law_by_hand(res.x[k], HEXAGON_OFFSETS, edges, s.law.gamma, np.asarray(s.scenario.v_star))
    assert np.abs(res.u_f[k] - undelayed).max() > 1e-3


def test_views_of_fresh_measurements_give_the_same_controls_as_no_views():
    s = load_scenario(SHORT)
    a, b = Swarm(s, make_backend), Swarm(s, make_backend)
    x = np.zeros((7, 9))
    # jittered start: with the evenly spaced line, equidistant neighbours would tie and the KD-tree and the
    # dense ranking may order them differently (the same QP with permuted slots, equal to solver tolerance)
    x[:, :3] = np.asarray(s.scenario.initial_positions) + np.random.default_rng(3).uniform(-0.2, 0.2, (7, 3))
    z, z_v = x[:, :3].copy(), np.zeros((7, 3))
    plant = plant_params(s)
    for k in range(8):
        views = (np.broadcast_to(x[:, :3], (7, 7, 3)).copy(), np.broadcast_to(x[:, 3:6], (7, 7, 3)).copy())
        ua, fa, _, _ = a.step(k, 0, x, z, z_v)
        ub, fb, _, _ = b.step(k, 0, x, z, z_v, views)
        np.testing.assert_array_equal(ua, ub)  # exact: the same observations in the same order
        np.testing.assert_array_equal(fa, fb)
        z, z_v = reference.reference_step(z, z_v, fa, s.nmpc.h)
        x = dynamics.rk4_step(x, ua, s.nmpc.h, plant)


# ---------------------------------------------------------------------------------- noise, delay, mismatch


def test_measurement_noise_has_the_configured_spread_and_delay_the_configured_age():
    s = load_scenario(SHORT, ["faults.position_noise_std=0.01", "faults.velocity_noise_std=0.02"])
    hist = [np.zeros((7, 9)) for _ in range(3)]
    e = np.stack([_measure(hist, 2, s, np.random.default_rng(k)) for k in range(300)])  # 300 x 7 x 3 each
    # sample std of 6300 normal draws: relative standard error 1/sqrt(2 * 6300) = 0.9 %, so 4 % = 4.5 sigma
    assert np.std(e[..., :3]) == pytest.approx(0.01, rel=0.04)
    assert np.std(e[..., 3:6]) == pytest.approx(0.02, rel=0.04)
    np.testing.assert_array_equal(e[..., 6:], 0.0)  # attitude is not measured with noise
    d = load_scenario(SHORT, ["faults.delay_steps=2"])
    hist = [np.full((7, 9), float(k)) for k in range(6)]
    np.testing.assert_array_equal(_measure(hist, 5, d, np.random.default_rng(0)), hist[3])
    early = _measure(hist, 1, d, np.random.default_rng(0))
    np.testing.assert_array_equal(early, hist[0])  # nothing before t = 0: the first state


def test_delay_compensation_predicts_own_state_by_the_model_and_others_by_constant_velocity():
    params = load_scenario(SHORT).model.params()
    rng = np.random.default_rng(0)
    x_meas = np.zeros((3, 9))
    x_meas[:, :3] = rng.uniform(-3, 3, (3, 3))
    x_meas[:, 3:6] = rng.uniform(-1, 1, (3, 3))
    u_since = np.tile([10.5, 0.1, -0.05, 0.02], (2, 3, 1)) + rng.uniform(-0.05, 0.05, (2, 3, 4))
    x_own = faults.predict_own_states(x_meas, u_since, 0.05, params)
    by_hand = x_meas.copy()
    for u in u_since:  # eq. (2) written out: x + h f(x, u)
        by_hand = by_hand + 0.05 * dynamics.f(by_hand, u, params)
    np.testing.assert_allclose(x_own, by_hand, atol=1e-15)  # the same two Euler steps
    p_view, v_view = faults.delay_views(x_meas[:, :3], x_meas[:, 3:6], x_own, 0.1)
    for i in range(3):
        for j in range(3):
            want_p = x_own[i, :3] if i == j else x_meas[j, :3] + 0.1 * x_meas[j, 3:6]
            np.testing.assert_allclose(p_view[i, j], want_p, atol=1e-15)
            np.testing.assert_array_equal(v_view[i, j], x_own[i, 3:6] if i == j else x_meas[j, 3:6])


def test_delay_compensation_undoes_most_of_a_two_step_delay():
    pos = [(0.0, 3.0, 1.5), (0.0, 0.0, 1.5), (0.0, -3.0, 1.5)]
    off = [(0.0, 1.5, 0.0), (0.0, 0.0, 0.0), (0.0, -1.5, 0.0)]
    edges = [(2, 1), (2, 3)]
    runs = {name: simulate(tiny(pos, off, edges, v_star=(1.0, 0, 0), duration=4.0, **kw), make_backend)
            for name, kw in (("none", {}), ("delayed", {"delay_steps": 2}),
                             ("compensated", {"delay_steps": 2, "delay_compensation": True}))}

    def deviation(name):  # how far the flown paths are from the undelayed ones
        return np.abs(runs[name].x[..., :6] - runs["none"].x[..., :6]).max()

    assert deviation("compensated") < 0.5 * deviation("delayed")


def test_mismatch_scales_the_plant_not_the_model():
    s = load_scenario(SHORT, ["faults.mismatch_tau=0.1", "faults.mismatch_k=-0.05",
                              "faults.mismatch_drag=0.2"])
    p = plant_params(s)
    assert p.tau_phi == pytest.approx(0.116 * 1.1, rel=1e-15) and p.k_theta == pytest.approx(0.95, rel=1e-15)
    np.testing.assert_allclose(p.drag, [0.12, 0.12, 0.24], rtol=1e-15)
    assert s.model.params().tau_phi == 0.116  # the NMPC still predicts with the nominal model


# ---------------------------------------------------------------------------------- drops


def test_drop_estimator_keeps_the_last_measurement_and_ages_it():
    rng = np.random.default_rng(0)
    est = faults.NeighbourEstimator(3, 0.05, 1.0, rng)
    p0, v0 = np.arange(9.0).reshape(3, 3), np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, -1.0]])
    pv, vv = est.update(p0, v0)
    np.testing.assert_array_equal(pv, np.broadcast_to(p0, (3, 3, 3)))  # the first measurements all arrive
    p1, v1 = p0 + 5.0, v0 * 3.0
    for k in range(1, 4):
        pv, vv = est.update(p1, v1)
        for i in range(3):
            for j in range(3):
                if i == j:  # own state: never lost
                    np.testing.assert_array_equal(pv[i, j], p1[j])
                else:  # dead reckoning from the last received p, v
                    np.testing.assert_allclose(pv[i, j], p0[j] + k * 0.05 * v0[j], atol=1e-14)
                    np.testing.assert_array_equal(vv[i, j], v0[j])
    assert est.age[0, 1] == 3 and est.age[1, 1] == 0 and est.info() == {"drop_lost_fraction": 1.0,
                                                                         "drop_max_age_steps": 3}
    fresh = faults.NeighbourEstimator(3, 0.05, 0.0, rng)
    fresh.update(p0, v0)
    pv, vv = fresh.update(p1, v1)
    np.testing.assert_array_equal(pv, np.broadcast_to(p1, (3, 3, 3)))


def test_drop_probability_is_the_lost_fraction():
    est = faults.NeighbourEstimator(10, 0.05, 0.3, np.random.default_rng(1))
    p = np.zeros((10, 3))
    for _ in range(101):
        est.update(p, p)
    # 100 steps x 90 pairs = 9000 Bernoulli(0.3) draws: std of the fraction 0.0048; 0.025 is > 5 sigma
    assert est.info()["drop_lost_fraction"] == pytest.approx(0.3, abs=0.025)


def test_view_sensing_sets_rank_by_each_uavs_own_estimates():
    p_view = np.zeros((3, 3, 3))
    p_view[0] = [[0, 0, 0], [5, 0, 0], [1, 0, 0]]  # UAV 0 believes 2 is nearer than 1
    p_view[1] = [[0, 0, 0], [5, 0, 0], [9, 0, 0]]  # UAV 1 believes 0 and 2 are 5 and 4 m away
    p_view[2] = [[0, 0, 0], [5, 0, 0], [20, 0, 0]]  # UAV 2 sees nobody within 6 m
    out = faults.view_sensing_sets(p_view, 6.0, 2)
    np.testing.assert_array_equal(out, [[2, 1], [2, 0], [-1, -1]])


def test_losing_every_neighbour_measurement_breaks_the_formation():
    pos = [(0.0, 3.0, 1.5), (0.0, 0.0, 1.5), (0.0, -3.0, 1.5)]
    off = [(0.0, 1.5, 0.0), (0.0, 0.0, 0.0), (0.0, -1.5, 0.0)]  # close the line up around UAV 2
    edges = [(2, 1), (2, 3), (1, 3), (3, 1)]
    ok = simulate(tiny(pos, off, edges, duration=3.0), make_backend)
    lost = simulate(tiny(pos, off, edges, duration=3.0, drop_probability=1.0), make_backend)
    assert lost.info["drop_lost_fraction"] == 1.0 and "drop_lost_fraction" not in ok.info

    def gap_error(r):  # |p_1 - p_3| should become 3 m
        return abs(np.linalg.norm(r.x[-1, 0, :3] - r.x[-1, 2, :3]) - 3.0)

    # without measurements each UAV chases slots around where the others *started* (6 m apart, not 3)
    assert gap_error(ok) < 0.5 < gap_error(lost)


# ---------------------------------------------------------------------------------- stop / dropout


def _pass_a_hovering_uav(sensing_radius: float):
    pos = [(0.0, 0.15, 1.5), (4.0, 0.0, 1.5)]  # UAV 2 fails at once, right in UAV 1's path
    s = tiny(pos, [(0, 0, 0), (4.0, 0, 0)], [(1, 2)], v_star=(1.0, 0, 0), duration=7.0, stop_uav=2,
             stop_time=0.0, stop_mode="hover")
    # "all": every flagged horizon step constrained. With the paper's "first" check UAV 1 cuts into the
    # hovering UAV's ellipsoid (min d_ij = 0.94 here): the docs/scenarios.md#crossing finding, shown by a static
    # intruder too.
    nmpc = dataclasses.replace(s.nmpc, reciprocal_mode="all", sensing_radius=sensing_radius)
    s = dataclasses.replace(s, nmpc=nmpc)
    res = simulate(s, make_backend)
    d12 = np.linalg.norm((res.x[:, 0, :3] - res.x[:, 1, :3]) / np.asarray(s.nmpc.theta), axis=1)
    return res, d12, pos


def test_a_hovering_failed_uav_holds_its_place_and_is_avoided():
    res, d12, pos = _pass_a_hovering_uav(6.0)
    assert res.info["stopped_uav"] == 2 and res.info["stop_mode"] == "hover"
    drift = np.linalg.norm(res.x[:, 1, :3] - np.asarray(pos[1]), axis=1)
    assert drift.max() < 0.05  # m: a PD hold from rest only corrects the model/plant (Euler/RK4) difference
    assert d12.min() > 1.0  # the other UAV sensed the hovering one and went around it
    assert res.x[-1, 0, 0] > 5.0  # ... and got past
    assert not res.failed[:, 1].any() and np.all(res.iterations[:, 1] == 0)  # its discarded NMPC: not counted
    _, blind, _ = _pass_a_hovering_uav(0.1)  # the same flight when UAV 1 cannot sense it
    assert blind.min() < 0.5


def test_a_uav_failing_in_flight_brakes_and_hovers_where_it_failed():
    s = tiny([(0.0, 0.0, 1.5)], [(0, 0, 0)], [], v_star=(1.0, 0, 0), duration=6.0, stop_uav=1, stop_time=1.5)
    res = simulate(s, make_backend)
    k0 = res.info["stop_step"]
    hold = res.x[k0, 0, :3]
    assert np.linalg.norm(res.x[k0, 0, 3:6]) > 0.5  # it was flying when it failed
    p_end, v_end = res.x[-1, 0, :3], res.x[-1, 0, 3:6]
    # critically damped PD (omega = 1.41 rad/s): after 4.5 s = 6.4 / omega the error is < 1 % of the overshoot
    assert np.linalg.norm(v_end) < 0.05 and np.linalg.norm(p_end - hold) < 0.1
    assert np.max(res.x[k0:, 0, 0] - hold[0]) < 1.0  # braked within a metre
    np.testing.assert_array_equal(res.z[k0 + 1:, 0], np.broadcast_to(hold, res.z[k0 + 1:, 0].shape))


def test_a_dropped_out_uav_freezes_and_leaves_the_formation():
    pos = [(0.0, 3.0, 1.5), (0.0, 0.0, 1.5), (1.0, -3.0, 1.5)]
    off = [(0.0, 1.5, 0.0), (0.0, 0.0, 0.0), (0.0, -1.5, 0.0)]
    edges = [(1, 2), (1, 3), (2, 3)]  # UAV 3 hears 1 and 2
    s = tiny(pos, off, edges, v_star=(0.5, 0, 0), duration=1.5, stop_uav=2, stop_time=0.5,
             stop_mode="dropout")
    res = simulate(s, make_backend)
    k0 = res.info["stop_step"]
    assert k0 == 10
    after = res.x[k0 + 1:, 1]
    np.testing.assert_array_equal(after, np.broadcast_to(after[0], after.shape))
    np.testing.assert_array_equal(res.x[k0 + 1:, 1, 3:6], 0.0)  # a static obstacle
    np.testing.assert_array_equal(res.x[k0 + 1, 1, :3], res.x[k0, 1, :3])  # frozen where it failed
    for k in (k0, k0 + 5, len(res.u) - 1):  # UAV 3's formation input: from UAV 1 only after the dropout
        p, v = res.x[k, :, :3], res.x[k, :, 3:6]
        rel_off = np.asarray(off[2]) - np.asarray([off[0]])
        expect = reference.formation_input_local(p[[0]] - p[2], [1.0], rel_off, v[2], s.law.gamma,
                                                 s.scenario.v_star)
        np.testing.assert_allclose(res.u_f[k, 2], expect, atol=1e-12)  # same arithmetic up to summation order
    before = k0 - 1
    p, v = res.x[before, :, :3], res.x[before, :, 3:6]
    rel_off = np.asarray(off[2]) - np.asarray([off[0], off[1]])
    with_2 = reference.formation_input_local(p[[0, 1]] - p[2], [1.0, 1.0], rel_off, v[2], s.law.gamma,
                                             s.scenario.v_star)
    np.testing.assert_allclose(res.u_f[before, 2], with_2, atol=1e-12)  # ... and from both before it


def test_a_dropout_that_would_break_the_spanning_tree_is_refused():
    pos = [(0.0, 3.0, 1.5), (0.0, 0.0, 1.5), (0.0, -3.0, 1.5)]
    s = tiny(pos, [(0, 0, 0)] * 3, [(1, 2), (2, 3)], stop_uav=2, stop_time=1.0, stop_mode="dropout")
    with pytest.raises(ConfigError, match="without UAV 2 the graph of phases\\[0\\] \\(tiny\\) has no "
                                          "directed spanning"):
        faults.StopFault.from_scenario(s)
    for bad, msg in ((4, "UAV 4 does not exist"), (-1, "expected a UAV id")):
        with pytest.raises(ConfigError, match=msg):
            faults.StopFault.from_scenario(with_faults(s, stop_uav=bad, stop_mode="hover"))


def test_without_uav_removes_only_its_out_edges():
    g = Digraph.from_edges(4, [(1, 2), (2, 3), (3, 2), (1, 4), (2, 4)])
    assert set(faults.without_uav(g, 1).edges) == {(1, 2), (3, 2), (1, 4)}


def test_hover_hold_input_brakes_towards_the_hold_point():
    params = load_scenario(SHORT).model.params()
    x = np.zeros(9)
    x[:3] = [1.0, 0.0, 1.5]
    x[3] = 1.0  # flying +x at 1 m/s, past the hold point at the origin
    u = faults.hover_hold_input(x, np.array([0.0, 0.0, 1.5]), params)
    assert u[2] < 0  # pitch back (theta_ref < 0 accelerates -x)
    assert np.all(u >= params.u_min) and np.all(u <= params.u_max)
    hover = faults.hover_hold_input(np.r_[0.0, 0.0, 1.5, np.zeros(6)], np.array([0.0, 0.0, 1.5]), params)
    np.testing.assert_allclose(hover, [params.g, 0, 0, 0], atol=1e-12)  # at rest on the hold point: hover


# ---------------------------------------------------------------------------------- gust


def test_gust_profile_is_a_one_minus_cosine_with_the_given_peak():
    g = faults.Gust(start=1.0, duration=2.0, accel=(0.0, 3.0, 0.0))
    np.testing.assert_array_equal(g.accel_at([0.5, 1.0, 3.0, 3.5]), 0.0)
    np.testing.assert_allclose(g.accel_at(2.0), [0, 3.0, 0], atol=1e-15)
    t = np.linspace(1.0, 3.0, 20001)
    # the trapezoid rule on a smooth periodic integrand is accurate to rounding
    assert np.trapezoid(g.accel_at(t)[:, 1], t) == pytest.approx(3.0 * 2.0 / 2, rel=1e-9)
    assert g.active(0.0, 1.05) and not g.active(3.0, 3.05) and not g.active(0.0, 1.0)


def test_disturbed_step_integrates_the_plant_with_the_gust():
    params = load_scenario(SHORT).model.params()
    g = faults.Gust(start=0.0, duration=1.0, accel=(1.0, -2.0, 0.5))
    x0 = np.array([0.0, 0.0, 1.5, 0.3, 0.0, 0.0, 0.05, -0.02, 0.0])
    u = np.array([10.0, 0.1, -0.05, 0.02])
    step = faults.disturbed_step(x0, u, 0.05, params, 0.4, g, "rk4", 5)

    def rhs(t, y):
        d = dynamics.f(y, u, params)
        d[3:6] += g.accel_at(t)
        return d

    ref = solve_ivp(rhs, (0.4, 0.45), x0, rtol=1e-12, atol=1e-12).y[:, -1]
    # RK4, dt = 0.01 s: the attitude lag (tau = 0.116 s) has local error ~ (dt/tau)^5 / 120 = 4e-8 of its
    # 0.03 rad swing per sub-step, ~6e-9 over five; everything else is smoother
    np.testing.assert_allclose(step, ref, rtol=0, atol=2e-8)
    np.testing.assert_allclose(faults.disturbed_step(x0, u, 0.05, params, 0.4, g, "euler"),
                               x0 + 0.05 * rhs(0.4, x0), atol=1e-15)


def test_a_gust_pushes_the_swarm_along_it():
    pos = [(0.0, 1.5, 1.5), (0.0, -1.5, 1.5)]
    off = [(0.0, 1.5, 0.0), (0.0, -1.5, 0.0)]
    calm = simulate(tiny(pos, off, [(1, 2)], duration=2.0), make_backend)
    windy = simulate(tiny(pos, off, [(1, 2)], duration=2.0, gust_start=0.2, gust_duration=1.0,
                          gust_accel=(0.0, 3.0, 0.0)), make_backend)
    dy_calm = np.abs(calm.x[:, :, 1] - calm.x[0, :, 1]).max()
    dy_windy = (windy.x[:, :, 1] - windy.x[0, :, 1]).max(axis=0)
    assert dy_calm < 0.01  # m: hovering in calm air
    # an uncontrolled UAV would drift 3 m/s^2 x 1 s^2 / 2 = 1.5 m by the end of the gust; the NMPC fights back
    assert np.all(dy_windy > 0.05) and np.all(dy_windy < 1.5)
    assert math.isclose(windy.x[0, 0, 1], 1.5)


def test_gust_settings_are_checked():
    s = tiny([(0, 0, 1.5)], [(0, 0, 0)], [], gust_start=1.0, gust_duration=-1.0, gust_accel=(1.0, 0, 0))
    with pytest.raises(ConfigError, match="gust_start / gust_duration"):
        faults.Gust.from_scenario(s)
    assert faults.Gust.from_scenario(with_faults(s, gust_duration=1.0, gust_accel=(0, 0, 0))) is None
