"""``repro fly --check-signs``: does each axis of the mapper move each vehicle the way the model says?

Two stages, each printing one line per vehicle and axis and ending in a verdict (``agrees``,
``WRONG SIGN``, ``no response`` or ``no reading``); the command exits 1 unless every line agrees.

1. **Props off** (always). Each axis is commanded in turn through the flight's mapper and link with
   motor command 0, and the firmware's *decoded* setpoint is read back from its log. The expected
   value is the firmware's own convention, from its sources (docs/hardware.md, step 3):

   - ``ctrltarget.roll`` = ``setpoint.attitude.roll`` = + deg(phi_ref) (right side down positive);
   - ``ctrltarget.pitch`` = ``setpoint.attitude.pitch`` = - deg(theta_ref): the firmware's pitch is legacy,
     positive nose UP, and cflib sends ``-pitch`` (``crtp_commander_rpyt.c``, ``commander.py``);
   - ``ctrltarget.yaw`` = ``setpoint.attitudeRate.yaw`` = + deg(psi_dot_ref), counter-clockwise positive,
     after the firmware's "legacy rate input is inverted" (``attitudeRate.yaw = -values->yaw``).

   This catches a mapper or a robots file (``yaw_rate_sign``) that disagrees with the firmware's decode.
   It cannot see a vehicle that then turns the other way from what it logs.

2. **Measured response** (``props_on=True``, ``--props-on``). One vehicle at a time takes off through
   the onboard high-level commander to ``RESPONSE_HEIGHT_M`` above where it stands, with the Kalman
   estimator fed by motion capture; then each axis gets a short pulse through the mapper (attitude
   mode, thrust and the other axes held closed loop on the pose) and the **motion capture** measures what
   the vehicle did: theta_ref > 0 must move it toward body +x, phi_ref > 0 toward body -y, psi_dot_ref > 0
   must turn it counter-clockwise. After each pulse the high-level commander takes it back to the hold
   point (``send_notify_setpoint_stop`` first), and at the end it lands closed loop. Every exit path
   (an exception, Ctrl-C) lands the vehicle in the air through the high-level commander.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from repro.core.scenario import Scenario
from repro.fly.setpoint import Limits, to_setpoint

#: (axis, model input u with thrust 0, ctrltarget variable, the firmware's value per model unit [deg/rad])
AXES = (("roll", [0.0, math.radians(10.0), 0.0, 0.0], "ctrltarget.roll", +1.0),
        ("pitch", [0.0, 0.0, math.radians(10.0), 0.0], "ctrltarget.pitch", -1.0),
        ("yaw", [0.0, 0.0, 0.0, math.radians(30.0)], "ctrltarget.yaw", +1.0))
LABELS = {"roll": "roll  phi_ref = +10 deg (right side down)",
          "pitch": "pitch theta_ref = +10 deg (nose down, toward +x)",
          "yaw": "yaw   psi_dot_ref = +30 deg/s (counter-clockwise from above)"}
PULSES = {"roll": "roll  pulse phi_ref = +5 deg for 0.4 s", "pitch": "pitch pulse theta_ref = +5 deg for 0.4 s",
          "yaw": "yaw   pulse psi_dot_ref = +30 deg/s for 1 s"}
HOLD_S = 1.0
#: props-on stage: hover height above the start [m], pulses (tilt [rad] for [s], yaw rate [rad/s] for [s])
RESPONSE_HEIGHT_M = 0.5
PULSE_TILT_RAD, PULSE_TILT_S = math.radians(5.0), 0.4
PULSE_YAW_RAD_S, PULSE_YAW_S = math.radians(30.0), 1.0
#: a response counts when it exceeds these (about a third of the ideal one) [m], [rad]
MIN_MOVE_M, MIN_TURN_RAD = 0.01, math.radians(5.0)
TICK_S = 0.02
#: wall-time deadline for a log reading to arrive through cflib's receiving thread [s]
LOG_WAIT_S = 2.0


@dataclass(frozen=True)
class SignLine:
    """One verdict: vehicle, stage ("props off" or "response"), axis, verdict and the printed line."""

    robot: str
    stage: str
    axis: str
    verdict: str
    text: str


def _verdict(got: float | None, want: float, floor: float) -> str:
    if got is None:
        return "no reading"
    if abs(got) < floor:
        return "no response"
    return "agrees" if math.copysign(1.0, got) == math.copysign(1.0, want) else "WRONG SIGN"


class _Session:
    """Link, poses and clock of a check; :meth:`tick` reads poses, feeds extpose, waits one tick."""

    def __init__(self, s: Scenario, opts):
        from repro.fly import flight
        from repro.fly.clock import VirtualClock, WallClock
        from repro.fly.link import SwarmLink

        self.robots = flight.robots_for(s, opts)
        self.clock = VirtualClock() if opts.fast else WallClock()
        self.fws = flight.make_emulators(s, self.robots, opts.emulation, self.clock) if opts.link == "sim" else []
        self.params = s.model.params()
        self.link = self.poses = None
        try:
            self.link = SwarmLink([r.uri for r in self.robots], log_period_ms=50, log_blocks=(
                ("stabilizer.roll", "stabilizer.pitch", "stabilizer.yaw"),
                ("ctrltarget.roll", "ctrltarget.pitch", "ctrltarget.yaw", "pm.vbat")))
            if opts.mocap != "sim" or self.fws:
                self.poses = flight._pose_source(opts, self.robots, self.fws, self.clock)
        except BaseException:
            self.close()
            raise
        self.feed: set[int] = set()
        self.latest: dict = {}

    def tick(self, send=None) -> None:
        """One tick: ``send()`` (setpoints), poses read and forwarded as extpose, wait [TICK_S]."""
        if send is not None:
            send()
        if self.poses is not None:
            self.latest = self.poses.read()
            for i in self.feed:
                pose = self.latest.get(self.robots[i].name)
                if pose is not None and np.all(np.isfinite(pose.p)):
                    self.link.send_extpose(i, pose.p, pose.q)
        else:
            for fw in self.fws:
                fw.advance_to(self.clock.now())
        self.clock.sleep_until(self.clock.now() + TICK_S)

    def wait(self, seconds: float, send=None) -> None:
        end = self.clock.now() + seconds
        while self.clock.now() < end - 1e-9:
            self.tick(send)

    def pose(self, i: int):
        return self.latest.get(self.robots[i].name)

    def close(self) -> None:
        from repro.fly import emulator

        for obj in (self.link, self.poses):
            if obj is not None:
                try:
                    obj.close()
                except Exception:  # closing must not hide the error that brought us here
                    pass
        for fw in self.fws:
            emulator.unregister(fw)


def _props_off(ses: _Session, i: int, hold_s: float) -> list[SignLine]:
    r = ses.robots[i]
    g = ses.params.g
    out = []
    ses.link.unlock(i)
    for axis, u, target, per_unit in AXES:
        sp = to_setpoint(np.asarray(u), r.thrust, Limits(), yaw_rate_sign=r.yaw_rate_sign, g=g)
        ses.wait(hold_s / 2, lambda sp=sp: ses.link.send(i, sp))
        ses.link.forget(i, target)  # the reading must come from this hold
        ses.wait(hold_s / 2, lambda sp=sp: ses.link.send(i, sp))
        got = ses.link.wait_value(i, target, LOG_WAIT_S)
        want = per_unit * math.degrees(max(u[1:], key=abs))
        verdict = _verdict(got, want, 1e-3)
        text = (f"{r.name} props off, {LABELS[axis]}: firmware {target} = "
                f"{'-' if got is None else f'{got:+.1f}'}, the firmware's convention says {want:+.1f} ({verdict})")
        out.append(SignLine(r.name, "props off", axis, verdict, text))
    zero = to_setpoint(np.zeros(4), r.thrust, Limits(), yaw_rate_sign=r.yaw_rate_sign, g=g)
    ses.wait(TICK_S, lambda: ses.link.send(i, zero))
    return out


def _body_xy(p, yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * p[0] + s * p[1], -s * p[0] + c * p[1]])


def _response(ses: _Session, i: int) -> list[SignLine]:
    """Take off, pulse each axis, measure by motion capture, land (all closed loop)."""
    from repro.core import faults
    from repro.core.rotations import euler_zyx_from_quaternion
    from repro.errors import ReproError

    r = ses.robots[i]
    cf = ses.link.cfs[i]
    hl = cf.high_level_commander
    g = ses.params.g
    ses.tick()
    start = ses.pose(i)
    if start is None:
        raise ReproError(f"{r.name}: no motion-capture pose; expected the rigid body in view before the response check")
    yaw0 = float(euler_zyx_from_quaternion(start.q)[2])
    for name, value in (("kalman.initialX", start.p[0]), ("kalman.initialY", start.p[1]),
                        ("kalman.initialZ", start.p[2]), ("kalman.initialYaw", yaw0), ("stabilizer.estimator", 2),
                        ("kalman.resetEstimation", 1)):
        cf.param.set_value(name, str(value))
    ses.feed.add(i)
    ses.wait(1.0)
    hold = np.array([start.p[0], start.p[1], start.p[2] + RESPONSE_HEIGHT_M])
    out = []
    airborne = True
    try:
        hl.takeoff(float(hold[2]), 2.0, yaw=yaw0)
        ses.wait(3.0)
        for axis in ("roll", "pitch", "yaw"):
            before = ses.pose(i)
            psi_before = float(euler_zyx_from_quaternion(before.q)[2])
            ses.link.unlock(i)
            t_end = ses.clock.now() + (PULSE_YAW_S if axis == "yaw" else PULSE_TILT_S)
            prev = [before]

            def send(axis=axis, prev=prev):
                pose = ses.pose(i) or prev[0]
                x = np.zeros(9)
                x[:3] = pose.p
                if pose.t > prev[0].t:
                    x[3:6] = (pose.p - prev[0].p) / (pose.t - prev[0].t)
                x[6:9] = euler_zyx_from_quaternion(pose.q)
                prev[0] = pose
                u = faults.hover_hold_input(x, hold, ses.params)
                if axis == "roll":
                    u[1] = PULSE_TILT_RAD
                elif axis == "pitch":
                    u[2] = PULSE_TILT_RAD
                else:
                    u[3] = PULSE_YAW_RAD_S
                ses.link.send(i, to_setpoint(u, r.thrust, Limits(), yaw_rate_sign=r.yaw_rate_sign, g=g))

            while ses.clock.now() < t_end:
                ses.tick(send)
            after = ses.pose(i)
            ses.link.notify_stop(i)  # hand back to the high-level commander, which brakes and returns
            hl.go_to(float(hold[0]), float(hold[1]), float(hold[2]), yaw0, 2.0)
            if axis == "yaw":
                got = (float(euler_zyx_from_quaternion(after.q)[2]) - psi_before + math.pi) % (2 * math.pi) - math.pi
                verdict = _verdict(got, +1.0, MIN_TURN_RAD)
                what = f"turned {math.degrees(got):+.1f} deg (counter-clockwise +)"
            else:
                d = _body_xy(after.p - before.p, psi_before)
                got, want = (d[1], -1.0) if axis == "roll" else (d[0], +1.0)
                verdict = _verdict(got, want, MIN_MOVE_M)
                what = f"moved {got * 100:+.1f} cm along body {'y' if axis == 'roll' else 'x'}, expected " \
                       f"{'-' if want < 0 else '+'}"
            out.append(SignLine(r.name, "response", axis, verdict,
                                f"{r.name} response, {PULSES[axis]}: motion capture: {what} ({verdict})"))
            ses.wait(2.5)
        hl.land(float(start.p[2]), 2.5, yaw=yaw0)
        ses.wait(3.0)
        hl.stop()
        airborne = False
    finally:
        if airborne:  # any exit path: the onboard commander lands it closed loop on the estimator
            ses.link.notify_stop(i)
            hl.land(float(start.p[2]), 2.5)
            try:
                ses.wait(3.0)
            finally:
                hl.stop()
        ses.feed.discard(i)
    return out


def check_signs(s: Scenario, opts, *, hold_s: float = HOLD_S, props_on: bool = False) -> list[SignLine]:
    """Run the check on every vehicle of ``s`` (see the module docstring); one :class:`SignLine` per axis."""
    ses = _Session(s, opts)
    try:
        lines = []
        for i in range(len(ses.robots)):
            lines += _props_off(ses, i, hold_s)
            ses.link.notify_stop(i)
        if props_on:
            for i in range(len(ses.robots)):
                lines += _response(ses, i)
        return lines
    finally:
        ses.close()
