"""Poses and markers out of parsed Vicon sections: column groups, units, subjects, orientations.

Tracker ``Objects`` and Nexus ``Segments`` sections hold one column group per subject (rotation +
translation); a Nexus ``Trajectories`` section one ``X,Y,Z`` group per ``Subject:Marker``. Here
each group's columns are checked and scaled to m and rad, orientations become unit quaternions
``(w, x, y, z)`` through :mod:`repro.core.rotations`, and marker subjects get their position from
a rigid-body fit (:func:`repro.core.rigid_body.rigid_body_fit`) or the mean of their markers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from repro.core import rotations
from repro.core.rigid_body import rigid_body_fit
from repro.io.vicon_sections import Section, log_error

__all__ = ["HELICAL", "QUATERNION", "MARKER", "extract_poses", "extract_markers", "marker_poses", "markers_table",
           "check_devices"]

_LENGTH_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}

_ANGLE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}

_QUATERNION_UNITS = ("", "-", "1", "rad", "deg")

HELICAL = ("RX", "RY", "RZ", "TX", "TY", "TZ")

QUATERNION = ("RX", "RY", "RZ", "RW", "TX", "TY", "TZ")

MARKER = ("X", "Y", "Z")

_MAX_FRAMES = 10_000_000  # 27 h at 100 Hz: beyond this a frame number is corrupt, not a long flight

_MAX_POSITION_M = 1e4  # a capture volume spans metres; a coordinate 10 km out is corrupt data

_MAX_ANGLE_RAD = 100.0  # a helical or Euler angle is within a few pi; 16 turns is corrupt data

_MAX_QUATERNION = 1e3  # quaternion components are near unit size (the norm is divided out)


@dataclass(frozen=True)
class _Group:
    name: str  # as written in the name row
    start: int  # column range [start, stop)
    stop: int
    layout: tuple[str, ...]
    scale: np.ndarray  # (stop - start,) factors to m, rad, or 1 for quaternion components


def _groups(source: str, sec: Section) -> list[_Group]:
    src = source
    starts = [c for c in range(2, sec.n_cols) if sec.names[c]]
    if not starts:
        raise log_error(src, sec.name_line, f"expected at least one subject name above the columns of "
                     f"section {sec.name!r} (like ',,Global Angle cf1:cf1,,,' or ',,cf1:m1,,,')", "none")
    if starts[0] != 2:
        raise log_error(src, sec.name_line, "expected a subject name above column 3", "an empty field")
    layouts = (MARKER,) if sec.name == "Trajectories" else (HELICAL, QUATERNION)
    groups = []
    for start, stop in zip(starts, starts[1:] + [sec.n_cols], strict=True):
        comps = tuple(c.upper() for c in sec.components[start:stop])
        if comps not in layouts:
            raise log_error(src, sec.component_line, f"expected components "
                         f"{' or '.join(','.join(lay) for lay in layouts)} in columns {start + 1}-{stop} "
                         f"({sec.names[start]})",
                         ",".join(sec.components[start:stop]))
        scale = []
        for c in range(start, stop):
            comp, unit = comps[c - start], sec.units[c]
            if comp in ("TX", "TY", "TZ", "X", "Y", "Z"):
                factors = _LENGTH_UNITS
            elif comps == QUATERNION:
                factors = dict.fromkeys(_QUATERNION_UNITS, 1.0)  # dimensionless whatever the label
            else:
                factors = _ANGLE_UNITS
            if unit not in factors:
                accepted = ", ".join(repr(a) for a in factors)
                raise log_error(src, sec.unit_line, f"expected a unit in {{{accepted}}} for column {c + 1} "
                             f"({sec.label(c)})", repr(unit))
            scale.append(factors[unit])
        groups.append(_Group(sec.names[start], start, stop, comps, np.array(scale)))
    return groups


def _limits(layout: tuple[str, ...]) -> np.ndarray:
    """Largest plausible magnitude per component of a group, in m, rad or 1 (see the constants)."""
    if layout == QUATERNION:
        return np.array([_MAX_QUATERNION] * 4 + [_MAX_POSITION_M] * 3)
    if layout == HELICAL:
        return np.array([_MAX_ANGLE_RAD] * 3 + [_MAX_POSITION_M] * 3)
    return np.full(len(layout), _MAX_POSITION_M)


def _scaled_cells(source: str, sec: Section, g: _Group, grid: _Grid) -> np.ndarray:
    """The group's cells (T, width) in m and rad on the frame grid, refusing magnitudes no capture can produce
    (e.g. 1e308 mm). The group's columns are taken from the section (:meth:`Section.take`)."""
    cells = grid.place(sec.take(g.start, g.stop)) * g.scale
    line_of = grid.line_of
    with np.errstate(invalid="ignore"):
        bad = np.abs(cells) > _limits(g.layout)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        unit = "m" if g.layout[c] in ("TX", "TY", "TZ", "X", "Y", "Z") else \
            ("" if g.layout == QUATERNION else "rad")
        raise log_error(source, line_of[r], f"expected |{sec.label(g.start + c)}| <= "
                     f"{_limits(g.layout)[c]:g} {unit}".rstrip(), f"{cells[r, c]:g} {unit}".rstrip())
    return cells


