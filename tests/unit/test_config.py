"""Tests of repro.io.config: TOML -> validated Scenario (foundation issue; docs/scenarios.md scenarios).

Every bad input must raise :class:`ConfigError` naming the file, the key path and what was
expected. Bad configs are written to ``tmp_path`` and extend the real ``configs/base.toml`` by
absolute path, so they exercise the same merge as the shipped scenarios.
"""

import copy
import math
from pathlib import Path

import numpy as np
import pytest
from oracles import dump_toml

from repro.core.scenario import Scenario
from repro.errors import ConfigError
from repro.io.config import load_scenario, scenario_from_dict, scenario_paths

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"
BASE = CONFIGS / "base.toml"
SHIPPED = [*scenario_paths(CONFIGS), CONFIGS / "hexagon_short.toml"]


# --------------------------------------------------------------------------------------------------


def nine_uav_scenario() -> dict:
    """A small valid 9-UAV scenario (a line of UAVs, star graph from UAV 5) extending base.toml."""
    return {
        "extends": str(BASE),
        "scenario": {
            "name": "probe",
            "n_agents": 9,
            "initial_positions": [[0.0, 1.5 * (4 - k), 1.5] for k in range(9)],
            "v_star": [1.0, 0.0, 0.0],
            "v_max": 2.5,
            "p_min": [-2.0, -8.0, 0.5],
            "p_max": [50.0, 8.0, 3.5],
            "obstacles": [[10.0, 0.0, 0.5]],
        },
        "sim": {"duration": 5.0},
        "phases": [{
            "name": "line",
            "t_start": 0.0,
            "offsets": [[0.0, 1.5 * (4 - k), 0.0] for k in range(9)],
            "edges": [[5, k] for k in range(1, 10) if k != 5],
        }],
    }


def write(tmp_path: Path, data: dict, name: str = "bad.toml") -> Path:
    path = tmp_path / name
    path.write_text(dump_toml(data))
    return path


def expect_error(path: Path, *fragments: str, overrides=None) -> str:
    """Load ``path``; the ConfigError message must name the file and contain every fragment."""
    with pytest.raises(ConfigError) as info:
        load_scenario(path, overrides=overrides)
    msg = str(info.value)
    assert str(path) in msg, msg
    for frag in fragments:
        assert frag in msg, f"{frag!r} not in: {msg}"
    return msg


# --------------------------------------------------------------------------------------------------
# Shipped configs


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_every_shipped_config_loads(path):
    s = load_scenario(path)
    assert isinstance(s, Scenario)
    assert s.source == str(path)
    n = s.n_agents
    assert len(s.scenario.initial_positions) == n
    for ph in s.phases:
        assert ph.offsets_array().shape == (n, 3)
        assert ph.adjacency(n).shape == (n, n)
    # the digest is a stable function of the resolved data: loading twice gives the same key
    assert load_scenario(path).digest() == s.digest()


def test_shipped_scenarios_are_the_paper_set():
    assert {p.stem for p in scenario_paths(CONFIGS)} == {"crossing", "hardware", "hexagon", "letters"}


def test_hexagon_short_inherits_and_overrides():
    short = load_scenario(CONFIGS / "hexagon_short.toml")
    full = load_scenario(CONFIGS / "scenarios/hexagon.toml")
    assert short.sim.duration == 20.0 and full.sim.duration == 40.0
    assert short.phases == full.phases  # phases come from hexagon.toml unchanged
    np.testing.assert_array_equal(short.obstacles_array()[:, 0], [12.0, 12.5, 11.5])
    # Table I values arrive from base.toml through two levels of `extends`
    assert short.nmpc.horizon == 10 and short.nmpc.theta == (0.6, 0.6, 0.72) and short.law.gamma == 2.0


def test_integers_in_float_fields_become_floats():
    s = load_scenario(CONFIGS / "scenarios/hexagon.toml")
    assert all(type(q) is float for q in s.nmpc.q_diag)  # written as [100, 100, ...] in base.toml
    assert type(s.nmpc.horizon) is int


