"""The benchmark suite of ``make bench`` beyond the NMPC timing table: solver comparison against
CasADi + IPOPT (and acados when importable), horizon scaling, ``reciprocal_mode`` first vs all,
a profile of where our controller's time goes, the pipeline wall time, plots and the Markdown.

Every number is measured in the run that reports it, side by side; targets are *reported* (met or
missed, by how much), never asserted. Timings on a shared machine are noisy: the cheap *single*
runs are repeated (``repeats``) and the repeat with the median median-time is kept, with all
repeat medians recorded.

Entry points: :func:`bench_all` (everything, a JSON-ready dict) and
:func:`render_markdown_sections` (its BENCHMARKS.md sections). CasADi is optional: without it the
IPOPT rows are skipped with a note. This is an edge module (plots, a file read); the numerical
core does not import it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import time
from pathlib import Path
from unittest import mock

import numpy as np

from repro.benchmarks import ipopt as bench_ipopt
from repro.benchmarks import nmpc as bench
from repro.core import metrics
from repro.io.config import NMPCConfig, SolverConfig, load_scenario

__all__ = [
    "TARGETS",
    "single_nmpc",
    "median_run",
    "interleaved",
    "solver_comparison",
    "horizon_scaling",
    "reciprocal_modes",
    "profile_single",
    "ipopt_profile",
    "pipeline_wall_time",
    "evaluate_targets",
    "plot_all",
    "bench_all",
    "render_markdown_sections",
]

#: the issue's targets (ratios measured in the same run)
TARGETS = {
    "rti_speedup_vs_ipopt": 20.0,  # our batched RTI per-UAV step at least this many times faster than IPOPT
    "sqp_cost_rel": 0.005,  # full SQP's closed-loop cost within 0.5 % of IPOPT's
    "p95_over_median": 3.0,  # p95 <= 3 x median per-step time
}
HORIZONS = (5, 10, 20, 40)
CROSSING = "configs/scenarios/crossing.toml"
HEXAGON = "configs/scenarios/hexagon.toml"
WALL_TIME_FILE = "results/figures_wall_time.json"
VEHICLE_RESULTS = "results/vehicle"
VEHICLE_SWEEP = "results/sweeps/monte_carlo_rotorpy/summary.csv"


single_nmpc = bench.single_nmpc  # the *single* case's NMPC settings, with changes

@contextlib.contextmanager
def _single_steps(quick: bool):
    """Shorter *single* loop for ``quick`` (a smoke test of the benchmark, not a measurement)."""
    if not quick:
        yield
        return
    with mock.patch.dict(bench.SINGLE, {"warmup": 5, "steps": 25}):
        yield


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


def _rel(a: float, b: float) -> float:
    return float(a / b - 1.0)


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
    nm = single_nmpc()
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
    with _single_steps(quick):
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
    with _single_steps(quick):
        for N in horizons:
            nm = single_nmpc(horizon=int(N))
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


# --------------------------------------------------------------------------------------------------
# 4. profile of one single-case run


class _Timed:
    """Proxy timing chosen methods of an object (benchmark instrumentation only)."""

    def __init__(self, inner, categories: dict[str, str], sink):
        self._inner, self._categories, self._sink = inner, categories, sink

    def __getattr__(self, name):
        attr = getattr(self._inner, name)
        cat = self._categories.get(name)
        if cat is None or not callable(attr):
            return attr

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return attr(*args, **kwargs)
            finally:
                self._sink(cat, time.perf_counter() - t0)

        return timed


PROFILE_CATEGORIES = ("linearise", "condense", "osqp_update", "osqp_solve", "daqp_solve", "clarabel",
                      "backend_glue", "controller_other")


def profile_single(quick: bool = False, solver: SolverConfig | None = None,
                   nmpc: NMPCConfig | None = None) -> dict:
    """Where a *single*-case controller step spends its time (perf_counter around each call).

    Categories: ``linearise`` (:func:`repro.core.qp.linearise_coo`), ``condense`` (:func:`repro.core.condense.condense`
    and ``expand``: the condensed path and OSQP's DAQP fallback), ``osqp_update`` (OSQP ``update`` +
    ``warm_start``: new numbers, rescaling, re-factorisation), ``osqp_solve`` (ADMM iterations),
    ``daqp_solve`` (the compiled DAQP call, its set-up included), ``clarabel`` (the interior-point
    fallback), ``backend_glue`` (the rest of the backends' calls: copies, row selection, status and
    active-set mapping) and ``controller_other`` (shift, collision check, local frame, bookkeeping:
    the step's wall time minus the rest). Warm-up steps are excluded. ``solver`` (default
    ``SolverConfig()``, i.e. OSQP) and ``nmpc`` default to the *single* case's settings.
    """
    from types import SimpleNamespace

    from repro.core import rti
    from repro.solvers import daqp_backend, make_backend

    try:
        from repro.solvers import clarabel_backend  # optional (the "clarabel" fallback)
    except ImportError:
        clarabel_backend = None

    steps: list[dict[str, float]] = []
    current: dict[str, float] = {}

    def sink(cat, dt):
        current[cat] = current.get(cat, 0.0) + dt

    def backend_factory(P, A, settings):
        b = make_backend(P, A, settings)
        if hasattr(b, "_prob"):  # OSQP: update/warm_start vs solve are separate calls
            b._prob = _Timed(b._prob, {"update": "osqp_update", "warm_start": "osqp_update",
                                       "update_settings": "osqp_update", "solve": "osqp_solve",
                                       "setup": "osqp_setup"}, sink)
        if getattr(b, "dense_fallback", None) is not None:
            b.dense_fallback = _Timed(b.dense_fallback, {"solve_dense": "backend_total"}, sink)
        return _Timed(b, {"solve": "backend_total", "solve_dense": "backend_total"}, sink)

    class TimedController(rti.RTIController):
        def step(self, inp):
            current.clear()
            t0 = time.perf_counter()
            out = super().step(inp)
            current["step_total"] = time.perf_counter() - t0
            current["iterations"] = float(out.stats.iterations[0])
            current["fallback"] = float(out.stats.fallback[0])
            steps.append(dict(current))
            return out

    def timed(fn, cat):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                sink(cat, time.perf_counter() - t0)
        return wrapper

    daqp_timed = SimpleNamespace(solve=timed(daqp_backend.daqp.solve, "daqp_solve"))
    with _single_steps(quick), mock.patch.object(rti, "linearise_coo", timed(rti.linearise_coo, "linearise")), \
            mock.patch.object(rti, "condense", timed(rti.condense, "condense")), \
            mock.patch.object(rti, "expand", timed(rti.expand, "condense")), \
            mock.patch.object(daqp_backend, "daqp", daqp_timed), \
            (mock.patch.object(clarabel_backend, "solve_qp", timed(clarabel_backend.solve_qp, "clarabel"))
             if clarabel_backend is not None else contextlib.nullcontext()), \
            mock.patch.object(bench, "RTIController", TimedController):
        run = bench.run_single(solver=solver, nmpc=nmpc or single_nmpc(), backend_factory=backend_factory)
        warmup = bench.SINGLE["warmup"]
    rows = steps[warmup:]
    per = {c: np.zeros(len(rows)) for c in PROFILE_CATEGORIES}
    total = np.array([r["step_total"] for r in rows])
    iters = np.array([r["iterations"] for r in rows])
    for k, r in enumerate(rows):
        for c in ("linearise", "condense", "osqp_update", "osqp_solve", "daqp_solve", "clarabel"):
            per[c][k] = r.get(c, 0.0)
        inner = per["osqp_update"][k] + per["osqp_solve"][k] + per["daqp_solve"][k] + per["clarabel"][k]
        per["backend_glue"][k] = max(r.get("backend_total", 0.0) - inner, 0.0)
        per["controller_other"][k] = max(total[k] - r.get("backend_total", 0.0) - per["linearise"][k]
                                         - per["condense"][k], 0.0)
    slow = total >= np.percentile(total, 90)
    osqp_s = per["osqp_solve"]
    it_pos = (iters > 0) & (osqp_s > 0)
    out = {
        "backend": (solver or SolverConfig()).backend,
        "samples": int(len(rows)),
        "median_step_ms": float(1e3 * np.median(total)), "p95_step_ms": float(1e3 * np.percentile(total, 95)),
        "fractions": {c: float(per[c].sum() / total.sum()) for c in PROFILE_CATEGORIES},
        "fractions_slowest_10pct": {c: float(per[c][slow].sum() / total[slow].sum())
                                    for c in PROFILE_CATEGORIES},
        "median_ms": {c: float(1e3 * np.median(per[c])) for c in PROFILE_CATEGORIES},
        "median_iterations": float(np.median(iters)),
        "median_iterations_slowest_10pct": float(np.median(iters[slow])),
        "us_per_osqp_iteration": (float(1e6 * np.median(osqp_s[it_pos] / iters[it_pos]))
                                  if it_pos.any() else None),
        "fallback_steps": int(sum(r["fallback"] for r in rows)),
        "run": {k: run[k] for k in ("median_ms", "p95_ms", "cost")},
    }
    return out


def ipopt_profile(ipopt_row: dict) -> dict:
    """Where an IPOPT step spends its time, from the solver's own statistics in a benchmark row."""
    call = ipopt_row["ipopt_median_ms"] + ipopt_row["casadi_call_overhead_ms"]
    return {"median_ipopt_ms": ipopt_row["ipopt_median_ms"],
            "function_evaluation_fraction": ipopt_row["ipopt_eval_fraction"],
            "casadi_call_overhead_ms": ipopt_row["casadi_call_overhead_ms"],
            "median_call_ms": call, "median_iterations": ipopt_row["ipopt_median_iterations"],
            "ms_per_iteration": ipopt_row["ipopt_median_ms"] / max(ipopt_row["ipopt_median_iterations"], 1.0)}


