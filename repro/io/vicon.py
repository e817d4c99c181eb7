"""Read and write Vicon CSV exports (Nexus and Tracker) as tidy pose tables.

I/O edge module: it may import pandas and touch files; the numerical core never imports it. It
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
  (:func:`rigid_body_fit`; position = centroid of its marker layout, orientation relative to the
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

Precision of :func:`write_vicon`: every number is written with 10 significant digits, a relative
error of at most 5e-10. A position p is then off by at most 5e-10 |p| (5e-9 m at 10 m). A helical
angle up to pi rad (or 180 deg) is off by at most 1.6e-9 rad. A quaternion component is off by at
most 5e-10. So write -> read reproduces positions within 20 m of the origin to 1e-8 m, and unit
quaternions to 1e-8 per component (compared up to sign). Frame numbers and rates are exact.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from repro.errors import ConfigError, DataFormatError, ShapeError
from repro.io.atomic import atomic_write_text
from repro.io.paths import input_file

__all__ = [
    "SECTION_NAMES",
    "FRAME_COLUMNS",
    "GAP_COLUMNS",
    "TRAJECTORY_CSV_COLUMNS",
    "ViconLog",
    "read_vicon",
    "interpolate_gaps",
    "write_vicon",
    "MARKER_COLUMNS",
    "RIGID_BODY_COLUMNS",
    "rigid_body_fit",
    "to_trajectories_csv",
    "gaps_to_csv",
    "helical_to_quaternion",
    "quaternion_to_helical",
    "euler_xyz_to_quaternion",
    "xyzw_to_wxyz",
    "slerp",
]

#: section names Vicon Nexus and Tracker write (the first line of every section)
SECTION_NAMES = ("Trajectories", "Model Outputs", "Segments", "Devices", "Joints", "Objects")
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

_LENGTH_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
_ANGLE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}
_QUATERNION_UNITS = ("", "-", "1", "rad", "deg")
_HELICAL = ("RX", "RY", "RZ", "TX", "TY", "TZ")
_QUATERNION = ("RX", "RY", "RZ", "RW", "TX", "TY", "TZ")
_MARKER = ("X", "Y", "Z")
_ROTATIONS = ("helical", "euler_xyz")
_MARKER_POSES = ("rigid", "mean")
_MAX_FRAMES = 10_000_000  # 27 h at 100 Hz: beyond this a frame number is corrupt, not a long flight
_MAX_FRAME_NUMBER = 2**53  # floats hold integers exactly up to here; beyond, a frame number is corrupt
_RATE_RANGE_HZ = (1e-3, 1e6)  # Vicon cameras run at 1 Hz-2 kHz, analog devices below 1 MHz
_MAX_POSITION_M = 1e4  # a capture volume spans metres; a coordinate 10 km out is corrupt data
_MAX_ANGLE_RAD = 100.0  # a helical or Euler angle is within a few pi; 16 turns is corrupt data
_MAX_QUATERNION = 1e3  # quaternion components are near unit size (the norm is divided out)
_DIGITS = 10  # significant digits write_vicon writes (see the module docstring for what it buys)
_DECIMAL_COMMA = re.compile(r"\d,\d")
_LINE_END = re.compile(r"\r\n|\r|\n")
_CHUNK_ROWS = 20_000  # data rows parsed per pandas call: bounds the text copies to a few MB
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|[+-]?(nan|inf|infinity)", re.IGNORECASE)


def _error(source, line: int, expected: str, got: str) -> DataFormatError:
    return DataFormatError(f"{source}:{line}: {expected}, got {got}")


def _show(text: str, limit: int = 60) -> str:
    return repr(text if len(text) <= limit else text[:limit] + "...")


# --------------------------------------------------------------------------------------------------
# Orientation conversions (pure numpy; vectorised over leading axes)


def _canonical(q: np.ndarray) -> np.ndarray:
    """Flip quaternions to ``w >= 0`` (q and -q are the same rotation); NaN rows pass through."""
    return np.where(q[..., :1] < 0, -q, q) + 0.0  # + 0.0 turns -0.0 into 0.0


def _normalise(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _last_axis(a, n: int, what: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim == 0 or a.shape[-1] != n:
        raise ShapeError(f"{what}: expected shape (..., {n}), got {a.shape}")
    return a


def helical_to_quaternion(rotvec, *, degrees: bool = False) -> np.ndarray:
    """Convert helical vectors (rotation vectors, axis times angle) to unit quaternions.

    Parameters
    ----------
    rotvec : array_like, shape (..., 3)
        Helical vectors as Vicon writes them in ``RX, RY, RZ``, in rad (or deg with ``degrees``).
    degrees : bool
        Whether ``rotvec`` is in degrees.

    Returns
    -------
    ndarray, shape (..., 4)
        Quaternions ``(w, x, y, z)`` with ``w >= 0``; NaN where the input has NaN.
    """
    v = _last_axis(rotvec, 3, "helical vectors")
    if degrees:
        v = np.deg2rad(v)
    theta = np.linalg.norm(v, axis=-1)
    small = theta < 1e-4
    # sin(theta/2)/theta; below 1e-4 rad its Taylor series (error < theta^4/3840) avoids 0/0
    ratio = np.where(small, 0.5 - theta**2 / 48.0, np.sin(0.5 * theta) / np.where(small, 1.0, theta))
    q = np.concatenate([np.cos(0.5 * theta)[..., None], ratio[..., None] * v], axis=-1)
    return _canonical(q)


def quaternion_to_helical(quaternion) -> np.ndarray:
    """Convert quaternions ``(w, x, y, z)`` to helical vectors in rad (angle in [0, pi]).

    Parameters
    ----------
    quaternion : array_like, shape (..., 4)
        Quaternions, scalar first; normalised here.

    Returns
    -------
    ndarray, shape (..., 3)
        Rotation vectors (axis times angle, rad); NaN where the input has NaN.
    """
    q = _canonical(_normalise(_last_axis(quaternion, 4, "quaternions")))
    w, xyz = q[..., 0], q[..., 1:]
    n = np.linalg.norm(xyz, axis=-1)
    small = n < 1e-8
    # theta / n = 2 atan2(n, w) / n -> 2 / w as n -> 0 (relative error n^2 / 3 < 1e-16 there)
    ratio = np.where(small, 2.0 / np.where(small, w, 1.0), 2.0 * np.arctan2(n, w) / np.where(small, 1.0, n))
    return ratio[..., None] * xyz


def _quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def euler_xyz_to_quaternion(angles, *, degrees: bool = False) -> np.ndarray:
    """Convert intrinsic X-Y-Z Euler angles to quaternions: R = Rx(rx) Ry(ry) Rz(rz).

    Parameters
    ----------
    angles : array_like, shape (..., 3)
        ``(rx, ry, rz)`` in rad (or deg with ``degrees``); the ``rotation="euler_xyz"`` reading of
        ``RX, RY, RZ`` (see the module docstring for why this order is an assumption).
    degrees : bool
        Whether ``angles`` are in degrees.

    Returns
    -------
    ndarray, shape (..., 4)
        Quaternions ``(w, x, y, z)`` with ``w >= 0``.
    """
    a = _last_axis(angles, 3, "Euler angles")
    if degrees:
        a = np.deg2rad(a)
    half = 0.5 * a
    zeros = np.zeros_like(half[..., 0])

    def axis_quat(k):
        parts = [np.cos(half[..., k]), zeros, zeros, zeros]
        parts[k + 1] = np.sin(half[..., k])
        return np.stack(parts, axis=-1)

    q = _quat_multiply(_quat_multiply(axis_quat(0), axis_quat(1)), axis_quat(2))
    return _canonical(q)


def xyzw_to_wxyz(quaternion) -> np.ndarray:
    """Reorder Vicon's scalar-last quaternions ``(x, y, z, w)`` to ``(w, x, y, z)``, normalised.

    Parameters
    ----------
    quaternion : array_like, shape (..., 4)
        ``RX, RY, RZ, RW`` as the quaternion export writes them (any non-zero norm).

    Returns
    -------
    ndarray, shape (..., 4)
        Unit quaternions ``(w, x, y, z)`` with ``w >= 0``.
    """
    q = _last_axis(quaternion, 4, "quaternions")
    return _canonical(_normalise(q[..., [3, 0, 1, 2]]))


def slerp(q0, q1, tau) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc between unit quaternions.

    Parameters
    ----------
    q0, q1 : array_like, shape (4,)
        End quaternions ``(w, x, y, z)``.
    tau : array_like, shape (k,)
        Fractions in [0, 1] (0 gives ``q0``).

    Returns
    -------
    ndarray, shape (k, 4)
        Unit quaternions with ``w >= 0``.
    """
    q0 = _normalise(_last_axis(q0, 4, "q0"))
    q1 = _normalise(_last_axis(q1, 4, "q1"))
    tau = np.asarray(tau, dtype=float)[:, None]
    dot = float(q0 @ q1)
    if dot < 0:  # q1 and -q1 are the same rotation: take the shorter way
        q1, dot = -q1, -dot
    omega = math.acos(min(dot, 1.0))
    if omega < 1e-6:  # nearly equal: the normalised lerp differs from slerp by O(omega^3)
        out = (1.0 - tau) * q0 + tau * q1
    else:
        out = (np.sin((1.0 - tau) * omega) * q0 + np.sin(tau * omega) * q1) / math.sin(omega)
    return _canonical(_normalise(out))


