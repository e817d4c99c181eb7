"""The horizon reference advanced by the vehicle dead time (``nmpc.input_delay``).

A UAV with a dead time plans from its own state predicted ``input_delay`` ahead; its horizon
reference must start at the same instant, or in steady flight p lags z by v* x input_delay.
Three checks:

- the advanced horizon is the reference model (eq. 3, stepped here by hand) with its positions
  moved by ``lead z_v``, at the first stage the straight line between its samples k and k+1;
- with ``input_delay = 0`` no lead reaches the horizon, and the paper runs are bit-identical to the
  code before the advance (``tests/data/reference_lead/paper_runs_before_lead.npz``: 40 steps of
  ``simulate`` on configs/scenarios/{hexagon,letters}.toml at revision 3539a1b, its ``revision``
  entry; if another change alters the paper runs on purpose, write it again the same way);
- on the toolkit's own model with an injected dead time (a plant defined here), the steady tracking
  lag at constant velocity is v* x dead time without the advance and vanishes with it.
"""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from repro.core import agent, dynamics
from repro.io.config import load_scenario, scenario_from_dict
from repro.sim.simulate import plant_params, simulate
from repro.solvers.osqp_backend import make_backend

ROOT = Path(__file__).resolve().parents[2]
BEFORE = ROOT / "tests" / "data" / "reference_lead" / "paper_runs_before_lead.npz"
BEFORE_SOLVER = {"solver.scaling": 2, "solver.max_iter_after_fallback": 100}


def test_advanced_horizon_moves_the_reference_positions_along_the_reference_velocity(rng):
    n, N, h, lead = 3, 10, 0.05, 0.036
    z, z_v, u_f = rng.normal(size=(3, n, 3))
    params = load_scenario(ROOT / "configs" / "scenarios" / "hexagon.toml").model.params()
    x_ref, u_ref = agent.tracking_reference(z, z_v, u_f, N, h, params, "g", lead)
    # eq. (3) by hand, N steps with u_f held: samples k .. k+N
    zs, vs = [z], [z_v]
    for _ in range(N):
        zs.append(zs[-1] + h * vs[-1])
        vs.append(vs[-1] + h * u_f)
    zs, vs = np.stack(zs, axis=1), np.stack(vs, axis=1)  # (n, N+1, 3)
    # tolerance: a few ulp of the largest term (|z| + (N h) |z_v| ~ 5) in a sum of five
    np.testing.assert_allclose(x_ref[..., :3], zs + lead * z_v[:, None, :], rtol=0, atol=1e-13)
    np.testing.assert_allclose(x_ref[..., 3:6], vs, rtol=0, atol=1e-13)  # velocity reference as at t_k
    # at the first stage that is the reference model's straight line between its samples k and k+1
    np.testing.assert_allclose(x_ref[:, 0, :3], zs[:, 0] + (lead / h) * (zs[:, 1] - zs[:, 0]), rtol=0, atol=1e-13)
    x0, u0 = agent.tracking_reference(z, z_v, u_f, N, h, params, "g")
    np.testing.assert_allclose(x0[..., :3], zs, rtol=0, atol=1e-13)  # no lead: eq. (11) as in the paper
    assert np.array_equal(x_ref[..., 3:], x0[..., 3:]) and np.array_equal(u_ref, u0)  # attitude and inputs
    # row b uses only UAV b's own reference model (locality): change UAV 0's and only its rows move
    z2 = z.copy()
    z2[0] += 1.0
    x2, _ = agent.tracking_reference(z2, z_v, u_f, N, h, params, "g", lead)
    assert np.array_equal(x2[1:], x_ref[1:]) and not np.array_equal(x2[0], x_ref[0])


@pytest.mark.parametrize("name", ["hexagon", "letters"])
def test_without_dead_time_the_paper_runs_are_bit_identical_to_before(name):
    before = np.load(BEFORE)
    steps = before[f"{name}_u"].shape[0]
    # the solver settings the stored runs were made with (scaling and the budget behind a fallback changed since,
    # docs/numerics.md#solver-settings): this test is about the reference lead, not the solver
    s = load_scenario(ROOT / "configs" / "scenarios" / f"{name}.toml", overrides=BEFORE_SOLVER)
    run = simulate(s, make_backend, steps=steps)
    for key in ("x", "u", "z", "z_v", "u_f"):
        assert np.array_equal(getattr(run, key), before[f"{name}_{key}"]), key


