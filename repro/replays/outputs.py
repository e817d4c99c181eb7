"""The files a replay writes: the parsed log, the metrics per grid step, the controller replay, the summary.

Outputs of :func:`write_replay`: ``trajectories.csv``, ``gaps.csv``, ``markers.csv`` and
``rigid_bodies.csv`` (when the log has them), ``metrics.csv``, ``controller_replay.csv`` and
``summary.json``, each written atomically, ``summary.json`` last.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from repro.core.analysis import RunMetrics
from repro.io import results, vicon, vicon_write
from repro.replays.controller import CONSTRAINT_FAMILIES, ControllerReplay, reference_drift, tilt
from repro.replays.result import ReplayResult
from repro.replays.states import ReplayStates

__all__ = ["TRAJECTORIES_FILE", "GAPS_FILE", "METRICS_FILE", "CONTROLLER_FILE", "SUMMARY_FILE", "MARKERS_FILE",
           "RIGID_BODIES_FILE", "metrics_table", "controller_table", "marker_summary", "write_replay"]

#: trajectories.csv / gaps.csv, written for every replay
TRAJECTORIES_FILE = "trajectories.csv"

GAPS_FILE = "gaps.csv"

METRICS_FILE = "metrics.csv"

CONTROLLER_FILE = "controller_replay.csv"

SUMMARY_FILE = "summary.json"

MARKERS_FILE = "markers.csv"

RIGID_BODIES_FILE = "rigid_bodies.csv"


def _csv(frame: pd.DataFrame) -> str:
    return frame.to_csv(index=False, na_rep="", lineterminator="\n")


def metrics_table(states: ReplayStates, m: RunMetrics) -> pd.DataFrame:
    """``metrics.csv``: one row per grid step (t_s after the start, log_time_s, phase, eps_f, ...)."""
    n = states.x.shape[1]
    data = {"t_s": states.t, "log_time_s": states.t_start + states.t, "phase": states.phase,
            "eps_f_m": m.eps_f, "eps_f_per_edge_m": m.eps_f_per_edge, "min_dij": m.min_dij,
            "min_dim_m": m.min_dim, "min_clearance_m": m.min_clearance,
            "max_pair_offset_error_m": m.max_pair_offset_error}
    for i in range(n):
        data[f"eps_v_{i + 1}_mps"] = m.eps_v[:, i]
    for i in range(n):
        data[f"speed_{i + 1}_mps"] = m.speed[:, i]
    return pd.DataFrame(data)


def controller_table(states: ReplayStates, c: ControllerReplay) -> pd.DataFrame:
    """``controller_replay.csv``: one row per (step, UAV), commanded input next to the logged attitude."""
    K, n = c.u.shape[:2]
    logged = states.x[:-1]
    implied = states.implied_tilt_ref[:-1]
    uav = np.tile(np.arange(1, n + 1), K)
    data = {
        "t_s": np.repeat(c.t, n),
        "uav": uav,
        "subject": np.array(states.subjects, dtype=object)[uav - 1],
        "skipped": np.repeat(c.skipped, n),
        "thrust_cmd": c.u[..., 0].ravel(),
        "phi_cmd": c.u[..., 1].ravel(),
        "theta_cmd": c.u[..., 2].ravel(),
        "psi_rate_cmd": c.u[..., 3].ravel(),
        "u_f_x": c.u_f[..., 0].ravel(), "u_f_y": c.u_f[..., 1].ravel(), "u_f_z": c.u_f[..., 2].ravel(),
        "phi_log": logged[..., 6].ravel(),
        "theta_log": logged[..., 7].ravel(),
        "psi_log": logged[..., 8].ravel(),
        "phi_implied": implied[..., 0].ravel(),
        "theta_implied": implied[..., 1].ravel(),
        "tilt_cmd": c.commanded_tilt.ravel(),
        "tilt_log": tilt(logged[..., 6], logged[..., 7]).ravel(),
        "reference_drift_m": reference_drift(c, states)[:-1].ravel(),
        "status": c.status.ravel(),
        "osqp_iterations": c.iterations.ravel(),
        "solve_time_s": c.solve_time_s.ravel(),
        "max_slack": c.max_slack.ravel(),
        "n_reciprocal": c.n_reciprocal.ravel(),
        "failed": c.failed.ravel(),
        "fallback": c.fallback.ravel(),
    }
    for k, f in enumerate(CONSTRAINT_FAMILIES):
        data[f"active_{f}"] = c.active[..., k].ravel()
    frame = pd.DataFrame(data)
    frame["n_active"] = np.where((c.active >= 0).all(axis=-1), c.active.sum(axis=-1), -1).ravel()
    return frame


def marker_summary(log: vicon.ViconLog) -> dict:
    """Markers of the log and, per fitted subject, how well the rigid-body fit holds (summary.json)."""
    out: dict = {}
    if log.markers is not None:
        m = log.markers
        present = m[["x_m", "y_m", "z_m"]].notna().all(axis=1)
        out["markers"] = [{"subject": str(subj), "marker": str(mk), "missing_fraction": float(1 - p.mean())}
                          for (subj, mk), p in present.groupby([m["subject"], m["marker"]], sort=False)]
    if log.rigid_bodies is not None:
        fits = {}
        for subject, g in log.rigid_bodies.groupby("subject", sort=False):
            r = g["rms_residual_m"].to_numpy(dtype=float)
            done = np.isfinite(r)
            fits[str(subject)] = {
                "reference_frame": int(g["reference_frame"].iloc[0]),
                "frames_fitted": int(done.sum()), "frames": int(r.size),
                "median_rms_residual_m": float(np.median(r[done])) if done.any() else None,
                "max_rms_residual_m": float(r[done].max()) if done.any() else None,
            }
        out["rigid_bodies"] = fits
    return out


def write_replay(result: ReplayResult, out_dir: str | Path) -> list[Path]:
    """Write the replay's files into ``out_dir`` (created), each atomically; returns their paths.

    Always ``trajectories.csv`` (the raw parsed log: ``time_s`` = frame / rate, missing samples
    empty) and ``gaps.csv``; ``markers.csv`` (every marker) when the log has a ``Trajectories``
    section and ``rigid_bodies.csv`` (orientation and fit residual per frame) when subjects were
    fitted from their markers; with a config also ``metrics.csv`` and ``summary.json``, and
    ``controller_replay.csv`` when the controller replay ran. ``summary.json`` is written last.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / TRAJECTORIES_FILE, out / GAPS_FILE]
    vicon_write.to_trajectories_csv(result.log, paths[0])
    vicon_write.gaps_to_csv(result.log, paths[1])
    for table, name in ((result.log.markers, MARKERS_FILE), (result.log.rigid_bodies, RIGID_BODIES_FILE)):
        if table is not None:  # every marker kept, and the fit residual per frame
            paths.append(out / name)
            results.atomic_write_text(paths[-1], _csv(table))
    if result.states is not None:
        paths.append(out / METRICS_FILE)
        results.atomic_write_text(paths[-1], _csv(metrics_table(result.states, result.metrics)))
    if result.controller is not None:
        paths.append(out / CONTROLLER_FILE)
        results.atomic_write_text(paths[-1], _csv(controller_table(result.states, result.controller)))
    paths.append(out / SUMMARY_FILE)
    results.atomic_write_json(paths[-1], {"files": [p.name for p in paths], **result.summary})
    return paths
