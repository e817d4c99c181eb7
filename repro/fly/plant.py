"""The swarm of Crazyflies as a :class:`repro.core.plant.Plant`: the closed loop flies it like any plant.

The control loop (:func:`repro.sim.simulate.simulate`) is the solver's side only. Everything the
vehicles need in real time -- poses to their estimators, setpoints at >= 50 Hz, the supervisor, the
on-board take-off, hold and landing -- is the :class:`~repro.fly.streamer.Streamer`'s, which runs
whatever the solver does. The plant:

- ``reset(x0)``: starts the streamer, runs the pre-flight checks (:mod:`repro.fly.checks`: poses at
  the starts, firmware and yaw sign, batteries, the on-board Kalman estimator reset at the
  motion-capture pose and checked against it) and refuses with one line per failed check, then takes
  the vehicles off on board (one after the other: the identity check) and moves them to the
  scenario's initial positions;
- ``step(u, t)``: posts the NMPC's command to the streamer (after charging the controller's compute
  time to a virtual clock, so ``--fast`` sees a slow solve as the vehicles would), waits for the next
  tick of the fixed-rate schedule ``t_k = t_start + k h`` and returns the measured state;
- ``departed()``: the vehicles that left the formation since the last call (their neighbours drop them);
- ``close()``: lands every vehicle still in the air, closed loop on board, and waits until each is
  down (Ctrl-C, SIGTERM, an exception, the end of the scenario alike), then closes links and log.

The state returned is measured, not true: position and ZYX Euler angles from the latest accepted
pose, velocity by backward difference of the last two accepted poses (over their time stamps).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from repro.core.dynamics import QuadrotorParams
from repro.errors import ReproError
from repro.fly import checks
from repro.fly.flightlog import FlightLog
from repro.fly.setpoint import Limits
from repro.fly.streamer import STREAM_HZ, Streamer
from repro.fly.supervisor import Event, Mode, Supervisor, battery_check

#: after the take-off, the formation starts once every vehicle is within this distance [m] of its start
#: (at most TAKEOFF_SETTLE_S after its move ended)
TAKEOFF_TOLERANCE_M = 0.05
TAKEOFF_SETTLE_S = 3.0
#: wall-time poll period while the pre-flight waits for cflib's threads [s]
PREFLIGHT_POLL_S = 0.02
#: extpose time the on-board estimator gets after its reset before it is checked [s]
ESTIMATOR_SETTLE_S = 1.0
#: the control loop lands everything itself when the streamer has not run for this long [s]
STREAMER_WATCHDOG_S = 0.3


class TakeoffRefused(ReproError, RuntimeError):
    """A pre-flight check failed; nothing took off."""


class FlightEnded(ReproError, RuntimeError):
    """The supervisor ended the flight before the scenario's end (the log says why)."""


class FlightAborted(ReproError, RuntimeError):
    """Ctrl-C, SIGTERM or a key ended the flight; every vehicle was landed (or stopped)."""


def _event(t: float, kind: str, detail: str) -> Event:
    return Event(t, 0, kind, detail)


