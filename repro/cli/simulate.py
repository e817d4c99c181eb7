"""``repro simulate CONFIG --out DIR``: run one scenario closed loop into a run directory.

The output ends with the run's verdict line (:mod:`repro.core.verdict`). Exit status: 0 when the run finished
(whatever its verdict, unless ``--strict``); 2 on bad input or a refused run (divergent reference model,
impossible start, size beyond the limits); 3 with ``--strict`` when the verdict is unsafe; 4 when the run
aborted (the plant blew up or a UAV left the box far behind; the partial run is saved) or every QP failed.
"""

from __future__ import annotations

import json
import sys


def add_parser(sub):
    p = sub.add_parser("simulate", help="simulate one scenario config into a run directory")
    p.add_argument("config", help="scenario TOML file (e.g. configs/scenarios/hexagon.toml)")
    p.add_argument("--out", required=True, help="run directory to write (run.npz, meta.json)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, VALUE parsed as TOML (e.g. nmpc.reciprocal_mode=all)")
    p.add_argument("--include", action="append", default=[], metavar="FRAGMENT",
                   help="merge a TOML fragment over the config (e.g. the one `repro identify --toml` wrote)")
    p.add_argument("--force", action="store_true", help="rerun even if a finished run of this config exists")
    p.add_argument("--per-uav", action="store_true", help="one controller per UAV instead of the batched path")
    p.add_argument("--workers", type=int, default=1, metavar="W",
                   help="step the swarm on W processes (batched path; same results, for large swarms)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--allow-divergent", action="store_true",
                   help="fly a scenario whose reference model provably does not converge (refused by default)")
    p.add_argument("--strict", action="store_true",
                   help="exit 3 when the verdict is unsafe (collision, box violation, failed QP)")
    p.set_defaults(func=run)


def run(args) -> int:
    from repro.core import preflight
    from repro.core.verdict import verdict
    from repro.io.config import load_scenario
    from repro.io.paths import output_dir
    from repro.io.runner import run_scenario

    s = load_scenario(args.config, overrides=args.set, include=args.include)
    preflight.require_convergent(s, args.allow_divergent)  # a refused run creates no directory
    output_dir(args.out, "--out")
    from repro.io import results

    if args.force or not results.is_complete(args.out, s):  # compiled (said once) or loaded before the loop
        from repro.sim import kernels

        kernels.prepare(lambda line: print(line, file=sys.stderr, flush=True))
    run_dir, reused = run_scenario(s, args.out, force=args.force, progress=not args.no_progress,
                                   batched=False if args.per_uav else None, allow_divergent=args.allow_divergent,
                                   workers=max(1, args.workers))
    from repro.io.results import read_meta

    summary = read_meta(run_dir)["summary"]
    keys = ("min_dij", "min_dim", "final_eps_f_per_edge", "final_max_eps_v", "healthy_final_eps_f_per_edge",
            "healthy_final_max_eps_v", "held_back_by_stopped", "failed_solves", "max_slack", "median_step_ms",
            "wall_time_s")
    print(f"{s.name}: {'reused finished run in' if reused else 'wrote'} {run_dir}")
    print(json.dumps({k: summary[k] for k in keys if k in summary}, indent=1))
    if summary.get("held_back_by_stopped"):
        print(f"note: UAV {summary['stopped_uav']} stopped and is still heard over graph edges by UAVs "
              f"{summary['held_back_by_stopped']}: they hold back towards its hold point; healthy_* exclude the "
              f"stopped UAV and its edges")
    v = verdict(summary)
    print(v.line())
    code = v.exit_code(args.strict)
    if code:
        print(f"repro simulate: {v.label}: {'; '.join(v.problems())} (run saved in {run_dir})", file=sys.stderr)
    return code
