"""``make bench``'s large-swarm rows: n = 100 .. 1000 UAVs, one process against two (both cores).

For each swarm size the yardstick probe runs, then the scale benchmark's closed loop
(:func:`repro.experiments.scale.scale_benchmark`, DAQP) with one process and with ``workers``
processes (:class:`repro.sim.parallel.ParallelSwarm`), interleaved so that a slow spell of the shared
machine hits both. Reported: the whole control step (measurement, perception, formation law, NMPC,
plant) per 50 ms period, its growth with n, the probe's drift (noisy above
:data:`repro.benchmarks.rounds.NOISY_DRIFT`), and whether the two runs' inputs are identical (a digest
of every applied input). Targets: at most :data:`TARGET_MS` per step at n = 1000 on two processes, and
linear growth (log-log slope at most :data:`MAX_SLOPE`). Measured, never asserted.
"""

from __future__ import annotations

from collections.abc import Callable

from repro.benchmarks.rounds import NOISY_DRIFT

__all__ = ["SIZES", "QUICK_SIZES", "ROUNDS", "TARGET_MS", "MAX_SLOPE", "swarm_benchmark", "swarm_targets"]

SIZES = (100, 250, 500, 1000)
QUICK_SIZES = (25, 50)
#: rounds of the whole sweep (every size, one process then two, after the probe): single runs of the same loop
#: differed by up to 1.5x on this machine (34.5 and 51.9 ms at n = 1000, two processes, minutes apart), so each
#: row is a median over rounds with its spread
ROUNDS = 3
#: the real-time target: one 50 ms control period per step, at the largest size on two processes
TARGET_MS = 50.0
#: "linear in n": the log-log slope of the step time against n at most this
MAX_SLOPE = 1.1


def swarm_benchmark(quick: bool = False, workers: int = 2, probe: Callable[[], dict] | None = None,
                    say: Callable[[str], None] | None = None, rounds: int | None = None) -> dict:
    """The large-swarm rows (see the module docstring): ``{"one": scale result, "parallel": scale result,
    "probe": {...}, "targets": [...]}``; ``quick`` (a smoke test) flies 25 and 50 UAVs for a few steps, once.

    ``rounds`` (default :data:`ROUNDS`, 1 with ``quick``) repeats the whole sweep, ``P 1 W P 1 W ...`` over the
    sizes in every round; each size's row is the median over the rounds of each timing
    (:func:`_median_rows`), with ``round_median_ms_per_step`` and ``spread_ms_per_step`` beside it.
    """
    from repro.benchmarks import nmpc as bench
    from repro.experiments import scale

    probe = probe or bench.run_probe
    sizes = QUICK_SIZES if quick else SIZES
    steps, warmup = (6, 2) if quick else (40, 10)
    rounds = max(1, int(rounds if rounds is not None else (1 if quick else ROUNDS)))
    runs: dict[int, dict[int, list[dict]]] = {1: {n: [] for n in sizes}, workers: {n: [] for n in sizes}}
    meta: dict[int, dict] = {}
    probes = []
    for r in range(rounds):
        for n in sizes:
            if say is not None:
                say(f"round {r + 1} of {rounds}: {n} UAVs, 1 and {workers} processes")
            probes.append(probe())
            for w in (1, workers):
                res = scale.scale_benchmark(ns=(n,), steps=steps, warmup=warmup, backend="daqp", workers=w,
                                            one_core=False)
                runs[w][n] += res["rows"]
                meta[w] = {k: v for k, v in res.items() if k not in ("rows", "loglog_slope", "linear_fit_ms")}
    rows = {w: [_median_rows(runs[w][n]) for n in sizes] for w in runs}
    pm = [p["median_ms"] for p in probes if p.get("median_ms")]
    out_probe = {"round_median_ms": [p.get("median_ms") for p in probes]}
    if pm:
        out_probe |= {"drift": (max(pm) - min(pm)) / min(pm), "median_ms": sorted(pm)[len(pm) // 2]}
        out_probe["noisy"] = bool(out_probe["drift"] > NOISY_DRIFT)
    else:
        out_probe["note"] = next((p["note"] for p in probes if p.get("note")), "the probe gave no timing")
    out = {"sizes": list(sizes), "workers": int(workers), "rounds": rounds, "probe": out_probe,
           "one": meta[1] | {"rows": rows[1]} | scale.growth(rows[1]),
           "parallel": meta[workers] | {"rows": rows[workers]} | scale.growth(rows[workers])}
    # every round of both process counts flies the same inputs (the closed loops are deterministic)
    out["identical_inputs"] = all(len({x["inputs_sha256"] for x in runs[1][n] + runs[workers][n]}) == 1
                                  for n in sizes)
    out["targets"] = swarm_targets(out)
    return out


#: the timings of a size's row that are medians over the rounds; the rest (counts, digest) are the same every round
_TIMED = ("median_ms_per_step", "p95_ms_per_step", "max_ms_per_step", "median_ms_per_uav", "median_nmpc_ms_per_step")


def _median_rows(reps: list[dict]) -> dict:
    """One size's row from its rounds (pure): each of :data:`_TIMED` the median over the rounds, the real-time
    factor from that median, ``round_median_ms_per_step`` and ``spread_ms_per_step`` [smallest, largest]."""
    import numpy as np

    row = dict(reps[0])
    for key in _TIMED:
        row[key] = float(np.median([r[key] for r in reps]))
    h_ms = reps[0]["realtime_factor"] * reps[0]["median_ms_per_step"]  # the control period (factor = h / median)
    row["realtime_factor"] = h_ms / row["median_ms_per_step"]
    per = [r["median_ms_per_step"] for r in reps]
    row["round_median_ms_per_step"] = per
    row["spread_ms_per_step"] = [min(per), max(per)]
    return row


def swarm_targets(out: dict) -> list[dict]:
    """The large-swarm targets against one run's numbers: measured, goal, met, by how much."""
    par = out["parallel"]
    big = max(par["rows"], key=lambda r: r["n"])
    x = big["median_ms_per_step"]
    rows = [{"what": f"{big['n']} UAVs on {out['workers']} processes: median ms per 50 ms control step",
             "value": x, "goal": f"<= {TARGET_MS:.0f}", "met": bool(x <= TARGET_MS),
             "by": f"{x:.1f} ms" + ("" if x <= TARGET_MS else f" ({x / TARGET_MS:.2f}x over)")
             + (f", rounds {spread[0]:.1f}–{spread[1]:.1f}" if (spread := big.get("spread_ms_per_step")) else "")}]
    slope = par.get("loglog_slope")
    if slope is not None:
        ns = [r["n"] for r in par["rows"]]
        rows.append({"what": f"linear in n ({min(ns)} to {max(ns)}, {out['workers']} processes): log-log slope",
                     "value": slope, "goal": f"<= {MAX_SLOPE}", "met": bool(slope <= MAX_SLOPE),
                     "by": f"{slope:.2f}"})
    rows.append({"what": "inputs of the two-process runs identical to the one-process runs", "value":
                 out["identical_inputs"], "goal": "identical", "met": bool(out["identical_inputs"]),
                 "by": "identical" if out["identical_inputs"] else "DIFFERENT"})
    return rows
