"""Tests of repro.io.tables: the number formatter and the Markdown / plain-text table renderers of every report.

Oracles: hand-written expected strings for the edge cases; for the precision, the value parsed back from the
text (float()) against the number, with the rounding bound of the stated digits; for the tables, an independent
parser (split on unescaped pipes) that must give the cells back.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from repro.io.tables import MISSING, cell, fmt, table, text_table

FINITE = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e300, max_value=1e300)


@pytest.mark.parametrize("value, digits, style, expected", [
    (0, 3, "sig", "0"),
    (0.0, 3, "sig", "0"),
    (-0.0, 3, "sig", "0"),  # no "-0"
    (-0.0, 3, "fixed", "0.000"),
    (0.0, 3, "auto", "0.000"),
    (-1.23456, 3, "sig", "-1.23"),
    (-1.23456, 2, "fixed", "-1.23"),
    (-1e-9, 4, "fixed", "-0.0000"),  # a tiny negative stays visibly negative (a clearance violation)
    (float("nan"), 3, "sig", MISSING),
    (None, 3, "fixed", MISSING),
    (np.nan, 3, "auto", MISSING),
    (float("inf"), 3, "sig", "inf"),
    (-np.inf, 2, "fixed", "-inf"),
    (1.23456e20, 3, "sig", "1.23e+20"),
    (1.23456e20, 3, "auto", "1.23e+20"),
    (12345.678, 1, "fixed", "12345.7"),
    (12345.678, 3, "auto", "1.23e+04"),
    (9999.5, 3, "auto", "9999.500"),
    (1.2345e-9, 3, "sig", "1.23e-09"),
    (1.2345e-9, 3, "fixed", "0.000"),
    (1.2345e-9, 3, "auto", "1.23e-09"),
    (0.001, 3, "auto", "0.001"),
    (0.00839, 3, "sig", "0.00839"),
    (7, 3, "fixed", "7"),  # integers are their digits whatever the style
    (np.int64(-42), 3, "sig", "-42"),
    (10**30, 3, "sig", str(10**30)),
    (True, 3, "sig", "yes"),
    (np.False_, 3, "fixed", "no"),
    ("text", 3, "sig", "text"),
    (np.float32(0.5), 2, "fixed", "0.50"),
])
def test_fmt_edge_cases(value, digits, style, expected):
    assert fmt(value, digits, style=style) == expected


def test_fmt_refuses_an_unknown_style():
    with pytest.raises(ValueError, match="style expected"):
        fmt(1.0, style="engineering")


def _significant_digits(text: str) -> int:
    mantissa = text.lstrip("-").split("e")[0].replace(".", "").lstrip("0")
    return len(mantissa)


@given(FINITE, st.integers(1, 8))
def test_sig_rounds_to_the_stated_significant_digits(x, digits):
    text = fmt(x, digits)
    assert _significant_digits(text) <= digits  # %g drops trailing zeros, never adds digits
    back = float(text)
    if x == 0:
        assert back == 0.0
    else:
        # half a unit in the last kept place: |x| * 5e-digits bounds it (relative to the larger of x and back)
        assert abs(back - x) <= 5 * 10.0 ** (-digits) * max(abs(x), abs(back)) * (1 + 1e-12)


@given(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12), st.integers(0, 6))
def test_fixed_rounds_to_the_stated_decimals(x, digits):
    text = fmt(x, digits, style="fixed")
    decimals = text.split(".")[1] if "." in text else ""
    assert len(decimals) == digits
    # half a unit in the last decimal, plus the binary representation error of x itself
    assert abs(float(text) - x) <= 0.5 * 10.0 ** (-digits) + 4 * math.ulp(x)


@given(FINITE)
def test_auto_is_fixed_inside_its_range_and_significant_outside(x):
    text = fmt(x, 3, style="auto")
    inside = x == 0 or 1e-3 <= abs(x) < 1e4
    assert text == (fmt(x, 3, style="fixed") if inside else fmt(x, 3, style="sig"))


# ---------------------------------------------------------------------------------- tables


def _parse_markdown(text: str) -> tuple[list[str], list[str], list[list[str]]]:
    """Headers, rule cells and body cells of a GitHub table, by splitting on pipes not preceded by a backslash."""
    lines = text.split("\n")

    def cells(line):
        assert line.startswith("| ") or line.startswith("|-") or line.startswith("|:"), line
        inner = line[1:-1]
        parts = re.split(r"(?<!\\)\|", inner)
        return [p.strip().replace("\\|", "|") for p in parts]

    return cells(lines[0]), cells(lines[1]), [cells(line) for line in lines[2:]]


#: cell text: no control characters, and no backslash (a cell ending in one would escape the next pipe; no report
#: writes one)
CELL_TEXT = st.text(st.characters(blacklist_categories=("Cs", "Cc"), blacklist_characters="\\"), max_size=12)


@given(st.lists(st.lists(CELL_TEXT, min_size=3, max_size=3), max_size=6))
def test_markdown_table_round_trips_through_an_independent_parser(rows):
    text = table(["a", "b", "c"], rows, escape=True)
    headers, rule, body = _parse_markdown(text)
    assert headers == ["a", "b", "c"] and rule == ["---", "---", "---"]
    assert body == [[c.strip() for c in r] for r in rows]


def test_markdown_table_alignment_and_number_cells():
    text = table(["n", "x", "name"], [[3, 0.5, "a|b"], [np.int64(10), None, "c"]], align="rlc", escape=True)
    assert text.split("\n") == ["| n | x | name |", "|---:|---|:---:|", "| 3 | 0.5 | a\\|b |",
                                 f"| 10 | {MISSING} | c |"]
    assert table(["x"], [], align=["right"]) == "| x |\n|---:|"


def test_cell_escapes_pipes_and_line_breaks():
    assert cell("a|b\nc") == "a\\|b c"


@pytest.mark.parametrize("kwargs, message", [
    ({"rows": [[1, 2]]}, "a row has 2 cells"),
    ({"rows": [], "align": "lr"}, "align gives 2 columns"),
    ({"rows": [], "align": "lrx"}, "align expected l/r/c"),
])
def test_markdown_table_refuses_a_ragged_row_or_a_bad_alignment(kwargs, message):
    with pytest.raises(ValueError, match=message):
        table(["a", "b", "c"], **kwargs)


def test_text_table_pads_columns_and_aligns_right_where_asked():
    text = text_table(["figure", "s", "runs"], [["topo", 1.25, "hexagon"], ["a_long_stem", "12.5", "x"]],
                      align="lrl")
    assert text.split("\n") == ["figure          s  runs",
                                 "-----------  ----  -------",
                                 "topo         1.25  hexagon",
                                 "a_long_stem  12.5  x"]
    assert text_table(["a", "b"], [["x", "y"]], rule=False) == "a  b\nx  y"
    with pytest.raises(ValueError, match="align expected 2 letters"):
        text_table(["a", "b"], [], align="lc")
