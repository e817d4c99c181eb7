"""Tests of repro.experiments.placement, .formations and .generators: spacing of start positions, free gaps of
cylinder fields, formation shapes and graphs (spanning tree, Theorem 3.1), refusal of graphs the theorem does not
cover, whole scenarios.

Oracles: pairwise distances by explicit loops, networkx reachability for spanning trees, in-degrees
counted from the edge list, brute-force assignment, the docs/scenarios.md#topologies config files, and `repro check`.
"""

import contextlib
import dataclasses
import io
import itertools
import json
import math
import tomllib
from pathlib import Path

import hypothesis
import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles import dump_toml

from repro.cli import main as cli_main
from repro.errors import ConfigError, GraphError
from repro.experiments import formations, placement
from repro.experiments import generators as gen
from repro.io.config import load_scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parents[2]
HEXAGON = ROOT / "configs" / "scenarios" / "hexagon.toml"
LETTERS = ROOT / "configs" / "scenarios" / "letters.toml"
GAMMA, H = 2.0, 0.05  # Table I
ROUND = 1e-9  # m: distances are sums of a few products of O(10 m) numbers; rounding is ~1e-14


def loop_min_distance(p):
    p = np.asarray(p)
    return min(math.dist(p[i], p[j]) for i in range(len(p)) for j in range(i + 1, len(p)))


# ---------------------------------------------------------------------------------- positions


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 30), spacing=st.floats(0.5, 3.0), extra=st.floats(0.0, 20.0),
       seed=st.integers(0, 10**6), jitter=st.floats(0.0, 0.5))
def test_line_positions_keep_the_minimum_spacing_inside_the_line(n, spacing, extra, seed, jitter):
    length = (n - 1) * spacing + extra
    p = placement.line_positions(np.random.default_rng(seed), n, spacing, length=length, x=2.0, z=1.5, y_center=1.0,
                           jitter=jitter)
    assert p.shape == (n, 3)
    assert loop_min_distance(p) >= spacing - ROUND
    assert np.all(np.diff(p[:, 1]) <= -spacing + ROUND)  # UAV 1 on top, gaps >= spacing along y
    assert p[:, 1].max() <= 1.0 + length / 2 + ROUND and p[:, 1].min() >= 1.0 - length / 2 - ROUND
    assert np.all(np.abs(p[:, 0] - 2.0) <= jitter + ROUND) and np.all(np.abs(p[:, 2] - 1.5) <= jitter + ROUND)


def test_line_positions_are_seeded_and_random_within_the_slack():
    a = placement.line_positions(np.random.default_rng(1), 7, 1.5, length=12.0)
    b = placement.line_positions(np.random.default_rng(1), 7, 1.5, length=12.0)
    c = placement.line_positions(np.random.default_rng(2), 7, 1.5, length=12.0)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    even = placement.line_positions(np.random.default_rng(3), 7, 1.5)  # no slack: the paper's evenly spaced line
    np.testing.assert_allclose(even[:, 1], [4.5, 3.0, 1.5, 0.0, -1.5, -3.0, -4.5], atol=ROUND)


def test_line_positions_refuse_a_line_too_short():
    with pytest.raises(ConfigError, match=r"need a line of at least 9 m, got length = 8 m"):
        placement.line_positions(np.random.default_rng(0), 7, 1.5, length=8.0)


@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 25), spacing=st.floats(0.5, 2.0), seed=st.integers(0, 10**6), flat=st.booleans())
def test_box_positions_keep_every_pair_apart_inside_the_box(n, spacing, seed, flat):
    side = 3.0 * spacing * math.sqrt(n)  # area ~ 9 n spacing^2: far below the random-addition jamming limit
    lo, hi = [0.0, -side / 2, 1.0], [side, side / 2, 1.0 if flat else 2.0]
    p = placement.box_positions(np.random.default_rng(seed), n, lo, hi, spacing)
    assert p.shape == (n, 3)
    assert np.all(p >= np.array(lo) - ROUND) and np.all(p <= np.array(hi) + ROUND)
    if n > 1:
        assert loop_min_distance(p) >= spacing - ROUND


