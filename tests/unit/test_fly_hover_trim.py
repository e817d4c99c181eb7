"""The hover-trim procedure of docs/hardware.md on an emulated vehicle whose motors are 10 % stronger than
the robot file assumes: the trim read from the log is the vehicle's true hover command."""

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("cflib")

from repro.fly.flight import Emulation, FlightOptions, fly  # noqa: E402
from repro.fly.flightlog import hover_trim  # noqa: E402
from repro.fly.setpoint import ThrustMap  # noqa: E402
from repro.io.config import load_scenario

ROOT = Path(__file__).resolve().parents[2]


def test_hover_trim_from_a_hover_flight(tmp_path):
    s = load_scenario(ROOT / "configs/fly/hover.toml", overrides=["sim.duration=6.0",
                                                                         "scenario.snapshot_times=[0.0]"])
    assumed = ThrustMap()
    strong = ThrustMap(coeffs=(0.0, 0.0, assumed.coeffs[2] * 1.1))
    g = s.model.params().g
    true_trim = strong.command(g, g)  # F(c) = m g for the real motors
    assert true_trim == pytest.approx(assumed.command(g, g) / math.sqrt(1.1), rel=1e-12)

    out = tmp_path / "hover"
    res = fly(s, out, FlightOptions(fast=True, takeoff_s=2.0, emulation=Emulation(thrust=strong)))
    assert res.completed
    ev = pd.read_csv(out / "events.csv")
    t_start = float(ev[ev.kind == "formation_start"].t_s.iloc[0])
    trim, n = hover_trim(out / "commands.csv", 1, t_from=t_start + 3.0, t_to=t_start + 6.0)  # the last 3 s
    assert n == 60
    # steady hover: the residual vertical acceleration is tiny, so the median command is the true trim
    # to within a few counts of the uint16 command (0.1 % of it)
    assert abs(trim - true_trim) < 0.001 * true_trim

    # the same flight with the measured trim in a robots file: altitude now held (the assumed map was 10 % off)
    robots = tmp_path / "robots.toml"
    robots.write_text(f'[[robot]]\nname = "cf1"\nuav = 1\nuri = "emu://1"\nhover_trim = {trim}\n')
    res2 = fly(s, tmp_path / "trimmed", FlightOptions(fast=True, takeoff_s=2.0, robots=str(robots),
                                                       emulation=Emulation(thrust=strong)))
    # the formation law anchors no altitude (it follows the measured velocity), so what the trim buys is the
    # take-off reaching 1 m (the hover hold has no integral action) and no climb afterwards
    z_off = [np.abs(r.result.x[:, 0, 2] - 1.0).max() for r in (res, res2)]
    assert z_off[0] > 0.2 and z_off[1] < 0.05
    ev2 = pd.read_csv(tmp_path / "trimmed" / "events.csv")
    assert "takeoff_unsettled" in set(pd.read_csv(out / "events.csv").kind) and "takeoff_unsettled" not in set(ev2.kind)
