"""Numbers and tables as text: the one formatter and the one table renderer of every report.

Every report the toolkit writes (the paper-check report, BENCHMARKS.md, the sweep's fault table, the vehicle
table) and every table it prints (``repro check``, ``repro figures``) goes through this module, so that a number
reads the same everywhere:

- :func:`fmt` turns a number into text with a stated precision (``digits`` significant digits, or ``digits``
  decimals), ``None`` and NaN into :data:`MISSING`, booleans into yes / no and integers into themselves;
- :func:`cell` makes any text safe inside a Markdown table cell;
- :func:`table` renders a Markdown (GitHub) table, :func:`text_table` an aligned plain-text one.

Pure: no I/O.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Sequence

import numpy as np

__all__ = ["MISSING", "fmt", "cell", "table", "text_table"]

MISSING = "–"
"""Text of a missing value (None or NaN): an en dash."""

_ALIGN_RULE = {"l": "---", "left": "---", "r": "---:", "right": "---:", "c": ":---:", "center": ":---:",
               None: "---"}


def fmt(x, digits: int = 3, *, style: str = "sig") -> str:
    """A number as text, with a stated precision.

    Parameters
    ----------
    x : int, float, bool, None or other
        The value. ``None`` and NaN give :data:`MISSING`; +-inf gives ``inf`` / ``-inf``; a bool gives ``yes`` /
        ``no``; an integer (Python or numpy) gives its digits whatever the style; anything else is ``str(x)``.
        Zero (also ``-0.0``) is written without a sign.
    digits : int
        Significant digits (``style="sig"``) or decimals (``style="fixed"``, and ``"auto"`` in its fixed range).
    style : {"sig", "fixed", "auto"}
        ``"sig"``: ``f"{x:.{digits}g}"`` (``0.00839``, ``1.07e+04``); ``"fixed"``: ``f"{x:.{digits}f}"``
        (``3.413``); ``"auto"``: fixed for 1e-3 <= |x| < 1e4 and for 0, significant digits outside, where
        fixed decimals would print ``0.000`` or a long row of digits.

    Returns
    -------
    str
    """
    if x is None:
        return MISSING
    if isinstance(x, bool | np.bool_):
        return "yes" if x else "no"
    if isinstance(x, numbers.Integral):
        return str(int(x))
    if not isinstance(x, numbers.Real):
        return str(x)
    v = float(x)
    if math.isnan(v):
        return MISSING
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if v == 0.0:
        v = 0.0  # no "-0"
    if style == "sig":
        return f"{v:.{digits}g}"
    if style == "fixed":
        return f"{v:.{digits}f}"
    if style == "auto":
        return f"{v:.{digits}g}" if abs(v) >= 1e4 or (v != 0.0 and abs(v) < 1e-3) else f"{v:.{digits}f}"
    raise ValueError(f"fmt: style expected 'sig', 'fixed' or 'auto', got {style!r}")


def cell(text: object) -> str:
    """``text`` safe inside a Markdown table cell: ``|`` escaped, line breaks as spaces."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def table(headers: Sequence[str], rows: Iterable[Sequence[object]], align: Sequence[str | None] | str | None = None,
          *, escape: bool = False) -> str:
    """A Markdown table: a header row, the rule row and one row per entry of ``rows`` (no trailing newline).

    Parameters
    ----------
    headers : sequence of str
        Column titles, written as given (escape ``|`` in them yourself).
    rows : iterable of sequences
        Cells; a cell that is not a string goes through :func:`fmt` with its defaults.
    align : str or sequence, optional
        One letter per column (``"lrc"``) or a sequence of ``"left"`` / ``"right"`` / ``"center"`` / None;
        None leaves every column to the renderer's default (``---``).
    escape : bool
        Pass every cell through :func:`cell` (text that may hold ``|`` or line breaks).
    """
    n = len(headers)
    aligns = [None] * n if align is None else list(align)
    if len(aligns) != n:
        raise ValueError(f"table: align gives {len(aligns)} columns, headers {n}")
    try:
        rules = [_ALIGN_RULE[a] for a in aligns]
    except KeyError as exc:
        raise ValueError(f"table: align expected l/r/c (left/right/center), got {exc.args[0]!r}") from None
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join(rules) + "|"]
    for row in rows:
        row = list(row)
        if len(row) != n:
            raise ValueError(f"table: a row has {len(row)} cells, the headers {n}: {row!r}")
        texts = [c if isinstance(c, str) else fmt(c) for c in row]
        lines.append("| " + " | ".join(cell(t) if escape else t for t in texts) + " |")
    return "\n".join(lines)


def text_table(headers: Sequence[str], rows: Iterable[Sequence[object]], align: str | None = None, *,
               rule: bool = True, gap: int = 2) -> str:
    """An aligned plain-text table for a terminal: columns padded to their widest cell, ``gap`` spaces apart.

    ``align`` has one letter per column, ``l`` or ``r`` (default: all left); ``rule`` adds a line of dashes under
    the headers. Trailing spaces are stripped from every line. Cells that are not strings go through :func:`fmt`.
    """
    rows = [[c if isinstance(c, str) else fmt(c) for c in row] for row in rows]
    n = len(headers)
    align = align or "l" * n
    if len(align) != n or set(align) - {"l", "r"}:
        raise ValueError(f"text_table: align expected {n} letters l/r, got {align!r}")
    widths = [max([len(h)] + [len(r[k]) for r in rows]) for k, h in enumerate(headers)]

    def line(cells):
        return (" " * gap).join(c.rjust(w) if a == "r" else c.ljust(w)
                                for c, w, a in zip(cells, widths, align, strict=True)).rstrip()

    head = [line(headers)] + ([line(["-" * w for w in widths])] if rule else [])
    return "\n".join(head + [line(r) for r in rows])
