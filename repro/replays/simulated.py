"""Simulated logs: a saved run resampled to a motion-capture rate, with noise and occlusions, as a Vicon export.

A saved run's states are interpolated to the mocap rate (positions by cubic Hermite interpolation of
the logged positions and velocities, Euler angles by a not-a-knot cubic spline, then ZYX Euler ->
quaternion by :func:`repro.core.rotations.quaternion_from_euler_zyx`), with Gaussian position noise
and occlusion gaps, and written as a Vicon Tracker or Nexus file (:func:`repro.io.vicon_write.write_vicon`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline

from repro.core import rotations
from repro.errors import ConfigError, DataFormatError, ShapeError
from repro.io import results, vicon_write

__all__ = ["SimulatedLog", "simulated_log", "export_run_to_vicon"]


@dataclass
class SimulatedLog:
    """A run resampled to a mocap rate: ``t`` (T,) log time from 0 [s], ``positions`` (T, n, 3) [m]
    with noise, ``quaternions`` (T, n, 4) ``(w, x, y, z)``, ``missing`` (T, n) bool, the list of
    ``gaps`` (dicts: uav, start_s, duration_s; log time) and ``run_start_s``, the log time of the
    run's t = 0 (the hover lead-in)."""

    t: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    missing: np.ndarray
    gaps: list[dict]
    run_start_s: float = 0.0


