"""``repro replay LOG.csv [--config CFG] --out DIR``: replay a Vicon log (paper Sec. V,
docs/scenarios.md#hardware-like).

Without a config: parse the log, write ``trajectories.csv`` and ``gaps.csv`` and draw each
subject's path. With a replay config (``configs/replay/*.toml``): also states on the control grid,
metrics, claim C19's numbers, the open-loop controller replay and the paper's hardware figures
(:mod:`repro.replays.pipeline`, :mod:`repro.replays.outputs`, :mod:`repro.plotting.replay_figures`).
"""

from __future__ import annotations

import json


def add_parser(sub):
    p = sub.add_parser("replay", help="replay a Vicon log: CSVs, metrics, controller replay, "
                       "hardware figures")
    p.add_argument("log", help="Vicon Tracker or Nexus CSV export")
    p.add_argument("--config", help="replay config TOML (e.g. configs/replay/hardware.toml): subjects -> "
                   "UAVs and the scenario that gives formation, graph, v*, obstacles and Theta")
    p.add_argument("--out", required=True,
                   help="directory for the CSVs, summary.json and (by default) figures")
    p.add_argument("--figures-out", help="directory for the figures (default: --out)")
    p.add_argument("--no-figures", action="store_true", help="write the files only")
    p.add_argument("--no-controller", action="store_true", help="skip the open-loop controller replay")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from repro.io.paths import output_dir
    from repro.replays.outputs import write_replay
    from repro.replays.pipeline import replay

    output_dir(args.out, "--out")
    if args.figures_out and not args.no_figures:
        output_dir(args.figures_out, "--figures-out")
    bar = None
    progress = None
    if args.config and not args.no_controller and not args.no_progress:
        from tqdm import tqdm

        def progress(k, total):
            nonlocal bar
            if bar is None:
                bar = tqdm(total=total, desc="controller replay", unit="step", leave=False,
                           dynamic_ncols=True)
            bar.update(1)

    try:
        result = replay(args.log, args.config, controller=not args.no_controller, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    paths = write_replay(result, args.out)
    if not args.no_figures:
        from repro.plotting.replay_figures import draw_replay_figures

        paths += draw_replay_figures(result, args.figures_out or args.out)
    print(f"replayed {args.log}: wrote {len(paths)} files to {args.out}"
          + (f" and {args.figures_out}" if args.figures_out and not args.no_figures else ""))
    if result.config is not None:
        s = result.summary
        print(json.dumps({"alignment": s["alignment"]["rule"], "c19": {k: s["c19"][k] for k in (
            "evaluated_at_s", "eps_f_per_edge_m", "max_eps_v_mps", "box_excursion_m", "min_dim_m", "holds")}},
            indent=1))
    return 0
