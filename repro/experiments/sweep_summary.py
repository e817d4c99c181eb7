"""A sweep's results: the summary table (one row per finished run, ``summary.csv``), the fault report (Markdown)
and the sweep figures, all from the runs' saved ``meta.json`` and arrays.

Figures are drawn by :mod:`repro.plotting.sweep` from the table and the worst run, which this module picks
and loads.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from repro.core.verdict import verdict
from repro.errors import ReproError
from repro.experiments.sweep_plan import FIGURES_DIR, MANIFEST, RUNS_DIR, SUMMARY, RunSpec
from repro.io import results
from repro.io.config import scenario_from_dict
from repro.io.paths import contained
from repro.io.sweep_config import SweepSpec
from repro.io.tables import fmt, table

__all__ = ["CONVERGED_EPS_F_PER_EDGE", "CONVERGED_EPS_V", "SUMMARY_COLUMNS", "TIMING_COLUMNS", "summary_table",
           "label_vector_levels", "level_label", "write_summary", "levels", "fault_report", "stopped_uav_note",
           "axis_positions", "sweep_figures"]

CONVERGED_EPS_F_PER_EDGE = 0.05
"""C8: eps_f / |E| < 0.05 m at the end of the run (docs/claims.md)."""
CONVERGED_EPS_V = 0.05
"""C9: max_i ||v_i - v*|| < 0.05 m/s at the end of the run (docs/claims.md)."""

SUMMARY_COLUMNS = (
    "collisions", "collisions_uav", "collisions_obstacle", "min_dij", "min_dim", "min_clearance",
    "final_eps_f", "final_eps_f_per_edge", "final_max_eps_v", "failed_solves", "fallback_solves",
    "max_slack", "slack_steps", "safe", "converged", "success", "verdict", "aborted", "all_qps_failed",
    "collision_pairs", "collision_obstacles", "box_violation_m", "healthy_final_eps_f_per_edge",
    "healthy_final_max_eps_v", "wall_time_s",
)
"""Metric columns of ``summary.csv`` (after ``index``, ``key``, the parameters, n_agents, n_obstacles)."""
TIMING_COLUMNS = ("wall_time_s",)
"""Columns that depend on the machine, not on the seed (left out when comparing two executions)."""


def _row(run: RunSpec, meta: dict) -> dict:
    m = meta["summary"]
    min_dim = m.get("min_dim")
    coll = int(m["collisions_uav"]) + int(m["collisions_obstacle"])
    converged = bool(m["final_eps_f_per_edge"] < CONVERGED_EPS_F_PER_EDGE
                     and m["final_max_eps_v"] < CONVERGED_EPS_V)
    row = {"index": run.index, "key": run.key, **run.params, "n_agents": run.scenario.n_agents,
           "n_obstacles": int(run.scenario.obstacles_array().shape[0])}
    row.update({
        "collisions": coll,
        "collisions_uav": int(m["collisions_uav"]),
        "collisions_obstacle": int(m["collisions_obstacle"]),
        "min_dij": m["min_dij"],
        "min_dim": np.nan if min_dim is None else min_dim,
        "min_clearance": np.nan if m.get("min_clearance") is None else m["min_clearance"],
        "final_eps_f": m["final_eps_f"],
        "final_eps_f_per_edge": m["final_eps_f_per_edge"],
        "final_max_eps_v": m["final_max_eps_v"],
        "failed_solves": int(m["failed_solves"]),
        "fallback_solves": int(m["fallback_solves"]),
        "max_slack": m["max_slack"],
        "slack_steps": int(m["slack_steps"]),
        "safe": coll == 0,
        "converged": converged,
        "success": coll == 0 and converged,
        **verdict(m).columns(),
        # a stop-fault run: the UAVs that kept flying and the edges between them (nan without a stop)
        "healthy_final_eps_f_per_edge": m.get("healthy_final_eps_f_per_edge", np.nan),
        "healthy_final_max_eps_v": m.get("healthy_final_max_eps_v", np.nan),
        "wall_time_s": m.get("wall_time_s", np.nan),
    })
    return row


def summary_table(out_dir: str | Path, spec: SweepSpec | None = None, runs: list[RunSpec] | None = None):
    """The sweep's summary as a :class:`pandas.DataFrame`, one row per finished run, in run order.

    Without ``runs`` the run list is read from ``OUT/sweep.json`` (and the scenarios from the runs' meta).
    """
    import pandas as pd

    out = Path(out_dir)
    if runs is None:
        manifest = json.loads((out / MANIFEST).read_text())
        rows = []
        for r in manifest["runs"]:
            run_dir = contained(out / RUNS_DIR, str(r["key"]), f"{out / MANIFEST}: runs[].key")  # read from a file
            try:
                meta = results.read_meta(run_dir)
            except ReproError:
                continue  # not finished
            s = scenario_from_dict(meta["config"], source=meta.get("source", r["key"]))
            rows.append(_row(RunSpec(r["index"], r["params"], s, r["key"]), meta))
    else:
        rows = [_row(r, results.read_meta(out / RUNS_DIR / r.key)) for r in runs
                if (out / RUNS_DIR / r.key / results.META_FILE).exists()]
    return label_vector_levels(pd.DataFrame(rows))


def label_vector_levels(df):
    """``df`` with every column that holds a vector (e.g. a wind velocity axis) as :func:`level_label` text.

    A list is not hashable, so pandas cannot group, count or sort a column of them; a label per level
    can, and it is what summary.csv holds. Number columns stay numbers.
    """
    for name in df.columns:
        if df[name].dtype == object and df[name].map(lambda v: isinstance(v, list | tuple | np.ndarray)).any():
            df[name] = df[name].map(level_label)
    return df


def level_label(value) -> str:
    """A parameter level as text: vectors (lists, tuples, arrays, nested) as ``[0.71, -0.71, 0]``, numbers to
    6 significant digits (as summary.csv writes them), anything else as ``str``.

    A column holding a vector is labelled throughout, so that its runs group, sort and compare by level
    (a list is not hashable) and summary.csv reads back the same text.
    """
    if isinstance(value, np.ndarray | np.generic):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return "[" + ", ".join(level_label(v) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def write_summary(out_dir: str | Path, df) -> Path:
    """Write ``summary.csv`` atomically; returns its path."""
    path = Path(out_dir) / SUMMARY
    results.atomic_write_text(path, df.to_csv(index=False, float_format="%.6g"))
    return path


def _is_number_column(v) -> bool:
    """Numbers but not booleans; pandas' own test, which knows its string and nullable dtypes
    (``np.issubdtype`` raises on pandas 3's default string dtype)."""
    from pandas.api import types

    return types.is_numeric_dtype(v.dtype) and not types.is_bool_dtype(v.dtype)


def levels(values, max_levels: int = 6):
    """Bins of a parameter column: ``(label, mask)`` pairs ("off" for zeros, then values or tertiles)."""
    import pandas as pd

    v = pd.Series(values).reset_index(drop=True)
    uniq = pd.unique(v.dropna())
    numeric = _is_number_column(v)
    continuous = numeric and pd.api.types.is_float_dtype(v.dtype) and not np.all(np.mod(uniq, 1) == 0)
    if not numeric or len(uniq) <= (3 if continuous else max_levels):
        try:
            uniq = sorted(uniq)
        except TypeError:
            pass
        return [(fmt(u) if numeric else str(u), (v == u).to_numpy()) for u in uniq]
    out = []
    rest = np.ones(len(v), dtype=bool)
    if (v == 0).sum() >= 2:
        out.append(("off (0)", (v == 0).to_numpy()))
        rest = (v != 0).to_numpy()
    q = np.quantile(v[rest], [0, 1 / 3, 2 / 3, 1])
    for a, b, name in zip(q[:-1], q[1:], ("low", "mid", "high"), strict=True):
        mask = rest & (v >= a).to_numpy() & ((v <= b) if name == "high" else (v < b)).to_numpy()
        out.append((f"{name} [{a:.3g}, {b:.3g}]", mask))
    return out


def fault_report(df, axes=None, baseline: dict | None = None) -> str:
    """A short Markdown table of how each fault changes collisions and errors.

    For every swept ``faults.*`` parameter (or ``axes`` given), the runs are grouped by its level
    (each value, or "off" and low / mid / high tertiles of a continuous range) and each group
    reports: runs, runs with a collision, worst min d_ij and min d_im, median final eps_f/|E| and
    max eps_v, and failed solves. With random sampling the other faults vary alike in every group,
    so a column that moves with the level is that fault's (marginal) effect. With ``baseline``
    (a one-at-a-time sweep, :meth:`SweepSpec.baseline`) a parameter's groups hold only the runs
    whose other parameters sit at their baseline values: that fault alone.
    """
    if df is None or len(df) == 0:
        return "(no finished runs)\n"
    if axes is None:
        axes = [c for c in df.columns if c.startswith("faults.")]
    headers = ["parameter", "level", "runs", "runs with collision", "min d_ij", "min d_im [m]",
               "median final eps_f/\\|E\\| [m]", "median final max eps_v [m/s]", "failed solves"]

    def line(name, label, g):
        return [name, label, len(g), int((g["collisions"] > 0).sum()), fmt(g["min_dij"].min()),
                fmt(g["min_dim"].min()), fmt(g["final_eps_f_per_edge"].median()),
                fmt(g["final_max_eps_v"].median()), int(g["failed_solves"].sum())]

    rows = [line("(all runs)", "", df)]
    for name in axes:
        if name not in df.columns:
            continue
        alone = np.ones(len(df), dtype=bool)
        for other, value in (baseline or {}).items():
            if other != name and other in df.columns:
                alone &= _equal(df[other], value)
        for label, mask in levels(df[name][alone]):
            if mask.any():
                rows.append(line(f"`{name}`", label, df[alone][mask]))
    return table(headers, rows) + "\n" + stopped_uav_note(df)


def stopped_uav_note(df) -> str:
    """Markdown lines on runs with a stopped UAV: the healthy UAVs' metrics apart from the stopped one's."""
    if "healthy_final_eps_f_per_edge" not in df.columns:
        return ""
    stop = df[df["healthy_final_eps_f_per_edge"].notna()]
    if not len(stop):
        return ""
    return (f"\nRuns with a stopped UAV ({len(stop)}): the UAVs that kept flying end at median eps_f/\\|E\\| "
            f"{fmt(stop['healthy_final_eps_f_per_edge'].median())} m over the edges between them and max eps_v "
            f"{fmt(stop['healthy_final_max_eps_v'].median())} m/s; counting the stopped UAV gives "
            f"{fmt(stop['final_eps_f_per_edge'].median())} m and {fmt(stop['final_max_eps_v'].median())} m/s. "
            f"A stopped UAV still heard over an edge (stop_mode = 'hover') holds its followers back: they keep "
            f"their offset to its hold point instead of flying on with the others.\n")


def _equal(column, value) -> np.ndarray:
    """``column == value``, numbers compared to the CSV's 6 significant digits."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return np.isclose(column.to_numpy(dtype=float), float(value), rtol=1e-5, atol=0.0)
    return (column.astype(str) == level_label(value)).to_numpy()


def axis_positions(values):
    """x positions and tick labels for a parameter column (numbers as themselves, others as categories)."""
    import pandas as pd

    v = pd.Series(values)
    if _is_number_column(v):
        return v.to_numpy(dtype=float), None
    cats = sorted(pd.unique(v.astype(str)))
    return np.array([cats.index(x) for x in v.astype(str)], dtype=float), cats


def sweep_figures(out_dir: str | Path, df, axes) -> list[Path]:
    """Draw ``figures/sweep_success``, ``figures/sweep_margins`` and ``figures/sweep_worst_run`` (PDF + PNG).

    The parameters with more than one level are the panels (a per-run random seed, with one level per run, is
    left out); the worst run is the one with the smallest margin min(min d_ij - 1, min d_im), read back from
    its run directory. Drawn by :func:`repro.plotting.sweep.sweep_figures`.
    """
    from repro.plotting import sweep as sweep_plots

    if df is None or len(df) == 0:
        return []
    axes = [a for a in axes
            if a in df.columns and 1 < df[a].nunique() and (a != "seed" or df[a].nunique() <= 6)]
    axes = axes or ["index"]
    margin = np.fmin(df["min_dij"].to_numpy() - 1.0, df["min_dim"].fillna(np.inf).to_numpy())
    worst = df.iloc[int(np.argmin(margin))]
    res, meta = results.load_run(Path(out_dir) / RUNS_DIR / worst["key"])
    s = scenario_from_dict(meta["config"], source=worst["key"])
    title = (f"worst run {worst['key']} (index {int(worst['index'])}): min d_ij = {worst['min_dij']:.3f}, "
             f"min d_im = {fmt(worst['min_dim'])} m")
    return sweep_plots.sweep_figures(df, axes, {a: levels(df[a]) for a in axes},
                                     {a: axis_positions(df[a]) for a in axes}, (s, res, title),
                                     Path(out_dir) / FIGURES_DIR)
