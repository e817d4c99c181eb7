"""A ``--dry-run`` refuses what the run refuses: the same checks, the same one line, exit status 2.

Every subcommand with a ``--dry-run`` option is listed here, and each bad input is given to the real command and
to its dry run, which must both refuse it with the identical line; a dry run that passes writes nothing.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from repro.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[2]
SMOKE = str(ROOT / "configs/sweeps/smoke.toml")
TRIANGLE = str(ROOT / "configs/fly/triangle.toml")
#: the subcommands that have a --dry-run, and what it means for each
DRY_RUN_COMMANDS = {"sweep": "every check of the run, then the list of runs; nothing written or run",
                    "fly": "the whole flight with motor command 0 on every setpoint"}


def _refusal(capsys, argv: list[str]) -> str:
    assert main(argv) == 2, f"accepted: {argv}"
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


def test_every_dry_run_option_is_covered_here():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    with_dry_run = {name for name, p in sub.choices.items() if any("--dry-run" in a.option_strings
                                                                  for a in p._actions)}
    assert with_dry_run == set(DRY_RUN_COMMANDS)


def _sweep_cases(tmp: Path) -> dict[str, list[str]]:
    a_file = tmp / "a_file"
    a_file.write_text("not a directory\n")
    locked = tmp / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    return {
        "--out an existing file": ["--out", str(a_file)],
        "--out under a file": ["--out", str(a_file / "sweep")],
        "--out in a folder without write permission": ["--out", str(locked / "sweep")],
        "--out a device": ["--out", os.devnull],
        "--workers 0": ["--out", str(tmp / "o"), "--workers", "0"],
        "--workers -2": ["--out", str(tmp / "o"), "--workers", "-2"],
        "--scheduler without a protocol": ["--out", str(tmp / "o"), "--scheduler", "localhost:8786"],
    }


SWEEP_CASES = ["--out an existing file", "--out under a file", "--out in a folder without write permission",
               "--out a device", "--workers 0", "--workers -2", "--scheduler without a protocol"]
FLY_CASES = ["--out an existing file", "--out under a file", "--out a device", "--out holding a flight log",
             "no --out", "--link radio without robots", "--fast with a real motion-capture system",
             "a replayed log that is missing"]


@pytest.mark.parametrize("case", SWEEP_CASES)
def test_sweep_dry_run_refuses_what_the_run_refuses(tmp_path, capsys, case):
    if case == "--scheduler without a protocol":
        pytest.importorskip("dask.distributed")
    if case == "--out in a folder without write permission" and os.geteuid() == 0:
        pytest.skip("root writes into a read-only folder")
    cases = _sweep_cases(tmp_path)
    assert set(cases) == set(SWEEP_CASES)
    argv = ["sweep", SMOKE, *cases[case], "--no-progress", "--no-figures"]
    before = sorted(p.name for p in tmp_path.iterdir())
    dry = _refusal(capsys, [*argv, "--dry-run"])
    real = _refusal(capsys, argv)
    assert dry == real and dry.startswith("repro sweep: error: ")
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # neither wrote anything on the way


def test_a_sweep_dry_run_that_passes_writes_nothing(tmp_path, capsys):
    out = tmp_path / "new" / "sweep"
    assert main(["sweep", SMOKE, "--out", str(out), "--dry-run"]) == 0
    assert f"4 runs (0 duplicate parameter sets merged), 0 finished in {out}" in capsys.readouterr().out
    assert not (tmp_path / "new").exists()


@pytest.fixture
def fly_cases(tmp_path):
    pytest.importorskip("cflib")
    a_file = tmp_path / "a_file"
    a_file.write_text("not a directory\n")
    flown = tmp_path / "flown"
    flown.mkdir()
    (flown / "poses.csv").write_text("an earlier flight\n")
    sim = ["--mocap", "sim", "--link", "sim", "--fast"]
    return {
        "--out an existing file": [*sim, "--out", str(a_file)],
        "--out under a file": [*sim, "--out", str(a_file / "flight")],
        "--out a device": [*sim, "--out", os.devnull],
        "--out holding a flight log": [*sim, "--out", str(flown)],
        "no --out": sim,
        "--link radio without robots": ["--mocap", "vicon", "--link", "radio", "--out", str(tmp_path / "o")],
        "--fast with a real motion-capture system": ["--mocap", "vicon", "--link", "sim", "--fast",
                                                     "--out", str(tmp_path / "o")],
        "a replayed log that is missing": ["--mocap", f"replay:{tmp_path / 'missing.csv'}", "--link", "sim",
                                           "--out", str(tmp_path / "o")],
    }


@pytest.mark.parametrize("case", FLY_CASES)
def test_fly_dry_run_refuses_what_the_flight_refuses(fly_cases, capsys, case):
    assert set(fly_cases) == set(FLY_CASES)
    argv = ["fly", TRIANGLE, *fly_cases[case]]
    dry = _refusal(capsys, [*argv, "--dry-run"])
    real = _refusal(capsys, argv)
    assert dry == real and dry.startswith("repro fly: error: ")
    assert "operating-system error" not in dry  # each named by the check that owns it, not the last resort


def test_output_dir_refuses_an_unwritable_folder_with_and_without_creating(tmp_path, monkeypatch):
    # root may write anywhere, so the permission is taken away where output_dir asks for it
    from repro.errors import ConfigError
    from repro.io import paths

    locked = tmp_path / "locked"
    locked.mkdir()
    real_access = os.access
    monkeypatch.setattr(paths.os, "access", lambda p, mode: Path(p) != locked and real_access(p, mode))
    messages = []
    for create in (False, True):
        for target in (locked, locked / "sweep"):
            with pytest.raises(ConfigError) as err:
                paths.output_dir(target, "--out", create=create)
            messages.append(str(err.value))
    assert messages[:2] == messages[2:]
    assert messages[0] == f"--out {locked}: expected a writable directory, got one without write permission"
    assert messages[1] == f"--out {locked / 'sweep'}: cannot create the directory ({locked} is not writable)"
    assert not (locked / "sweep").exists()
    assert paths.output_dir(tmp_path / "a" / "b", create=False) == tmp_path / "a" / "b"
    assert not (tmp_path / "a").exists()
