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
    assert link.value(0, "pm.vbat") == pytest.approx(3.6, abs=1e-4)  # idle draw: 0.2 s of 0.1 A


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


@pytest.fixture
def legacy(request):
    """A vehicle with the earlier commander.c watchdog (generation "commander")."""
    x0 = np.r_[0, 0, 1.0, np.zeros(6)]
    fw = emulator.EmulatedCrazyflie(f"emu://l{request.node.name}", PARAMS, H, x0, generation="commander")
    emulator.register(fw)
    link = SwarmLink([fw.uri], log_blocks=(("pm.vbat",),), log_period_ms=50)
    yield fw, link
    link.close()
    emulator.unregister(fw)


def _levels_out_with_thrust_held(fw, link):
    hover = int(round(ThrustMap().command(PARAMS.g, PARAMS.g)))
    link.unlock(0)
    link.send(0, Setpoint(5.0, 0.0, 0.0, hover))
    fw.advance_to(0.45)
    assert fw._target.source == "crtp" and fw._target.roll_deg == 5.0 and fw._motor == hover
    fw.advance_to(0.6)
    assert fw._target.source == "level" and fw._target.roll_deg == 0.0 and fw._motor == hover  # thrust held
    fw.advance_to(1.9)
    assert fw._motor == hover and fw.x[2] > 0.9  # still flying, levelled
    fw.advance_to(2.1)
    assert fw._motor == 0.0  # motors off after 2 s
    return hover


def test_watchdog_levels_out_with_thrust_held_then_stops_and_locks(vehicle):
    """supervisor.c / supervisor_state_machine.c (current firmware): a setpoint older than
    COMMANDER_WDT_TIMEOUT_STABILIZE (0.5 s) puts the vehicle in WarningLevelOut: level, Z as it is (the
    thrust held); older than COMMANDER_WDT_TIMEOUT_SHUTDOWN (2 s) in flight: ExceptFreeFall, motors off,
    then Locked (reboot required). main cut the thrust at 0.5 s, where the firmware holds it until 2 s."""
    fw, link = vehicle
    hover = _levels_out_with_thrust_held(fw, link)
    link.unlock(0)
    link.send(0, Setpoint(0.0, 0.0, 0.0, hover))
    fw.advance_to(2.3)
    assert fw._motor == 0.0 and fw.locked_until_reboot and "2 s in flight" in fw.commander.lock_reason


def test_legacy_watchdog_relocks_thrust_until_a_zero_setpoint(legacy):
    """The earlier commander.c: at 0.5 s the priority drops to DISABLE, so crtp_commander_rpyt.c locks thrust
    at the next packet until one with zero thrust; at 2 s the null setpoint stops the motors."""
    fw, link = legacy
    hover = _levels_out_with_thrust_held(fw, link)
    link.send(0, Setpoint(0.0, 0.0, 0.0, hover))
    fw.advance_to(2.2)
    assert fw._motor == 0.0 and fw.commander.thrust_locked and not fw.locked_until_reboot
    link.unlock(0)
    link.send(0, Setpoint(0.0, 0.0, 0.0, hover))
    fw.advance_to(2.3)
    assert fw._motor == hover  # the zero-thrust setpoint unlocked it


def test_setpoints_resumed_within_two_seconds_fly_on(vehicle, legacy):
    """After a 1 s gap the current firmware flies the resumed stream; the earlier one drops the vehicle
    (thrust locked by the first resumed packet)."""
    hover = int(round(ThrustMap().command(PARAMS.g, PARAMS.g)))
    for (fw, link), motor in ((vehicle, hover), (legacy, 0.0)):
        link.unlock(0)
        link.send(0, Setpoint(0.0, 0.0, 0.0, hover))
        fw.advance_to(1.0)
        link.send(0, Setpoint(0.0, 0.0, 0.0, hover))
        fw.advance_to(1.1)
        assert fw._motor == motor, fw.generation


def test_a_gap_under_half_a_second_changes_nothing(vehicle):
    fw, link = vehicle
    hover = int(round(ThrustMap().command(PARAMS.g, PARAMS.g)))
    link.unlock(0)
    link.send(0, Setpoint(0.0, 0.0, 0.0, hover))
    fw.advance_to(0.45)
    link.send(0, Setpoint(0.0, 0.0, 0.0, hover))
    fw.advance_to(0.6)
    assert fw._motor == hover and not fw.thrust_locked