def _subject_key(name: str) -> tuple[str, str]:
    """'Global Angle cf1:cf1' -> ('cf1', 'cf1'); 'Subject:Marker' -> ('Subject', 'Marker')."""
    if name.startswith("Global Angle"):
        name = name[len("Global Angle"):].strip()
        if name.startswith("("):  # 'Global Angle (Quaternion) cf1:cf1': a qualifier, not the subject
            name = name.partition(")")[2].strip()
    subject, _, part = name.partition(":")
    return subject.strip(), (part or subject).strip()


@dataclass(frozen=True)
class _Grid:
    """The full frame range of a frame-rate section: first frame, number of frames, row of each data row, line of
    each frame (0 for frames missing from the file)."""

    f0: int
    n_frames: int
    index: np.ndarray | None  # (n_rows,) frame - f0, None when no frame is missing (rows are the grid)
    line_of: np.ndarray  # (n_frames,) int64

    @property
    def frames(self) -> np.ndarray:
        return np.arange(self.f0, self.f0 + self.n_frames, dtype=np.int64)

    def place(self, rows: np.ndarray) -> np.ndarray:
        """Data rows (n_rows, k) on the grid (n_frames, k): NaN for frames missing from the file."""
        if self.index is None:
            return rows
        out = np.full((self.n_frames, rows.shape[1]), np.nan)
        out[self.index] = rows
        return out


def _frame_grid(source: str, sec: Section) -> _Grid:
    """The frame grid of a frame-rate section, checking its frame range and that Sub Frame is 0."""
    src = source
    f0 = int(sec.frame[0])
    n_frames = int(sec.frame[-1]) - f0 + 1
    if n_frames > _MAX_FRAMES:
        r = int(np.argmax(np.diff(sec.frame))) + 1
        raise log_error(src, sec.row_lines[r], f"expected a frame number within {_MAX_FRAMES} frames of "
                     f"the first ({f0})", f"{sec.frame[r]}")
    if sec.sub_frame.any():
        r = int(np.flatnonzero(sec.sub_frame)[0])
        raise log_error(src, sec.row_lines[r], f"expected Sub Frame 0 (column 2) in the pose section "
                     f"{sec.name!r}", f"{sec.sub_frame[r]}")
    idx = sec.frame - f0
    line_of = np.zeros(n_frames, dtype=np.int64)
    line_of[idx] = sec.row_lines
    return _Grid(f0, n_frames, None if len(idx) == n_frames else idx, line_of)


def extract_markers(source: str, sec: Section):
    """Trajectories section -> (frames (T,), [(subject, marker)], positions (M, T, 3) [m], NaN occluded).

    Unlabelled trajectories (Nexus names them ``*<n>``) are kept with subject ``""``.
    """
    grid = _frame_grid(source, sec)
    groups = _groups(source, sec)
    keys: list[tuple[str, str]] = []
    xyz = np.empty((len(groups), grid.n_frames, 3))
    for k, g in enumerate(groups):
        key = ("", g.name) if g.name.startswith("*") else _subject_key(g.name)
        if key in keys:
            raise log_error(source, sec.name_line, "expected unique Subject:Marker names", f"{g.name!r} twice")
        keys.append(key)
        xyz[k] = _scaled_cells(source, sec, g, grid)
    return grid.frames, keys, xyz


def marker_poses(frames, keys, xyz, rate: float, marker_pose: str):
    """Subject positions from their markers, and the per-frame rigid-body table (see read_vicon).

    Returns
    -------
    names : list of str
        Labelled subjects in file order.
    poses : ndarray, shape (7, S, T)
        Per subject and frame ``x, y, z`` [m] and ``qw, qx, qy, qz`` (NaN: a marker set's orientation
        is relative to its reference frame, so it goes into the rigid-body table, not here).
    rigid : DataFrame or None
        The rigid-body table (:data:`repro.io.vicon.RIGID_BODY_COLUMNS`), None if no subject was fitted.
    """
    by_subject: dict[str, list[int]] = {}
    for k, (subject, _) in enumerate(keys):
        if subject:
            by_subject.setdefault(subject, []).append(k)
    poses = np.full((7, len(by_subject), len(frames)), np.nan)
    rows = []
    for s, (subject, idx) in enumerate(by_subject.items()):
        stack = xyz[idx]
        if marker_pose == "rigid" and len(idx) >= 3:
            pos, quat, rms, n_used, ref = rigid_body_fit(stack)
            rows.append(pd.DataFrame({"frame": frames, "time_s": frames / rate, "subject": subject,
                                      "n_markers": n_used, "qw": quat[:, 0], "qx": quat[:, 1],
                                      "qy": quat[:, 2], "qz": quat[:, 3], "rms_residual_m": rms,
                                      "reference_frame": frames[ref]}))
        else:  # the mean where every marker is present (one or two markers fix no orientation)
            complete = ~np.isnan(stack).any(axis=(0, 2))
            pos = np.where(complete[:, None], stack.mean(axis=0), np.nan)
        poses[:3, s] = pos.T
    rigid = pd.concat(rows, ignore_index=True) if rows else None
    return list(by_subject), poses, rigid


