"""The sign check can fail: against emulated firmwares and vehicles with a deliberately wrong axis it must say so.

The stock emulated firmware follows crazyflie-firmware's decode and logging (repro.fly.firmware); a
wrong *decode* (``signs``) is visible in the firmware's log, a wrong *response* (the vehicle turns the
other way from what it logs, e.g. a firmware whose controller disagrees with its log) only in the
motion-capture measurement. On main the check compared the firmware's echo with what was sent, so on
the stock firmware it printed OPPOSITE SIGN for pitch and yaw, and it could never catch a wrong yaw.
"""

from pathlib import Path

import pytest

pytest.importorskip("cflib")

from repro.fly.firmware import FirmwareSigns  # noqa: E402
from repro.fly.flight import Emulation, FlightOptions  # noqa: E402
from repro.fly.signs import check_signs  # noqa: E402
from repro.io.config import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
HOVER = load_scenario(ROOT / "configs/fly/hover.toml")


def run(props_on=False, **firmware):
    opts = FlightOptions(fast=True, emulation=Emulation(firmware=firmware))
    lines = check_signs(HOVER, opts, hold_s=0.2, props_on=props_on)
    return {(ln.stage, ln.axis): ln.verdict for ln in lines}, lines


def test_stock_firmware_agrees_on_every_axis_and_stage():
    verdicts, lines = run(props_on=True)
    assert len(lines) == 6 and set(verdicts.values()) == {"agrees"}, [ln.text for ln in lines]


@pytest.mark.parametrize("axis", ["roll", "pitch", "yaw"])
def test_a_firmware_decoding_an_axis_the_other_way_is_caught_props_off(axis):
    wrong = FirmwareSigns(**{"roll": 1.0, "pitch": 1.0, "yaw": -1.0, axis: -getattr(FirmwareSigns(), axis)})
    verdicts, lines = run(signs=wrong)
    assert verdicts[("props off", axis)] == "WRONG SIGN", [ln.text for ln in lines]
    assert [a for (_, a), v in verdicts.items() if v != "agrees"] == [axis]


@pytest.mark.parametrize("axis", ["roll", "pitch", "yaw"])
def test_a_vehicle_responding_the_other_way_is_caught_only_by_the_measured_response(axis):
    response = tuple(-1.0 if a == axis else 1.0 for a in ("roll", "pitch", "yaw"))
    verdicts, lines = run(props_on=True, response=response)
    assert verdicts[("props off", axis)] == "agrees"  # the log cannot see it ...
    assert verdicts[("response", axis)] == "WRONG SIGN", [ln.text for ln in lines]  # ... motion capture does
    assert sorted(a for (st, a), v in verdicts.items() if v != "agrees") == [axis]


def test_a_robots_file_with_the_wrong_yaw_rate_sign_is_caught(tmp_path):
    robots = tmp_path / "robots.toml"
    robots.write_text('[[robot]]\nname = "cf1"\nuav = 1\nuri = "emu://1"\nyaw_rate_sign = 1.0\n')
    opts = FlightOptions(fast=True, robots=str(robots))
    lines = check_signs(HOVER, opts, hold_s=0.2, props_on=True)
    verdicts = {(ln.stage, ln.axis): ln.verdict for ln in lines}
    assert verdicts[("props off", "yaw")] == "WRONG SIGN" and verdicts[("response", "yaw")] == "WRONG SIGN"
    assert verdicts[("response", "pitch")] == "agrees"


def test_ctrl_c_during_a_pulse_lands_closed_loop(monkeypatch):
    """Every exit path of the response check lands the vehicle through the onboard high-level commander."""
    from repro.core import faults
    from repro.fly import emulator

    kept = []
    monkeypatch.setattr(emulator, "unregister", lambda fw: kept.append(fw))
    calls = []
    real = faults.hover_hold_input

    def interrupt(*a):
        calls.append(1)
        if len(calls) == 30:  # in the pitch pulse, in the air
            raise KeyboardInterrupt
        return real(*a)

    monkeypatch.setattr(faults, "hover_hold_input", interrupt)
    with pytest.raises(KeyboardInterrupt):
        run(props_on=True)
    fw = kept[0]
    assert fw.hl_commands[-2:] == ["land", "stop"] and fw.x[2] < 0.02 and fw._motor == 0.0
