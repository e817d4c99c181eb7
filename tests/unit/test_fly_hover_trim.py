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
    s = load_scenario(ROOT / "configs/fly/hover.toml", overrides=["sim.duration=8.0",
                                                                         "scenario.snapshot_times=[0.0]"])
    assumed = ThrustMap()
    strong = ThrustMap(coeffs=(0.0, 0.0, assumed.coeffs[2] * 1.1))
    g = s.model.params().g
    true_trim = strong.command(g, g)  # F(c) = m g for the real motors
    assert true_trim == pytest.approx(assumed.command(g, g) / math.sqrt(1.1), rel=1e-12)

    out = tmp_path / "hover"
    res = fly(s, out, FlightOptions(fast=True, takeoff_s=2.0, charge_compute=False, emulation=Emulation(thrust=strong)))
    assert res.completed
    ev = pd.read_csv(out / "events.csv")
    t_start = float(ev[ev.kind == "formation_start"].t_s.iloc[0])
    # the last 3 s (the hand-over from the on-board take-off to the NMPC on a 10 % wrong map settles first)
    trim, n = hover_trim(out / "commands.csv", 1, t_from=t_start + 5.0, t_to=t_start + 8.0)
    assert abs(n - 150) <= 1  # 3 s of attitude setpoints at the streamer's 50 Hz (an end on the grid or not)
    # steady hover: the residual vertical acceleration is tiny, so the median command is the true trim to
    # within 0.2 %: the motion-capture noise (0.2 mm) makes the command jitter, and with F ~ c^2 a jittering
    # command that holds the weight on average sits below the trim (measured: 41819 for 41866, -0.11 %)
    assert abs(trim - true_trim) < 0.002 * true_trim

    # the same flight with the measured trim in a robots file: altitude now held (the assumed map was 10 % off)
    robots = tmp_path / "robots.toml"
    robots.write_text(f'[[robot]]\nname = "cf1"\nuav = 1\nuri = "emu://1"\nhover_trim = {trim}\n')
    res2 = fly(s, tmp_path / "trimmed", FlightOptions(fast=True, takeoff_s=2.0, robots=str(robots), charge_compute=False,
                                                       emulation=Emulation(thrust=strong)))
    # the take-off is on board (its own integral action), so both flights reach 1 m; what the trim buys is
    # the NMPC's altitude after the hand-over (the NMPC has no integral action)
    z_off = [np.abs(r.result.x[:, 0, 2] - 1.0).max() for r in (res, res2)]
    assert z_off[1] < 0.05 and z_off[1] < 0.5 * z_off[0], z_off  # measured: 15.9 cm untrimmed, 2.8 cm trimmed
    for d in (out, tmp_path / "trimmed"):
        assert "takeoff_unsettled" not in set(pd.read_csv(d / "events.csv").kind)
