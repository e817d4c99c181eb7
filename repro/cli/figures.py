"""``repro figures``: draw the paper's figures from saved runs, simulating only what is missing.

- ``repro figures --all --out figures --results results --report paper_check/REPORT.md
  [--manifest configs/figures.toml] [--only NAME ...] [--force]`` runs every ``[[runs]]`` entry of
  the manifest (reusing finished runs of an unchanged config), draws every ``[[figures]]`` entry
  from the saved runs (read back with :func:`repro.io.results.load_run`: figures only read results),
  then writes the paper-check report from :mod:`repro.experiments.claims`;
- ``repro figures RUN_DIR --out DIR`` draws the per-run figures of one run directory.

Edge module: matplotlib and the plotting package are imported only when the command runs.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from repro.errors import ConfigError, DataFormatError
from repro.io.manifest import DEFAULT_MANIFEST, load_manifest, select
from repro.io.paths import contained, output_dir, output_file


def add_parser(sub) -> None:
    p = sub.add_parser("figures", description=__doc__.splitlines()[0],
                       help="draw the paper's figures from saved runs (and write the paper-check report)")
    p.add_argument("run_dir", nargs="?", metavar="RUN_DIR",
                   help="draw the per-run figures of this run directory")
    p.add_argument("--all", action="store_true", help="run the manifest and draw every figure")
    p.add_argument("--out", required=True, help="directory for the figure files")
    p.add_argument("--results", default="results", help="directory of the run directories (default: results)")
    p.add_argument("--report", default=None, metavar="PATH",
                   help="write the paper-check report here (with --all)")
    p.add_argument("--manifest", default=DEFAULT_MANIFEST,
                   help=f"runs and figures (default: {DEFAULT_MANIFEST})")
    p.add_argument("--claims", default="paper_check/claims.toml", help="claims table for the report")
    p.add_argument("--only", nargs="+", metavar="NAME", default=None,
                   help="only these figure stems (or labels) and/or run names")
    p.add_argument("--force", action="store_true", help="re-simulate runs even when finished runs exist")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="simulate up to N runs at once (default: the number of cores)")
    p.add_argument("--no-anim", action="store_true", help="skip the animations")
    p.add_argument("--anim-frames", type=int, default=150, metavar="N",
                   help="frames per animation (default 150)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


# --------------------------------------------------------------------------------------------------
# Manifest


@dataclass
class LoadedRun:
    """A saved run read back: scenario, arrays, metrics and provenance."""

    name: str
    scenario: object  # repro.io.config.Scenario
    result: object | None  # repro.sim.simulate.SimResult (None: config only)
    metrics: object | None  # repro.core.analysis.RunMetrics
    meta: dict
    run_dir: Path | None

    @property
    def case(self):
        """``(Scenario, SimResult, RunMetrics)``, what the figure functions take."""
        return self.scenario, self.result, self.metrics


def load_case(run_dir: str | Path, name: str | None = None) -> LoadedRun:
    """Read ``run_dir`` (``run.npz`` + ``meta.json``) and compute its metrics."""
    from repro.core.analysis import run_metrics
    from repro.io.config import scenario_from_dict
    from repro.io.results import load_run

    run_dir = Path(run_dir)
    res, meta = load_run(run_dir)
    try:
        s = scenario_from_dict(meta["config"], source=str(meta.get("source") or run_dir))
    except KeyError as exc:
        raise DataFormatError(f"{run_dir}/meta.json: no 'config' entry; rerun `repro simulate`") from exc
    m = run_metrics(s, res.t, res.x, res.z, res.z_v, res.phase)
    return LoadedRun(name or run_dir.name, s, res, m, meta, run_dir)


# --------------------------------------------------------------------------------------------------
# Drawing routines by kind: (loaded runs, out dir, stem, options) -> written paths


def _save(plot, out: Path, stem: str) -> list[Path]:
    import matplotlib.pyplot as plt

    from repro.plotting.style import save

    try:
        return save(plot.figure, out, stem)
    finally:
        plt.close(plot.figure)


def _cases(runs: list[LoadedRun]):
    return [r.case for r in runs]


def _k_topology(runs, out, stem, opts):
    from repro.plotting import figures as F

    return _save(F.topology([r.scenario for r in runs]), out, stem)


def _simple(fn_name: str) -> Callable:
    def draw(runs, out, stem, opts):
        from repro.plotting import figures as F

        return _save(getattr(F, fn_name)(_cases(runs)), out, stem)

    draw.__name__ = f"_k_{fn_name}"
    return draw


def _k_reciprocal(runs, out, stem, opts):
    from repro.plotting import figures as F

    by_mode = {}
    for r in runs:  # label each run by the mode it actually flew (from its saved config)
        mode = r.scenario.nmpc.reciprocal_mode
        by_mode[mode if mode not in by_mode else r.name] = r.case
    return _save(F.crossing_ablation(by_mode), out, stem)


def _k_animation(runs, out, stem, opts):
    from repro.plotting import figures as F

    if opts.get("no_anim"):
        return []
    (r,) = runs
    return F.animate(r.scenario, r.result, out / f"{stem}.gif", max_frames=opts.get("anim_frames", 150))


def _k_hardware_replay(runs, out, stem, opts):
    """The paper's hardware figures from a replayed log (:mod:`repro.plotting.replay_figures` names files)."""
    from repro.plotting.replay_figures import hardware_figures

    spec = opts["figure"]
    return hardware_figures(spec.log, spec.replay_config, out)


