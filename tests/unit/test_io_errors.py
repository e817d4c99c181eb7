"""Every way a file or folder named by the user or by data can be wrong ends in one line and exit 2.

Classes tested (each through ``repro.cli.main`` in-process, as a user would meet it):

- paths derived from data (manifest run names and figure stems, sweep keys) never leave the
  folders the user named (:func:`repro.io.paths.contained`);
- ``--out`` that is a file, ``/dev/null``, or cannot be created, in simulate, replay, sweep,
  export-vicon and figures;
- config files that are missing, a directory, a device, not UTF-8, not TOML (path named once),
  nested too deeply, or at the end of a 1,200-file ``extends`` chain;
- Vicon logs that are a device, with frame numbers of 2**63 or 1e30, positions of 1e308 mm, rates
  of 1e308 or 1e-300 Hz;
- string-valued sweep axes (pandas 3's string dtype) in the figure step;
- the CLI's last resort for OSError / RecursionError / MemoryError.
"""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from repro import cli
from repro.errors import ConfigError
from repro.experiments import sweep, sweep_summary
from repro.io import vicon, vicon_sections
from repro.io.paths import contained

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "configs" / "hexagon_short.toml"
TRACKER = ROOT / "tests" / "data" / "vicon" / "tracker_quaternion.csv"


def run_cli(argv, capsys):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, *needles):
    assert code == 2, err
    assert err.endswith("\n") and err.count("\n") == 1, err  # exactly one line
    assert "Traceback" not in err
    for n in needles:
        assert str(n) in err, (n, err)


# ---------------------------------------------------------------------------------- containment


@pytest.mark.parametrize("name", ["../x", "../../../../x", "a/../../x", "/tmp/x", "", " ", "a\0b"])
def test_names_that_leave_the_root_are_refused(tmp_path, name):
    with pytest.raises(ConfigError, match="stays inside"):
        contained(tmp_path, name, "M.toml: runs[0].name")


def test_names_inside_the_root_are_kept(tmp_path):
    assert contained(tmp_path, "hexagon", "w") == tmp_path / "hexagon"
    assert contained(tmp_path, "sub/run", "w") == tmp_path / "sub" / "run"


def test_a_symlink_out_of_the_root_is_refused(tmp_path):
    root, outside = tmp_path / "root", tmp_path / "outside"
    root.mkdir()
    outside.mkdir()
    (root / "link").symlink_to(outside)
    with pytest.raises(ConfigError, match="stays inside"):
        contained(root, "link/run", "w")


@pytest.mark.parametrize("key", ["name", "stem"])
def test_manifest_names_cannot_write_outside_results_or_out(tmp_path, capsys, key):
    work = tmp_path / "a" / "b" / "c" / "d"
    work.mkdir(parents=True)
    run_name = "../../../../x" if key == "name" else "hexagon"
    stem = "../../../../x" if key == "stem" else "hexagon_traj"
    manifest = work / "m.toml"
    manifest.write_text(f'[[runs]]\nname = "{run_name}"\nconfig = "{SHORT}"\n'
                        f'[[figures]]\nstem = "{stem}"\nkind = "trajectories"\nruns = ["{run_name}"]\n')
    before = set(tmp_path.rglob("*"))
    code, _, err = run_cli(["figures", "--all", "--manifest", manifest, "--out", work / "figs",
                            "--results", work / "results", "--no-progress"], capsys)
    key_path = "runs[0].name" if key == "name" else "figures[0].stem"
    assert_one_line_error(code, err, manifest, key_path, "../../../../x")
    created = set(tmp_path.rglob("*")) - before
    assert all(work in p.parents for p in created), created  # nothing above the folders named


def test_sweep_task_keys_cannot_leave_the_sweep_directory(tmp_path):
    runs, _ = sweep.expand(sweep.load_sweep(_string_axis_sweep(tmp_path)))
    s = runs[0].scenario
    task = {"key": "../../escape", "config": s.to_dict(), "source": s.source, "out": str(tmp_path)}
    with pytest.raises(ConfigError, match="sweep run key: expected a relative name that stays inside"):
        sweep.execute_run(task)
    assert not (tmp_path.parent / "escape").exists()


# ---------------------------------------------------------------------------------- --out


