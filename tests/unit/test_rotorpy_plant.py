"""RotorPy's Crazyflie behind the Plant protocol: conventions, hover, faults and the config switch.

RotorPy is the optional [vehicle] extra; `make test` installs it, so these tests run in CI.
"""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rotorpy")

from repro.core import attitude  # noqa: E402
from repro.core.faults import Gust  # noqa: E402
from repro.core.plant import Plant  # noqa: E402
from repro.core.wind import Wind  # noqa: E402
from repro.errors import ConfigError  # noqa: E402
from repro.io.config import load_scenario
from repro.sim.rotorpy_plant import RotorPyPlant  # noqa: E402
from repro.sim.simulate import make_plant, simulate  # noqa: E402
from repro.solvers.osqp_backend import make_backend  # noqa: E402

G = 9.81


def _fly(plant, u, steps, x0=None):
    x0 = np.zeros((plant.n_agents, 9)) if x0 is None else x0
    x = plant.reset(x0)
    for k in range(steps):
        x = plant.step(u, k * plant.h)
    return x


def test_is_a_plant_and_hovers():
    plant = RotorPyPlant(0.05, 2)
    assert isinstance(plant, Plant)
    x0 = np.zeros((2, 9))
    x0[:, :3] = [[0, 0, 1], [2, 0, 1]]
    x = _fly(plant, np.tile([G, 0, 0, 0], (2, 1)), 20, x0)
    # hover thrust g x mass (RotorPy's g = 9.81): 1 s of hover moves less than 1 mm
    assert np.allclose(x[:, :3], x0[:, :3], atol=1e-3) and np.allclose(x[:, 3:], 0, atol=1e-3)


def test_conventions_match_the_model():
    """phi_ref > 0 rolls right-wing-down: R e3 = (s_psi s_phi, -c_psi s_phi, ..) pushes -y; theta_ref > 0 pushes +x;
    psi_dot_ref > 0 turns the yaw up. Signs and magnitudes as the model's eq. (1) says, independently of our code."""
    plant = RotorPyPlant(0.05, 1)
    x = _fly(plant, np.array([[G, 0.1, 0.0, 0.0]]), 20)
    assert x[0, 6] == pytest.approx(0.1, abs=0.01) and x[0, 4] < -0.5 and abs(x[0, 3]) < 0.01
    x = _fly(plant, np.array([[G, 0.0, 0.1, 0.0]]), 20)
    assert x[0, 7] == pytest.approx(0.1, abs=0.01) and x[0, 3] > 0.5
    x = _fly(plant, np.array([[G, 0.0, 0.0, 0.1]]), 40)
    assert x[0, 8] == pytest.approx(0.2, abs=0.03)  # 2 s at 0.1 rad/s, behind by RotorPy's yaw lag


def test_state_is_the_measurement_path_of_rotorpys_own_state():
    plant = RotorPyPlant(0.05, 1)
    x = _fly(plant, np.array([[G + 1, 0.05, -0.08, 0.1]]), 10)
    st = plant._states[0]
    assert np.array_equal(x[0], attitude.model_state(st["x"], st["v"], st["q"], x[0, 8]))


def test_wind_and_freeze():
    w = Wind(mean=np.array([1.5, 0.0, 0.0]), gusts=np.zeros((2, 3)), dt=1.0)
    plant = RotorPyPlant(0.05, 2, wind=w)
    plant.reset(np.zeros((2, 9)))
    hold = np.array([5.0, 5.0, 1.0, 0.3, 0, 0, 0, 0, 0])
    plant.freeze(1, hold)
    for k in range(20):
        x = plant.step(np.tile([G, 0, 0, 0], (2, 1)), k * 0.05)
    assert x[0, 3] > 0.05  # rotor drag on the air-relative velocity pushes it downwind
    assert np.array_equal(x[1, :3], hold[:3]) and not x[1, 3:6].any()


def test_gust_is_added_to_the_velocity():
    """A 1 s "1 - cos" gust of peak 1 m/s^2 adds integral(a) = 0.5 m/s, less what the rotor drag (0.24 1/s,
    identified) takes back over about a second (at most ~25 %)."""
    plant = RotorPyPlant(0.05, 1, gust=Gust(start=0.0, duration=1.0, accel=(1.0, 0.0, 0.0)))
    x = _fly(plant, np.array([[G, 0.0, 0.0, 0.0]]), 20)
    assert 0.375 < x[0, 3] < 0.5 and abs(x[0, 4]) < 1e-3


def test_config_selects_rotorpy_and_checks_its_step():
    s = load_scenario("configs/vehicle/hexagon.toml")
    assert s.plant.kind == "rotorpy" and isinstance(make_plant(s), RotorPyPlant)
    with pytest.raises(ConfigError, match="plant.dt"):
        load_scenario("configs/vehicle/hexagon.toml", overrides=["plant.dt=0.03"])
    with pytest.raises(ConfigError, match="plant.kind"):
        load_scenario("configs/vehicle/hexagon.toml", overrides=["plant.kind=gazebo"])