KINDS: dict[str, Callable] = {
    "topology": _k_topology,
    "trajectories": _simple("paper_trajectories"),
    "safe_distance": _simple("paper_safe_distance"),
    "formation_error": _simple("paper_formation_error"),
    "velocity_error": _simple("paper_velocity_error"),
    "error_real": _simple("paper_error_real"),
    "traj_real": _simple("paper_traj_real"),
    "formation_scenario": _simple("paper_formation_scenario"),
    "reciprocal_ablation": _k_reciprocal,
    "animation": _k_animation,
    "hardware_replay": _k_hardware_replay,
}
"""Manifest ``kind`` -> drawing routine ``(runs, out_dir, stem, options) -> list of paths``."""

#: figures of ``repro figures RUN_DIR``: (stem suffix, kind)
PER_RUN = (("topology", "topology"), ("traj", "trajectories"), ("safe_distance", "safe_distance"),
           ("formation_error", "formation_error"), ("velocity_error", "velocity_error"),
           ("anim", "animation"))


# --------------------------------------------------------------------------------------------------
# The report


def write_report(path: str | Path, runs: dict[str, LoadedRun], *, config_root: str | Path,
                 results_root: str | Path, claims_path: str | Path) -> Path:
    """Evaluate every claim and erratum with :mod:`repro.experiments.claims` and write the Markdown report atomically.

    The loaded runs are handed to the claims as ``name -> (Scenario, SimResult, RunMetrics, meta)``
    when :class:`repro.experiments.claims.ClaimContext` has a ``runs`` field; otherwise the claims read the same
    runs from ``results_root/<name>``.
    """
    from repro.experiments import claims
    from repro.io.results import atomic_write_text

    fields = {f.name for f in dataclasses.fields(claims.ClaimContext)}
    kwargs = {"config_root": config_root, "results_root": results_root, "claims_path": claims_path}
    if "runs" in fields:
        kwargs["runs"] = {name: (r.scenario, r.result, r.metrics, r.meta) for name, r in runs.items()
                          if r.result is not None}
    ctx = claims.ClaimContext(**kwargs)
    text = claims.render_report(claims.evaluate(None, ctx), claims.evaluate_errata(ctx))
    vehicle = claims.ClaimContext(config_root=config_root, claims_path=claims_path,
                                  results_root=Path(results_root) / claims.VEHICLE_RESULTS)
    text += claims.render_vehicle_table(claims.evaluate(claims.VEHICLE_CLAIMS, vehicle))
    atomic_write_text(path, text)
    return Path(path)


# --------------------------------------------------------------------------------------------------
# The command