# --------------------------------------------------------------------------------------------------
# Tokenizer: lines with numbers, delimiter, decimal mark


@dataclass(frozen=True)
class _Text:
    """The file as lines without line ends (index i is line i + 1) plus its delimiter."""

    source: str
    lines: list[str]
    delim: str
    decimal: str

    def fields(self, i: int) -> list[str]:
        """Fields of line index ``i``, stripped, with trailing empty fields removed."""
        out = [f.strip() for f in self.lines[i].split(self.delim)]
        while out and out[-1] == "":
            out.pop()
        return out

    def is_blank(self, i: int) -> bool:
        return self.lines[i].strip(self.delim + " \t") == ""


def _tokenize(path: Path) -> _Text:
    input_file(path, "Vicon log")  # a directory, /dev/zero or a pipe: one line, nothing read
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise _error(path, 1, "expected a readable file", exc.strerror or str(exc)) from None
    try:
        text = raw.decode("utf-8-sig")  # -sig drops the BOM Windows tools put first
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise _error(path, line, "expected UTF-8 text", f"the byte {raw[exc.start]:#04x}") from exc
    del raw  # memory: the file is held once as text, then once as lines, never three times
    lines = _LINE_END.split(text)
    del text
    if lines and lines[-1] == "":
        lines.pop()  # the final line end does not start another line
    delim = ","
    for line in lines[:64]:  # the first component row sits within the first few lines
        s = line.lstrip()
        if s.startswith("Frame") and len(s) > 5 and s[5] in ",;\t":
            delim = s[5]
            break
    # a ';' or tab file with digit,digit in it comes from a locale with a decimal comma
    decimal = "," if delim != "," and any(_DECIMAL_COMMA.search(line) for line in lines) else "."
    return _Text(str(path), lines, delim, decimal)


