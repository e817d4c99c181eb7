"""Replay a motion-capture log of a formation flight (paper Sec. V, docs/scenarios.md#hardware-like, claim C19).

I/O edge module (it reads TOML and Vicon files, writes CSV/JSON, may use pandas); the numerical
core never imports it, and it never imports matplotlib (figures: :mod:`repro.plotting.replay_figures`).

What a replay does, in order:

1. **Parse** the Vicon export (:func:`repro.io.vicon.read_vicon`) and write ``trajectories.csv``
   (``time_s`` = frame / rate, missing samples empty) and ``gaps.csv``. Without a replay config
   that is all.
2. **Fill short gaps** (``max_interpolate_gap_s``; positions linear, orientations slerp); longer
   occlusions stay NaN throughout.
3. **Velocities** by a Savitzky-Golay derivative (``deriv=1``) of the *raw* 100 Hz positions,
   before any resampling. Window 0.25 s (25 samples at 100 Hz), order 2, by default. Why: for
   white position noise sigma, the centre-point derivative of an order-2 (equivalently order-1)
   fit over N samples has standard deviation ``sigma sqrt(12 / (N (N^2 - 1))) rate`` per axis:
   2.8 mm/s for sigma = 1 mm, N = 25, against ``sqrt(2) sigma rate`` = 141 mm/s for a finite
   difference of raw samples. Its bias is about ``w^2 / 40 |jerk|`` for a window of w seconds
   (1.6 mm/s per m/s^3). On the hardware-like run (docs/scenarios.md#hardware-like) with 1 mm noise, 0.25 s gave an RMS
   velocity error of 4.9 mm/s (3-D) after the first second and at most 12 mm/s during the start-up
   transient; 0.15 s doubles the noise, 0.35 s triples the start-up bias. C19's velocity tolerance
   is 0.02 m/s, four times that noise. The filter runs over positions bridged linearly across
   the remaining (long) gaps, and the velocities inside them are then set to NaN again: an edge
   fit at each side of a gap is biased, and the open-loop reference models of step 8 never forget
   a velocity bias (:func:`savgol_derivative` itself filters each contiguous run on its own,
   ``mode="interp"`` at the edges).
4. **Attitude**: quaternions -> ZYX Euler angles ``(phi, theta, psi)`` (R = Rz Ry Rx, as
   :mod:`repro.core.dynamics`), yaw unwrapped in time. A markers-only export has no orientation; then
   roll and pitch are the flat attitude (:func:`repro.core.flatness.flat_attitude`) of the
   Savitzky-Golay acceleration with yaw 0, and the summary says so.
5. **Align** time to the start of the formation flight (``start``: ``"auto"`` or seconds after the
   first frame). ``"auto"``: let s(t) be the root UAV's velocity along v*/|v*| (the mean over the
   root component if it has several UAVs). Find the first time s exceeds
   ``start_speed_fraction |v*|`` and stays above it for ``start_hold_s``; the start is the last
   sample at or before it with s <= ``start_rest_fraction |v*|`` (the moment the root left rest).
   If s never exceeds the threshold (or v* = 0) the log start is used and the summary says why.
   The root is the UAV every other one is reachable from (Assumption 3.1): in the consensus law
   it is the only UAV whose motion is v* alone, so its departure marks the start of the mission.
6. **Resample** positions, velocities and angles linearly to the control grid
   ``t_start + k h``; a grid point between two samples of which one is missing stays NaN, so
   long gaps stay NaN. Velocities are first averaged over one control period
   (:func:`interval_average`, a boxcar of h x rate samples whose zeros sit at multiples of 1/h):
   the reference model sums h v[k], and without the average the derivative filter's noise near
   20 Hz aliased to zero frequency in that sum (1 mm noise: z_v off by 0.02 m/s after 30 s).
7. **Metrics** through :func:`repro.core.analysis.run_metrics` (the same code as simulated runs, with
   z = None) and C19's numbers (:func:`c19_numbers`).
8. **Controller replay**, open loop: at every grid step the logged states of all UAVs go into
   :class:`repro.sim.simulate.Swarm` exactly as simulated measurements would (each UAV perceives its
   neighbours, computes its own u_f, builds its horizon reference from its own reference model and
   solves its NMPC, warm-started from its previous plan); each reference model then advances with
   its own u_f. What the controller *would have commanded* is recorded with its solver statistics
   and the number of active constraints per family (QP duals above :data:`ACTIVE_DUAL_TOL`),
   and the commanded tilt is compared with the logged attitude (and with the attitude reference
   the logged attitude implies through (1c)-(1d)). In an open loop an error in the reference
   velocity never decays (z_v integrates u_f, and the logged velocities do not respond to z): an
   estimate whose integral is off by 1 mm puts z_v off by 2 gamma x 1 mm = 4 mm/s, and z then
   drifts 0.12 m in 30 s away from a flight that followed its own reference. Hence:

   - ``reference_init = "fit"`` (default): z[0], z_v[0] are fitted so that the replayed references
     follow the logged positions best over the first ``reference_fit_s`` seconds
     (:func:`fit_reference_start`); a start found to within one frame (10 ms) would otherwise
     already put z_v[0] off by each UAV's start-up acceleration x 10 ms. ``"rest"``: z = p,
     z_v = 0 (A2, exact when the start is exact); ``"logged"``: z = p, z_v = v.
   - ``reference_resync_s`` > 0 re-anchors every reference model to the logged state every so many
     seconds (0 = never, the literal open loop). The summary reports the drift max ||z - p||.
   - A step at which some UAV's state is missing is skipped (no NMPC solve, NaN in the outputs);
     over it the reference models advance with u_f from states bridged linearly across the gap.

Outputs of :func:`write_replay`: ``trajectories.csv``, ``gaps.csv``, ``metrics.csv``,
``controller_replay.csv`` and ``summary.json``.

The module also writes *simulated* logs (:func:`simulated_log`, :func:`export_run_to_vicon`): a
saved run's states interpolated to the mocap rate (positions by cubic Hermite interpolation of
the logged positions and velocities, Euler angles by a not-a-knot cubic spline), with Gaussian
position noise and occlusion gaps, written as a Vicon Tracker or Nexus file.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.interpolate import CubicHermiteSpline, CubicSpline
from scipy.signal import savgol_filter

from repro.core import analysis, flatness, reference
from repro.core.analysis import RunMetrics
from repro.core.topology import Digraph
from repro.errors import ConfigError, DataFormatError, ShapeError
from repro.io import results, vicon
from repro.io.config import Scenario
from repro.io.replay_config import ReplayConfig, ReplayOptions, load_replay_config

__all__ = [
    "C19_TIME_S",
    "C19_EPS_F_PER_EDGE_M",
    "C19_EPS_V_MPS",
    "ACTIVE_DUAL_TOL",
    "CONSTRAINT_FAMILIES",
    "ReplayOptions",
    "ReplayConfig",
    "ReplayStates",
    "ControllerReplay",
    "ReplayResult",
    "SimulatedLog",
    "load_replay_config",
    "subject_mapping",
    "euler_zyx_to_quaternion",
    "quaternion_to_euler_zyx",
    "savgol_window_samples",
    "savgol_derivative",
    "interval_average",
    "resample",
    "flight_start",
    "replay_states",
    "replay_metrics",
    "c19_numbers",
    "controller_replay",
    "bridge_gaps",
    "reference_init_mode",
    "fit_reference_start",
    "reference_drift",
    "replay",
    "write_replay",
    "simulated_log",
    "export_run_to_vicon",
]

C19_TIME_S = 28.0
"""C19 (docs/claims.md) is checked at 28 s after the start (the paper's second snapshot)."""
C19_EPS_F_PER_EDGE_M = 0.05
"""C19: eps_f(28 s) / |E| below this [m]."""
C19_EPS_V_MPS = 0.02
"""C19: every eps_v^i(28 s) below this [m/s]."""
C19_SEARCH_S = 0.5
"""If a UAV is occluded at 28 s, C19 uses the nearest complete sample within this many seconds."""

ACTIVE_DUAL_TOL = 10.0
"""A QP row counts as active when its OSQP dual |y| exceeds this many times ``solver.eps_abs``
(1e-4 with the default 1e-5). OSQP stops when the dual residual is about eps_abs, so a smaller
dual cannot be told from zero. On 120 steps of the hardware-like run, of the input-bound duals 91 %
were below 1e-9, 6.6 % in (1e-9, 1e-6], 0.6 % in (1e-6, 1e-3] and 1.7 % (the clearly active ones)
above 1e-3."""
CONSTRAINT_FAMILIES = ("inputs", "area", "speed", "obstacle", "reciprocal")
"""QP row blocks of :mod:`repro.core.qp` whose activity the controller replay counts."""

#: trajectories.csv / gaps.csv, written for every replay
TRAJECTORIES_FILE = "trajectories.csv"
GAPS_FILE = "gaps.csv"
METRICS_FILE = "metrics.csv"
CONTROLLER_FILE = "controller_replay.csv"
SUMMARY_FILE = "summary.json"
MARKERS_FILE = "markers.csv"
RIGID_BODIES_FILE = "rigid_bodies.csv"


def subject_mapping(cfg: ReplayConfig, log_subjects: Sequence[str]) -> list[str]:
    """Vicon subjects of UAV 1..n, checked against the subjects of a log.

    Raises
    ------
    ConfigError
        Naming the config file, the ``subjects.<name>`` key and the subjects the log has.
    """
    have = list(log_subjects)
    for uid, name in enumerate(cfg.subjects, start=1):
        if name not in have:
            raise ConfigError(f"{cfg.source}: subjects.{name}: expected a subject of the log for UAV {uid}, "
                              f"but the log has only {have}")
    return list(cfg.subjects)


# --------------------------------------------------------------------------------------------------
# Numerics (pure numpy/scipy; vectorised over leading axes)


def euler_zyx_to_quaternion(angles) -> np.ndarray:
    """Quaternions ``(w, x, y, z)``, w >= 0, of ZYX Euler angles: R = Rz(psi) Ry(theta) Rx(phi).

    Parameters
    ----------
    angles : array_like, shape (..., 3)
        ``(phi, theta, psi)`` [rad], the attitude states of :mod:`repro.core.dynamics` (choice A1, docs/errata.md#a1).

    Returns
    -------
    ndarray, shape (..., 4)
    """
    a = np.asarray(angles, dtype=float)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ShapeError(f"euler_zyx_to_quaternion: expected angles of shape (..., 3), got {a.shape}")
    cf, sf = np.cos(a[..., 0] / 2), np.sin(a[..., 0] / 2)
    ct, st = np.cos(a[..., 1] / 2), np.sin(a[..., 1] / 2)
    cp, sp = np.cos(a[..., 2] / 2), np.sin(a[..., 2] / 2)
    q = np.stack([cf * ct * cp + sf * st * sp,
                  sf * ct * cp - cf * st * sp,
                  cf * st * cp + sf * ct * sp,
                  cf * ct * sp - sf * st * cp], axis=-1)
    return np.where(q[..., :1] < 0, -q, q)


def quaternion_to_euler_zyx(q) -> np.ndarray:
    """ZYX Euler angles ``(phi, theta, psi)`` [rad] of quaternions ``(w, x, y, z)`` (any norm > 0).

    Inverse of :func:`euler_zyx_to_quaternion` for |theta| < pi/2: phi, psi in (-pi, pi],
    theta in [-pi/2, pi/2]. NaN rows stay NaN.

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 3)
    """
    q = np.asarray(q, dtype=float)
    if q.ndim == 0 or q.shape[-1] != 4:
        raise ShapeError(f"quaternion_to_euler_zyx: expected quaternions of shape (..., 4), got {q.shape}")
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    phi = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    psi = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([phi, theta, psi], axis=-1)


def savgol_window_samples(window_s: float, rate_hz: float, order: int) -> int:
    """Odd number of samples of a Savitzky-Golay window of about ``window_s`` seconds.

    ``round(window_s * rate_hz)``, made odd by adding one; 25 for 0.25 s at 100 Hz.

    Raises
    ------
    ConfigError
        If that is not more than ``order + 1`` samples (the fit would interpolate the noise).
    """
    w = int(round(window_s * rate_hz))
    w += 1 - w % 2
    if w < order + 2:
        raise ConfigError(f"replay.savgol_window_s: {window_s:g} s at {rate_hz:g} Hz is {w} samples; "
                          f"expected at least savgol_order + 2 = {order + 2}")
    return w


def savgol_derivative(values, rate_hz: float, window_s: float, order: int, deriv: int = 1) -> np.ndarray:
    """Savitzky-Golay derivative along time of uniformly sampled data with missing samples.

    Parameters
    ----------
    values : array_like, shape (T, ...)
        Samples at ``rate_hz`` (e.g. positions (T, S, 3) [m]); NaN marks a missing sample. A time
        step is taken as missing for a column group when any entry of its last axis is NaN.
    rate_hz : float
        Sample rate [Hz].
    window_s : float
        Window length [s] (:func:`savgol_window_samples`).
    order : int
        Polynomial order.
    deriv : int
        1 for velocities, 2 for accelerations.

    Returns
    -------
    ndarray, shape (T, ...)
        Derivative [unit / s^deriv]; NaN at missing samples and in runs too short to fit.
    """
    a = np.asarray(values, dtype=float)
    if a.ndim < 2:
        raise ShapeError(f"savgol_derivative: expected values of shape (T, ..., d), got {a.shape}")
    w = savgol_window_samples(window_s, rate_hz, order)
    T = a.shape[0]
    flat = a.reshape(T, -1, a.shape[-1])  # (T, G, d): groups share one missing mask
    out = np.full_like(flat, np.nan)
    present = np.isfinite(flat).all(axis=-1)
    for g in range(flat.shape[1]):
        edges = np.diff(np.concatenate([[0], present[:, g].astype(np.int8), [0]]))
        for s0, s1 in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
            length = s1 - s0
            win = min(w, length - (1 - length % 2))  # the longest odd window the run holds
            if win < order + 2:
                continue
            out[s0:s1, g] = savgol_filter(flat[s0:s1, g], win, order, deriv=deriv, delta=1.0 / rate_hz,
                                          axis=0, mode="interp")
    return out.reshape(a.shape)


def interval_average(values, width: int) -> np.ndarray:
    """Centred moving average over ``width`` samples along axis 0, ignoring NaN (NaN only where all are).

    An odd ``width`` is a boxcar; an even one the trapezoid [1/2, 1, ..., 1, 1/2] / width. Either
    has zeros at multiples of rate / width, i.e. of 1/h when ``width = h * rate``: decimating the
    result to the control grid cannot alias noise near those frequencies to zero frequency.

    Parameters
    ----------
    values : array_like, shape (T, ...)
    width : int
        Samples per control period, >= 1 (1 returns a copy).
    """
    a = np.asarray(values, dtype=float)
    if width <= 1:
        return a.copy()
    kernel = np.ones(width) if width % 2 else np.concatenate([[0.5], np.ones(width - 1), [0.5]])
    half = kernel.size // 2
    ok = np.isfinite(a)
    filled = np.where(ok, a, 0.0)
    num = np.zeros_like(a)
    den = np.zeros_like(a)
    T = a.shape[0]
    for j, w in enumerate(kernel):
        shift = j - half  # output k averages inputs k + shift
        lo, hi = max(0, -shift), min(T, T - shift)
        num[lo:hi] += w * filled[lo + shift:hi + shift]
        den[lo:hi] += w * ok[lo + shift:hi + shift]
    out = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
    out[~ok] = np.nan  # a missing sample stays missing
    return out


def resample(t, values, t_grid) -> np.ndarray:
    """Linear interpolation along time that keeps gaps: NaN wherever a bracketing sample is NaN.

    Parameters
    ----------
    t : array_like, shape (T,)
        Increasing sample times [s].
    values : array_like, shape (T, ...)
    t_grid : array_like, shape (K,)
        Query times [s]; outside [t[0], t[-1]] the result is NaN.

    Returns
    -------
    ndarray, shape (K, ...)
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(values, dtype=float)
    tg = np.asarray(t_grid, dtype=float)
    if t.ndim != 1 or v.shape[:1] != t.shape or t.size < 2:
        raise ShapeError(f"resample: expected t (T,), T >= 2, and values (T, ...), got {t.shape} and "
                         f"{v.shape}")
    span = 1e-9 * max(1.0, abs(t[-1]))  # grid times computed as t0 + k h may miss t[-1] by rounding
    j = np.clip(np.searchsorted(t, tg, side="right") - 1, 0, t.size - 2)
    frac = (tg - t[j]) / (t[j + 1] - t[j])
    frac = np.where(np.abs(frac) < 1e-9, 0.0, np.where(np.abs(frac - 1) < 1e-9, 1.0, frac))
    shape = (-1,) + (1,) * (v.ndim - 1)
    f = frac.reshape(shape)
    lo, hi = v[j], v[j + 1]
    out = np.where(f == 0.0, lo, np.where(f == 1.0, hi, (1 - f) * lo + f * hi))
    outside = (tg < t[0] - span) | (tg > t[-1] + span)
    out[outside] = np.nan
    return out


def flight_start(t, v_root, v_star, opts: ReplayOptions) -> tuple[float, str]:
    """Start of the formation flight on the log's time axis (module docstring, step 5).

    Parameters
    ----------
    t : array_like, shape (T,)
        Log times [s] (from the first frame).
    v_root : array_like, shape (T, 3)
        Root UAV velocity [m/s] (NaN where missing).
    v_star : array_like, shape (3,)
        Desired group velocity [m/s].
    opts : ReplayOptions

    Returns
    -------
    t_start : float
        [s].
    rule : str
        How it was found (goes into the summary).
    """
    t = np.asarray(t, dtype=float)
    if opts.start != "auto":
        start = float(opts.start)
        if not t[0] - 1e-9 <= start < t[-1]:
            raise ConfigError(f"replay.start: expected a time inside the log [{t[0]:g}, {t[-1]:g}) s, "
                              f"got {start:g}")
        return start, f"configured start {start:g} s"
    vs = np.asarray(v_star, dtype=float)
    speed = float(np.linalg.norm(vs))
    if speed == 0.0:
        return float(t[0]), "log start (v* = 0, so the root's departure is undefined)"
    along = np.asarray(v_root, dtype=float) @ (vs / speed)
    above = np.nan_to_num(along, nan=-np.inf) > opts.start_speed_fraction * speed
    dt = float(np.median(np.diff(t)))
    hold = max(1, int(math.ceil(opts.start_hold_s / dt - 1e-9)))
    if above.size >= hold:
        run = np.convolve(above.astype(np.int64), np.ones(hold, dtype=np.int64), mode="valid") == hold
        cross = np.flatnonzero(run)
    else:
        cross = np.array([], dtype=np.int64)
    if cross.size == 0:
        return float(t[0]), (f"log start (the root's speed along v* never exceeded "
                             f"{opts.start_speed_fraction:g} |v*| for {opts.start_hold_s:g} s)")
    i = int(cross[0])
    rest = np.flatnonzero(np.nan_to_num(along[: i + 1], nan=np.inf) <= opts.start_rest_fraction * speed)
    if rest.size == 0:
        return float(t[0]), (f"log start (the root already moved at {along[0]:.3g} m/s along v* at the "
                             "first sample)")
    j = int(rest[-1])
    return float(t[j]), (f"auto: root left rest (<= {opts.start_rest_fraction:g} |v*|) at {t[j]:.3f} s, "
                         f"exceeded {opts.start_speed_fraction:g} |v*| for {opts.start_hold_s:g} s from "
                         f"{t[i]:.3f} s")


# --------------------------------------------------------------------------------------------------
# Log -> states on the control grid


@dataclass
class ReplayStates:
    """A log as states on the control grid, in the toolkit's conventions (duck-types a SimResult).

    Attributes
    ----------
    t : (K+1,)  time since the start of the formation flight [s], multiples of h
    x : (K+1, n, 9)  ``[p, v, phi, theta, psi]`` per UAV (NaN inside long gaps)
    x_bridged : (K+1, n, 9)  the same with interior gaps bridged linearly (controller replay only)
    phase : (K+1,)  index of the active phase
    t_start : float  start on the log's time axis (seconds from the first frame)
    start_rule : str
    subjects : tuple of str  Vicon subject of UAV 1..n
    attitude_source : str  ``"log"`` (orientations measured) or ``"flatness"`` (markers only)
    implied_tilt_ref : (K+1, n, 2)  ``(phi + tau phi_dot) / K`` and the same for theta: the attitude
        references the logged attitude implies through (1c)-(1d) (NaN without orientations)
    raw_t : (T,)  log times (from the first frame) [s]
    raw_p, raw_v : (T, n, 3)  gap-filled positions and their Savitzky-Golay velocities at the log rate
    """

    t: np.ndarray
    x: np.ndarray
    x_bridged: np.ndarray
    phase: np.ndarray
    t_start: float
    start_rule: str
    subjects: tuple[str, ...]
    attitude_source: str
    implied_tilt_ref: np.ndarray
    raw_t: np.ndarray
    raw_p: np.ndarray
    raw_v: np.ndarray
    rate_hz: float
    z: None = None  # a log has no reference model (analysis.run_metrics takes z = None)
    z_v: None = None

    @property
    def valid(self) -> np.ndarray:
        """(K+1, n) bool: the UAV's state is known at that step."""
        return np.isfinite(self.x).all(axis=-1)


def _root_indices(s: Scenario) -> np.ndarray:
    roots = Digraph.from_edges(s.n_agents, s.phases[0].edges).roots()
    return roots if roots.size else np.arange(s.n_agents)


def replay_states(log: vicon.ViconLog, cfg: ReplayConfig) -> ReplayStates:
    """States on the control grid from a log (module docstring, steps 2-6).

    Raises
    ------
    ConfigError
        If a subject of the config is not in the log, or ``replay.start`` lies outside it.
    DataFormatError
        If the log is shorter than one control period after the start.
    """
    s, o = cfg.scenario, cfg.options
    names = subject_mapping(cfg, log.subjects)
    filled = vicon.interpolate_gaps(log, o.max_interpolate_gap_s) if o.max_interpolate_gap_s > 0 else log
    t, pos, quat = filled.to_arrays(from_t0=True)
    order = [list(log.subjects).index(nm) for nm in names]
    pos, quat = pos[:, order], quat[:, order]
    rate = float(log.rate_hz)
    # Savitzky-Golay over positions bridged linearly across the remaining (long) gaps, then masked
    # again: edge fits at each side of a gap would bias the velocities there, and an open-loop
    # reference model (controller replay) never forgets a velocity bias (a 0.29 s gap during the
    # pole avoidance of the shipped log drifted UAV 5's reference by 3 m in 17 s without this)
    present = np.isfinite(pos).all(axis=-1)
    pos_b = bridge_gaps(t, pos)
    vel_b = savgol_derivative(pos_b, rate, o.savgol_window_s, o.savgol_order)
    vel = np.where(present[..., None], vel_b, np.nan)
    params = s.model.params()
    has_att = np.isfinite(quat).all(axis=-1)
    if has_att.any():
        att = quaternion_to_euler_zyx(quat)
        att[..., 2] = _unwrap_nan(att[..., 2])
        att[~has_att] = np.nan
        att_rate = savgol_derivative(att[..., :2], rate, o.savgol_window_s, o.savgol_order)
        implied = np.stack([(att[..., 0] + params.tau_phi * att_rate[..., 0]) / params.k_phi,
                            (att[..., 1] + params.tau_theta * att_rate[..., 1]) / params.k_theta], axis=-1)
        source = "log"
    else:  # markers only: tilt from the flat attitude of the measured acceleration (yaw 0)
        acc = savgol_derivative(pos_b, rate, o.savgol_window_s, o.savgol_order, deriv=2)
        flat = flatness.flat_attitude(acc, vel_b, np.zeros(acc.shape[:-1]), params)
        att = np.stack([flat.phi, flat.theta, np.zeros_like(flat.phi)], axis=-1)
        att[~present] = np.nan
        implied = np.full(att.shape[:-1] + (2,), np.nan)
        source = "flatness"

    roots = _root_indices(s)
    v_root = np.nanmean(vel[:, roots], axis=1) if roots.size > 1 else vel[:, roots[0]]
    t_start, rule = flight_start(t, v_root, s.scenario.v_star, o)
    h = s.nmpc.h
    K = int(math.floor((t[-1] - t_start) / h + 1e-9))
    if K < 1:
        raise DataFormatError(f"{log.source}: expected at least one control period ({h:g} s) of log after "
                              f"the start at {t_start:g} s, got {t[-1] - t_start:g} s")
    tk = np.arange(K + 1) * h
    grid = t_start + tk
    # velocities are averaged over one control period before decimation (interval_average): the
    # reference model sums h v[k], and without it 1 mm noise aliased into a 0.02 m/s drift of z_v
    width = int(round(h * rate))
    x = np.concatenate([resample(t, pos, grid), resample(t, interval_average(vel, width), grid),
                        resample(t, att, grid)], axis=-1)
    x[~np.isfinite(x).all(axis=-1)] = np.nan
    x_bridged = np.concatenate([resample(t, pos_b, grid), resample(t, interval_average(vel_b, width), grid),
                                resample(t, bridge_gaps(t, att), grid)], axis=-1)
    x_bridged[~np.isfinite(x_bridged).all(axis=-1)] = np.nan
    phase = np.array([s.phase_at(float(tt)) for tt in tk], dtype=np.int64)
    return ReplayStates(t=tk, x=x, x_bridged=x_bridged, phase=phase, t_start=t_start, start_rule=rule,
                        subjects=tuple(names),
                        attitude_source=source, implied_tilt_ref=resample(t, implied, grid), raw_t=t,
                        raw_p=pos, raw_v=vel, rate_hz=rate)


def _unwrap_nan(a: np.ndarray) -> np.ndarray:
    """np.unwrap along axis 0 of (T, n) angles, skipping NaN samples."""
    out = a.copy()
    for i in range(a.shape[1]):
        ok = np.isfinite(a[:, i])
        if ok.any():
            out[ok, i] = np.unwrap(a[ok, i])
    return out


def replay_metrics(cfg: ReplayConfig, states: ReplayStates) -> RunMetrics:
    """The paper's metrics of the replayed states (:func:`repro.core.analysis.run_metrics`, z = None)."""
    return analysis.run_metrics(cfg.scenario, states.t, states.x, None, None, states.phase)


def _nan_min(a) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.min()) if a.size else None