def run(args) -> int:
    t0 = time.perf_counter()
    if args.all == (args.run_dir is not None):
        raise ConfigError("repro figures: give either a RUN_DIR (one run's figures) or --all "
                          "(the whole manifest)")
    opts = {"no_anim": args.no_anim, "anim_frames": args.anim_frames, "debug": getattr(args, "debug", False)}
    opts["_counts"] = {"simulated": 0, "reused": 0}
    output_dir(args.out, "--out")
    if args.all:
        output_dir(args.results, "--results")
        if args.report:
            output_file(args.report, "--report")
    if args.run_dir is not None:
        status, table = _draw_one_run(Path(args.run_dir), Path(args.out), opts)
    else:
        status, table = _draw_manifest(args, opts)
    _print_table(table)
    wall = time.perf_counter() - t0
    print(f"total wall time {wall:.1f} s")
    if args.run_dir is None and not args.only:  # the whole pipeline: BENCHMARKS.md quotes it
        from repro.io.results import atomic_write_json

        atomic_write_json(Path(args.results) / "figures_wall_time.json",
                          {"wall_time_s": wall, "runs_simulated": opts["_counts"]["simulated"],
                           "runs_reused": opts["_counts"]["reused"], "command": "make figures"})
    return status


def _run_dir(results_root: Path, name: str) -> Path:
    """``<results>/<name>`` for a manifest run, refused if the name leads out of ``--results``."""
    return contained(results_root, name, f"--results {results_root}: run {name!r}")


def _simulate_one(config: str, overrides: tuple, run_dir: str) -> str:
    """Worker: simulate one manifest run (a separate process; no progress bar)."""
    from repro.io.config import load_scenario
    from repro.io.runner import run_scenario

    run_scenario(load_scenario(config, overrides=list(overrides)), run_dir, force=True, progress=False)
    return run_dir


def _simulate_missing(manifest, names, results_root: Path, args) -> set[str]:
    """Simulate the manifest runs that are not finished, on up to ``--jobs`` processes at once.

    The runs are independent closed loops, so two cores halve the pipeline's simulation time. Returns
    the names simulated now (the caller then loads them like reused runs).
    """
    from concurrent.futures import as_completed

    from repro.io import results
    from repro.io.config import load_scenario

    todo = []
    for name in sorted(names):
        spec = manifest.runs[name]
        s = load_scenario(spec.config, overrides=list(spec.overrides))
        if args.force or not results.is_complete(_run_dir(results_root, name), s):
            todo.append((name, spec))
    jobs = min(len(todo), max(1, int(getattr(args, "jobs", None) or os.cpu_count() or 1)))
    if jobs <= 1:
        return set()  # the sequential loop simulates them, with a per-step progress bar
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc=f"simulating {len(todo)} runs on {jobs} processes", unit="run")
    from repro.experiments.workers import guarded_pool

    with guarded_pool(jobs) as pool:  # its workers die with this process
        futures = {pool.submit(_simulate_one, str(spec.config), tuple(spec.overrides),
                               str(_run_dir(results_root, name))): name for name, spec in todo}
        for fut in as_completed(futures):
            fut.result()  # re-raise a worker's error here
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    return {name for name, _ in todo}


def _draw_one_run(run_dir: Path, out: Path, opts: dict):
    if not run_dir.is_dir():
        raise DataFormatError(f"{run_dir}: no such run directory "
                              "(write one with `repro simulate CONFIG --out DIR`)")
    r = load_case(run_dir)
    print(f"{r.name}: loaded {run_dir} ({r.scenario.name}, {r.result.t.size - 1} steps)")
    rows, status = [], 0
    for suffix, kind in PER_RUN:
        status |= _draw(rows, f"{r.name}_{suffix}", kind, [r], out, opts, runs_text=r.name)
    return status, rows


