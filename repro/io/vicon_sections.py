"""The text layer of a Vicon CSV export: lines, delimiter, decimal mark, sections, numeric data rows.

A file is one or more sections separated by blank lines; each has five header rows (name, rate,
names, components, units) and then data rows (:mod:`repro.io.vicon` describes the layout and the
quirks accepted). The file is streamed, never held whole: a first pass decodes it block by block,
finds the delimiter (in the first 64 lines), the decimal mark and the blank lines, and keeps only
the lines that can be section headers; a second pass parses each section's data rows,
about :data:`_CHUNK_CELLS` cells at a time, into one array per column preallocated from the row
count of the first pass. So the memory needed is the parsed numbers (8 bytes per cell) plus one chunk
of text; a pose section's columns are then handed out group by group (:meth:`Section.take`) and
released, and sections checked for structure only (``Devices``, ``Joints``, ``Model Outputs``) keep
only their frame numbers.

Every error is a :class:`~repro.errors.DataFormatError` reading ``"<file>:<line>: <expected>, got <found>"``.
"""

from __future__ import annotations

import codecs
import csv
import io
import itertools
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from repro.errors import DataFormatError
from repro.io.paths import input_file

__all__ = ["SECTION_NAMES", "Section", "read_sections", "log_error", "column_label"]

#: section names Vicon Nexus and Tracker write (the first line of every section)
SECTION_NAMES = ("Trajectories", "Model Outputs", "Segments", "Devices", "Joints", "Objects")
#: sections checked for structure only: their numbers are parsed and checked, then dropped
_STRUCTURE_ONLY = ("Devices", "Joints", "Model Outputs")

_MAX_FRAME_NUMBER = 2**53  # floats hold integers exactly up to here; beyond, a frame number is corrupt

_RATE_RANGE_HZ = (1e-3, 1e6)  # Vicon cameras run at 1 Hz-2 kHz, analog devices below 1 MHz

_DECIMAL_COMMA = re.compile(r"\d,\d")

_LINE_END = re.compile(r"\r\n|\r|\n")

#: cells parsed per pandas call (about 3 MB of text at 12 bytes a cell). The text of a chunk is held three times
#: (lines, checked rows, joined) plus pandas' tokens: 20k rows of 62 columns cost 130 MB at once, 4k rows 30 MB.
_CHUNK_CELLS = 250_000

_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|[+-]?(nan|inf|infinity)", re.IGNORECASE)


def log_error(source, line: int, expected: str, got: str) -> DataFormatError:
    return DataFormatError(f"{source}:{line}: {expected}, got {got}")


def _show(text: str, limit: int = 60) -> str:
    return repr(text if len(text) <= limit else text[:limit] + "...")


_BLOCK_BYTES = 1 << 20  # bytes decoded at a time by the streaming reader
_HEADER_LINES = 6  # lines kept after each blank line: a section name and its header rows (plus one)


def _lines(path: Path) -> Iterator[str]:
    """The file's lines without line ends (CRLF, CR or LF), decoded as UTF-8 block by block; a BOM is dropped.

    Raises
    ------
    DataFormatError
        On bytes that are not UTF-8, naming the line and the byte.
    """
    decoder = codecs.getincrementaldecoder("utf-8-sig")()  # -sig drops the BOM Windows tools put first
    newlines = 0  # line ends in the bytes decoded so far (the decoder holds back at most 3 bytes, never b"\n")
    carry = ""
    try:
        with open(path, "rb") as f:
            while True:
                block = f.read(_BLOCK_BYTES)
                final = not block
                try:
                    text = carry + decoder.decode(block, final=final)
                except UnicodeDecodeError as exc:
                    line = newlines + exc.object[: exc.start].count(b"\n") + 1
                    raise log_error(path, line, "expected UTF-8 text", f"the byte {exc.object[exc.start]:#04x}") \
                        from exc
                newlines += block.count(b"\n")
                if final:
                    lines = _LINE_END.split(text)
                    if lines[-1] == "":
                        lines.pop()  # the final line end does not start another line
                    yield from lines
                    return
                # a CR at the end of a block may be the first half of a CRLF: keep it for the next block
                cut = len(text) - 1 if text.endswith("\r") else len(text)
                lines = _LINE_END.split(text[:cut])
                carry = lines.pop() + text[cut:]
                yield from lines
    except OSError as exc:
        raise log_error(path, 1, "expected a readable file", exc.strerror or str(exc)) from None