# --------------------------------------------------------------------------------------------------
# 5. pipeline wall time


def pipeline_wall_time(path: str | Path = WALL_TIME_FILE) -> dict:
    """``make figures`` wall time from ``path`` (``{"wall_time_s": float, ...}``), or "not measured"."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {"measured": False, "note": f"not measured ({path} is missing or unreadable)"}
    wall = data.get("wall_time_s") if isinstance(data, dict) else None
    if not isinstance(wall, int | float):
        return {"measured": False, "note": f"not measured ({path} has no numeric 'wall_time_s')"}
    return {"measured": True, "wall_time_s": float(wall), "source": str(path),
            **{k: v for k, v in data.items() if k != "wall_time_s" and isinstance(v, str | int | float)}}


def vehicle_runs(root: str | Path = VEHICLE_RESULTS, sweep_csv: str | Path = VEHICLE_SWEEP) -> dict:
    """Wall time and safety of the saved third-party-vehicle flights (``make vehicle``) and the RotorPy
    Monte Carlo, read from their run directories (these flights take minutes, so the benchmark reports the
    runs as they were simulated instead of flying them again). Missing runs give a note."""
    root = Path(root)
    runs = []
    for meta_path in sorted(root.glob("*/meta.json")):
        try:
            meta = json.loads(meta_path.read_text())
            summ = meta["summary"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        runs.append({"run": meta_path.parent.name, "plant": summ.get("plant"), "git_revision": meta.get("git_revision"),
                     **{k: summ.get(k) for k in ("wall_time_s", "steps", "n_agents", "min_dij", "min_dim",
                                                 "failed_solves", "input_saturation_fraction")}})
    out: dict = {"runs": runs, "source": str(root)}
    if not runs:
        out["note"] = f"no saved vehicle runs under {root} (run `make vehicle`)"
    sweep_csv = Path(sweep_csv)
    try:
        import pandas as pd

        df = pd.read_csv(sweep_csv)
        out["monte_carlo"] = {"source": str(sweep_csv), "runs": int(len(df)),
                              "wall_time_s_sum": float(df["wall_time_s"].sum()),
                              "wall_time_s_median": float(df["wall_time_s"].median()),
                              "collided": int((df["collisions"] > 0).sum()) if "collisions" in df else None,
                              "unsafe": int((df["verdict"] != "safe").sum()) if "verdict" in df else None,
                              "max_box_violation_m": float(df["box_violation_m"].max())
                              if "box_violation_m" in df else None}
    except (OSError, ValueError, KeyError):
        out["monte_carlo"] = {"note": f"not run ({sweep_csv} is missing or unreadable)"}
    return out


# --------------------------------------------------------------------------------------------------
# targets


def evaluate_targets(comparison: dict) -> list[dict]:
    """The issue's targets against the solver comparison: value, target, met, and by how much."""
    out = []
    s, hx = comparison["single"], comparison["hexagon"]
    ip_hex = hx.get("ipopt")
    ip_single = s.get("ipopt")
    if ip_hex or ip_single:
        ipopt_ms = (ip_hex or ip_single)["median_ms"]
        where = "hexagon" if ip_hex else "single"
        x = ipopt_ms / hx["rti_batched"]["median_ms"]
        goal = TARGETS["rti_speedup_vs_ipopt"]
        out.append({"id": "rti_speedup", "what": f"batched RTI per-UAV step vs IPOPT per UAV ({where})",
                    "value": x, "target": f">= {goal:.0f}x", "met": bool(x >= goal),
                    "by": f"{x:.1f}x measured, "
                          + (f"{goal / x:.1f}x short" if x < goal else f"{x / goal:.1f}x margin")})
        if ip_single:
            x1 = ip_single["median_ms"] / s["rti"]["median_ms"]
            out.append({"id": "rti_speedup_single", "what": "per-UAV RTI vs IPOPT on single (B = 1)",
                        "value": x1, "target": f">= {goal:.0f}x (same target, one UAV)",
                        "met": bool(x1 >= goal),
                        "by": f"{x1:.1f}x measured"})
            for case, rows, key in (("single", s, "rti"), ("hexagon", hx, "rti_batched")):
                if "ipopt" in rows:
                    d = _rel(rows[key]["cost"], rows["ipopt"]["cost"])
                    out.append({"id": f"rti_cost_{case}", "what": f"RTI closed-loop cost vs IPOPT ({case})",
                                "value": d, "target": "reported (exact RTI ~ +5.6 % on single)", "met": None,
                                "by": f"{100 * d:+.2f} %"})
            for case, rows in (("single", s), ("hexagon", hx)):
                if "ipopt" in rows:
                    d = _rel(rows["full_sqp"]["cost"], rows["ipopt"]["cost"])
                    out.append({"id": f"sqp_cost_{case}",
                                "what": f"full SQP closed-loop cost vs IPOPT ({case})", "value": d,
                                "target": f"within {100 * TARGETS['sqp_cost_rel']:.1f} %",
                                "met": bool(abs(d) <= TARGETS["sqp_cost_rel"]), "by": f"{100 * d:+.3f} %"})
                    r = rows["full_sqp"]["median_ms"] / rows["ipopt"]["median_ms"]
                    out.append({"id": f"sqp_speed_{case}", "what": f"full SQP median step vs IPOPT ({case})",
                                "value": r, "target": "faster than IPOPT (< 1)", "met": bool(r < 1.0),
                                "by": f"{r:.2f}x IPOPT's time" + ("" if r < 1 else f" ({r:.1f}x slower)")})
    for case, rows in (("single", s), ("hexagon", hx)):
        for key, r in rows.items():
            if key.startswith("ipopt"):
                continue
            ratio = r["p95_ms"] / r["median_ms"]
            out.append({"id": f"p95_{case}_{key}", "what": f"p95 / median, {case} {key}", "value": ratio,
                        "target": f"<= {TARGETS['p95_over_median']:.0f}",
                        "met": bool(ratio <= TARGETS["p95_over_median"]),
                        "by": f"{ratio:.1f}" + ("" if ratio <= TARGETS["p95_over_median"]
                                                 else f" ({ratio / TARGETS['p95_over_median']:.1f}x over)")})
    return out