def test_closed_loop_short_flight_on_rotorpy():
    """0.5 s of the vehicle hexagon: every fault path runs through the RotorPy plant."""
    s = load_scenario("configs/vehicle/hexagon.toml", overrides=[
        "sim.duration=0.5", "scenario.snapshot_times=[]", "faults.position_noise_std=0.005",
        "faults.delay_steps=1", "faults.delay_compensation=true", "faults.drop_probability=0.1",
        "faults.wind_velocity=[1.0, 0.0, 0.0]", "faults.wind_gust_std=[0.25, 0.25, 0.1]",
        "faults.gust_duration=0.3", "faults.gust_accel=[0.0, 1.0, 0.0]",
        "faults.stop_uav=2", "faults.stop_time=0.2", "faults.stop_mode=dropout"])
    r = simulate(s, make_backend)
    assert r.x.shape == (11, 7, 9) and np.all(np.isfinite(r.x)) and not r.failed.any()
    assert np.array_equal(r.x[-1, 1, :3], r.x[4, 1, :3])  # the dropped-out UAV stays where it failed


def test_telemetry_reports_rotor_saturation_and_the_thrust_delivered():
    """At hover nothing clips and the rotors deliver g; asked for more than the rotors can give (RotorPy's
    Crazyflie: 4 x k_eta x 2500^2 / 0.03 kg = 19.2 m/s^2), every native step clips and the delivered thrust
    stays at that physical limit, below the command."""
    plant = RotorPyPlant(0.05, 1)
    x0 = np.zeros((1, 9))
    x0[0, 2] = 1.0
    plant.reset(x0)
    plant.step(np.array([[G, 0, 0, 0]]), 0.0)
    tel = plant.telemetry()
    assert tel["rotor_clipped"][0] == 0.0 and abs(tel["thrust_delivered"][0] - G) < 1e-3
    assert tel["rotor_speed"].shape == (1, 4)
    p = plant.params
    limit = 4 * p["k_eta"] * p["rotor_speed_max"] ** 2 / p["mass"]
    for k in range(10):
        plant.step(np.array([[30.0, 0, 0, 0]]), 0.05 * (k + 1))
    tel = plant.telemetry()
    assert tel["rotor_clipped"][0] == 1.0
    assert limit - 0.5 < tel["thrust_delivered"][0] <= limit + 1e-9 < 30.0
    assert np.allclose(tel["rotor_speed"], p["rotor_speed_max"], rtol=1e-3)


@pytest.mark.parametrize("airframe", ["crazyflie", "crazyflie_brushless", "hummingbird", "px4_sih_quadx"])
def test_every_airframe_hovers_at_g(airframe):
    from repro.sim.rotorpy_plant import airframe_params

    plant = RotorPyPlant(0.05, 1, params=airframe_params(airframe))
    x0 = np.zeros((1, 9))
    x0[0, 2] = 1.0
    x = _fly(plant, np.array([[G, 0, 0, 0]]), 10, x0)  # 0.5 s
    assert np.allclose(x[0, :3], x0[0, :3], atol=2e-3) and abs(plant.telemetry()["thrust_delivered"][0] - G) < 0.05


def test_plant_params_override_the_airframe_and_bad_ones_are_one_line(tmp_path):
    from repro.sim.rotorpy_plant import airframe_params

    p = airframe_params("crazyflie", {"mass": 0.036, "tau_m": 0.09})
    assert p["mass"] == 0.036 and p["tau_m"] == 0.09 and p["kp_att"] == 310
    for overrides, expected in (({"mas": 1.0}, "plant.params.mas: expected one of the crazyflie airframe's scalar"),
                                ({"tau_m": 0.0}, "plant.params.tau_m: expected > 0, got 0.0"),
                                ({"rotor_speed_min": 3000.0}, "plant.params.rotor_speed_min: expected < "
                                                              "rotor_speed_max")):
        with pytest.raises(ConfigError) as exc:
            airframe_params("crazyflie", overrides)
        assert str(exc.value).startswith(expected) and "\n" not in str(exc.value)
    # a parameter file is data: a TOML fragment with [plant.params], included by a config
    (tmp_path / "heavy.toml").write_text("[plant.params]\nmass = 0.036\ntau_m = 0.09\n")
    cfg = tmp_path / "s.toml"
    cfg.write_text('extends = "../../configs/vehicle/hexagon.toml"\ninclude = ["heavy.toml"]\n'.replace(
        "../../configs", str(Path(__file__).resolve().parents[2] / "configs")))
    s = load_scenario(cfg)
    assert s.plant.params == {"mass": 0.036, "tau_m": 0.09} and make_plant(s).params["mass"] == 0.036
    cfg.write_text(cfg.read_text() + '[plant]\nairframe = "f16"\n')
    with pytest.raises(ConfigError, match="plant.airframe"):
        load_scenario(cfg)
