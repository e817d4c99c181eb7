"""``repro check``: Theorem 3.1 checks for one graph or for every phase topology of every scenario.

- ``repro check --edges "4>1,4>2,2>1" --n 7 --gamma 2 --h 0.05 [--json]`` checks one graph;
- ``repro check [SCENARIO.toml ...] [--json]`` checks every phase of the given scenario files, or
  of ``configs/scenarios/*.toml`` by default;
- ``--report FILE`` also evaluates the paper's claims (:mod:`repro.experiments.claims`) and writes the Markdown
  report "paper says / code gives / holds" with the errata table.

Exit status 0 whenever the check ran (whatever the verdict); bad input raises
:class:`~repro.errors.GraphError` / :class:`~repro.errors.ConfigError`, which ``repro.cli`` turns into
a one-line message and status 2. See docs/spectral.md for what each column means.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from repro.core.convergence import exact_gamma_min
from repro.core.theory import SpectralReport, check
from repro.core.topology import Digraph, parse_edges
from repro.errors import ConfigError
from repro.io.tables import text_table

TABLE_I_GAMMA = 2.0
"""Table I of the paper: gamma = 2 [1/s]."""
TABLE_I_H = 0.05
"""Table I of the paper: h = 0.05 [s]."""


def add_parser(sub) -> None:
    p = sub.add_parser(
        "check",
        help="Theorem 3.1 checks (Xi stochastic, spectrum, exact convergence) for graphs",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO.toml",
                   help="scenario files to check (default: every configs/scenarios/*.toml)")
    p.add_argument("--edges", metavar="EDGES",
                   help="check one graph: 'SRC>DST,...' with 1-based ids, DST receives from SRC")
    p.add_argument("--n", metavar="N", help="number of UAVs for --edges (default: the largest id)")
    p.add_argument("--gamma", metavar="GAMMA",
                   help=f"damping gain [1/s] (default: the scenario's, or {TABLE_I_GAMMA} with --edges)")
    p.add_argument("--h", metavar="H",
                   help=f"step [s] (default: the scenario's, or {TABLE_I_H} with --edges)")
    p.add_argument("--config-root", default="configs", metavar="DIR",
                   help="directory holding scenarios/*.toml (default: configs)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--report", metavar="FILE",
                   help="also evaluate the paper's claims and write the Markdown report to FILE")
    p.add_argument("--claims", default="paper_check/claims.toml", metavar="FILE",
                   help="claims table for --report (default: paper_check/claims.toml)")
    p.set_defaults(func=run)


def _positive(text: str | None, name: str) -> float | None:
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"{name}: expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{name}: expected a finite number > 0, got {text!r}")
    return value


def _count(text: str | None) -> int | None:
    if text is None:
        return None
    try:
        value = int(text)
    except ValueError:
        raise ConfigError(f"--n: expected a positive integer (number of UAVs), got {text!r}") from None
    if value < 1:
        raise ConfigError(f"--n: expected a positive integer (number of UAVs), got {text!r}")
    return value


def run(args) -> int:
    gamma = _positive(args.gamma, "--gamma")
    h = _positive(args.h, "--h")
    code = _run_checks(args, gamma, h)
    if args.report:
        _write_report(Path(args.report), args.config_root, args.claims)
    return code


def _write_report(path: Path, config_root: str, claims_path: str) -> None:
    from repro.experiments import claims, errata
    from repro.experiments.claims_report import render_report
    from repro.io.results import atomic_write_text

    ctx = claims.ClaimContext(config_root=config_root, claims_path=claims_path)
    text = render_report(claims.evaluate(ctx=ctx), errata.evaluate_errata(ctx))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, text)
    except OSError as exc:
        raise ConfigError(f"--report: cannot write {path}: {exc.strerror}") from exc
    print(f"repro check: wrote the claims report to {path}", file=sys.stderr)


def _run_checks(args, gamma: float | None, h: float | None) -> int:
    if args.edges is not None:
        if args.scenarios:
            raise ConfigError("check: give either --edges or scenario files, not both")
        rows = [_check_edges(args.edges, _count(args.n), gamma, h)]
        if args.json:
            row = rows[0]
            print(json.dumps(row["report"].to_json_dict() | {"gamma_min_exact": row["gamma_min_exact"]}))
        else:
            print(_render_single(rows[0]))
        return 0
    if args.n is not None:
        raise ConfigError("--n: only meaningful with --edges")
    rows = _check_scenarios(args.scenarios, args.config_root, gamma, h)
    if args.json:
        print(json.dumps([
            {"scenario": r["scenario"], "phase": r["phase"], "source": r["source"]}
            | r["report"].to_json_dict() | {"gamma_min_exact": r["gamma_min_exact"]}
            for r in rows
        ], indent=1))
    else:
        print(_render_table(rows))
        for r in rows:
            if not r["report"].converges:
                print(f"{r['scenario']} / {r['phase']}: " + "; ".join(_verdict(r["report"])))
    return 0


def _row(graph: Digraph, gamma: float, h: float, **labels) -> dict:
    report = check(graph, gamma, h, statespace=True)
    g_min = exact_gamma_min(graph, h)
    return labels | {"report": report, "gamma_min_exact": None if math.isnan(g_min) else g_min}


def _check_edges(text: str, n: int | None, gamma: float | None, h: float | None) -> dict:
    edges = parse_edges(text)
    if n is None:
        if not edges:
            raise ConfigError("--n: required when --edges is empty")
        n = max(max(e) for e in edges)
    graph = Digraph.from_edges(n, edges)
    return _row(graph, TABLE_I_GAMMA if gamma is None else gamma, TABLE_I_H if h is None else h,
                scenario="--edges", phase=text, source="--edges")


def _check_scenarios(files, root: str, gamma: float | None, h: float | None) -> list[dict]:
    from repro.io.config import load_scenario, scenario_paths

    paths = [Path(f) for f in files] if files else scenario_paths(root)
    if not paths:
        raise ConfigError(
            f"check: no scenario files found under {Path(root, 'scenarios')}; pass --edges, scenario files, "
            f"or --config-root"
        )
    rows = []
    for path in paths:
        sc = load_scenario(path)
        for ph in sc.phases:
            graph = Digraph.from_edges(sc.n_agents, ph.edges)
            rows.append(_row(graph, sc.law.gamma if gamma is None else gamma, sc.nmpc.h if h is None else h,
                             scenario=sc.name, phase=ph.name, source=str(path)))
    return rows


def _yes(flag: bool | None) -> str:
    return {True: "yes", False: "NO", None: "-"}[flag]


def _fmt_ids(ids) -> str:
    return "{" + ",".join(str(i + 1) for i in ids) + "}" if ids else "none"


def _cells(r: SpectralReport, g_min) -> dict[str, str]:
    tau = r.convergence_time_constant_s
    return {
        "n": str(r.n),
        "Delta": f"{r.delta:g}",
        "gamma": f"{r.gamma:g}",
        "sqrt(D)<=g<1/h": _yes(r.gamma_bound_ok),
        "tree G/Xi (roots)": f"{_yes(r.digraph_spanning_tree)}/{_yes(r.xi_graph_spanning_tree)} "
                             f"{_fmt_ids(r.digraph_roots)}",
        "Xi>=0 (min)": f"{_yes(r.xi_nonnegative)} ({r.xi_min_entry:.4g})",
        "diag>0": _yes(r.xi_positive_diagonal),
        "rows=1": _yes(r.xi_row_sums_one),
        "mult(1)": str(r.eig1_alg_multiplicity),
        "others<1": _yes(r.others_inside_unit_circle),
        "SLEM": f"{r.slem:.5f}",
        "tau [s]": f"{tau:.3g}" if math.isfinite(tau) else "inf",
        "gamma_min": "-" if g_min is None else f"{g_min:.3f}",
        "Thm 3.1": _yes(r.theorem_hypotheses_hold),
        "converges": _yes(r.converges),
        "ss poles": _yes(r.statespace_poles_match),
    }


def _render_table(rows: list[dict]) -> str:
    cells = [{"scenario": r["scenario"], "phase": r["phase"]} | _cells(r["report"], r["gamma_min_exact"])
             for r in rows]
    headers = list(cells[0])
    legend = (
        "h = {h}. Thm 3.1 = spanning tree and sqrt(Delta) <= gamma < 1/h (sufficient); converges = exact "
        "criterion (eigenvalue 1 simple, all others |lambda| < 1); gamma_min = exact infimum of convergent "
        "gamma; ss poles = python-control poles match eig(Xi)."
    ).format(h=", ".join(sorted({f"{r['report'].h:g}" for r in rows})))
    return text_table(headers, [[c[h] for h in headers] for c in cells]) + "\n\n" + legend


def _render_single(row: dict) -> str:
    r: SpectralReport = row["report"]
    c = _cells(r, row["gamma_min_exact"])
    items = [("edges", row["phase"]), ("h [s]", f"{r.h:g}")] + list(c.items()) + [
        ("row sum error", f"{r.xi_row_sum_error:.2e}"),
        ("mult(1) from direct eig", str(r.eig1_alg_multiplicity_numeric)),
        ("SLEM from direct eig", f"{r.slem_direct:.6f}"),
    ]
    width = max(len(k) for k, _ in items)
    lines = [f"{k.ljust(width)}  {v}" for k, v in items]
    return "\n".join(lines + [""] + _verdict(r))


def _verdict(r: SpectralReport) -> list[str]:
    lines = []
    if r.spanning_tree_problem:
        lines.append(r.spanning_tree_problem)
    if negative := r.xi_negative_entry():
        lines.append(negative)
    lines.append(
        "Theorem 3.1 hypotheses " + ("hold" if r.theorem_hypotheses_hold else "do not hold")
        + f" (spanning tree: {_yes(r.digraph_spanning_tree)}, sqrt(Delta) = {r.gamma_min_bound:.4g} <= "
        f"gamma = {r.gamma:g} < 1/h = {r.gamma_max:g}: {_yes(r.gamma_bound_ok)})"
    )
    lines.append(
        "The reference model " + ("converges" if r.converges else "does NOT converge")
        + f" (exact criterion: mult(1) = {r.eig1_alg_multiplicity}, SLEM = {r.slem:.6f})"
    )
    return lines