# --------------------------------------------------------------------------------------------------
# Section parser


@dataclass
class _Section:
    name: str
    line: int  # 1-based line numbers of the header rows
    rate_hz: float
    rate_line: int
    names: list[str]  # one per column ('' where no group starts)
    name_line: int
    components: list[str]
    component_line: int
    units: list[str]
    unit_line: int
    frame: np.ndarray  # (n_rows,) int64
    sub_frame: np.ndarray  # (n_rows,) int64
    values: np.ndarray  # (n_rows, n_cols) float, NaN for empty cells
    row_lines: np.ndarray  # (n_rows,) int64

    @property
    def n_cols(self) -> int:
        return len(self.components)

    def label(self, col: int) -> str:
        return _column_label(self.names, self.components, col)


def _column_label(names: list[str], components: list[str], col: int) -> str:
    """'Global Angle cf1:cf1 TX' for a 0-based column: its group's name and its component."""
    group = next((names[c] for c in range(min(col, len(names) - 1), 1, -1) if names[c]), "")
    return f"{group} {components[col]}".strip() if col < len(components) else f"column {col + 1}"


_HEADER_ROWS = ("rate line", "name row", "component row (Frame,Sub Frame,...)", "units row")


def _parse_sections(text: _Text) -> list[_Section]:
    n = len(text.lines)
    i = 0
    while i < n and text.is_blank(i):
        i += 1
    if i == n:
        raise _error(text.source, i + 1, f"expected a Vicon section name ({', '.join(SECTION_NAMES)})",
                     "an empty file")
    sections: list[_Section] = []
    while i < n:
        if text.is_blank(i):
            i += 1
            continue
        section, i = _parse_section(text, i)
        if any(s.name == section.name for s in sections):
            raise _error(text.source, section.line, "expected each section once",
                         f"a second {section.name!r} section")
        sections.append(section)
    return sections


def _parse_section(text: _Text, i: int) -> tuple[_Section, int]:
    src, n = text.source, len(text.lines)
    head = text.fields(i)
    name = head[0] if len(head) == 1 else text.lines[i].strip()
    if name not in SECTION_NAMES:
        first = not any(not text.is_blank(k) for k in range(i))
        what = "expected a Vicon export, whose first line is a section name" if first else \
            "expected a section name after the blank line"
        raise _error(src, i + 1, f"{what} ({', '.join(SECTION_NAMES)})", _show(text.lines[i]))
    for k, row in enumerate(_HEADER_ROWS, start=1):
        if i + k >= n:
            raise _error(src, i + k + 1, f"expected the {row} of section {name!r}", "end of file")
        if row != "name row" and text.is_blank(i + k):
            raise _error(src, i + k + 1, f"expected the {row} of section {name!r}", "a blank line")
    rate_fields = text.fields(i + 1)
    rate = _float_or_none(rate_fields[0], text.decimal) if len(rate_fields) == 1 else None
    lo, hi = _RATE_RANGE_HZ
    if rate is None or not math.isfinite(rate) or not lo <= rate <= hi:
        raise _error(src, i + 2, f"expected the rate of section {name!r} in Hz (a number in [{lo:g}, {hi:g}])",
                     _show(text.lines[i + 1]))

    components = text.fields(i + 3)
    if components[:2] != ["Frame", "Sub Frame"]:
        raise _error(src, i + 4, "expected a component row starting 'Frame,Sub Frame'",
                     _show(text.lines[i + 3]))
    n_cols = len(components)
    if "" in components:
        col = components.index("")
        raise _error(src, i + 4, f"expected a component name in column {col + 1}", "an empty field")
    names = text.fields(i + 2)
    units = text.fields(i + 4)
    for row, fields, line in (("name row", names, i + 3), ("units row", units, i + 5)):
        if len(fields) > n_cols:
            raise _error(src, line, f"expected at most {n_cols} fields in the {row} (one per column of "
                         f"the component row, line {i + 4})", f"{len(fields)}")
    if any(names[:2]):
        raise _error(src, i + 3, "expected the name row to start with two empty fields (above "
                     "Frame, Sub Frame)", _show(text.lines[i + 2]))
    names = names + [""] * (n_cols - len(names))
    units = units + [""] * (n_cols - len(units))

    start = j = i + 5
    while j < n and not text.is_blank(j):
        j += 1
    if j == start:
        got = "end of file" if j >= n else "a blank line"
        raise _error(src, j + 1, f"expected data rows after the units row of section {name!r}", got)
    section = _Section(name, i + 1, rate, i + 2, names, i + 3, components, i + 4, units, i + 5,
                       *_parse_rows(text, start, j, components, names))
    return section, j