def test_box_positions_refuse_impossible_and_too_crowded_requests():
    with pytest.raises(ConfigError, match="sphere-packing bound"):
        placement.box_positions(np.random.default_rng(0), 50, [0, 0, 1], [3, 3, 1], 1.0)
    # below the packing bound but beyond what random addition reaches quickly
    with pytest.raises(ConfigError, match=r"placed only \d+ of 12"):
        placement.box_positions(np.random.default_rng(0), 12, [0, 0, 1], [3, 3, 1], 1.0, max_attempts=300)


# ---------------------------------------------------------------------------------- obstacles


def loop_gaps(obs, inflation):
    return [math.hypot(a[0] - b[0], a[1] - b[1]) - (a[2] + inflation) - (b[2] + inflation)
            for a, b in itertools.combinations(obs, 2)]


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10**6), density=st.floats(0.0, 0.06), gap=st.floats(0.8, 2.0))
def test_obstacle_field_keeps_free_gaps_walls_and_a_clear_corridor_start(seed, density, gap):
    x_range, y_range, inflation = (10.0, 25.0), (-7.0, 7.0), 0.3
    try:
        obs = placement.obstacle_field(np.random.default_rng(seed), density, x_range, y_range, gap=gap,
                                 inflation=inflation)
    except ConfigError as exc:
        # dense fields with wide gaps may not fit: the generator must then say so, not return fewer cylinders
        assert "lower the density or the gap" in str(exc)
        hypothesis.assume(False)
    assert obs.shape == (round(density * 15.0 * 14.0), 3)
    assert all(g >= gap - ROUND for g in loop_gaps(obs, inflation))
    np.testing.assert_allclose(placement.free_gaps(obs, inflation), loop_gaps(obs, inflation), atol=ROUND)
    ro = obs[:, 2] + inflation
    assert np.all(obs[:, 0] - ro >= x_range[0] - ROUND)  # nothing reaches into the corridor before the field
    assert np.all(obs[:, 0] + ro <= x_range[1] + ROUND)
    assert np.all(obs[:, 1] - ro - y_range[0] >= gap - ROUND)
    assert np.all(y_range[1] - obs[:, 1] - ro >= gap - ROUND)
    assert np.all((obs[:, 2] >= 0.35) & (obs[:, 2] <= 0.5))


def test_obstacle_field_refuses_a_density_it_cannot_place():
    with pytest.raises(ConfigError, match=r"placed only \d+ of 42 cylinders"):
        placement.obstacle_field(np.random.default_rng(0), 0.2, (10, 25), (-7, 7), gap=1.5, max_attempts=3000)
    with pytest.raises(ConfigError, match="too small for one inflated cylinder"):
        placement.obstacle_field(np.random.default_rng(0), 0.5, (0, 1), (-7, 7))


# ---------------------------------------------------------------------------------- formations


def config_phase_sets(path, k=0):
    s = load_scenario(path)
    ph = s.phases[k]
    return ph.offsets_array(), {tuple(e) for e in ph.edges}


def uav_map_by_offset(slot_offsets, uav_offsets):
    """slot -> UAV (0-based) by matching offsets (the configs give 7 decimals)."""
    out = {}
    for k, o in enumerate(slot_offsets):
        d = np.linalg.norm(uav_offsets - o, axis=1)
        assert d.min() < 1e-6  # m: the config's 7-decimal rounding
        out[k] = int(np.argmin(d))
    return out


def test_ring_of_seven_is_the_spec_hexagon_with_its_graph():
    f = formations.formation_shape("ring", 7)
    offsets, edges = config_phase_sets(HEXAGON)
    m = uav_map_by_offset(f.offsets, offsets)
    assert sorted(m.values()) == list(range(7))
    mapped = {(m[a - 1] + 1, m[b - 1] + 1) for a, b in formations.formation_graph("ring", 7)}
    assert mapped == edges


