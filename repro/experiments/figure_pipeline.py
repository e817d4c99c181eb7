"""The figure pipeline behind ``make figures``: run the manifest's runs that are missing, draw every figure from
the saved runs (both on one pool of worker processes), and write the paper-check report.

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


def _runs_to_simulate(scenarios: dict, names, results_root: Path, *, force: bool) -> list[str]:
    """The runs of ``names`` that are not finished (all with ``force``), the longest first (by UAV-steps, the
    estimate of their cost): on a pool none of them starts last on a free core."""
    from repro.io import results

    todo = [name for name in sorted(names)
            if force or not results.is_complete(_run_dir(results_root, name), scenarios[name])]

    def uav_steps(name: str) -> float:
        s = scenarios[name]
        return s.n_agents * s.sim.duration / s.nmpc.h

    return sorted(todo, key=lambda name: -uav_steps(name))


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

    With more than one process, one pool of workers simulates the missing runs (the longest first) and draws
    the figures, each figure submitted as soon as its runs are loaded (the slowest first); this process loads
    the runs as they finish and then writes the report while the workers draw. One pool instead of one for the
    runs and one for the figures: a worker's start (interpreter, imports) is paid once, and no core waits between
    the last run and the first figure (a figure of the first runs is drawn while the last ones simulate).
    Measured with every run simulated, on 2 cores shared with other jobs (load 5-7), the previous two pools
    against this one (with the cheaper animation frames): 36.0 and 36.5 s against 32.7 and 32.9 s wall, 62-64 s
    against 56-58 s CPU.
    """
    from repro.io.config import load_scenario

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
    rows, status, report_row = [], 0, None
    with contextlib.ExitStack() as stack:
        pool, started = None, False
        if force and need_results:  # every run is simulated: the workers start while this process reads the configs
            jobs = _jobs(jobs, len(need_results) + len(figs))
            pool, started = _start_pool(stack, jobs, simulate=True, say=say), True
        scenarios = {name: load_scenario(spec.config, overrides=list(spec.overrides))
                     for name, spec in manifest.runs.items() if name in run_names}
        todo = _runs_to_simulate(scenarios, need_results & run_names, results_root, force=force)
        tasks = [(f.stem, f.kind, list(f.runs), out, {**opts, "figure": f},
                  os.path.normpath(f.log) if f.uses == "log"
                  else ", ".join(f.runs) + (" (config)" if f.uses == "config" else "")) for f in figs]
        if not started:
            jobs = _jobs(jobs, len(todo) + len(tasks))
            pool = _start_pool(stack, jobs, simulate=bool(todo), say=say)
        loaded.update({name: LoadedRun(name, scenarios[name], None, None, {}, None)
                       for name in run_names - need_results})
        lines = {name: f"  {name:<15} config only   {manifest.runs[name].config}" for name in loaded}
        sims = {}
        if pool is not None:
            sims = {pool.submit(_simulate_one, str(manifest.runs[name].config), tuple(manifest.runs[name].overrides),
                                str(_run_dir(results_root, name))): name for name in todo}
        fresh = set(sims.values())
        drawing = _Figures(tasks, pool)
        drawing.submit_ready(loaded)

        def load(name: str) -> None:
            lines[name] = _load_run(name, scenarios[name], manifest.runs[name].config, results_root, loaded,
                                    counts, force=force, fresh=name in fresh, progress=progress, say=say)
            drawing.submit_ready(loaded)

        for name in manifest.runs:  # reused runs (and, on one process, the runs simulated here)
            if name in need_results and name in run_names and name not in fresh:
                load(name)
        bar = None
        if sims and progress:
            from tqdm import tqdm

            bar = tqdm(total=len(sims), desc=f"simulating {len(sims)} runs on {jobs} processes", unit="run")
        from concurrent.futures import as_completed

        for fut in as_completed(sims):
            fut.result()  # re-raise a worker's error here
            if bar is not None:
                bar.update(1)
            load(sims[fut])
        if bar is not None:
            bar.close()
        say(f"runs ({manifest.path}):")
        for name in manifest.runs:
            if name in lines:
                say(lines[name])
        if pool is None:
            for stem, kind, names, fig_out, fig_opts, runs_text in tasks:
                status |= _draw(rows, stem, kind, [loaded[r] for r in names], fig_out, fig_opts,
                                runs_text=runs_text, say=say)
        if report:  # meanwhile, in this process
            if only:
                say(f"report not written: --only draws a subset, the report needs every run ({report})")
            else:
                from repro.experiments.claims_report import write_report

                t1 = time.perf_counter()
                runs = {name: loaded[name] for name in manifest.runs if name in loaded}  # the manifest's order
                path = write_report(report, runs, config_root=manifest.path.parent,
                                    results_root=results_root, claims_path=claims_path)
                report_row = ("report", [path], "claims C1-C20, errata", time.perf_counter() - t1)
        for fut in drawing.futures():  # the workers' figures, in the manifest's order
            fig_rows, fig_status, said = fut.result()
            for line in said:
                say(line)
            rows += fig_rows
            status |= fig_status
    if report_row is not None:
        rows.append(report_row)
    return status, rows