def test_setpoints_are_stamped_on_arrival_on_the_flight_clock():
    """commander.c stamps each setpoint with xTaskGetTickCount() when it arrives. An emulator that lags
    behind the flight clock (nobody stepped it while cflib connected) must still see a fresh setpoint;
    main stamped it with its own lagging time and re-locked thrust at the next step."""
    from repro.fly.clock import VirtualClock

    clock = VirtualClock()
    fw = emulator.EmulatedCrazyflie("emu://stamp", PARAMS, H, np.zeros(9), clock=clock)  # on the floor
    emulator.register(fw)
    link = SwarmLink([fw.uri])
    try:
        climb = int(round(ThrustMap().command(1.2 * PARAMS.g, PARAMS.g)))
        clock.sleep_until(5.0)  # 5 s of connection and pre-flight; the firmware was never stepped
        link.unlock(0)
        for k in range(1, 11):
            link.send(0, Setpoint(0.0, 0.0, 0.0, climb))
            clock.sleep_until(5.0 + k * H)
            fw.advance_to(clock.now())
        assert fw.commander.stamp == pytest.approx(5.0 + 9 * H)
        assert fw._motor == climb and fw.x[2] > 0.1  # it took off
    finally:
        link.close()
        emulator.unregister(fw)


def _log_after(fw, link, names, sp, seconds):
    link.unlock(0)
    t0 = fw.t
    k = 0
    while fw.t < t0 + seconds:
        k += 1
        link.send(0, sp)
        fw.advance_to(t0 + k * 0.02)
    return {n: fw._log_value(n) for n in names}


@pytest.mark.parametrize("sp, name, want", [
    (Setpoint(10.0, 0.0, 0.0, 0), "ctrltarget.roll", +10.0),      # stabilizer.c: setpoint.attitude.roll
    (Setpoint(0.0, 10.0, 0.0, 0), "ctrltarget.pitch", -10.0),     # attitude.pitch = wire pitch = -cflib pitch
    (Setpoint(0.0, 0.0, 30.0, 0), "ctrltarget.yaw", -30.0),       # attitudeRate.yaw = -values->yaw
])
def test_ctrltarget_logs_what_the_firmware_decoded(vehicle, sp, name, want):
    """The signs of stabilizer.c's ctrltarget group (crtp_commander_rpyt.c decode); main logged
    ctrltarget.pitch = +cflib pitch and ctrltarget.yaw = +wire yaw rate."""
    fw, link = vehicle
    assert _log_after(fw, link, [name], sp, 0.1)[name] == pytest.approx(want)


def test_stabilizer_pitch_reads_negative_nose_down(vehicle):
    """kalman_core.c stores the legacy pitch (``.pitch = -pitch``): a nose-down vehicle logs a negative
    stabilizer.pitch. cflib pitch +5 is nose down (the vehicle accelerates toward +x)."""
    fw, link = vehicle
    hover = int(round(ThrustMap().command(PARAMS.g, PARAMS.g)))
    got = _log_after(fw, link, ["stabilizer.pitch", "stabilizer.roll"], Setpoint(0.0, 5.0, 0.0, hover), 0.4)
    assert fw.x[7] > math.radians(4.0) and fw.x[3] > 0.0  # nose down, moving forward
    assert got["stabilizer.pitch"] < -4.0 and abs(got["stabilizer.roll"]) < 0.1


def test_battery_sags_with_thrust_and_drains_with_time(vehicle):
    fw, link = vehicle
    idle = fw.battery.vbat
    hover = int(round(ThrustMap().command(PARAMS.g, PARAMS.g)))
    loaded = _log_after(fw, link, ["pm.vbat"], Setpoint(0.0, 0.0, 0.0, hover), 0.2)["pm.vbat"]
    assert idle - loaded > 0.2  # sag under hover current (~2.3 A through 0.13 ohm)
    later = _log_after(fw, link, ["pm.vbat"], Setpoint(0.0, 0.0, 0.0, hover), 60.0)["pm.vbat"]
    assert loaded - later > 0.1  # a minute of hover drains ~15 % of 250 mAh
    assert fw.battery.soc < 0.9


def _stream_extpose(fw, link, t_end, dt=0.02, each=None):
    while fw.t < t_end - 1e-9:
        p, q = fw.pose()
        link.send_extpose(0, p, q)
        if each is not None:
            each()
        fw.advance_to(fw.t + dt)


