"""The paper-check report shows each verdict in its column although the rows' text holds "|" and line breaks.

The claims' and errata's texts quote norms (``max ||p - z||``, ``eps_f/|E|``, ``max|L 1|``, as the rows of
claims_sim.py, claims_theory.py and errata.py do): written into a Markdown table unescaped, each ``|`` opens a new
cell, the row gets more cells than the header and the "holds" cell is pushed out of its column (GitHub drops the
extra cells: a "**no**" is no longer shown). A line break ends the row early. The errata table shows the numeric demonstration, or "text only" when there is none.
"""

import re

from repro.experiments import claims, claims_report, errata

_CELL_SPLIT = re.compile(r"(?<!\\)\|")  # a cell border: a "|" that is not escaped


def _cells(line: str) -> list[str]:
    """The cells of one Markdown table row, split at unescaped "|" as a Markdown renderer does."""
    parts = _CELL_SPLIT.split(line)
    assert parts[0] == "" and parts[-1] == "", line  # the row starts and ends with a border
    return [p.strip() for p in parts[1:-1]]


def _rows(text: str, first: str) -> dict[str, list[str]]:
    """The table rows whose first cell starts with ``first``, by that cell."""
    out = {}
    for line in text.splitlines():
        if line.startswith(f"| {first}"):
            cells = _cells(line)
            out[cells[0]] = cells
    return out


def _claim(cid: str, holds, code_gives: str) -> claims.ClaimResult:
    return claims.ClaimResult(cid, "Sec. IV, max ||v_i - v*||", f"statement {cid}",
                              "max_i ||p_i - z_i|| -> 0", code_gives, holds)


def test_a_no_stays_in_the_holds_column_when_the_row_quotes_norms():
    rows = [_claim("C1", False, "hexagon: max ||p - z|| = 0.2 m, eps_f/|E| = 0.06 m > 0.05 m"),
            _claim("C2", True, "max|L 1| = 0"),
            _claim("C3", False, "line one\nline two: max ||v|| = 1.2 > v_max")]
    text = claims_report.render_report(rows, [])
    table = _rows(text, "C")
    assert set(table) == {"C1", "C2", "C3"}  # a line break would have cut C3's row
    assert all(len(cells) == len(claims_report._CLAIM_HEADERS) for cells in table.values())
    assert {cid: cells[-1] for cid, cells in table.items()} == {"C1": "**no**", "C2": "yes", "C3": "**no**"}
    assert table["C1"][3] == r"hexagon: max \|\|p - z\|\| = 0.2 m, eps_f/\|E\| = 0.06 m > 0.05 m"
    assert table["C3"][3] == r"line one line two: max \|\|v\|\| = 1.2 > v_max"


def test_the_errata_table_keeps_its_columns_and_says_text_only_where_nothing_is_demonstrated():
    demos = [errata.ErratumResult("E5", "formation law (4)", "major", "+delta*_ij",
                                  "max||z_i-z_j+d*_ij|| = 0, eps_f = 36.000"),
             errata.ErratumResult("E7", "Laplacian |L|", "minor", "drop a_ii\nfrom L", "")]
    text = claims_report.render_report([_claim("C1", True, "ok")], demos)
    table = _rows(text, "E")
    assert set(table) == {"E5", "E7"}
    assert all(len(cells) == 5 for cells in table.values())
    assert table["E5"][4] == r"max\|\|z_i-z_j+d*_ij\|\| = 0, eps_f = 36.000"  # the demonstration, as given
    assert table["E7"][4] == "text only"
    assert table["E7"][1:4] == [r"Laplacian \|L\|", "minor", "drop a_ii from L"]

