"""The logs of data/ are those the current code flies: each records the code digest, config and export that made
it (data/<file>.json), a log of another digest fails here with one line saying to run `make data`, and the
numbers data/README.md states about a log are those its provenance records.

Oracles: the digests are recomputed by repro.io.results / repro.io.config (what a rerun would reuse by); the
staleness rules are exercised on a copy of the manifest with one thing changed at a time; sha256 by hashlib.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
from pathlib import Path

import pytest

from repro.experiments import shipped_logs as logs

ROOT = Path(__file__).resolve().parents[2]
MANIFEST = ROOT / "data" / "logs.toml"
SPECS = logs.load_log_manifest(MANIFEST)


def test_every_csv_in_data_is_in_the_manifest():
    assert sorted(p.name for p in (ROOT / "data").glob("*.csv")) == sorted(s.file.name for s in SPECS)


@pytest.mark.parametrize("spec", SPECS, ids=[s.file.name for s in SPECS])
def test_the_shipped_log_was_made_by_the_current_code(spec):
    why = logs.stale_reason(spec)
    assert why is None, f"data/{spec.file.name} is stale: {why}; run `make data`"


@pytest.mark.parametrize("spec", SPECS, ids=[s.file.name for s in SPECS])
def test_the_provenance_describes_the_file(spec):
    prov = json.loads(logs.provenance_path(spec).read_text())
    assert prov["sha256"] == hashlib.sha256(spec.file.read_bytes()).hexdigest()
    assert prov["bytes"] == spec.file.stat().st_size and prov["simulated"] is True
    rows = [ln for ln in spec.file.read_text().splitlines()[5:] if ln[:1].isdigit()]
    assert prov["frames"] == len(rows)
    for key in ("code_digest", "config_digest", "config", "git_revision", "versions", "gaps", "summary"):
        assert prov[key] not in (None, "", {}), key


def _copy(tmp_path) -> list[logs.LogSpec]:
    """The manifest, logs and provenance copied to tmp_path/data (configs read where they are)."""
    (tmp_path / "data").mkdir()
    for spec in SPECS:
        shutil.copy(spec.file, tmp_path / "data" / spec.file.name)
        shutil.copy(logs.provenance_path(spec), tmp_path / "data" / logs.provenance_path(spec).name)
    text = MANIFEST.read_text().replace('"../configs/', f'"{(ROOT / "configs").as_posix()}/')
    (tmp_path / "data" / "logs.toml").write_text(text)
    return logs.load_log_manifest(tmp_path / "data" / "logs.toml")


def test_each_kind_of_change_makes_a_log_stale(tmp_path):
    spec = _copy(tmp_path)[0]
    assert logs.stale_reason(spec) is None
    prov_path = logs.provenance_path(spec)
    prov = json.loads(prov_path.read_text())
    for key, value in (("code_digest", "0" * 16), ("config_digest", "1" * 16), ("export_digest", "2" * 16),
                       ("export", {**prov["export"], "seed": 1})):
        prov_path.write_text(json.dumps({**prov, key: value}))
        assert key in logs.stale_reason(spec)
    prov_path.write_text(json.dumps(prov))
    with spec.file.open("a") as fh:
        fh.write("\n")
    assert "sha256 differs" in logs.stale_reason(spec)
    prov_path.unlink()
    assert "no provenance file" in logs.stale_reason(spec)
    spec.file.unlink()
    assert "missing" in logs.stale_reason(spec)


def test_make_log_flies_a_stale_log_and_keeps_a_current_one(tmp_path):
    cfg = tmp_path / "short.toml"
    cfg.write_text(f'extends = "{(ROOT / "configs" / "scenarios" / "hardware.toml").as_posix()}"\n'
                   "[sim]\nduration = 2.0\n[scenario]\nsnapshot_times = [0.0]\n")
    (tmp_path / "logs.toml").write_text('[[logs]]\nfile = "short.csv"\nconfig = "short.toml"\nlead_in_s = 0.5\n')
    (spec,) = logs.load_log_manifest(tmp_path / "logs.toml")
    path, why = logs.make_log(spec, tmp_path / "runs")
    assert why == "short.csv is missing" and logs.stale_reason(spec) is None
    before = path.stat().st_mtime_ns, logs.provenance_path(spec).stat().st_mtime_ns
    assert logs.make_log(spec, tmp_path / "runs") == (path, None)  # current: not rewritten
    assert (path.stat().st_mtime_ns, logs.provenance_path(spec).stat().st_mtime_ns) == before
    cfg.write_text(cfg.read_text().replace("duration = 2.0", "duration = 2.5"))  # the config changed: refly
    _, why = logs.make_log(spec, tmp_path / "runs")
    assert "config_digest" in why and logs.stale_reason(spec) is None
    assert json.loads(logs.provenance_path(spec).read_text())["frames"] == int(round((2.5 + 0.5) * 100)) + 1


def test_a_bad_manifest_fails_in_one_line(tmp_path):
    from repro.errors import ConfigError

    bad = tmp_path / "logs.toml"
    bad.write_text('[[logs]]\nfile = "a.csv"\nconfig = "b.toml"\nnoise = 1\n')
    with pytest.raises(ConfigError, match=r"logs\[0\]: unknown key 'noise'; allowed: config, file"):
        logs.load_log_manifest(bad)


def test_the_numbers_data_readme_states_about_a_log_are_its_provenance():
    text = (ROOT / "data" / "README.md").read_text()
    for spec in SPECS:
        prov = json.loads(logs.provenance_path(spec).read_text())
        section = text.split(f"`{spec.file.name}`", 1)[1].split("\n## ", 1)[0]
        # the occlusion table: subject, log time, duration, as the export drew them
        rows = re.findall(r"\| (cf\d) \| ([\d.]+) \| ([\d.]+) \|", section)
        assert rows == [(g["subject"], f"{g['start_s']:.2f}", f"{g['duration_s']:.2f}") for g in prov["gaps"]]
        assert f"frames 1 … {prov['frames']}" in section
        e = prov["export"]
        if "What it holds" in section:  # the section that describes the export options states the recorded ones
            for quoted in (f"at {e['rate_hz']:g} Hz", f"{e['lead_in_s']:g} s of hover", f"σ = {e['noise_mm']:g} mm",
                           f"rounded to {e['resolution_mm']:g} mm", f"{e['gaps']} occlusions (seed {e['seed']})",
                           f"then the {prov['config']['sim']['duration']:g} s run"):
                assert quoted in section, quoted
        for quoted in re.findall(r"\b\d+\.\d{3,}\b", section):  # any other number with 3+ decimals is recorded
            assert quoted in json.dumps(prov) or quoted in _rounded(prov["summary"]), quoted


def _rounded(summary: dict) -> str:
    return " ".join(f"{v:.3f} {v:.4f} {v:+.3f} {v:+.4f}" for v in summary.values() if isinstance(v, float))
