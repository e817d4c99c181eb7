"""``repro bench fly``: timing of the flight loop, 7 emulated Crazyflies at the scenario's 20 Hz.

The hardware scenario (configs/scenarios/hardware.toml) flies on the wall clock through the whole
flight stack -- controller, mapper, cflib's packet code, the emulated firmwares, poses, supervisor and
the streaming log -- and the loop's own record (``ticks.csv``) gives the numbers: the period between
tick starts and its deviation from h (jitter), the controller time per tick, and the missed deadlines
(ticks whose commands left after the next tick should have started). Only the formation ticks
count (take-off and landing fly on board). Measured, never asserted.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from repro.io.tables import fmt, table

HARDWARE = "configs/scenarios/hardware.toml"


def _pct(a, q) -> float:
    return float(np.percentile(a, q)) * 1e3


def fly_benchmark(quick: bool = False, config: str = HARDWARE) -> dict:
    """Fly ``config`` emulated on the wall clock; timing statistics of its formation ticks [ms]."""
    import pandas as pd

    from repro.fly.flight import FlightOptions, fly
    from repro.io.config import load_scenario

    duration = 2.0 if quick else 15.0
    s = load_scenario(config, overrides=[f"sim.duration={duration}", "scenario.snapshot_times=[0.0]"])
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "flight"
        res = fly(s, out, FlightOptions(takeoff_s=2.0))  # the on-board take-off from the floor first
        ticks = pd.read_csv(out / "ticks.csv")
        events = pd.read_csv(out / "events.csv")
    started = events[events.kind == "formation_start"]
    if started.empty:  # the flight ended before its formation (the machine too loaded to keep the streamer up?)
        from repro.errors import ReproError

        last = events.iloc[-2] if len(events) > 1 else events.iloc[-1]
        raise ReproError(f"bench fly: the flight never reached its formation ({res.message}; last event: "
                         f"{last.kind} {last.detail})")
    start = int(started.detail.iloc[0].split()[-1])
    K = int(round(duration / s.nmpc.h))
    t = ticks.iloc[start:start + K]
    period = t.period_s.to_numpy()
    h = s.nmpc.h
    jitter = np.abs(period - h)
    return {"scenario": s.name, "n_agents": s.n_agents, "h_s": h, "rate_hz": 1.0 / h, "ticks": int(len(t)),
            "completed": bool(res.completed),
            "period_p50_ms": _pct(period, 50), "period_p95_ms": _pct(period, 95),
            "period_max_ms": float(period.max()) * 1e3,
            "jitter_p50_ms": _pct(jitter, 50), "jitter_p95_ms": _pct(jitter, 95),
            "jitter_max_ms": float(jitter.max()) * 1e3,
            "compute_p50_ms": _pct(t.compute_s, 50), "compute_p95_ms": _pct(t.compute_s, 95),
            "compute_max_ms": float(t.compute_s.max()) * 1e3,
            "compute_cpu_p50_ms": _pct(t.compute_cpu_s, 50), "compute_cpu_p95_ms": _pct(t.compute_cpu_s, 95),
            "compute_cpu_max_ms": float(t.compute_cpu_s.max()) * 1e3, "missed_deadlines": int(t.late.sum()),
            "load_average_1min": _loadavg()}


def _loadavg() -> float | None:
    import os

    try:
        return float(os.getloadavg()[0])
    except OSError:
        return None


def render_markdown(r: dict) -> str:
    """The BENCHMARKS.md section of :func:`fly_benchmark`'s numbers."""
    rows = [[label] + [fmt(r[f"{key}_{q}_ms"], 2, style="fixed") for q in ("p50", "p95", "max")]
            for label, key in (("tick period", "period"), ("jitter", "jitter"),
                               ("controller time per tick", "compute"),
                               ("same, CPU time of the loop thread", "compute_cpu"))]
    return "\n".join([
        "## Flight loop timing (`repro bench fly`)", "",
        f"{r['n_agents']} emulated Crazyflies ({r['scenario']}) at {r['rate_hz']:.0f} Hz on the wall clock, through "
        "controller, command mapper, cflib's packet code, emulated firmwares, poses, supervisor and log; "
        f"{r['ticks']} formation ticks"
        + ("" if r.get("completed", True) else " (the flight ended early: a safety exit landed the vehicles, the "
           "ground station too loaded to keep its streamer up; the numbers cover the ticks flown)")
        + ". Jitter is |tick period - h|; a missed deadline is a tick whose commands "
        "left after the next tick should have started.", "",
        table(["", "p50 ms", "p95 ms", "max ms"], rows), "",
        f"Missed deadlines: {r['missed_deadlines']} of {r['ticks']}. Load average (1 min) at the end: "
        f"{r['load_average_1min']}.", ""])
