"""The interleaved probe rounds of ``repro bench`` (repro.benchmarks.rounds): order, per-round ratios, noise flag."""

from __future__ import annotations

import pytest

from repro.benchmarks import report, rounds


def _run(median, p95=None, **extra):
    return {"median_ms": median, "p95_ms": 2 * median if p95 is None else p95, **extra}


def test_rounds_alternate_probe_and_paths():
    calls = []

    def make(key, value):
        def fn():
            calls.append(key)
            return _run(value) if key != "P" else {"median_ms": value, "p95_ms": value, "script": "p.py"}

        return fn

    rounds.probe_rounds({"a": make("a", 1.0), "b": make("b", 2.0)}, make("P", 1.0), 3)
    assert calls == ["P", "a", "b"] * 3


def test_the_ratio_is_the_median_of_per_round_ratios_not_a_ratio_of_medians():
    # the machine slows down by 2x in round 2: both sides move, the per-round ratio does not
    probes = [{"median_ms": 1.0, "p95_ms": 1.0, "script": "p"}, {"median_ms": 2.0, "p95_ms": 2.0, "script": "p"},
              {"median_ms": 1.0, "p95_ms": 1.0, "script": "p"}]
    runs = {"a": [_run(0.30, cost=1), _run(0.60, cost=2), _run(0.33, cost=3)]}
    out = rounds.summarise_rounds(probes, runs)
    a = out["paths"]["a"]
    assert a["round_ratio"] == pytest.approx([0.30, 0.30, 0.33])
    assert a["ratio_to_probe"] == pytest.approx(0.30)
    assert a["ratio_spread"] == pytest.approx([0.30, 0.33])
    assert a["median_ms"] == pytest.approx(0.33)  # the median of the round medians
    assert a["p95_over_median"] == pytest.approx(2.0)
    assert a["cost"] in (1, 2)  # a median-ratio round's own numbers
    assert out["probe"]["drift"] == pytest.approx(1.0) and out["probe"]["noisy"]


def test_a_steady_probe_is_not_noisy_and_a_drift_beyond_20_percent_is():
    steady = [{"median_ms": m, "p95_ms": m, "script": "p"} for m in (1.0, 1.1, 1.19)]
    drift = [{"median_ms": m, "p95_ms": m, "script": "p"} for m in (1.0, 1.1, 1.21)]
    runs = {"a": [_run(0.5)] * 3}
    assert not rounds.summarise_rounds(steady, runs)["probe"]["noisy"]
    noisy = rounds.summarise_rounds(drift, runs)
    assert noisy["probe"]["noisy"]
    nm = {"probe": noisy["probe"], "single": {"per_uav": noisy["paths"]["a"] | _row_extra()}, "hexagon": {}}
    md = "\n".join(report._nmpc_section(nm))
    assert "**Noisy run**" in md and "21 %" in md
    nm["probe"] = rounds.summarise_rounds(steady, runs)["probe"]
    assert "Noisy run" not in "\n".join(report._nmpc_section(nm))


def test_without_the_probe_there_are_no_ratios_and_a_note():
    out = rounds.summarise_rounds([{"note": "probe not found"}] * 2, {"a": [_run(0.5), _run(0.7)]})
    assert "ratio_to_probe" not in out["paths"]["a"] and out["probe"]["note"] == "probe not found"
    assert "noisy" not in out["probe"]


def _row_extra():
    return {"max_ms": 1.0, "median_iterations": 1.0, "cost": 1.0, "failed_solves": 0, "max_slack": 0.0,
            "min_clearance_m": 0.0, "min_dij": 1.0}


def test_targets_carry_the_spread_and_say_no_when_missed():
    from repro.cli import bench as cmd

    probes = [{"median_ms": 1.0, "p95_ms": 1.0, "script": "p"}] * 3
    paths = rounds.summarise_rounds(probes, {"fast": [_run(0.30, 0.5), _run(0.40, 0.9), _run(0.36, 0.5)],
                                             "slow": [_run(0.7), _run(0.6), _run(0.8)]})["paths"]
    out = {"probe": {"median_ms": 1.0}, "single": {"per_uav_daqp": paths["fast"] | _row_extra()},
           "hexagon": {"batched": paths["slow"] | _row_extra()}}
    rows = {t["what"]: t for t in cmd.nmpc_targets(out)}
    fast = rows["single per_uav_daqp: median per UAV-step / probe"]
    assert fast["value"] == pytest.approx(0.36) and not fast["met"] and fast["spread"] == pytest.approx([0.3, 0.4])
    assert rows["single per_uav_daqp: p95 / median"]["met"]  # median of 1.67, 2.25, 1.39
    assert not rows["hexagon batched: median per UAV-step / probe"]["met"]  # 0.7 > 0.5
    assert rounds.spread_text(fast["spread"]) == "0.30–0.40"