@pytest.fixture
def grounded(request):
    fw = emulator.EmulatedCrazyflie(f"emu://g{request.node.name}", PARAMS, H, np.r_[0.5, -0.3, 0.0, np.zeros(6)],
                                    thrust=ThrustMap(coeffs=(0.0, 0.0, 0.743 * 1.1)))  # motors 10 % stronger
    emulator.register(fw)
    link = SwarmLink([fw.uri], log_blocks=(("stateEstimate.x", "stateEstimate.y", "stateEstimate.z"),),
                     log_period_ms=20)
    yield fw, link
    link.close()
    emulator.unregister(fw)


def test_high_level_commander_flies_closed_loop_on_the_estimator(grounded):
    """cflib's HighLevelCommander takeoff / go_to / land (crtp_commander_high_level.c packets) fly the
    vehicle on the onboard estimate fed by extpose, with the Kalman estimator selected and reset."""
    fw, link = grounded
    cf = link.cfs[0]
    cf.param.set_value("stabilizer.estimator", "2")
    cf.param.set_value("kalman.resetEstimation", "1")
    assert _wait(lambda: fw.params_values["stabilizer.estimator"] == 2)
    _stream_extpose(fw, link, 0.5)
    assert np.allclose(fw.estimator.p, [0.5, -0.3, 0.0], atol=1e-6)
    cf.high_level_commander.takeoff(1.0, 2.0)
    _stream_extpose(fw, link, 4.0)
    assert np.allclose(fw.x[:3], [0.5, -0.3, 1.0], atol=0.05)
    cf.high_level_commander.go_to(-0.5, 0.4, 0.8, 0.0, 2.5)
    _stream_extpose(fw, link, 7.5)
    assert np.allclose(fw.x[:3], [-0.5, 0.4, 0.8], atol=0.05)
    cf.high_level_commander.land(0.0, 2.0)
    _stream_extpose(fw, link, 10.5)
    assert fw.x[2] < 0.02 and fw._motor == 0.0 and fw.planner.state == "idle"
    assert fw.hl_commands == ["takeoff", "go_to", "land"]


def test_without_extpose_the_estimator_thinks_it_is_at_the_origin(grounded):
    """The Kalman filter's only position measurement is the external pose; with the default estimator
    (0: auto, complementary without a positioning deck) extposes are ignored altogether."""
    fw, link = grounded
    _stream_extpose(fw, link, 0.3)  # estimator 0: ignored
    assert np.allclose(fw.estimator.p, 0.0) and fw.extposes > 0
    assert _wait(lambda: link.value(0, "stateEstimate.x") is not None)
    assert link.value(0, "stateEstimate.x") == 0.0 and fw.x[0] == 0.5


def _hover_low_level(fw, link):
    cf = link.cfs[0]
    cf.param.set_value("stabilizer.estimator", "2")
    assert _wait(lambda: fw.params_values["stabilizer.estimator"] == 2)
    hover = int(round(ThrustMap().command(PARAMS.g, PARAMS.g)))
    link.unlock(0)
    for _ in range(10):
        link.send(0, Setpoint(0.0, 0.0, 0.0, hover))
        _stream_extpose(fw, link, fw.t + 0.02)
    return cf


def test_high_level_land_needs_notify_setpoint_stop(vehicle, legacy):
    """commander.c: low-level setpoints (COMMANDER_PRIORITY_CRTP) outrank the high-level commander until
    send_notify_setpoint_stop relaxes the priority. Without it, the current firmware never hands over: the
    vehicle levels out, falls at 2 s and locks; the earlier one hands over once its watchdog dropped the
    priority (0.5 s). With it, the land starts at once."""
    for (fw, link), takes_over in ((vehicle, False), (legacy, True)):
        cf = _hover_low_level(fw, link)
        cf.high_level_commander.land(0.0, 2.0)
        _stream_extpose(fw, link, fw.t + 0.3)
        assert fw._target.source == "crtp"  # ignored so far
        _stream_extpose(fw, link, fw.t + 0.4)
        assert (fw._target.source == "hl") == takes_over, fw.generation
        _stream_extpose(fw, link, fw.t + 2.0)
        assert fw.locked_until_reboot != takes_over, fw.generation
    fw, link = vehicle
    fw.reset(np.r_[0, 0, 1.0, np.zeros(6)], t=fw.t)
    cf = _hover_low_level(fw, link)
    link.notify_stop(0)
    cf.high_level_commander.land(0.0, 2.0)
    _stream_extpose(fw, link, fw.t + 0.05)
    assert fw._target.source == "hl"
    _stream_extpose(fw, link, fw.t + 2.5)
    assert fw.x[2] < 0.02 and not fw.locked_until_reboot


