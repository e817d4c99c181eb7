"""Robots files: ROBOTS.toml and a Crazyswarm2 crazyflies.yaml, the shipped examples, and one-line errors."""

from pathlib import Path

import pytest

from repro.errors import ConfigError
from repro.fly.robots import load_robots
from repro.io.config import load_scenario

ROOT = Path(__file__).resolve().parents[2]
TRIANGLE = load_scenario(ROOT / "configs/fly/triangle.toml")
P0 = TRIANGLE.scenario.initial_positions
TOML = ROOT / "configs/fly/robots/ROBOTS.toml"
YAML = ROOT / "configs/fly/robots/crazyflies.yaml"


def test_the_shipped_examples_describe_the_same_swarm():
    a = load_robots(TOML, 3, "radio", P0)
    b = load_robots(YAML, 3, "radio", P0)
    assert a == b and [r.name for r in b] == ["cf1", "cf2", "cf3"] and [r.uav for r in b] == [1, 2, 3]
    assert b[0].uri == "radio://0/80/2M/E7E7E7E701" and b[2].min_battery_v == 3.8


def test_yaml_robots_are_matched_to_uavs_by_where_they_stand(tmp_path):
    f = tmp_path / "crazyflies.yaml"
    f.write_text("robots:\n"
                 "  cfB: {enabled: true, uri: 'radio://0/80/2M/E7E7E7E70B', initial_position: [-1.0, -0.45, 0.0]}\n"
                 "  cfA: {uri: 'radio://0/80/2M/E7E7E7E70A', initial_position: [-1.05, 0.5, 0.0]}\n"
                 "  cfC: {uri: 'radio://0/80/2M/E7E7E7E70C', initial_position: [-1.0, 0.0, 0.0], repro: {uav: 2}}\n")
    robots = load_robots(f, 3, "radio", P0)
    assert [(r.name, r.uav) for r in robots] == [("cfA", 1), ("cfC", 2), ("cfB", 3)]


@pytest.mark.parametrize("text, message", [
    ("robots: [1, 2]\n", "robots: expected a mapping of robot name"),
    ("robots:\n  cf1: {initial_position: [-1, 0.5, 0]}\n", "robots.cf1: missing required key 'uri'"),
    ("robots:\n  cf1: {uri: 'radio://0/80/2M/E7E7E7E701', initial_position: [3, 3, 0]}\n",
     "robots.cf1.initial_position: expected within 0.25 m (x-y) of a UAV's initial position"),
    ("robots:\n  cf1: {uri: 'radio://0/80/2M/E7E7E7E701', initial_position: [-1, 0.5, 0]}\n"
     "  cf2: {uri: 'radio://0/80/2M/E7E7E7E702', initial_position: [-1, 0.45, 0]}\n",
     "robots.cf2.initial_position: expected a start of its own (UAV 1 is cf1's)"),
    ("robots:\n  cf1: {uri: 'radio://0/80/2M/E7E7E7E701', initial_position: [-1, 0.5, 0], repro: {mass: 1}}\n",
     "robots.cf1.repro: unknown key 'mass'"),
    ("robots:\n  cf1: {uri: 'radio://0/80/2M/E7E7E7E701', initial_position: [-1, 0.5, 0], enabled: maybe}\n",
     "robots.cf1.enabled: expected true or false"),
    ("robots:\n  cf1: {uri: 'udp://x', initial_position: [-1, 0.5, 0]}\n"
     "  cf2: {uri: 'radio://0/80/2M/E7E7E7E702', initial_position: [-1, 0, 0]}\n"
     "  cf3: {uri: 'radio://0/80/2M/E7E7E7E703', initial_position: [-1, -0.5, 0]}\n",
     "robots.cf1.uri: expected a radio:// URI for --link radio"),
    ("robots:\n  cf1: {uri: [unclosed\n", "not valid YAML"),
    ("!!python/object/apply:os.system ['echo hacked']\n", "not valid YAML"),
    ("robots:\n  cf1: {uri: 'radio://0/80/2M/E7E7E7E701', initial_position: [-1, 0.5, 0]}\n",
     "expected a robot for every UAV 1..3"),
])
def test_a_bad_crazyflies_yaml_is_one_line_naming_file_and_key(tmp_path, text, message):
    f = tmp_path / "crazyflies.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_robots(f, 3, "radio", P0)
    msg = str(e.value)
    assert msg.startswith(str(f)) and message in msg and "\n" not in msg, msg


def test_the_yaml_example_flies_in_emulation(tmp_path):
    pytest.importorskip("cflib")
    from repro.fly.flight import FlightOptions, fly
    from repro.fly.flightlog import max_altitudes

    emu = tmp_path / "crazyflies.yaml"
    emu.write_text(YAML.read_text().replace("radio://0/80/2M/E7E7E7E70", "emu://"))
    cfg = tmp_path / "short.toml"
    cfg.write_text(f'extends = "{ROOT / "configs/fly/triangle.toml"}"\n[scenario]\nsnapshot_times = [0.0]\n'
                   '[sim]\nduration = 1.0\n')
    res = fly(load_scenario(cfg), tmp_path / "f", FlightOptions(robots=str(emu), fast=True, takeoff_s=1.0))
    assert res.completed and min(max_altitudes(tmp_path / "f").values()) > 0.9
