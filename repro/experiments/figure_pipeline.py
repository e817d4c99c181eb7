"""The figure pipeline behind ``make figures``: run the manifest's runs that are missing, draw every figure from
the saved runs (both on worker processes), and write the paper-check report.

- :func:`draw_manifest`: every ``[[runs]]`` entry of the manifest (reusing finished runs of an unchanged config),
  then every ``[[figures]]`` entry drawn from the runs read back (:func:`repro.io.saved_run.load_case`: figures
  only read results), then :func:`repro.experiments.claims_report.write_report`;
- :func:`draw_one_run`: the per-run figures of one run directory.

Both return ``(status, rows)``: 0 when every figure was drawn (1 when some failed; the others are still drawn)
and one ``(stem, paths, runs_text, seconds)`` row per figure. Progress lines go to ``say`` (the CLI's print).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable
from pathlib import Path

from repro.errors import DataFormatError
from repro.io.manifest import load_manifest, select
from repro.io.paths import contained
from repro.io.saved_run import LoadedRun, load_case

__all__ = ["draw_manifest", "draw_one_run"]

Say = Callable[[str], None]


def _run_dir(results_root: Path, name: str) -> Path:
    """``<results>/<name>`` for a manifest run, refused if the name leads out of ``--results``."""
    return contained(results_root, name, f"--results {results_root}: run {name!r}")


def _simulate_one(config: str, overrides: tuple, run_dir: str) -> str:
    """Worker: simulate one manifest run (a separate process; no progress bar)."""
    from repro.io.config import load_scenario
    from repro.io.runner import run_scenario

    run_scenario(load_scenario(config, overrides=list(overrides)), run_dir, force=True, progress=False)
    return run_dir


def _simulate_missing(manifest, names, results_root: Path, *, force: bool, jobs: int | None,
                      progress: bool, say: Say = print) -> set[str]:
    """Simulate the manifest runs that are not finished, on up to ``jobs`` processes at once.

    The runs are independent closed loops, so two cores halve the pipeline's simulation time. Returns
    the names simulated now (the caller then loads them like reused runs).
    """
    from concurrent.futures import as_completed

    from repro.io import results
    from repro.io.config import load_scenario

    todo, uav_steps = [], {}
    for name in sorted(names):
        spec = manifest.runs[name]
        s = load_scenario(spec.config, overrides=list(spec.overrides))
        if force or not results.is_complete(_run_dir(results_root, name), s):
            todo.append((name, spec))
            uav_steps[name] = s.n_agents * s.sim.duration / s.nmpc.h  # the estimate of its cost
    jobs = _jobs(jobs, len(todo))
    todo.sort(key=lambda item: -uav_steps[item[0]])  # the longest first: none starts last on a free core
    if todo:
        from repro.sim import kernels

        if jobs <= 1 or kernels.cold():  # compiled here, said once; the workers then load them from the cache
            kernels.prepare(say)
    if jobs <= 1:
        return set()  # the sequential loop simulates them, with a per-step progress bar
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc=f"simulating {len(todo)} runs on {jobs} processes", unit="run")
    from repro.experiments.workers import guarded_pool
    from repro.sim.kernels import warm

    with guarded_pool(jobs, initializer=warm) as pool:  # its workers die with this process; kernels loaded first
        futures = {pool.submit(_simulate_one, str(spec.config), tuple(spec.overrides),
                               str(_run_dir(results_root, name))): name for name, spec in todo}
        for fut in as_completed(futures):
            fut.result()  # re-raise a worker's error here
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    return {name for name, _ in todo}


def draw_one_run(run_dir: Path, out: Path, opts: dict, say: Say = print):
    """The per-run figures (:data:`repro.plotting.kinds.PER_RUN`) of one run directory, into ``out``."""
    from repro.plotting.kinds import PER_RUN

    run_dir, out = Path(run_dir), Path(out)
    if not run_dir.is_dir():
        raise DataFormatError(f"{run_dir}: no such run directory "
                              "(write one with `repro simulate CONFIG --out DIR`)")
    r = load_case(run_dir)
    say(f"{r.name}: loaded {run_dir} ({r.scenario.name}, {r.result.t.size - 1} steps)")
    rows, status = [], 0
    for suffix, kind in PER_RUN:
        status |= _draw(rows, f"{r.name}_{suffix}", kind, [r], out, opts, runs_text=r.name, say=say)
    return status, rows


def draw_manifest(manifest_path, out: Path, results_root: Path, opts: dict, *, only=None, report=None,
                  claims_path="paper_check/claims.toml", force: bool = False, jobs: int | None = None,
                  progress: bool = True, say: Say = print):
    """Run the manifest's runs, draw its figures into ``out`` and (with ``report``) write the paper-check report.

    ``only`` limits the figures and runs to these stems, labels or run names (the report then is not
    written: it needs every run). ``opts`` carries ``no_anim``, ``anim_frames``, ``debug`` and a ``_counts``
    dict that receives the numbers of runs ``simulated`` and ``reused``.
    """
    from repro.io.config import load_scenario
    from repro.io.runner import run_scenario

    manifest = load_manifest(manifest_path)
    figs, run_names = select(manifest, only)
    if report and not only:
        need_results = set(manifest.runs)  # the claims read every run
    else:
        need_results = {r for f in figs if f.uses == "results" for r in f.runs}
    run_names |= need_results
    results_root, out = Path(results_root), Path(out)
    counts = opts.setdefault("_counts", {"simulated": 0, "reused": 0})
    loaded: dict[str, LoadedRun] = {}
    fresh = _simulate_missing(manifest, need_results & run_names, results_root, force=force, jobs=jobs,
                              progress=progress, say=say)
    say(f"runs ({manifest.path}):")
    for name, spec in manifest.runs.items():
        if name not in run_names:
            continue
        s = load_scenario(spec.config, overrides=list(spec.overrides))
        if name not in need_results:
            loaded[name] = LoadedRun(name, s, None, None, {}, None)
            say(f"  {name:<15} config only   {spec.config}")
            continue
        t1 = time.perf_counter()
        run_dir = _run_dir(results_root, name)
        run_dir, reused = run_scenario(s, run_dir, force=force and name not in fresh, progress=progress)
        try:
            loaded[name] = load_case(run_dir, name)
        except DataFormatError as exc:
            if not reused:
                raise
            say(f"  {name:<15} stale run ({exc}); simulating again")
            run_dir, reused = run_scenario(s, run_dir, force=True, progress=progress)
            loaded[name] = load_case(run_dir, name)
        wall = time.perf_counter() - t1
        reused = reused and name not in fresh
        counts["reused" if reused else "simulated"] += 1
        sim_s = loaded[name].meta.get("summary", {}).get("wall_time_s")
        if name in fresh:
            how = f"simulated  {run_dir}  ({sim_s:.1f} s, in parallel)"
        elif reused and sim_s:
            how = f"reused     {run_dir}  ({wall:.1f} s; simulated earlier in {sim_s:.1f} s)"
        else:
            how = f"{'reused' if reused else 'simulated':<10} {run_dir}  ({wall:.1f} s)"
        say(f"  {name:<15} {how}")
    tasks = [(f.stem, f.kind, [loaded[r] for r in f.runs], out, {**opts, "figure": f},
              os.path.normpath(f.log) if f.uses == "log"
              else ", ".join(f.runs) + (" (config)" if f.uses == "config" else "")) for f in figs]
    rows, status, report_row = [], 0, None
    with contextlib.ExitStack() as stack:
        futures = _draw_in_pool(stack, tasks, _jobs(jobs, len(tasks)))
        if futures is None:
            for task in tasks:
                status |= _draw(rows, *task[:5], runs_text=task[5], say=say)
        if report:  # meanwhile, in this process
            if only:
                say(f"report not written: --only draws a subset, the report needs every run ({report})")
            else:
                from repro.experiments.claims_report import write_report

                t1 = time.perf_counter()
                path = write_report(report, loaded, config_root=manifest.path.parent,
                                    results_root=results_root, claims_path=claims_path)
                report_row = ("report", [path], "claims C1-C20, errata", time.perf_counter() - t1)
        for fut in futures or []:  # the workers' figures, in the manifest's order
            fig_rows, fig_status, said = fut.result()
            for line in said:
                say(line)
            rows += fig_rows
            status |= fig_status
    if report_row is not None:
        rows.append(report_row)
    return status, rows


def _jobs(jobs: int | None, n_tasks: int) -> int:
    """Processes for ``n_tasks`` independent jobs: ``jobs``, else every CPU, at most one per job."""
    return min(n_tasks, max(1, int(jobs or os.cpu_count() or 1)))


def _draw_task(stem, kind, runs, out, opts, runs_text):
    """Worker: draw one figure entry in a separate process; ``(rows, status, lines it would have printed)``."""
    rows: list = []
    said: list[str] = []
    status = _draw(rows, stem, kind, runs, out, opts, runs_text=runs_text, say=said.append)
    return rows, status, said


def _draw_in_pool(stack: contextlib.ExitStack, tasks: list, jobs: int):
    """Start drawing ``tasks`` on ``jobs`` worker processes (a pool entered on ``stack``); the futures in
    task order, or None for one process.

    The figures are independent, and drawing them was most of the pipeline's time once the runs were
    simulated (measured: 38 s of a 56 s `make figures`, the two animations 19 s of it), so two cores
    halve it. The slowest (animations, then the replay) start first; the caller writes the report
    meanwhile.
    """
    if jobs <= 1:
        return None
    from repro.experiments.workers import guarded_pool

    pool = stack.enter_context(guarded_pool(jobs))
    order = sorted(range(len(tasks)), key=lambda i: (tasks[i][1] != "animation", tasks[i][1] != "hardware_replay"))
    submitted = {i: pool.submit(_draw_task, *tasks[i]) for i in order}
    return [submitted[i] for i in range(len(tasks))]


def _draw(rows: list, stem: str, kind: str, runs: list[LoadedRun], out: Path, opts: dict, runs_text: str,
          say: Say) -> int:
    from repro.plotting.kinds import KINDS

    contained(out, stem, f"figure {stem!r}")  # outside the try: an unsafe stem stops the command
    t1 = time.perf_counter()
    try:
        paths = KINDS[kind](runs, out, stem, opts)
    except Exception as exc:  # one broken figure must not hide the others; the exit status reports it
        if opts.get("debug"):
            raise
        say(f"  FAILED {stem}: {type(exc).__name__}: {exc}")
        rows.append((stem, [], f"FAILED ({runs_text})", time.perf_counter() - t1))
        return 1
    rows.append((stem, paths, runs_text, time.perf_counter() - t1))
    return 0
