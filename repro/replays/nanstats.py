"""Summary statistics that skip NaN: a replay's arrays hold NaN wherever a UAV was occluded.

Each returns a plain float for ``summary.json``, or None when no finite value is left.
"""

from __future__ import annotations

import numpy as np

__all__ = ["nan_min", "nan_max", "nan_median", "nan_pct", "last_finite"]


def nan_min(a) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.min()) if a.size else None


def nan_max(a) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else None


def nan_median(a) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.median(a)) if a.size else None


def nan_pct(a, q) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if a.size else None


def last_finite(a) -> float | None:
    a = np.asarray(a, dtype=float)
    ok = np.flatnonzero(np.isfinite(a))
    return float(a[ok[-1]]) if ok.size else None