def _swarm_rows(ms, sha="a"):
    return [{"n": n, "median_ms_per_step": t, "p95_ms_per_step": t, "median_nmpc_ms_per_step": t / 2,
             "max_ms_per_step": t, "median_ms_per_uav": t / n, "realtime_factor": 50.0 / t, "failed_solves": 0,
             "inputs_sha256": sha}
            for n, t in ms]


def test_swarm_targets_say_no_when_slow_superlinear_or_different():
    from repro.benchmarks import swarm
    from repro.experiments.scale import growth

    good = _swarm_rows([(100, 5.0), (1000, 48.0)])
    out = {"workers": 2, "parallel": {"rows": good} | growth(good), "one": {"rows": good} | growth(good),
           "identical_inputs": True, "probe": {}}
    assert all(t["met"] for t in swarm.swarm_targets(out))
    bad = _swarm_rows([(100, 5.0), (1000, 80.0)])
    out = {"workers": 2, "parallel": {"rows": bad} | growth(bad), "one": {"rows": good}, "identical_inputs": False,
           "probe": {}}
    t = {r["what"].split(":")[0]: r for r in swarm.swarm_targets(out)}
    assert not t["1000 UAVs on 2 processes"]["met"] and "1.60x over" in t["1000 UAVs on 2 processes"]["by"]
    assert not next(r for w, r in t.items() if w.startswith("linear in n"))["met"]  # slope 1.2
    assert not t["inputs of the two-process runs identical to the one-process runs"]["met"]
    md = "\n".join(report._swarm_section(out | {"one": {"rows": _swarm_rows([(100, 9.0), (1000, 90.0)], "b")}}))
    assert "| 1000 | 90.0 |" in md and "**no**" in md


@pytest.mark.slow
def test_the_nmpc_benchmark_runs_end_to_end_in_quick_mode(monkeypatch):
    """A smoke test of the benchmark itself (not a measurement): rounds, targets and the report from real runs."""
    from repro.benchmarks import nmpc as bench
    from repro.cli import bench as cmd

    probes = iter([0.5, 0.7])
    monkeypatch.setattr(bench, "run_probe", lambda: {"median_ms": next(probes), "p95_ms": 1.0, "script": "fake.py"})
    out = cmd.nmpc_benchmark(quick=True)
    assert out["probe"]["round_median_ms"] == [0.5, 0.7] and out["probe"]["noisy"]  # 40 % drift
    r = out["single"]["per_uav_daqp"]
    assert len(r["round_ratio"]) == 2 and r["ratio_spread"][0] <= r["ratio_to_probe"] <= r["ratio_spread"][1]
    md = "\n".join(report._nmpc_section(out))
    assert "**Noisy run**" in md and "| single | per_uav_daqp |" in md and "spread over rounds" in md


def test_swarm_rows_are_medians_over_rounds_and_the_target_reads_the_median():
    """One slow round does not decide the target, and a slow median does (made-up rounds, by hand)."""
    from repro.benchmarks import swarm

    def reps(ms):
        return [r for t in ms for r in _swarm_rows([(1000, t)])]

    row = swarm._median_rows(reps([40.0, 60.0, 45.0]))
    assert row["median_ms_per_step"] == 45.0 and row["spread_ms_per_step"] == [40.0, 60.0]
    assert row["round_median_ms_per_step"] == [40.0, 60.0, 45.0]
    assert row["realtime_factor"] == pytest.approx(50.0 / 45.0) and row["median_nmpc_ms_per_step"] == 22.5
    base = {"workers": 2, "identical_inputs": True, "probe": {}}
    met = swarm.swarm_targets(base | {"parallel": {"rows": [row]}})[0]
    assert met["met"] and met["by"] == "45.0 ms, rounds 40.0–60.0"
    slow = swarm.swarm_targets(base | {"parallel": {"rows": [swarm._median_rows(reps([52.0, 60.0, 45.0]))]}})[0]
    assert not slow["met"] and slow["by"].startswith("52.0 ms (1.04x over)")
