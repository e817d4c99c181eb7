"""A log as states on the control grid, in the toolkit's conventions.

In order (:func:`replay_states`):

1. **Fill short gaps** (``max_interpolate_gap_s``; positions linear, orientations slerp); longer
   occlusions stay NaN throughout.
2. **Velocities** by a Savitzky-Golay derivative of the raw positions (:mod:`repro.replays.filters`
   says why that window). The filter runs over positions bridged linearly across the remaining
   (long) gaps, and the velocities inside them are then set to NaN again: an edge fit at each side
   of a gap is biased, and the open-loop reference models of the controller replay never forget a
   velocity bias.
3. **Attitude**: quaternions -> ZYX Euler angles ``(phi, theta, psi)`` (R = Rz Ry Rx, as
   :mod:`repro.core.dynamics`; :func:`repro.core.rotations.euler_zyx_from_quaternion`), yaw unwrapped
   in time. A markers-only export has no orientation; then roll and pitch are the flat attitude
   (:func:`repro.core.flatness.flat_attitude`) of the Savitzky-Golay acceleration with yaw 0, and the
   summary says so.
4. **Align** time to the start of the formation flight (:mod:`repro.replays.start`).
5. **Resample** positions, velocities and angles linearly to the control grid ``t_start + k h``; a
   grid point between two samples of which one is missing stays NaN, so long gaps stay NaN.
   Velocities are first averaged over one control period (:func:`repro.replays.filters.interval_average`,
   a boxcar of h x rate samples whose zeros sit at multiples of 1/h): the reference model sums
   h v[k], and without the average the derivative filter's noise near 20 Hz aliased to zero
   frequency in that sum (1 mm noise: z_v off by 0.02 m/s after 30 s).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from repro.core import flatness, rotations
from repro.errors import ConfigError, DataFormatError
from repro.io import vicon
from repro.io.replay_config import ReplayConfig
from repro.replays.filters import bridge_gaps, interval_average, resample, savgol_derivative
from repro.replays.start import flight_start, root_indices

__all__ = ["ReplayStates", "replay_states", "subject_mapping"]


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


def replay_states(log: vicon.ViconLog, cfg: ReplayConfig) -> ReplayStates:
    """States on the control grid from a log (module docstring, steps 1-5).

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
        att = rotations.euler_zyx_from_quaternion(quat)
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

    roots = root_indices(s)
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