def _float_or_none(field: str, decimal: str) -> float | None:
    if decimal == ",":
        field = field.replace(",", ".")
    return float(field) if _NUMBER.fullmatch(field) else None


def _parse_rows(text: _Text, start: int, stop: int, components: list[str], names: list[str]):
    """Data rows -> frame, sub_frame, values (NaN for empty cells), line numbers.

    Rows are checked for their field count one line at a time (string operations only); the
    numbers are then parsed by pandas, :data:`_CHUNK_ROWS` rows per call (never cell by cell, and
    never a copy of the whole section's text).
    """
    n_cols = len(components)
    values = np.empty((stop - start, n_cols))
    for a in range(start, stop, _CHUNK_ROWS):  # chunks: a long log never needs its text copied whole
        b = min(a + _CHUNK_ROWS, stop)
        values[a - start:b - start] = _parse_chunk(text, a, b, start, components, names)
    return _check_rows(text, start, stop, values, components, names)


def _parse_chunk(text: _Text, start: int, stop: int, first: int, components: list[str],
                 names: list[str]) -> np.ndarray:
    """Lines [start, stop) of a section's data (which starts at line index ``first``) -> floats."""
    src, d, n_cols = text.source, text.delim, len(components)
    strip = d + " \t"
    rows = []
    for k in range(start, stop):
        line = text.lines[k]
        trimmed = line.rstrip(strip)
        n_kept = trimmed.count(d) + 1
        if n_kept == n_cols:
            rows.append(trimmed)
            continue
        n_all = line.count(d) + 1
        # accepted short rows: occlusion rows holding only the frame number (and sub frame), and
        # rows whose missing fields were trailing empty cells
        if n_kept < n_cols and (n_kept <= 2 or n_all >= n_cols):
            rows.append(trimmed + d * (n_cols - n_kept))
            continue
        got = f"{n_kept} fields (not counting trailing empty ones)" if n_kept > n_cols else f"{n_all} fields"
        raise _error(src, k + 1, f"expected {n_cols} fields (as in the component row, line {first - 1}) "
                     "or only the frame number", got)
    try:
        values = pd.read_csv(
            io.StringIO("\n".join(rows)), sep=d, header=None, names=range(n_cols), dtype=float,
            decimal=text.decimal, skipinitialspace=True, keep_default_na=False, na_values=[""],
            quoting=csv.QUOTE_NONE, engine="c",
        ).to_numpy(dtype=float)
    except ValueError as exc:
        _raise_bad_cell(text, start, rows, components, names)
        # a spelling our number pattern accepts but pandas does not (e.g. 'Infinity')
        raise _error(src, start + 1, "expected numeric data rows", str(exc)) from exc
    return values


def _check_rows(text: _Text, start: int, stop: int, values: np.ndarray, components: list[str],
                names: list[str]):
    """Parsed data rows -> frame, sub_frame, values, line numbers (checked: finite, integer, increasing)."""
    src, d = text.source, text.delim
    row_lines = np.arange(start + 1, stop + 1, dtype=np.int64)
    bad = np.isinf(values)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise _error(src, row_lines[r], f"expected a finite number in column {c + 1} "
                     f"({_column_label(names, components, c)})", f"{values[r, c]}")
    frame = values[:, 0]
    bad = ~(np.isfinite(frame) & (frame == np.round(frame)) & (np.abs(frame) <= _MAX_FRAME_NUMBER))
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        got = text.lines[row_lines[r] - 1].split(d)[0].strip()
        raise _error(src, row_lines[r], "expected an integer frame number in column 1 (Frame), at most 2**53",
                     repr(got))
    sub = np.nan_to_num(values[:, 1], nan=0.0)  # frame-number-only rows leave Sub Frame empty
    bad = (sub != np.round(sub)) | (sub < 0) | (sub > _MAX_FRAME_NUMBER)
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        raise _error(src, row_lines[r], "expected a non-negative integer in column 2 (Sub Frame)",
                     f"{values[r, 1]:g}")
    frame, sub = frame.astype(np.int64), sub.astype(np.int64)
    step = np.diff(frame)
    bad = (step < 0) | ((step == 0) & (np.diff(sub) <= 0))
    if bad.any():
        r = int(np.flatnonzero(bad)[0]) + 1
        what = f"frame {frame[r - 1]}" + (f" sub frame {sub[r - 1]}" if sub.any() else "")
        got = f"frame {frame[r]}" + (f" sub frame {sub[r]}" if sub.any() else "")
        raise _error(src, row_lines[r], f"expected frame numbers to increase (line {row_lines[r - 1]} "
                     f"has {what})", got)
    return frame, sub, values, row_lines


