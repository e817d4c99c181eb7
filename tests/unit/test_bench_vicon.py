"""`repro bench vicon`: a generated log is read in a fresh interpreter and its numbers are reported (structure only,
never memory or time thresholds: those are measured by the benchmark, not asserted)."""

import csv

from repro.benchmarks.vicon_memory import SUBJECTS, measure, render_markdown, vicon_memory_benchmark, write_log


def test_small_log_is_generated_read_and_reported():
    r = vicon_memory_benchmark(frames=(300,))
    (row,) = r["rows"]
    assert (row["frames"], row["subjects"]) == (300, SUBJECTS)
    assert row["frames_table_mb"] > 0 and row["seconds"] > 0
    assert 0 < row["after_imports_mb"] <= row["peak_rss_mb"]  # the peak includes the imports
    text = render_markdown(r)
    assert text.startswith("## Vicon reader memory (`repro bench vicon`)")
    assert "| 300 |" in text


def test_the_parsed_cells_are_those_of_the_file(tmp_path):
    """The parsed-cell size is rows x columns x 8 bytes of the file itself, counted here with the csv module."""
    path = tmp_path / "log.csv"
    write_log(path, 120, n_subjects=3)
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    k = next(i for i, r in enumerate(rows) if r and r[0] == "Frame")
    header, data = rows[k], [r for r in rows[k + 2 :] if r]  # after the header and its units row
    r = measure(path)
    assert (r["frames"], r["subjects"]) == (len(data), 3)
    assert r["parsed_cells_mb"] * 2**20 == len(data) * len(header) * 8
