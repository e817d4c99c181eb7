"""The swarm of Crazyflies as a :class:`repro.core.plant.Plant`: the closed loop flies it like any plant.

``reset(x0)`` runs the pre-flight (unlock, battery check, poses of all vehicles) and a take-off to
the scenario's initial positions; ``step(u, t)`` hands each vehicle's NMPC input to the supervisor,
sends the setpoints, waits for the next tick of the fixed-rate schedule ``t_k = t_start + k h`` and
returns the state measured by motion capture; ``close()`` lands what still flies (a short descent),
notifies every firmware of the setpoint stop and closes the links. Being a plant is the point:
:func:`repro.sim.simulate.simulate` drives it, so the flight's controller is the toolkit's
:class:`~repro.sim.simulate.Swarm` unchanged, and its rate is the scenario's h.

The state returned is measured, not true: position and ZYX Euler angles from the latest accepted pose,
velocity by backward difference of the last two accepted poses (over their time stamps).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from repro.core import faults
from repro.core.dynamics import QuadrotorParams
from repro.core.rotations import euler_zyx_from_quaternion
from repro.errors import ReproError
from repro.fly.flightlog import FlightLog
from repro.fly.setpoint import Limits, Setpoint, to_setpoint
from repro.fly.supervisor import Mode, Supervisor, battery_check

#: after the take-off ramp, hold the initial positions until within this distance [m] (at most TAKEOFF_SETTLE_S)
TAKEOFF_TOLERANCE_M = 0.05
TAKEOFF_SETTLE_S = 5.0
#: wall-time poll period while the pre-flight waits for battery readings and poses [s]
PREFLIGHT_POLL_S = 0.02


class TakeoffRefused(ReproError, RuntimeError):
    """A pre-flight check failed (battery, missing poses); nothing took off."""


class FlightEnded(ReproError, RuntimeError):
    """The supervisor stopped every vehicle before the scenario's end (the log says why)."""


