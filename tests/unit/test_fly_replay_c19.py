"""A fly log's replay reads C19 at the flight's formation end, not at the paper's fixed 28 s (finding 13).

On main a 10 s flight's replay checked C19 at 28 s, found no sample and reported it as failed: every
short flight "failed" by construction.
"""

from pathlib import Path

import pytest

pytest.importorskip("cflib")

from repro.fly.flight import FlightOptions, fly  # noqa: E402
from repro.io.config import load_scenario  # noqa: E402
from repro.replays.pipeline import replay  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    s = load_scenario(ROOT / "configs/fly/triangle.toml",
                      overrides=["sim.duration=3.0", "scenario.snapshot_times=[0.0]"])
    out = tmp_path_factory.mktemp("c19") / "f"
    res = fly(s, out, FlightOptions(fast=True, takeoff_s=1.5, charge_compute=False))
    assert res.completed
    return s, out


def test_c19_is_read_at_the_formation_end(flight):
    s, out = flight
    c19 = replay(out / "poses.csv", out / "replay.toml", controller=False).summary["c19"]
    assert c19["evaluated_at_s"] == pytest.approx(s.sim.duration - s.nmpc.h, abs=s.nmpc.h)
    assert isinstance(c19["holds"], bool)


def test_a_log_shorter_than_the_check_time_is_not_evaluated_not_failed(flight, tmp_path):
    s, out = flight
    text = (out / "replay.toml").read_text()
    cfg = tmp_path / "replay.toml"
    cfg.write_text("\n".join(ln for ln in text.splitlines() if not ln.startswith("c19_time_s")) + "\n")
    c19 = replay(out / "poses.csv", cfg, controller=False).summary["c19"]  # the paper's 28 s
    assert c19["holds"] is None and c19["note"].startswith("not evaluated: the log ends")
