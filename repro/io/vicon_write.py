"""Write poses as a Vicon CSV export (Tracker ``Objects`` or Nexus ``Segments``/``Trajectories``), and a
read log's tables as plain CSV.

Precision of :func:`write_vicon`: every number is written with 10 significant digits, a relative
error of at most 5e-10. A position p is then off by at most 5e-10 |p| (5e-9 m at 10 m). A helical
angle up to pi rad (or 180 deg) is off by at most 1.6e-9 rad. A quaternion component is off by at
most 5e-10. So write -> read reproduces positions within 20 m of the origin to 1e-8 m, and unit
quaternions to 1e-8 per component (compared up to sign). Frame numbers and rates are exact.
Every file is replaced atomically.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pandas as pd

from repro.core import rotations
from repro.errors import ConfigError, ShapeError
from repro.io.atomic import atomic_write_text
from repro.io.vicon import GAP_COLUMNS, TRAJECTORY_CSV_COLUMNS, ViconLog
from repro.io.vicon_poses import HELICAL, MARKER, QUATERNION

__all__ = ["write_vicon", "to_trajectories_csv", "gaps_to_csv"]

_DIGITS = 10  # significant digits write_vicon writes (see the module docstring for what it buys)


def _frames_for_writing(times_or_frames, rate_hz: float, start_frame: int) -> np.ndarray:
    arr = np.asarray(times_or_frames)
    if arr.ndim != 1 or arr.size == 0:
        raise ShapeError(f"write_vicon: expected times or frames of shape (T,) with T >= 1, got {arr.shape}")
    if np.issubdtype(arr.dtype, np.integer):
        if start_frame not in (1, int(arr[0])):
            raise ConfigError(f"write_vicon: frame numbers were given (first {int(arr[0])}), so "
                              f"start_frame must be left at 1 or equal it, got {start_frame}")
        frames = arr.astype(np.int64)
    else:
        t = arr.astype(float)
        if not np.isfinite(t).all():
            raise ConfigError("write_vicon: expected finite times [s], got NaN or inf")
        k = (t - t[0]) * rate_hz
        steps = np.round(k)
        if np.abs(k - steps).max() > 1e-6:
            r = int(np.argmax(np.abs(k - steps)))
            raise ConfigError(f"write_vicon: expected times on the 1/{rate_hz:g} s grid, got t[{r}] = "
                              f"{t[r]!r} ({k[r]:.6f} frames after t[0])")
        frames = int(start_frame) + steps.astype(np.int64)
    if (np.diff(frames) <= 0).any():
        r = int(np.flatnonzero(np.diff(frames) <= 0)[0]) + 1
        raise ConfigError(f"write_vicon: expected increasing times/frames, got entry {r} "
                          f"(frame {frames[r]}) after frame {frames[r - 1]}")
    return frames


def write_vicon(path, times_or_frames, subjects: Mapping[str, tuple], *, rate_hz: float = 100.0,
                format: str = "tracker", start_frame: int = 1, missing_mask=None,
                rotation: str = "helical") -> None:
    """Write poses as a Vicon CSV export in the layout :func:`repro.io.vicon.read_vicon` reads.

    Tracker: one ``Objects`` section, ``Global Angle <s>:<s>`` groups, rotations in rad
    (helical ``RX,RY,RZ`` or quaternion ``RX,RY,RZ,RW``), translations in mm. Nexus: a
    ``Segments`` section (``<s>:<s>``, helical in deg, mm) when orientations are given, else a
    ``Trajectories`` section with one marker ``<s>:<s>`` per subject. Missing samples are empty
    cells. Precision: 10 significant digits (module docstring). The file is replaced atomically.

    Parameters
    ----------
    path : str or Path
        Output file (its directory must exist).
    times_or_frames : array_like, shape (T,)
        Integer frame numbers, or times [s] on the 1/rate_hz grid; times become frames
        ``start_frame + round((t - t[0]) * rate_hz)``.
    subjects : mapping of str to (positions, quaternions)
        Per subject: positions (T, 3) [m] and quaternions (T, 4) ``(w, x, y, z)`` or None.
        NaN in either marks the sample missing.
    rate_hz : float
        Frame rate [Hz].
    format : {"tracker", "nexus"}
    start_frame : int
        Frame number of ``t[0]`` when times are given.
    missing_mask : array_like (T, S) of bool, or mapping of str to (T,) bool, optional
        Samples to write as occluded (S in ``subjects`` order).
    rotation : {"helical", "quaternion"}
        Tracker rotation columns; Nexus segments are always helical.
    """
    if format not in ("tracker", "nexus"):
        raise ConfigError(f"write_vicon(format=...): expected 'tracker' or 'nexus', got {format!r}")
    if rotation not in ("helical", "quaternion"):
        raise ConfigError(f"write_vicon(rotation=...): expected 'helical' or 'quaternion', got {rotation!r}")
    if format == "nexus" and rotation != "helical":
        raise ConfigError("write_vicon: Nexus Segments exports are helical; rotation='quaternion' "
                          "needs format='tracker'")
    if not (isinstance(rate_hz, int | float) and math.isfinite(rate_hz) and rate_hz > 0):
        raise ConfigError(f"write_vicon(rate_hz=...): expected a positive number [Hz], got {rate_hz!r}")
    if not subjects:
        raise ConfigError("write_vicon: expected at least one subject, got none")
    frames = _frames_for_writing(times_or_frames, float(rate_hz), start_frame)
    n = len(frames)
    names = list(subjects)
    for name in names:
        if (not isinstance(name, str) or not name or name != name.strip() or name.startswith("*")
                or any(ch in name for ch in ":,;\t\r\n\"")):
            raise ConfigError(f"write_vicon: expected subject names without ':', ',', ';', quotes, tabs, "
                              f"line breaks, a leading '*' or surrounding spaces, got {name!r}")
    mask = _missing_mask(missing_mask, names, n)
    has_quat = [subjects[k][1] is not None for k in names]
    if format == "tracker" and not all(has_quat):
        raise ConfigError("write_vicon: Tracker objects need orientations, got None for "
                          f"{[k for k, q in zip(names, has_quat, strict=True) if not q]}")
    if format == "nexus" and any(has_quat) and not all(has_quat):
        raise ConfigError("write_vicon: Nexus output needs orientations for all subjects (Segments) "
                          "or for none (Trajectories)")
    with_rotation = all(has_quat)

    columns, units, labels, blocks = [], [], [], []
    for k, name in enumerate(names):
        pos, quat = subjects[name]
        pos = np.asarray(pos, dtype=float)
        if pos.shape != (n, 3):
            raise ShapeError(f"write_vicon: positions of {name!r}: expected ({n}, 3), got {pos.shape}")
        missing = mask[:, k] | np.isnan(pos).any(axis=1)
        if with_rotation:
            quat = np.asarray(quat, dtype=float)
            if quat.shape != (n, 4):
                raise ShapeError(f"write_vicon: quaternions of {name!r}: expected ({n}, 4), got {quat.shape}")
            missing |= np.isnan(quat).any(axis=1)
            norm = np.linalg.norm(quat, axis=1)
            if ((norm < 1e-9) & ~missing).any():
                raise ConfigError(f"write_vicon: quaternions of {name!r}: expected non-zero, got a zero row")
            # missing rows go through the conversions as NaN (the rotations module passes them through) and are blanked
            q = np.where(missing[:, None], np.nan, quat / np.where(missing, 1.0, norm)[:, None])
            q = rotations.canonical(q)
            if rotation == "quaternion":
                rot, rot_units = q[:, [1, 2, 3, 0]], ["", "", "", ""]
                comps = list(QUATERNION)
            elif format == "tracker":
                rot, rot_units, comps = rotations.rotvec_from_quaternion(q), ["rad"] * 3, list(HELICAL)
            else:
                rot, rot_units, comps = np.rad2deg(rotations.rotvec_from_quaternion(q)), ["deg"] * 3, list(HELICAL)
            block = np.hstack([rot, pos * 1e3])
            units += rot_units + ["mm"] * 3
        else:
            block, comps = pos * 1e3, list(MARKER)
            units += ["mm"] * 3
        block[missing] = np.nan
        blocks.append(block)
        columns += comps
        label = f"Global Angle {name}:{name}" if format == "tracker" else f"{name}:{name}"
        labels += [label] + [""] * (len(comps) - 1)

    section = "Objects" if format == "tracker" else ("Segments" if with_rotation else "Trajectories")
    header = [
        section,
        f"{float(rate_hz):.{_DIGITS}g}",
        ",".join(["", ""] + labels) + ",",  # real exports end the name row with a delimiter
        ",".join(["Frame", "Sub Frame"] + columns),
        ",".join(["", ""] + units),
    ]
    data = pd.DataFrame(np.hstack(blocks))
    data.insert(0, "sub", np.zeros(n, dtype=np.int64))
    data.insert(0, "frame", frames)
    body = data.to_csv(header=False, index=False, na_rep="", float_format=f"%.{_DIGITS}g",
                       lineterminator="\n")
    atomic_write_text(path, "\n".join(header) + "\n" + body)


def _missing_mask(missing_mask, names: list[str], n: int) -> np.ndarray:
    if missing_mask is None:
        return np.zeros((n, len(names)), dtype=bool)
    if isinstance(missing_mask, Mapping):
        unknown = sorted(set(missing_mask) - set(names))
        if unknown:
            raise ConfigError(f"write_vicon(missing_mask=...): expected subjects among {names}, "
                              f"got {unknown}")
        cols = [np.zeros(n, dtype=bool) if k not in missing_mask else np.asarray(missing_mask[k])
                for k in names]
        if any(c.shape != (n,) for c in cols):
            raise ShapeError(f"write_vicon(missing_mask=...): expected ({n},) per subject, got "
                             f"{[c.shape for c in cols]}")
        return np.stack(cols, axis=1).astype(bool)
    mask = np.asarray(missing_mask)
    if mask.shape != (n, len(names)):
        raise ShapeError(f"write_vicon(missing_mask=...): expected ({n}, {len(names)}), got {mask.shape}")
    return mask.astype(bool)


def to_trajectories_csv(log: ViconLog, path) -> None:
    """Write ``time_s, subject, x_m, y_m, z_m, qw, qx, qy, qz`` (missing as empty), atomically.

    Parameters
    ----------
    log : ViconLog
    path : str or Path
        Output CSV; floats are written at full precision.
    """
    text = log.frames[list(TRAJECTORY_CSV_COLUMNS)].to_csv(index=False, na_rep="", lineterminator="\n")
    atomic_write_text(path, text)


def gaps_to_csv(log: ViconLog, path) -> None:
    """Write the gap report (:data:`repro.io.vicon.GAP_COLUMNS`) as CSV, atomically.

    Parameters
    ----------
    log : ViconLog
    path : str or Path
        Output CSV.
    """
    atomic_write_text(path, log.gaps[list(GAP_COLUMNS)].to_csv(index=False, lineterminator="\n"))
