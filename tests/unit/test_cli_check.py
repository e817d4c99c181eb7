"""Tests of ``repro check`` through ``repro.cli.main`` (exit codes, JSON keys, one-line errors).

The JSON numbers are compared with an independent computation: Xi assembled from the paper's blocks
and numpy.linalg.eigvals (diagonalisable graph), networkx for the spanning tree.
"""

import json
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from repro.cli import main

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
ISSUE_KEYS = ("spanning_tree", "roots", "nonnegative", "min_entry", "positive_diagonal", "row_sums_one",
              "eig1_multiplicity", "others_inside", "slem", "gamma_bound_ok", "theorem_hypotheses_hold",
              "converges")


def run_json(capsys, *argv):
    code = main(["check", *argv, "--json"])
    out = capsys.readouterr().out
    return code, json.loads(out)


def test_issue_example(capsys):
    code, d = run_json(capsys, "--edges", "4>1,4>2,2>1", "--n", "7", "--gamma", "2", "--h", "0.05")
    assert code == 0
    assert set(ISSUE_KEYS) <= set(d)
    # nodes 3, 5, 6, 7 hear no one and are heard by no one: five source components {3}, {4}, {5}, {6}, {7}
    assert d["spanning_tree"] is False and d["roots"] == []
    assert d["eig1_multiplicity"] == 5
    assert d["converges"] is False and d["theorem_hypotheses_hold"] is False
    assert d["gamma_bound_ok"] is True  # Delta = 2 (UAV 1 hears 4 and 2): sqrt 2 <= 2 < 20
    assert d["nonnegative"] is True and d["positive_diagonal"] is True and d["row_sums_one"] is True
    assert d["slem"] == 1.0
    assert "nodes {3, 5, 6, 7} cannot be reached" in d["spanning_tree_problem"]


def _independent(edges, n, gamma, h):
    a = np.zeros((n, n))
    for s, t in edges:
        a[t - 1, s - 1] = 1.0
    d = a.sum(axis=1)
    xi = np.zeros((2 * n, 2 * n))
    for i in range(n):
        xi[2 * i:2 * i + 2, 2 * i:2 * i + 2] = [[1 - gamma * h, gamma * h],
                                                [gamma * h - d[i] * h / gamma, 1 - gamma * h]]
        for j in range(n):
            if a[i, j]:
                xi[2 * i + 1, 2 * j] = a[i, j] * h / gamma
    lam = np.linalg.eigvals(xi)
    ones = np.abs(lam - 1) < 1e-8
    mods = np.sort(np.abs(np.delete(lam, np.argmin(np.abs(lam - 1)))))[::-1]
    dg = nx.DiGraph(edges)
    dg.add_nodes_from(range(1, n + 1))
    roots = sorted(r for r in dg.nodes if len(nx.descendants(dg, r)) == n - 1)
    return {"slem": mods[0], "mult": int(ones.sum()), "roots": roots, "min": xi.min()}


@pytest.mark.parametrize(
    ("edges_text", "n", "gamma"),
    [("1>2,2>3,3>4,4>1,1>3", 4, 1.5), ("4>1,4>2,4>3,2>1,1>3,3>2", 4, 2.0),
     ("1>2,2>3,3>1,3>4,4>5,5>4", 5, 0.9)],
)
def test_json_agrees_with_independent_computation(capsys, edges_text, n, gamma):
    edges = [tuple(int(x) for x in e.split(">")) for e in edges_text.split(",")]
    code, d = run_json(capsys, "--edges", edges_text, "--n", str(n), "--gamma", str(gamma), "--h", "0.05")
    ref = _independent(edges, n, gamma, 0.05)
    assert code == 0
    assert d["slem"] == pytest.approx(ref["slem"], abs=1e-9)  # simple eigenvalues: eig accurate to ~1e-14
    assert d["eig1_multiplicity"] == ref["mult"]
    assert d["roots"] == ref["roots"]
    assert d["min_entry"] == pytest.approx(ref["min"], abs=1e-15)
    assert d["converges"] == (ref["mult"] == 1 and ref["slem"] < 1)


def test_readable_table_for_one_graph(capsys):
    assert main(["check", "--edges", "1>2,2>3,4>5"]) == 0  # n defaults to the largest id, Table I gains
    out = capsys.readouterr().out
    assert "converges" in out and "SLEM" in out
    assert "no directed spanning tree" in out
    assert "does NOT converge" in out


def test_every_config_topology(capsys):
    assert main(["check", "--config-root", str(CONFIGS)]) == 0
    out = capsys.readouterr().out
    for name in ("hexagon", "letters"):
        assert name in out
    assert out.count("0.98660") >= 4  # docs/spectral.md#cases: hexagon, M, A, S all have SLEM 0.98660
    code, rows = run_json(capsys, "--config-root", str(CONFIGS))
    assert code == 0
    phases = {(r["scenario"], r["phase"]): r for r in rows}
    for key, root in ((("hexagon", "hexagon"), [4]), (("letters", "M"), [5]), (("letters", "A"), [5]),
                      (("letters", "S"), [5])):
        assert phases[key]["roots"] == root
        assert phases[key]["theorem_hypotheses_hold"] and phases[key]["converges"]
        assert phases[key]["statespace_poles_match"] is True


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--edges", "4>1,4-2"], "SRC>DST"),
        (["--edges", "4>1,4>9", "--n", "7"], "dst UAV 9 does not exist"),
        (["--edges", "4>1", "--gamma", "0"], "--gamma"),
        (["--edges", "4>1", "--gamma", "-2"], "--gamma"),
        (["--edges", "4>1", "--gamma", "abc"], "--gamma: expected a number"),
        (["--edges", "4>1", "--h", "nan"], "--h"),
        (["--edges", "4>1", "--n", "x"], "--n"),
        (["--edges", "3>3"], "self-loop"),
        (["--edges", "1>2,1>2"], "appears twice"),
        (["--n", "3"], "only meaningful with --edges"),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, argv, fragment):
    assert main(["check", *argv]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("repro check: error:")
    assert fragment in lines[0]


def test_no_configs_found_is_an_error(capsys, tmp_path):
    assert main(["check", "--config-root", str(tmp_path)]) == 2
    assert "no scenario files" in capsys.readouterr().err


def test_report_option_writes_the_claims_report(capsys, tmp_path):
    out = tmp_path / "sub" / "REPORT.md"
    claims_path = CONFIGS.parent / "paper_check" / "claims.toml"
    argv = ["check", "--edges", "1>2", "--json", "--config-root", str(CONFIGS), "--claims", str(claims_path),
            "--report", str(out)]
    assert main(argv) == 0
    captured = capsys.readouterr()
    json.loads(captured.out)  # stdout stays one JSON object
    assert "wrote the claims report" in captured.err
    text = out.read_text(encoding="utf-8")
    assert "| C17 |" in text and "| E5 |" in text
