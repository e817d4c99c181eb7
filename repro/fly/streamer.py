"""The setpoint streamer: the flight's real-time part, independent of the solver.

It runs at ``rate_hz`` (>= 50 Hz) on the flight clock (its own thread on the wall clock, a periodic
call of the virtual clock under ``--fast``) and, at every call:

1. reads the motion-capture poses and forwards each fresh one to its vehicle's on-board estimator
   (``send_extpose``), so the Kalman filter the on-board commander flies on never waits for the solver;
2. runs the :class:`~repro.fly.supervisor.Supervisor` on the poses, the links (up, quality), the
   batteries and the age of the controller's last command;
3. carries out every mode change the supervisor made (the high-level commander's take-off, position
   hold, closed-loop landing and stop; ``send_notify_setpoint_stop`` first, because after low-level
   setpoints the firmware gives the high-level commander no say until told so; the emergency stop);
4. sends each flying vehicle the last command the controller posted (:meth:`Streamer.post`) as an
   attitude setpoint -- held at most ``hold_s``: past it the supervisor puts the vehicle on the on-board
   position hold, then lands it;
5. feeds the firmware's emergency-stop watchdog (``send_emergency_stop_watchdog``) of every vehicle
   it can reach, so that if this process dies the motors stop on board instead of drifting;
6. logs every command it sent (``commands.csv``) and every event (``events.csv``).

Requests from other threads (signal handlers, the keys, the control loop) go through
:meth:`Streamer.request` and are carried out at the next call. The control loop reads the measured
state with :meth:`Streamer.state`.
"""

from __future__ import annotations

import collections
import threading
import time

import numpy as np

from repro.core.rotations import euler_zyx_from_quaternion
from repro.errors import ReproError
from repro.fly.setpoint import Limits, to_setpoint
from repro.fly.supervisor import Event, Health, Mode, Supervisor

#: default stream rate [Hz] (the firmware levels out after 0.5 s without setpoints; Crazyswarm2 streams at 50-100 Hz)
STREAM_HZ = 50.0
#: the take-off of vehicle i+1 begins when vehicle i's body rose this much [m] (the identity check)
IDENTIFY_DZ_M = 0.02
#: ... and a body that was not commanded must not move more than this [m]
IDENTIFY_STILL_M = 0.02
#: ... within this time [s] of its take-off command, or IDENTIFY_TIMEOUT_FRACTION of the take-off's duration
#: plus 1 s if longer (the 7th-order take-off plan rises 2 cm of 1 m at ~17 % of its duration)
IDENTIFY_TIMEOUT_S = 3.0
IDENTIFY_TIMEOUT_FRACTION = 0.4
#: speed [m/s] of the on-board move from the take-off point to the start (at least 1 s)
MOVE_SPEED_MPS = 0.3


def _event(t: float, kind: str, detail: str, uav: int = 0) -> Event:
    return Event(t, uav, kind, detail)


