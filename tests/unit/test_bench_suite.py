"""Smoke and logic tests of repro.benchmarks.suite on tiny inputs (no full benchmark run)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from repro.benchmarks import profile, recorded, report, targets
from repro.benchmarks import suite as bench_suite
from repro.core.scenario import SolverConfig


def _row(median, p95, cost, **extra):
    return {"median_ms": median, "p95_ms": p95, "max_ms": p95, "cost": cost, "failed_solves": 0,
            "max_slack": 0.0, "min_clearance_m": 0.1, "min_dij": 1.2, "median_iterations": 10.0,
            "time_ratio_to_ours": 1.0, "cost_ratio_to_converged": 1.0, **extra}


def _comparison():
    """Synthetic solver comparison with known ratios: batched RTI 30x faster than IPOPT on hexagon,
    SQP +0.1 % (single) and +1 % (hexagon) in cost, one p95/median of 4."""
    return {
        "single": {"rti": _row(0.2, 0.5, 105.6), "full_sqp": _row(2.0, 4.0, 100.1),
                   "ipopt": _row(3.0, 5.0, 100.0)},
        "hexagon": {"rti_batched": _row(0.1, 0.4, 52.0), "full_sqp": _row(1.0, 2.0, 50.5),
                    "ipopt": _row(3.0, 6.0, 50.0)},
        "notes": ["acados: not installed here"],
    }


def test_median_run_keeps_the_median_repeat():
    medians = iter([3.0, 1.0, 2.0])

    def run():
        m = next(medians)
        return {"median_ms": m, "p95_ms": {3.0: 6.0, 1.0: 4.0, 2.0: 9.0}[m], "tag": m}

    out = bench_suite.median_run(run, 3)
    assert out["tag"] == 2.0
    assert out["p95_ms"] == 6.0  # median of the repeats' p95, not the kept run's own
    assert out["repeat_median_ms"] == [3.0, 1.0, 2.0]
    assert out["repeat_p95_ms"] == [6.0, 4.0, 9.0]


def test_interleaved_alternates_the_solvers():
    calls = []

    def make(key, medians):
        it = iter(medians)

        def run():
            calls.append(key)
            m = next(it)
            return {"median_ms": m, "p95_ms": m}

        return run

    out = bench_suite.interleaved({"a": make("a", [5.0, 1.0, 3.0]), "b": make("b", [2.0, 2.5, 9.0])}, 3)
    assert calls == ["a", "b"] * 3
    assert out["a"]["median_ms"] == 3.0 and out["b"]["median_ms"] == 2.5


def test_targets_report_met_and_missed_with_margins():
    t = {r["id"]: r for r in targets.evaluate_targets(_comparison())}
    assert t["rti_speedup"]["met"] is True
    assert t["rti_speedup"]["value"] == pytest.approx(30.0)  # 3.0 / 0.1
    assert t["rti_speedup_single"]["met"] is False  # 3.0 / 0.2 = 15 < 20
    assert t["sqp_cost_single"]["met"] is True and t["sqp_cost_single"]["value"] == pytest.approx(0.001)
    assert t["sqp_cost_hexagon"]["met"] is False  # +1 % > 0.5 %
    assert t["sqp_speed_single"]["met"] is True  # 2.0 < 3.0 ms
    assert t["rti_cost_single"]["met"] is None and t["rti_cost_single"]["by"] == "+5.60 %"
    assert t["p95_hexagon_rti_batched"]["met"] is False and "1.3x over" in t["p95_hexagon_rti_batched"]["by"]
    assert t["p95_single_rti"]["met"] is True  # 2.5
    assert not any(k.startswith("p95_") and "ipopt" in k for k in t)  # targets are about our paths


def test_pipeline_wall_time_reads_the_file_or_says_not_measured(tmp_path):
    missing = recorded.pipeline_wall_time(tmp_path / "none.json")
    assert missing["measured"] is False and "not measured" in missing["note"]
    f = tmp_path / "w.json"
    f.write_text(json.dumps({"wall_time_s": 123.4, "command": "make figures"}))
    got = recorded.pipeline_wall_time(f)
    assert got["measured"] and got["wall_time_s"] == 123.4 and got["command"] == "make figures"
    f.write_text(json.dumps({"wall_time_s": "soon"}))
    assert recorded.pipeline_wall_time(f)["measured"] is False


def _result():
    return {
        "ipopt_options": {"tol": 1e-8},
        "solver_comparison": _comparison(),
        "targets": targets.evaluate_targets(_comparison()),
        "horizon_scaling": {"rows": [
            {"horizon": n, "solver": s, "median_ms": t * n, "p95_ms": 2 * t * n, "cost": c,
             "failed_solves": 0}
            for n in (5, 10) for s, t, c in (("rti", 0.02, 106.0), ("ipopt", 0.3, 100.0))]},
        "reciprocal_modes": {"config": "crossing.toml", "rows": [
            {"mode": m, "steps": 10, "n_agents": 6, "constraints_per_qp_mean": k,
             "constraints_per_qp_max": 2 * int(k),
             "median_ms": 0.3, "p95_ms": 0.6, "median_iterations": 20.0, "min_dij": d, "max_slack": 0.0,
             "failed_solves": 0, "fallbacks": 0} for m, k, d in (("first", 1.0, 0.4), ("all", 3.0, 1.05))]},
        "pipeline": {"measured": False, "note": "not measured (x)"},
    }


def test_markdown_sections_render_every_table():
    md = report.render_markdown_sections(_result())
    for heading in ("## Solver comparison", "### Targets", "## Horizon scaling", "## Constraint handling",
                    "## Whole pipeline"):
        assert heading in md
    assert "30.0x measured" in md and "**no**" in md
    assert "not measured (x)" in md
    assert "| all | 10 x 6 | 3.00 / 6 |" in md


def test_plots_are_written(tmp_path):
    from repro.plotting.bench import bench_figures

    paths = bench_figures(_result(), tmp_path)
    names = sorted(p.rsplit("/", 1)[-1] for p in paths)
    assert names == ["bench_horizon_scaling.png", "bench_reciprocal_modes.png", "bench_solver_comparison.png"]
    assert all((tmp_path / n).stat().st_size > 0 for n in names)


@pytest.mark.parametrize("backend, solve", [("osqp", "osqp_solve"), ("daqp", "daqp_solve")])
def test_profile_partitions_the_step_time(backend, solve):
    from repro.solvers import daqp_native

    native = backend == "daqp" and daqp_native.AVAILABLE  # condensing and DAQP in one compiled call
    solve = "daqp_compiled" if native else solve
    prof = profile.profile_single(quick=True, solver=SolverConfig(backend=backend))
    assert prof["samples"] == 25 and prof["backend"] == backend
    # controller_other is the step time minus the timed parts, so the shares add up to 1 unless a timed
    # part exceeded the step (clipped at 0, impossible for nested timers): exact up to rounding
    assert sum(prof["fractions"].values()) == pytest.approx(1.0, abs=1e-9)
    assert prof["fractions"][solve] > 0.0 and prof["fractions"]["linearise"] > 0.0
    if backend == "daqp":
        assert (prof["fractions"]["condense"] > 0.0) is not native and prof["fractions"]["osqp_solve"] == 0.0
    assert prof["median_iterations"] >= (1 if backend == "osqp" else 0)


def test_reciprocal_modes_rows_follow_the_modes():
    out = bench_suite.reciprocal_modes(modes=("first", "all"), steps=3)
    assert [r["mode"] for r in out["rows"]] == ["first", "all"]
    for r in out["rows"]:
        assert r["steps"] == 3 and r["n_agents"] == 6
        assert 0 <= r["constraints_per_qp_mean"] <= r["constraints_per_qp_max"]
        assert np.isfinite(r["min_dij"]) and r["failed_solves"] == 0


def test_without_ipopt_the_converged_reference_is_our_full_sqp():
    comp = _comparison()
    for case in ("single", "hexagon"):
        del comp[case]["ipopt"]
    ids = {t["id"] for t in targets.evaluate_targets(comp)}
    assert not any(i.startswith(("rti_speedup", "sqp_")) for i in ids)  # nothing to compare against
    md = report.render_markdown_sections({"solver_comparison": comp})
    assert "our full SQP's (IPOPT not run here)" in md


def _nmpc_row(median, p95, cost=8774.8, clearance=0.0):
    return {"median_ms": median, "p95_ms": p95, "max_ms": p95, "median_iterations": 1.0, "cost": cost,
            "failed_solves": 0, "max_slack": 0.0, "min_clearance_m": clearance, "min_dij": 1.0}


def test_nmpc_targets_are_ratios_to_the_probe_and_say_by_how_much():
    from repro.cli import bench as cmd

    out = {"probe": {"median_ms": 0.6, "p95_ms": 0.7, "script": "probe.py"},
           "single": {"per_uav": _nmpc_row(0.6, 1.2), "per_uav_daqp": _nmpc_row(0.3, 0.9, cost=8800.0,
                                                                                 clearance=-2e-6)},
           "hexagon": {"batched": _nmpc_row(0.36, 0.5), "batched_daqp": _nmpc_row(0.12, 0.2)}}
    rows = {t["what"]: t for t in cmd.nmpc_targets(out)}
    fast = rows["single per_uav_daqp: median per UAV-step / probe"]
    assert fast["value"] == pytest.approx(0.5) and not fast["met"] and "1.4x over" in fast["by"]
    assert rows["hexagon batched_daqp: median per UAV-step / probe"]["met"]  # 0.2 <= 0.25
    assert not rows["hexagon batched: median per UAV-step / probe"]["met"]  # 0.6 > 0.5
    assert not rows["single per_uav_daqp: p95 / median"]["met"]  # 3.0 > 2
    assert rows["single per_uav: p95 / median"]["met"]  # 2.0 <= 3
    cost = [t for w, t in rows.items() if w.startswith("single per_uav_daqp: closed-loop cost")][0]
    assert not cost["met"]  # +0.29 % > 0.1 %
    assert not rows["single per_uav_daqp: cylinder constraint violation [m]"]["met"]  # 2e-6 > 1e-6
    md = report.render_markdown({"machine": {"date": "d", "cpu": "c", "cores": 2, "git_revision": "g", "versions": {}},
                              "nmpc": out | {"targets": list(rows.values())}})
    assert "| single | per_uav_daqp | 0.300 | 0.50 |" in md and "Missed targets" in md


def test_probe_is_skipped_with_a_note_when_absent(tmp_path):
    from repro.benchmarks import nmpc as bench

    r = bench.run_probe(tmp_path)
    assert "median_ms" not in r and "not found" in r["note"]


def test_vehicle_runs_are_read_from_saved_run_directories(tmp_path):
    """The vehicle section reports what the saved runs recorded, and says so when there are none."""
    import json

    assert "make vehicle" in recorded.vehicle_runs(tmp_path / "none", tmp_path / "no.csv")["note"]
    run = tmp_path / "vehicle" / "hexagon"
    run.mkdir(parents=True)
    summary = {"plant": "rotorpy", "wall_time_s": 61.5, "steps": 800, "n_agents": 7, "min_dij": 1.28,
               "min_dim": 0.0165, "failed_solves": 0, "input_saturation_fraction": 0.032}
    (run / "meta.json").write_text(json.dumps({"summary": summary, "git_revision": "abc"}))
    csv = tmp_path / "summary.csv"
    csv.write_text("key,collisions,verdict,box_violation_m,wall_time_s\na,0,safe,0,40\nb,2,UNSAFE,0,60\n"
                   "c,0,UNSAFE,0.0642,50\n")
    veh = recorded.vehicle_runs(tmp_path / "vehicle", csv)
    assert veh["runs"][0]["wall_time_s"] == 61.5 and veh["runs"][0]["steps"] == 800
    assert veh["monte_carlo"] == {"source": str(csv), "runs": 3, "wall_time_s_sum": 150.0,
                                  "wall_time_s_median": 50.0, "collided": 1, "unsafe": 2,
                                  "max_box_violation_m": 0.0642}
    md = report.render_markdown_sections({"vehicle": veh})
    assert "| hexagon | 7 | 800 | 61.5 | 1.280 | 0.0165 | 0 | 3.20 % |" in md
    assert "3 flights" in md and "1 with a collision, 2 with an UNSAFE verdict" in md and "0.064 m" in md


def test_the_scale_benchmark_finds_its_base_scenario():
    # the base is the repository's hexagon config; a path computed from the module's location must follow moves
    from repro.experiments import scale

    assert scale.BASE_SCENARIO.is_file() and scale.scale_scenario(7, steps=3).n_agents == 7


def test_probe_path_from_the_environment_wins(tmp_path, monkeypatch):
    from repro.benchmarks import nmpc as bench

    monkeypatch.setenv(bench.PROBE_ENV, str(tmp_path / "elsewhere.py"))
    r = bench.run_probe(tmp_path)
    assert "median_ms" not in r and str(tmp_path / "elsewhere.py") in r["note"]


def test_suite_targets_carry_the_spread_of_the_interleaved_repeats():
    comp = _comparison()
    comp["single"]["rti"] |= {"repeat_median_ms": [0.2, 0.4], "repeat_p95_ms": [0.5, 1.6]}
    comp["single"]["ipopt"] |= {"repeat_median_ms": [3.0, 3.2], "repeat_p95_ms": [5.0, 5.0]}
    comp["hexagon"]["rti_batched"] |= {"repeat_median_ms": [0.1, 0.2], "repeat_p95_ms": [0.4, 0.4]}
    comp["hexagon"]["ipopt"] |= {"repeat_median_ms": [3.0, 3.0], "repeat_p95_ms": [6.0, 6.0]}
    rows = {t["id"]: t for t in bench_suite.with_spread(targets.evaluate_targets(comp), comp)}
    assert rows["rti_speedup"]["spread"] == pytest.approx([15.0, 30.0])
    assert rows["rti_speedup_single"]["spread"] == pytest.approx([8.0, 15.0])
    assert rows["p95_single_rti"]["spread"] == pytest.approx([2.5, 4.0])
    assert "spread" not in rows["sqp_cost_single"]
    md = report.render_markdown_sections({"targets": list(rows.values())})
    assert "15.00–30.00" in md and "2.5–4.0" in md


def test_the_figures_target_says_no_when_slow_and_nothing_when_runs_were_reused():
    def md(wall, reused):
        return report.render_markdown_sections({"pipeline": {"measured": True, "wall_time_s": wall, "source": "f",
                                                             "runs_simulated": 6 - reused, "runs_reused": reused}})
    assert "| 28.0 s | <= 30 s | yes |" in md(28.0, 0)
    assert "| 31.0 s | <= 30 s | **no** |" in md(31.0, 0)
    assert "some runs were reused" in md(20.0, 2)
