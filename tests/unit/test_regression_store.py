"""The stored summary numbers of the slow regression test: the file covers every figure run and every
tolerated key, names the command that wrote it, and the comparison flags exactly the numbers that moved."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _regression():
    spec = importlib.util.spec_from_file_location("paper_check_regression", ROOT / "paper_check" / "regression.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


regression = _regression()


def test_the_stored_file_covers_the_figure_runs_and_every_tolerance():
    data = json.loads(regression.EXPECTED.read_text(encoding="utf-8"))
    assert "paper_check/regression.py" in data["provenance"]["command"]
    rev = data["provenance"]["git_revision"]
    assert len(rev) == 40 and not rev.endswith("+dirty"), f"{regression.EXPECTED.name} was written from {rev}"
    assert set(data["runs"]) == set(regression.manifest_runs())
    for numbers in data["runs"].values():
        assert set(numbers) == set(regression.TOLERANCES)


def test_compare_flags_only_what_moved_beyond_its_tolerance():
    stored = {"hexagon": {"min_dij": 1.30, "failed_solves": 0, "min_dim": 0.015}}
    same = {"hexagon": {"min_dij": 1.30 + 0.009, "failed_solves": 0, "min_dim": 0.015}}
    assert regression.compare(stored, same) == []
    moved = {"hexagon": {"min_dij": 1.30 - 0.011, "failed_solves": 1, "min_dim": 0.015}}
    lines = regression.compare(stored, moved)
    assert len(lines) == 2 and lines[0].startswith("hexagon.min_dij") and lines[1].startswith("hexagon.failed_solves")
    assert regression.compare(stored, {**same, "extra": {}}) == ["run 'extra' is new: regenerate with --write"]
    # a metric that is undefined (None in the summary) on one side only has moved
    assert regression.compare({"r": {"min_dim": None}}, {"r": {"min_dim": 0.1}}) == ["r.min_dim: stored None, now 0.1"]


def test_the_command_fails_in_one_line_on_a_bad_results_path(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    code = regression.main(["--results", str(blocker / "sub")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("regression: error:") and err.count("\n") == 1


def test_runs_meant_to_collide_are_held_to_collides_and_a_band():
    stored = {"crossing_first": {"min_dij": 0.40, "collisions_uav": 32}, "hexagon": {"min_dij": 1.30,
                                                                                    "collisions_uav": 0}}
    # deeper or shallower by 3 % of the threshold, 40 samples instead of 32: still the same collision
    assert regression.compare(stored, {"crossing_first": {"min_dij": 0.43, "collisions_uav": 40},
                                       "hexagon": {"min_dij": 1.30, "collisions_uav": 0}}) == []
    # out of the band, or no longer colliding, has moved
    lines = regression.compare(stored, {"crossing_first": {"min_dij": 0.46, "collisions_uav": 0},
                                        "hexagon": {"min_dij": 1.30, "collisions_uav": 1}})
    assert [ln.split(":")[0] for ln in lines] == ["crossing_first.min_dij", "crossing_first.collisions_uav",
                                                  "hexagon.collisions_uav"]
    # a safe run keeps the strict tolerances: 2 % of d_ij is a move
    assert regression.compare(stored, {**stored, "hexagon": {"min_dij": 1.28, "collisions_uav": 0}})


def test_box_input_and_slack_are_guarded():
    for key in ("box_violation_m", "input_box_violation", "max_slack"):
        assert key in regression.TOLERANCES
    base = {"r": {"box_violation_m": 0.0, "input_box_violation": 0.0, "max_slack": 0.0}}
    assert regression.compare(base, {"r": {"box_violation_m": 0.002, "input_box_violation": 1e-9,
                                           "max_slack": 0.02}}) != []
    assert len(regression.compare(base, {"r": {"box_violation_m": 0.002, "input_box_violation": 1e-9,
                                               "max_slack": 0.02}})) == 3


def test_write_refuses_a_dirty_tree(tmp_path, capsys, monkeypatch):
    import repro.io.results as res

    monkeypatch.setattr(res, "git_revision", lambda root=None: "0" * 40 + "+dirty")
    assert regression.main(["--results", str(tmp_path), "--write"]) == 2
    err = capsys.readouterr().err
    assert "clean tree" in err and err.count("\n") == 1
    assert not any(tmp_path.iterdir())  # refused before simulating anything