# --------------------------------------------------------------------------------------------------
# plots


def plot_all(result: dict, out_dir: str | Path) -> list[str]:
    """Solver comparison bars (log), horizon scaling lines, first vs all bars; PNG (and PDF) files."""
    import matplotlib.pyplot as plt  # noqa: I001  (after style: Agg backend)

    from repro.plotting import style

    paths: list[Path] = []
    comp = result.get("solver_comparison")
    if comp:
        fig, axes = style.new_figure(style.DOUBLE_COLUMN_IN, 2.4, ncols=2)
        for ax, case in zip(axes, ("single", "hexagon"), strict=True):
            rows = comp[case]
            names = list(rows)
            x = np.arange(len(names))
            med = [rows[n]["median_ms"] for n in names]
            p95 = [rows[n]["p95_ms"] for n in names]
            ax.bar(x - 0.2, med, 0.4, label="median")
            ax.bar(x + 0.2, p95, 0.4, label="p95")
            ax.set_yscale("log")
            ax.set_xticks(x, [n.replace("_", "\n") for n in names])
            ax.set(title=f"{case}", ylabel="per-UAV step [ms]")
            ax.legend()
        paths += style.save(fig, out_dir, "bench_solver_comparison")
        plt.close(fig)
    hs = result.get("horizon_scaling")
    if hs and hs["rows"]:
        from matplotlib.ticker import NullLocator

        fig, axes = style.new_figure(style.DOUBLE_COLUMN_IN, 2.4, ncols=2)
        solvers = list(dict.fromkeys(r["solver"] for r in hs["rows"]))
        conv_solver = "ipopt" if "ipopt" in solvers else "full_sqp"
        conv = {r["horizon"]: r["cost"] for r in hs["rows"] if r["solver"] == conv_solver}
        for solver in solvers:
            rr = [r for r in hs["rows"] if r["solver"] == solver]
            n = [r["horizon"] for r in rr]
            axes[0].plot(n, [r["median_ms"] for r in rr], marker="o", label=solver)
            axes[1].plot(n, [r["cost"] / conv[r["horizon"]] for r in rr], marker="o", label=solver)
        axes[0].set(yscale="log", ylabel="median step [ms]", title="time per step")
        axes[1].set(ylabel=f"closed-loop cost / {conv_solver}'s", title="closed-loop cost")
        horizons = sorted({r["horizon"] for r in hs["rows"]})
        for ax in axes:
            ax.set_xscale("log")
            ax.xaxis.set_minor_locator(NullLocator())
            ax.set_xticks(horizons, [str(h) for h in horizons])
            ax.set_xlabel("horizon N")
            ax.legend()
        paths += style.save(fig, out_dir, "bench_horizon_scaling")
        plt.close(fig)
    rm = result.get("reciprocal_modes")
    if rm and rm["rows"]:
        fig, axes = style.new_figure(style.DOUBLE_COLUMN_IN, 2.2, ncols=3)
        modes = [r["mode"] for r in rm["rows"]]
        for ax, key, label in zip(axes, ("constraints_per_qp_mean", "median_ms", "min_dij"),
                                  ("reciprocal constraints per QP (mean)", "median step [ms]", "min d_ij"),
                                  strict=True):
            ax.bar(modes, [r[key] for r in rm["rows"]], color=["C0", "C1", "C2"][: len(modes)])
            ax.set(title=label)
        axes[2].axhline(1.0, ls="--", color="k", lw=0.8)
        paths += style.save(fig, out_dir, "bench_reciprocal_modes")
        plt.close(fig)
    return [str(p) for p in paths if p.suffix == ".png"]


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
    out["targets"] = evaluate_targets(out["solver_comparison"])
    out["horizon_scaling"] = horizon_scaling(HORIZONS[:2] if quick else HORIZONS, quick=quick)
    out["reciprocal_modes"] = reciprocal_modes(quick=quick)
    out["profile"] = profile_single(quick=quick)
    out["profile_daqp"] = profile_single(quick=quick, solver=dataclasses.replace(SolverConfig(), backend="daqp"))
    if "ipopt" in out["solver_comparison"]["single"]:
        out["ipopt_profile"] = ipopt_profile(out["solver_comparison"]["single"]["ipopt"])
    out["pipeline"] = pipeline_wall_time()
    out["vehicle"] = vehicle_runs()
    if figures_dir is not None:
        out["figures"] = plot_all(out, figures_dir)
    out["suite_wall_s"] = time.perf_counter() - t0
    return out


