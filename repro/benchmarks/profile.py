"""Where a controller step spends its time: perf_counter around each call of one *single*-case run, and IPOPT's own
statistics for comparison (``make bench``'s profile sections). Benchmark instrumentation only."""

from __future__ import annotations

import contextlib
import time
from unittest import mock

import numpy as np

from repro.benchmarks import nmpc as bench
from repro.core.scenario import NMPCConfig, SolverConfig

__all__ = ["PROFILE_CATEGORIES", "profile_single", "ipopt_profile"]


class _Timed:
    """Proxy timing chosen methods of an object (benchmark instrumentation only)."""

    def __init__(self, inner, categories: dict, sink):
        self._inner, self._categories, self._sink = inner, categories, sink

    def __getattr__(self, name):
        attr = getattr(self._inner, name)
        cat = self._categories.get(name)
        if isinstance(cat, dict):  # time the methods of that attribute's object in turn
            return _Timed(attr, cat, self._sink)
        if cat is None or not callable(attr):
            return attr

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return attr(*args, **kwargs)
            finally:
                self._sink(cat, time.perf_counter() - t0)

        return timed


PROFILE_CATEGORIES = ("linearise", "condense", "osqp_update", "osqp_solve", "daqp_solve", "daqp_compiled",
                      "clarabel", "backend_glue", "controller_other")


def profile_single(quick: bool = False, solver: SolverConfig | None = None,
                   nmpc: NMPCConfig | None = None) -> dict:
    """Where a *single*-case controller step spends its time (perf_counter around each call).

    Categories: ``linearise`` (:func:`repro.core.qp.linearise_coo`), ``condense`` (:func:`repro.core.condense.condense`
    and ``expand``: the condensed path and OSQP's DAQP fallback), ``osqp_update`` (OSQP ``update`` +
    ``warm_start``: new numbers, rescaling, re-factorisation), ``osqp_solve`` (ADMM iterations),
    ``daqp_solve`` (the ``daqp.solve`` wrapper's calls, DAQP's set-up included), ``daqp_compiled`` (the DAQP
    backend's one compiled call from the sparse QPs to their solutions, where DAQP's C routine is called from
    compiled code: condensing, screening, DAQP and expanding together, :mod:`repro.solvers.daqp_native`), ``clarabel`` (the interior-point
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
            # (the backend calls the wrapper's extension solver object ``_solver`` directly once set up)
            ext = {"update_data_vec": "osqp_update", "update_data_mat": "osqp_update", "solve": "osqp_solve"}
            b._prob = _Timed(b._prob, {"update": "osqp_update", "warm_start": "osqp_update",
                                       "update_settings": "osqp_update", "solve": "osqp_solve",
                                       "setup": "osqp_setup", "_solver": ext}, sink)
        if getattr(b, "dense_fallback", None) is not None:
            b.dense_fallback = _Timed(b.dense_fallback, {"solve_dense_arrays": "backend_total"}, sink)
        return _Timed(b, {"solve": "backend_total", "solve_dense_arrays": "backend_total",
                          "condense_and_solve": "daqp_compiled"}, sink)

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
    bench.warm_kernels()  # before the instrumentation: its closed loops are not part of the profile
    with bench.single_steps(quick), mock.patch.object(rti, "linearise_coo", timed(rti.linearise_coo, "linearise")), \
            mock.patch.object(rti, "condense", timed(rti.condense, "condense")), \
            mock.patch.object(rti, "expand", timed(rti.expand, "condense")), \
            mock.patch.object(daqp_backend, "daqp", daqp_timed), \
            (mock.patch.object(clarabel_backend, "solve_qp", timed(clarabel_backend.solve_qp, "clarabel"))
             if clarabel_backend is not None else contextlib.nullcontext()), \
            mock.patch.object(bench, "RTIController", TimedController):
        run = bench.run_single(solver=solver, nmpc=nmpc or bench.single_nmpc(), backend_factory=backend_factory)
        warmup = bench.SINGLE["warmup"]
    rows = steps[warmup:]
    per = {c: np.zeros(len(rows)) for c in PROFILE_CATEGORIES}
    total = np.array([r["step_total"] for r in rows])
    iters = np.array([r["iterations"] for r in rows])
    for k, r in enumerate(rows):
        for c in ("linearise", "condense", "osqp_update", "osqp_solve", "daqp_solve", "daqp_compiled", "clarabel"):
            per[c][k] = r.get(c, 0.0)
        inner = per["osqp_update"][k] + per["osqp_solve"][k] + per["daqp_solve"][k] + per["clarabel"][k]
        per["backend_glue"][k] = max(r.get("backend_total", 0.0) - inner, 0.0)
        per["controller_other"][k] = max(total[k] - r.get("backend_total", 0.0) - per["linearise"][k]
                                         - per["condense"][k] - per["daqp_compiled"][k], 0.0)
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
