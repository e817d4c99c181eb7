"""The safety supervisor: pure decisions on what each vehicle may do, tick by tick.

It sees what the ground station sees -- each vehicle's latest motion-capture pose and whether its
radio link is up -- and returns a :class:`Mode` per vehicle plus the :class:`Event` records that
explain every change. It never touches a radio or a file; :class:`repro.fly.plant.CrazyfliePlant`
carries its decisions out and the flight log records its events. The rules:

- a pose that is not finite, or that moved farther than ``max_speed_mps`` allows since the last
  accepted pose (plus ``jump_tolerance_m``), is **rejected** (the last accepted pose stays);
- no accepted pose for more than ``stale_s`` (about 100 ms): that vehicle **descends** open loop
  (level, thrust ``descent_fraction * g``) for ``descent_s``, then its motors stop;
- an accepted pose outside the geofence box (the scenario's room plus ``geofence_margin_m``) or tilted
  beyond ``max_tilt_deg``: that vehicle **stops** (motors off) and every other one **lands**;
- a lost link: that vehicle can no longer be commanded (its firmware levels it and stops after 0.5 s
  and 2 s without setpoints) and every other one **lands**;
- :meth:`Supervisor.abort` (Ctrl-C, any exception): every vehicle still flying **descends** briefly,
  then the plant notifies the firmware of the setpoint stop and closes the link;
- :func:`battery_check`: take-off is refused below a vehicle's ``min_battery_v``.

Landing is closed loop on the pose: the target sinks at ``land_speed_mps`` to the floor, and the
vehicle's motors stop below ``landed_z_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from repro.fly.poses import Pose


class Mode(IntEnum):
    """What a vehicle does this tick."""

    FLY = 0       #: the NMPC's input
    LAND = 1      #: closed-loop landing on its pose
    DESCEND = 2   #: open-loop level descent (no usable pose)
    STOP = 3      #: motors off
    LOST = 4      #: link lost: nothing can be sent


@dataclass(frozen=True)
class SafetyLimits:
    """Thresholds of the supervisor (times [s], distances [m], speeds [m/s], angles [deg])."""

    stale_s: float = 0.1
    max_speed_mps: float = 3.0
    jump_tolerance_m: float = 0.05
    geofence_min: tuple[float, float, float] = (-2.0, -2.0, -0.1)
    geofence_max: tuple[float, float, float] = (2.0, 2.0, 2.0)
    max_tilt_deg: float = 35.0
    descent_fraction: float = 0.95
    descent_s: float = 2.5
    abort_descent_s: float = 1.0
    land_speed_mps: float = 0.3
    landed_z_m: float = 0.05


@dataclass(frozen=True)
class Event:
    """One supervisor decision: time [s], UAV id (1-based; 0 = all), kind and a human-readable detail."""

    t: float
    uav: int
    kind: str
    detail: str


def tilt_deg(q) -> float:
    """Angle [deg] between the body z axis of unit quaternion (w, x, y, z) and world z."""
    w, x, y, z = (float(v) for v in q)
    return math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y)))))


def battery_check(voltages: list[float | None], minimums: list[float]) -> list[Event]:
    """``take-off refused`` events for every vehicle below its minimum [V] (or with no reading)."""
    out = []
    for i, (v, vmin) in enumerate(zip(voltages, minimums, strict=True)):
        if v is None or not math.isfinite(v) or v < vmin:
            got = "no reading" if v is None else f"{v:.2f} V"
            out.append(Event(0.0, i + 1, "takeoff_refused", f"battery {got}, expected >= {vmin:.2f} V"))
    return out


class Supervisor:
    """Per-vehicle modes from poses and link states (see the module docstring)."""

    def __init__(self, n: int, limits: SafetyLimits):
        self.n = n
        self.limits = limits
        self.modes = [Mode.FLY] * n
        self.accepted: list[Pose | None] = [None] * n
        self.since = [0.0] * n  # time each vehicle entered its mode
        self.land_target: list[np.ndarray | None] = [None] * n

    def _set(self, i: int, mode: Mode, t: float, kind: str, detail: str, events: list) -> None:
        if self.modes[i] == mode:
            return
        self.modes[i] = mode
        self.since[i] = t
        if mode == Mode.LAND:
            acc = self.accepted[i]
            if acc is None:  # nothing to land on: descend open loop instead
                mode = self.modes[i] = Mode.DESCEND
            else:
                self.land_target[i] = acc.p.copy()
        events.append(Event(t, i + 1, kind, detail))

    def _others_land(self, culprit: int, t: float, why: str, events: list) -> None:
        for j in range(self.n):
            if j != culprit and self.modes[j] == Mode.FLY:
                self._set(j, Mode.LAND, t, "land", f"UAV {culprit + 1} {why}", events)

    def _check_pose(self, i: int, pose: Pose, t: float, events: list) -> None:
        lim = self.limits
        last = self.accepted[i]
        if last is not None and pose.t <= last.t:
            return  # the same sample again: nothing new
        if not (np.isfinite(pose.p).all() and np.isfinite(pose.q).all()):
            events.append(Event(t, i + 1, "pose_rejected", "not finite"))
            return
        if last is not None:
            step = float(np.linalg.norm(pose.p - last.p))
            allowed = lim.max_speed_mps * (pose.t - last.t) + lim.jump_tolerance_m
            if step > allowed:
                events.append(Event(t, i + 1, "pose_rejected",
                                    f"moved {step:.3f} m in {pose.t - last.t:.3f} s, expected <= {allowed:.3f} m"))
                return
        self.accepted[i] = pose

    def update(self, t: float, poses: list[Pose | None], link_ok: list[bool]) -> list[Event]:
        """Advance to time ``t`` [s] with this tick's poses (None: missing) and link states; returns the
        new events. The modes are in :attr:`modes`, the poses to use in :attr:`accepted`."""
        lim, events = self.limits, []
        lo, hi = np.asarray(lim.geofence_min), np.asarray(lim.geofence_max)
        for i in range(self.n):
            if poses[i] is not None:
                self._check_pose(i, poses[i], t, events)
        for i in range(self.n):
            mode = self.modes[i]
            if mode in (Mode.STOP, Mode.LOST):
                continue
            if not link_ok[i]:
                self._set(i, Mode.LOST, t, "link_lost", "no link: the firmware levels it, then stops it", events)
                self._others_land(i, t, "lost its link", events)
                continue
            acc = self.accepted[i]
            age = math.inf if acc is None else t - acc.t
            if mode == Mode.DESCEND:
                if t - self.since[i] >= lim.descent_s:
                    self._set(i, Mode.STOP, t, "stop", f"descended for {lim.descent_s:g} s", events)
                continue
            if age > lim.stale_s:
                self._set(i, Mode.DESCEND, t, "descend",
                          f"no accepted pose for {age:.3f} s, expected <= {lim.stale_s:g} s", events)
                continue
            if (acc.p < lo).any() or (acc.p > hi).any():
                self._set(i, Mode.STOP, t, "stop", f"left the geofence at {np.round(acc.p, 3).tolist()}", events)
                self._others_land(i, t, "left the geofence", events)
                continue
            if (tilt := tilt_deg(acc.q)) > lim.max_tilt_deg:
                self._set(i, Mode.STOP, t, "stop", f"tilt {tilt:.1f} deg, expected <= {lim.max_tilt_deg:g}", events)
                self._others_land(i, t, "tilted too far", events)
                continue
            if mode == Mode.LAND:
                if acc.p[2] < lim.landed_z_m:
                    self._set(i, Mode.STOP, t, "landed", f"z = {acc.p[2]:.3f} m", events)
        return events

    def landing_target(self, i: int, t: float) -> np.ndarray:
        """Position target [m] of landing vehicle ``i`` at ``t``: above where it began, sinking to the floor."""
        p0 = self.land_target[i]
        z = max(p0[2] - self.limits.land_speed_mps * (t - self.since[i]), 0.0)
        return np.array([p0[0], p0[1], z])

    def land(self, i: int, t: float, reason: str) -> list[Event]:
        """Vehicle ``i`` lands (if it still flies): the end of the scenario, a dropout fault."""
        events: list[Event] = []
        if self.modes[i] == Mode.FLY:
            self._set(i, Mode.LAND, t, "land", reason, events)
        return events

    def abort(self, t: float, reason: str) -> list[Event]:
        """Every vehicle still flying or landing descends briefly (Ctrl-C, an exception)."""
        events = [Event(t, 0, "abort", reason)]
        for i in range(self.n):
            if self.modes[i] in (Mode.FLY, Mode.LAND):
                self._set(i, Mode.DESCEND, t, "descend", "abort", events)
        return events

    @property
    def done(self) -> bool:
        """No vehicle flies any more (all stopped or unreachable)."""
        return all(m in (Mode.STOP, Mode.LOST) for m in self.modes)