# --------------------------------------------------------------------------------------------------
# Markdown


def _f(v, nd=3):
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{nd}g}" if abs(v) >= 1e4 or (v != 0 and abs(v) < 1e-3) else f"{v:.{nd}f}"
    return str(v)


def _repeats(key: str, row: dict) -> str:
    return f"{_LABELS.get(key, key)} " + ", ".join(f"{v:.3f}" for v in row.get("repeat_median_ms", ()))


_LABELS = {"rti": "ours RTI (per UAV, OSQP)", "rti_daqp": "ours RTI (per UAV, condensed DAQP)",
           "rti_batched": "ours RTI batched (OSQP)", "rti_batched_daqp": "ours RTI batched (condensed DAQP)",
           "rti_per_uav": "ours RTI per UAV (OSQP)",
           "full_sqp": "ours full SQP", "ipopt": "CasADi + IPOPT (x and duals warm)",
           "ipopt_primal_ws": "CasADi + IPOPT (x warm only)"}


def render_markdown_sections(result: dict) -> str:
    """BENCHMARKS.md sections of :func:`bench_all`'s result (to append after the NMPC table)."""
    L: list[str] = []
    comp = result.get("solver_comparison")
    if comp:
        opts = ", ".join(f"`{k} {v}`" for k, v in result.get("ipopt_options", {}).items()
                         if k not in ("print_level", "sb"))
        conv = ("IPOPT's (the converged optimum of the same NLP)" if "ipopt" in comp["single"]
                else "our full SQP's (IPOPT not run here)")
        L += ["## Solver comparison: ours against CasADi + IPOPT on the identical NLP", "",
              "Same model (Euler, eq. 1-2), cost (eq. 18 + L1/L2 slack penalties), soft constraints at the "
              "same stages, horizon and closed loop (`repro/benchmarks/ipopt.py` states the NLP). IPOPT solves "
              f"each step's NLP to convergence (exact Hessian, MUMPS, {opts}), warm started from the shifted "
              "previous solution. Times are whole controller steps per UAV (IPOPT: including the CasADi "
              "call); `x ours` = median time / our RTI's (batched on hexagon); `cost / conv.` = closed-loop "
              f"cost / {conv}.", ""]
        for note in comp.get("notes", []):
            L.append(f"- {note}")
        L += ["", "| case | solver | median ms | p95 ms | p95/med | x ours | iterations (median) | cost | "
              "cost / conv. | failed | max slack | min clearance m | min d_ij |", "|" + "---|" * 13]
        for case in ("single", "hexagon"):
            for key, r in comp[case].items():
                L.append(f"| {case} | {_LABELS.get(key, key)} | {_f(r['median_ms'])} | {_f(r['p95_ms'])} | "
                         f"{_f(r['p95_ms'] / r['median_ms'], 2)} | {_f(r['time_ratio_to_ours'], 2)} | "
                         f"{_f(r['median_iterations'], 1)} | {_f(r['cost'], 6)} | "
                         f"{_f(r['cost_ratio_to_converged'], 5)} | {r['failed_solves']} | "
                         f"{_f(r['max_slack'], 3)} | "
                         f"{_f(r['min_clearance_m'], 3)} | {_f(r['min_dij'], 4)} |")
        L += ["", "Iterations: OSQP iterations (RTI), OSQP iterations summed over SQP iterations (full SQP), "
              "IPOPT iterations (IPOPT). Repeat medians (ms), interleaved runs: "
              + "; ".join(f"{case} " + _repeats(k, r) for case in ("single", "hexagon")
                          for k, r in comp[case].items()) + ".", ""]
    tg = result.get("targets")
    if tg:
        L += ["### Targets (ratios from this run)", "", "| target | measured | goal | met |",
              "|---|---|---|---|"]
        for t in tg:
            met = "–" if t["met"] is None else ("yes" if t["met"] else "**no**")
            L.append(f"| {t['what']} | {t['by']} | {t['target']} | {met} |")
        L.append("")
    profiles = [p for p in (result.get("profile"), result.get("profile_daqp")) if p]
    for prof in profiles:
        fr, frs, med = prof["fractions"], prof["fractions_slowest_10pct"], prof["median_ms"]
        be = prof.get("backend", "osqp")
        L += [f"### Where our time goes (profile of one *single* RTI run, backend {be})", "",
              f"{prof['samples']} measured steps, median {prof['median_step_ms']:.3f} ms, p95 "
              f"{prof['p95_step_ms']:.3f} ms (timers add a little to both).", "",
              "| part | share of all time | share in the slowest 10 % of steps | median ms per step |",
              "|---|---|---|---|"]
        for c in PROFILE_CATEGORIES:
            if c in fr:
                L.append(f"| {c} | {100 * fr[c]:.1f} % | {100 * frs[c]:.1f} % | {med[c]:.3f} |")
        us = prof.get("us_per_osqp_iteration")
        L += ["", f"Solver iterations: median {prof['median_iterations']:.0f} per step, "
              f"{prof['median_iterations_slowest_10pct']:.0f} in the slowest 10 % of steps"
              + (f"; {_f(us, 2)} µs per OSQP iteration" if us else "")
              + f"; {prof['fallback_steps']} steps went to the fallback.", ""]
    ip = result.get("ipopt_profile")
    if ip:
        L += [f"IPOPT for comparison: median {ip['median_iterations']:.0f} iterations, "
              f"{ip['ms_per_iteration']:.3f} ms per iteration, "
              f"{100 * ip['function_evaluation_fraction']:.0f} % of IPOPT's time in CasADi function "
              f"evaluations, {ip['casadi_call_overhead_ms']:.3f} ms CasADi call overhead per step.", ""]
    hs = result.get("horizon_scaling")
    if hs and hs["rows"]:
        L += ["## Horizon scaling (*single*)", "",
              "| N | solver | median ms | p95 ms | cost | cost / IPOPT | failed |",
              "|---|---|---|---|---|---|---|"]
        conv = {r["horizon"]: r["cost"] for r in hs["rows"] if r["solver"] == "ipopt"}
        for r in hs["rows"]:
            c = conv.get(r["horizon"])
            L.append(f"| {r['horizon']} | {_LABELS.get(r['solver'], r['solver'])} | {_f(r['median_ms'])} | "
                     f"{_f(r['p95_ms'])} | {_f(r['cost'], 6)} | {_f(r['cost'] / c if c else None, 5)} | "
                     f"{r['failed_solves']} |")
        L.append("")
    rm = result.get("reciprocal_modes")
    if rm and rm["rows"]:
        L += [f"## Constraint handling: `reciprocal_mode` (`{rm['config']}`)", "",
              "\"first\": the paper's first flagged stage per neighbour; \"all\": every flagged stage.", "",
              "| mode | steps x UAVs | reciprocal constraints per QP (mean / max) | median ms | p95 ms | "
              "OSQP it (median) | min d_ij | max slack | failed | fallbacks |", "|" + "---|" * 10]
        for r in rm["rows"]:
            L.append(f"| {r['mode']} | {r['steps']} x {r['n_agents']} | {r['constraints_per_qp_mean']:.2f} / "
                     f"{r['constraints_per_qp_max']} | {_f(r['median_ms'])} | {_f(r['p95_ms'])} | "
                     f"{_f(r['median_iterations'], 0)} | {_f(r['min_dij'], 4)} | {_f(r['max_slack'], 3)} | "
                     f"{r['failed_solves']} | {r['fallbacks']} |")
        L.append("")
    pl = result.get("pipeline")
    if pl:
        L += ["## Whole pipeline (`make figures`)", "",
              f"Wall time: {pl['wall_time_s']:.1f} s (from `{pl['source']}`)." if pl.get("measured")
              else f"Wall time: {pl['note']}.", ""]
    veh = result.get("vehicle")
    if veh:
        L += ["## Third-party vehicle flights (`make vehicle`, RotorPy Crazyflie)", "",
              f"Read from the saved runs under `{veh['source']}` (each flight simulated once by `make vehicle`; "
              "RotorPy integrates at its native 0.01 s step, so these take minutes, not seconds).", ""]
        if veh.get("runs"):
            L += ["| run | UAVs | control steps | wall s | min d_ij | min d_im m | failed QPs | attitude commands at limit |",
                  "|---|---|---|---|---|---|---|---|"]
            for r in veh["runs"]:
                sat = r["input_saturation_fraction"]
                L.append(f"| {r['run']} | {r['n_agents']} | {r['steps']} | {_f(r['wall_time_s'], 1)} | "
                         f"{_f(r['min_dij'], 3)} | {_f(r['min_dim'], 4)} | {r['failed_solves']} | "
                         f"{_f(None if sat is None else 100 * sat, 2)} % |")
        else:
            L += [f"Note: {veh['note']}."]
        mc = veh.get("monte_carlo", {})
        L += [""]
        if "runs" in mc:
            L += [f"RotorPy Monte Carlo (`{mc['source']}`): {mc['runs']} flights, {mc['wall_time_s_sum']:.0f} s of "
                  f"run wall time in all (median {mc['wall_time_s_median']:.0f} s per flight, two workers); "
                  f"{mc['collided']} with a collision, {mc['unsafe']} with an UNSAFE verdict (largest box "
                  f"violation {_f(mc['max_box_violation_m'], 3)} m).", ""]
        else:
            L += [f"RotorPy Monte Carlo: {mc.get('note')}.", ""]
    figs = result.get("figures")
    if figs:
        L += ["Figures: " + ", ".join(f"`{f}`" for f in figs), ""]
    return "\n".join(L) + "\n"
