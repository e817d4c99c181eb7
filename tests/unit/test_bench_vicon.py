"""`repro bench vicon`: a generated log is read in a fresh interpreter and its numbers are reported (structure only,
never memory or time thresholds: those are measured by the benchmark, not asserted)."""

from repro.benchmarks.vicon_memory import SUBJECTS, render_markdown, vicon_memory_benchmark


def test_small_log_is_generated_read_and_reported():
    r = vicon_memory_benchmark(frames=(300,))
    (row,) = r["rows"]
    assert (row["frames"], row["subjects"]) == (300, SUBJECTS)
    assert row["parsed_cells_mb"] * 2**20 == 300 * (2 + 6 * SUBJECTS) * 8  # Frame, Sub Frame, RX..TZ per subject
    assert row["frames_table_mb"] > 0 and row["seconds"] > 0
    assert 0 < row["after_imports_mb"] <= row["peak_rss_mb"]  # the peak includes the imports
    text = render_markdown(r)
    assert text.startswith("## Vicon reader memory (`repro bench vicon`)")
    assert "| 300 |" in text