def c19_numbers(cfg: ReplayConfig, states: ReplayStates, m: RunMetrics, at: float = C19_TIME_S) -> dict:
    """What claim C19 (docs/claims.md) needs, from a replay: values at ``at`` seconds and over the flight.

    At ``at`` [s] after the start (or the nearest complete sample within :data:`C19_SEARCH_S`):
    eps_f / |E| and max_i eps_v^i. Over the whole replay: the largest excursion outside the
    position box [p_min, p_max] (the flying bounds, 0.2-0.3 m inside the room's walls), min d_im
    and min d_ij. ``holds`` applies C19's tolerances (:data:`C19_EPS_F_PER_EDGE_M`,
    :data:`C19_EPS_V_MPS`, no box excursion, d_im > 0).
    """
    s = cfg.scenario
    ok = states.valid.all(axis=1) & np.isfinite(m.eps_f)
    near = np.flatnonzero(ok & (np.abs(states.t - at) <= C19_SEARCH_S + 1e-9))
    p = states.x[..., :3]
    lo, hi = np.asarray(s.scenario.p_min), np.asarray(s.scenario.p_max)
    excursion = np.nanmax(np.concatenate([(lo - p).reshape(-1, 3), (p - hi).reshape(-1, 3)]), initial=-np.inf)
    out: dict = {
        "time_s": at,
        "box_excursion_m": float(max(excursion, 0.0)),
        "inside_box": bool(excursion <= 0.0),
        "min_dim_m": _nan_min(m.min_dim),
        "min_dij": _nan_min(m.min_dij),
        "tolerances": {"eps_f_per_edge_m": C19_EPS_F_PER_EDGE_M, "eps_v_mps": C19_EPS_V_MPS},
    }
    if near.size == 0:
        out.update(evaluated_at_s=None, eps_f_per_edge_m=None, max_eps_v_mps=None, eps_v_mps=None,
                   holds=False,
                   note=f"no complete sample within {C19_SEARCH_S:g} s of {at:g} s")
        return out
    k = int(near[np.argmin(np.abs(states.t[near] - at))])
    eps_v = m.eps_v[k]
    min_dim = out["min_dim_m"]
    out.update(
        evaluated_at_s=float(states.t[k]),
        eps_f_per_edge_m=float(m.eps_f_per_edge[k]),
        max_eps_v_mps=float(np.max(eps_v)),
        eps_v_mps=[float(e) for e in eps_v],
        holds=bool(m.eps_f_per_edge[k] < C19_EPS_F_PER_EDGE_M and np.max(eps_v) < C19_EPS_V_MPS
                   and out["inside_box"] and (min_dim is None or min_dim > 0.0)),
    )
    return out


