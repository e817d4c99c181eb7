"""The README is the landing page, and its numbers are the generated files' numbers.

Every number the README quotes from ``paper_check/REPORT.md`` (written by ``make figures``) or ``BENCHMARKS.md``
(``make bench``) is read back from that file here: a rerun that changes one makes this test name the stale
sentence, so a quoted number cannot silently go out of date. A quoted number agrees when it is the file's value
rounded to the decimals the README shows; a bound ("< 0.003 m") when every value it covers is below it. The
README itself stays a landing page: at most about 150 lines, the two commands and CI's time in its first 40, and
one link into docs/ for every section the long README had.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"


@dataclass(frozen=True)
class Sources:
    """The generated files, split where the same claim appears twice (the paper runs, then the vehicle)."""

    report: str
    bench: str

    @property
    def paper_runs(self) -> str:
        return self.report[:self.report.index("## Errata")]

    @property
    def vehicle(self) -> str:
        return self.report[self.report.index("## The same claims on a third-party vehicle model"):]

    @property
    def vehicle_flights(self) -> str:
        start = self.bench.index("## Third-party vehicle flights")
        return self.bench[start:self.bench.index("\n## ", start + 1)]

    def row(self, text: str, first_cell: str) -> str:
        """The Markdown table row whose first cell is ``first_cell``."""
        rows = [ln for ln in text.splitlines() if ln.startswith(f"| {first_cell} |")]
        assert len(rows) == 1, f"expected one row {first_cell!r}, found {len(rows)}"
        return rows[0]


def _num(pattern: str, text: str) -> float:
    found = re.findall(pattern, text)
    assert len(found) == 1, f"{pattern!r}: expected one match in the generated file, found {len(found)}"
    return float(found[0])


@dataclass(frozen=True)
class Quote:
    """A sentence of the README that quotes numbers: ``pattern`` captures each, ``values`` gives for each capture
    the values of the generated files it stands for; ``kind`` is ``"rounded"`` or ``"below"`` (a bound)."""

    name: str
    pattern: str
    values: Callable[[Sources], list[list[float]]]
    kind: str = "rounded"


def _c16_qps(s: Sources) -> list[list[float]]:
    row = s.row(s.paper_runs, "C16")
    failed = [int(k) for k in re.findall(r"(\d+) failed of \d+ QPs", row)]
    assert failed and not any(failed), f"the README says no failed QP; REPORT.md C16: {row}"
    return [[sum(int(k) for k in re.findall(r"failed of (\d+) QPs", row))]]


def _vehicle_flights_collision_free(s: Sources) -> list[list[float]]:
    # the README names the hexagon, letters, crossing, crosswind and hardware flights on RotorPy collision-free
    for run in ("hexagon", "letters", "crossing", "hexagon_crosswind", "hardware"):
        cells = [c.strip() for c in s.row(s.vehicle_flights, run).strip("|").split("|")]
        d_ij, d_im = float(cells[4]), cells[5]
        assert d_ij > 1 and (d_im == "–" or float(d_im) > 0), f"BENCHMARKS.md {run}: min d_ij {d_ij}, d_im {d_im}"
    cells = [c.strip() for c in s.row(s.vehicle_flights, "hardware").strip("|").split("|")]
    return [[float(cells[5])]]


def _c15_vehicle(s: Sources) -> list[list[float]]:
    row = s.row(s.vehicle, "C15")
    assert row.rstrip().endswith("| yes |"), f"the README says C15 holds on the vehicle; REPORT.md: {row}"
    errs = [float(x) for x in re.findall(r"max \\\|\\\|p - z\\\|\\\| = ([\d.]+) m", row)]
    return [[min(errs)], [max(errs)]]


def _gamma_min(s: Sources) -> list[list[float]]:
    row = s.row(s.paper_runs, "C18")
    exact = [float(x) for x in re.findall(r"(?:hexagon|M|A|S) ([\d.]+) vs [\d.]+", row)]
    assert len(exact) == 4, row
    return [[min(exact)], [max(exact)]]


QUOTES = [
    Quote("make figures wall time (the command line)", r"paper_check/REPORT\.md \(([\d.]+) s\)",
          lambda s: [[_num(r"Wall time: ([\d.]+) s", s.bench)]]),
    Quote("make figures wall time", r"`make figures` took ([\d.]+) s with every run simulated",
          lambda s: [[_num(r"Wall time: ([\d.]+) s", s.bench)]]),
    Quote("min d_ij of the paper runs", r"min d_ij ([\d.]+) hexagon, ([\d.]+)\s+letters",
          lambda s: [[_num(r"hexagon: min d_ij = ([\d.]+)", s.row(s.paper_runs, "C6"))],
                     [_num(r"letters: min d_ij = ([\d.]+) at", s.row(s.paper_runs, "C6"))]]),
    Quote("min d_im of the paper runs", r"min d_im \+([\d.]+) m both",
          lambda s: [[_num(r"hexagon: min d_im = \+([\d.]+) m", s.row(s.paper_runs, "C7")),
                      _num(r"letters: min d_im = \+([\d.]+) m", s.row(s.paper_runs, "C7"))]]),
    Quote("final formation error of the paper runs", r"ε_f/\|E\| < ([\d.]+) m at the end",
          lambda s: [[_num(r"hexagon: eps_f/\\\|E\\\| at end ([\d.]+) m", s.row(s.paper_runs, "C8")),
                      _num(r"S ([\d.]+) m \|", s.row(s.paper_runs, "C8"))]], kind="below"),
    Quote("QPs of the paper runs, none failed", r"no failed QP in ([\d,]+)", _c16_qps),
    Quote("crossing swap in the paper's mode", r"In the crossing swap it reaches\s+d_ij = ([\d.]+)",
          lambda s: [[_num(r"min d_ij ([\d.]+) vs [\d.]+", s.row(s.paper_runs, "C12"))]]),
    Quote("letters in the paper's mode", r"each other reach ([\d.]+)\.",
          lambda s: [[_num(r"\"first\" mode: min d_ij = ([\d.]+)", s.row(s.paper_runs, "C6"))]]),
    Quote("exact gamma_min of the paper's topologies", r"exact γ_min ([\d.]+)–([\d.]+)", _gamma_min),
    Quote("C15 on the vehicle", r"Claim C15 holds\s+there\s+too:\s+final\s+max\s+‖p − z‖\s+([\d.]+)–([\d.]+) m",
          _c15_vehicle),
    Quote("E15's growth of the safety ellipsoid", r"the safety ellipsoid grows ~(\d+)×",
          lambda s: [[_num(r"inflates the safety ellipsoid about (\d+)x", s.row(s.report, "E15"))]]),
    Quote("the hardware flight on the vehicle", r"the hardware\s+scenario \(min d_im \+([\d.]+) m;",
          _vehicle_flights_collision_free),
]


def _value(quoted: str) -> tuple[float, int]:
    """The number a README quote shows and its decimals (``−0.037`` -> (-0.037, 3); ``21,800`` -> (21800, 0))."""
    text = quoted.replace(",", "").replace("−", "-")
    return float(text), len(text.partition(".")[2])


def disagreements(readme: str, sources: Sources, quotes=QUOTES) -> list[str]:
    """One line per quote the README does not hold, or holds with a number the generated files do not give."""
    out = []
    for q in quotes:
        found = list(re.finditer(q.pattern, readme))
        if len(found) != 1:
            out.append(f"{q.name}: expected one sentence matching {q.pattern!r} in the README, found {len(found)}")
            continue
        for quoted, values in zip(found[0].groups(), q.values(sources), strict=True):
            shown, decimals = _value(quoted)
            for v in values:
                ok = v < shown if q.kind == "below" else abs(v - shown) <= 0.5 * 10.0 ** -decimals + 1e-12
                if not ok:
                    what = "is not below" if q.kind == "below" else "is not, rounded,"
                    out.append(f"{q.name}: the README says {quoted}; the generated file's {v:g} {what} that")
    return out


def _sources() -> Sources:
    return Sources(report=(ROOT / "paper_check/REPORT.md").read_text(encoding="utf-8"),
                   bench=(ROOT / "BENCHMARKS.md").read_text(encoding="utf-8"))


#: the quotes of the paper runs, which docs/figures.md ("What the runs show", the README's section before it was cut)
#: holds in the same sentences
PAPER_RUN_QUOTES = [q for q in QUOTES if q.name.endswith(("of the paper runs", "none failed", "paper's mode",
                                                          "paper's topologies"))]


def test_readme_numbers_are_the_generated_files_numbers():
    assert disagreements(README.read_text(encoding="utf-8"), _sources()) == []


def test_the_figures_page_quotes_the_same_numbers():
    assert len(PAPER_RUN_QUOTES) == 7
    page = (ROOT / "docs/figures.md").read_text(encoding="utf-8")
    assert disagreements(page[page.index("## What the runs show"):], _sources(), PAPER_RUN_QUOTES) == []


def test_a_stale_or_missing_number_is_named():
    readme, sources = README.read_text(encoding="utf-8"), _sources()
    stale = readme.replace("1.306 hexagon", "1.307 hexagon")
    assert disagreements(stale, sources) == [
        "min d_ij of the paper runs: the README says 1.307; the generated file's 1.306 is not, rounded, that"]
    bound = re.sub(r"ε_f/\|E\| < [\d.]+ m", "ε_f/|E| < 0.002 m", readme)
    assert [d.split(":")[0] for d in disagreements(bound, sources)] == ["final formation error of the paper runs"]
    gone = readme.replace("no failed QP in", "no failed QP among")
    assert disagreements(gone, sources)[0].startswith("QPs of the paper runs, none failed: expected one sentence")
    # a verdict the README states is checked too: C15 on the vehicle must still say "yes"
    cut = sources.report.index("## The same claims on a third-party vehicle")
    fails = Sources(report=sources.report[:cut] + re.sub(r"(\| C15 \|[^\n]*)\| yes \|", r"\1| **no** |",
                                                         sources.report[cut:]), bench=sources.bench)
    with pytest.raises(AssertionError, match="C15 holds"):
        disagreements(readme, fails)


def test_the_readme_limits_are_the_preflight_limits():
    # not generated files, but the code's constants: the README's limit sentence names them
    from repro.core import preflight

    text = " ".join(README.read_text(encoding="utf-8").split())
    limits = re.search(r"beyond ([\d,]+) control steps, (\d+) GiB of estimated memory or (\d+) h", text)
    steps, gib, hours = limits.groups()
    assert int(steps.replace(",", "")) == preflight.MAX_STEPS
    assert int(gib) * 2**30 == preflight.MEMORY_LIMIT_BYTES and int(hours) * 3600 == preflight.WORK_LIMIT_S


def test_rounding_rule():
    assert _value("−0.037") == (-0.037, 3) and _value("21,800") == (21800.0, 0)
    assert not disagreements("x 0.39 y", Sources("", ""), [Quote("q", r"x ([\d.]+) y", lambda s: [[0.394]])])
    assert disagreements("x 0.39 y", Sources("", ""), [Quote("q", r"x ([\d.]+) y", lambda s: [[0.396]])])


# ------------------------------------------------------------------------------------------- the landing page

#: every section of the README before it became a landing page (issue 22) that moved into docs/, and where it lives
#: now: the README must link there, and tests/unit/test_docs.py resolves each link to its file and heading ("What it
#: reproduces" stayed: the README's first paragraph and its "What the runs show")
MOVED_SECTIONS = {
    "The figures": "docs/figures.md#the-figures",
    "What the runs show": "docs/figures.md#what-the-runs-show",
    "From Python": "docs/running.md#from-python",
    "Changing a scenario": "docs/running.md#changing-a-scenario",
    "Flying another vehicle": "docs/vehicle.md#summary",
    "Flying real Crazyflies": "docs/hardware.md#summary",
    "Checking a graph against Theorem 3.1": "docs/spectral.md#from-the-command-line",
    "Replaying a motion-capture log": "docs/replay.md",
    "Sweeps, Monte Carlo and faults": "docs/sweeps.md",
    "Benchmarks": "docs/benchmarks.md",
    "How the NMPC is solved": "docs/numerics.md#summary-how-the-nmpc-is-solved",
    "Notation": "docs/layout.md",
    "Layout": "docs/layout.md",
    "Exit codes and limits": "docs/limits.md",
}


def test_every_former_section_is_one_click_away():
    text = README.read_text(encoding="utf-8")
    links = set(re.findall(r"\]\(([^)\s]+)\)", text))
    assert {name: target for name, target in MOVED_SECTIONS.items() if target not in links} == {}


def test_the_readme_is_a_landing_page():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 150
    head = "\n".join(lines[:40])
    assert "make figures" in head and "make test" in head
    assert re.search(r"CI runs `\.ci/run` [^:]*: \d+ min \d+ s at revision [0-9a-f]{7}", head), \
        "CI's measured time, and the revision it was measured on, in the first 40 lines"


def test_the_docs_index_lists_every_page():
    index = (ROOT / "docs/README.md").read_text(encoding="utf-8")
    pages = {p.name for p in (ROOT / "docs").glob("*.md")} - {"README.md"}
    listed = set(re.findall(r"\]\(([\w-]+\.md)\)", index))
    assert listed == pages
