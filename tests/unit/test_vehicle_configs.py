"""The vehicle flights and their sweeps: one set of settings, the identified fragment as `repro identify` writes it,
the hardware-like Monte Carlo's generator, the pair margin, and the trace figure drawn from a saved run."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from repro.cli import main
from repro.core.scenario import NMPCConfig
from repro.errors import DataFormatError
from repro.experiments.generators import random_scenario
from repro.io.config import load_scenario
from repro.io.sweep_config import load_sweep
from repro.io.tomlfile import read_toml

ROOT = Path(__file__).resolve().parents[2]
VEHICLE = ROOT / "configs" / "vehicle"
FLIGHTS = ("hexagon", "letters", "hardware", "crossing", "hexagon_crosswind")
SWEEPS = ("monte_carlo_rotorpy", "monte_carlo_rotorpy_hardware", "hardware_noise_rotorpy")


def _controller(s):
    """Everything but the scenario: the vehicle, its model, the NMPC and the reference model's leash."""
    return (s.plant, s.model, dataclasses.replace(s.nmpc, theta=(0, 0, 0), q_diag=(0,) * 9), s.law.leash,
            s.faults.delay_compensation, s.solver)


def test_every_vehicle_flight_and_sweep_flies_one_set_of_settings():
    ref = _controller(load_scenario(VEHICLE / "hexagon.toml"))
    for name in FLIGHTS:
        s = load_scenario(VEHICLE / f"{name}.toml")
        assert s.plant.kind == "rotorpy" and s.law.leash > 0 and s.nmpc.obstacle_margin > 0.03
        assert _controller(s)[0] == ref[0] and _controller(s)[3:] == ref[3:]
        assert s.nmpc.input_delay == ref[2].input_delay and s.nmpc.obstacle_margin == ref[2].obstacle_margin
        assert (s.nmpc.du_diag, s.nmpc.m_r, s.nmpc.reciprocal_mode) == (ref[2].du_diag, ref[2].m_r, ref[2].reciprocal_mode)
    for name in SWEEPS:  # a sweep sets scenario and fault axes, never a controller setting
        spec = load_sweep(ROOT / "configs" / "sweeps" / f"{name}.toml")
        keys = list(spec.fixed) + [a.name for a in spec.axes]
        assert not [k for k in keys if k.split(".")[0] in ("nmpc", "model", "law", "plant", "solver")], name


def test_the_vehicle_flies_the_osqp_settings_its_flights_were_flown_with():
    """Every RotorPy flight of docs/vehicle.md ran OSQP with Ruiz scaling 2 and the full budget after an unsolved QP;
    base.toml's faster settings (issue 21) are not flown on the vehicle yet, so the vehicle configs keep the old ones
    (a paper scenario, by contrast, takes base.toml's)."""
    for name in FLIGHTS:
        sv = load_scenario(VEHICLE / f"{name}.toml").solver
        assert (sv.backend, sv.scaling, sv.max_iter_after_fallback) == ("osqp", 2, sv.max_iter), name
    paper = load_scenario(ROOT / "configs" / "scenarios" / "hexagon.toml").solver
    assert paper.scaling == 0 and paper.max_iter_after_fallback < paper.max_iter


def test_the_shipped_fragment_is_what_identify_writes():
    """configs/vehicle/crazyflie.toml below its header is `repro identify`'s output, value for value."""
    shipped = read_toml(VEHICLE / "crazyflie.toml")
    assert shipped["plant"] == {"kind": "rotorpy", "airframe": "crazyflie", "aero": True, "dt": 0.01}
    nm = shipped["nmpc"]
    # the tube: 0.03 + horizontal misprediction over 2 h + dead time; the pair part 2 x the worse axis
    text = (VEHICLE / "crazyflie.toml").read_text()
    horizontal = float(text.split("horizontal position misprediction over 2 h + dead time = ")[1].split("(")[1].split(")")[0])
    vertical = float(text.split("pair_margin = ")[1].split("vertical ")[1].split(")")[0])
    assert nm["obstacle_margin"] == pytest.approx(0.03 + horizontal, abs=1e-4)
    assert nm["pair_margin"] == pytest.approx(2 * max(horizontal, vertical), abs=1e-4) and 0 < nm["pair_margin"] < 0.05
    assert nm["du_diag"] == [20, 1000, 1000, 50]  # written because the attitude response rings


