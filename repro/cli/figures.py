"""``repro figures``: draw the paper's figures from saved runs, simulating only what is missing.

- ``repro figures --all --out figures --results results --report paper_check/REPORT.md
  [--manifest configs/figures.toml] [--only NAME ...] [--force]`` runs every ``[[runs]]`` entry of
  the manifest (reusing finished runs of an unchanged config), draws every ``[[figures]]`` entry
  from the saved runs (read back with :func:`repro.io.results.load_run`: figures only read results),
  then writes the paper-check report (:mod:`repro.experiments.claims_report`);
- ``repro figures RUN_DIR --out DIR`` draws the per-run figures of one run directory.

The work is :mod:`repro.experiments.figure_pipeline`'s; this module parses, calls, and prints the table of
figures written. matplotlib and the plotting package are imported only when the command runs.
"""

from __future__ import annotations

import time
from pathlib import Path

from repro.errors import ConfigError
from repro.experiments import figure_pipeline
from repro.io.manifest import DEFAULT_MANIFEST
from repro.io.paths import output_dir, output_file
from repro.io.tables import text_table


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
                   help="simulate runs and draw figures on up to N processes (default: the number of cores)")
    p.add_argument("--no-anim", action="store_true", help="skip the animations")
    p.add_argument("--anim-frames", type=int, default=150, metavar="N",
                   help="frames per animation (default 150)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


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
        status, rows = figure_pipeline.draw_one_run(Path(args.run_dir), Path(args.out), opts)
    else:
        status, rows = figure_pipeline.draw_manifest(
            args.manifest, Path(args.out), Path(args.results), opts, only=args.only, report=args.report,
            claims_path=args.claims, force=args.force, jobs=getattr(args, "jobs", None),
            progress=not args.no_progress)
    _print_table(rows)
    wall = time.perf_counter() - t0
    print(f"total wall time {wall:.1f} s")
    if args.run_dir is None and not args.only:  # the whole pipeline: BENCHMARKS.md quotes it
        from repro.io.results import atomic_write_json

        atomic_write_json(Path(args.results) / "figures_wall_time.json",
                          {"wall_time_s": wall, "runs_simulated": opts["_counts"]["simulated"],
                           "runs_reused": opts["_counts"]["reused"], "command": "make figures"})
    return status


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
    cells = [[stem, _files_text(paths), f"{secs:.1f}", runs_text] for stem, paths, runs_text, secs in rows]
    print("\n" + text_table(["figure", "files", "s", "runs"], cells, align="llrl", rule=False))