def _bad_outs(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    return {"an existing file": (a_file, "got a file"), "/dev/null": (Path("/dev/null"), "/dev/null"),
            "under a file": (a_file / "sub", "is not a directory")}


@pytest.mark.parametrize("case", ["an existing file", "/dev/null", "under a file"])
@pytest.mark.parametrize("command", ["simulate", "replay", "sweep", "figures"])
def test_bad_out_directory_is_one_line(tmp_path, capsys, command, case):
    out, needle = _bad_outs(tmp_path)[case]
    argv = {"simulate": ["simulate", SHORT, "--out", out, "--no-progress"],
            "replay": ["replay", TRACKER, "--out", out, "--no-figures"],
            "sweep": ["sweep", _string_axis_sweep(tmp_path), "--out", out, "--no-progress"],
            "figures": ["figures", tmp_path, "--out", out]}[command]
    code, _, err = run_cli(argv, capsys)
    assert_one_line_error(code, err, "--out", needle)


@pytest.mark.parametrize("case", ["a directory", "/dev/null", "under a file"])
def test_bad_export_vicon_out_file_is_one_line(tmp_path, capsys, case):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    out = {"a directory": tmp_path, "/dev/null": Path("/dev/null"), "under a file": a_file / "log.csv"}[case]
    code, _, err = run_cli(["export-vicon", tmp_path / "run", "--out", out], capsys)
    assert_one_line_error(code, err, "--out")
    assert Path("/dev/null").is_char_device()  # never replaced by a regular file


@pytest.mark.skipif(not Path("/sys").is_dir(), reason="needs a read-only /sys")
def test_out_that_cannot_be_created_is_one_line(capsys):
    code, _, err = run_cli(["simulate", SHORT, "--out", "/sys/repro-out", "--no-progress"], capsys)
    assert_one_line_error(code, err, "--out /sys/repro-out", "cannot create")


# ---------------------------------------------------------------------------------- config files


def test_config_path_problems_are_one_line(tmp_path, capsys):
    latin1 = tmp_path / "latin1.toml"
    latin1.write_bytes('[scenario]\nname = "caf\xe9"\n'.encode("latin-1"))
    cases = [(tmp_path / "missing.toml", "not found"), (tmp_path, "got a directory"),
             (Path("/dev/zero"), "regular file"), (latin1, "expected UTF-8 text, got the byte 0xe9")]
    for path, needle in cases:
        code, _, err = run_cli(["simulate", path, "--out", tmp_path / "o", "--no-progress"], capsys)
        assert_one_line_error(code, err, path, needle)


def test_toml_syntax_error_names_the_file_once(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("bad.toml").write_text("[scenario\n")
    code, _, err = run_cli(["simulate", "bad.toml", "--out", "o", "--no-progress"], capsys)
    assert_one_line_error(code, err, "not valid TOML")
    assert err.count("bad.toml") == 1, err


@pytest.mark.parametrize("text", ["x = " + "[" * 3000 + "]" * 3000, "x = " + "{a = " * 3000 + "1" + "}" * 3000,
                                  "x = " + "[" * 40 + "]" * 40])
def test_deeply_nested_toml_is_one_line(tmp_path, capsys, text):
    path = tmp_path / "deep.toml"
    path.write_text(text + "\n")
    code, _, err = run_cli(["simulate", path, "--out", tmp_path / "o", "--no-progress"], capsys)
    assert_one_line_error(code, err, path, "nested")


def test_extends_chain_of_1200_files_is_one_line(tmp_path, capsys):
    for k in range(1200):
        (tmp_path / f"c{k}.toml").write_text(f'extends = "c{k + 1}.toml"\n' if k < 1199 else
                                            f'extends = "{SHORT}"\n')
    code, _, err = run_cli(["simulate", tmp_path / "c0.toml", "--out", tmp_path / "o", "--no-progress"], capsys)
    assert_one_line_error(code, err, "c0.toml", "'extends' chain of at most")


def test_a_short_extends_chain_still_works(tmp_path):
    from repro.io.config import load_scenario

    (tmp_path / "a.toml").write_text('extends = "b.toml"\n[nmpc]\nhorizon = 7\n')
    (tmp_path / "b.toml").write_text(f'extends = "{SHORT}"\n[nmpc]\nhorizon = 9\n[law]\ngamma = 1.5\n')
    s = load_scenario(tmp_path / "a.toml")
    assert s.nmpc.horizon == 7 and s.law.gamma == 1.5  # the nearest file wins, the others' values kept
    assert s.scenario.name == load_scenario(SHORT).scenario.name


# ---------------------------------------------------------------------------------- Vicon logs


def _tracker_with(tmp_path, line_index: int, new: str) -> Path:
    lines = TRACKER.read_text().splitlines()
    lines[line_index] = new
    path = tmp_path / "log.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("line_index,new,needle", [
    (6, "9223372036854775808,0,0,0,0,2,0,0,1000", "'9223372036854775808'"),
    (6, "1e30,0,0,0,0,2,0,0,1000", "'1e30'"),
    (6, "2,0,0,0,0,2,0,0,1e308", "TZ| <= 10000 m"),
    (6, "2,0,1e308,0,0,2,0,0,1000", "RX|"),
    (1, "1e308", "rate of section 'Objects'"),
    (1, "1e-300", "rate of section 'Objects'"),
])
def test_absurd_vicon_values_are_one_line(tmp_path, capsys, line_index, new, needle):
    path = _tracker_with(tmp_path, line_index, new)
    code, _, err = run_cli(["replay", path, "--out", tmp_path / "o", "--no-figures"], capsys)
    assert_one_line_error(code, err, f"{path}:{line_index + 1}:", needle)
    assert "-9223372036854775808" not in err


