"""`repro bench fly`: the statistics are those of the loop's own tick record (structure only, never timing)."""

import pytest

pytest.importorskip("cflib")

from repro.benchmarks.fly_loop import fly_benchmark, render_markdown  # noqa: E402


def test_quick_fly_benchmark_reports_every_formation_tick(repo_root, monkeypatch):
    monkeypatch.chdir(repo_root)
    # three vehicles, not the bench's seven: on a loaded 2-core machine seven emulated firmwares on the wall
    # clock starve the setpoint streamer, whose watchdog then (rightly) lands everything before the formation
    r = fly_benchmark(quick=True, config="configs/fly/triangle.toml")
    assert (r["n_agents"], r["rate_hz"]) == (3, 20.0)
    # every formation tick of the scenario, or, where a loaded machine made a safety exit land the vehicles early
    # (the streamer's watchdog), the ticks flown before it, said so in the report
    assert r["ticks"] == 40 if r["completed"] else 0 < r["ticks"] < 40
    assert 0 <= r["missed_deadlines"] <= r["ticks"]
    for q in ("period", "jitter", "compute", "compute_cpu"):
        assert 0.0 <= r[f"{q}_p50_ms"] <= r[f"{q}_p95_ms"] <= r[f"{q}_max_ms"]
    assert r["period_max_ms"] >= 50.0 - 1e-6  # the fixed-rate loop never starts a tick early (wall clock)
    text = render_markdown(r)
    assert text.startswith("## Flight loop timing (`repro bench fly`)") and f"of {r['ticks']}." in text
    assert ("the flight ended early" in text) == (not r["completed"])
