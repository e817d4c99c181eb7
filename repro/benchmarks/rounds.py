"""Interleaved rounds against the yardstick probe: timings that survive a shared, drifting machine.

On the development machine absolute times moved by 2x between runs an hour apart, more for the
toolkit's small compiled steps than for the probe. So the probe and the toolkit are measured
interleaved, ``P A B C P A B C ...`` over several rounds, and each path is reported as the median over
the rounds of its *per-round* ratio ``median_ms(path, round r) / median_ms(probe, round r)``, with the
spread (smallest and largest per-round ratio). A slow spell then moves both sides of one round's
ratio, not the reported figure; and a run whose probe itself moved by more than :data:`NOISY_DRIFT`
between rounds is flagged noisy (the report says so; it is not discarded, and no best run is kept).

Benchmark instrumentation only: measured, never asserted.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["NOISY_DRIFT", "probe_rounds", "summarise_rounds", "spread_text"]

#: the probe's largest relative change between rounds beyond which a run is flagged noisy
NOISY_DRIFT = 0.20


def probe_rounds(fns: dict[str, Callable[[], dict]], probe: Callable[[], dict], rounds: int,
                 progress: Callable[[str], None] | None = None) -> dict:
    """Run ``probe()`` then every ``fns[key]()`` in order, ``rounds`` times.

    ``probe()`` returns ``{"median_ms": ...}`` (or ``{"note": ...}`` when it cannot run); every
    ``fns[key]()`` returns a dict with ``median_ms`` and ``p95_ms`` (and whatever else it measures).
    Returns ``{"probe": summary, "paths": {key: summary}}`` (:func:`summarise_rounds`).
    """
    probes: list[dict] = []
    runs: dict[str, list[dict]] = {k: [] for k in fns}
    for r in range(max(1, rounds)):
        if progress is not None:
            progress(f"round {r + 1} of {max(1, rounds)}")
        probes.append(probe())
        for k, fn in fns.items():
            runs[k].append(fn())
    return summarise_rounds(probes, runs)


def summarise_rounds(probes: list[dict], runs: dict[str, list[dict]]) -> dict:
    """The rounds' summary (pure; see :func:`probe_rounds`).

    Probe: ``median_ms`` / ``p95_ms`` (medians over the rounds), ``round_median_ms``, ``drift``
    = (largest - smallest round median) / smallest, ``noisy`` = drift > :data:`NOISY_DRIFT`. A round
    whose probe failed has no ratio; with no probe at all, ``note`` says why and no ratios are given.

    Each path: the run of its median-ratio round (its cost and safety numbers; the closed loops are
    deterministic, only the clock differs between rounds), with ``median_ms`` / ``p95_ms`` replaced by
    their medians over the rounds and ``round_median_ms``, ``round_p95_ms``, ``p95_over_median`` (median
    of the per-round p95 / median) with ``p95_over_median_spread``, and, with the probe,
    ``round_ratio``, ``ratio_to_probe`` (median of the per-round ratios) and ``ratio_spread``
    ``[min, max]``.
    """
    pm = [p.get("median_ms") for p in probes]
    ok = [m for m in pm if m]
    out_probe: dict = {"rounds": len(probes), "round_median_ms": [float(m) if m else None for m in pm]}
    if ok:
        out_probe |= {"median_ms": float(np.median(ok)),
                      "p95_ms": float(np.median([p["p95_ms"] for p in probes if p.get("median_ms")])),
                      "drift": float((max(ok) - min(ok)) / min(ok)),
                      "script": next(p.get("script") for p in probes if p.get("median_ms"))}
        out_probe["noisy"] = bool(out_probe["drift"] > NOISY_DRIFT)
        if len(ok) < len(pm):
            out_probe["note"] = f"the probe failed in {len(pm) - len(ok)} of {len(pm)} rounds"
    else:
        out_probe["note"] = next((p["note"] for p in probes if p.get("note")), "the probe gave no timing")
    paths = {}
    for key, rs in runs.items():
        med = np.array([r["median_ms"] for r in rs], float)
        p95 = np.array([r["p95_ms"] for r in rs], float)
        tail = p95 / med
        ratios = np.array([m / p if p else np.nan for m, p in zip(med, pm, strict=True)])
        have = np.isfinite(ratios)
        order = np.argsort(ratios[have] if have.any() else med)
        idx = np.flatnonzero(have)[order[len(order) // 2]] if have.any() else int(order[len(order) // 2])
        row = dict(rs[int(idx)])
        row |= {"median_ms": float(np.median(med)), "p95_ms": float(np.median(p95)),
                "round_median_ms": med.tolist(), "round_p95_ms": p95.tolist(),
                "p95_over_median": float(np.median(tail)),
                "p95_over_median_spread": [float(tail.min()), float(tail.max())]}
        if have.any():
            row |= {"round_ratio": [float(x) if np.isfinite(x) else None for x in ratios],
                    "ratio_to_probe": float(np.median(ratios[have])),
                    "ratio_spread": [float(ratios[have].min()), float(ratios[have].max())]}
        paths[key] = row
    return {"probe": out_probe, "paths": paths}


def spread_text(spread, nd: int = 2) -> str:
    """``[lo, hi]`` as ``"lo–hi"`` (empty when absent)."""
    if not spread:
        return ""
    lo, hi = spread
    return f"{lo:.{nd}f}–{hi:.{nd}f}"