@dataclass(frozen=True)
class _Scan:
    """What the first pass over the file keeps: which lines are blank, the text of the lines that can be
    section headers (the first few after each blank line), the delimiter and the decimal mark."""

    source: str
    blank: np.ndarray  # (n_lines,) bool; index i is line i + 1
    kept: dict[int, str]  # line index -> text, for the lines within _HEADER_LINES after a blank line or the start
    delim: str
    decimal: str

    @property
    def n_lines(self) -> int:
        return self.blank.size

    def line(self, i: int) -> str:
        return self.kept.get(i, "")  # only blank lines are not kept near a header, and they read as ""

    def fields(self, i: int) -> list[str]:
        """Fields of line index ``i``, stripped, with trailing empty fields removed."""
        out = [f.strip() for f in self.line(i).split(self.delim)]
        while out and out[-1] == "":
            out.pop()
        return out

    def is_blank(self, i: int) -> bool:
        return bool(self.blank[i])


def _scan(path: Path) -> _Scan:
    """First pass: blank lines, header candidates, delimiter (from the component row) and decimal mark."""
    input_file(path, "Vicon log")  # a directory, /dev/zero or a pipe: one line, nothing read
    lines = _lines(path)
    head = list(itertools.islice(lines, 64))  # the first component row sits within the first few lines
    delim = ","
    for line in head:
        s = line.lstrip()
        if s.startswith("Frame") and len(s) > 5 and s[5] in ",;\t":
            delim = s[5]
            break
    strip = delim + " \t"
    blank = bytearray()
    kept: dict[int, str] = {}
    since_blank = 0  # the start of the file counts as a blank line
    comma = False  # a ';' or tab file with digit,digit in it comes from a locale with a decimal comma
    for i, line in enumerate(itertools.chain(head, lines)):
        is_blank = line.strip(strip) == ""
        blank.append(is_blank)
        if is_blank:
            since_blank = 0
            continue
        if since_blank < _HEADER_LINES:
            kept[i] = line
        since_blank += 1
        if delim != "," and not comma and _DECIMAL_COMMA.search(line):
            comma = True
    return _Scan(str(path), np.frombuffer(bytes(blank), dtype=bool), kept, delim, "," if comma else ".")


class _DataRows:
    """Second pass: the file's lines handed out in increasing ranges, each line read once."""

    def __init__(self, path: Path, source: str):
        self._lines = enumerate(_lines(path))
        self._source = source

    def take(self, start: int, stop: int) -> list[str]:
        """Lines [start, stop); ``start`` is at or after the end of the previous range."""
        out = []
        if stop > start:
            for i, line in self._lines:
                if i >= start:
                    out.append(line)
                    if i + 1 >= stop:
                        break
        if len(out) != stop - start:
            raise log_error(self._source, start + len(out) + 1, "expected the file not to change while it is "
                            "read", "fewer lines than on the first pass")
        return out


def read_sections(path: Path) -> list[Section]:
    """Every section of a Vicon export, its header checked and its data rows parsed (module docstring).

    Raises
    ------
    DataFormatError
        ``"<file>:<line>: <expected>, got <found>"``.
    """
    scan = _scan(path)
    return _parse_sections(scan, _DataRows(path, scan.source))


@dataclass
class Section:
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
    columns: list[np.ndarray | None]  # per column from the third: (n_rows,) float, NaN for empty cells; None once taken
    row_lines: np.ndarray  # (n_rows,) int64

    @property
    def n_cols(self) -> int:
        return len(self.components)

    def take(self, start: int, stop: int) -> np.ndarray:
        """Columns [start, stop) (0-based, start >= 2) as an (n_rows, stop - start) array, released from the section.

        Each column is handed out once: a pose section is read group by group, and releasing what has been
        read keeps the parsed numbers and the poses made from them from being held in full at the same time.
        """
        cols = [self.columns[c - 2] for c in range(start, stop)]
        if any(c is None for c in cols):
            raise RuntimeError(f"section {self.name!r}: columns {start + 1}-{stop} were already taken")
        for c in range(start, stop):
            self.columns[c - 2] = None
        return np.stack(cols, axis=1)

    def label(self, col: int) -> str:
        return column_label(self.names, self.components, col)