def test_the_probe_scenario_is_valid(tmp_path):
    # the bad configs below are this one with a single change: it must load as written
    s = load_scenario(write(tmp_path, nine_uav_scenario(), "good.toml"))
    assert s.n_agents == 9 and s.phases[0].adjacency(9)[0, 4] == 1.0


# --------------------------------------------------------------------------------------------------
# Each kind of bad input: file, key path and what was expected


def _mutated(**changes):
    d = nine_uav_scenario()
    for dotted, value in changes.items():
        node = d
        keys = dotted.split("__")
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node.setdefault(k, {})
        node[keys[-1]] = value
    return d


SEVEN_POSITIONS = [[0.0, 1.5 * k, 1.5] for k in range(-3, 4)]

BAD = {
    # name: (mutation, fragments the message must contain)
    "unknown key": (dict(nmpc__horizn=12), ["nmpc", "horizn", "allowed"]),
    "unknown section": (dict(nmcp={"horizon": 3}), ["nmcp", "allowed"]),
    "wrong type": (dict(nmpc__horizon="ten"), ["nmpc.horizon", "expected an integer"]),
    "float for an integer": (dict(nmpc__horizon=10.5), ["nmpc.horizon", "expected an integer"]),
    "bool for a number": (dict(nmpc__h=True), ["nmpc.h", "expected a number"]),
    "bool for an integer": (dict(scenario__n_agents=True), ["scenario.n_agents", "expected an integer"]),
    "number for a bool": (dict(sim__batched=1), ["sim.batched", "expected true or false"]),
    "bad literal": (dict(nmpc__reciprocal_mode="some"), ["nmpc.reciprocal_mode", "'first'", "'all'"]),
    "out of range": (dict(model__tau_phi=-0.1), ["model.tau_phi", "expected a number in [0.001, 100]", "got -0.1"]),
    "probability above one": (dict(faults__drop_probability=1.5), ["faults.drop_probability", "in [0, 1]", "got 1.5"]),
    "wrong length": (dict(nmpc__theta=[0.6, 0.6]), ["nmpc.theta", "expected a list of 3 numbers", "got [0.6, 0.6]"]),
    "nested wrong length": (dict(scenario__initial_positions=[[0.0, 0.0]] * 9),
                            ["scenario.initial_positions[0]", "expected a list of 3 numbers"]),
    "7 positions vs 9 offsets": (dict(scenario__n_agents=7, scenario__initial_positions=SEVEN_POSITIONS),
                                 ["phases[0].offsets", "expected 7 offsets", "got 9"]),
    "positions vs n_agents": (dict(scenario__initial_positions=[[0.0, 0.0, 1.5]] * 8),
                              ["scenario.initial_positions", "expected 9", "got 8"]),
    "edge naming UAV 10 of 9": (dict(phases__0__edges=[[5, k] for k in range(1, 10) if k != 5] + [[5, 10]]),
                                ["phases[0].edges[8]", "UAV 10", "1..9"]),
    "phases out of order": (dict(phases=[nine_uav_scenario()["phases"][0],
                                         {**nine_uav_scenario()["phases"][0], "name": "b", "t_start": 3.0},
                                         {**nine_uav_scenario()["phases"][0], "name": "c", "t_start": 2.0}]),
                            ["phases[2].t_start", "increasing"]),
    "first phase after 0": (dict(phases__0__t_start=1.0), ["phases[0].t_start", "start at 0"]),
    "missing required key": (dict(scenario={k: v for k, v in nine_uav_scenario()["scenario"].items()
                                            if k != "v_max"}),
                             ["scenario: missing required key 'v_max'", "expected a number"]),
    "box does not contain start": (dict(scenario__p_min=[1.0, -8.0, 0.5]),
                                   ["scenario.initial_positions[0]", "outside the position box"]),
    "v_max below v_star": (dict(scenario__v_max=0.5), ["scenario.v_max", "expected >"]),
    "hover outside thrust range": (dict(model__thrust_max=9.0), ["model", "thrust"]),
    "Euler step too long": (dict(nmpc__h=0.3), ["nmpc.h", "2 tau"]),
    "dead time beyond one control period": (dict(nmpc__input_delay=0.06), ["nmpc.input_delay", "at most", "0.05"]),
    "non-finite number": (dict(nmpc__h=math.inf), ["nmpc.h", "expected a number > 0", "got inf"]),
    "polyline with unknown UAV": (dict(phases__0__polylines=[[1, 2, 12]]), ["phases[0].polylines", "UAV 12"]),
    "snapshot after the end": (dict(scenario__snapshot_times=[0.0, 9.0]), ["scenario.snapshot_times", "9.0"]),
}