def _raise_bad_cell(text: _Text, start: int, rows: list[str], components, names) -> None:
    """Find the cell pandas could not parse (only called once parsing has failed)."""
    for r, row in enumerate(rows):
        for c, field in enumerate(row.split(text.delim)):
            field = field.strip()
            if field and _float_or_none(field, text.decimal) is None:
                raise _error(text.source, start + r + 1, f"expected a number in column {c + 1} "
                             f"({_column_label(names, components, c)})", repr(field))


# --------------------------------------------------------------------------------------------------
# Pose extraction


@dataclass(frozen=True)
class _Group:
    name: str  # as written in the name row
    start: int  # column range [start, stop)
    stop: int
    layout: tuple[str, ...]
    scale: np.ndarray  # (stop - start,) factors to m, rad, or 1 for quaternion components


def _groups(text: _Text, sec: _Section) -> list[_Group]:
    src = text.source
    starts = [c for c in range(2, sec.n_cols) if sec.names[c]]
    if not starts:
        raise _error(src, sec.name_line, f"expected at least one subject name above the columns of "
                     f"section {sec.name!r} (like ',,Global Angle cf1:cf1,,,' or ',,cf1:m1,,,')", "none")
    if starts[0] != 2:
        raise _error(src, sec.name_line, "expected a subject name above column 3", "an empty field")
    layouts = (_MARKER,) if sec.name == "Trajectories" else (_HELICAL, _QUATERNION)
    groups = []
    for start, stop in zip(starts, starts[1:] + [sec.n_cols], strict=True):
        comps = tuple(c.upper() for c in sec.components[start:stop])
        if comps not in layouts:
            raise _error(src, sec.component_line, f"expected components "
                         f"{' or '.join(','.join(lay) for lay in layouts)} in columns {start + 1}-{stop} "
                         f"({sec.names[start]})",
                         ",".join(sec.components[start:stop]))
        scale = []
        for c in range(start, stop):
            comp, unit = comps[c - start], sec.units[c]
            if comp in ("TX", "TY", "TZ", "X", "Y", "Z"):
                factors = _LENGTH_UNITS
            elif comps == _QUATERNION:
                factors = dict.fromkeys(_QUATERNION_UNITS, 1.0)  # dimensionless whatever the label
            else:
                factors = _ANGLE_UNITS
            if unit not in factors:
                accepted = ", ".join(repr(a) for a in factors)
                raise _error(src, sec.unit_line, f"expected a unit in {{{accepted}}} for column {c + 1} "
                             f"({sec.label(c)})", repr(unit))
            scale.append(factors[unit])
        groups.append(_Group(sec.names[start], start, stop, comps, np.array(scale)))
    return groups


def _limits(layout: tuple[str, ...]) -> np.ndarray:
    """Largest plausible magnitude per component of a group, in m, rad or 1 (see the constants)."""
    if layout == _QUATERNION:
        return np.array([_MAX_QUATERNION] * 4 + [_MAX_POSITION_M] * 3)
    if layout == _HELICAL:
        return np.array([_MAX_ANGLE_RAD] * 3 + [_MAX_POSITION_M] * 3)
    return np.full(len(layout), _MAX_POSITION_M)