def column_label(names: list[str], components: list[str], col: int) -> str:
    """'Global Angle cf1:cf1 TX' for a 0-based column: its group's name and its component."""
    group = next((names[c] for c in range(min(col, len(names) - 1), 1, -1) if names[c]), "")
    return f"{group} {components[col]}".strip() if col < len(components) else f"column {col + 1}"


_HEADER_ROWS = ("rate line", "name row", "component row (Frame,Sub Frame,...)", "units row")


def _parse_sections(text: _Scan, rows: _DataRows) -> list[Section]:
    n = text.n_lines
    i = 0
    while i < n and text.is_blank(i):
        i += 1
    if i == n:
        raise log_error(text.source, i + 1, f"expected a Vicon section name ({', '.join(SECTION_NAMES)})",
                     "an empty file")
    sections: list[Section] = []
    while i < n:
        if text.is_blank(i):
            i += 1
            continue
        section, i = _parse_section(text, rows, i)
        if any(s.name == section.name for s in sections):
            raise log_error(text.source, section.line, "expected each section once",
                         f"a second {section.name!r} section")
        sections.append(section)
    return sections


def _parse_section(text: _Scan, rows: _DataRows, i: int) -> tuple[Section, int]:
    src, n = text.source, text.n_lines
    head = text.fields(i)
    name = head[0] if len(head) == 1 else text.line(i).strip()
    if name not in SECTION_NAMES:
        first = bool(text.blank[:i].all())
        what = "expected a Vicon export, whose first line is a section name" if first else \
            "expected a section name after the blank line"
        raise log_error(src, i + 1, f"{what} ({', '.join(SECTION_NAMES)})", _show(text.line(i)))
    for k, row in enumerate(_HEADER_ROWS, start=1):
        if i + k >= n:
            raise log_error(src, i + k + 1, f"expected the {row} of section {name!r}", "end of file")
        if row != "name row" and text.is_blank(i + k):
            raise log_error(src, i + k + 1, f"expected the {row} of section {name!r}", "a blank line")
    rate_fields = text.fields(i + 1)
    rate = _float_or_none(rate_fields[0], text.decimal) if len(rate_fields) == 1 else None
    lo, hi = _RATE_RANGE_HZ
    if rate is None or not math.isfinite(rate) or not lo <= rate <= hi:
        raise log_error(src, i + 2, f"expected the rate of section {name!r} in Hz (a number in [{lo:g}, {hi:g}])",
                     _show(text.line(i + 1)))

    components = text.fields(i + 3)
    if components[:2] != ["Frame", "Sub Frame"]:
        raise log_error(src, i + 4, "expected a component row starting 'Frame,Sub Frame'",
                     _show(text.line(i + 3)))
    n_cols = len(components)
    if "" in components:
        col = components.index("")
        raise log_error(src, i + 4, f"expected a component name in column {col + 1}", "an empty field")
    names = text.fields(i + 2)
    units = text.fields(i + 4)
    for row, fields, line in (("name row", names, i + 3), ("units row", units, i + 5)):
        if len(fields) > n_cols:
            raise log_error(src, line, f"expected at most {n_cols} fields in the {row} (one per column of "
                         f"the component row, line {i + 4})", f"{len(fields)}")
    if any(names[:2]):
        raise log_error(src, i + 3, "expected the name row to start with two empty fields (above "
                     "Frame, Sub Frame)", _show(text.line(i + 2)))
    names = names + [""] * (n_cols - len(names))
    units = units + [""] * (n_cols - len(units))

    start = j = i + 5
    while j < n and not text.is_blank(j):
        j += 1
    if j == start:
        got = "end of file" if j >= n else "a blank line"
        raise log_error(src, j + 1, f"expected data rows after the units row of section {name!r}", got)
    section = Section(name, i + 1, rate, i + 2, names, i + 3, components, i + 4, units, i + 5,
                       *_parse_rows(text, rows, start, j, components, names, name not in _STRUCTURE_ONLY))
    return section, j


def _float_or_none(field: str, decimal: str) -> float | None:
    if decimal == ",":
        field = field.replace(",", ".")
    return float(field) if _NUMBER.fullmatch(field) else None


