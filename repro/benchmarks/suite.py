"""The benchmark suite of ``make bench`` beyond the NMPC timing table: solver comparison against
CasADi + IPOPT (and acados when importable), horizon scaling and ``reciprocal_mode`` first vs all,
measured here; the profile (:mod:`repro.benchmarks.profile`), the targets (:mod:`repro.benchmarks.targets`)
and the recorded runs (:mod:`repro.benchmarks.recorded`) are gathered by :func:`bench_all`, its figures
drawn by :mod:`repro.plotting.bench` and its Markdown by :mod:`repro.benchmarks.report`.

Every number is measured in the run that reports it, side by side; targets are *reported* (met or
missed, by how much), never asserted. Timings on a shared machine are noisy: the cheap *single*
runs are repeated (``repeats``) and the repeat with the median median-time is kept, with all
repeat medians recorded. CasADi is optional: without it the IPOPT rows are skipped with a note.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from repro.benchmarks import ipopt as bench_ipopt
from repro.benchmarks import nmpc as bench
from repro.benchmarks.profile import ipopt_profile, profile_single
from repro.benchmarks.recorded import pipeline_wall_time, vehicle_runs
from repro.benchmarks.targets import evaluate_targets
from repro.core import metrics
from repro.core.scenario import SolverConfig
from repro.io.config import load_scenario

__all__ = [
    "HORIZONS",
    "median_run",
    "interleaved",
    "solver_comparison",
    "horizon_scaling",
    "reciprocal_modes",
    "bench_all",
    "with_spread",
]

HORIZONS = (5, 10, 20, 40)
CROSSING = "configs/scenarios/crossing.toml"
HEXAGON = "configs/scenarios/hexagon.toml"


def median_run(fn, repeats: int) -> dict:
    """Run ``fn() -> dict`` ``repeats`` times; keep the run whose ``median_ms`` is the median one.

    ``p95_ms`` becomes the median of the repeats' p95 (a load spike from another process then moves
    one repeat, not the reported figure). The closed loop is deterministic (only the clock differs
    between repeats), so the kept run's cost and constraint numbers are those of every repeat.
    """
    return _keep_median([fn() for _ in range(max(1, repeats))])


def _keep_median(runs: list[dict]) -> dict:
    order = np.argsort([r["median_ms"] for r in runs])
    keep = dict(runs[int(order[len(runs) // 2])])
    keep["repeat_median_ms"] = [float(r["median_ms"]) for r in runs]
    keep["repeat_p95_ms"] = [float(r["p95_ms"]) for r in runs]
    keep["p95_ms"] = float(np.median(keep["repeat_p95_ms"]))
    return keep


def interleaved(fns: dict, repeats: int) -> dict:
    """:func:`median_run` of every ``fns[key]()``, the calls alternating between keys repeat by repeat."""
    runs: dict[str, list[dict]] = {k: [] for k in fns}
    for _ in range(max(1, repeats)):
        for k, fn in fns.items():
            runs[k].append(fn())
    return {k: _keep_median(rs) for k, rs in runs.items()}


# --------------------------------------------------------------------------------------------------
# 1. solver comparison


def solver_comparison(quick: bool = False, repeats: int = 3, hexagon_repeats: int | None = None) -> dict:
    """Our RTI (each QP backend) / full SQP against IPOPT to convergence on *single* and *hexagon* (same run).

    The solvers of a case run interleaved (A, B, C, A, B, C, ...), so a load spike from another
    process hits every solver alike and the ratios stay meaningful; each keeps its median repeat
    (:func:`median_run`).

    Parameters
    ----------
    quick : bool
        Short loops, one repeat (smoke test).
    repeats : int
        Repeats of each *single* run.
    hexagon_repeats : int, optional
        Repeats of each *hexagon* run (default ``repeats``).
    """
    reps = 1 if quick else repeats
    hreps = 1 if quick else (repeats if hexagon_repeats is None else hexagon_repeats)
    steps = 40 if quick else 200
    out: dict = {"single": {}, "hexagon": {}, "notes": []}
    nm = bench.single_nmpc()
    sqp = dataclasses.replace(SolverConfig(), mode="sqp")
    have_ipopt = bench_ipopt.casadi_available()
    daqp = bench.with_backend(None, "daqp")
    single = {"rti": lambda: bench.run_single(nmpc=nm),
              "rti_daqp": lambda: bench.run_single(solver=daqp, nmpc=nm),
              "full_sqp": lambda: bench.run_single(solver=sqp, nmpc=nm)}
    hexagon = {"rti_batched": lambda: bench.run_hexagon(True, steps=steps),
               "rti_batched_daqp": lambda: bench.run_hexagon(True, steps=steps,
                                                             overrides={"solver.backend": "daqp"}),
               "rti_per_uav": lambda: bench.run_hexagon(False, steps=steps),
               "full_sqp": lambda: bench.run_hexagon(True, steps=steps, overrides={"solver.mode": "sqp"})}
    if have_ipopt:
        single["ipopt"] = lambda: bench_ipopt.run_single(nmpc=nm)
        single["ipopt_primal_ws"] = lambda: bench_ipopt.run_single(nmpc=nm, warm_duals=False)
        hexagon["ipopt"] = lambda: bench_ipopt.run_hexagon(steps=steps)
    else:
        out["notes"].append("CasADi is not installed (`pip install -e .[bench]`): IPOPT rows skipped.")
    with bench.single_steps(quick):
        out["single"] = interleaved(single, reps)
    out["hexagon"] = interleaved(hexagon, hreps)
    out["notes"].append(
        "acados: importable, but no acados OCP is wired in yet." if bench_ipopt.acados_available()
        else "acados: not installed here (`acados_template` is not importable); SQP_RTI rows skipped.")
    for case, ref_key in (("single", "rti"), ("hexagon", "rti_batched")):
        rows = out[case]
        ref_ms = rows[ref_key]["median_ms"]
        conv_key = "ipopt" if "ipopt" in rows else "full_sqp"
        for r in rows.values():
            r["time_ratio_to_ours"] = float(r["median_ms"] / ref_ms)
            r["cost_ratio_to_converged"] = float(r["cost"] / rows[conv_key]["cost"])
        out[case + "_reference"] = {"ours": ref_key, "converged": conv_key}
    return out


# --------------------------------------------------------------------------------------------------
# 2. horizon scaling


def horizon_scaling(horizons=HORIZONS, quick: bool = False, repeats: int = 1) -> dict:
    """Per-step time and closed-loop cost on *single* for N in ``horizons``: RTI, full SQP, IPOPT."""
    rows = []
    sqp = dataclasses.replace(SolverConfig(), mode="sqp")
    with bench.single_steps(quick):
        for N in horizons:
            nm = bench.single_nmpc(horizon=int(N))
            fns = {"rti": lambda nm=nm: bench.run_single(nmpc=nm),
                   "full_sqp": lambda nm=nm: bench.run_single(solver=sqp, nmpc=nm)}
            if bench_ipopt.casadi_available():
                fns["ipopt"] = lambda nm=nm: bench_ipopt.run_single(nmpc=nm)
            runs = interleaved(fns, repeats)
            for solver, r in runs.items():
                rows.append({"horizon": int(N), "solver": solver, "median_ms": r["median_ms"],
                             "p95_ms": r["p95_ms"], "cost": r["cost"], "failed_solves": r["failed_solves"],
                             "median_iterations": r["median_iterations"], "min_dij": r["min_dij"],
                             "min_clearance_m": r["min_clearance_m"]})
    return {"rows": rows}


# --------------------------------------------------------------------------------------------------
# 3. reciprocal_mode first vs all


def reciprocal_modes(config: str = CROSSING, modes=("first", "all"), steps: int | None = None,
                     quick: bool = False) -> dict:
    """The crossing swap under each ``nmpc.reciprocal_mode``: constraints per QP, step time, safety."""
    from repro.sim.simulate import simulate
    from repro.solvers import make_backend

    rows = []
    for mode in modes:
        s = load_scenario(config, overrides={"nmpc.reciprocal_mode": mode})
        k = 60 if quick else steps
        t0 = time.perf_counter()
        res = simulate(s, make_backend, steps=k)
        wall = time.perf_counter() - t0
        t_ms = 1e3 * res.step_time_s.ravel()
        nrec = res.n_reciprocal.ravel()
        rows.append({
            "mode": mode, "steps": int(res.u.shape[0]), "n_agents": s.n_agents,
            "constraints_per_qp_mean": float(nrec.mean()), "constraints_per_qp_max": int(nrec.max()),
            "median_ms": float(np.median(t_ms)), "p95_ms": float(np.percentile(t_ms, 95)),
            "median_iterations": float(np.median(res.iterations)),
            "min_dij": float(metrics.min_pair_distance(res.x[..., :3], s.nmpc.theta).min()),
            "max_slack": float(res.max_slack.max()), "failed_solves": int(res.failed.sum()),
            "fallbacks": int(res.fallback.sum()), "wall_s": wall,
        })
    return {"config": config, "rows": rows}


def with_spread(targets: list[dict], comparison: dict) -> list[dict]:
    """``targets`` with the range of each timing ratio over the interleaved repeats (``spread``: [min, max]).

    The repeats of a case ran interleaved (:func:`interleaved`), so repeat r of one solver and repeat r of
    another shared the machine's state: their ratio is taken per repeat. Cost targets have no spread
    (the closed loops are deterministic).
    """
    def reps(case, key, what="median"):
        r = comparison.get(case, {}).get(key, {})
        return np.asarray(r.get(f"repeat_{what}_ms", []), float)

    out = []
    for t in targets:
        t = dict(t)
        tid = t.get("id", "")
        spread = None
        if tid in ("rti_speedup", "rti_speedup_single"):  # IPOPT's time over ours (evaluate_targets' pairs)
            if tid == "rti_speedup":
                ref = reps("hexagon" if "ipopt" in comparison["hexagon"] else "single", "ipopt")
                mine = reps("hexagon", "rti_batched")
            else:
                ref, mine = reps("single", "ipopt"), reps("single", "rti")
            if ref.size and ref.size == mine.size:
                spread = ref / mine
        elif tid.startswith("sqp_speed_"):
            case = tid.removeprefix("sqp_speed_")
            a, b = reps(case, "full_sqp"), reps(case, "ipopt")
            if a.size and a.size == b.size:
                spread = a / b
        elif tid.startswith("p95_"):
            case, key = tid.removeprefix("p95_").split("_", 1)
            a, b = reps(case, key, "p95"), reps(case, key)
            if a.size and a.size == b.size:
                spread = a / b
        if spread is not None:
            t["spread"] = [float(spread.min()), float(spread.max())]
        out.append(t)
    return out


# --------------------------------------------------------------------------------------------------
# everything


def bench_all(quick: bool = False, figures_dir: str | Path | None = None, repeats: int = 3) -> dict:
    """Run the whole suite; return a JSON-ready dict (plots written to ``figures_dir`` if given)."""
    t0 = time.perf_counter()
    out: dict = {"casadi": bench_ipopt.casadi_available(), "acados": bench_ipopt.acados_available(),
                 "ipopt_options": bench_ipopt.IPOPT_OPTIONS | bench_ipopt.WARM_DUAL_OPTIONS,
                 "quick": bool(quick)}
    if out["casadi"]:
        import casadi

        out["casadi_version"] = casadi.__version__
    out["solver_comparison"] = solver_comparison(quick=quick, repeats=repeats)
    out["targets"] = with_spread(evaluate_targets(out["solver_comparison"]), out["solver_comparison"])
    out["horizon_scaling"] = horizon_scaling(HORIZONS[:2] if quick else HORIZONS, quick=quick)
    out["reciprocal_modes"] = reciprocal_modes(quick=quick)
    out["profile"] = profile_single(quick=quick)
    out["profile_daqp"] = profile_single(quick=quick, solver=dataclasses.replace(SolverConfig(), backend="daqp"))
    if "ipopt" in out["solver_comparison"]["single"]:
        out["ipopt_profile"] = ipopt_profile(out["solver_comparison"]["single"]["ipopt"])
    out["pipeline"] = pipeline_wall_time()
    out["vehicle"] = vehicle_runs()
    if figures_dir is not None:
        from repro.plotting.bench import bench_figures

        out["figures"] = bench_figures(out, figures_dir)
    out["suite_wall_s"] = time.perf_counter() - t0
    return out