@pytest.mark.parametrize("k,letter", [(0, "M"), (1, "A"), (2, "S")])
def test_letters_are_the_spec_letters_config(k, letter):
    f = formations.formation_shape(letter, 9)
    offsets, edges = config_phase_sets(LETTERS, k)
    np.testing.assert_allclose(f.offsets, offsets, atol=1e-12)  # the same 7-decimal numbers
    assert set(formations.formation_graph(letter, 9)) == edges


def test_letters_exist_for_nine_uavs_only_and_rescale():
    with pytest.raises(ConfigError, match="exists for n = 9"):
        formations.formation_shape("M", 8)
    f = formations.formation_shape("A", 9, spacing=1.5)
    assert loop_min_distance(f.offsets) == pytest.approx(1.5, abs=ROUND)


@pytest.mark.parametrize("kind", ["ring", "grid", "wedge"])
@pytest.mark.parametrize("n", [1, 2, 3, 5, 7, 8, 13, 26, 100])
def test_shapes_have_the_spacing_and_graphs_satisfy_theorem_3_1(kind, n):
    f = formations.formation_shape(kind, n, spacing=1.7)
    assert f.offsets.shape == (n, 3)
    np.testing.assert_array_equal(f.offsets[f.root], 0.0)
    assert np.all(f.offsets[:, 2] == 0.0)
    if n > 1:
        assert loop_min_distance(f.offsets) == pytest.approx(1.7, abs=ROUND)
    for topology in ("broadcast_chain", "star"):
        edges = formations.formation_graph(kind, n, gamma=GAMMA, h=H, topology=topology)
        g = nx.DiGraph()
        g.add_nodes_from(range(1, n + 1))
        g.add_edges_from(edges)
        assert len(set(edges)) == len(edges) and all(a != b for a, b in edges)
        roots = [r for r in g if len(nx.descendants(g, r)) == n - 1]  # a directed spanning tree from r
        assert f.root + 1 in roots
        in_degree = max((sum(1 for _, b in edges if b == v) for v in range(1, n + 1)), default=0)
        assert in_degree <= 2 and math.sqrt(in_degree) <= GAMMA < 1 / H  # Theorem 3.1's hypotheses


def test_refused_graphs_name_the_failed_hypothesis():
    with pytest.raises(GraphError, match=r"Assumption 3.1 \(a directed spanning tree\)"):
        formations.formation_graph("ring", 7, topology="chain")  # the ring alone never hears the centre
    low_gamma = r"sqrt\(Delta\) <= gamma: Delta = 2 needs gamma >= 1.414, got gamma = 1.2"
    with pytest.raises(GraphError, match=low_gamma):
        formations.formation_graph("ring", 7, gamma=1.2)
    with pytest.raises(GraphError, match=r"gamma < 1/h: 1/h = 20, got gamma = 25"):
        formations.formation_graph("grid", 9, gamma=25.0)
    formations.formation_graph("ring", 7, gamma=1.2, topology="star")  # Delta = 1 <= 1.44: accepted


def test_assignment_is_optimal_and_puts_the_root_mid_line():
    f = formations.formation_shape("ring", 5)
    p0 = placement.line_positions(np.random.default_rng(4), 5, 1.5, length=8.0)
    slot = formations.assign_slots(p0, f)
    assert sorted(slot) == list(range(5)) and slot[2] == f.root  # the middle of the line is the root
    rel = p0[:, :2] - p0[2, :2]

    def cost(s):
        return sum(float(np.sum((rel[i] - f.offsets[s[i], :2]) ** 2)) for i in range(5) if i != 2)

    others = [k for k in range(5) if k != f.root]
    best = min(cost([*p[:2], f.root, *p[2:]]) for p in itertools.permutations(others))
    assert cost(slot) == pytest.approx(best, abs=1e-9)  # m^2: sums of a few squares


# ---------------------------------------------------------------------------------- scenarios


def base():
    return load_scenario(HEXAGON)


