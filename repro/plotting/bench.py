"""Benchmark figures, drawn from the benchmarks' saved numbers (``benchmarks.json``): never measuring anything.

- :func:`bench_figures`: the suite's solver comparison, horizon scaling and reciprocal-mode plots (one function
  per figure, each returning its figure);
- :func:`scale_figure`: the swarm-size benchmark.

Edge module: imports matplotlib (through :mod:`repro.plotting.style`, which forces Agg).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.ticker import NullLocator

from repro.plotting import style

__all__ = ["solver_comparison_figure", "horizon_scaling_figure", "reciprocal_modes_figure", "bench_figures",
           "scale_figure"]


def solver_comparison_figure(comp: dict):
    """Median and p95 per-UAV step [ms] of every solver on *single* and *hexagon* (bars, log axis); the figure."""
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
    return fig


def horizon_scaling_figure(rows: list[dict]):
    """Median step [ms] and closed-loop cost (relative to IPOPT's, else full SQP's) against the horizon N."""
    fig, axes = style.new_figure(style.DOUBLE_COLUMN_IN, 2.4, ncols=2)
    solvers = list(dict.fromkeys(r["solver"] for r in rows))
    conv_solver = "ipopt" if "ipopt" in solvers else "full_sqp"
    conv = {r["horizon"]: r["cost"] for r in rows if r["solver"] == conv_solver}
    for solver in solvers:
        rr = [r for r in rows if r["solver"] == solver]
        n = [r["horizon"] for r in rr]
        axes[0].plot(n, [r["median_ms"] for r in rr], marker="o", label=solver)
        axes[1].plot(n, [r["cost"] / conv[r["horizon"]] for r in rr], marker="o", label=solver)
    axes[0].set(yscale="log", ylabel="median step [ms]", title="time per step")
    axes[1].set(ylabel=f"closed-loop cost / {conv_solver}'s", title="closed-loop cost")
    horizons = sorted({r["horizon"] for r in rows})
    for ax in axes:
        ax.set_xscale("log")
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xticks(horizons, [str(h) for h in horizons])
        ax.set_xlabel("horizon N")
        ax.legend()
    return fig


def reciprocal_modes_figure(rows: list[dict]):
    """Reciprocal constraints per QP, median step [ms] and min d_ij (threshold 1) of each ``reciprocal_mode``."""
    fig, axes = style.new_figure(style.DOUBLE_COLUMN_IN, 2.2, ncols=3)
    modes = [r["mode"] for r in rows]
    for ax, key, label in zip(axes, ("constraints_per_qp_mean", "median_ms", "min_dij"),
                              ("reciprocal constraints per QP (mean)", "median step [ms]", "min d_ij"),
                              strict=True):
        ax.bar(modes, [r[key] for r in rows], color=["C0", "C1", "C2"][: len(modes)])
        ax.set(title=label)
    axes[2].axhline(1.0, ls="--", color="k", lw=0.8)
    return fig


def bench_figures(result: dict, out_dir: str | Path) -> list[str]:
    """The benchmark suite's figures from its saved numbers (:func:`repro.benchmarks.suite.bench_all`).

    ``bench_solver_comparison`` (:func:`solver_comparison_figure`), ``bench_horizon_scaling``
    (:func:`horizon_scaling_figure`) and ``bench_reciprocal_modes`` (:func:`reciprocal_modes_figure`), each as
    PDF and PNG; a section missing from ``result`` is skipped. Returns the PNG paths as text (what
    BENCHMARKS.md lists).
    """
    paths: list[Path] = []
    if comp := result.get("solver_comparison"):
        paths += style.save(solver_comparison_figure(comp), out_dir, "bench_solver_comparison", close=True)
    if (hs := result.get("horizon_scaling")) and hs["rows"]:
        paths += style.save(horizon_scaling_figure(hs["rows"]), out_dir, "bench_horizon_scaling", close=True)
    if (rm := result.get("reciprocal_modes")) and rm["rows"]:
        paths += style.save(reciprocal_modes_figure(rm["rows"]), out_dir, "bench_reciprocal_modes", close=True)
    return [str(p) for p in paths if p.suffix == ".png"]


def scale_figure(result: dict, out_dir: str | Path, *, target_ms: float) -> list[Path]:
    """``bench_scale.pdf/png`` from the swarm-size benchmark's numbers (``repro.experiments.scale``).

    Left: ms per control step (median, p95, NMPC only) against n, with the target ``target_ms`` [ms] and real
    time (50 ms); right: ms per UAV. Returns the paths written.
    """
    rows = result["rows"]
    n = np.array([r["n"] for r in rows])
    fig, (a1, a2) = style.new_figure(style.DOUBLE_COLUMN_IN, 2.3, ncols=2)
    a1.plot(n, [r["median_ms_per_step"] for r in rows], "o-", label="median, whole closed-loop step")
    a1.plot(n, [r["p95_ms_per_step"] for r in rows], "s--", label="p95")
    a1.plot(n, [r["median_nmpc_ms_per_step"] for r in rows], "^:", label="median, NMPC only")
    a1.axhline(target_ms, color="#c0392b", lw=0.8, ls="--",
               label=f"target {target_ms:.1f} ms ({50.0 / target_ms:.0f}x real time)")
    a1.axhline(50.0, color="0.3", lw=0.8, ls=":", label="real time (h = 50 ms)")
    if "linear_fit_ms" in result:
        fit = result["linear_fit_ms"]
        nn = np.linspace(0, n.max(), 50)
        a1.plot(nn, fit["intercept"] + fit["per_uav"] * nn, color="0.6", lw=0.6,
                label=f"linear fit {fit['per_uav']:.3f} ms/UAV")
    a1.set(xlabel="UAVs n", ylabel="ms per control step")
    a1.legend(fontsize=5.5)
    a2.plot(n, [r["median_ms_per_uav"] for r in rows], "o-")
    a2.set(xlabel="UAVs n", ylabel="ms per UAV (median step / n)", ylim=(0, None))
    if "loglog_slope" in result:
        a2.set_title(f"log-log slope of step time vs n: {result['loglog_slope']:.2f} (1 = linear)",
                     fontsize=7)
    fig.tight_layout()
    return style.save(fig, out_dir, "bench_scale", close=True)


def swarm_figure(result: dict, out_dir: str | Path, *, target_ms: float = 50.0) -> list[Path]:
    """``bench_swarm.pdf/png`` from the large-swarm rows (:func:`repro.benchmarks.swarm.swarm_benchmark`).

    Left: median ms per control step (whole step, and NMPC only) against n for one process and for the
    parallel run, with the real-time line ``target_ms``; right: ms per UAV. Returns the paths written.
    """
    fig, (a1, a2) = style.new_figure(style.DOUBLE_COLUMN_IN, 2.3, ncols=2)
    for key, label, mk in (("one", "1 process", "o"), ("parallel", f"{result['workers']} processes", "s")):
        rows = result[key]["rows"]
        n = np.array([r["n"] for r in rows])
        line, = a1.plot(n, [r["median_ms_per_step"] for r in rows], mk + "-", label=f"{label}, whole step")
        a1.plot(n, [r["median_nmpc_ms_per_step"] for r in rows], mk + ":", color=line.get_color(),
                label=f"{label}, NMPC only")
        slope = result[key].get("loglog_slope")
        a2.plot(n, [r["median_ms_per_uav"] for r in rows], mk + "-", color=line.get_color(),
                label=label + (f" (log-log slope {slope:.2f})" if slope is not None else ""))
    a1.axhline(target_ms, color="#c0392b", lw=0.8, ls="--", label=f"real time ({target_ms:.0f} ms per step)")
    a1.set(xlabel="UAVs n", ylabel="median ms per control step", ylim=(0, None))
    a1.legend(fontsize=5.5)
    a2.set(xlabel="UAVs n", ylabel="ms per UAV (median step / n)", ylim=(0, None))
    a2.legend(fontsize=5.5)
    fig.tight_layout()
    return style.save(fig, out_dir, "bench_swarm", close=True)
