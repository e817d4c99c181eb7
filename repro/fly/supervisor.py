"""The safety supervisor: pure decisions on what each vehicle may do, at the setpoint streamer's rate.

It sees what the ground station sees -- each vehicle's latest motion-capture pose, whether its radio
link is up and how good it is, its battery voltage, and how old the controller's last command is --
and returns a :class:`Mode` per vehicle plus the :class:`Event` records that explain every change.
It never touches a radio or a file: :class:`repro.fly.streamer.Streamer` carries its decisions out
(through the firmware's high-level commander, so every landing is closed loop on board) and the
flight log records its events. The rules (defaults in :class:`SafetyLimits`):

- a pose that is not finite, that moved farther than ``max_speed_mps`` allows since the last accepted
  pose (plus ``jump_tolerance_m``), or whose yaw turned faster than ``max_yaw_rate_dps`` allows (plus
  ``yaw_tolerance_deg``, and never more than :data:`MAX_YAW_STEP_DEG`: a flipped yaw of a symmetric
  marker set) is **rejected**;
- a stream that repeats the very same pose for longer than ``frozen_s`` (a live system always has
  noise) is **frozen**: its samples are no longer accepted;
- no accepted pose for more than ``stale_s``: that vehicle **lands** on its on-board estimate (the
  firmware's Kalman filter goes on from the IMU); the others fly on without it;
- the controller silent for more than ``hold_s`` (a slow solve, a GC pause): the vehicle **hovers**
  under the on-board commander; silent for ``silent_land_s`` more, it **lands**;
- battery below the robot's ``land_battery_v`` for ``battery_persist_s``, or the link quality below
  ``min_link_quality`` for ``link_persist_s``: that vehicle **lands**;
- an accepted pose outside the geofence box: that vehicle and every other one **land**;
- tilted beyond ``max_tilt_deg`` (tumbling: it cannot land): that vehicle gets the **emergency stop**,
  every other one **lands**;
- a lost link: nothing can reach it any more (**lost**: the firmware's watchdog is all that is left);
  the others fly on without it;
- :meth:`Supervisor.land_all` (Ctrl-C, SIGTERM, the land-all key, an exception, the end of the
  scenario) lands every vehicle still flying; :meth:`Supervisor.estop_all` (the e-stop key) stops
  every motor at once;
- a landing vehicle whose accepted pose is below ``landed_z_m`` is **stopped** (motors off); one that
  has no pose is stopped when the on-board landing had ``land_grace_s`` more than its planned time.

A vehicle that leaves ``FLY`` is *departed*: its neighbours drop it from their formation (they still
see it, and avoid it, through its pose) -- :attr:`Supervisor.departed`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from repro.fly.poses import Pose


#: the largest yaw change between two accepted poses, whatever the time between them [deg]
MAX_YAW_STEP_DEG = 90.0


class Mode(IntEnum):
    """What a vehicle does."""

    IDLE = 0      #: on the floor, motors off, not armed
    TAKEOFF = 1   #: on-board take-off and move to the start (high-level commander)
    FLY = 2       #: the NMPC's attitude setpoints
    HOVER = 3     #: on-board position hold (the controller went silent)
    LAND = 4      #: on-board closed-loop landing
    STOP = 5      #: motors off, landed
    LOST = 6      #: link lost: nothing can be sent
    ESTOP = 7     #: emergency stop sent

    @property
    def airborne(self) -> bool:
        return self in (Mode.TAKEOFF, Mode.FLY, Mode.HOVER, Mode.LAND)


@dataclass(frozen=True)
class SafetyLimits:
    """Thresholds of the supervisor (times [s], distances [m], speeds [m/s], angles [deg], quality [%])."""

    stale_s: float = 0.1
    max_speed_mps: float = 3.0
    jump_tolerance_m: float = 0.05
    max_yaw_rate_dps: float = 400.0
    yaw_tolerance_deg: float = 20.0
    frozen_s: float = 0.25
    geofence_min: tuple[float, float, float] = (-2.0, -2.0, -0.1)
    geofence_max: tuple[float, float, float] = (2.0, 2.0, 2.0)
    max_tilt_deg: float = 60.0
    hold_s: float = 0.2
    silent_land_s: float = 1.0
    land_speed_mps: float = 0.3
    min_land_s: float = 2.0
    landed_z_m: float = 0.05
    land_grace_s: float = 1.5
    battery_persist_s: float = 1.0
    min_link_quality: float = 50.0
    link_persist_s: float = 0.5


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


def yaw_deg(q) -> float:
    """ZYX yaw [deg] of unit quaternion (w, x, y, z), in (-180, 180]."""
    w, x, y, z = (float(v) for v in q)
    return math.degrees(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def angle_diff_deg(a: float, b: float) -> float:
    """a - b wrapped to [-180, 180) [deg]."""
    return (a - b + 180.0) % 360.0 - 180.0


def battery_check(voltages: list[float | None], minimums: list[float]) -> list[Event]:
    """``takeoff_refused`` events for every vehicle below its minimum [V] (or with no reading)."""
    out = []
    for i, (v, vmin) in enumerate(zip(voltages, minimums, strict=True)):
        if v is None or not math.isfinite(v) or v < vmin:
            got = "no reading" if v is None else f"{v:.2f} V"
            out.append(Event(0.0, i + 1, "takeoff_refused", f"battery {got}, expected >= {vmin:.2f} V"))
    return out


@dataclass
class Health:
    """What the ground station knows of one vehicle this instant (None: no reading)."""

    link_ok: bool = True
    vbat: float | None = None
    link_quality: float | None = None
    command_age: float | None = None  #: seconds since the controller's last command (None: none yet)


class Supervisor:
    """Per-vehicle modes from poses and health (see the module docstring).

    Parameters
    ----------
    n : int
    limits : SafetyLimits
    land_battery_v : list of float
        Per vehicle: in flight, land below this voltage [V].
    """

    def __init__(self, n: int, limits: SafetyLimits, land_battery_v: list[float] | None = None):
        self.n = n
        self.limits = limits
        self.land_battery_v = list(land_battery_v) if land_battery_v is not None else [3.2] * n
        self.modes = [Mode.IDLE] * n
        self.accepted: list[Pose | None] = [None] * n
        self.since = [0.0] * n           # time each vehicle entered its mode
        self.land_from_z = [0.0] * n     # height [m] a landing began at (its planned duration)
        self._last_seen: list[Pose | None] = [None] * n   # last distinct sample (accepted or not)
        self._same_since: list[float | None] = [None] * n  # time the stream started repeating itself
        self._low_since: list[dict] = [{} for _ in range(n)]
        self.departed: set[int] = set()

    # ---------------------------------------------------------------- transitions
    def _set(self, i: int, mode: Mode, t: float, kind: str, detail: str, events: list) -> None:
        if self.modes[i] == mode:
            return
        if self.modes[i] == Mode.FLY:
            self.departed.add(i)
        self.modes[i] = mode
        self.since[i] = t
        if mode == Mode.LAND:
            acc = self.accepted[i]
            self.land_from_z[i] = max(acc.p[2], 0.0) if acc is not None else 2.0
        events.append(Event(t, i + 1, kind, detail))

    def _land(self, i: int, t: float, why: str, events: list, kind: str = "land") -> None:
        if self.modes[i] in (Mode.TAKEOFF, Mode.FLY, Mode.HOVER):
            self._set(i, Mode.LAND, t, kind, why, events)

    def _others_land(self, culprit: int, t: float, why: str, events: list) -> None:
        for j in range(self.n):
            if j != culprit:
                self._land(j, t, f"UAV {culprit + 1} {why}", events)

    def arm(self, i: int, t: float) -> list[Event]:
        """Vehicle ``i`` takes off (IDLE -> TAKEOFF)."""
        events: list[Event] = []
        if self.modes[i] == Mode.IDLE:
            self._set(i, Mode.TAKEOFF, t, "takeoff", "on-board take-off", events)
        return events

    def start_formation(self, t: float) -> list[Event]:
        """Every vehicle still taking off joins the formation (TAKEOFF -> FLY)."""
        events: list[Event] = []
        for i in range(self.n):
            if self.modes[i] == Mode.TAKEOFF:
                self._set(i, Mode.FLY, t, "fly", "NMPC attitude setpoints", events)
        return events

    def land(self, i: int, t: float, reason: str) -> list[Event]:
        """Vehicle ``i`` lands if it flies (a dropout fault, the end of the scenario)."""
        events: list[Event] = []
        self._land(i, t, reason, events)
        return events

    def land_all(self, t: float, reason: str) -> list[Event]:
        """Every vehicle in the air lands; a vehicle still on the floor stays there."""
        events = [Event(t, 0, "land_all", reason)]
        for i in range(self.n):
            self._land(i, t, reason, events)
        return events

    def estop_all(self, t: float, reason: str) -> list[Event]:
        """Emergency stop of every vehicle that can still be reached (motors off at once)."""
        events = [Event(t, 0, "estop_all", reason)]
        for i in range(self.n):
            if self.modes[i] not in (Mode.LOST, Mode.ESTOP):
                self._set(i, Mode.ESTOP, t, "estop", reason, events)
        return events

    # ---------------------------------------------------------------- poses
    def _check_pose(self, i: int, pose: Pose, t: float, events: list) -> None:
        lim = self.limits
        seen = self._last_seen[i]
        if seen is not None and pose.t <= seen.t:
            return  # the same sample again: nothing new
        self._last_seen[i] = pose
        if not (np.isfinite(pose.p).all() and np.isfinite(pose.q).all()):
            events.append(Event(t, i + 1, "pose_rejected", "not finite"))
            return
        # a frozen stream: new time stamps, bit-identical pose (real motion capture always has noise)
        if seen is not None and np.array_equal(pose.p, seen.p) and np.array_equal(pose.q, seen.q):
            if self._same_since[i] is None:
                self._same_since[i] = seen.t
            if pose.t - self._same_since[i] > lim.frozen_s:
                if self._same_since[i] >= 0:
                    events.append(Event(t, i + 1, "pose_frozen",
                                        f"the same pose for {pose.t - self._same_since[i]:.3f} s, expected a "
                                        f"change within {lim.frozen_s:g} s"))
                    self._same_since[i] = -math.inf  # reported once
                return
        else:
            self._same_since[i] = None
        last = self.accepted[i]
        if last is not None:
            dt = pose.t - last.t
            step = float(np.linalg.norm(pose.p - last.p))
            allowed = lim.max_speed_mps * dt + lim.jump_tolerance_m
            if step > allowed:
                events.append(Event(t, i + 1, "pose_rejected",
                                    f"moved {step:.3f} m in {dt:.3f} s, expected <= {allowed:.3f} m"))
                return
            turn = abs(angle_diff_deg(yaw_deg(pose.q), yaw_deg(last.q)))
            # capped: after a long gap a flipped stream must not become acceptable (its extposes would turn
            # the on-board estimate by 180 deg, and the on-board position loop would then push it away)
            allowed = min(lim.max_yaw_rate_dps * dt + lim.yaw_tolerance_deg, MAX_YAW_STEP_DEG)
            if turn > allowed:
                events.append(Event(t, i + 1, "pose_rejected",
                                    f"yaw turned {turn:.1f} deg in {dt:.3f} s, expected <= {allowed:.1f} deg "
                                    "(a flipped marker set?)"))
                return
        self.accepted[i] = pose

    def _persist(self, i: int, key: str, low: bool, t: float, need: float) -> bool:
        """True once condition ``key`` of vehicle i has held for ``need`` seconds."""
        since = self._low_since[i]
        if not low:
            since.pop(key, None)
            return False
        since.setdefault(key, t)
        return t - since[key] >= need

    def update(self, t: float, poses: list[Pose | None], health: list[Health]) -> list[Event]:
        """Advance to time ``t`` [s] with this instant's poses (None: missing) and health; returns the new
        events. The modes are in :attr:`modes`, the poses to use in :attr:`accepted`."""
        lim, events = self.limits, []
        lo, hi = np.asarray(lim.geofence_min), np.asarray(lim.geofence_max)
        for i in range(self.n):
            if poses[i] is not None:
                self._check_pose(i, poses[i], t, events)
        for i in range(self.n):
            mode, hl = self.modes[i], health[i]
            if mode in (Mode.STOP, Mode.LOST, Mode.ESTOP):
                continue
            if not hl.link_ok:
                self._set(i, Mode.LOST, t, "link_lost",
                          "no link: nothing reaches it (its firmware levels it after 0.5 s, stops it after 2 s)",
                          events)
                continue
            if mode == Mode.IDLE:
                continue
            acc = self.accepted[i]
            age = math.inf if acc is None else t - acc.t
            if acc is not None and age <= lim.stale_s:
                if (acc.p < lo).any() or (acc.p > hi).any():
                    where = np.round(acc.p, 3).tolist()
                    self._land(i, t, f"left the geofence at {where}", events)
                    self._others_land(i, t, "left the geofence", events)
                if (tilt := tilt_deg(acc.q)) > lim.max_tilt_deg:
                    self._set(i, Mode.ESTOP, t, "estop", f"tilt {tilt:.1f} deg, expected <= {lim.max_tilt_deg:g}",
                              events)
                    self._others_land(i, t, "tilted too far", events)
                    continue
            mode = self.modes[i]
            if mode in (Mode.TAKEOFF, Mode.FLY, Mode.HOVER) and age > lim.stale_s:
                self._land(i, t, f"no accepted pose for {age:.3f} s, expected <= {lim.stale_s:g} s; landing on "
                                 "the on-board estimate", events)
            if hl.vbat is not None and self._persist(i, "vbat", hl.vbat < self.land_battery_v[i], t,
                                                     lim.battery_persist_s):
                self._land(i, t, f"battery {hl.vbat:.2f} V, expected >= {self.land_battery_v[i]:.2f} V", events)
            if hl.link_quality is not None and self._persist(i, "link", hl.link_quality < lim.min_link_quality, t,
                                                             lim.link_persist_s):
                self._land(i, t, f"link quality {hl.link_quality:.0f} %, expected >= {lim.min_link_quality:g} %",
                           events)
            mode = self.modes[i]
            if mode == Mode.FLY and hl.command_age is not None and hl.command_age > lim.hold_s:
                self._set(i, Mode.HOVER, t, "hover",
                          f"controller silent for {hl.command_age:.3f} s, expected <= {lim.hold_s:g} s; "
                          "on-board position hold", events)
            elif mode == Mode.HOVER and t - self.since[i] > lim.silent_land_s:
                self._land(i, t, f"controller silent for {lim.silent_land_s:g} s more", events)
            if self.modes[i] == Mode.LAND:
                if acc is not None and age <= lim.stale_s and acc.p[2] < lim.landed_z_m:
                    self._set(i, Mode.STOP, t, "landed", f"z = {acc.p[2]:.3f} m", events)
                elif t - self.since[i] > self.land_duration(i) + lim.land_grace_s:
                    self._set(i, Mode.STOP, t, "stop", f"on-board landing over after {t - self.since[i]:.2f} s "
                              "(no pose to confirm it)", events)
        return events

    def land_duration(self, i: int) -> float:
        """Planned duration [s] of vehicle i's landing: its height over ``land_speed_mps``, at least
        ``min_land_s`` (a low vehicle, just taken off, gets time for its on-board loop to follow the plan
        down: the firmware stops the motors at the plan's end)."""
        return max(self.land_from_z[i] / self.limits.land_speed_mps, self.limits.min_land_s)

    @property
    def done(self) -> bool:
        """No vehicle is in the air any more (all stopped, never armed, or unreachable)."""
        return not any(m.airborne for m in self.modes)