def test_without_dead_time_no_lead_reaches_the_horizon(monkeypatch):
    # the property behind the bit-identity: with input_delay = 0 every step builds the paper's horizon (lead 0)
    leads, held = [], agent.tracking_reference

    def spy(*args):
        leads.append(args[7])
        return held(*args)

    monkeypatch.setattr(agent, "tracking_reference", spy)
    simulate(load_scenario(ROOT / "configs" / "hexagon_short.toml"), make_backend, steps=5)
    assert leads == [0.0] * 5


class DeadTimePlant:
    """Eq. (1) by RK4 whose input acts ``dead_time`` [s] (< h) after it is sent: the input of step k
    drives the vehicle over ``[t_k + dead_time, t_(k+1) + dead_time)``."""

    def __init__(self, params, h: float, n_agents: int, dead_time: float):
        self.params, self.h, self.n_agents, self.dead_time = params, h, n_agents, dead_time

    def reset(self, x0):
        self.x, self.u_sent = np.array(x0, dtype=float), None
        return self.x.copy()

    def step(self, u, t):
        u = np.asarray(u, dtype=float)
        pending = u if self.u_sent is None else self.u_sent
        x = dynamics.rk4_step(self.x, pending, self.dead_time, self.params, 5)
        self.x = dynamics.rk4_step(x, u, self.h - self.dead_time, self.params, 5)
        self.u_sent = u.copy()
        return self.x.copy()

    def freeze(self, i, x):
        raise NotImplementedError("no stop fault in this test")

    def close(self):
        pass


DEAD_TIME = 0.036  # s, RotorPy's Crazyflie as identified (docs/vehicle.md)
V_STAR = 1.0  # m/s


def _pair_at_constant_velocity(base: dict) -> dict:
    """Two UAVs starting in formation, flying +x at v* with no obstacles: after the start, steady flight."""
    data = dict(base)
    data["scenario"] = dict(name="pair", description="two UAVs at constant velocity", n_agents=2, seed=0,
                            initial_positions=[[0, 0, 1.5], [0, -1.5, 1.5]], v_star=[V_STAR, 0.0, 0.0],
                            v_max=2.5, p_min=[-2, -7, 0.5], p_max=[60, 7, 3.5], r_uav=0.3, obstacles=[])
    data["sim"] = dict(base["sim"], duration=10.0)
    data["nmpc"] = dict(base["nmpc"], input_delay=DEAD_TIME)
    data["phases"] = [dict(name="pair", t_start=0.0, offsets=[[0, 0, 0], [0, -1.5, 0]], edges=[[1, 2]])]
    return data


def _steady_lag(s) -> float:
    run = simulate(s, make_backend, plant=DeadTimePlant(plant_params(s), s.nmpc.h, 2, DEAD_TIME))
    last = run.t >= run.t[-1] - 1.0  # the last second, 9 s after the start transient
    assert np.allclose(np.linalg.norm(run.x[last, :, 3:6], axis=-1), V_STAR, atol=1e-3)  # constant velocity
    return float(np.linalg.norm(run.x[last, :, :3] - run.z[last], axis=-1).max())


@pytest.fixture(scope="module")
def pair():
    with open(ROOT / "configs" / "base.toml", "rb") as fh:
        return scenario_from_dict(_pair_at_constant_velocity(tomllib.load(fh)))


def test_steady_tracking_lag_vanishes_when_the_reference_leads_by_the_dead_time(pair):
    # Tolerance 0.1 v* t_d = 3.6 mm: without the lead the lag is v* t_d whatever the NMPC's weights (the
    # state it plans from is t_d ahead of the reference it tracks); with it only the start transient
    # (0.7 mm left at 9 s, decaying) and the dead-time prediction's RK4 error (~1e-8 m) remain.
    assert _steady_lag(pair) < 0.1 * V_STAR * DEAD_TIME


def test_without_the_lead_the_vehicle_lags_by_v_star_times_the_dead_time(pair, monkeypatch):
    # the mechanism the lead removes, shown on the same run: the horizon reference held at t_k
    held = agent.tracking_reference
    monkeypatch.setattr(agent, "tracking_reference", lambda *a: held(*a[:7]))  # drop the lead
    # 2 % of the lag: the steady state is reached to 0.1 mm (measured 35.9-36.0 mm)
    assert _steady_lag(pair) == pytest.approx(V_STAR * DEAD_TIME, rel=0.02)