def smoothstep(s: float) -> float:
    """3 s^2 - 2 s^3 on [0, 1]: zero slope at both ends (take-off profile)."""
    s = min(max(s, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


class CrazyfliePlant:
    """n Crazyflies behind :class:`~repro.fly.link.SwarmLink`, seen by a pose source.

    Parameters
    ----------
    robots : list of Robot
        Index i is UAV i + 1.
    link : SwarmLink-like
        ``send``, ``unlock``, ``notify_stop``, ``emergency_stop``, ``send_extpose``, ``value``,
        ``link_ok``, ``close``.
    poses : pose source (:mod:`repro.fly.poses`)
    clock : WallClock or VirtualClock
    h : float
        Control period [s].
    params : QuadrotorParams
        The model (gravity, input box) for take-off, landing and descent inputs.
    log : FlightLog
    supervisor : Supervisor
    limits : Limits
        Setpoint clamps.
    dry_run : bool
        Motor command 0 on every setpoint; everything else live.
    takeoff_s : float
        Take-off duration [s] (0: the vehicles are already at their initial positions).
    battery_wait_s : float
        Wall-time deadline for the first battery reading [s].
    """

    def __init__(self, robots, link, poses, clock, h: float, params: QuadrotorParams, log: FlightLog,
                 supervisor: Supervisor, limits: Limits, *, dry_run: bool = False, takeoff_s: float = 3.0,
                 battery_wait_s: float = 3.0, extpose: bool = True):
        self.robots, self.link, self.poses, self.clock = list(robots), link, poses, clock
        self.n_agents = len(self.robots)
        self.h = float(h)
        self.params, self.log, self.sup, self.limits = params, log, supervisor, limits
        self.dry_run, self.takeoff_s, self.battery_wait_s, self.extpose = dry_run, takeoff_s, battery_wait_s, extpose
        self.k = 0
        self._x = np.zeros((self.n_agents, 9))
        self._prev = [None] * self.n_agents
        self._closed = False
        self._tick_start = 0.0
        self._actual_start = 0.0
        self._read_wall = time.perf_counter()
        self._read_cpu = time.thread_time()
        self._estopped: set[int] = set()
        self._mocap_lost = False
        self._aborting = False

    # ---------------------------------------------------------------- measurement
    def _read(self) -> np.ndarray:
        """Poses -> supervisor -> measured state (n, 9); logs the tick's poses and events."""
        t = self.clock.now()
        try:
            got = self.poses.read()
        except ReproError as exc:  # the motion-capture system died: no poses, so every vehicle goes stale
            if not self._mocap_lost:
                self._mocap_lost = True
                self.log.events([_event(t, "mocap_lost", str(exc))])
            got = {}
        events = self.sup.update(t, [got.get(r.name) for r in self.robots], self.link.link_ok())
        self.log.events(events)
        for e in events:
            if e.kind == "stop" and ("geofence" in e.detail or "tilt" in e.detail):
                self.link.emergency_stop(e.uav - 1)
                self._estopped.add(e.uav - 1)
        fresh = []
        for i, pose in enumerate(self.sup.accepted):
            fresh.append(pose if pose is not None and got.get(self.robots[i].name) is not None
                         and pose.t == got[self.robots[i].name].t else None)
            if pose is None:
                continue
            prev = self._prev[i]
            if prev is not None and pose.t > prev.t:
                self._x[i, 3:6] = (pose.p - prev.p) / (pose.t - prev.t)
                self._prev[i] = pose
            elif prev is None:
                self._prev[i] = pose
            self._x[i, :3] = pose.p
            self._x[i, 6:9] = euler_zyx_from_quaternion(pose.q)
            if self.extpose and fresh[i] is not None:
                self.link.send_extpose(i, pose.p, pose.q)
        self.log.pose_row(self.k, fresh)
        self._read_wall = time.perf_counter()
        self._read_cpu = time.thread_time()
        return self._x.copy()

    # ---------------------------------------------------------------- commands
    def _command(self, i: int, u_nmpc: np.ndarray, t: float) -> None:
        """Send vehicle i what its mode allows, and log it."""
        mode = self.sup.modes[i]
        g = self.params.g
        if mode == Mode.FLY:
            u = np.asarray(u_nmpc, float)
        elif mode == Mode.LAND:
            u = faults.hover_hold_input(self._x[i], self.sup.landing_target(i, t), self.params)
        elif mode == Mode.DESCEND:
            u = np.array([self.sup.limits.descent_fraction * g, 0.0, 0.0, 0.0])
        else:  # STOP, LOST: motors off (LOST: nothing reaches it anyway)
            u = np.zeros(4)
        r = self.robots[i]
        if mode in (Mode.STOP, Mode.LOST):
            sp = Setpoint(0.0, 0.0, 0.0, 0)
        else:
            sp = to_setpoint(u, r.thrust, self.limits, yaw_rate_sign=r.yaw_rate_sign, g=g, zero_thrust=self.dry_run)
        if i not in self._estopped:
            self.link.send(i, sp)
        self.log.command_row(t, r.uav, mode.name, u, sp)

    def _tick(self, inputs: np.ndarray) -> np.ndarray:
        """Send ``inputs`` (n, 4) for tick k, log the timing, wait for tick k + 1, measure."""
        t = self._actual_start
        compute = time.perf_counter() - self._read_wall
        compute_cpu = time.thread_time() - self._read_cpu
        for i in range(self.n_agents):
            self._command(i, inputs[i], t)
        deadline = self._tick_start + self.h
        late = self.clock.now() > deadline
        self.clock.sleep_until(deadline)
        now = self.clock.now()
        self.log.tick_row(self.k, self._actual_start, now - self._actual_start, compute, compute_cpu, late)
        self._actual_start = now
        self._tick_start = max(deadline, now) if late else deadline
        self.k += 1
        return self._read()

    # ---------------------------------------------------------------- Plant protocol
    def reset(self, x0: np.ndarray) -> np.ndarray:
        x0 = np.asarray(x0, float)
        self._preflight()
        self._tick_start = self._actual_start = self.clock.now()
        start = self._x[:, :3].copy()
        steps = int(round(self.takeoff_s / self.h))
        settle = int(round(TAKEOFF_SETTLE_S / self.h)) if steps else 0
        for k in range(steps + settle):
            target = start + (x0[:, :3] - start) * smoothstep((k + 1) / steps) if k < steps else x0[:, :3]
            u = np.stack([faults.hover_hold_input(self._x[i], target[i], self.params) for i in range(self.n_agents)])
            x = self._tick(u)
            if self.sup.done:
                raise FlightEnded("every vehicle stopped during take-off; see events.csv")
            err = np.linalg.norm(x[:, :3] - x0[:, :3], axis=1).max()
            if k >= steps and err < TAKEOFF_TOLERANCE_M and np.linalg.norm(x[:, 3:6], axis=1).max() < 0.05:
                break
        if steps and err >= TAKEOFF_TOLERANCE_M:
            self.log.events([_event(self.clock.now(), "takeoff_unsettled",
                                    f"{err:.3f} m from the initial positions after {TAKEOFF_SETTLE_S:g} s of hold")])
        self.log.events([_event(self.clock.now(), "formation_start", f"tick {self.k}")])
        self.formation_start_k = self.k
        return self._x.copy() if steps == 0 else x

    def _preflight(self) -> None:
        """Unlock thrust, wait for every vehicle's battery reading and pose; refuse take-off if not."""
        wall_deadline = time.perf_counter() + self.battery_wait_s
        for i in range(self.n_agents):
            self.link.unlock(i)
        self.clock.sleep_until(self.clock.now() + self.h)  # one tick: the firmwares' log blocks report
        while True:
            got = self.poses.read()
            volts = [self.link.value(i, "pm.vbat") for i in range(self.n_agents)]
            missing = [r.name for r in self.robots if r.name not in got]
            if (all(v is not None for v in volts) and not missing) or time.perf_counter() > wall_deadline:
                break
            # wait in wall time for cflib's receiving threads (a virtual clock does not move meanwhile, so an
            # emulated flight starts at the same flight time whatever the machine's load), and keep the
            # firmwares' setpoint watchdog fed with zero-thrust setpoints
            time.sleep(PREFLIGHT_POLL_S)
            for i in range(self.n_agents):
                self.link.unlock(i)
        refused = battery_check(volts, [r.min_battery_v for r in self.robots])
        if missing:
            refused.append(_event(0.0, "takeoff_refused", f"no pose for {missing}"))
        if refused:
            self.log.events(refused)
            raise TakeoffRefused("take-off refused: " + "; ".join(
                f"UAV {e.uav}: {e.detail}" if e.uav else e.detail for e in refused))
        self.log.events([_event(self.clock.now(), "preflight_ok",
                                "battery " + ", ".join(f"{v:.2f}" for v in volts) + " V")])
        self._read()

    def step(self, u: np.ndarray, t: float) -> np.ndarray:
        x = self._tick(np.asarray(u, float))
        if self.sup.done:
            raise FlightEnded(f"the supervisor stopped every vehicle at t = {self.clock.now():.2f} s; "
                              "see events.csv")
        return x

    def freeze(self, i: int, x: np.ndarray) -> None:
        """A real vehicle cannot be frozen: it lands instead (the loop's dropout fault)."""
        self.log.events(self.sup.land(i, self.clock.now(), "dropout fault"))

    def close(self) -> None:
        """Land what still flies (short descent), notify-stop every firmware, close link and log."""
        if self._closed:
            return
        self._closed = True
        try:
            exc = sys.exc_info()[1]
            if exc is not None and not isinstance(exc, FlightEnded):
                why = "Ctrl-C" if isinstance(exc, KeyboardInterrupt) else f"{type(exc).__name__}: {exc}"
                self.log.events(self.sup.abort(self.clock.now(), why))
                self._aborting = True
            else:
                # the scenario's end: whatever still flies lands
                for i in range(self.n_agents):
                    self.log.events(self.sup.land(i, self.clock.now(), "end of the scenario"))
            self._wind_down()
        finally:
            for i in range(self.n_agents):
                self.link.notify_stop(i)
            self.log.events([_event(self.clock.now(), "notify_stop", "setpoint stop sent; links closed")])
            self.link.close()
            self.poses.close()
            self.log.close()

    def _wind_down(self) -> None:
        """Keep ticking (landing / descending vehicles) until all are stopped or the descent time is up."""
        lim = self.sup.limits
        budget = max(lim.abort_descent_s, max(self._x[:, 2].max(), 0.0) / lim.land_speed_mps + 3.0)
        end = self.clock.now() + budget
        while not self.sup.done and self.clock.now() < end:
            if self._aborting and all(
                    m in (Mode.DESCEND, Mode.STOP, Mode.LOST) for m in self.sup.modes) and \
                    self.clock.now() - max(self.sup.since) >= lim.abort_descent_s:
                break  # the short descent of an abort is over
            self._tick(np.zeros((self.n_agents, 4)))


def _event(t: float, kind: str, detail: str):
    from repro.fly.supervisor import Event

    return Event(t, 0, kind, detail)