def _parse_rows(text: _Scan, rows: _DataRows, start: int, stop: int, components: list[str], names: list[str],
                keep: bool):
    """Data rows (line indices [start, stop)) -> frame, sub_frame, columns (NaN for empty cells), line numbers.

    The rows are read :data:`_CHUNK_CELLS` cells at a time into one array per column, allocated once from
    the row count of the first pass; each chunk is checked for its field counts one line at a time
    (string operations only), parsed by pandas (never cell by cell) and checked for finite numbers
    and integer frame numbers while its text is at hand. Frame order is checked on the whole
    section. Without ``keep`` only the frame numbers are kept (the columns list is empty).
    """
    n, n_cols = stop - start, len(components)
    frame, sub = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    columns = [np.empty(n) for _ in range(n_cols - 2)] if keep else []
    chunk_rows = max(1, _CHUNK_CELLS // n_cols)
    for a in range(start, stop, chunk_rows):  # chunks: a long log never needs its text held whole
        b = min(a + chunk_rows, stop)
        lines = rows.take(a, b)
        chunk = _parse_chunk(text, lines, a, start, components, names)
        _check_chunk(text, lines, a, chunk, components, names)
        frame[a - start:b - start] = chunk[:, 0]
        sub[a - start:b - start] = np.nan_to_num(chunk[:, 1], nan=0.0)  # frame-only rows leave Sub Frame empty
        for c, column in enumerate(columns, start=2):
            column[a - start:b - start] = chunk[:, c]
    row_lines = np.arange(start + 1, stop + 1, dtype=np.int64)
    _check_order(text.source, frame, sub, row_lines)
    return frame, sub, columns, row_lines


def _parse_chunk(text: _Scan, lines: list[str], start: int, first: int, components: list[str],
                 names: list[str]) -> np.ndarray:
    """``lines`` (line indices from ``start``) of a section's data (which starts at index ``first``) -> floats."""
    src, d, n_cols = text.source, text.delim, len(components)
    strip = d + " \t"
    rows = []
    for k, line in enumerate(lines, start=start):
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
        raise log_error(src, k + 1, f"expected {n_cols} fields (as in the component row, line {first - 1}) "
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
        raise log_error(src, start + 1, "expected numeric data rows", str(exc)) from exc
    return values


def _check_chunk(text: _Scan, lines: list[str], start: int, values: np.ndarray, components: list[str],
                 names: list[str]) -> None:
    """Parsed rows of one chunk: finite numbers, integer frame numbers, non-negative integer sub frames."""
    src = text.source
    bad = np.isinf(values)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise log_error(src, start + r + 1, f"expected a finite number in column {c + 1} "
                        f"({column_label(names, components, c)})", f"{values[r, c]}")
    frame = values[:, 0]
    bad = ~(np.isfinite(frame) & (frame == np.round(frame)) & (np.abs(frame) <= _MAX_FRAME_NUMBER))
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        got = lines[r].split(text.delim)[0].strip()
        raise log_error(src, start + r + 1, "expected an integer frame number in column 1 (Frame), at most 2**53",
                        repr(got))
    sub = np.nan_to_num(values[:, 1], nan=0.0)
    bad = (sub != np.round(sub)) | (sub < 0) | (sub > _MAX_FRAME_NUMBER)
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        raise log_error(src, start + r + 1, "expected a non-negative integer in column 2 (Sub Frame)",
                        f"{values[r, 1]:g}")


def _check_order(src: str, frame: np.ndarray, sub: np.ndarray, row_lines: np.ndarray) -> None:
    """Frame numbers increase (equal frames only with increasing sub frames)."""
    step = np.diff(frame)
    bad = (step < 0) | ((step == 0) & (np.diff(sub) <= 0))
    if bad.any():
        r = int(np.flatnonzero(bad)[0]) + 1
        what = f"frame {frame[r - 1]}" + (f" sub frame {sub[r - 1]}" if sub.any() else "")
        got = f"frame {frame[r]}" + (f" sub frame {sub[r]}" if sub.any() else "")
        raise log_error(src, row_lines[r], f"expected frame numbers to increase (line {row_lines[r - 1]} "
                        f"has {what})", got)


def _raise_bad_cell(text: _Scan, start: int, rows: list[str], components, names) -> None:
    """Find the cell pandas could not parse (only called once parsing has failed)."""
    for r, row in enumerate(rows):
        for c, field in enumerate(row.split(text.delim)):
            field = field.strip()
            if field and _float_or_none(field, text.decimal) is None:
                raise log_error(text.source, start + r + 1, f"expected a number in column {c + 1} "
                             f"({column_label(names, components, c)})", repr(field))