@pytest.mark.parametrize("case", BAD, ids=list(BAD))
def test_bad_input_names_file_key_and_expectation(tmp_path, case):
    mutation, fragments = BAD[case]
    expect_error(write(tmp_path, _mutated(**mutation)), *fragments)


def test_out_of_range_message_quotes_the_value_as_written(tmp_path):
    msg = expect_error(write(tmp_path, _mutated(nmpc__horizon=0)), "nmpc.horizon", "in 1..200")
    assert "np.float64" not in msg and msg.rstrip().endswith("got 0"), msg


def test_invalid_toml_names_file_and_line(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text(f'extends = "{BASE}"\n[nmpc]\nhorizon = = 3\n')
    expect_error(path, "not valid TOML", "line 3")


def test_missing_file(tmp_path):
    expect_error(tmp_path / "nope.toml", "not found")


def test_circular_extends(tmp_path):
    (tmp_path / "a.toml").write_text('extends = "b.toml"\n')
    (tmp_path / "b.toml").write_text('extends = "a.toml"\n')
    msg = expect_error(tmp_path / "a.toml", "circular", "extends")
    assert str(tmp_path / "b.toml") in msg  # the whole chain is shown


def test_extends_must_be_a_string(tmp_path):
    (tmp_path / "a.toml").write_text("extends = 3\n")
    expect_error(tmp_path / "a.toml", "extends", "string")


def test_missing_extends_target_names_the_target(tmp_path):
    (tmp_path / "a.toml").write_text('extends = "gone.toml"\n')
    with pytest.raises(ConfigError, match="gone.toml.*not found"):
        load_scenario(tmp_path / "a.toml")


def test_missing_extends_target_names_the_referring_file(tmp_path):
    (tmp_path / "a.toml").write_text('extends = "gone.toml"\n')
    expect_error(tmp_path / "a.toml", "extends", "gone.toml")  # expect_error checks a.toml is named


# --------------------------------------------------------------------------------------------------
# Overrides (--set)


def test_list_overrides_apply():
    s = load_scenario(CONFIGS / "hexagon_short.toml",
                      overrides=["nmpc.horizon=20", "nmpc.reciprocal_mode=all", "solver.polishing=true",
                                 "nmpc.theta=[0.5, 0.5, 0.6]", "sim.duration = 25.5"])
    assert s.nmpc.horizon == 20
    assert s.nmpc.reciprocal_mode == "all"  # a bare word is a string
    assert s.solver.polishing is True
    assert s.nmpc.theta == (0.5, 0.5, 0.6)
    assert s.sim.duration == 25.5  # spaces around = are allowed


def test_dict_overrides_apply_and_match_list_form():
    a = load_scenario(CONFIGS / "hexagon_short.toml", overrides={"nmpc.horizon": 20, "law.gamma": 1.5})
    b = load_scenario(CONFIGS / "hexagon_short.toml", overrides=["nmpc.horizon=20", "law.gamma=1.5"])
    assert a.nmpc.horizon == 20 and a.law.gamma == 1.5
    assert a == b and a.digest() == b.digest()


def test_overrides_are_validated_like_the_file():
    expect_error(CONFIGS / "hexagon_short.toml", "nmpc.horizon", "expected an integer",
                 overrides=["nmpc.horizon=ten words"])
    expect_error(CONFIGS / "hexagon_short.toml", "nmpc", "horizn", overrides={"nmpc.horizn": 3})


def test_bad_override_syntax_names_the_item_and_the_expected_form():
    with pytest.raises(ConfigError) as info:
        load_scenario(CONFIGS / "hexagon_short.toml", overrides=["nmpc.horizon"])
    assert "nmpc.horizon" in str(info.value) and "KEY=VALUE" in str(info.value)
    with pytest.raises(ConfigError, match="nmpc.horizon.x.*not a table"):
        load_scenario(CONFIGS / "hexagon_short.toml", overrides=["nmpc.horizon.x=3"])


def test_bad_override_syntax_names_the_file():
    expect_error(CONFIGS / "hexagon_short.toml", "nmpc.horizon", "KEY=VALUE", overrides=["nmpc.horizon"])


def test_overrides_do_not_mutate_the_loaded_data():
    load_scenario(CONFIGS / "hexagon_short.toml", overrides=["nmpc.horizon=20"])
    assert load_scenario(CONFIGS / "hexagon_short.toml").nmpc.horizon == 10


# --------------------------------------------------------------------------------------------------
# Digest


def test_digest_changes_with_a_value_and_only_then(tmp_path):
    path = CONFIGS / "hexagon_short.toml"
    d0 = load_scenario(path).digest()
    assert load_scenario(path, overrides=["nmpc.horizon=10"]).digest() == d0  # same value: same digest
    assert load_scenario(path, overrides=["law.gamma=2"]).digest() == d0  # 2 and 2.0 are the same value
    assert load_scenario(path, overrides=["nmpc.horizon=11"]).digest() != d0
    assert load_scenario(path, overrides=["nmpc.obstacle_margin=0.0300001"]).digest() != d0
    assert load_scenario(path, overrides=["scenario.seed=1"]).digest() != d0
    # the file's location is provenance, not configuration: a file that only extends it digests alike
    alias = tmp_path / "alias.toml"
    alias.write_text(f'extends = "{path}"\n')
    assert load_scenario(alias).digest() == d0


def test_digests_of_shipped_configs_differ():
    digests = [load_scenario(p).digest() for p in SHIPPED]
    assert len(set(digests)) == len(digests)


def test_to_dict_round_trips_through_scenario_from_dict():
    s = load_scenario(CONFIGS / "scenarios/letters.toml")
    again = scenario_from_dict(copy.deepcopy(s.to_dict()), source="<roundtrip>")
    assert again.digest() == s.digest()
    assert again.phases == s.phases


# --------------------------------------------------------------------------------------------------
# include: fragments shared by configs (a vehicle's identified fragment)


def test_include_merges_fragments_between_the_parent_and_the_file(tmp_path):
    from repro.io.config import load_scenario

    base = Path(__file__).resolve().parents[2] / "configs" / "hexagon_short.toml"
    (tmp_path / "a.toml").write_text("[nmpc]\nspeed_margin = 0.05\nobstacle_margin = 0.04\n")
    (tmp_path / "b.toml").write_text("[nmpc]\nobstacle_margin = 0.07\n")
    cfg = tmp_path / "s.toml"
    cfg.write_text(f'extends = "{base}"\ninclude = ["a.toml", "b.toml"]\n[nmpc]\nspeed_margin = 0.03\n')
    s = load_scenario(cfg)
    assert s.nmpc.obstacle_margin == 0.07  # the later fragment wins over the earlier
    assert s.nmpc.speed_margin == 0.03  # the file's own key wins over its fragments
    assert s.nmpc.horizon == load_scenario(base).nmpc.horizon  # the parent's keys stay


@pytest.mark.parametrize("fragment, include, expected", [
    ("", '"missing.toml"', "include: expected an existing file, got 'missing.toml'"),
    ('extends = "x.toml"\n', '"f.toml"', "f.toml: extends: expected a fragment without 'extends'"),
    ("", "3", "include: expected a list of file names (strings), got 3"),
])
def test_include_errors_are_one_line(tmp_path, fragment, include, expected):
    from repro.io.config import load_scenario

    (tmp_path / "f.toml").write_text(fragment)
    cfg = tmp_path / "s.toml"
    base = Path(__file__).resolve().parents[2] / "configs" / "hexagon_short.toml"
    cfg.write_text(f'extends = "{base}"\ninclude = [{include}]\n' if include != "3" else
                   f'extends = "{base}"\ninclude = 3\n')
    with pytest.raises(ConfigError) as exc:
        load_scenario(cfg)
    assert expected in str(exc.value) and "\n" not in str(exc.value)
