"""The controller's measured compute rate, read from the last ``make bench`` (``benchmarks.json``), for the
size check of :mod:`repro.core.preflight`.

``repro bench scale`` measures the median controller time per UAV and control step for n = 7 ... 100 UAVs
and each QP backend (``benchmarks.json["scale"]`` for DAQP, ``["scale_osqp"]`` for OSQP). The rate used is the
one at the largest n measured, where the per-step overhead is spread thinnest. No file, no section, or a
malformed one: None (the work is then not estimated, :func:`repro.core.preflight.estimate`), never a number
made up here.
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

__all__ = ["BENCHMARKS_JSON", "SCALE_SECTIONS", "seconds_per_uav_step"]

BENCHMARKS_JSON = Path(__file__).resolve().parents[2] / "benchmarks.json"
"""Where ``make bench`` writes its numbers (the repository root)."""

SCALE_SECTIONS = {"daqp": "scale", "osqp": "scale_osqp"}
"""QP backend -> section of ``benchmarks.json`` written by ``repro bench scale``."""


def seconds_per_uav_step(backend: str, path: str | Path | None = None) -> float | None:
    """Measured controller time per UAV-step [s] of ``backend`` at N = 10 (the bench's horizon), or None."""
    return _rate(backend, str(BENCHMARKS_JSON if path is None else path))


@functools.cache
def _rate(backend: str, path: str) -> float | None:
    try:
        rows = json.loads(Path(path).read_text(encoding="utf-8"))[SCALE_SECTIONS[backend]]["rows"]
        row = max(rows, key=lambda r: r["n"])
        ms = float(row["median_ms_per_uav"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return 1e-3 * ms if math.isfinite(ms) and ms > 0 else None
