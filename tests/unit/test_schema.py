"""One schema mechanism (repro.io.schema): every TOML file kind refuses bad input in the same one-line wording.

For each of the six file kinds (scenario, replay config, sweep file, claims table, figure manifest, ROBOTS.toml) a
valid file is broken four ways: an unknown key, a wrong type, an out-of-range value (or, for keys with a set of
allowed values, one outside it) and a missing required key. Each must end in exit status 2 through the command
line (the claims table, which no command reads before simulating, through its loader) with exactly one line in
one of the three forms of the module docstring, naming the file and the key path. The expected lines are written
out in full here, not derived from the code under test.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from repro.cli import main
from repro.errors import ConfigError
from repro.io import schema
from repro.io.claims_config import load_claims

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "configs" / "hexagon_short.toml"
HARDWARE = ROOT / "configs" / "scenarios" / "hardware.toml"
TRIANGLE = ROOT / "configs" / "fly" / "triangle.toml"
LOG = ROOT / "data" / "simulated_hardware_tracker.csv"

SCENARIO_MISSING_V_MAX = f'''extends = "{ROOT / "configs" / "base.toml"}"
[scenario]
name = "two"
n_agents = 2
initial_positions = [[0.0, 0.0, 1.5], [0.0, 2.0, 1.5]]
v_star = [1.0, 0.0, 0.0]
p_min = [-5.0, -5.0, 0.0]
p_max = [50.0, 5.0, 3.0]
[[phases]]
name = "pair"
offsets = [[0.0, 0.0, 0.0], [0.0, 2.0, 0.0]]
edges = [[1, 2], [2, 1]]
'''
REPLAY = (ROOT / "configs" / "replay" / "hardware.toml").read_text().replace(
    '"../scenarios/hardware.toml"', f'"{HARDWARE}"')
SWEEP = f'base = "{SHORT}"\nseed = 3\n[set]\n"sim.duration" = 1.0\n'
CLAIMS = '[[claim]]\nid = "C1"\nwhere = "Theorem 3.1"\nstatement = "Xi is stochastic"\ntolerance = 1e-12\n'
MANIFEST = ('[[runs]]\nname = "a"\nconfig = "x.toml"\n\n'
            '[[figures]]\nstem = "f"\nkind = "trajectories"\nruns = ["a"]\n')
ROBOTS = "\n".join(f'[[robot]]\nname = "cf{i}"\nuav = {i}\nuri = "radio://0/80/2M/E7E7E7E70{i}"' for i in (1, 2, 3))


def _replace(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


# kind -> (the valid file, the command line reading it (None: the loader), {case: (edit, expected line)});
# the expected line follows the path of the file, "<path>: "
KINDS = {
    "scenario": (f'extends = "{SHORT}"\n', lambda p, tmp: ["simulate", str(p), "--out", str(tmp / "o")], {
        "unknown key": (lambda t: t + "[nmpc]\nhorizn = 12\n",
                        "nmpc: unknown key 'horizn'; allowed: check_margin, du_diag, h, horizon, input_delay, m_r, "
                        "obstacle_margin, obstacle_sensing_radius, pair_margin, q_diag, qu_diag, reciprocal_mode, sensing_radius, "
                        "slack_l1, slack_l2, slack_scale, slack_weights, speed_margin, theta, thrust_ref"),
        "wrong type": (lambda t: t + '[nmpc]\nhorizon = "ten"\n',
                       "nmpc.horizon: expected an integer in 1..200, got 'ten'"),
        "out of range": (lambda t: t + "[faults]\ndrop_probability = 1.5\n",
                         "faults.drop_probability: expected a number in [0, 1], got 1.5"),
        "missing key": (lambda t: SCENARIO_MISSING_V_MAX,
                        "scenario: missing required key 'v_max' (expected a number in (0, 100])"),
    }),
    "replay config": (REPLAY, lambda p, tmp: ["replay", str(LOG), "--config", str(p), "--out", str(tmp / "o")], {
        "unknown key": (lambda t: _replace(t, "[replay]", "[replay]\nsmoothing = 3"),
                        "replay: unknown key 'smoothing'; allowed: c19_time_s, max_interpolate_gap_s, reference_fit_s, "
                        "reference_init, reference_resync_s, rotation, savgol_order, savgol_window_s, "
                        "snapshot_times, start, start_hold_s, start_rest_fraction, start_speed_fraction"),
        "wrong type": (lambda t: _replace(t, "savgol_order = 2", 'savgol_order = "two"'),
                       "replay.savgol_order: expected an integer in 1..5, got 'two'"),
        "out of range": (lambda t: _replace(t, 'start = "auto"', "start = -1.0"),
                         "replay.start: expected 'auto' or a number >= 0, got -1.0"),
        "missing key": (lambda t: re.sub(r"(?m)^scenario = .*$", "", t),
                        "missing required key 'scenario' (expected a non-empty string)"),
    }),
    "sweep file": (SWEEP, lambda p, tmp: ["sweep", str(p), "--out", str(tmp / "o"), "--dry-run"], {
        "unknown key": (lambda t: "sample = 3\n" + t,
                        "unknown key 'sample'; allowed: allow_divergent, axes, base, description, generate, mode, "
                        "name, samples, seed, set"),
        "wrong type": (lambda t: _replace(t, "seed = 3", "seed = 3.5"), "seed: expected an integer >= 0, got 3.5"),
        "out of range": (lambda t: _replace(t, "seed = 3", "seed = -1"), "seed: expected an integer >= 0, got -1"),
        "missing key": (lambda t: re.sub(r"(?m)^base = .*$", "", t),
                        "missing required key 'base' (expected a non-empty string)"),
    }),
    "claims table": (CLAIMS, None, {
        "unknown key": (lambda t: t + 'unit = "m"\n',
                        "claim[0]: unknown key 'unit'; allowed: id, needs, statement, tolerance, where"),
        "wrong type": (lambda t: _replace(t, "tolerance = 1e-12", "tolerance = true"),
                       "claim[0].tolerance: expected a number >= 0 or a string, got True"),
        "out of range": (lambda t: _replace(t, "tolerance = 1e-12", "tolerance = -1e-12"),
                         "claim[0].tolerance: expected a number >= 0 or a string, got -1e-12"),
        "missing key": (lambda t: _replace(t, 'where = "Theorem 3.1"\n', ""),
                        "claim[0]: missing required key 'where' (expected a non-empty string)"),
    }),
    "figure manifest": (MANIFEST, lambda p, tmp: ["figures", "--all", "--manifest", str(p), "--out", str(tmp / "f"),
                                                  "--results", str(tmp / "r")], {
        "unknown key": (lambda t: t + 'colour = "red"\n',
                        "figures[0]: unknown key 'colour'; allowed: about, kind, label, log, replay_config, runs, "
                        "stem, uses"),
        "wrong type": (lambda t: _replace(t, 'runs = ["a"]', 'runs = "a"'),
                       "figures[0].runs: expected a list of strings, got 'a'"),
        "out of range": (lambda t: _replace(t, 'kind = "trajectories"', 'kind = "trajectory"'),
                         "figures[0].kind: expected one of 'topology', 'trajectories', 'safe_distance', "
                         "'formation_error', 'velocity_error', 'error_real', 'traj_real', 'formation_scenario', "
                         "'reciprocal_ablation', 'animation', 'hardware_replay', got 'trajectory'"),
        "missing key": (lambda t: _replace(t, 'stem = "f"\n', ""),
                        "figures[0]: missing required key 'stem' (expected a non-empty string)"),
    }),
    "robots file": (ROBOTS, lambda p, tmp: ["fly", str(TRIANGLE), "--robots", str(p), "--mocap", "vicon", "--link",
                                            "radio", "--out", str(tmp / "o")], {
        "unknown key": (lambda t: t + '\ncolour = "red"\n',
                        "robot[2]: unknown key 'colour'; allowed: hover_trim, land_battery_v, mass_kg, min_battery_v, "
                        "name, "
                        "thrust_coeffs, uav, uri, yaw_rate_sign"),
        "wrong type": (lambda t: _replace(t, "uav = 2", 'uav = "two"'),
                       "robot[1].uav: expected an integer >= 1, got 'two'"),
        "out of range": (lambda t: t + "\nhover_trim = 70000\n",
                         "robot[2].hover_trim: expected an integer in 1000..60000, got 70000"),
        "missing key": (lambda t: _replace(t, 'uri = "radio://0/80/2M/E7E7E7E701"', ""),
                        "robot[0]: missing required key 'uri' (expected a non-empty string)"),
    }),
}
CASES = [(kind, case) for kind, (_, _, cases) in KINDS.items() for case in cases]


@pytest.mark.parametrize("kind, case", CASES, ids=[f"{k}: {c}" for k, c in CASES])
def test_bad_file_ends_in_one_line_naming_file_and_key(tmp_path, capsys, kind, case):
    text, argv, cases = KINDS[kind]
    edit, line = cases[case]
    path = tmp_path / "bad.toml"
    path.write_text(edit(text))
    if argv is None:
        with pytest.raises(ConfigError) as info:
            load_claims(path)
        assert str(info.value) == f"{path}: {line}"
        return
    args = argv(path, tmp_path)
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err == f"repro {args[0]}: error: {path}: {line}\n"


@pytest.mark.parametrize("kind", KINDS)
def test_the_valid_file_of_each_kind_passes_its_schema(tmp_path, kind):
    # the files the cases above break are valid: each case fails for its one edit, not for the base file
    from repro.fly.robots import load_robots
    from repro.io.config import load_scenario
    from repro.io.manifest import load_manifest
    from repro.io.replay_config import load_replay_config
    from repro.io.sweep_config import load_sweep

    path = tmp_path / "ok.toml"
    path.write_text(KINDS[kind][0])
    loaders = {"scenario": load_scenario, "replay config": load_replay_config, "sweep file": load_sweep,
               "claims table": load_claims, "figure manifest": load_manifest,
               "robots file": lambda p: load_robots(p, 3, "radio")}
    assert loaders[kind](path)


# --------------------------------------------------------------------------------------------------
# The builder on its own


def test_describe_words_every_declaration():
    from typing import Literal

    assert schema.describe(float, {"gt": 0, "le": 1}) == "a number in (0, 1]"
    assert schema.describe(int, {"ge": 1, "le": 5}) == "an integer in 1..5"
    assert schema.describe(int, {"ge": 1}) == "an integer >= 1"
    assert schema.describe(tuple[float, ...], {"shape": (3,), "ge": 0}) == "a list of 3 numbers >= 0"
    assert schema.describe(tuple[tuple[int, ...], ...], {"shape": (-1, 2)}) == "a list of lists of 2 integers"
    assert schema.describe(Literal["a", "b"]) == "one of 'a', 'b'"
    assert schema.describe(tuple[str, ...], {"nonempty": True}) == "a non-empty list of strings"
    assert schema.describe(dict[str, int], {"ge": 1}) == "a table of integers >= 1"


def test_list_entries_are_named_by_index_and_lists_come_back_as_tuples():
    from dataclasses import dataclass

    from repro.core.fields import setting

    @dataclass(frozen=True)
    class Rows:
        rows: tuple[tuple[float, ...], ...] = setting(shape=(-1, 2), ge=0)

    assert schema.build(Rows, {"rows": [[1, 2], [3.5, 0]]}) == Rows(((1.0, 2.0), (3.5, 0.0)))
    with pytest.raises(ConfigError, match=r"^t.rows\[1\]\[0\]: expected a number >= 0, got -3$"):
        schema.build(Rows, {"rows": [[1, 2], [-3, 0]]}, "t")
    with pytest.raises(ConfigError, match=r"^t.rows\[0\]: expected a list of 2 numbers >= 0, got \[1\]$"):
        schema.build(Rows, {"rows": [[1]]}, "t")
    with pytest.raises(ConfigError, match=r"^rows: expected a list of lists of 2 numbers >= 0, got 1.0$"):
        schema.build(Rows, {"rows": 1.0})


def test_a_field_the_loader_fills_in_is_not_a_key(tmp_path):
    # Scenario.source records the file a scenario came from; a file (or --set) cannot write it
    from repro.io.config import load_scenario

    path = tmp_path / "s.toml"
    path.write_text(f'extends = "{SHORT}"\nsource = "elsewhere.toml"\n')
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: unknown key 'source'; allowed: extends, "):
        load_scenario(path)
    assert load_scenario(SHORT, ["nmpc.horizon=12"]).source == str(SHORT)
