"""The plant protocol: the toolkit's model behind it, and a user's own plant in the closed loop."""

import numpy as np

from repro.core import dynamics
from repro.core.plant import ModelPlant, Plant
from repro.io.config import load_scenario
from repro.sim.simulate import make_plant, plant_params, simulate
from repro.solvers.osqp_backend import make_backend

HEX = "configs/scenarios/hexagon.toml"


def test_model_plant_is_a_plant_and_steps_like_rk4():
    s = load_scenario(HEX)
    plant = make_plant(s)
    assert isinstance(plant, Plant)
    rng = np.random.default_rng(0)
    x0 = rng.normal(size=(s.n_agents, 9)) * 0.1
    u = np.tile([9.81, 0.05, -0.02, 0.01], (s.n_agents, 1))
    assert np.array_equal(plant.reset(x0), x0)
    x1 = plant.step(u, 0.0)
    # exact equality: the plant must be the same arithmetic as the integrator it wraps
    assert np.array_equal(x1, dynamics.rk4_step(x0, u, s.nmpc.h, plant_params(s), s.sim.substeps))


def test_frozen_vehicle_stays_at_rest_where_it_failed():
    s = load_scenario(HEX)
    plant = ModelPlant(plant_params(s), s.nmpc.h, 2)
    plant.reset(np.zeros((2, 9)))
    hold = np.array([1.0, 2.0, 3.0, 0.5, 0.5, 0.5, 0.1, 0.0, 0.0])
    plant.freeze(1, hold)
    x = plant.step(np.tile([12.0, 0.2, 0.2, 0.0], (2, 1)), 0.0)
    assert np.array_equal(x[1, :3], hold[:3]) and not x[1, 3:6].any()
    assert x[0, 2] > 0  # the other vehicle still flies (thrust above g)


class RecordingPlant(ModelPlant):
    """A user's plant: the model, counting calls (the loop must reset once, step K times, close once)."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.calls = []

    def reset(self, x0):
        self.calls.append("reset")
        return super().reset(x0)

    def step(self, u, t):
        self.calls.append("step")
        return super().step(u, t)

    def close(self):
        self.calls.append("close")


def test_simulate_drives_a_given_plant_and_records_its_states():
    s = load_scenario(HEX)
    plant = RecordingPlant(plant_params(s), s.nmpc.h, s.n_agents, substeps=s.sim.substeps)
    res = simulate(s, make_backend, steps=5, plant=plant)
    assert plant.calls == ["reset"] + ["step"] * 5 + ["close"]
    ref = simulate(s, make_backend, steps=5)
    assert np.array_equal(res.x, ref.x)