# --------------------------------------------------------------------------------------------------
# Open-loop controller replay


@dataclass
class ControllerReplay:
    """What each UAV's controller would have commanded at every logged step (open loop).

    ``t`` (K,); per step and UAV: ``u`` (K, n, 4), ``u_f`` (K, n, 3), the reference model ``z``,
    ``z_v`` (K+1, n, 3), ``status`` (K, n) int codes of :class:`repro.solvers.QPStatus` (-1: step
    skipped), ``iterations``, ``solve_time_s``, ``max_slack``, ``n_reciprocal``, ``failed``,
    ``fallback``, ``active`` (K, n, 5) active rows per :data:`CONSTRAINT_FAMILIES` (-1 where the
    duals are unknown: skipped steps and fallback solves), ``skipped`` (K,) bool.
    """

    t: np.ndarray
    u: np.ndarray
    u_f: np.ndarray
    z: np.ndarray
    z_v: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    solve_time_s: np.ndarray
    max_slack: np.ndarray
    n_reciprocal: np.ndarray
    failed: np.ndarray
    fallback: np.ndarray
    active: np.ndarray
    skipped: np.ndarray

    @property
    def commanded_tilt(self) -> np.ndarray:
        """(K, n) angle of the commanded thrust axis from vertical, acos(cos phi_ref cos theta_ref) [rad]."""
        return _tilt(self.u[..., 1], self.u[..., 2])


