"""Parameter sweeps and Monte Carlo: sweep file -> resolved scenarios -> parallel runs -> one summary table.

A sweep file (TOML) names a base scenario and what to vary::

    name = "monte_carlo"
    base = "../scenarios/hexagon.toml"   # relative to the sweep file
    mode = "random"                      # "grid": every combination; "oat": one axis at a time around
    samples = 200                        #   the baseline (first values); "random": `samples` draws
    seed = 2024                          # draws of the axes and of each run's seed (grid / oat: the
                                         #   run seed, with `samples` repeats at seed, seed + 1, ...)

    [set]                                # fixed overrides of every run (dotted keys, as `--set`)
    "sim.duration" = 30.0

    [axes]                               # a list (grid values / random choices), { low, high [, log, num] }
    "faults.position_noise_std" = { low = 0.0, high = 0.01 }   # or { choices = [...] }
    "faults.delay_steps" = [0, 1, 2]
    seed = [0, 1, 2]                     # the run seed (default: drawn per sample, or `seed` for a grid)

    [generate]                           # seeded generators (repro.experiments.generators.random_scenario)
    positions = { kind = "line", min_spacing = 1.8, length = 11.0, jitter = 0.25 }
    obstacles = { density = 0.05, x_range = [12.0, 22.0] }

Axis names are dotted config keys, plus ``seed`` (the run seed: simulation noise and drops, and the
generators' stream :data:`GENERATOR_STREAM`), ``n`` (swarm size, through the generators) and
``generate.<...>`` (a generator setting). Every run is resolved to a validated
:class:`~repro.io.config.Scenario` *before* anything runs; its key is :meth:`Scenario.digest`.

Runs go to ``OUT/runs/<key>/`` (:func:`repro.io.runner.run_scenario`, atomic writes, ``meta.json``
last), so an interrupted sweep, rerun, finishes the missing runs only and never duplicates one.
They execute in a process pool (default: one worker per core) or on a Dask cluster
(``scheduler = "tcp://HOST:PORT"`` or ``"local-dask"``); runs are deterministic given their seed,
so both give the same summary (wall time aside). ``OUT/summary.csv`` has one row per run.

Edge module: files, processes, pandas and (lazily) matplotlib and dask.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import time
from collections.abc import Callable
from concurrent.futures import as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from repro.core import preflight
from repro.core.verdict import verdict
from repro.errors import ConfigError, ReproError
from repro.experiments import generators
from repro.experiments.workers import guarded_pool
from repro.io import results
from repro.io.config import Scenario, apply_overrides, load_scenario, scenario_from_dict
from repro.io.paths import contained
from repro.io.sweep_config import Axis, SweepSpec, load_sweep

__all__ = [
    "GENERATOR_STREAM",
    "SUMMARY_COLUMNS",
    "TIMING_COLUMNS",
    "SweepError",
    "SweepInterrupted",
    "Axis",
    "SweepSpec",
    "RunSpec",
    "SweepOutcome",
    "load_sweep",
    "expand",
    "execute_run",
    "run_sweep",
    "summary_table",
    "write_summary",
    "sweep_figures",
    "fault_report",
]

GENERATOR_STREAM = 0x6E4E
"""Tag of the generators' random stream, ``default_rng([run_seed, GENERATOR_STREAM])``: independent of the
simulation's ``default_rng(run_seed)`` noise stream."""

RUNS_DIR = "runs"
RUNNING_DIR = ".running"
MANIFEST = "sweep.json"
SUMMARY = "summary.csv"
FIGURES_DIR = "figures"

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

class SweepError(ReproError, RuntimeError):
    """Some runs of a sweep raised; the finished runs are kept."""


class SweepInterrupted(SweepError):
    """A worker died (killed, out of memory) mid-sweep; rerun the same command to finish the missing runs."""


