"""``repro bench nmpc|swarm|scale|fly|vicon|all|render``: measured benchmarks, written as JSON and as BENCHMARKS.md
(rendered by :mod:`repro.benchmarks.report`).

Every number is measured in the same process run, side by side; medians and ratios are reported,
never asserted. ``make bench`` runs ``repro bench all``.
"""

from __future__ import annotations

import dataclasses
import datetime
import os
import platform
import time
from pathlib import Path


def add_parser(sub):
    p = sub.add_parser("bench", help="run benchmarks (nmpc, scale, all) and write JSON / BENCHMARKS.md")
    p.add_argument("which", choices=["nmpc", "swarm", "scale", "fly", "vicon", "all", "render"],
                   help="which benchmark; 'render' rewrites --markdown from the numbers saved in --json")
    p.add_argument("--json", dest="json_path", help="write the raw numbers to this JSON file")
    p.add_argument("--markdown", help="write a Markdown report (BENCHMARKS.md) here")
    p.add_argument("--figures", default=None, help="directory for benchmark plots (none are drawn without it)")
    p.add_argument("--quick", action="store_true", help="fewer steps (smoke test of the benchmark itself)")
    p.set_defaults(func=run)


def machine() -> dict:
    from repro.io.results import git_revision, versions

    try:
        cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                    if ln.startswith("model name")), platform.processor())
    except OSError:
        cpu = platform.processor()
    return {"date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), "cpu": cpu,
            "cores": os.cpu_count(), "git_revision": git_revision(), "versions": versions()}


def nmpc_benchmark(quick: bool = False, rounds: int | None = None, say=None) -> dict:
    """Every NMPC path with every QP backend, and the yardstick probe, interleaved over ``rounds`` rounds.

    Layout: ``case -> path -> metrics``; the paths of the DAQP backend carry a ``_daqp`` suffix
    (``per_uav_daqp``, ``batched_daqp``) beside OSQP's. Each round runs the probe, then every path
    (:func:`repro.benchmarks.rounds.probe_rounds`): a path's ``ratio_to_probe`` is the median of its
    per-round ratios, ``ratio_spread`` their range; ``probe`` holds the probe's rounds and drift.
    ``quick`` (a smoke test of the benchmark, not a measurement): short loops, two rounds.
    """
    from repro.benchmarks import nmpc as bench
    from repro.benchmarks.rounds import probe_rounds
    from repro.core.scenario import SolverConfig

    single_nmpc = bench.single_nmpc()
    daqp = bench.with_backend(None, "daqp")
    sqp = dataclasses.replace(SolverConfig(), mode="sqp")
    rounds = (2 if quick else NMPC_ROUNDS) if rounds is None else int(rounds)
    steps = 40 if quick else 200
    fns = {("single", "per_uav"): lambda: bench.run_single(nmpc=single_nmpc),
           ("single", "per_uav_daqp"): lambda: bench.run_single(solver=daqp, nmpc=single_nmpc),
           ("single", "full_sqp"): lambda: bench.run_single(solver=sqp, nmpc=single_nmpc),
           ("single", "full_sqp_daqp"): lambda: bench.run_single(solver=bench.with_backend(sqp, "daqp"),
                                                                  nmpc=single_nmpc)}
    for backend, sfx in (("osqp", ""), ("daqp", "_daqp")):
        over = {"solver.backend": backend}
        fns[("hexagon", "batched" + sfx)] = lambda over=over: bench.run_hexagon(True, steps=steps, overrides=over)
        fns[("hexagon", "per_uav" + sfx)] = lambda over=over: bench.run_hexagon(False, steps=steps, overrides=over)
        fns[("hexagon", "full_sqp" + sfx)] = lambda over=over: bench.run_hexagon(
            True, steps=steps, overrides=over | {"solver.mode": "sqp"})
    bench.warm_kernels()  # compiled or loaded before the first round (never inside a timed median)
    with bench.single_steps(quick):
        res = probe_rounds(fns, bench.run_probe, rounds, progress=say)
    compile_time = {"note": "the kernels' compile time is not measured in a quick run"} if quick \
        else bench.kernel_compile_time()
    out = {"probe": res["probe"], "kernel_compile": compile_time, "single": {}, "hexagon": {}}
    for (case, path), r in res["paths"].items():
        out[case][path] = r
    out["targets"] = nmpc_targets(out)
    return out


#: interleaved rounds of the probe and every NMPC path in a full (not quick) benchmark run
NMPC_ROUNDS = 5


#: (case, path, max ratio of the median to the probe, max p95 / median): the fast path and the OSQP default
NMPC_TARGETS = (("single", "per_uav_daqp", 0.35, 2.0), ("hexagon", "batched_daqp", 0.25, None),
                ("single", "per_uav", 1.0, 3.0), ("hexagon", "batched", 0.5, 3.0))
#: the exact RTI's closed-loop cost on *single* and the accepted relative deviation
SINGLE_EXACT_COST, COST_REL_TOL, VIOLATION_TOL_M = 8774.8, 1e-3, 1e-6