@pytest.mark.parametrize("path", ["/dev/zero", "DIR", "MISSING"])
def test_vicon_log_that_is_no_regular_file_is_one_line(tmp_path, capsys, path):
    path = {"DIR": tmp_path, "MISSING": tmp_path / "none.csv"}.get(path, path)
    code, _, err = run_cli(["replay", path, "--out", tmp_path / "o", "--no-figures"], capsys)
    assert_one_line_error(code, err, path)


def test_chunked_parsing_equals_one_chunk(monkeypatch):
    whole = vicon.read_vicon(TRACKER).frames
    monkeypatch.setattr(vicon_sections, "_CHUNK_CELLS", 2 * 9)  # 2 rows of 9 columns a chunk, the last one short
    pd.testing.assert_frame_equal(vicon.read_vicon(TRACKER).frames, whole)


# ---------------------------------------------------------------------------------- sweeps


def _string_axis_sweep(tmp_path) -> Path:
    path = tmp_path / "modes.toml"
    path.write_text(f'base = "{SHORT}"\n[set]\n"sim.duration" = 0.25\n"scenario.snapshot_times" = []\n'
                    '[axes]\n"nmpc.reciprocal_mode" = ["first", "all"]\n')
    return path


def test_string_axis_levels_and_positions_on_the_pandas_string_dtype():
    values = pd.Series(["first", "all", "first"], dtype="string")
    levels = sweep_summary.levels(values)
    assert [label for label, _ in levels] == ["all", "first"]
    np.testing.assert_array_equal(levels[1][1], [True, False, True])
    x, cats = sweep_summary.axis_positions(values)
    assert cats == ["all", "first"] and x.tolist() == [1.0, 0.0, 1.0]


def test_sweep_with_a_string_axis_draws_its_figures(tmp_path, capsys):
    code, out, err = run_cli(["sweep", _string_axis_sweep(tmp_path), "--out", tmp_path / "sw", "--workers", "1",
                              "--no-progress"], capsys)
    assert code == 0, err
    assert (tmp_path / "sw" / "figures" / "sweep_success.png").exists()


# ---------------------------------------------------------------------------------- last resort


@pytest.mark.parametrize("exc", [PermissionError(13, "Permission denied", "/some/file"), RecursionError(),
                                 MemoryError()])
def test_unexpected_error_classes_become_one_line(monkeypatch, capsys, exc):
    def boom(args):
        raise exc

    parser = cli.build_parser
    monkeypatch.setattr(cli, "build_parser", lambda: _with_func(parser(), boom))
    code, _, err = run_cli(["check", SHORT], capsys)
    assert_one_line_error(code, err, "repro check: error:")


def _with_func(parser, func):
    parser.set_defaults(func=func)
    for action in parser._subparsers._group_actions:
        for sub in action.choices.values():
            sub.set_defaults(func=func)
    return parser


def test_debug_still_shows_the_traceback(monkeypatch):
    parser = cli.build_parser

    def boom(args):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(cli, "build_parser", lambda: _with_func(parser(), boom))
    with pytest.raises(OSError):
        cli.main(["--debug", "check", str(SHORT)])


def test_an_output_file_that_is_a_directory_is_one_line(tmp_path, capsys):
    (tmp_path / "out" / "trajectories.csv").mkdir(parents=True)  # where replay writes a file
    code, _, err = run_cli(["replay", TRACKER, "--out", tmp_path / "out", "--no-figures"], capsys)
    assert_one_line_error(code, err, "trajectories.csv", "expected a file to write, got a directory")


def test_a_nul_byte_in_a_config_path_is_one_line(tmp_path, capsys):
    manifest = tmp_path / "m.toml"
    manifest.write_text('[[runs]]\nname = "x"\nconfig = "a\\u0000b"\n'
                        '[[figures]]\nstem = "s"\nkind = "trajectories"\nruns = ["x"]\n')
    code, _, err = run_cli(["figures", "--all", "--manifest", manifest, "--out", tmp_path / "f",
                            "--results", tmp_path / "r", "--no-progress"], capsys)
    assert_one_line_error(code, err, "NUL byte")