@dataclass(frozen=True)
class RunSpec:
    """One resolved run of a sweep: its parameters, its validated scenario and its key (the digest)."""

    index: int
    params: dict
    scenario: Scenario
    key: str


def _param_sets(spec: SweepSpec) -> list[dict]:
    names = [a.name for a in spec.axes]
    if spec.mode in ("grid", "oat"):
        # grid: every combination; oat: the baseline (every axis at its first value), then each axis alone at
        # each of its other values. `samples` repeats each one with run seeds seed, seed + 1, ...
        if spec.mode == "grid":
            values = itertools.product(*(a.grid() for a in spec.axes))
            combos = [dict(zip(names, v, strict=True)) for v in values]
        else:
            base = spec.baseline()
            combos = [base] + [dict(base, **{a.name: v}) for a in spec.axes for v in a.grid()[1:]]
        return [dict(c, seed=c.get("seed", spec.seed) + r) for r in range(spec.samples) for c in combos]
    rng = np.random.default_rng(spec.seed)
    out = []
    for _ in range(spec.samples):
        p = {a.name: a.sample(rng) for a in spec.axes}
        if "seed" not in p:
            p["seed"] = int(rng.integers(0, 2**31 - 1))
        out.append(p)
    return out


def resolve(spec: SweepSpec, params: dict, index: int) -> Scenario:
    """The validated scenario of one parameter set (overrides, then the generators, then the run seed)."""
    overrides = dict(spec.fixed)
    gen = json.loads(json.dumps(spec.generate))
    n = gen.pop("n", None)
    for name, value in params.items():
        if name == "seed":
            continue
        if name in ("n", "scenario.n_agents"):
            n = value
        elif name.startswith("generate."):
            gen = apply_overrides(gen, {name.removeprefix("generate."): value})
        else:
            overrides[name] = value
    seed = params["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"{spec.path}: run {index}: seed expected an integer >= 0, got {seed!r}")
    where = f"{spec.path}: run {index} ({', '.join(f'{k}={v}' for k, v in params.items())})"
    try:
        base = load_scenario(spec.base, overrides)
        if gen or n is not None:
            rng = np.random.default_rng([seed, GENERATOR_STREAM])
            data = generators.random_scenario(base, rng, n=n, **gen)
        else:
            data = base.to_dict()
        data["scenario"]["seed"] = seed
        return scenario_from_dict(data, source=f"{spec.path}#{index}")
    except ReproError as exc:
        raise type(exc)(f"{where}: {exc}") from None


def expand(spec: SweepSpec) -> tuple[list[RunSpec], int]:
    """Every run of the sweep, resolved and validated; returns ``(runs, n_duplicates)``.

    Parameter sets that resolve to the same scenario (same digest) are one run: the first is kept.
    """
    runs: list[RunSpec] = []
    seen: set[str] = set()
    dup = 0
    for k, params in enumerate(_param_sets(spec)):
        s = resolve(spec, params, k)
        if not spec.allow_divergent and (why := preflight.divergence_problem(s)):
            raise ConfigError(f"{spec.path}: run {k}: {why}; refused before any run (allow_divergent = true in "
                              f"the sweep file flies it)")
        key = s.digest()
        if key in seen:
            dup += 1
            continue
        seen.add(key)
        runs.append(RunSpec(index=len(runs), params=params, scenario=s, key=key))
    return runs, dup


# --------------------------------------------------------------------------------------------------
# Execution


def execute_run(task: dict) -> str:
    """Run one sweep task (in a worker process): ``{"key", "config", "source", "out"}`` -> the key.

    Writes ``OUT/.running/<key>.pid`` while it runs (the process id, so a stuck or killed run can be
    found) and the run directory ``OUT/runs/<key>/`` through :func:`repro.io.runner.run_scenario`.
    """
    from repro.io.runner import run_scenario

    key = task["key"]
    run_dir = contained(Path(task["out"]) / RUNS_DIR, key, "sweep run key")  # a task may come over the network
    s = scenario_from_dict(task["config"], task["source"])
    if s.digest() != key:
        raise SweepError(f"run {key}: the worker resolved a different config (digest {s.digest()}); are the "
                         "worker's repro and the submitting one the same version?")
    out = Path(task["out"])
    marker = out / RUNNING_DIR / f"{key}.pid"
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text(f"{os.getpid()}\n")  # a marker only: never read for results, so no atomic write
    try:
        run_scenario(s, run_dir, progress=False, allow_divergent=task.get("allow_divergent", False))
    finally:
        marker.unlink(missing_ok=True)
    return key


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did."""

    out_dir: Path
    runs: list[RunSpec]
    n_reused: int
    n_run: int
    n_duplicates: int
    wall_time_s: float
    summary_path: Path | None = None
    figure_paths: list[Path] = field(default_factory=list)


def _pool_map(tasks: list[dict], workers: int, done: Callable[[str], None]) -> list[tuple[str, Exception]]:
    errors = []
    finished = 0
    # workers that die with this process (repro.experiments.workers): killing the sweep leaves no orphan behind
    with guarded_pool(workers) as pool:
        futures = {pool.submit(execute_run, t): t["key"] for t in tasks}
        for fut in as_completed(futures):
            try:
                done(fut.result())
                finished += 1
            except BrokenProcessPool as exc:
                raise SweepInterrupted(
                    f"a sweep worker died while running (killed, or out of memory) after {finished} of "
                    f"{len(tasks)} pending runs finished; the finished runs are kept: rerun the same command "
                    f"to finish the missing ones"
                ) from exc
            except Exception as exc:  # noqa: BLE001  a failing run must not stop the others
                errors.append((futures[fut], exc))
    return errors


def _dask_client(scheduler: str, workers: int):
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as exc:
        raise ConfigError(f"--scheduler {scheduler}: needs dask.distributed; install it with "
                          "pip install 'mracon-repro[sweep]' (or 'dask[distributed]')") from exc
    if scheduler == "local-dask":
        import logging

        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
        return Client(cluster), cluster
    if not scheduler.startswith(("tcp://", "tls://", "ws://", "wss://", "ucx://")):
        raise ConfigError(f"--scheduler: expected tcp://HOST:PORT (a running Dask scheduler) or local-dask, "
                          f"got {scheduler!r}")
    try:
        return Client(scheduler, timeout="20s"), None
    except OSError as exc:
        raise ConfigError(f"--scheduler {scheduler}: could not connect to a Dask scheduler there "
                          f"({exc})") from exc


def _dask_map(tasks: list[dict], scheduler: str, workers: int, done: Callable[[str], None]):
    from dask.distributed import as_completed as dask_completed

    client, cluster = _dask_client(scheduler, workers)
    errors = []
    try:
        futures = client.map(execute_run, tasks, key=[f"repro-run-{t['key']}" for t in tasks], pure=False)
        keys = {f.key: t["key"] for f, t in zip(futures, tasks, strict=True)}
        for fut in dask_completed(futures):
            try:
                done(fut.result())
            except Exception as exc:  # noqa: BLE001  a failing run must not stop the others
                errors.append((keys[fut.key], exc))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return errors


def run_sweep(spec: SweepSpec | str | Path, out_dir: str | Path, *, workers: int | None = None,
              scheduler: str | None = None, progress: bool = True, figures: bool = True) -> SweepOutcome:
    """Expand the sweep, run the missing runs, write ``summary.csv`` (and the figures).

    Parameters
    ----------
    spec : SweepSpec or path of a sweep file
    out_dir : path
        The sweep directory (``runs/``, ``sweep.json``, ``summary.csv``, ``figures/``).
    workers : int, optional
        Worker processes (default ``os.cpu_count()``).
    scheduler : str, optional
        ``"tcp://HOST:PORT"`` (a running Dask scheduler whose workers see ``out_dir``) or
        ``"local-dask"`` (a :class:`dask.distributed.LocalCluster` of ``workers`` processes);
        None uses a local process pool.
    progress : bool
        Draw a progress bar over runs (done / total, ETA).
    figures : bool
        Draw the sweep figures into ``out_dir/figures``.

    Raises
    ------
    SweepInterrupted
        When a pool worker died; the finished runs are kept.
    SweepError
        When some runs raised (after all the others finished).
    """
    spec = spec if isinstance(spec, SweepSpec) else load_sweep(spec)
    out = Path(out_dir).resolve()
    workers = int(workers or os.cpu_count() or 1)
    if workers < 1:
        raise ConfigError(f"--workers: expected >= 1, got {workers}")
    t0 = time.perf_counter()
    runs, dup = expand(spec)
    out.mkdir(parents=True, exist_ok=True)
    for stale in (out / RUNNING_DIR).glob("*"):  # markers of runs killed in an earlier invocation
        stale.unlink(missing_ok=True)
    _write_manifest(out, spec, runs, dup)
    pending = [r for r in runs if not results.is_complete(out / RUNS_DIR / r.key, r.scenario)]
    tasks = [{"key": r.key, "config": r.scenario.to_dict(), "source": r.scenario.source, "out": str(out),
              "allow_divergent": spec.allow_divergent} for r in pending]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(runs), initial=len(runs) - len(pending), desc=f"sweep {spec.name}", unit="run",
                   dynamic_ncols=True, smoothing=0.1)

    def done(_key: str) -> None:
        if bar is not None:
            bar.update(1)

    try:
        if not tasks:
            errors = []
        elif scheduler is None:
            errors = _pool_map(tasks, min(workers, len(tasks)), done)
        else:
            errors = _dask_map(tasks, scheduler, workers, done)
    finally:
        if bar is not None:
            bar.close()
    outcome = SweepOutcome(out_dir=out, runs=runs, n_reused=len(runs) - len(pending), n_run=len(pending),
                           n_duplicates=dup, wall_time_s=time.perf_counter() - t0)
    if errors:
        lines = "; ".join(f"{k}: {type(e).__name__}: {e}" for k, e in errors[:3])
        raise SweepError(f"{len(errors)} of {len(tasks)} runs raised "
                         f"({lines}{' ...' if len(errors) > 3 else ''}); the other runs are kept in "
                         f"{out / RUNS_DIR}")
    df = summary_table(out, spec, runs)
    outcome.summary_path = write_summary(out, df)
    if figures:
        outcome.figure_paths = sweep_figures(out, df, spec.axis_names)
    _write_manifest(out, spec, runs, dup, last_wall_time_s=outcome.wall_time_s, runs_this_time=len(pending))
    return outcome


def _write_manifest(out: Path, spec: SweepSpec, runs: list[RunSpec], dup: int, **extra) -> None:
    results.atomic_write_json(out / MANIFEST, {
        "name": spec.name,
        "description": spec.description,
        "sweep_file": str(spec.path),
        "base": str(spec.base),
        "mode": spec.mode,
        "axes": list(spec.axis_names),
        "n_runs": len(runs),
        "n_duplicates": dup,
        "runs": [{"index": r.index, "key": r.key, "params": r.params} for r in runs],
        **extra,
    })


# --------------------------------------------------------------------------------------------------
# Summary, figures, report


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


def _levels(values, max_levels: int = 6):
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
        return [(_fmt(u) if numeric else str(u), (v == u).to_numpy()) for u in uniq]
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


def _fmt(x, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if isinstance(x, int | np.integer):
        return str(int(x))
    return f"{x:.{digits}g}"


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
    head = ("| parameter | level | runs | runs with collision | min d_ij | min d_im [m] | median final "
            "eps_f/\\|E\\| [m] | median final max eps_v [m/s] | failed solves "
            "|\n|---|---|---|---|---|---|---|---|---|\n")

    def line(name, label, g):
        return (f"| {name} | {label} | {len(g)} | {int((g['collisions'] > 0).sum())} | "
                f"{_fmt(g['min_dij'].min())} | {_fmt(g['min_dim'].min())} | "
                f"{_fmt(g['final_eps_f_per_edge'].median())} | {_fmt(g['final_max_eps_v'].median())} | "
                f"{int(g['failed_solves'].sum())} |\n")

    text = head + line("(all runs)", "", df)
    for name in axes:
        if name not in df.columns:
            continue
        alone = np.ones(len(df), dtype=bool)
        for other, value in (baseline or {}).items():
            if other != name and other in df.columns:
                alone &= _equal(df[other], value)
        for label, mask in _levels(df[name][alone]):
            if mask.any():
                text += line(f"`{name}`", label, df[alone][mask])
    return text + stopped_uav_note(df)


def stopped_uav_note(df) -> str:
    """Markdown lines on runs with a stopped UAV: the healthy UAVs' metrics apart from the stopped one's."""
    if "healthy_final_eps_f_per_edge" not in df.columns:
        return ""
    stop = df[df["healthy_final_eps_f_per_edge"].notna()]
    if not len(stop):
        return ""
    return (f"\nRuns with a stopped UAV ({len(stop)}): the UAVs that kept flying end at median eps_f/\\|E\\| "
            f"{_fmt(stop['healthy_final_eps_f_per_edge'].median())} m over the edges between them and max eps_v "
            f"{_fmt(stop['healthy_final_max_eps_v'].median())} m/s; counting the stopped UAV gives "
            f"{_fmt(stop['final_eps_f_per_edge'].median())} m and {_fmt(stop['final_max_eps_v'].median())} m/s. "
            f"A stopped UAV still heard over an edge (stop_mode = 'hover') holds its followers back: they keep "
            f"their offset to its hold point instead of flying on with the others.\n")


def _equal(column, value) -> np.ndarray:
    """``column == value``, numbers compared to the CSV's 6 significant digits."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return np.isclose(column.to_numpy(dtype=float), float(value), rtol=1e-5, atol=0.0)
    return (column.astype(str) == level_label(value)).to_numpy()


def _axis_positions(values):
    """x positions and tick labels for a parameter column (numbers as themselves, others as categories)."""
    import pandas as pd

    v = pd.Series(values)
    if _is_number_column(v):
        return v.to_numpy(dtype=float), None
    cats = sorted(pd.unique(v.astype(str)))
    return np.array([cats.index(x) for x in v.astype(str)], dtype=float), cats


def sweep_figures(out_dir: str | Path, df, axes) -> list[Path]:
    """Draw ``figures/sweep_success``, ``figures/sweep_margins`` and ``figures/sweep_worst_run`` (PDF + PNG).

    - success: per parameter, the fraction of safe runs (no d_ij <= 1, no d_im <= 0) and of
      successful runs (safe and converged, C8/C9 tolerances) at each level;
    - margins: per parameter, every run's UAV margin min d_ij - 1 and obstacle margin min d_im [m];
    - worst run: trajectories of the run with the smallest margin.
    """
    if df is None or len(df) == 0:
        return []
    try:
        from repro.plotting import style
    except ImportError:  # plain matplotlib, Agg
        style = None
        import matplotlib

        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir) / FIGURES_DIR
    out.mkdir(parents=True, exist_ok=True)
    # a per-run random seed has one level per run: not an axis worth a panel
    axes = [a for a in axes
            if a in df.columns and 1 < df[a].nunique() and (a != "seed" or df[a].nunique() <= 6)]
    axes = axes or ["index"]
    paths: list[Path] = []

    def save(fig, stem):
        if style is not None:
            paths.extend(style.save(fig, out, stem))
        else:
            for ext in ("pdf", "png"):
                fig.savefig(out / f"{stem}.{ext}", bbox_inches="tight", dpi=150)
                paths.append(out / f"{stem}.{ext}")
        plt.close(fig)

    if style is not None:
        style.apply_style()
    ncol = min(3, len(axes))
    nrow = math.ceil(len(axes) / ncol)
    width = 7.16

    fig, axs = plt.subplots(nrow, ncol, figsize=(width, 1.9 * nrow), squeeze=False)
    for ax, name in zip(axs.flat, axes, strict=False):
        levels = _levels(df[name])
        xs = np.arange(len(levels))
        safe = [df["safe"][m].mean() for _, m in levels]
        succ = [df["success"][m].mean() for _, m in levels]
        ax.bar(xs - 0.2, safe, 0.4, label="safe", color="#4d9221")
        ax.bar(xs + 0.2, succ, 0.4, label="safe and converged", color="#2166ac")
        for x, (_, m) in zip(xs, levels, strict=True):
            ax.text(x, 1.02, f"n={int(m.sum())}", ha="center", va="bottom", fontsize=5.5)
        ax.set_xticks(xs, [lab for lab, _ in levels], rotation=30, ha="right", fontsize=5.5)
        ax.set_ylim(0, 1.15)
        ax.set_title(name, fontsize=7)
        ax.set_ylabel("rate")
    for ax in list(axs.flat)[len(axes):]:
        ax.set_visible(False)
    axs.flat[0].legend(loc="lower left", fontsize=5.5)
    fig.tight_layout()
    save(fig, "sweep_success")

    fig, axs = plt.subplots(nrow, ncol, figsize=(width, 1.9 * nrow), squeeze=False)
    for ax, name in zip(axs.flat, axes, strict=False):
        x, cats = _axis_positions(df[name])
        ax.scatter(x, df["min_dij"] - 1.0, s=5, label="UAV margin min $d_{ij}$ - 1", color="#b2182b")
        if df["min_dim"].notna().any():
            ax.scatter(x, df["min_dim"], s=5, marker="x", label="obstacle margin min $d_{im}$ [m]",
                       color="#2166ac")
        ax.axhline(0.0, color="k", lw=0.6)
        if cats is not None:
            ax.set_xticks(range(len(cats)), cats, rotation=30, ha="right", fontsize=5.5)
        elif np.all(np.mod(x, 1) == 0) and len(np.unique(x)) <= 10:  # a few integer levels: tick each
            ax.set_xticks(np.unique(x))
        ax.set_title(name, fontsize=7)
        ax.set_ylabel("margin")
    for ax in list(axs.flat)[len(axes):]:
        ax.set_visible(False)
    axs.flat[0].legend(loc="upper right", fontsize=5.5)
    fig.tight_layout()
    save(fig, "sweep_margins")

    margin = np.fmin(df["min_dij"].to_numpy() - 1.0, df["min_dim"].fillna(np.inf).to_numpy())
    worst = df.iloc[int(np.argmin(margin))]
    res, meta = results.load_run(Path(out_dir) / RUNS_DIR / worst["key"])
    s = scenario_from_dict(meta["config"], source=worst["key"])
    title = (f"worst run {worst['key']} (index {int(worst['index'])}): min d_ij = {worst['min_dij']:.3f}, "
             f"min d_im = {_fmt(worst['min_dim'])} m")
    try:
        from repro.plotting import figures as paper_figures

        plot = paper_figures.trajectories(s, res)
        fig = plot.figure
        plot.axes[0].set_xlabel(f"$x$ [m]\n{title}")  # the legend sits above the axes
    except ImportError:
        fig, ax = plt.subplots(figsize=(width, 2.6))
        for i in range(s.n_agents):
            ax.plot(res.x[:, i, 0], res.x[:, i, 1], lw=0.7)
        for x0, y0, r in s.obstacles_array():
            ax.add_patch(plt.Circle((x0, y0), r, color="#3b6fb6"))
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=7)
    save(fig, "sweep_worst_run")
    return paths