def test_emergency_stop_watchdog_expires_after_a_second(vehicle):
    """supervisor.c: once notified, the emergency-stop watchdog must be renewed within
    DEFAULT_EMERGENCY_STOP_WATCHDOG_TIMEOUT (1 s), or the motors stop until reboot."""
    fw, link = vehicle
    cf = link.cfs[0]
    for _ in range(6):  # renewed every 0.5 s: fine
        cf.supervisor.send_emergency_stop_watchdog()
        fw.advance_to(fw.t + 0.5)
    assert not fw.locked_until_reboot
    fw.advance_to(fw.t + 0.6)
    assert fw.locked_until_reboot and "watchdog" in fw.commander.lock_reason


def test_link_quality_and_supervisor_bits_reach_cflib(vehicle):
    fw, link = vehicle
    cf = link.cfs[0]
    got = []
    cf.link_statistics.link_quality_updated.add_callback(got.append)
    fw.link_quality = 42.0
    assert _wait(lambda: got and got[-1] == 42.0)
    assert cf.supervisor.can_fly if hasattr(cf.supervisor, "can_fly") else True
    link.emergency_stop(0)
    assert fw.supervisor_info() & (1 << 6)  # locked


@pytest.mark.parametrize("vehicle_kind", ["model", "rotorpy"])
def test_hover_trim_holds_on_either_vehicle(vehicle_kind):
    """The attitude-mode hover of the default map holds altitude on the toolkit's model and on RotorPy's
    Crazyflie (a vehicle this toolkit did not write)."""
    if vehicle_kind == "rotorpy":
        pytest.importorskip("rotorpy")
    x0 = np.r_[0, 0, 1.0, np.zeros(6)]
    fw = emulator.EmulatedCrazyflie(f"emu://v{vehicle_kind}", PARAMS, H, x0, vehicle=vehicle_kind)
    fw.commander.rpyt(0.0, 0.0, 0.0, 0.0, 0)
    g = PARAMS.g
    for _ in range(100):  # 1 s with a PD on z through the thrust command
        u = float(fw.thrust_map.command(g - 4.0 * (fw.x[2] - 1.0) - 3.0 * fw.x[5], g))
        fw.commander.rpyt(fw.t, 0.0, 0.0, 0.0, int(round(u)))
        fw.advance_to(fw.t + 0.01)
    assert abs(fw.x[2] - 1.0) < 0.05 and np.linalg.norm(fw.x[:2]) < 0.05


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
    assert fw._motor == 0.0  # commanderNotifySetpointsStop ages the setpoint to 2 s: no high-level plan, motors off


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


def test_a_vehicle_slower_than_the_wall_clock_reports_its_lag(monkeypatch):
    """A physics step that takes longer than the time it simulates (RotorPy: ~6 ms per 10 ms step and
    vehicle here) falls behind a wall clock; the emulator says by how much."""
    from repro.fly.clock import WallClock

    fw = emulator.EmulatedCrazyflie("emu://slow", PARAMS, H, np.zeros(9), clock=WallClock())
    real = fw._physics_step

    def slow():
        time.sleep(0.02)  # twice real time
        real()

    monkeypatch.setattr(fw, "_physics_step", slow)
    t0 = time.perf_counter()
    with pytest.raises(emulator.EmulationTooSlow, match="emu://slow: the emulated vehicle .* fell .* behind the wall"):
        for _ in range(200):
            time.sleep(0.02)
            fw.advance_to(fw.clock.now())
    assert fw.lag_s > emulator.MAX_LAG_S and time.perf_counter() - t0 < 5.0  # said so, and did not stall
    fast = emulator.EmulatedCrazyflie("emu://fast", PARAMS, H, np.zeros(9), clock=WallClock())
    for _ in range(10):
        time.sleep(0.02)
        fast.advance_to(fast.clock.now())
    assert fast.lag_s < 0.05


def test_a_malformed_packet_neither_raises_into_cflib_nor_deadlocks_it(vehicle):
    """cflib calls the driver holding its send lock without try/finally: an exception there would block every
    later send. The emulated firmware records the bad packet and goes on, as a real one ignores it."""
    from cflib.crtp.crtpstack import CRTPPacket

    fw, link = vehicle
    pk = CRTPPacket()
    pk.set_header(8, 0)
    pk.data = bytes([7, 0, 1])  # a truncated TAKEOFF_2
    link.cfs[0].send_packet(pk)
    assert fw.errors and "port 8" in fw.errors[0]
    link.unlock(0)  # the link still works
    assert fw.setpoints == 1
