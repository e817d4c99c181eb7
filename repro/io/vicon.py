"""Read Vicon CSV exports (Nexus and Tracker) into a tidy pose table with a gap report; fill short gaps.

This module owns the log (:class:`ViconLog`), the reader's choices and its output; the text layer is
:mod:`repro.io.vicon_sections`, column groups and poses :mod:`repro.io.vicon_poses`, the writer
:mod:`repro.io.vicon_write`. I/O edge module: it may import pandas and touch files; the numerical core
never imports it. It
feeds the hardware-like replay (docs/scenarios.md#hardware-like) through the same ``metrics`` as simulated runs.

What the reader accepts (the layouts Vicon software writes):

- **Sections.** A file is one or more sections separated by blank lines. Each section has five
  header rows, then data rows::

      Objects                                  <- section name
      100                                      <- rate in Hz
      ,,Global Angle cf1:cf1,,,,,,             <- one name per column group
      Frame,Sub Frame,RX,RY,RZ,TX,TY,TZ        <- components
      ,,rad,rad,rad,mm,mm,mm                   <- units
      1,0,0.01,0.02,1.57,-1000.1,1500.2,1000.3

  Section names: ``Objects`` (Tracker), ``Trajectories``, ``Segments``, ``Devices``, ``Joints``,
  ``Model Outputs`` (Nexus). A Tracker file has one ``Objects`` section.
- **Pose section.** Tracker: ``Objects``. Nexus: ``Segments`` if present (rotation + translation
  per ``Subject:Segment``), else ``Trajectories`` (``X,Y,Z`` per ``Subject:Marker``). Every marker
  of a ``Trajectories`` section is kept in :attr:`ViconLog.markers`, keyed by (subject, marker).
  A subject with >= 3 markers is fitted as a rigid body in every frame with >= 3 of them present
  (:func:`repro.core.rigid_body.rigid_body_fit`; position = centroid of its marker layout, orientation relative to the
  reference frame and RMS residual in :attr:`ViconLog.rigid_bodies`); a subject with 1 or 2
  markers gets their mean where all are present; ``frames`` orientation stays NaN.
  ``Devices``, ``Joints`` and ``Model Outputs`` are checked for structure and skipped; ``Devices``
  run at an integer multiple of the frame rate, ``Sub Frame`` counting the samples in a frame.
- **Rotations.** ``RX,RY,RZ`` is a helical vector (rotation vector: axis times angle, Vicon's
  default) in ``rad`` or ``deg`` as the units row says. ``RX,RY,RZ,RW`` is a quaternion stored
  scalar-last, as the Vicon DataStream SDK orders it (x, y, z, w). Nexus ``Segments`` use the same
  ``RX,RY,RZ`` columns and are read the same way. Tracker's export settings also offer Euler
  angles, and at least one public importer reads Tracker's ``RX,RY,RZ`` as Euler angles. The
  headers are the same either way, so the file cannot say which it holds: pass
  ``rotation="euler_xyz"`` for Euler angles. That reading assumes the intrinsic X-then-Y-then-Z
  sequence, R = Rx(rx) Ry(ry) Rz(rz), i.e. scipy's ``"XYZ"``. No primary Vicon source consulted
  states the order, so check it against a known pose before trusting it.
- **Units.** Lengths ``mm``, ``cm``, ``m``; angles ``deg``, ``rad``. Quaternion components are
  dimensionless. Their unit cell is not used, and ``""``, ``-``, ``1``, ``rad`` or ``deg`` are all
  accepted there, because exporters label these columns inconsistently.
- **Quirks.** A UTF-8 BOM; CRLF or CR line ends; trailing delimiters on any row; blank lines
  before the first section (Nexus 2.16 writes two), between sections and at the end; ``;`` or tab
  as delimiter (with a decimal comma when such a file has digits on both sides of a comma);
  occluded samples as empty cells, or as rows holding only the frame number (or frame and sub
  frame); exports starting at any frame number.
  Frames missing from the file entirely count as missing samples.

Output: ``time_s = frame / rate_hz`` (so an export starting at frame 1234 at 100 Hz starts at
12.34 s); positions in metres; unit quaternions ``(w, x, y, z)`` with ``w >= 0`` (q and -q are
the same rotation; this sign is the canonical one). A sample counts as present only if every cell
of its column group is present; otherwise its whole pose is NaN. Gaps are never filled here;
:func:`interpolate_gaps` fills short ones on request.

Every :class:`~repro.errors.DataFormatError` reads ``"<file>:<line>: <expected>, got <found>"``.

Writing (:func:`repro.io.vicon_write.write_vicon`) and its precision: :mod:`repro.io.vicon_write`. The file
is streamed, never held whole (:mod:`repro.io.vicon_sections`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from repro.core import rotations
from repro.errors import ConfigError, ShapeError
from repro.io.vicon_poses import check_devices, extract_markers, extract_poses, marker_poses, markers_table
from repro.io.vicon_sections import SECTION_NAMES, log_error, read_sections

__all__ = [
    "SECTION_NAMES",
    "FRAME_COLUMNS",
    "GAP_COLUMNS",
    "MARKER_COLUMNS",
    "RIGID_BODY_COLUMNS",
    "TRAJECTORY_CSV_COLUMNS",
    "ViconLog",
    "read_vicon",
    "interpolate_gaps",
    "frames_table",
    "gap_table",
]

#: columns of :attr:`ViconLog.frames` (``interpolate_gaps`` adds a boolean ``interpolated``)
FRAME_COLUMNS = ("frame", "time_s", "subject", "x_m", "y_m", "z_m", "qw", "qx", "qy", "qz")

#: columns of :attr:`ViconLog.gaps`
GAP_COLUMNS = ("subject", "n_gaps", "longest_gap_s", "missing_s", "missing_fraction")

#: columns of :attr:`ViconLog.markers` (one row per marker and frame of a ``Trajectories`` section)
MARKER_COLUMNS = ("frame", "time_s", "subject", "marker", "x_m", "y_m", "z_m")

#: columns of :attr:`ViconLog.rigid_bodies` (one row per fitted subject and frame)
RIGID_BODY_COLUMNS = ("frame", "time_s", "subject", "n_markers", "qw", "qx", "qy", "qz", "rms_residual_m",
                      "reference_frame")

#: columns written by :func:`to_trajectories_csv`
TRAJECTORY_CSV_COLUMNS = ("time_s", "subject", "x_m", "y_m", "z_m", "qw", "qx", "qy", "qz")

_ROTATIONS = ("helical", "euler_xyz")

_MARKER_POSES = ("rigid", "mean")


@dataclass(frozen=True)
class ViconLog:
    """A motion-capture log: tidy pose table plus gap report.

    Attributes
    ----------
    source : Path
        File read.
    format : str
        ``"nexus"`` or ``"tracker"``.
    rate_hz : float
        Frame rate of the pose section [Hz].
    frames : DataFrame
        Columns :data:`FRAME_COLUMNS` (plus ``interpolated`` after :func:`interpolate_gaps`),
        subject-major: all frames of the first subject, then the next. Every subject has one row
        per frame from the first to the last frame of the export; missing samples are NaN.
        ``time_s = frame / rate_hz`` [s]; positions [m]; quaternions ``(w, x, y, z)``, ``w >= 0``.
    gaps : DataFrame
        Columns :data:`GAP_COLUMNS`: per subject the number of runs of missing samples, the
        longest run and the total missing time [s], and the missing fraction of the frames.
    section_names : tuple of str
        Sections in file order.
    pose_section : str
        Section the poses came from (``"Objects"``, ``"Segments"`` or ``"Trajectories"``).
    rotation : str
        How orientations were stored: ``"helical"``, ``"quaternion"``, ``"euler_xyz"`` or
        ``"none"`` (markers only).
    markers : DataFrame or None
        Every marker of the ``Trajectories`` section (:data:`MARKER_COLUMNS`), positions [m], NaN
        where occluded; unlabelled trajectories (``*<n>``) with subject ``""``. None without one.
    rigid_bodies : DataFrame or None
        Per frame, for each subject whose position came from a rigid-body fit of >= 3 markers
        (:data:`RIGID_BODY_COLUMNS`): markers used, orientation ``(w, x, y, z)`` relative to the
        subject's pose at ``reference_frame`` (the file cannot say how the body axes sit, so this
        is not put into :attr:`frames`), and the RMS fit residual [m]. None if no subject was fitted.
    """

    source: Path
    format: str
    rate_hz: float
    frames: pd.DataFrame
    gaps: pd.DataFrame
    section_names: tuple[str, ...]
    pose_section: str
    rotation: str
    markers: pd.DataFrame | None = None
    rigid_bodies: pd.DataFrame | None = None

    @property
    def subjects(self) -> tuple[str, ...]:
        """Subject names in file order."""
        return tuple(self.gaps["subject"])

    @property
    def start_frame(self) -> int:
        """First frame number of the export."""
        return int(self.frames["frame"].iloc[0])

    @property
    def n_frames(self) -> int:
        """Number of frames per subject (first to last frame of the export)."""
        return len(self.frames) // len(self.subjects)

    @property
    def t0(self) -> float:
        """Time of the first frame, ``start_frame / rate_hz`` [s]."""
        return self.start_frame / self.rate_hz

    def times(self, *, from_t0: bool = False) -> np.ndarray:
        """Frame times, shape (T,) [s]; with ``from_t0`` relative to the first frame (starts at 0)."""
        frames = self.frames["frame"].to_numpy()[: self.n_frames]
        return (frames - self.start_frame if from_t0 else frames) / self.rate_hz

    def frames_from_t0(self) -> pd.DataFrame:
        """Copy of :attr:`frames` with ``time_s`` counted from the first frame (starts at 0)."""
        out = self.frames.copy()
        out["time_s"] = (out["frame"] - self.start_frame) / self.rate_hz
        return out

    def to_arrays(self, *, from_t0: bool = False):
        """Poses as arrays in the toolkit's convention.

        Returns
        -------
        t : ndarray, shape (T,)
            Times [s] (relative to the first frame with ``from_t0``).
        positions : ndarray, shape (T, S, 3)
            Positions [m], S subjects in :attr:`subjects` order; NaN where missing.
        quaternions : ndarray, shape (T, S, 4)
            ``(w, x, y, z)``; NaN where missing or not measured.
        """
        s, t = len(self.subjects), self.n_frames
        pos = self.frames[["x_m", "y_m", "z_m"]].to_numpy(dtype=float).reshape(s, t, 3)
        quat = self.frames[["qw", "qx", "qy", "qz"]].to_numpy(dtype=float).reshape(s, t, 4)
        return self.times(from_t0=from_t0), pos.transpose(1, 0, 2), quat.transpose(1, 0, 2)


def frames_table(frames: np.ndarray, rate: float, subjects: list[str], poses: np.ndarray) -> pd.DataFrame:
    """Tidy table (:data:`FRAME_COLUMNS`), subject-major, from frames (T,) and poses (7, S, T).

    ``poses`` holds ``x, y, z`` [m] and ``qw, qx, qy, qz`` per subject and frame; the table's pose
    columns are a view of it (no copy), so a caller hands over an array it no longer changes.
    """
    s, t = len(subjects), len(frames)
    if poses.shape != (7, s, t):
        raise ShapeError(f"frames_table: expected poses of shape (7, {s}, {t}), got {poses.shape}")
    table = pd.DataFrame(poses.reshape(7, s * t).T, columns=list(FRAME_COLUMNS[3:]), copy=False)
    all_frames = np.tile(frames, s)
    table.insert(0, "frame", all_frames)
    table.insert(1, "time_s", all_frames / rate)
    table.insert(2, "subject", np.repeat(np.array(subjects, dtype=object), t))
    return table


def gap_table(subjects: list[str], missing: np.ndarray, rate: float) -> pd.DataFrame:
    """Gap report from a missing mask of shape (S, T)."""
    rows = []
    for subject, m in zip(subjects, missing, strict=True):
        edges = np.diff(np.concatenate([[0], m.astype(np.int8), [0]]))
        lengths = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
        rows.append({
            "subject": subject,
            "n_gaps": len(lengths),
            "longest_gap_s": (lengths.max() if len(lengths) else 0) / rate,
            "missing_s": int(m.sum()) / rate,
            "missing_fraction": float(m.mean()) if m.size else 0.0,
        })
    return pd.DataFrame(rows, columns=list(GAP_COLUMNS)).astype({"n_gaps": np.int64})


def read_vicon(path, *, subjects: Iterable[str] | None = None, rotation: str = "helical",
               marker_pose: str = "rigid") -> ViconLog:
    """Read a Vicon Nexus or Tracker CSV export into a tidy pose table with a gap report.

    Parameters
    ----------
    path : str or Path
        The export (layouts and accepted quirks: module docstring).
    subjects : iterable of str, optional
        Keep only these subjects (file order is kept). Default: all of them.
    rotation : {"helical", "euler_xyz"}
        Meaning of ``RX, RY, RZ`` columns (the file does not say; Vicon's default is helical).
        Quaternion exports (``RX, RY, RZ, RW``) are recognised by their columns.
    marker_pose : {"rigid", "mean"}
        Subject positions from a ``Trajectories`` section (used when there is no ``Segments``).
        ``"rigid"``: a subject with >= 3 markers is fitted as a rigid body in every frame
        (:func:`repro.core.rigid_body.rigid_body_fit`), so its position survives the occlusion of some markers, and
        :attr:`ViconLog.rigid_bodies` reports the orientation relative to the reference frame and
        the fit residual; a subject with 1 or 2 markers gets their mean where all are present.
        ``"mean"``: the mean of a subject's markers where all of them are present.

    Returns
    -------
    ViconLog

    Raises
    ------
    DataFormatError
        ``"<file>:<line>: <expected>, got <found>"`` for a file that is not a Vicon export, a
        truncated header, a row with the wrong number of fields, a non-numeric value,
        non-increasing frames, unknown units, no (or unknown requested) subjects.
    """
    if rotation not in _ROTATIONS:
        raise ConfigError(f"read_vicon(rotation=...): expected one of {_ROTATIONS}, got {rotation!r}")
    path = Path(path)
    sections = read_sections(path)
    source = str(path)
    by_name = {s.name: s for s in sections}
    if "Objects" in by_name:
        fmt, pose = "tracker", by_name["Objects"]
    elif "Segments" in by_name or "Trajectories" in by_name:
        fmt, pose = "nexus", by_name.get("Segments", by_name.get("Trajectories"))
    else:
        raise log_error(source, sections[0].line, "expected an 'Objects', 'Segments' or "
                     "'Trajectories' section", f"only {[s.name for s in sections]}")
    if marker_pose not in _MARKER_POSES:
        raise ConfigError(f"read_vicon(marker_pose=...): expected one of {_MARKER_POSES}, got {marker_pose!r}")
    check_devices(source, sections, pose.rate_hz)
    section_names = tuple(s.name for s in sections)
    pose_name, rate, name_line = pose.name, pose.rate_hz, pose.name_line
    markers = rigid = None
    if "Trajectories" in by_name:
        traj = by_name["Trajectories"]
        m_frames, keys, xyz = extract_markers(source, traj)
        markers = markers_table(m_frames, keys, xyz, traj.rate_hz)
    if pose_name == "Trajectories":
        frames, representation = m_frames, "none"
        names, poses, rigid = marker_poses(m_frames, keys, xyz, rate, marker_pose)
    else:
        frames, names, poses, representation = extract_poses(source, pose, rotation)
    del sections, by_name, pose  # memory: the parsed cells are no longer needed once the poses are out
    if not names:
        raise log_error(source, name_line, f"expected at least one labelled subject in section "
                        f"{pose_name!r}", "only unlabelled trajectories")
    if subjects is not None:
        wanted = list(subjects)
        unknown = [s for s in wanted if s not in names]
        if unknown:
            raise log_error(source, name_line, f"expected the requested subjects {unknown} among "
                            "the subjects of the file", f"{names}")
        keep = [k for k, name in enumerate(names) if name in wanted]
        if not keep:
            raise log_error(source, name_line, "expected at least one requested subject", "an empty selection")
        names, poses = [names[k] for k in keep], poses[:, keep]
    gaps = gap_table(names, np.isnan(poses[:3]).any(axis=0), rate)
    table = frames_table(frames, rate, names, poses)
    if rigid is not None:
        rigid = rigid[rigid["subject"].isin(names)].reset_index(drop=True)
    return ViconLog(path, fmt, rate, table, gaps, section_names, pose_name, representation, markers, rigid)


def interpolate_gaps(log: ViconLog, max_gap_s: float) -> ViconLog:
    """Fill gaps no longer than ``max_gap_s``; longer gaps, and gaps at either end, stay NaN.

    Positions are interpolated linearly in time, orientations by :func:`rotations.slerp`, both between
    the samples bounding the gap. A gap of k missing samples lasts k / rate_hz (as in
    :attr:`ViconLog.gaps`).

    Parameters
    ----------
    log : ViconLog
    max_gap_s : float
        Longest gap to fill [s], >= 0.

    Returns
    -------
    ViconLog
        Same log with a boolean ``interpolated`` column in ``frames`` (True for filled samples,
        also those filled by earlier calls) and the gap report of what remains missing.
    """
    raw = max_gap_s
    try:
        max_gap_s = float(max_gap_s)
    except (TypeError, ValueError):
        max_gap_s = math.nan
    if not (math.isfinite(max_gap_s) and max_gap_s >= 0):
        raise ConfigError(f"interpolate_gaps(max_gap_s=...): expected a finite number >= 0 [s], got {raw!r}")
    _, pos, quat = log.to_arrays()
    pos, quat = pos.transpose(1, 0, 2).copy(), quat.transpose(1, 0, 2).copy()  # (S, T, .)
    s, t = pos.shape[:2]
    previous = log.frames["interpolated"].to_numpy(bool).reshape(s, t) if "interpolated" in \
        log.frames else np.zeros((s, t), dtype=bool)
    filled = previous.copy()
    max_samples = max_gap_s * log.rate_hz * (1 + 1e-12)  # k / rate <= max_gap_s, robust to rounding
    for i in range(s):
        missing = np.isnan(pos[i]).any(axis=1)
        edges = np.diff(np.concatenate([[0], missing.astype(np.int8), [0]]))
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
            if a == 0 or b == t or b - a > max_samples:
                continue  # no sample on one side (never extrapolate), or too long
            tau = np.arange(1, b - a + 1) / (b - a + 1)
            pos[i, a:b] = pos[i, a - 1] + tau[:, None] * (pos[i, b] - pos[i, a - 1])
            if np.isfinite(quat[i, a - 1]).all() and np.isfinite(quat[i, b]).all():
                quat[i, a:b] = rotations.slerp(quat[i, a - 1], quat[i, b], tau)
            filled[i, a:b] = True
    poses = np.concatenate([pos, quat], axis=-1).transpose(2, 0, 1).copy()  # (7, S, T)
    frames = frames_table(log.frames["frame"].to_numpy()[:t], log.rate_hz, list(log.subjects), poses)
    frames["interpolated"] = filled.reshape(-1)
    gaps = gap_table(list(log.subjects), np.isnan(pos).any(axis=2), log.rate_hz)
    return replace(log, frames=frames, gaps=gaps)