def simulated_log(t, x, *, rate_hz: float = 100.0, noise_m: float = 1e-3, n_gaps: int = 3,
                  rng: np.random.Generator, gap_s: tuple[float, float] = (0.05, 0.3),
                  margin_s: float = 1.0, lead_in_s: float = 0.0) -> SimulatedLog:
    """Resample a run's states to ``rate_hz`` with position noise and occlusion gaps.

    Positions: cubic Hermite interpolation of the run's positions *and velocities* (C1, exact at
    the run's samples, error <= h^4/384 max|p''''|). Euler angles: not-a-knot cubic spline (their
    rates jump at the control steps, so no velocity data would help), then ZYX -> quaternion.
    Noise: i.i.d. Gaussian ``noise_m`` [m] on each position coordinate (orientations exact).
    Gaps: ``n_gaps`` occlusions, each of one random UAV, lasting a uniform random number of samples
    between ``gap_s`` (inclusive) and starting at least ``margin_s`` (at most a tenth of the log)
    after the start and ending as much before the end, not overlapping another gap of the same UAV.
    Lead-in: ``lead_in_s`` seconds of hover at the initial state are put before the run (a real
    log starts before the formation flight: takeoff and hover), so log time = run time + lead-in.

    Parameters
    ----------
    t : array_like, shape (K+1,)
        Run times [s] (uniform, from 0).
    x : array_like, shape (K+1, n, 9)
        Run states.
    rng : numpy.random.Generator
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if x.ndim != 3 or x.shape[-1] != 9 or x.shape[0] != t.size or t.size < 2:
        raise ShapeError(f"simulated_log: expected t (K+1,) and x (K+1, n, 9) with K >= 1, got {t.shape}, "
                         f"{x.shape}")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ConfigError(f"--rate: expected a positive rate in Hz, got {rate_hz!r}")
    if not (math.isfinite(noise_m) and noise_m >= 0):
        raise ConfigError(f"--noise-mm: expected a noise level >= 0, got {noise_m * 1e3!r} mm")
    if isinstance(n_gaps, bool) or not isinstance(n_gaps, int | np.integer) or n_gaps < 0:
        raise ConfigError(f"--gaps: expected a number of gaps >= 0, got {n_gaps!r}")
    if not (math.isfinite(lead_in_s) and lead_in_s >= 0):
        raise ConfigError(f"--lead-in: expected a duration >= 0 s, got {lead_in_s!r}")
    t = t - t[0]
    n_lead = 0
    if lead_in_s > 0:
        if np.abs(x[0, :, 3:6]).max() > 1e-9:
            raise ConfigError("--lead-in: a hover lead-in needs a run that starts at rest (v = 0, A2), got "
                              f"|v| up to {np.abs(x[0, :, 3:6]).max():.3g} m/s at its first step")
        dt = float(t[1] - t[0])
        n_lead = int(math.ceil(lead_in_s / dt - 1e-9))  # whole run steps of hover
        t = np.concatenate([dt * np.arange(n_lead), t + n_lead * dt])
        x = np.concatenate([np.repeat(x[:1], n_lead, axis=0), x])
    run_start = float(t[n_lead])
    n_out = int(math.floor((t[-1] - t[0]) * rate_hz + 1e-6)) + 1
    tt = np.arange(n_out) / rate_hz
    p = CubicHermiteSpline(t, x[..., :3], x[..., 3:6], axis=0)(tt)
    att = CubicSpline(t, x[..., 6:9], axis=0)(tt)
    quat = rotations.quaternion_from_euler_zyx(att)
    p = p + rng.normal(0.0, noise_m, p.shape) if noise_m > 0 else p
    n = x.shape[1]
    missing = np.zeros((n_out, n), dtype=bool)
    lo_len = max(1, int(math.ceil(gap_s[0] * rate_hz - 1e-9)))
    hi_len = max(lo_len, int(math.floor(gap_s[1] * rate_hz + 1e-9)))
    margin_s = min(margin_s, 0.1 * float(tt[-1]))  # short runs (tests) keep a tenth at each end
    first = int(math.ceil(margin_s * rate_hz))
    gaps = []
    for _ in range(int(n_gaps)):
        for _attempt in range(1000):
            length = int(rng.integers(lo_len, hi_len + 1))
            last_start = n_out - first - length
            if last_start < first:
                raise ConfigError(f"--gaps: a run of {t[-1] - t[0]:g} s leaves no room for "
                                  f"{length / rate_hz:g} s "
                                  f"gaps {margin_s:g} s away from both ends")
            i = int(rng.integers(n))
            a = int(rng.integers(first, last_start + 1))
            if not missing[max(a - 1, 0):a + length + 1, i].any():  # keep gaps apart
                break
        else:
            raise ConfigError(f"--gaps: could not place {n_gaps} non-overlapping gaps")
        missing[a:a + length, i] = True
        gaps.append({"uav": i + 1, "start_s": float(tt[a]), "duration_s": length / rate_hz})
    gaps.sort(key=lambda g: (g["start_s"], g["uav"]))
    return SimulatedLog(t=tt, positions=p, quaternions=quat, missing=missing, gaps=gaps,
                        run_start_s=run_start)


def export_run_to_vicon(run_dir: str | Path, out_path: str | Path, *, format: str = "tracker",
                        noise_mm: float = 1.0, n_gaps: int = 3, seed: int = 0, rate_hz: float = 100.0,
                        resolution_mm: float | None = 1e-3, lead_in_s: float = 0.0,
                        subject_prefix: str = "cf") -> dict:
    """Write a saved run as a simulated Vicon export (subjects ``cf1..cfn``); returns its provenance.

    Parameters
    ----------
    run_dir : path
        Run directory written by ``repro simulate`` (``run.npz`` + ``meta.json``).
    out_path : path
        The CSV to write (parent directories are created).
    format : {"tracker", "nexus"}
        Tracker ``Objects`` (helical rad, mm) or Nexus ``Segments`` (helical deg, mm).
    noise_mm, n_gaps, seed, rate_hz, lead_in_s
        See :func:`simulated_log`; the generator is ``numpy.random.default_rng(seed)``.
    resolution_mm : float or None
        Positions are rounded to this [mm] before writing (default 1 um, far below the noise; it
        keeps the file about 20 % smaller than :func:`repro.io.vicon_write.write_vicon`'s 10 digits). None
        writes them at full write precision.
    """
    if format not in ("tracker", "nexus"):
        raise ConfigError(f"--format: expected 'tracker' or 'nexus', got {format!r}")
    res, meta = results.load_run(run_dir)
    if res.x.ndim != 3 or res.x.shape[-1] != 9:
        raise DataFormatError(f"{run_dir}: expected states x of shape (K+1, n, 9), got {res.x.shape}")
    rng = np.random.default_rng(seed)
    sim = simulated_log(res.t, res.x, rate_hz=rate_hz, noise_m=noise_mm * 1e-3, n_gaps=n_gaps, rng=rng,
                        lead_in_s=lead_in_s)
    if resolution_mm is not None:
        if not (math.isfinite(resolution_mm) and resolution_mm > 0):
            raise ConfigError(f"--resolution-mm: expected a positive resolution, got {resolution_mm!r}")
        sim.positions = np.round(sim.positions / (resolution_mm * 1e-3)) * (resolution_mm * 1e-3)
    names = [f"{subject_prefix}{i + 1}" for i in range(res.x.shape[1])]
    subjects: Mapping[str, tuple] = {nm: (sim.positions[:, i], sim.quaternions[:, i])
                                     for i, nm in enumerate(names)}
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    vicon_write.write_vicon(out_path, sim.t, subjects, rate_hz=rate_hz, format=format, missing_mask=sim.missing)
    return {
        "file": str(out_path),
        "simulated": True,
        "run_dir": str(run_dir),
        "scenario": meta.get("scenario"),
        "scenario_source": meta.get("source"),
        "digest": meta.get("digest"),
        "run_git_revision": meta.get("git_revision"),
        "git_revision": results.git_revision(),
        "format": format,
        "rate_hz": rate_hz,
        "noise_mm": noise_mm,
        "resolution_mm": resolution_mm,
        "n_gaps": n_gaps,
        "seed": seed,
        "lead_in_s": sim.run_start_s,
        "subjects": names,
        "frames": int(sim.t.size),
        "gaps": [{**g, "subject": names[g["uav"] - 1]} for g in sim.gaps],
        "interpolation": "positions: cubic Hermite of (p, v); Euler angles: not-a-knot cubic spline; "
                         "quaternions from ZYX Euler angles",
    }