@pytest.mark.slow
def test_steptest_identify_reproduces_the_shipped_fragment(tmp_path):
    pytest.importorskip("rotorpy")
    st = tmp_path / "steptest"
    assert main(["steptest", "configs/scenarios/hexagon.toml", "--set", 'plant.kind="rotorpy"', "--out", str(st)]) == 0
    assert main(["identify", str(st), "--toml", str(tmp_path / "id.toml")]) == 0
    fresh, shipped = read_toml(tmp_path / "id.toml"), read_toml(VEHICLE / "crazyflie.toml")
    assert fresh == shipped


def test_jittered_start_keeps_the_room():
    base = load_scenario(VEHICLE / "hardware.toml")
    rng = np.random.default_rng(0)
    for _ in range(20):
        data = random_scenario(base, rng, positions={"kind": "jitter", "jitter": 0.1}, fit_box=False)
        p0 = np.asarray(data["scenario"]["initial_positions"])
        move = p0 - np.asarray(base.scenario.initial_positions)
        assert np.all(np.abs(move[:, :2]) <= 0.1) and np.all(move[:, 2] == 0) and np.any(move != 0)
        assert data["scenario"]["p_max"] == list(base.scenario.p_max)
    with pytest.raises(Exception, match="jitter"):
        random_scenario(base, rng, positions={"kind": "jitter", "jitter": 0.1, "x": 1}, fit_box=False)


def test_pair_margin_widens_the_controller_ellipsoid_only():
    from repro.core.dynamics import QuadrotorParams
    from repro.core.rti import RTIController
    from repro.core.scenario import SolverConfig
    from repro.solvers import make_backend

    def theta_tilde(**kw):
        return RTIController(batch=1, params=QuadrotorParams(), nmpc=NMPCConfig(**kw), solver=SolverConfig(),
                             p_min=[-9] * 3, p_max=[9] * 3, v_max=2.5, n_obstacles=1, n_neighbours=1,
                             backend_factory=make_backend).theta_tilde

    assert NMPCConfig().pair_margin == 0.0
    wide, paper = theta_tilde(pair_margin=0.07), theta_tilde()
    assert np.allclose(wide[0] - paper[0], 0.07)  # stage 0: the ellipsoid itself, each semi-axis + the margin
    assert np.all(wide[1:] > paper[1:])  # later stages: that ellipsoid's outer approximation with the error ball


def test_trace_figure_is_drawn_from_a_saved_run_and_refuses_one_without_a_trace(tmp_path, capsys):
    from repro.io.results import save_run
    from repro.sim.simulate import simulate

    s = load_scenario(ROOT / "configs" / "hexagon_short.toml", ["sim.duration=0.5", "sim.trace=true", "scenario.snapshot_times=[0.0]"])
    res = simulate(s)
    assert {"obstacle_slack", "obstacle_dual", "p_lin1", "p_plan1"} <= set(res.trace)
    assert main(["trace", str(save_run(tmp_path / "r", res, s)), "--uav", "1", "--out", str(tmp_path)]) == 2
    assert "rotor_speed" in capsys.readouterr().err  # the model plant reports no rotors
    K, n = res.u.shape[:2]
    res.trace |= {"rotor_speed": np.full((K, n, 4), 1800.0), "rotor_clipped": np.zeros((K, n)),
                  "thrust_delivered": np.full((K, n), 9.81)}
    assert main(["trace", str(save_run(tmp_path / "r2", res, s)), "--uav", "2", "--out", str(tmp_path)]) == 0
    assert (tmp_path / f"trace_{s.name}_uav2.png").stat().st_size > 10_000
    with pytest.raises(DataFormatError, match="--uav"):
        from repro.plotting.vehicle import vehicle_trace
        vehicle_trace(s, res, 99)