def markers_table(frames, keys, xyz, rate: float) -> pd.DataFrame:
    """Tidy per-marker table (:data:`repro.io.vicon.MARKER_COLUMNS`), marker-major; positions not copied."""
    m, t = len(keys), len(frames)
    table = pd.DataFrame(xyz.reshape(m * t, 3), columns=["x_m", "y_m", "z_m"], copy=False)
    all_frames = np.tile(frames, m)
    table.insert(0, "frame", all_frames)
    table.insert(1, "time_s", all_frames / rate)
    table.insert(2, "subject", np.repeat(np.array([k[0] for k in keys], dtype=object), t))
    table.insert(3, "marker", np.repeat(np.array([k[1] for k in keys], dtype=object), t))
    return table


def extract_poses(source: str, sec: Section, rotation: str):
    """Segments / Objects section -> frames, subject names, poses and how orientations were stored.

    Returns
    -------
    frames : ndarray, shape (T,)
        Every frame number from the first to the last of the section.
    names : list of str
        Subjects (``Subject`` or, for subjects with several segments, ``Subject:Segment``).
    poses : ndarray, shape (7, S, T)
        Per subject and frame ``x, y, z`` [m] and unit quaternions ``qw, qx, qy, qz`` (w >= 0); NaN
        where a cell of the group is empty. One array, written group by group, so that the frames
        table can use it without another copy.
    representation : str
        ``"helical"``, ``"quaternion"``, ``"euler_xyz"`` or ``"mixed"``.
    """
    src = source
    grid = _frame_grid(source, sec)
    line_of = grid.line_of
    groups = _groups(source, sec)
    keys = [_subject_key(g.name) for g in groups]
    per_subject: dict[str, int] = {}
    for subject, _ in keys:
        per_subject[subject] = per_subject.get(subject, 0) + 1
    names: list[str] = []
    poses = np.empty((7, len(groups), grid.n_frames))
    kinds = set()
    for k, (g, (subject, part)) in enumerate(zip(groups, keys, strict=True)):
        key = subject if per_subject[subject] == 1 else f"{subject}:{part}"
        if key in names:
            raise log_error(src, sec.name_line, "expected unique subject names", f"{key!r} twice")
        names.append(key)
        cells = _scaled_cells(source, sec, g, grid)  # to m and rad
        present = ~np.isnan(cells).any(axis=1)
        if g.layout == QUATERNION:
            raw = cells[:, :4]
            norm = np.linalg.norm(raw, axis=1)
            zero = present & (norm < 1e-9)
            if zero.any():
                r = int(np.flatnonzero(zero)[0])
                raise log_error(src, line_of[r], f"expected a non-zero quaternion in columns "
                                f"{g.start + 1}-{g.start + 4} ({g.name})", "(0, 0, 0, 0)")
            quat = rotations.wxyz_from_xyzw(np.where(present[:, None], raw, np.nan))
            kinds.add("quaternion")
        elif rotation == "euler_xyz":
            quat = rotations.quaternion_from_euler_xyz(cells[:, :3])
            kinds.add("euler_xyz")
        else:
            quat = rotations.quaternion_from_rotvec(cells[:, :3])
            kinds.add("helical")
        poses[:3, k] = cells[:, -3:].T
        poses[3:, k] = quat.T
        poses[:, k, ~present] = np.nan  # a sample counts only if every cell of its group is present
    representation = kinds.pop() if len(kinds) == 1 else "mixed"
    return grid.frames, names, poses, representation


def check_devices(source: str, sections: list[Section], frame_rate: float) -> None:
    """Devices run at an integer multiple of the frame rate, Sub Frame counting within a frame."""
    for sec in sections:
        if sec.name != "Devices":
            continue
        ratio = sec.rate_hz / frame_rate
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise log_error(source, sec.rate_line, f"expected a Devices rate that is an integer "
                         f"multiple of the frame rate {frame_rate:g} Hz", f"{sec.rate_hz:g} Hz")
        bad = sec.sub_frame >= round(ratio)
        if bad.any():
            r = int(np.flatnonzero(bad)[0])
            raise log_error(source, sec.row_lines[r], f"expected a Sub Frame (column 2) below "
                         f"{round(ratio)} (Devices at {sec.rate_hz:g} Hz, frames at {frame_rate:g} Hz)",
                         f"{sec.sub_frame[r]}")
