"""``repro check`` explains itself: a scenario without spanning tree gets the table, Xi >= 0 names its entry.

Oracle for the entry: Xi assembled here from the paper's blocks (eq. 5) and its minimum located by numpy.
"""

from pathlib import Path

import numpy as np

from repro.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_a_scenario_without_spanning_tree_prints_the_table(tmp_path, capsys):
    cfg = tmp_path / "split.toml"
    cfg.write_text(f'extends = "{(ROOT / "configs" / "hexagon_short.toml").as_posix()}"\n'
                   "[[phases]]\nname = \"split\"\n"
                   "offsets = [[0,0,0],[1.5,0,0],[3,0,0],[4.5,0,0],[6,0,0],[7.5,0,0],[9,0,0]]\n"
                   "edges = [[1, 2], [3, 4]]\n")
    assert main(["check", str(cfg)]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    header, dashes, row = out.splitlines()[:3]
    spans, start = [], 0
    for run in dashes.split("  "):  # the columns are the runs of '-' separated by two spaces
        spans.append((start, start + len(run)))
        start += len(run) + 2
    cells = {header[a:b].strip(): row[a:b].strip() for a, b in spans}
    assert cells["phase"] == "split" and cells["mult(1)"] == "5" and cells["converges"] == "NO"
    assert "none" in row  # no roots
    assert "has no directed spanning tree" in out and "does NOT converge" in out


def test_negative_xi_entry_is_named(capsys):
    gamma, h = 0.5, 0.05  # gamma < sqrt(Delta) = 1: the entry -h / gamma * a_ij < 1 - ... goes negative
    assert main(["check", "--edges", "1>2,2>3", "--gamma", str(gamma), "--h", str(h)]) == 0
    out = capsys.readouterr().out
    a = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    blk_a = np.array([[1 - gamma * h, gamma * h], [gamma * h, 1 - gamma * h]])
    blk_b = np.array([[0.0, 0.0], [h / gamma, 0.0]])
    xi = np.kron(np.eye(3), blk_a) - np.kron(np.diag(a.sum(1)) - a, blk_b)
    r, c = np.unravel_index(np.argmin(xi), xi.shape)
    line = next(s for s in out.splitlines() if s.startswith("Xi >= 0 fails"))
    assert line.startswith(f"Xi >= 0 fails: Xi[{r + 1}, {c + 1}] = {xi[r, c]:.6g}")
    assert f"y~ of UAV {r // 2 + 1}" in line  # the negative entries are the y~ rows (B's lower-left h / gamma)
