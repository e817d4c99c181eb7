"""Numbers the benchmark report quotes from recorded runs instead of measuring them again: the ``make figures``
wall time and the third-party vehicle flights (``make vehicle``, minutes of CPU each). A missing record gives a
note, never a number."""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["WALL_TIME_FILE", "VEHICLE_RESULTS", "VEHICLE_SWEEP", "pipeline_wall_time", "vehicle_runs"]

WALL_TIME_FILE = "results/figures_wall_time.json"
VEHICLE_RESULTS = "results/vehicle"
VEHICLE_SWEEP = "results/sweeps/monte_carlo_rotorpy/summary.csv"


def pipeline_wall_time(path: str | Path = WALL_TIME_FILE) -> dict:
    """``make figures`` wall time from ``path`` (``{"wall_time_s": float, ...}``), or "not measured"."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {"measured": False, "note": f"not measured ({path} is missing or unreadable)"}
    wall = data.get("wall_time_s") if isinstance(data, dict) else None
    if not isinstance(wall, int | float):
        return {"measured": False, "note": f"not measured ({path} has no numeric 'wall_time_s')"}
    return {"measured": True, "wall_time_s": float(wall), "source": str(path),
            **{k: v for k, v in data.items() if k != "wall_time_s" and isinstance(v, str | int | float)}}


def vehicle_runs(root: str | Path = VEHICLE_RESULTS, sweep_csv: str | Path = VEHICLE_SWEEP) -> dict:
    """Wall time and safety of the saved third-party-vehicle flights (``make vehicle``) and the RotorPy
    Monte Carlo, read from their run directories (these flights take minutes, so the benchmark reports the
    runs as they were simulated instead of flying them again). Missing runs give a note."""
    root = Path(root)
    runs = []
    for meta_path in sorted(root.glob("*/meta.json")):
        try:
            meta = json.loads(meta_path.read_text())
            summ = meta["summary"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        runs.append({"run": meta_path.parent.name, "plant": summ.get("plant"), "git_revision": meta.get("git_revision"),
                     **{k: summ.get(k) for k in ("wall_time_s", "steps", "n_agents", "min_dij", "min_dim",
                                                 "failed_solves", "input_saturation_fraction")}})
    out: dict = {"runs": runs, "source": str(root)}
    if not runs:
        out["note"] = f"no saved vehicle runs under {root} (run `make vehicle`)"
    sweep_csv = Path(sweep_csv)
    try:
        import pandas as pd

        df = pd.read_csv(sweep_csv)
        out["monte_carlo"] = {"source": str(sweep_csv), "runs": int(len(df)),
                              "wall_time_s_sum": float(df["wall_time_s"].sum()),
                              "wall_time_s_median": float(df["wall_time_s"].median()),
                              "collided": int((df["collisions"] > 0).sum()) if "collisions" in df else None,
                              "unsafe": int((df["verdict"] != "safe").sum()) if "verdict" in df else None,
                              "max_box_violation_m": float(df["box_violation_m"].max())
                              if "box_violation_m" in df else None}
    except (OSError, ValueError, KeyError):
        out["monte_carlo"] = {"note": f"not run ({sweep_csv} is missing or unreadable)"}
    return out
