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
:class:`~repro.core.scenario.Scenario` *before* anything runs; its key is :meth:`Scenario.digest`.

Runs go to ``OUT/runs/<key>/`` (:func:`repro.io.runner.run_scenario`, atomic writes, ``meta.json``
last), so an interrupted sweep, rerun, finishes the missing runs only and never duplicates one.
They execute in a process pool (default: one worker per core) or on a Dask cluster
(``scheduler = "tcp://HOST:PORT"`` or ``"local-dask"``); runs are deterministic given their seed,
so both give the same summary (wall time aside). ``OUT/summary.csv`` has one row per run.

This module runs a sweep; :mod:`repro.experiments.sweep_plan` resolves its runs and
:mod:`repro.experiments.sweep_summary` writes its table, report and figures (re-exported here).

Edge module: files, processes, pandas and (lazily) dask.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from concurrent.futures import as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path

from repro.errors import ConfigError, ReproError
from repro.experiments.sweep_plan import GENERATOR_STREAM, MANIFEST, RUNNING_DIR, RUNS_DIR, RunSpec, expand
from repro.experiments.sweep_summary import (
    SUMMARY_COLUMNS,
    TIMING_COLUMNS,
    fault_report,
    label_vector_levels,
    level_label,
    summary_table,
    sweep_figures,
    write_summary,
)
from repro.experiments.workers import guarded_pool
from repro.io import results
from repro.io.config import scenario_from_dict
from repro.io.paths import contained, output_dir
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
    "check_options",
    "dry_run",
    "run_sweep",
    "summary_table",
    "label_vector_levels",
    "level_label",
    "write_summary",
    "sweep_figures",
    "fault_report",
]


class SweepError(ReproError, RuntimeError):
    """Some runs of a sweep raised; the finished runs are kept."""


class SweepInterrupted(SweepError):
    """A worker died (killed, out of memory) mid-sweep; rerun the same command to finish the missing runs."""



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


def _check_scheduler(scheduler: str) -> None:
    """dask.distributed installed and an address it can use; one-line ConfigError if not."""
    try:
        import dask.distributed  # noqa: F401
    except ImportError as exc:
        raise ConfigError(f"--scheduler {scheduler}: needs dask.distributed; install it with "
                          "pip install 'mracon-repro[sweep]' (or 'dask[distributed]')") from exc
    if scheduler != "local-dask" and not scheduler.startswith(("tcp://", "tls://", "ws://", "wss://", "ucx://")):
        raise ConfigError(f"--scheduler: expected tcp://HOST:PORT (a running Dask scheduler) or local-dask, "
                          f"got {scheduler!r}")


def _dask_client(scheduler: str, workers: int):
    from dask.distributed import Client, LocalCluster

    if scheduler == "local-dask":
        import logging

        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
        return Client(cluster), cluster
    try:
        return Client(scheduler, timeout="20s"), None
    except OSError as exc:
        raise ConfigError(f"--scheduler {scheduler}: could not connect to a Dask scheduler there "
                          f"({exc})") from exc


def check_options(out_dir: str | Path, *, workers: int | None = None, scheduler: str | None = None,
                  create: bool = True) -> tuple[Path, int]:
    """What a sweep checks of its options before it resolves or runs anything; the run and ``--dry-run`` share it.

    ``workers`` must be an integer >= 1 (None: the number of cores), ``scheduler`` an address Dask can use
    (dask.distributed installed; ``tcp://HOST:PORT`` and the like, or ``local-dask``), and ``out_dir`` a folder
    that can be written (:func:`repro.io.paths.output_dir`: not a file, a device or under one; created unless
    ``create`` is False). Returns ``(out_dir resolved, workers)``.
    """
    workers = (os.cpu_count() or 1) if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"--workers: expected an integer >= 1, got {workers!r}")
    if scheduler is not None:
        _check_scheduler(scheduler)
    return output_dir(out_dir, "--out", create=create).resolve(), workers


@dataclass
class DryRun:
    """What :func:`dry_run` found: the resolved runs, the parameter sets merged into them, those already finished."""

    out_dir: Path
    runs: list[RunSpec]
    n_duplicates: int
    n_finished: int


def dry_run(spec: SweepSpec | str | Path, out_dir: str | Path, *, workers: int | None = None,
            scheduler: str | None = None) -> DryRun:
    """Everything :func:`run_sweep` checks, with nothing written and nothing run.

    The same option checks (:func:`check_options`, without creating ``out_dir``), every run resolved and
    validated (:func:`repro.experiments.sweep_plan.expand`, which refuses a divergent reference model, an
    impossible start or a run beyond the size limits), the finished runs counted as the run would reuse them,
    and, when runs are pending on a remote scheduler, a connection to it opened and closed (the run would
    refuse a scheduler it cannot reach). ``local-dask`` starts no cluster here: only its import is checked.
    """
    spec = spec if isinstance(spec, SweepSpec) else load_sweep(spec)
    out, _ = check_options(out_dir, workers=workers, scheduler=scheduler, create=False)
    runs, dup = expand(spec)
    finished = sum(results.is_complete(out / RUNS_DIR / r.key, r.scenario) for r in runs)
    if scheduler is not None and scheduler != "local-dask" and finished < len(runs):
        client, _ = _dask_client(scheduler, 1)
        client.close()
    return DryRun(out_dir=out, runs=runs, n_duplicates=dup, n_finished=finished)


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
        Worker processes, >= 1 (default ``os.cpu_count()``).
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
    ConfigError
        For options :func:`check_options` refuses (``out_dir`` is created only after they pass), and for runs
        that do not resolve; nothing has run then.
    SweepInterrupted
        When a pool worker died; the finished runs are kept.
    SweepError
        When some runs raised (after all the others finished).
    """
    spec = spec if isinstance(spec, SweepSpec) else load_sweep(spec)
    t0 = time.perf_counter()
    out, workers = check_options(out_dir, workers=workers, scheduler=scheduler)
    runs, dup = expand(spec)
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
