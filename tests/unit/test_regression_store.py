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
