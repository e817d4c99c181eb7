"""The third-party vehicle table of paper_check/REPORT.md: evaluated from results/vehicle, never simulated."""

from pathlib import Path

from repro.experiments import claims, claims_report, errata

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
CLAIMS = CONFIGS.parent / "paper_check" / "claims.toml"
TITLE = "## The same claims on a third-party vehicle model (RotorPy Crazyflie, simulated)"


def test_vehicle_table_lists_the_flight_claims_and_says_how_to_make_the_runs(tmp_path):
    ctx = claims.ClaimContext(config_root=CONFIGS, claims_path=CLAIMS, results_root=tmp_path / "vehicle")
    text = claims_report.render_vehicle_table(claims.evaluate(claims_report.VEHICLE_CLAIMS, ctx))
    rows = [line for line in text.splitlines() if line.startswith("| C")]
    assert TITLE in text
    assert [r.split("|")[1].strip() for r in rows] == list(claims_report.VEHICLE_CLAIMS)
    assert all("not evaluated" in r and "make vehicle" in r for r in rows)  # no runs: which target makes them


def test_write_report_appends_the_vehicle_table_read_from_results_vehicle(tmp_path, monkeypatch):
    seen = []

    def fake_evaluate(ids, ctx):  # record where each table reads its runs (the real claims cost ~20 s)
        seen.append((None if ids is None else tuple(ids), Path(ctx.results_root)))
        return []

    monkeypatch.setattr(claims, "evaluate", fake_evaluate)
    monkeypatch.setattr(errata, "evaluate_errata", lambda ctx: [])
    path = claims_report.write_report(tmp_path / "REPORT.md", {}, config_root=CONFIGS, results_root=tmp_path / "res",
                            claims_path=CLAIMS)
    assert TITLE in path.read_text()
    assert seen == [(None, tmp_path / "res"), (claims_report.VEHICLE_CLAIMS, tmp_path / "res" / "vehicle")]


def test_the_vehicle_table_reads_the_hardware_flight_too_and_the_paper_table_does_not(tmp_path):
    def rows(root):
        ctx = claims.ClaimContext(config_root=CONFIGS, claims_path=CLAIMS, results_root=root)
        return {r.id: r.code_gives for r in claims.evaluate(claims_report.VEHICLE_CLAIMS, ctx)}

    vehicle, paper = rows(tmp_path / "vehicle"), rows(tmp_path / "results")
    per_run = [c for c in claims_report.VEHICLE_CLAIMS if c != "C8"]  # C8 is read on the hexagon alone
    assert all("'hardware'" in vehicle[c] for c in per_run)
    assert not any("hardware" in text for text in paper.values())


def test_claims_use_the_runs_handed_in_instead_of_reading_the_results_root(tmp_path):
    """The figure pipeline hands its loaded runs to the report: the claims read those, not ``results_root``."""
    from types import SimpleNamespace

    import numpy as np

    runs = {name: (None, None, SimpleNamespace(eps_v=np.array([[9.0, 9.0], [0.01, v]])), {})
            for name, v in (("hexagon", 0.02), ("letters", 0.03))}
    (handed,) = claims.evaluate(["C9"], claims.ClaimContext(config_root=CONFIGS, claims_path=CLAIMS,
                                                            results_root=tmp_path, runs=runs))
    assert handed.holds is True
    assert "hexagon: max_i ||v_i - v*|| at end = 0.0200 m/s; letters: max_i ||v_i - v*|| at end = 0.0300" in \
        handed.code_gives
    (absent,) = claims.evaluate(["C9"], claims.ClaimContext(config_root=CONFIGS, claims_path=CLAIMS,
                                                            results_root=tmp_path))
    assert absent.holds is None  # the same empty results_root without them: nothing to read