def reference_drift(c: ControllerReplay, states: ReplayStates) -> np.ndarray:
    """(K+1, n) distance ||z_i - p_i|| [m] between each replayed reference model and the logged position."""
    return np.linalg.norm(c.z - states.x[: c.z.shape[0], :, :3], axis=-1)


def _tilt(phi, theta) -> np.ndarray:
    return np.arccos(np.clip(np.cos(phi) * np.cos(theta), -1.0, 1.0))


def _active_counts(controller, b: int, tol: float) -> np.ndarray:
    """Active rows per constraint family of batch member ``b``'s last QP, from its OSQP duals."""
    y = controller._y[b]  # RTIController keeps the duals for its warm start; None after a fallback
    if y is None:
        return np.full(len(CONSTRAINT_FAMILIES), -1)
    blocks = controller.layout.row_blocks
    return np.array([int(np.sum(np.abs(y[blocks[f]]) > tol)) for f in CONSTRAINT_FAMILIES])


def bridge_gaps(t, x) -> np.ndarray:
    """States with every interior gap of each UAV filled by linear interpolation in time.

    Only the reference models of the controller replay use these (they need u_f at every step);
    metrics and figures keep the gaps. Gaps at either end stay NaN.

    Parameters
    ----------
    t : array_like, shape (K+1,)
    x : array_like, shape (K+1, n, d)
    """
    out = np.array(x, dtype=float, copy=True)
    for i in range(out.shape[1]):
        ok = np.isfinite(out[:, i]).all(axis=-1)
        if ok.all() or ok.sum() < 2:
            continue
        idx = np.flatnonzero(ok)
        inner = ~ok & (np.arange(ok.size) > idx[0]) & (np.arange(ok.size) < idx[-1])
        for c in range(out.shape[2]):
            out[inner, i, c] = np.interp(t[inner], t[idx], out[idx, i, c])
    return out


