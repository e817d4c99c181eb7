"""``repro sweep SWEEP.toml --out DIR [--workers N] [--scheduler ADDRESS] [--report]``: run a parameter sweep.

Resolves every run of the sweep file (:mod:`repro.experiments.sweep`), runs the missing ones in a process pool
(``--workers``, default: the number of cores) or on a Dask cluster (``--scheduler tcp://HOST:PORT``
or ``--scheduler local-dask``), then writes ``DIR/summary.csv`` and the sweep figures. Rerunning
an interrupted sweep finishes the missing runs only. ``--report`` prints the Markdown table of how
each fault changes collisions and errors; ``--dry-run`` makes every check of the run (options, ``--out``, each
run resolved and validated) and lists the runs, writing and running nothing.
"""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("sweep", help="run a parameter sweep / Monte Carlo of scenarios (resumable)",
                       description=__doc__.splitlines()[0])
    p.add_argument("sweep", help="sweep TOML file (e.g. configs/sweeps/monte_carlo.toml)")
    p.add_argument("--out", required=True, help="sweep directory (runs/, summary.csv, figures/)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes (default: the number of cores)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on Dask: tcp://HOST:PORT of a running scheduler, or local-dask (a LocalCluster)")
    p.add_argument("--report", action="store_true",
                   help="print a Markdown table of how each fault changes collisions and errors")
    p.add_argument("--no-figures", action="store_true", help="do not draw the sweep figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--dry-run", action="store_true",
                   help="every check of the run, then list the runs; write and run nothing")
    p.set_defaults(func=run)


def run(args) -> int:
    from repro.experiments import sweep

    spec = sweep.load_sweep(args.sweep)
    if args.dry_run:  # every check of the run (sweep.dry_run shares them), nothing written or run
        plan = sweep.dry_run(spec, args.out, workers=args.workers, scheduler=args.scheduler)
        runs = plan.runs
        print(f"sweep {spec.name}: {len(runs)} runs ({plan.n_duplicates} duplicate parameter sets merged), "
              f"{plan.n_finished} finished in {args.out}")
        for r in runs[:20]:
            print(f"  {r.index:4d} {r.key} " + " ".join(f"{k}={v}" for k, v in r.params.items()))
        if len(runs) > 20:
            print(f"  ... {len(runs) - 20} more")
        return 0
    outcome = sweep.run_sweep(spec, args.out, workers=args.workers, scheduler=args.scheduler,
                              progress=not args.no_progress, figures=not args.no_figures)
    df = sweep.summary_table(outcome.out_dir, spec, outcome.runs)
    n_coll = int((df["collisions"] > 0).sum()) if len(df) else 0
    verdicts = df["verdict"].value_counts().to_dict() if len(df) else {}
    print(f"sweep {spec.name}: {len(outcome.runs)} runs ({outcome.n_reused} already finished, "
          f"{outcome.n_run} run now) in {outcome.wall_time_s:.1f} s; runs with a collision: {n_coll}; "
          f"failed solves: {int(df['failed_solves'].sum()) if len(df) else 0}; verdicts: "
          + ", ".join(f"{verdicts.get(k, 0)} {k}" for k in ("safe", "UNSAFE", "FAILED")))
    print(f"summary: {outcome.summary_path}")
    for path in outcome.figure_paths:
        if path.suffix == ".png":
            print(f"figure: {path}")
    if args.report:
        print()
        fault_axes = [a for a in spec.axis_names if a.startswith("faults.")] or None
        print(sweep.fault_report(df, fault_axes, spec.baseline() if spec.mode == "oat" else None), end="")
    return 0
