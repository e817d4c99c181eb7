"""Running ``repro simulate`` in-process on the short hexagon, for the tests of refusals and verdicts."""

from __future__ import annotations

from pathlib import Path

from repro.cli import main

ROOT = Path(__file__).resolve().parents[1]
SHORT = ROOT / "configs" / "hexagon_short.toml"


def run_simulate(capsys, tmp_path, *argv: str, duration: float) -> tuple[int, str, str]:
    """``repro simulate`` of the short hexagon for ``duration`` [s] into ``tmp_path/run``, with extra ``argv``:
    (exit code, stdout, stderr)."""
    code = main(["simulate", str(SHORT), "--out", str(tmp_path / "run"), "--set", f"sim.duration={duration}",
                 "--set", "scenario.snapshot_times=[]", "--no-progress", *argv])
    out, err = capsys.readouterr()
    return code, out, err