def _load_run(name: str, s, config, results_root: Path, loaded: dict, counts: dict, *, force: bool, fresh: bool,
              progress: bool, say: Say) -> str:
    """Load run ``name`` into ``loaded`` (simulating it here unless it is finished or ``fresh``: simulated by a
    worker); its line of the runs table."""
    from repro.io.runner import run_scenario

    t1 = time.perf_counter()
    run_dir = _run_dir(results_root, name)
    run_dir, reused = run_scenario(s, run_dir, force=force and not fresh, progress=progress)
    try:
        loaded[name] = load_case(run_dir, name)
    except DataFormatError as exc:
        if not reused:
            raise
        say(f"  {name:<15} stale run ({exc}); simulating again")
        run_dir, reused = run_scenario(s, run_dir, force=True, progress=progress)
        loaded[name] = load_case(run_dir, name)
    wall = time.perf_counter() - t1
    reused = reused and not fresh
    counts["reused" if reused else "simulated"] += 1
    sim_s = loaded[name].meta.get("summary", {}).get("wall_time_s")
    if fresh:
        how = f"simulated  {run_dir}  ({sim_s:.1f} s, in parallel)"
    elif reused and sim_s:
        how = f"reused     {run_dir}  ({wall:.1f} s; simulated earlier in {sim_s:.1f} s)"
    else:
        how = f"{'reused' if reused else 'simulated':<10} {run_dir}  ({wall:.1f} s)"
    return f"  {name:<15} {how}"


def _start_pool(stack: contextlib.ExitStack, jobs: int, *, simulate: bool, say: Say):
    """The pool of ``jobs`` workers (entered on ``stack``) that simulates and draws, its workers started now; or None
    for one process.

    With runs to simulate the numba kernels are compiled here first when the cache is cold (said once; the workers
    then load them from it), and each worker loads them before its first task (:func:`repro.sim.kernels.warm`,
    ~1 s). Started before the configs are read (~0.9 s), a worker's start (interpreter, imports, kernels: 1.35 s,
    measured) is not waited for after it.
    """
    from repro.sim import kernels

    if simulate and (jobs <= 1 or kernels.cold()):
        kernels.prepare(say)
    if jobs <= 1:
        return None
    from repro.experiments.workers import guarded_pool

    # every worker the pool starts, now or later, loads the kernels before its first task when runs are simulated
    pool = stack.enter_context(guarded_pool(jobs, initializer=kernels.warm if simulate else None))
    for _ in range(jobs):  # the executor starts a worker per task submitted while none is idle
        pool.submit(int)
    return pool


class _Figures:
    """The figure tasks, each submitted to ``pool`` once every run it draws is loaded: the animations first, then
    the replay, then the others in the manifest's order (the slowest first, so that none starts last on a free
    core; measured: the animations 3.4-3.6 s, the replay 3.7 s, the others 0.5-1.6 s)."""

    def __init__(self, tasks: list, pool):
        self.tasks, self.pool = tasks, pool
        self.order = sorted(range(len(tasks)), key=lambda i: (tasks[i][1] != "animation",
                                                              tasks[i][1] != "hardware_replay"))
        self.submitted: dict[int, object] = {}

    def submit_ready(self, loaded: dict) -> None:
        if self.pool is None:
            return
        for i in self.order:
            stem, kind, names, out, opts, runs_text = self.tasks[i]
            if i not in self.submitted and all(r in loaded for r in names):
                self.submitted[i] = self.pool.submit(_draw_task, stem, kind, [loaded[r] for r in names], out,
                                                     opts, runs_text)

    def futures(self) -> list:
        """The futures in the manifest's order (every task is submitted once every run is loaded)."""
        return [self.submitted[i] for i in range(len(self.tasks))] if self.pool is not None else []


def _jobs(jobs: int | None, n_tasks: int) -> int:
    """Processes for ``n_tasks`` independent jobs: ``jobs``, else every CPU, at most one per job."""
    return min(n_tasks, max(1, int(jobs or os.cpu_count() or 1)))


def _draw_task(stem, kind, runs, out, opts, runs_text):
    """Worker: draw one figure entry in a separate process; ``(rows, status, lines it would have printed)``."""
    rows: list = []
    said: list[str] = []
    status = _draw(rows, stem, kind, runs, out, opts, runs_text=runs_text, say=said.append)
    return rows, status, said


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
