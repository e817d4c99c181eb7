"""The emulated Crazyflie through cflib's real connection and packet code, and the firmware facts it keeps."""

import math
import time

import numpy as np
import pytest

pytest.importorskip("cflib")

from repro.core.dynamics import QuadrotorParams  # noqa: E402
from repro.fly import emulator  # noqa: E402
from repro.fly.link import LinkError, SwarmLink  # noqa: E402
from repro.fly.setpoint import Limits, Setpoint, ThrustMap, to_setpoint  # noqa: E402

H = 0.05
PARAMS = QuadrotorParams()


@pytest.fixture
def vehicle(request):
    x0 = np.zeros(9)
    x0[2] = 1.0
    fw = emulator.EmulatedCrazyflie(f"emu://t{request.node.name}", PARAMS, H, x0)
    emulator.register(fw)
    link = SwarmLink([fw.uri], log_blocks=(("pm.vbat", "stabilizer.roll"),), log_period_ms=50)
    yield fw, link
    link.close()
    emulator.unregister(fw)


def _wait(cond, timeout=2.0):
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        time.sleep(0.005)
    return cond()


def test_connection_downloads_tocs_and_parameters(vehicle):
    fw, link = vehicle
    cf = link.cfs[0]
    assert float(cf.param.values["emu"]["mass"]) == pytest.approx(0.034, rel=1e-7)  # float32 on the wire
    assert "vbat" in cf.log.toc.toc["pm"] and "pitch" in cf.log.toc.toc["stabilizer"]
    cf.param.set_value("commander.enHighLevel", 1)
    assert _wait(lambda: fw.params_values["commander.enHighLevel"] == 1)


def test_log_block_delivers_battery_voltage(vehicle):
    fw, link = vehicle
    fw.battery_v = 3.6
    for k in range(1, 5):
        fw.advance_to(k * H)
    assert _wait(lambda: link.value(0, "pm.vbat") is not None)
    assert link.value(0, "pm.vbat") == pytest.approx(3.6, rel=1e-7)


def test_setpoint_decoded_and_thrust_lock(vehicle):
    fw, link = vehicle
    hover = Setpoint(0.0, 0.0, 0.0, int(round(ThrustMap().command(PARAMS.g, PARAMS.g))))
    link.send(0, hover)  # before the unlock: thrust stays locked, the vehicle falls
    assert fw.wire[3] == hover.thrust and fw.thrust_locked
    fw.advance_to(0.2)
    assert fw.x[5] < -1.0  # free fall for 0.2 s (drag aside): v_z ~ -1.96 m/s
    fw.reset(np.r_[0, 0, 1.0, np.zeros(6)])
    link.unlock(0)
    assert not fw.thrust_locked
    for k in range(1, 11):
        link.send(0, hover)
        fw.advance_to(k * H)
    assert abs(fw.x[2] - 1.0) < 1e-3  # hover trim of the default map holds altitude (integer rounding only)


def test_watchdog_relocks_after_half_a_second(vehicle):
    fw, link = vehicle
    link.unlock(0)
    link.send(0, Setpoint(0.0, 0.0, 0.0, 44000))
    fw.advance_to(0.45)
    assert not fw.thrust_locked
    fw.advance_to(0.6)
    assert fw.thrust_locked  # 500 ms without a setpoint
    link.send(0, Setpoint(0.0, 0.0, 0.0, 44000))
    fw.advance_to(0.7)
    assert fw.thrust_locked  # a non-zero setpoint does not unlock; only a zero-thrust one does


def test_stop_setpoint_and_emergency_stop_lock_until_reboot(vehicle):
    fw, link = vehicle
    link.unlock(0)
    link.cfs[0].commander.send_stop_setpoint()
    link.unlock(0)
    assert fw.locked_until_reboot and fw._input()[1] == 0.0
    fw.reset(fw.x)
    link.unlock(0)
    link.emergency_stop(0)
    assert fw.locked_until_reboot


def test_notify_stop_hands_over_to_the_watchdog(vehicle):
    fw, link = vehicle
    link.unlock(0)
    link.send(0, Setpoint(0.0, 0.0, 0.0, 44000))
    link.notify_stop(0)
    fw.advance_to(H)
    assert fw.thrust_locked


@pytest.mark.parametrize("axis, expected", [(1, ("y", -1)), (2, ("x", +1)), (3, ("psi", +1))])
def test_model_signs_survive_mapper_cflib_and_firmware(vehicle, axis, expected):
    """A positive model angle (or yaw rate) moves the emulated vehicle the way the model says:
    theta > 0 accelerates toward +x, phi > 0 toward -y, psi_dot > 0 turns counter-clockwise."""
    fw, link = vehicle
    link.unlock(0)
    u = np.array([PARAMS.g, 0.0, 0.0, 0.0])
    u[axis] = 0.1
    tmap = ThrustMap()
    for k in range(1, 21):
        link.send(0, to_setpoint(u, tmap, Limits(), yaw_rate_sign=fw.yaw_sign, g=PARAMS.g))
        fw.advance_to(k * H)
    which, sign = expected
    value = {"x": fw.x[0], "y": fw.x[1], "psi": fw.x[8]}[which]
    assert math.copysign(1.0, value) == sign and abs(value) > 1e-3


def test_connecting_to_nothing_is_a_one_line_error():
    with pytest.raises(LinkError, match="emu://nobody: connection failed|emu://nobody: not connected"):
        SwarmLink(["emu://nobody"], connect_timeout_s=1.0)