class CrazyfliePlant:
    """n Crazyflies behind :class:`~repro.fly.link.SwarmLink`, seen by a pose source.

    Parameters
    ----------
    robots : list of Robot
        Index i is UAV i + 1.
    link : SwarmLink-like
    poses : pose source (:mod:`repro.fly.poses`)
    clock : WallClock or VirtualClock
    h : float
        Control period [s].
    params : QuadrotorParams
    log : FlightLog
    supervisor : Supervisor
    limits : Limits
        Setpoint clamps.
    dry_run : bool
        Motor command 0 on every setpoint, no take-off; everything else live.
    takeoff_s : float
        Duration of the on-board take-off [s] (> 0).
    battery_wait_s : float
        Wall-time deadline for the first battery reading and poses [s].
    rate_hz : float
        Setpoint stream rate [Hz].
    charge_compute : bool
        On a virtual clock, advance the clock by the controller's measured compute time before its
        command is posted (the vehicles fly on meanwhile, as on the wall clock).
    timing : callable () -> (str, float), optional
        The loop's delay statement and total [s] (:func:`repro.fly.flight.timing_statement`), made at the
        end of the pre-flight (the radio's latency is measured by then); a total over one control
        period refuses the take-off (the model's dead time is at most h).
    """

    def __init__(self, robots, link, poses, clock, h: float, params: QuadrotorParams, log: FlightLog,
                 supervisor: Supervisor, limits: Limits, *, dry_run: bool = False, takeoff_s: float = 3.0,
                 battery_wait_s: float = 3.0, rate_hz: float = STREAM_HZ, charge_compute: bool = False,
                 timing=None):
        if not (takeoff_s > 0.0 and np.isfinite(takeoff_s)):
            raise ValueError(f"takeoff_s: expected > 0 s, got {takeoff_s}")
        self.robots, self.link, self.poses, self.clock = list(robots), link, poses, clock
        self.n_agents = len(self.robots)
        self.h = float(h)
        self.params, self.log, self.sup, self.limits = params, log, supervisor, limits
        self.dry_run, self.takeoff_s, self.battery_wait_s = dry_run, float(takeoff_s), battery_wait_s
        self.charge_compute, self.timing = charge_compute, timing
        self.streamer = Streamer(self.robots, link, poses, clock, supervisor, log, params.g, limits, rate_hz=rate_hz,
                                 dry_run=dry_run)
        self.k = 0
        self.formation_start_k = 0
        self.abort_reason: str | None = None
        self.landing = False
        self._closed = False
        self._tick_start = 0.0
        self._actual_start = 0.0
        self._read_wall = time.perf_counter()
        self._read_cpu = time.thread_time()
        self._logged_t = [-np.inf] * self.n_agents
        self._reported: set[int] = set()
        self._bypassed = False
        self._x = np.zeros((self.n_agents, 9))
        self.max_z = [-np.inf] * self.n_agents  # the highest accepted pose of each vehicle [m]

    # ---------------------------------------------------------------- requests (signal handlers, keys)
    def request_land(self, reason: str) -> None:
        """Land every vehicle (the streamer does it at its next call) and end the flight."""
        if self.abort_reason is None:
            self.abort_reason = reason
        self.streamer.request("land_all", reason)

    def request_estop(self, reason: str) -> None:
        """Stop every motor at once (the e-stop key) and end the flight."""
        if self.abort_reason is None:
            self.abort_reason = reason
        self.streamer.request("estop_all", reason)

    def _locked(self, fn):
        with self.streamer._lock:
            return fn()

    # ---------------------------------------------------------------- ticks
    def _tick(self, compute: float = 0.0, compute_cpu: float = 0.0) -> np.ndarray:
        """Wait for tick k + 1 of the schedule, log the tick's timing, poses and health, return the state."""
        deadline = self._tick_start + self.h
        late = self.clock.now() > deadline
        self.clock.sleep_until(deadline)
        now = self.clock.now()
        self.log.tick_row(self.k, self._actual_start, now - self._actual_start, compute, compute_cpu, late)
        self._actual_start = now
        self._tick_start = max(deadline, now) if late else deadline
        if self._bypassed:
            self.streamer.bypass_call()
        self._x = self.streamer.state()
        rows = []
        for i, acc in enumerate(self.sup.accepted):
            new = acc is not None and acc.t > self._logged_t[i]
            rows.append(acc if new else None)
            if new:
                self._logged_t[i] = acc.t
                self.max_z[i] = max(self.max_z[i], float(acc.p[2]))
        self.log.pose_row(self.k, rows)
        for i, r in enumerate(self.robots):
            self.log.health_row(now, r.uav, self.sup.modes[i].name, self.link.value(i, "pm.vbat"),
                                self.link.link_quality[i], self.link.latency_ms[i])
        self.k += 1
        self._watch_streamer(now)
        self._read_wall = time.perf_counter()
        self._read_cpu = time.thread_time()
        return self._x.copy()

    def _watch_streamer(self, now: float) -> None:
        """The streamer's own watchdog: an error in it lands everything (through the streamer, which runs on);
        a streamer that stopped running is bypassed: the on-board landings are commanded from here."""
        stalled = now - self.streamer.heartbeat > STREAMER_WATCHDOG_S
        if stalled and not self._bypassed:
            self._bypassed = True
            why = f"the setpoint streamer did not run for {now - self.streamer.heartbeat:.2f} s"
            self.abort_reason = self.abort_reason or f"streamer failed: {why}"
            self.streamer.land_all_now(f"streamer failed: {why}")  # its lock may be held by a hung call: not taken
        elif self.streamer.error and self.abort_reason is None:
            self.request_land(f"streamer failed: {self.streamer.error}")

    def _check_abort(self) -> None:
        if self.abort_reason is not None:
            raise FlightAborted(f"{self.abort_reason}: landing every vehicle")

    # ---------------------------------------------------------------- Plant protocol
    def reset(self, x0: np.ndarray) -> np.ndarray:
        try:
            return self._reset(np.asarray(x0, float))
        except BaseException:  # the loop's try/finally starts after reset: land here (finding 2)
            self.close()
            raise

    def _reset(self, x0: np.ndarray) -> np.ndarray:
        self.streamer.start()
        self._tick_start = self._actual_start = self.clock.now()
        self._preflight(x0)
        self._check_abort()
        if self.dry_run:  # nothing takes off: the formation's setpoints go out with motor command 0
            self.log.events(self._locked(lambda: [e for i in range(self.n_agents)
                                                  for e in self.sup.arm(i, self.clock.now())]))
        else:
            self._take_off(x0[:, :3])
        self.log.events(self._locked(lambda: self.sup.start_formation(self.clock.now())))
        self.log.events([_event(self.clock.now(), "formation_start", f"tick {self.k}")])
        self.formation_start_k = self.k
        return self._x.copy()

    def _wait_wall(self, until_wall: float, done) -> None:
        """Tick until ``done()`` or the wall-time deadline; cflib's threads work meanwhile."""
        while not done() and time.perf_counter() < until_wall:
            self._tick()
            time.sleep(PREFLIGHT_POLL_S if self.clock.virtual else 0.0)
            self._check_abort()

    def _preflight(self, x0: np.ndarray) -> None:
        """The checks of :mod:`repro.fly.checks`, in order; refuse at the first that fails."""
        names = [r.name for r in self.robots]
        n = self.n_agents
        self._wait_wall(time.perf_counter() + self.battery_wait_s,
                        lambda: all(self.link.value(i, "pm.vbat") is not None for i in range(n))
                        and all(a is not None for a in self.sup.accepted))
        poses = list(self.sup.accepted)
        refused = checks.standing(names, poses, x0)
        if not refused:
            missing = [[p for p in checks.REQUIRED_PARAMS if not self.link.has_param(i, p)] for i in range(n)]
            refused = checks.firmware(names, [self.link.protocol_version(i) for i in range(n)],
                                      [r.yaw_rate_sign for r in self.robots], missing,
                                      [self.link.value(i, "supervisor.info") for i in range(n)])
        if not refused:
            volts = [self.link.value(i, "pm.vbat") for i in range(n)]
            refused = [f"UAV {e.uav} ({names[e.uav - 1]}): {e.detail}"
                       for e in battery_check(volts, [r.min_battery_v for r in self.robots])]
        if not refused:
            self._reset_estimators(poses)
            self._wait_wall(time.perf_counter() + ESTIMATOR_SETTLE_S, lambda: False)
            est = [self._estimate(i) for i in range(n)]
            refused = checks.estimator(names, est, list(self.sup.accepted))
        if not refused and self.timing is not None:
            text, total = self.timing()
            self.log.events([_event(self.clock.now(), "timing", text)])
            if total > self.h:
                refused = [f"the loop's delay {total * 1e3:.1f} ms exceeds one control period ({self.h * 1e3:.0f} ms), "
                           "the most the model's input_delay can represent"]
        if refused:
            self.log.events([_event(self.clock.now(), "takeoff_refused", line) for line in refused])
            raise TakeoffRefused("take-off refused: " + "; ".join(refused))
        volts = [self.link.value(i, "pm.vbat") for i in range(n)]
        self.log.events([_event(self.clock.now(), "preflight_ok",
                                "battery " + ", ".join(f"{v:.2f}" for v in volts) + " V; estimators agree with "
                                "motion capture")])

    def _reset_estimators(self, poses) -> None:
        """The Kalman estimator, its initial state at the motion-capture pose, and its reset."""
        from repro.fly.supervisor import yaw_deg

        for i, pose in enumerate(poses):
            self.link.set_param(i, "stabilizer.estimator", checks.KALMAN)
            for axis, v in zip("XYZ", pose.p, strict=True):
                self.link.set_param(i, f"kalman.initial{axis}", float(v))
            self.link.set_param(i, "kalman.initialYaw", float(np.radians(yaw_deg(pose.q))))
            self.link.set_param(i, "kalman.resetEstimation", 1)
        self._wait_wall(time.perf_counter() + 0.1, lambda: False)
        for i in range(self.n_agents):
            self.link.set_param(i, "kalman.resetEstimation", 0)

    def _estimate(self, i: int):
        vals = [self.link.value(i, f"stateEstimate.{k}") for k in ("x", "y", "z", "yaw")]
        return None if any(v is None for v in vals) else vals

    def _take_off(self, starts: np.ndarray) -> None:
        """On-board take-off, one vehicle after the other, then the move to the starts; wait until there."""
        self._locked(lambda: self.streamer.take_off(starts, self.takeoff_s))
        n = self.n_agents
        budget = n * (self.takeoff_s + 3.0) + 20.0  # flight-clock bound on the whole take-off
        end = self.clock.now() + budget
        while self.clock.now() < end:
            self._tick()
            self._check_abort()
            if self.sup.done and any(m != Mode.IDLE for m in self.sup.modes):
                raise FlightEnded("every vehicle stopped during take-off; see events.csv")
            ready = self.streamer.ready_t
            if len(ready) == n and self.clock.now() >= max(ready.values()):
                err = np.linalg.norm(self._x[:, :3] - starts, axis=1).max()
                if err < TAKEOFF_TOLERANCE_M or self.clock.now() >= max(ready.values()) + TAKEOFF_SETTLE_S:
                    if err >= TAKEOFF_TOLERANCE_M:
                        self.log.events([_event(self.clock.now(), "takeoff_unsettled",
                                                f"{err:.3f} m from the starts {TAKEOFF_SETTLE_S:g} s after the move")])
                    return
        self.request_land(f"take-off not done within {budget:.0f} s")
        self._check_abort()

    def step(self, u: np.ndarray, t: float) -> np.ndarray:
        compute = time.perf_counter() - self._read_wall
        compute_cpu = time.thread_time() - self._read_cpu
        if self.clock.virtual and self.charge_compute:
            self.clock.spend(compute)
        self.streamer.post(np.asarray(u, float))
        self._check_abort()
        x = self._tick(compute, compute_cpu)
        self._check_abort()
        if self.sup.done:
            raise FlightEnded(f"the supervisor ended the flight at t = {self.clock.now():.2f} s; see events.csv")
        return x

    def departed(self) -> list[int]:
        """Vehicles (0-based) that left the formation since the last call: their neighbours drop them."""
        new = sorted(self.sup.departed - self._reported)
        self._reported.update(new)
        return new

    def freeze(self, i: int, x: np.ndarray) -> None:
        """A real vehicle cannot be frozen: it lands instead (the loop's dropout fault)."""
        self.log.events(self._locked(lambda: self.sup.land(i, self.clock.now(), "dropout fault")))

    def close(self) -> None:
        """Land everything in the air (closed loop, on board), wait until down; then close link and log."""
        if self._closed:
            return
        self._closed = True
        try:
            exc = sys.exc_info()[1]
            if isinstance(exc, FlightAborted):
                why = self.abort_reason or str(exc)
            elif exc is not None and not isinstance(exc, FlightEnded):
                why = "Ctrl-C" if isinstance(exc, KeyboardInterrupt) else f"{type(exc).__name__}: {exc}"
            else:
                why = "end of the scenario"
            self.landing = True
            self.log.events(self._locked(lambda: self.sup.land_all(self.clock.now(), why)))
            self._wind_down()
        finally:
            self.streamer.stop()
            for i in range(self.n_agents):
                self.link.notify_stop(i)
            self.log.events([_event(self.clock.now(), "notify_stop", "setpoint stop sent; links closed")])
            self.link.close()
            self.poses.close()
            self.log.close()

    def _wind_down(self) -> None:
        """Tick until every vehicle is down (stopped, lost or never armed), within the landings' time bound."""
        lim = self.sup.limits
        budget = max([self.sup.land_duration(i) for i in range(self.n_agents)] + [1.0]) + lim.land_grace_s + 3.0
        end = self.clock.now() + budget
        while not self.sup.done and self.clock.now() < end:
            self._tick()
        if not self.sup.done:
            up = [self.robots[i].name for i, m in enumerate(self.sup.modes) if m.airborne]
            self.log.events([_event(self.clock.now(), "wind_down_timeout",
                                    f"{up} not down after {budget:.1f} s; stopping their motors")])
            self.log.events(self._locked(lambda: self.sup.estop_all(self.clock.now(), "wind-down timeout")))
            self._locked(lambda: [self.streamer._apply(i, self.clock.now()) for i in range(self.n_agents)])