def _formation_input(s: Scenario, phase: int, x: np.ndarray) -> np.ndarray:
    ph = s.phases[phase]
    return reference.formation_input(x[:, :3], x[:, 3:6], ph.offsets_array(), ph.adjacency(s.n_agents),
                                     s.law.gamma, s.scenario.v_star, s.law.law)


def reference_init_mode(cfg: ReplayConfig) -> str:
    """The reference-model initialisation used: ``reference_init``, except that "fit" needs u_f to
    depend on measured states only (``law.source = "measured"``) and falls back to "rest"."""
    mode = cfg.options.reference_init
    return "rest" if mode == "fit" and cfg.scenario.law.source != "measured" else mode


def fit_reference_start(cfg: ReplayConfig, states: ReplayStates,
                        first: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Initial reference states ``(z0, z_v0)`` (n, 3) that make the replayed references follow the log best.

    With ``law.source = "measured"`` u_f[k] depends on the logged states only, so the reference
    model (eq. 3) started at step ``first`` from (z0, z_v0) is ``z_k = z0 + tau_k z_v0 + zeta_k``,
    tau_k = (k - first) h, where zeta is the model started from zero. Per UAV and axis, (z0, z_v0)
    is the least-squares fit of ``p_k - zeta_k`` over the first ``reference_fit_s`` seconds (up to
    the first incomplete step): the reference the flight tracked, assuming it tracked it (the
    NMPC's tracking error, a few mm here, is what the fit cannot see). Needed because an open-loop
    reference never forgets an error in z_v0, and a start found to within one frame (10 ms) already
    puts z_v0 off by a UAV's start-up acceleration x 10 ms.
    """
    s = cfg.scenario
    h = s.nmpc.h
    x = states.x_bridged
    K = x.shape[0] - 1
    last = min(K, first + max(2, int(round(cfg.options.reference_fit_s / h))))
    complete = np.isfinite(x[first:last + 1]).all(axis=(1, 2))
    if not complete.all():
        last = first + int(np.argmin(complete)) - 1
    if last - first < 2:
        return x[first, :, :3].copy(), np.zeros((x.shape[1], 3))
    u_f = np.empty((last - first, x.shape[1], 3))
    for k in range(first, last):
        u_f[k - first] = _formation_input(s, int(states.phase[k]), x[k])
    zeta = np.zeros((last - first + 1, x.shape[1], 3))
    zeta_v = np.zeros_like(zeta)
    for j in range(last - first):
        zeta[j + 1], zeta_v[j + 1] = reference.reference_step(zeta[j], zeta_v[j], u_f[j], h)
    tau = np.arange(last - first + 1) * h
    design = np.stack([np.ones_like(tau), tau], axis=1)  # (m, 2)
    target = (x[first:last + 1, :, :3] - zeta).reshape(tau.size, -1)
    coef, *_ = np.linalg.lstsq(design, target, rcond=None)
    return coef[0].reshape(-1, 3), coef[1].reshape(-1, 3)


def controller_replay(cfg: ReplayConfig, states: ReplayStates, backend_factory,
                      progress: Callable[[int, int], None] | None = None) -> ControllerReplay:
    """Feed the logged states into every UAV's reference model and NMPC (module docstring, step 8).

    Parameters
    ----------
    cfg : ReplayConfig
    states : ReplayStates
    backend_factory : callable
        QP backend factory (:func:`repro.solvers.make_backend`).
    progress : callable ``(k, K)``, optional
    """
    from repro.core.status import STATUS_CODES
    from repro.sim.simulate import Swarm

    s = cfg.scenario
    n, h, K = s.n_agents, s.nmpc.h, states.x.shape[0] - 1
    swarm = Swarm(s, backend_factory)
    x = states.x
    z = np.full((K + 1, n, 3), np.nan)
    z_v = np.full((K + 1, n, 3), np.nan)
    first = int(np.argmax(states.valid.all(axis=1))) if states.valid.all(axis=1).any() else K + 1
    init = reference_init_mode(cfg)
    if first <= K:  # the reference model starts at the first complete logged state
        if init == "fit":
            z[first], z_v[first] = fit_reference_start(cfg, states, first)
        else:
            z[first] = x[first, :, :3]
            z_v[first] = x[first, :, 3:6] if init == "logged" else 0.0
    u = np.full((K, n, 4), np.nan)
    u_f = np.full((K, n, 3), np.nan)
    stat = {"status": np.full((K, n), -1, np.int8), "iterations": np.zeros((K, n), np.int64),
            "solve_time_s": np.zeros((K, n)), "max_slack": np.full((K, n), np.nan),
            "n_reciprocal": np.zeros((K, n), np.int64), "failed": np.zeros((K, n), bool),
            "fallback": np.zeros((K, n), bool)}
    active = np.full((K, n, len(CONSTRAINT_FAMILIES)), -1, np.int64)
    skipped = np.ones(K, dtype=bool)
    resync = int(round(cfg.options.reference_resync_s / h)) if cfg.options.reference_resync_s > 0 else 0
    last_u_f = np.zeros((n, 3))
    dual_tol = ACTIVE_DUAL_TOL * s.solver.eps_abs
    bridged = states.x_bridged
    for k in range(K):
        if k < first:
            continue
        if resync and k > first and (k - first) % resync == 0 and np.isfinite(x[k]).all():
            z[k], z_v[k] = x[k, :, :3], x[k, :, 3:6]
        if not np.isfinite(x[k]).all():  # somebody occluded: no NMPC step; u_f from the bridged states
            uf = _formation_input(s, int(states.phase[k]), bridged[k]) if np.isfinite(bridged[k]).all() \
                else last_u_f
            z[k + 1], z_v[k + 1] = reference.reference_step(z[k], z_v[k], uf, h)
            last_u_f = uf
        else:
            u[k], u_f[k], stats, _ = swarm.step(k, int(states.phase[k]), x[k], z[k], z_v[k])
            skipped[k] = False
            stat["status"][k] = [STATUS_CODES[st] for sts in stats for st in sts.status]
            for name in ("iterations", "solve_time_s", "max_slack", "n_reciprocal", "failed", "fallback"):
                stat[name][k] = np.concatenate([getattr(sts, name) for sts in stats])
            if swarm.batched:
                active[k] = [_active_counts(swarm.controllers[0], i, dual_tol) for i in range(n)]
            else:
                active[k] = [_active_counts(c, 0, dual_tol) for c in swarm.controllers]
            z[k + 1], z_v[k + 1] = reference.reference_step(z[k], z_v[k], u_f[k], h)
            last_u_f = u_f[k]
        if progress is not None:
            progress(k + 1, K)
    return ControllerReplay(t=states.t[:-1].copy(), u=u, u_f=u_f, z=z, z_v=z_v, active=active,
                            skipped=skipped,
                            **stat)


# --------------------------------------------------------------------------------------------------
# The whole replay and its files


@dataclass
class ReplayResult:
    """Everything a replay computed (``config``, ``states``, ``metrics``, ``controller``: None without a
    config; ``controller`` also None when the controller replay was not asked for)."""

    log: vicon.ViconLog
    config: ReplayConfig | None = None
    states: ReplayStates | None = None
    metrics: RunMetrics | None = None
    controller: ControllerReplay | None = None
    summary: dict = field(default_factory=dict)


def replay(log_path: str | Path, config: str | Path | ReplayConfig | None = None, *,
           controller: bool = True, backend_factory=None,
           progress: Callable[[int, int], None] | None = None) -> ReplayResult:
    """Read a log and, given a replay config, compute states, metrics, C19 and the controller replay.

    Parameters
    ----------
    log_path : path
        Vicon Tracker or Nexus export.
    config : path or ReplayConfig, optional
        Replay config; without it only the log is parsed.
    controller : bool
        Run the open-loop controller replay (the slow part: one NMPC solve per UAV and step).
    backend_factory : callable, optional
        QP backend factory (default: OSQP).
    progress : callable ``(k, K)``, optional
        Progress of the controller replay.

    Returns
    -------
    ReplayResult
        The parsed log and, with a config, the states on the control grid, metrics, C19 numbers and
        the controller replay.
    """
    cfg = load_replay_config(config) if isinstance(config, str | Path) else config
    rotation = cfg.options.rotation if cfg is not None else "helical"
    log = vicon.read_vicon(log_path, rotation=rotation)
    out = ReplayResult(log=log, config=cfg)
    out.summary = {
        "log": {"source": str(log.source), "format": log.format, "rate_hz": log.rate_hz,
                "pose_section": log.pose_section, "rotation": log.rotation, "subjects": list(log.subjects),
                "n_frames": log.n_frames, "first_frame": log.start_frame,
                "duration_s": (log.n_frames - 1) / log.rate_hz,
                "gaps": log.gaps.to_dict(orient="records"), **_marker_summary(log)},
        "git_revision": results.git_revision(),
    }
    if cfg is None:
        return out
    s = cfg.scenario
    out.states = replay_states(log, cfg)
    out.metrics = replay_metrics(cfg, out.states)
    m, st = out.metrics, out.states
    out.summary.update({
        "config": {"source": str(cfg.source), "scenario": str(cfg.scenario_path), "scenario_name": s.name,
                   "digest": s.digest(), "options": dataclasses.asdict(cfg.options),
                   "subjects": {name: k + 1 for k, name in enumerate(cfg.subjects)}},
        "alignment": {"t_start_s": st.t_start, "rule": st.start_rule, "h_s": s.nmpc.h,
                      "steps": int(st.t.size - 1), "attitude_source": st.attitude_source,
                      "incomplete_steps": int(np.sum(~st.valid.all(axis=1)))},
        "metrics": {"min_dij": _nan_min(m.min_dij), "min_dim_m": _nan_min(m.min_dim),
                    "final_eps_f_per_edge_m": _last_finite(m.eps_f_per_edge),
                    "final_max_eps_v_mps": _last_finite(np.max(m.eps_v, axis=1)),
                    "max_speed_mps": _nan_max(m.speed)},
        "c19": c19_numbers(cfg, st, m),
    })
    if controller:
        if backend_factory is None:
            from repro.solvers import make_backend as backend_factory
        out.controller = controller_replay(cfg, st, backend_factory, progress)
        out.summary["controller"] = _controller_summary(out.controller, st)
        out.summary["controller"]["reference_resync_s"] = cfg.options.reference_resync_s
        out.summary["controller"]["reference_init"] = reference_init_mode(cfg)
    return out


def _last_finite(a) -> float | None:
    a = np.asarray(a, dtype=float)
    ok = np.flatnonzero(np.isfinite(a))
    return float(a[ok[-1]]) if ok.size else None


def _nan_max(a) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else None


def _controller_summary(c: ControllerReplay, st: ReplayStates) -> dict:
    run = ~c.skipped
    logged = _tilt(st.x[:-1, :, 6], st.x[:-1, :, 7])
    diff = np.abs(c.commanded_tilt - logged)
    implied = _tilt(st.implied_tilt_ref[:-1, :, 0], st.implied_tilt_ref[:-1, :, 1])
    diff_implied = np.abs(c.commanded_tilt - implied)
    act = np.where(c.active >= 0, c.active, 0)
    drift = reference_drift(c, st)
    return {
        "reference_resync_s": None,  # filled by the caller
        "max_reference_drift_m": _nan_max(drift),
        "final_reference_drift_m": (_last_finite(np.nanmax(drift, axis=1)) if np.isfinite(drift).any()
                                    else None),
        "steps": int(c.t.size),
        "skipped_steps": int(np.sum(c.skipped)),
        "failed_solves": int(np.sum(c.failed[run])),
        "fallback_solves": int(np.sum(c.fallback[run])),
        "median_solve_ms": float(1e3 * np.median(c.solve_time_s[run])) if run.any() else None,
        "steps_with_input_saturation": int(np.sum(act[..., 0].sum(axis=1) > 0)),
        "active_rows_per_qp": {f: float(np.mean(act[run][..., k])) if run.any() else None
                               for k, f in enumerate(CONSTRAINT_FAMILIES)},
        "max_slack": _nan_max(c.max_slack),
        "tilt_cmd_minus_logged_rad": {"median": _nan_median(diff), "p95": _nan_pct(diff, 95),
                                      "max": _nan_max(diff)},
        "tilt_cmd_minus_implied_rad": {"median": _nan_median(diff_implied), "p95": _nan_pct(diff_implied, 95),
                                       "max": _nan_max(diff_implied)},
    }


def _nan_median(a) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.median(a)) if a.size else None


def _nan_pct(a, q) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if a.size else None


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
        "tilt_log": _tilt(logged[..., 6], logged[..., 7]).ravel(),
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


def _marker_summary(log) -> dict:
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
    vicon.to_trajectories_csv(result.log, paths[0])
    vicon.gaps_to_csv(result.log, paths[1])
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


# --------------------------------------------------------------------------------------------------
# Simulated logs: a saved run -> a Vicon export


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
    quat = euler_zyx_to_quaternion(att)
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
        keeps the file about 20 % smaller than :func:`repro.io.vicon.write_vicon`'s 10 digits). None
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
    vicon.write_vicon(out_path, sim.t, subjects, rate_hz=rate_hz, format=format, missing_mask=sim.missing)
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