def test_random_scenario_is_validated_data_fixed_by_the_seed():
    kw = {"positions": {"kind": "line", "min_spacing": 1.5, "length": 11.0, "jitter": 0.25},
          "obstacles": {"density": 0.045, "x_range": [10.0, 20.0]}}
    d1 = gen.random_scenario(base(), np.random.default_rng(5), **kw)
    d2 = gen.random_scenario(base(), np.random.default_rng(5), **kw)
    d3 = gen.random_scenario(base(), np.random.default_rng(6), **kw)
    s1, s2, s3 = (scenario_from_dict(d) for d in (d1, d2, d3))
    assert s1.digest() == s2.digest() != s3.digest()
    assert s1.phases == base().phases  # the hexagon formation is kept
    p0 = np.asarray(s1.scenario.initial_positions)
    assert loop_min_distance(p0) >= 1.5 - ROUND
    assert s1.obstacles_array().shape[0] == round(0.045 * 10 * 14)
    assert min(loop_gaps(s1.obstacles_array(), s1.scenario.r_uav)) >= 1.5 - ROUND


def test_random_scenario_grows_the_swarm_with_a_generated_formation():
    box = {"kind": "box", "lo": [-8, -6, 1.5], "hi": [0, 6, 1.5], "min_spacing": 1.5}
    d = gen.random_scenario(base(), np.random.default_rng(1), n=12, positions=box,
                            formation={"kind": "grid", "topology": "star"})
    s = scenario_from_dict(d)
    assert s.n_agents == 12 and len(s.phases) == 1 and len(s.phases[0].edges) == 11
    p0 = np.asarray(s.scenario.initial_positions)
    assert np.all(p0 >= np.asarray(s.scenario.p_min)) and np.all(p0 <= np.asarray(s.scenario.p_max))
    # docs/scenarios.md#timeline box rule
    assert s.scenario.p_max[0] >= p0[:, 0].mean() + s.sim.duration * 1.0 + 6.0 - ROUND
    formed = gen.random_scenario(base(), np.random.default_rng(1), n=9, formation="wedge",
                                 positions={"kind": "formed", "x": 1.0, "y": 0.0, "z": 1.5, "jitter": 0.1})
    s = scenario_from_dict(formed)
    p0, off = np.asarray(s.scenario.initial_positions), s.phases[0].offsets_array()
    root = int(np.argmin(np.linalg.norm(off, axis=1)))
    assert np.max(np.abs(p0 - p0[root] - off)[:, :2]) <= 0.2 + ROUND  # two jitters of at most 0.1 m


def test_random_scenario_refuses_colliding_or_impossible_requests():
    with pytest.raises(ConfigError, match="already in collision"):
        gen.random_scenario(base(), np.random.default_rng(0), positions={"kind": "line", "min_spacing": 0.5})
    with pytest.raises(ConfigError, match="in collision when formed"):
        gen.random_scenario(base(), np.random.default_rng(0), formation={"kind": "ring", "spacing": 0.5})
    hexagon = load_scenario(HEXAGON)  # a cylinder on UAV 4's start: not loadable, so set on the validated base
    on_start = dataclasses.replace(hexagon, scenario=dataclasses.replace(hexagon.scenario,
                                                                         obstacles=((0.3, 0.0, 0.4),)))
    with pytest.raises(ConfigError, match="UAV 4 starts inside inflated cylinder 1"):
        gen.random_scenario(on_start, np.random.default_rng(0), positions="line")
    with pytest.raises(GraphError, match="Assumption 3.1"):
        gen.random_scenario(base(), np.random.default_rng(0), formation={"kind": "ring", "topology": "chain"})


def test_a_generated_scenario_passes_repro_check(tmp_path):
    data = gen.random_scenario(base(), np.random.default_rng(2), n=25, formation="grid")
    path = tmp_path / "generated.toml"
    path.write_text(dump_toml(data))
    assert scenario_from_dict(tomllib.loads(path.read_text())).digest() == scenario_from_dict(data).digest()
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert cli_main(["check", str(path), "--json"]) == 0
    (row,) = json.loads(buf.getvalue())
    assert row["spanning_tree"] and row["theorem_hypotheses_hold"] and row["converges"]