def _draw_manifest(args, opts: dict):
    from repro.io.config import load_scenario
    from repro.io.runner import run_scenario

    manifest = load_manifest(args.manifest)
    figs, run_names = select(manifest, args.only)
    if args.report and not args.only:
        need_results = set(manifest.runs)  # the claims read every run
    else:
        need_results = {r for f in figs if f.uses == "results" for r in f.runs}
    run_names |= need_results
    results_root, out = Path(args.results), Path(args.out)
    loaded: dict[str, LoadedRun] = {}
    fresh = _simulate_missing(manifest, need_results & run_names, results_root, args)
    print(f"runs ({manifest.path}):")
    for name, spec in manifest.runs.items():
        if name not in run_names:
            continue
        s = load_scenario(spec.config, overrides=list(spec.overrides))
        if name not in need_results:
            loaded[name] = LoadedRun(name, s, None, None, {}, None)
            print(f"  {name:<15} config only   {spec.config}")
            continue
        t1 = time.perf_counter()
        run_dir = _run_dir(results_root, name)
        run_dir, reused = run_scenario(s, run_dir, force=args.force and name not in fresh,
                                       progress=not args.no_progress)
        try:
            loaded[name] = load_case(run_dir, name)
        except DataFormatError as exc:
            if not reused:
                raise
            print(f"  {name:<15} stale run ({exc}); simulating again")
            run_dir, reused = run_scenario(s, run_dir, force=True, progress=not args.no_progress)
            loaded[name] = load_case(run_dir, name)
        wall = time.perf_counter() - t1
        reused = reused and name not in fresh
        opts["_counts"]["reused" if reused else "simulated"] += 1
        sim_s = loaded[name].meta.get("summary", {}).get("wall_time_s")
        if name in fresh:
            how = f"simulated  {run_dir}  ({sim_s:.1f} s, in parallel)"
        elif reused and sim_s:
            how = f"reused     {run_dir}  ({wall:.1f} s; simulated earlier in {sim_s:.1f} s)"
        else:
            how = f"{'reused' if reused else 'simulated':<10} {run_dir}  ({wall:.1f} s)"
        print(f"  {name:<15} {how}")
    rows, status = [], 0
    for f in figs:
        if f.uses == "log":
            runs_text = os.path.normpath(f.log)
        else:
            runs_text = ", ".join(f.runs) + (" (config)" if f.uses == "config" else "")
        status |= _draw(rows, f.stem, f.kind, [loaded[r] for r in f.runs], out, {**opts, "figure": f},
                        runs_text=runs_text)
    if args.report:
        if args.only:
            print(f"report not written: --only draws a subset, the report needs every run ({args.report})")
        else:
            t1 = time.perf_counter()
            path = write_report(args.report, loaded, config_root=manifest.path.parent,
                                results_root=results_root, claims_path=args.claims)
            rows.append(("report", [path], "claims C1-C20, errata", time.perf_counter() - t1))
    return status, rows


def _draw(rows: list, stem: str, kind: str, runs: list[LoadedRun], out: Path, opts: dict,
          runs_text: str) -> int:
    contained(out, stem, f"figure {stem!r}")  # outside the try: an unsafe stem stops the command
    t1 = time.perf_counter()
    try:
        paths = KINDS[kind](runs, out, stem, opts)
    except Exception as exc:  # one broken figure must not hide the others; the exit status reports it
        if opts.get("debug"):
            raise
        print(f"  FAILED {stem}: {type(exc).__name__}: {exc}")
        rows.append((stem, [], f"FAILED ({runs_text})", time.perf_counter() - t1))
        return 1
    rows.append((stem, paths, runs_text, time.perf_counter() - t1))
    return 0


def _files_text(paths) -> str:
    """``dir/a.{pdf,png}, b.gif``: each stem once with its suffixes, the directory once if shared."""
    if not paths:
        return "-"
    groups: dict[tuple[Path, str], list[str]] = {}
    for p in map(Path, paths):
        groups.setdefault((p.parent, p.stem), []).append(p.suffix.lstrip("."))
    parents = {parent for parent, _ in groups}
    shared = len(parents) == 1
    items = []
    for (parent, stem), exts in groups.items():
        name = f"{stem}.{exts[0]}" if len(exts) == 1 else f"{stem}.{{{','.join(exts)}}}"
        items.append(name if shared else str(parent / name))
    return (f"{next(iter(parents))}/" if shared else "") + ", ".join(items)


def _print_table(rows) -> None:
    if not rows:
        return
    files = [_files_text(paths) for _, paths, _, _ in rows]
    w_stem = max(len("figure"), *(len(r[0]) for r in rows))
    w_files = max(len("files"), *(len(f) for f in files))
    print(f"\n{'figure':<{w_stem}}  {'files':<{w_files}}  {'s':>5}  runs")
    for (stem, _, runs_text, secs), f in zip(rows, files, strict=True):
        print(f"{stem:<{w_stem}}  {f:<{w_files}}  {secs:5.1f}  {runs_text}")
