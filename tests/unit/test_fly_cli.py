"""`repro fly` from the command line: a flight, the sign check, and one-line errors with exit status 2."""

from pathlib import Path

import pytest

pytest.importorskip("cflib")

from repro.cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TRIANGLE = str(ROOT / "configs/fly/triangle.toml")


def one_line_error(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("repro fly: error: ") and "\n" not in err and "Traceback" not in err
    return err


def test_emulated_flight_from_the_cli(tmp_path, capsys):
    out = tmp_path / "flight"
    cfg = tmp_path / "short.toml"
    cfg.write_text(f'extends = "{TRIANGLE}"\n[scenario]\nsnapshot_times = [0.0]\n[sim]\nduration = 2.0\n')
    assert main(["fly", str(cfg), "--mocap", "sim", "--link", "sim", "--fast", "--takeoff-s", "1",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "fly_triangle: flew 40 ticks" in text and '"min_dij"' in text
    for name in ("poses.csv", "commands.csv", "ticks.csv", "events.csv", "meta.json", "replay.toml", "run/run.npz"):
        assert (out / name).is_file(), name
    # the same directory again: refused, nothing overwritten
    before = (out / "poses.csv").read_bytes()
    assert "already holds a flight log" in one_line_error(capsys, ["fly", TRIANGLE, "--mocap", "sim", "--link", "sim",
                                                                   "--fast", "--out", str(out)])
    assert (out / "poses.csv").read_bytes() == before


def test_check_signs_reads_back_every_axis(capsys):
    """On the firmware's conventions every axis of every vehicle agrees (main: OPPOSITE SIGN on pitch and yaw)."""
    assert main(["fly", TRIANGLE, "--mocap", "sim", "--link", "sim", "--check-signs"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 10 and all("(agrees)" in ln for ln in out[:9]), out
    assert out[-1] == "sign check: 9 of 9 lines agree"


def test_check_signs_exits_1_on_a_wrong_axis(tmp_path, capsys):
    robots = tmp_path / "robots.toml"
    robots.write_text('[[robot]]\nname = "cf1"\nuav = 1\nuri = "emu://1"\nyaw_rate_sign = 1.0\n')
    assert main(["fly", str(ROOT / "configs/fly/hover.toml"), "--robots", str(robots), "--mocap", "sim",
                 "--link", "sim", "--check-signs", "--fast"]) == 1
    out = capsys.readouterr().out
    assert "(WRONG SIGN)" in out and out.strip().endswith("do not fly: cf1 props off yaw")


def test_bad_robots_file(tmp_path, capsys):
    robots = tmp_path / "robots.toml"
    robots.write_text('[[robot]]\nname = "cf1"\nuav = 1\nuri = "radio://0/80/2M/E7E7E7E701"\nhover_trim = 70000\n')
    err = one_line_error(capsys, ["fly", TRIANGLE, "--robots", str(robots), "--mocap", "vicon", "--link", "radio",
                                  "--out", str(tmp_path / "o")])
    assert f"{robots}: robot[0].hover_trim: expected an integer in 1000..60000, got 70000" in err
    robots.write_text("\n".join(f'[[robot]]\nname = "cf{i}"\nuav = {i}\nuri = "emu://{i}"' for i in (1, 2, 3)))
    err = one_line_error(capsys, ["fly", TRIANGLE, "--robots", str(robots), "--mocap", "vicon", "--link", "radio",
                                  "--out", str(tmp_path / "o")])
    assert "robot[0].uri: expected a radio:// URI for --link radio, got 'emu://1'" in err


@pytest.mark.parametrize("argv, message", [
    (["--mocap", "sim", "--link", "radio"], "--robots: --link radio needs a robots file"),
    (["--mocap", "kinect", "--link", "sim"], "--mocap: expected one of"),
    (["--mocap", "vicon", "--link", "sim", "--fast"], "--fast: a virtual clock is for emulated vehicles only"),
    (["--mocap", "replay:/nonexistent/log.csv", "--link", "sim"], "/nonexistent/log.csv"),
])
def test_impossible_options(tmp_path, capsys, argv, message):
    assert message in one_line_error(capsys, ["fly", TRIANGLE, *argv, "--out", str(tmp_path / "o")])


def test_simulated_faults_are_refused(tmp_path, capsys):
    cfg = tmp_path / "noisy.toml"
    cfg.write_text(f'extends = "{TRIANGLE}"\n[faults]\nposition_noise_std = 0.01\n')
    err = one_line_error(capsys, ["fly", str(cfg), "--mocap", "sim", "--link", "sim", "--out", str(tmp_path / "o")])
    assert "faults.position_noise_std: a flight takes no simulated faults" in err


@pytest.mark.parametrize("table, message", [
    ("mass_kg = 34", "robot[0].mass_kg: expected a mass the motors can lift with margin (the fit gives 0.623 N at "
                     "60000, so at most 0.049 kg; grams written as kilograms?), got 34.0"),  # 0.743 (60000/65535)^2 N
    ("hover_trim = 4400", "robot[0].hover_trim: expected a motor command whose fitted force is 0.7..1.3 x the weight "
                          "(it gives 0.01 x), got 4400"),
    ("land_battery_v = 3.9", "robot[0].land_battery_v: expected a voltage below min_battery_v = 3.8 V, got 3.9"),
])
def test_physically_impossible_robots_are_refused(tmp_path, capsys, table, message):
    """Finding 7: grams written as kilograms, a trim that never lifts, a landing voltage above take-off's."""
    robots = tmp_path / "robots.toml"
    robots.write_text("\n".join(f'[[robot]]\nname = "cf{i}"\nuav = {i}\nuri = "emu://{i}"' + ("\n" + table if i == 1
                                                                                            else "") for i in (1, 2, 3)))
    err = one_line_error(capsys, ["fly", TRIANGLE, "--robots", str(robots), "--mocap", "sim", "--link", "sim",
                                  "--fast", "--out", str(tmp_path / "o")])
    assert message in err


@pytest.mark.parametrize("value", ["0", "-1", "nan", "31"])
def test_takeoff_duration_must_be_positive(tmp_path, capsys, value):
    err = one_line_error(capsys, ["fly", TRIANGLE, "--mocap", "sim", "--link", "sim", "--fast", "--takeoff-s", value,
                                  "--out", str(tmp_path / "o")])
    assert "--takeoff-s: expected a take-off duration in (0, 30] s" in err


def short_triangle(tmp_path, duration=2.0):
    cfg = tmp_path / "short.toml"
    cfg.write_text(f'extends = "{TRIANGLE}"\n[scenario]\nsnapshot_times = [0.0]\n[sim]\nduration = {duration}\n')
    return str(cfg)


def test_a_flight_in_which_nothing_flew_fails(tmp_path, capsys, monkeypatch):
    """Motors too weak to lift (a third of the assumed map): main ran the scenario to its end on the floor,
    printed "flew 40 ticks" and exited 0. Now the on-board take-off's identity check sees the first body not
    rise, everything is stopped on the floor, and the flight fails."""
    from repro.fly import emulator
    from repro.fly.setpoint import ThrustMap

    real = emulator.EmulatedCrazyflie.__init__

    def weak(self, *a, **kw):
        kw["thrust"] = ThrustMap(coeffs=(0.0, 0.0, 0.743 / 3))
        real(self, *a, **kw)

    monkeypatch.setattr(emulator.EmulatedCrazyflie, "__init__", weak)
    assert main(["fly", short_triangle(tmp_path), "--mocap", "sim", "--link", "sim", "--fast", "--takeoff-s", "1",
                 "--out", str(tmp_path / "f")]) == 1
    out = capsys.readouterr().out
    assert "every vehicle stopped during take-off" in out
    import pandas as pd

    ev = pd.read_csv(tmp_path / "f" / "events.csv")
    assert "did not rise" in ev[ev.kind == "identity_check_failed"].detail.iloc[0]


def test_the_wall_clock_rehearsal_flies(tmp_path, capsys):
    """No --fast: the emulated firmwares stamp setpoints on arrival on the wall clock; on main they stamped
    them with their own lagging time, re-locked thrust and never left the floor (while exiting 0)."""
    from repro.fly.flightlog import max_altitudes

    out = tmp_path / "wall"
    assert main(["fly", short_triangle(tmp_path, 1.0), "--mocap", "sim", "--link", "sim", "--takeoff-s", "1",
                 "--out", str(out)]) == 0
    assert min(max_altitudes(out).values()) > 0.9


@pytest.mark.slow  # ~30 s: RotorPy steps each vehicle at 100 Hz through take-off, formation and landing
def test_a_whole_flight_rehearsed_on_rotorpy(tmp_path, capsys):
    """The emulated firmwares fly RotorPy's Crazyflie (motors, aerodynamics, its own attitude loop): the flight
    is rehearsed on a vehicle the toolkit did not write."""
    pytest.importorskip("rotorpy")
    from repro.fly.flightlog import max_altitudes

    out = tmp_path / "rotorpy"
    assert main(["fly", short_triangle(tmp_path, 1.0), "--mocap", "sim", "--link", "sim", "--sim-vehicle", "rotorpy",
                 "--fast", "--takeoff-s", "1", "--out", str(out)]) == 0
    assert "flew 20 ticks" in capsys.readouterr().out and min(max_altitudes(out).values()) > 0.9
    assert "--sim-vehicle rotorpy: emulated dynamics need --link sim" in one_line_error(
        capsys, ["fly", TRIANGLE, "--mocap", "vicon", "--link", "radio", "--robots", "x.toml", "--sim-vehicle",
                 "rotorpy", "--out", str(tmp_path / "o")])


def test_a_wall_clock_rehearsal_that_cannot_keep_real_time_is_refused(tmp_path, capsys, monkeypatch):
    from repro.fly import emulator

    monkeypatch.setattr(emulator, "physics_cost", lambda params, vehicle="model", steps=30: 0.006)  # RotorPy here
    err = one_line_error(capsys, ["fly", TRIANGLE, "--mocap", "sim", "--link", "sim", "--sim-vehicle", "rotorpy",
                                  "--out", str(tmp_path / "o")])
    assert "--sim-vehicle rotorpy: 3 emulated vehicles need 18.0 ms of physics per 10 ms" in err
    assert not (tmp_path / "o").exists()  # refused before anything was written

