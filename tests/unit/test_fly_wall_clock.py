"""A first flight on the wall clock with a cold numba cache (finding 1 of issue 19): the controller is compiled
and timed before anything is armed, and once the vehicle flies on the NMPC's attitude setpoints no setpoint
gap exceeds 100 ms. On f0a12f7 the first NMPC tick came 10-22 s after take-off, with nothing sent meanwhile.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("cflib")

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_cold_cache_first_flight_has_no_setpoint_gap_over_100_ms(tmp_path):
    cfg = tmp_path / "hover.toml"
    cfg.write_text(f'extends = "{ROOT / "configs/fly/hover.toml"}"\n[scenario]\nsnapshot_times = [0.0]\n'
                   "[sim]\nduration = 2.0\n")
    out = tmp_path / "flight"
    env = os.environ | {"NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}  # an empty cache: everything compiles
    run = subprocess.run([sys.executable, "-m", "repro.cli", "fly", str(cfg), "--mocap", "sim", "--link", "sim",
                          "--takeoff-s", "1", "--out", str(out)], env=env, capture_output=True, text=True,
                         timeout=300, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    assert "compiling and timing the controller before arming" in run.stderr
    c = pd.read_csv(out / "commands.csv")
    ev = pd.read_csv(out / "events.csv")
    t_takeoff = ev[ev.kind == "takeoff"].t_s.min()
    assert c.t_s.min() >= t_takeoff - 0.1  # nothing was sent before the take-off: the compile came first
    a = c[c.command == "attitude"].t_s.to_numpy()
    hl = c[c.command.str.startswith("hl_")]
    assert len(a) > 50
    # on the NMPC's setpoints from the first to the last: never more than 100 ms apart
    assert np.diff(a).max() <= 0.1, np.diff(a).max()
    # before the first one the on-board commander held the vehicle (take-off and move), and the landing
    # began on board right after the last one
    assert hl[hl.command == "hl_go_to"].t_s.max() < a[0]
    assert 0 <= hl[hl.command == "hl_land"].t_s.min() - a[-1] <= 0.1
