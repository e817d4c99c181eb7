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
    from repro.fly.flight import FlightOptions
    from repro.fly.signs import check_signs
    from repro.io.config import load_scenario

    lines = check_signs(load_scenario(TRIANGLE), FlightOptions(), hold_s=0.15)
    assert len(lines) == 9 and all("(agrees)" in ln for ln in lines), lines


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


def test_emulated_vehicle_choice_needs_the_emulated_link(tmp_path, capsys):
    err = one_line_error(capsys, ["fly", TRIANGLE, "--mocap", "vicon", "--link", "radio", "--robots", "r.toml",
                                  "--emulate", "rotorpy", "--out", str(tmp_path / "o")])
    assert "--emulate rotorpy: expected --link sim" in err