class Streamer:
    """The real-time part of a flight (see the module docstring).

    Parameters
    ----------
    robots : list of Robot
    link : SwarmLink-like
    poses : pose source
    clock : WallClock or VirtualClock
    supervisor : Supervisor
    log : FlightLog
    g : float
        Gravity [m/s^2] (the thrust map's T = g <-> hover trim).
    limits : Limits
        Setpoint clamps.
    rate_hz : float
    dry_run : bool
        Motor command 0 on every attitude setpoint, and no take-off.
    """

    def __init__(self, robots, link, poses, clock, supervisor: Supervisor, log, g: float, limits: Limits, *,
                 rate_hz: float = STREAM_HZ, dry_run: bool = False):
        if not (rate_hz >= 50.0):
            raise ValueError(f"rate_hz: expected >= 50 Hz (the firmware levels out after 0.5 s), got {rate_hz}")
        self.robots, self.link, self.poses, self.clock = list(robots), link, poses, clock
        self.sup, self.log, self.g, self.limits = supervisor, log, g, limits
        self.n = len(self.robots)
        self.period = 1.0 / rate_hz
        self.dry_run = dry_run
        self._lock = threading.RLock()
        self._requests: collections.deque = collections.deque()
        self._u: list[np.ndarray | None] = [None] * self.n
        self._u_t: list[float | None] = [None] * self.n
        self._applied: list[Mode] = [Mode.IDLE] * self.n  # the mode whose entry action was carried out
        self._low_level = [False] * self.n  # low-level setpoints were sent since the last notify-stop
        self._x = np.zeros((self.n, 9))
        self._prev: list = [None] * self.n
        self._fresh: list = [None] * self.n
        self._mocap_lost = False
        self._handle = None
        self.heartbeat = clock.now()
        self.error: str | None = None
        self.calls = 0
        self.max_call_s = 0.0
        # take-off plan: start positions (n, 3), per vehicle (t_takeoff_sent, t_move_sent, floor pose)
        self._targets: np.ndarray | None = None
        self._takeoff_s = 0.0
        self._queue: list[int] = []
        self._t_cmd: dict[int, float] = {}
        self._floor: dict[int, np.ndarray] = {}
        self._moved: set[int] = set()
        self.ready_t: dict[int, float] = {}

    # ---------------------------------------------------------------- other threads
    def post(self, u: np.ndarray) -> None:
        """The controller's new command (n, 4), stamped now on the flight clock."""
        t = self.clock.now()
        with self._lock:
            for i in range(self.n):
                self._u[i] = np.array(u[i], float)
                self._u_t[i] = t

    def request(self, kind: str, reason: str) -> None:
        """``"land_all"`` or ``"estop_all"``, carried out at the next call (thread- and signal-safe)."""
        self._requests.append((kind, reason))

    def state(self) -> np.ndarray:
        """The measured state (n, 9) from the latest accepted poses (a hung call holding the lock does not
        block the reader: past 50 ms it copies without it)."""
        locked = self._lock.acquire(timeout=0.05)
        try:
            return self._x.copy()
        finally:
            if locked:
                self._lock.release()

    def take_off(self, targets: np.ndarray, takeoff_s: float) -> None:
        """Take every vehicle off, one after the other (the identity check), then move it to its start."""
        with self._lock:
            self._targets = np.asarray(targets, float).copy()
            self._takeoff_s = float(takeoff_s)
            self._queue = list(range(self.n))

    # ---------------------------------------------------------------- running
    def start(self) -> None:
        self._handle = self.clock.periodic(self.period, self.call, name="setpoint-streamer")

    def stop(self) -> None:
        if self._handle is not None:
            self._handle.stop()
            self._handle = None

    def call(self) -> None:
        """One stream period. An error here is recorded (the control loop lands everything), never raised."""
        w0 = time.perf_counter()
        try:
            with self._lock:
                self._call(self.clock.now())
        except Exception as exc:  # the loop's watchdog sees self.error and lands everything
            error = f"{type(exc).__name__}: {exc}"
            if error != self.error:  # once per distinct error, not 50 times a second
                self.error = error
                try:
                    self.log.events([_event(self.clock.now(), "streamer_error", error)])
                except Exception:
                    pass
        self.calls += 1
        self.max_call_s = max(self.max_call_s, time.perf_counter() - w0)

    def _call(self, t: float) -> None:
        while self._requests:
            kind, reason = self._requests.popleft()
            self.log.events(self.sup.land_all(t, reason) if kind == "land_all" else self.sup.estop_all(t, reason))
        got = self._read(t)
        health = []
        for i in range(self.n):
            ok = self.link.link_ok()[i]
            age = None if self._u_t[i] is None or self.sup.modes[i] != Mode.FLY else t - self._u_t[i]
            health.append(Health(link_ok=ok, vbat=self.link.value(i, "pm.vbat"), link_quality=self.link.link_quality[i],
                                 command_age=age))
        self.log.events(self.sup.update(t, [got.get(r.name) for r in self.robots], health))
        self._after_update()
        self._take_off_step(t)
        failed = []
        for i in range(self.n):
            try:  # one vehicle's failure must not starve the others of setpoints
                self._apply(i, t)
                if self.sup.modes[i] == Mode.FLY and self._u[i] is not None:
                    self._send_attitude(i, t)
                if self.sup.modes[i] not in (Mode.LOST, Mode.IDLE):
                    self.link.emergency_stop_watchdog(i)
            except Exception as exc:
                failed.append(f"UAV {i + 1}: {type(exc).__name__}: {exc}")
        self.heartbeat = t
        if failed:
            raise RuntimeError("; ".join(failed))

    def _read(self, t: float) -> dict:
        try:
            got = self.poses.read()
        except ReproError as exc:  # the motion-capture system died: every vehicle goes stale and lands
            if not self._mocap_lost:
                self._mocap_lost = True
                self.log.events([_event(t, "mocap_lost", str(exc))])
            got = {}
        self._fresh = [None] * self.n
        for i, r in enumerate(self.robots):
            pose = got.get(r.name)
            acc = self.sup.accepted[i]
            if pose is None or acc is None or pose.t != acc.t:
                continue
            self._fresh[i] = pose
        return got

    def _after_update(self) -> None:
        for i, acc in enumerate(self.sup.accepted):
            if acc is None:
                continue
            prev = self._prev[i]
            if prev is not None and acc.t > prev.t:
                self._x[i, 3:6] = (acc.p - prev.p) / (acc.t - prev.t)
            if prev is None or acc.t > prev.t:
                self._prev[i] = acc
                self._x[i, :3] = acc.p
                self._x[i, 6:9] = euler_zyx_from_quaternion(acc.q)
                self.link.send_extpose(i, acc.p, acc.q)

    # ---------------------------------------------------------------- take-off
    def _take_off_step(self, t: float) -> None:
        if self._targets is None:
            return
        sup = self.sup
        # the vehicle taking off now, and the identity check: its body rises, no idle body moves
        for i, t0 in list(self._t_cmd.items()):
            if sup.modes[i] != Mode.TAKEOFF:
                continue
            acc = sup.accepted[i]
            if i not in self._moved and acc is not None and acc.p[2] - self._floor[i][2] >= IDENTIFY_DZ_M:
                self._moved.add(i)
            timeout = max(IDENTIFY_TIMEOUT_S, IDENTIFY_TIMEOUT_FRACTION * self._takeoff_s + 1.0)
            if i not in self._moved and t - t0 > timeout:
                self._identity_failed(t, f"UAV {i + 1}'s body {self.robots[i].name} did not rise within "
                                         f"{timeout:g} s of its take-off command")
                return
        for j in self._queue:
            acc = sup.accepted[j]
            if acc is not None and j in self._floor and np.linalg.norm(acc.p - self._floor[j]) > IDENTIFY_STILL_M:
                moving = [self.robots[i].name for i in self._t_cmd if i not in self._moved]
                self._identity_failed(t, f"body {self.robots[j].name} moved {np.linalg.norm(acc.p - self._floor[j]):.3f}"
                                         f" m before its take-off (commanded so far: {moving}): swapped rigid-body "
                                         "names or radio addresses?")
                return
        if self._queue and (not self._t_cmd or all(i in self._moved for i in self._t_cmd)):
            i = self._queue.pop(0)
            for j in self._queue + [i]:  # floor poses of everything not yet commanded
                if sup.accepted[j] is not None and j not in self._floor:
                    self._floor[j] = sup.accepted[j].p.copy()
            self._t_cmd[i] = t
            self.log.events(sup.arm(i, t))
        for i, t0 in self._t_cmd.items():
            if sup.modes[i] == Mode.TAKEOFF and i not in self.ready_t and t - t0 >= self._takeoff_s:
                acc = sup.accepted[i]
                here = acc.p if acc is not None else self._targets[i]
                move_s = max(float(np.linalg.norm(self._targets[i] - here)) / MOVE_SPEED_MPS, 1.0)
                self.link.hl_go_to(i, self._targets[i], 0.0, move_s)
                self.log.hl_row(t, i + 1, "TAKEOFF", "hl_go_to", f"{np.round(self._targets[i], 3).tolist()} in "
                                f"{move_s:.2f} s")
                self.ready_t[i] = t + move_s

    def _identity_failed(self, t: float, why: str) -> None:
        self.log.events([_event(t, "identity_check_failed", why)])
        self.log.events(self.sup.land_all(t, "identity check failed"))
        self._queue = []

    # ---------------------------------------------------------------- commands
    def _apply(self, i: int, t: float) -> None:
        """The entry action of vehicle i's mode, once."""
        mode = self.sup.modes[i]
        if mode == self._applied[i]:
            return
        self._applied[i] = mode
        r = self.robots[i]
        if self.dry_run and mode != Mode.ESTOP:  # nothing took off: no on-board command may spin a motor
            self.log.hl_row(t, r.uav, mode.name, "none", "--dry-run")
            return
        if mode == Mode.TAKEOFF:
            # the zero-thrust unlock, then hand the commander to the high-level commander, arm and rise
            self.link.unlock(i)
            self.link.notify_stop(i)
            self.link.arm(i)
            z = float(self._targets[i][2]) if self._targets is not None else 1.0
            self.link.hl_takeoff(i, z, self._takeoff_s, 0.0)
            self.log.hl_row(t, r.uav, mode.name, "hl_takeoff", f"z = {z:.3f} m in {self._takeoff_s:.2f} s")
        elif mode in (Mode.HOVER, Mode.LAND):
            self._release(i, t)
            acc = self.sup.accepted[i]
            if mode == Mode.HOVER:
                p = acc.p if acc is not None else self._x[i, :3]
                self.link.hl_go_to(i, p, float(self._x[i, 8]), 0.5)
                self.log.hl_row(t, r.uav, mode.name, "hl_go_to", f"hold {np.round(p, 3).tolist()}")
            else:
                d = self.sup.land_duration(i)
                self.link.hl_land(i, 0.0, d)
                self.log.hl_row(t, r.uav, mode.name, "hl_land", f"z = 0 in {d:.2f} s")
        elif mode == Mode.STOP:
            self._release(i, t)
            self.link.hl_stop(i)
            self.log.hl_row(t, r.uav, mode.name, "hl_stop", "motors off")
        elif mode == Mode.ESTOP:
            self.link.emergency_stop(i)
            self.log.hl_row(t, r.uav, mode.name, "emergency_stop", "motors off at once")

    def _release(self, i: int, t: float) -> None:
        if self._low_level[i]:
            self.link.notify_stop(i)
            self._low_level[i] = False
            self.log.hl_row(t, i + 1, self.sup.modes[i].name, "notify_setpoint_stop", "to the on-board commander")

    def _send_attitude(self, i: int, t: float) -> None:
        r = self.robots[i]
        u = self._u[i]
        sp = to_setpoint(u, r.thrust, self.limits, yaw_rate_sign=r.yaw_rate_sign, g=self.g, zero_thrust=self.dry_run)
        self.link.send(i, sp)
        self._low_level[i] = True
        self.log.command_row(t, r.uav, "FLY", u, sp)

    def bypass_call(self) -> None:
        """The least the vehicles need while the streamer is hung (called by the control loop, without the
        lock a hung call may hold): fresh poses to the estimators, the emergency-stop watchdog fed, and
        each on-board landing stopped once its plan has had its time plus the grace."""
        t = self.clock.now()
        try:
            got = self.poses.read()
        except ReproError:
            got = {}
        for i, r in enumerate(self.robots):
            mode = self.sup.modes[i]
            if not mode.airborne:
                continue
            try:
                pose = got.get(r.name)
                if pose is not None and np.isfinite(pose.p).all() and np.isfinite(pose.q).all():
                    self.link.send_extpose(i, pose.p, pose.q)
                self.link.emergency_stop_watchdog(i)
                if mode == Mode.LAND and t - self.sup.since[i] > self.sup.land_duration(i) + self.sup.limits.land_grace_s:
                    self.sup.modes[i] = Mode.STOP
                    self.log.events([_event(t, "stop", "on-board landing over (streamer bypassed)", i + 1)])
                    self._apply(i, t)
            except Exception:  # the others must still be served
                pass

    def land_all_now(self, reason: str) -> None:
        """From the control loop's watchdog, when the streamer itself failed: land whatever flies, directly."""
        t = self.clock.now()
        self.log.events(self.sup.land_all(t, reason))
        for i in range(self.n):
            try:
                self._apply(i, t)
            except Exception:  # one dead radio must not keep the others from landing
                pass