def nmpc_targets(out: dict) -> list[dict]:
    """The speed and accuracy targets against one run's numbers: measured, goal, met, and by how much."""
    rows = []
    probe_ms = out.get("probe", {}).get("median_ms")
    for case, path, ratio, p95 in NMPC_TARGETS:
        r = out.get(case, {}).get(path)
        if r is None:
            continue
        if probe_ms:  # the median of the per-round ratios (one run's ratio when there are no rounds)
            x = r.get("ratio_to_probe", r["median_ms"] / probe_ms)
            rows.append({"what": f"{case} {path}: median per UAV-step / probe", "value": x, "goal": f"<= {ratio}",
                         "met": bool(x <= ratio), "spread": r.get("ratio_spread"),
                         "by": f"{x:.2f}x" + ("" if x <= ratio else f" ({x / ratio:.1f}x over)")})
        if p95:
            x = r.get("p95_over_median", r["p95_ms"] / r["median_ms"])
            rows.append({"what": f"{case} {path}: p95 / median", "value": x, "goal": f"<= {p95}",
                         "met": bool(x <= p95), "spread": r.get("p95_over_median_spread"),
                         "by": f"{x:.1f}" + ("" if x <= p95 else f" ({x / p95:.1f}x over)")})
    for path in ("per_uav", "per_uav_daqp"):
        r = out.get("single", {}).get(path)
        if r is None:
            continue
        d = r["cost"] / SINGLE_EXACT_COST - 1.0
        rows.append({"what": f"single {path}: closed-loop cost vs the exact RTI ({SINGLE_EXACT_COST})", "value": d,
                     "goal": f"within {100 * COST_REL_TOL:.1f} %", "met": bool(abs(d) <= COST_REL_TOL),
                     "by": f"{100 * d:+.4f} %"})
        v = max(-r["min_clearance_m"], 0.0)
        rows.append({"what": f"single {path}: cylinder constraint violation [m]", "value": v,
                     "goal": f"<= {VIOLATION_TOL_M:g}", "met": bool(v <= VIOLATION_TOL_M), "by": f"{v:.1e}"})
    return rows


def run(args) -> int:
    from repro.benchmarks.report import render_markdown
    from repro.io.results import atomic_write_json, atomic_write_text

    if args.which == "render":  # re-render the report from saved measurements (nothing is re-measured)
        import json as _json

        from repro.errors import DataFormatError

        if not args.json_path or not args.markdown:
            raise DataFormatError("bench render needs --json FILE (saved by a benchmark run) and --markdown FILE")
        try:
            saved = _json.loads(Path(args.json_path).read_text())
        except (OSError, ValueError) as exc:
            raise DataFormatError(f"{args.json_path}: cannot read saved benchmark numbers ({exc})") from exc
        atomic_write_text(args.markdown, render_markdown(saved))
        print(f"wrote {args.markdown} from {args.json_path}")
        return 0
    import sys

    from repro.sim import kernels

    def say(line: str) -> None:
        print(f"repro bench: {line}", file=sys.stderr, flush=True)

    t_start = time.perf_counter()
    kernels.prepare(say)  # compiled (said once) or loaded here, before anything is timed
    result = {"machine": machine()}
    if args.which in ("nmpc", "all"):
        say("nmpc: the probe and every path, interleaved")
        result["nmpc"] = nmpc_benchmark(quick=args.quick, say=lambda m: say(f"nmpc: {m}"))
    if args.which in ("swarm", "all"):
        from repro.benchmarks import swarm

        say("swarm: 100 to 1000 UAVs, one process and two")
        result["swarm"] = swarm.swarm_benchmark(quick=args.quick, say=lambda m: say(f"swarm: {m}"))
        if args.figures:
            from repro.plotting.bench import swarm_figure

            swarm_figure(result["swarm"], args.figures, target_ms=swarm.TARGET_MS)
    if args.which in ("scale", "all"):
        say("scale: swarm sizes")
        try:
            from repro.experiments import scale
        except ImportError:
            result["scale"] = {"note": "repro.experiments.scale is not available in this version"}
        else:
            ns = (7, 25) if args.quick else (7, 25, 50, 100)
            result["scale"] = scale.scale_benchmark(ns=ns, backend="daqp")
            result["scale_osqp"] = scale.scale_benchmark(ns=ns, backend="osqp")
            if args.figures:
                from repro.plotting.bench import scale_figure

                scale_figure(result["scale"], args.figures, target_ms=scale.TARGET_MS_PER_STEP)
    if args.which in ("fly", "all"):
        say("fly: the flight loop")
        from repro.benchmarks import fly_loop as bench_fly

        result["fly"] = bench_fly.fly_benchmark(quick=args.quick)
    if args.which in ("vicon", "all"):
        say("vicon: reader memory")
        from repro.benchmarks import vicon_memory

        result["vicon"] = vicon_memory.vicon_memory_benchmark(quick=args.quick)
    if args.which == "all":
        say("suite: solver comparison, horizons, reciprocal modes, profiles")
        from repro.benchmarks import suite as bench_suite

        result["suite"] = bench_suite.bench_all(quick=args.quick, figures_dir=args.figures)
    result["bench_wall_s"] = time.perf_counter() - t_start
    if args.json_path:
        atomic_write_json(args.json_path, result)
    md = render_markdown(result)
    if args.markdown:
        atomic_write_text(args.markdown, md)
    print(md if not args.markdown else f"wrote {args.markdown}")
    if args.json_path:
        print(f"wrote {args.json_path}")
    return 0


__all__ = ["add_parser", "run", "machine", "nmpc_benchmark"]