def _scaled_cells(text: _Text, sec: _Section, g: _Group, grid: np.ndarray, line_of: np.ndarray) -> np.ndarray:
    """The group's cells in m and rad, refusing magnitudes no capture can produce (e.g. 1e308 mm)."""
    cells = grid[:, g.start:g.stop] * g.scale
    with np.errstate(invalid="ignore"):
        bad = np.abs(cells) > _limits(g.layout)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        unit = "m" if g.layout[c] in ("TX", "TY", "TZ", "X", "Y", "Z") else \
            ("" if g.layout == _QUATERNION else "rad")
        raise _error(text.source, line_of[r], f"expected |{sec.label(g.start + c)}| <= "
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


def _frame_grid(text: _Text, sec: _Section):
    """Rows of a frame-rate section on the full frame range: (first frame, grid (T, n_cols), line of each)."""
    src = text.source
    f0 = int(sec.frame[0])
    n_frames = int(sec.frame[-1]) - f0 + 1
    if n_frames > _MAX_FRAMES:
        r = int(np.argmax(np.diff(sec.frame))) + 1
        raise _error(src, sec.row_lines[r], f"expected a frame number within {_MAX_FRAMES} frames of "
                     f"the first ({f0})", f"{sec.frame[r]}")
    if sec.sub_frame.any():
        r = int(np.flatnonzero(sec.sub_frame)[0])
        raise _error(src, sec.row_lines[r], f"expected Sub Frame 0 (column 2) in the pose section "
                     f"{sec.name!r}", f"{sec.sub_frame[r]}")
    idx = sec.frame - f0
    if len(idx) == n_frames:  # no frame missing from the file: the rows are the grid (no copy)
        grid = sec.values
    else:
        grid = np.full((n_frames, sec.n_cols), np.nan)
        grid[idx] = sec.values
    line_of = np.zeros(n_frames, dtype=np.int64)
    line_of[idx] = sec.row_lines
    return f0, grid, line_of


def _extract_markers(text: _Text, sec: _Section):
    """Trajectories section -> (frames (T,), [(subject, marker)], positions (M, T, 3) [m], NaN occluded).

    Unlabelled trajectories (Nexus names them ``*<n>``) are kept with subject ``""``.
    """
    f0, grid, line_of = _frame_grid(text, sec)
    keys, xyz = [], []
    for g in _groups(text, sec):
        key = ("", g.name) if g.name.startswith("*") else _subject_key(g.name)
        if key in keys:
            raise _error(text.source, sec.name_line, "expected unique Subject:Marker names", f"{g.name!r} twice")
        keys.append(key)
        xyz.append(_scaled_cells(text, sec, g, grid, line_of))
    return np.arange(f0, f0 + grid.shape[0], dtype=np.int64), keys, np.stack(xyz)


def rigid_body_fit(markers) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Pose of a rigid marker set in every frame, by least squares (Kabsch), and its fit residual.

    The body frame is the marker layout at the *reference frame*: the first frame with the most
    markers present, axes parallel to the world axes there, origin at the centroid of those
    markers. In frame t the pose (R_t, p_t) minimises sum_k |y_k(t) - (p_t + R_t m_k)|^2 over the
    markers k present in t (m_k: layout coordinates, y_k(t): measured positions); with the
    weighted centroids y_bar, m_bar and H = sum_k (m_k - m_bar)(y_k - y_bar)^T = U S V^T,
    R = V diag(1, 1, det(V U^T)) U^T and p = y_bar - R m_bar. Markers absent at the reference
    frame are not part of the layout.

    Parameters
    ----------
    markers : array_like, shape (M, T, 3)
        Marker positions [m]; NaN where occluded.

    Returns
    -------
    positions : ndarray, shape (T, 3)
        p_t [m]: the layout centroid, also when some markers are occluded; NaN with fewer than 3
        present (or collinear) markers, unless all layout markers are present (then their mean).
    quaternions : ndarray, shape (T, 4)
        R_t as ``(w, x, y, z)``, w >= 0: orientation *relative to the reference frame*; NaN where
        it is not determined (fewer than 3 or collinear markers).
    rms_residual : ndarray, shape (T,)
        sqrt(mean_k |y_k - (p + R m_k)|^2) over the present markers [m]; NaN where no fit.
    n_used : ndarray, shape (T,)
        Layout markers present in each frame.
    reference : int
        Index of the reference frame.
    """
    from scipy.spatial.transform import Rotation

    y_all = np.asarray(markers, dtype=float)
    present_all = np.isfinite(y_all).all(axis=-1)  # (M, T)
    reference = int(np.argmax(present_all.sum(axis=0)))
    use = present_all[:, reference]
    y, present = y_all[use], present_all[use]  # (K, T, 3), (K, T)
    layout = y[:, reference] - y[:, reference].mean(axis=0)  # (K, 3) body coordinates
    w = present.astype(float)
    n = w.sum(axis=0)  # (T,)
    y0 = np.where(present[..., None], y, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        y_bar = np.einsum("kt,kti->ti", w, y0) / n[:, None]
        m_bar = np.einsum("kt,ki->ti", w, layout) / n[:, None]
    mc = layout[:, None, :] - m_bar[None]  # (K, T, 3)
    yc = np.where(present[..., None], y0 - y_bar[None], 0.0)
    h = np.einsum("kt,kti,ktj->tij", w, mc, yc)  # (T, 3, 3)
    ok = n >= 3
    h[~ok] = np.eye(3)  # placeholders; masked below
    u, sv, vt = np.linalg.svd(h)
    v, ut = np.swapaxes(vt, 1, 2), np.swapaxes(u, 1, 2)
    fix = np.ones((len(n), 3))
    fix[:, 2] = np.sign(np.linalg.det(v @ ut))  # -1: the best orthogonal fit is a reflection
    rot = v @ (fix[:, :, None] * ut)
    ok &= sv[:, 1] > 1e-9 * np.maximum(sv[:, 0], 1e-300)  # collinear markers leave a free rotation
    p = y_bar - np.einsum("tij,tj->ti", rot, m_bar)
    fitted = p[None] + np.einsum("tij,kj->kti", rot, layout)
    sq = np.where(present, ((y0 - fitted) ** 2).sum(axis=-1), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(sq.sum(axis=0) / n)
    complete = present.all(axis=0)
    pos = np.where(ok[:, None], p, np.where(complete[:, None], y_bar, np.nan))
    quat = np.full((len(n), 4), np.nan)
    if ok.any():
        quat[ok] = xyzw_to_wxyz(Rotation.from_matrix(rot[ok]).as_quat())
    return pos, quat, np.where(ok, rms, np.nan), present.sum(axis=0), reference


def _marker_poses(frames, keys, xyz, rate: float, marker_pose: str):
    """Subject positions from their markers, and the per-frame rigid-body table (see read_vicon)."""
    by_subject: dict[str, list[int]] = {}
    for k, (subject, _) in enumerate(keys):
        if subject:
            by_subject.setdefault(subject, []).append(k)
    poses, rows = {}, []
    nan_q = np.full((len(frames), 4), np.nan)
    for subject, idx in by_subject.items():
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
        poses[subject] = (pos, nan_q.copy())
    rigid = pd.concat(rows, ignore_index=True) if rows else None
    return poses, rigid


def _markers_table(frames, keys, xyz, rate: float) -> pd.DataFrame:
    """Tidy per-marker table (:data:`MARKER_COLUMNS`), marker-major."""
    m, t = len(keys), len(frames)
    return pd.DataFrame({
        "frame": np.tile(frames, m), "time_s": np.tile(frames, m) / rate,
        "subject": np.repeat(np.array([k[0] for k in keys], dtype=object), t),
        "marker": np.repeat(np.array([k[1] for k in keys], dtype=object), t),
        "x_m": xyz[:, :, 0].reshape(-1), "y_m": xyz[:, :, 1].reshape(-1), "z_m": xyz[:, :, 2].reshape(-1),
    })


def _extract_poses(text: _Text, sec: _Section, rotation: str):
    """Segments / Objects section -> (frames (T,), {subject: (positions (T,3) m, quaternions (T,4))},
    representation)."""
    src = text.source
    f0, grid, line_of = _frame_grid(text, sec)
    n_frames = grid.shape[0]
    groups = _groups(text, sec)
    poses: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    keys = [_subject_key(g.name) for g in groups]
    per_subject: dict[str, int] = {}
    for subject, _ in keys:
        per_subject[subject] = per_subject.get(subject, 0) + 1
    kinds = set()
    for g, (subject, part) in zip(groups, keys, strict=True):
        key = subject if per_subject[subject] == 1 else f"{subject}:{part}"
        if key in poses:
            raise _error(src, sec.name_line, "expected unique subject names", f"{key!r} twice")
        cells = _scaled_cells(text, sec, g, grid, line_of)  # to m and rad
        present = ~np.isnan(cells).any(axis=1)
        if g.layout == _QUATERNION:
            raw = cells[:, :4]
            norm = np.linalg.norm(raw, axis=1)
            zero = present & (norm < 1e-9)
            if zero.any():
                r = int(np.flatnonzero(zero)[0])
                raise _error(src, line_of[r], f"expected a non-zero quaternion in columns "
                             f"{g.start + 1}-{g.start + 4} ({g.name})", "(0, 0, 0, 0)")
            quat = xyzw_to_wxyz(np.where(present[:, None], raw, np.nan))
            kinds.add("quaternion")
        elif rotation == "euler_xyz":
            quat = euler_xyz_to_quaternion(cells[:, :3])
            kinds.add("euler_xyz")
        else:
            quat = helical_to_quaternion(cells[:, :3])
            kinds.add("helical")
        pos = cells[:, -3:].copy()
        pos[~present] = np.nan
        quat[~present] = np.nan
        poses[key] = (pos, quat)
    representation = kinds.pop() if len(kinds) == 1 else "mixed"
    frames = np.arange(f0, f0 + n_frames, dtype=np.int64)
    return frames, poses, representation


# --------------------------------------------------------------------------------------------------
# The log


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


def _frames_table(frames: np.ndarray, rate: float, subjects: list[str], pos: np.ndarray,
                  quat: np.ndarray) -> pd.DataFrame:
    """Tidy table from frames (T,), positions (S, T, 3), quaternions (S, T, 4)."""
    s, t = len(subjects), len(frames)
    all_frames = np.tile(frames, s)
    data = {
        "frame": all_frames,
        "time_s": all_frames / rate,
        "subject": np.repeat(np.array(subjects, dtype=object), t),
    }
    for k, col in enumerate(("x_m", "y_m", "z_m")):
        data[col] = pos[:, :, k].reshape(-1)
    for k, col in enumerate(("qw", "qx", "qy", "qz")):
        data[col] = quat[:, :, k].reshape(-1)
    return pd.DataFrame(data)


def _gap_table(subjects: list[str], missing: np.ndarray, rate: float) -> pd.DataFrame:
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
        (:func:`rigid_body_fit`), so its position survives the occlusion of some markers, and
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
    text = _tokenize(path)
    sections = _parse_sections(text)
    text.lines.clear()  # memory: past parsing only numbers and line numbers are needed, not the text
    by_name = {s.name: s for s in sections}
    if "Objects" in by_name:
        fmt, pose = "tracker", by_name["Objects"]
    elif "Segments" in by_name or "Trajectories" in by_name:
        fmt, pose = "nexus", by_name.get("Segments", by_name.get("Trajectories"))
    else:
        raise _error(text.source, sections[0].line, "expected an 'Objects', 'Segments' or "
                     "'Trajectories' section", f"only {[s.name for s in sections]}")
    if marker_pose not in _MARKER_POSES:
        raise ConfigError(f"read_vicon(marker_pose=...): expected one of {_MARKER_POSES}, got {marker_pose!r}")
    _check_devices(text, sections, pose.rate_hz)
    markers = rigid = None
    if "Trajectories" in by_name:
        traj = by_name["Trajectories"]
        m_frames, keys, xyz = _extract_markers(text, traj)
        markers = _markers_table(m_frames, keys, xyz, traj.rate_hz)
    if pose.name == "Trajectories":
        frames, representation = m_frames, "none"
        poses, rigid = _marker_poses(m_frames, keys, xyz, traj.rate_hz, marker_pose)
    else:
        frames, poses, representation = _extract_poses(text, pose, rotation)
    if not poses:
        raise _error(text.source, pose.name_line, f"expected at least one labelled subject in section "
                     f"{pose.name!r}", "only unlabelled trajectories")
    if subjects is not None:
        wanted = list(subjects)
        unknown = [s for s in wanted if s not in poses]
        if unknown:
            raise _error(text.source, pose.name_line, f"expected the requested subjects {unknown} among "
                         "the subjects of the file", f"{list(poses)}")
        poses = {k: v for k, v in poses.items() if k in wanted}
        if not poses:
            raise _error(text.source, pose.name_line, "expected at least one requested subject",
                         "an empty selection")
    names = list(poses)
    pos = np.stack([poses[k][0] for k in names])
    quat = np.stack([poses[k][1] for k in names])
    table = _frames_table(frames, pose.rate_hz, names, pos, quat)
    gaps = _gap_table(names, np.isnan(pos).any(axis=2), pose.rate_hz)
    if rigid is not None:
        rigid = rigid[rigid["subject"].isin(names)].reset_index(drop=True)
    return ViconLog(path, fmt, pose.rate_hz, table, gaps, tuple(s.name for s in sections),
                    pose.name, representation, markers, rigid)


def _check_devices(text: _Text, sections: list[_Section], frame_rate: float) -> None:
    """Devices run at an integer multiple of the frame rate, Sub Frame counting within a frame."""
    for sec in sections:
        if sec.name != "Devices":
            continue
        ratio = sec.rate_hz / frame_rate
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise _error(text.source, sec.rate_line, f"expected a Devices rate that is an integer "
                         f"multiple of the frame rate {frame_rate:g} Hz", f"{sec.rate_hz:g} Hz")
        bad = sec.sub_frame >= round(ratio)
        if bad.any():
            r = int(np.flatnonzero(bad)[0])
            raise _error(text.source, sec.row_lines[r], f"expected a Sub Frame (column 2) below "
                         f"{round(ratio)} (Devices at {sec.rate_hz:g} Hz, frames at {frame_rate:g} Hz)",
                         f"{sec.sub_frame[r]}")


# --------------------------------------------------------------------------------------------------
# Gap filling


def interpolate_gaps(log: ViconLog, max_gap_s: float) -> ViconLog:
    """Fill gaps no longer than ``max_gap_s``; longer gaps, and gaps at either end, stay NaN.

    Positions are interpolated linearly in time, orientations by :func:`slerp`, both between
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
                quat[i, a:b] = slerp(quat[i, a - 1], quat[i, b], tau)
            filled[i, a:b] = True
    frames = _frames_table(log.frames["frame"].to_numpy()[:t], log.rate_hz, list(log.subjects), pos, quat)
    frames["interpolated"] = filled.reshape(-1)
    gaps = _gap_table(list(log.subjects), np.isnan(pos).any(axis=2), log.rate_hz)
    return replace(log, frames=frames, gaps=gaps)


# --------------------------------------------------------------------------------------------------
# Writing


def _write_atomic(path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then rename it over ``path``."""
    atomic_write_text(path, text)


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
    """Write poses as a Vicon CSV export in the layout :func:`read_vicon` reads.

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
            # identity where missing keeps the conversions free of 0/0; those cells are blanked
            q = np.where(missing[:, None], [1.0, 0.0, 0.0, 0.0], quat / np.where(missing, 1.0, norm)[:, None])
            q = _canonical(q)
            if rotation == "quaternion":
                rot, rot_units = q[:, [1, 2, 3, 0]], ["", "", "", ""]
                comps = list(_QUATERNION)
            elif format == "tracker":
                rot, rot_units, comps = quaternion_to_helical(q), ["rad"] * 3, list(_HELICAL)
            else:
                rot, rot_units, comps = np.rad2deg(quaternion_to_helical(q)), ["deg"] * 3, list(_HELICAL)
            block = np.hstack([rot, pos * 1e3])
            units += rot_units + ["mm"] * 3
        else:
            block, comps = pos * 1e3, list(_MARKER)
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
    _write_atomic(path, "\n".join(header) + "\n" + body)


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
    _write_atomic(path, text)


def gaps_to_csv(log: ViconLog, path) -> None:
    """Write the gap report (:data:`GAP_COLUMNS`) as CSV, atomically.

    Parameters
    ----------
    log : ViconLog
    path : str or Path
        Output CSV.
    """
    _write_atomic(path, log.gaps[list(GAP_COLUMNS)].to_csv(index=False, lineterminator="\n"))
