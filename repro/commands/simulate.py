"""``repro simulate CONFIG --out DIR``: run one scenario closed loop into a run directory."""

from __future__ import annotations

import json


def add_parser(sub):
    p = sub.add_parser("simulate", help="simulate one scenario config into a run directory")
    p.add_argument("config", help="scenario TOML file (e.g. configs/scenarios/hexagon.toml)")
    p.add_argument("--out", required=True, help="run directory to write (run.npz, meta.json)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, VALUE parsed as TOML (e.g. nmpc.reciprocal_mode=all)")
    p.add_argument("--force", action="store_true", help="rerun even if a finished run of this config exists")
    p.add_argument("--per-uav", action="store_true", help="one controller per UAV instead of the batched path")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from repro.config import load_scenario
    from repro.paths import output_dir
    from repro.runner import run_scenario

    s = load_scenario(args.config, overrides=args.set)
    output_dir(args.out, "--out")
    run_dir, reused = run_scenario(s, args.out, force=args.force, progress=not args.no_progress,
                                   batched=False if args.per_uav else None)
    from repro.results import read_meta

    summary = read_meta(run_dir)["summary"]
    keys = ("min_dij", "min_dim", "final_eps_f_per_edge", "final_max_eps_v", "failed_solves", "max_slack",
            "median_step_ms", "wall_time_s")
    print(f"{s.name}: {'reused finished run in' if reused else 'wrote'} {run_dir}")
    print(json.dumps({k: summary.get(k) for k in keys}, indent=1))
    return 0
