"""Wind: the Dryden-type turbulence's statistics, its seeding, and drag on the air-relative velocity."""

import numpy as np
import pytest

from repro.core.dynamics import QuadrotorParams
from repro.core.plant import ModelPlant
from repro.core.wind import Wind
from repro.io.config import load_scenario
from repro.sim.simulate import make_plant

HEX = "configs/scenarios/hexagon.toml"


def test_turbulence_has_the_dryden_variance_and_correlation():
    sigma, tc, dt = np.array([0.25, 0.5, 0.1]), 0.8, 0.01
    w = Wind.sample([1.0, 0.0, 0.0], sigma, tc, duration=4000.0, seed=1, dt=dt)
    g = w.gusts
    # 4e5 samples with correlation time 80 samples: ~5000 independent ones, so the sample std is within
    # ~1 % (3 sigma ~ 3 / sqrt(2 * 5000)); 4 % is a safe bound that still catches a wrong sqrt(1 - a^2)
    assert np.allclose(g.std(axis=0), sigma, rtol=0.04)
    lag = int(round(tc / dt))
    rho = np.mean(g[:-lag] * g[lag:], axis=0) / g.var(axis=0)
    assert np.allclose(rho, np.exp(-1.0), atol=0.03)  # autocorrelation exp(-|tau| / T_c) at tau = T_c
    assert np.allclose(w.velocity_at(0.0), [1.0, 0.0, 0.0] + g[0])
    assert np.allclose(w.velocity_at(0.015), [1.0, 0.0, 0.0] + 0.5 * (g[1] + g[2]))  # linear between samples


def test_wind_is_seeded_from_the_config_and_off_by_default():
    s = load_scenario(HEX)
    assert Wind.from_scenario(s) is None
    on = ["faults.wind_velocity=[1.0, 0.0, 0.0]", "faults.wind_gust_std=[0.25, 0.25, 0.1]"]
    a, b = (Wind.from_scenario(load_scenario(HEX, overrides=on)) for _ in range(2))
    c = Wind.from_scenario(load_scenario(HEX, overrides=on + ["scenario.seed=5"]))
    assert np.array_equal(a.gusts, b.gusts) and not np.array_equal(a.gusts, c.gusts)


def test_model_plant_drifts_with_the_wind():
    """Level hover thrust in a steady wind: v' = -D (v - w), so v -> w with time constant 1/d."""
    params = QuadrotorParams()
    w = np.array([1.0, -0.5, 0.2])
    wind = Wind(mean=w, gusts=np.zeros((2, 3)), dt=1.0)
    plant = ModelPlant(params, 0.05, 1, wind=wind)
    plant.reset(np.zeros((1, 9)))
    u = np.array([[params.g, 0.0, 0.0, 0.0]])
    for k in range(1200):  # 60 s
        x = plant.step(u, 0.05 * k)
    expect = w * (1 - np.exp(-params.drag_array * 60.0))  # closed form of the linear ODE from v(0) = 0
    assert x[0, 3:6] == pytest.approx(expect, abs=1e-6)  # RK4 at h/5 = 0.01 s: error far below 1e-6


def test_make_plant_passes_the_wind_to_the_model():
    s = load_scenario(HEX, overrides=["faults.wind_velocity=[2.0, 0.0, 0.0]"])
    plant = make_plant(s)
    x0 = np.zeros((s.n_agents, 9))
    plant.reset(x0)
    x = plant.step(np.tile([s.model.g, 0.0, 0.0, 0.0], (s.n_agents, 1)), 0.0)
    assert np.all(x[:, 3] > 0)  # pushed downwind
