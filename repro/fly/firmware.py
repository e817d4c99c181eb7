"""The Crazyflie firmware's behaviour, as the emulated vehicle keeps it: pure state machines, no radio, no cflib.

Each rule below names the crazyflie-firmware source and variable it follows (``src/modules/src/...``; the
emulator in :mod:`repro.fly.emulator` wires these pieces to CRTP packets and a vehicle):

- :class:`Commander` -- ``crtp_commander_rpyt.c`` (decode of the attitude packet: ``thrustLocked``,
  ``MIN_THRUST`` 1000, ``MAX_THRUST`` 60000, ``attitudeRate.yaw = -values->yaw`` "legacy rate input is
  inverted"), ``commander.c`` (``setpoint->timestamp = xTaskGetTickCount()`` on arrival, the priority
  queue, ``commanderNotifySetpointsStop``) and ``supervisor.c`` (``COMMANDER_WDT_TIMEOUT_STABILIZE``
  500 ms: level out, thrust held; ``COMMANDER_WDT_TIMEOUT_SHUTDOWN`` 2000 ms: motors off, and in the
  current state machine locked until reboot; ``DEFAULT_EMERGENCY_STOP_WATCHDOG_TIMEOUT`` 1000 ms);
- :class:`Planner` -- ``crtp_commander_high_level.c`` / ``planner.c``: takeoff, land, go_to and stop,
  each a 7th-order polynomial from the current estimate to rest at the goal;
- :class:`PositionController` -- the onboard position loop (``position_controller_pid.c``'s role):
  position, velocity and z-integral feedback on the *estimate*, to collective thrust and attitude;
- :class:`Estimator` -- ``estimator_kalman.c`` as seen from outside: ``stabilizer.estimator`` (2 = Kalman),
  ``kalman.resetEstimation`` (back to ``kalman.initialX/Y/Z``), external poses (``locSrv`` extpose) as
  its only position measurement;
- :class:`Battery` -- ``pm.vbat`` sagging with the motor current and the charge drawn.

Sign conventions of the firmware (the logging side; the command side is in :mod:`repro.fly.setpoint`):

- ``ctrltarget.roll`` = ``setpoint.attitude.roll`` = the wire roll [deg] (right side down positive);
- ``ctrltarget.pitch`` = ``setpoint.attitude.pitch`` = the wire pitch = minus cflib's pitch: the firmware's
  pitch is "legacy", positive nose UP (``kalman_core.c`` stores ``.pitch = -pitch``, ``controller_pid.c``
  feeds the rate loop ``-gyro.y``);
- ``ctrltarget.yaw`` = ``setpoint.attitudeRate.yaw`` = minus the wire yaw rate [deg/s], counter-clockwise
  from above positive (``crtp_commander_rpyt.c``);
- ``stabilizer.roll/pitch/yaw`` = ``state.attitude``: roll right side down positive, **pitch positive nose
  up** (legacy, so nose down reads negative), yaw counter-clockwise positive [deg].

All times are the firmware's own clock [s]; a caller stamps each packet with its arrival time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: crtp_commander_rpyt.c: MIN_THRUST, MAX_THRUST
MIN_THRUST = 1000
MAX_THRUST = 60000
#: supervisor.c / commander.h: COMMANDER_WDT_TIMEOUT_STABILIZE, COMMANDER_WDT_TIMEOUT_SHUTDOWN [s]
WDT_STABILIZE_S = 0.5
WDT_SHUTDOWN_S = 2.0
#: supervisor.c: DEFAULT_EMERGENCY_STOP_WATCHDOG_TIMEOUT [s]
ESTOP_WATCHDOG_S = 1.0
#: commander.h: COMMANDER_PRIORITY_DISABLE, _HIGHLEVEL (= _LOWEST), _CRTP
PRIORITY_DISABLE, PRIORITY_HIGHLEVEL, PRIORITY_CRTP = 0, 1, 2


@dataclass(frozen=True)
class FirmwareSigns:
    """How the firmware decodes the attitude packet into its setpoint (each +1 or -1).

    ``roll``: ``attitude.roll = roll * wire roll``; ``pitch``: ``attitude.pitch`` (legacy, nose up) ``= pitch *
    wire pitch``; ``yaw``: ``attitudeRate.yaw`` (counter-clockwise) ``= yaw * wire yaw rate``. The stock
    firmware is (+1, +1, -1) (:data:`STOCK`); anything else is a deliberately wrong firmware for tests.
    """

    roll: float = 1.0
    pitch: float = 1.0
    yaw: float = -1.0


STOCK = FirmwareSigns()


@dataclass(frozen=True)
class Target:
    """The firmware's setpoint in its own conventions: roll [deg], legacy pitch [deg, nose up], yaw rate
    [deg/s, counter-clockwise], motor command (0..60000) -- or a position target from the planner."""

    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yawrate_dps: float = 0.0
    thrust: float = 0.0
    source: str = "none"        #: "crtp", "level" (watchdog), "hl" (planner), "none" (motors off)
    hl: tuple | None = None     #: (p (3,), v (3,), a (3,), yaw rad) when source == "hl"


#: the two generations of the setpoint watchdog (see :class:`Commander`)
GENERATIONS = ("supervisor", "commander")


class Commander:
    """The low-level commander, the thrust lock and the two watchdogs of one firmware.

    :meth:`rpyt` is one attitude packet arriving at time t; :meth:`target` is the setpoint the
    controller runs at time t (after the watchdog), given what the planner offers and whether the
    vehicle is flying (motors above idle within the last 2 s, supervisor.c ``isFlyingCheck``).

    ``generation`` picks where the watchdog lives:

    - ``"supervisor"`` (current firmware, ``supervisor.c`` + ``supervisor_state_machine.c``): setpoint
      older than 0.5 s: state WarningLevelOut, level out with the thrust held, back to Flying when a
      setpoint arrives; older than 2 s while flying: ExceptFreeFall, motors off, then **Locked until
      reboot**; not flying: motors off;
    - ``"commander"`` (the earlier ``commander.c``): older than 0.5 s: level out with the thrust held and
      the priority dropped to DISABLE, so ``crtp_commander_rpyt.c`` locks thrust at the next packet until
      one with zero thrust; older than 2 s: null setpoint, motors off (the thrust lock stays).
    """

    def __init__(self, signs: FirmwareSigns = STOCK, generation: str = "supervisor"):
        if generation not in GENERATIONS:
            raise ValueError(f"generation: expected one of {GENERATIONS}, got {generation!r}")
        self.signs = signs
        self.generation = generation
        self.reboot()

    def reboot(self) -> None:
        self.thrust_locked = True            # crtp_commander_rpyt.c: static bool thrustLocked = true
        self.priority = PRIORITY_DISABLE     # commander.c: the priority queue starts at DISABLE
        self.stamp: float | None = None      # setpoint->timestamp of the latest low-level setpoint
        self.wire = (0.0, 0.0, 0.0, 0)       # the latest packet as received
        self.setpoint = Target()
        self.locked_until_reboot = False     # emergency stop, stop setpoint (supervisor: locked)
        self.lock_reason = ""
        self.estop_watchdog_t: float | None = None
        self.watchdog_events: list[tuple[float, str]] = []
        self._level_logged = self._stop_logged = False

    # ---------------------------------------------------------------- packets
    def rpyt(self, t: float, roll: float, pitch: float, yawrate: float, thrust: int) -> None:
        """An attitude packet (wire values: cflib's roll, -pitch, yawrate, thrust) arriving at time t [s]."""
        if self.priority == PRIORITY_DISABLE:
            self.thrust_locked = True        # after the watchdog (or at boot) every packet locks ...
        if thrust == 0:
            self.thrust_locked = False       # ... until one with zero thrust arrives
        c = 0.0 if self.thrust_locked or thrust < MIN_THRUST else float(min(thrust, MAX_THRUST))
        s = self.signs
        self.wire = (roll, pitch, yawrate, thrust)
        self.setpoint = Target(s.roll * roll, s.pitch * pitch, s.yaw * yawrate, c, "crtp")
        self.stamp = float(t)                # stamped on arrival (commanderSetSetpoint)
        self.priority = PRIORITY_CRTP
        self._level_logged = self._stop_logged = False

    def notify_stop(self, t: float, remain_valid_ms: int = 0) -> None:
        """``commanderNotifySetpointsStop``: the setpoint is aged to ``2 s - remain_valid_ms`` and the
        priority relaxed to the lowest, so the high-level commander may take over."""
        if self.stamp is not None:
            self.stamp = t - max(WDT_SHUTDOWN_S - remain_valid_ms / 1000.0, 0.0)
        self.priority = PRIORITY_HIGHLEVEL

    def stop(self, reason: str) -> None:
        """Motors off until reboot (stop setpoint, emergency stop, expired emergency-stop watchdog)."""
        self.locked_until_reboot = True
        self.lock_reason = self.lock_reason or reason

    def estop_watchdog(self, t: float) -> None:
        self.estop_watchdog_t = float(t)

    # ---------------------------------------------------------------- each control step
    def target(self, t: float, hl: Target | None, flying: bool = True) -> Target:
        """The setpoint in force at time t; ``hl`` is the planner's setpoint (None when it is idle)."""
        if self.estop_watchdog_t is not None and t > self.estop_watchdog_t + ESTOP_WATCHDOG_S:
            self.stop("emergency-stop watchdog expired")
        if self.locked_until_reboot:
            return Target(source="none")
        if hl is not None and self.priority <= PRIORITY_HIGHLEVEL:
            self.priority = PRIORITY_HIGHLEVEL
            return hl
        if self.stamp is None:
            return Target(source="none")
        age = t - self.stamp
        if age > WDT_SHUTDOWN_S:
            if not self._stop_logged:
                self.watchdog_events.append((t, "motors off: no setpoint for 2 s"))
                self._stop_logged = True
            if self.generation == "supervisor" and flying:
                self.stop("no setpoint for 2 s in flight (ExceptFreeFall -> Locked)")
            return Target(source="none")
        if age > WDT_STABILIZE_S:
            if self.generation == "supervisor" and not flying:
                return Target(source="none")  # not flying: motors disabled
            if self.generation == "commander":
                self.priority = PRIORITY_DISABLE  # the next packet locks the thrust again
            if not self._level_logged:
                self.watchdog_events.append((t, "level out: no setpoint for 0.5 s, thrust held"))
                self._level_logged = True
            return Target(0.0, 0.0, 0.0, self.setpoint.thrust, "level")
        return self.setpoint


# -------------------------------------------------------------------- high-level commander
def _poly7_rest(p0, v0, a0, p1, T: float):
    """Coefficients c (8, d) of the 7th-order polynomial from (p0, v0, a0, jerk 0) at 0 to rest at p1
    (v, a, jerk 0) at T: the planner's go_to (``planner.c``, ``piecewise_plan_7th_order_no_jerk``)."""
    p0, v0, a0, p1 = (np.asarray(v, float) for v in (p0, v0, a0, p1))
    c = np.zeros((8, p0.size))
    c[0], c[1], c[2] = p0, v0, a0 / 2.0
    # the last four coefficients from p, v, a, jerk at T
    M = np.array([[T ** 4, T ** 5, T ** 6, T ** 7],
                  [4 * T ** 3, 5 * T ** 4, 6 * T ** 5, 7 * T ** 6],
                  [12 * T ** 2, 20 * T ** 3, 30 * T ** 4, 42 * T ** 5],
                  [24 * T, 60 * T ** 2, 120 * T ** 3, 210 * T ** 4]])
    rhs = np.stack([p1 - (c[0] + c[1] * T + c[2] * T ** 2),
                    -(c[1] + 2 * c[2] * T), -2 * c[2], np.zeros_like(p0)])
    c[4:] = np.linalg.solve(M, rhs)
    return c


def _poly_eval(c, t: float):
    k = np.arange(c.shape[0])
    p = (t ** k) @ c
    v = (k[1:] * t ** (k[1:] - 1)) @ c[1:]
    a = (k[2:] * (k[2:] - 1) * t ** (k[2:] - 2)) @ c[2:]
    return p, v, a


class Planner:
    """The high-level commander's planner: one polynomial piece at a time, on the estimator's state.

    States as ``planner.h``: ``"idle"`` (no setpoints), ``"flying"`` (takeoff / go_to / holding the
    last goal), ``"landing"`` (land; when it ends the planner goes idle and the motors stop, as the
    firmware's land does).
    """

    def __init__(self):
        self.state = "idle"
        self._c = None
        self._t0 = 0.0
        self._T = 0.0
        self._yaw = (0.0, 0.0)
        self.goal = None

    def _plan(self, t, p, v, a, goal, yaw0, yaw1, duration, state):
        duration = max(float(duration), 0.1)
        self._c = _poly7_rest(p, v, a, goal, duration)
        self._t0, self._T, self._yaw = float(t), duration, (float(yaw0), float(yaw1))
        self.goal = np.asarray(goal, float)
        self.state = state

    def takeoff(self, t, est, height, yaw, duration):
        p, v, yaw_now = est
        self._plan(t, p, np.zeros(3), np.zeros(3), [p[0], p[1], height], yaw_now,
                   yaw_now if yaw is None else yaw, duration, "flying")

    def land(self, t, est, height, yaw, duration):
        p, v, yaw_now = est
        ref = self.reference(t) if self.state != "idle" else None
        p0, v0 = (ref[0], ref[1]) if ref is not None else (p, np.zeros(3))
        self._plan(t, p0, v0, np.zeros(3), [p0[0], p0[1], height], yaw_now,
                   yaw_now if yaw is None else yaw, duration, "landing")

    def go_to(self, t, est, goal, yaw, duration, relative):
        p, v, yaw_now = est
        ref = self.reference(t) if self.state != "idle" else None
        p0, v0, a0 = ref[:3] if ref is not None else (p, np.zeros(3), np.zeros(3))
        goal = np.asarray(goal, float) + (p0 if relative else 0.0)
        self._plan(t, p0, v0, a0, goal, yaw_now, yaw + (yaw_now if relative else 0.0), duration, "flying")

    def stop(self):
        self.state = "idle"
        self._c = None

    def reference(self, t: float):
        """(p, v, a, yaw) of the plan at time t [s], or None when idle; a finished land goes idle."""
        if self.state == "idle" or self._c is None:
            return None
        s = min(max(t - self._t0, 0.0), self._T)
        if t - self._t0 > self._T and self.state == "landing":
            self.stop()
            return None
        p, v, a = _poly_eval(self._c, s)
        y0, y1 = self._yaw
        frac = s / self._T
        yaw = y0 + (y1 - y0) * (frac ** 3 * (10 - 15 * frac + 6 * frac ** 2))
        return p, v, a, yaw

    def finished(self, t: float) -> bool:
        return self.state == "idle" or t - self._t0 >= self._T


@dataclass
class PositionController:
    """The onboard position loop: ``a = a_ref + kp (p_ref - p) + kd (v_ref - v) + ki int(z_ref - z)`` on the
    estimate, turned into collective thrust T [m/s^2] and model attitude references (phi, theta, psi_dot)
    by ``f = a + g e_z`` in the yaw frame: ``T = |f|``, ``phi = asin(-f_y / T)``, ``theta = atan2(f_x, f_z)``
    (the model's ZYX convention, theta > 0 nose down). Tilt is capped at ``max_tilt_rad``."""

    kp: float = 6.0
    kd: float = 4.5
    ki_z: float = 5.0
    k_yaw: float = 3.0
    max_tilt_rad: float = math.radians(25.0)
    integral_z: float = 0.0

    def input(self, ref, p, v, yaw, g: float, dt: float) -> np.ndarray:
        p_ref, v_ref, a_ref, yaw_ref = ref
        self.integral_z = float(np.clip(self.integral_z + (p_ref[2] - p[2]) * dt, -0.5, 0.5))
        a = a_ref + self.kp * (p_ref - p) + self.kd * (v_ref - v)
        a[2] += self.ki_z * self.integral_z
        c, s = math.cos(yaw), math.sin(yaw)
        fx, fy, fz = c * a[0] + s * a[1], -s * a[0] + c * a[1], a[2] + g
        fz = max(fz, 0.2 * g)
        T = math.sqrt(fx * fx + fy * fy + fz * fz)
        phi = math.asin(max(-1.0, min(1.0, -fy / T)))
        theta = math.atan2(fx, fz)
        lim = self.max_tilt_rad
        err = (yaw_ref - yaw + math.pi) % (2 * math.pi) - math.pi
        return np.array([T, max(-lim, min(lim, phi)), max(-lim, min(lim, theta)), self.k_yaw * err])


@dataclass
class Estimator:
    """The onboard state estimate: position, velocity and yaw (attitude tilt comes from the IMU, i.e. the
    vehicle's true tilt).

    With ``stabilizer.estimator`` = 2 (Kalman) the external pose is its position (and yaw) measurement:
    the estimate follows each extpose, velocity by a first-order filter of their differences
    (``tau_v`` [s]). Without extposes it holds ``kalman.initialX/Y/Z`` (the Kalman filter's reset state) --
    a vehicle whose ground station forgot to feed the estimator believes it is at the origin.
    ``kalman.resetEstimation`` returns it to the initial state.
    """

    initial: np.ndarray = field(default_factory=lambda: np.zeros(3))
    initial_yaw: float = 0.0
    tau_v: float = 0.05
    p: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    last_t: float | None = None
    extposes: int = 0

    def reset(self) -> None:
        self.p = np.asarray(self.initial, float).copy()
        self.v = np.zeros(3)
        self.yaw = float(self.initial_yaw)
        self.last_t = None

    def extpose(self, t: float, p, yaw: float | None) -> None:
        p = np.asarray(p, float)
        if not np.all(np.isfinite(p)):
            return
        if self.last_t is not None and t > self.last_t:
            dt = t - self.last_t
            alpha = dt / (self.tau_v + dt)
            self.v = (1 - alpha) * self.v + alpha * (p - self.p) / dt
        self.p = p.copy()
        if yaw is not None and math.isfinite(yaw):
            self.yaw = float(yaw)
        self.last_t = float(t)
        self.extposes += 1


# -------------------------------------------------------------------- battery
@dataclass
class Battery:
    """A 1S LiPo (the Crazyflie 2.1's 250 mAh cell) that sags with current and empties with charge.

    ``vbat = ocv(soc) - R I``, ``I = i_idle + i_motors * sum_k (c_k / 65535)^1.5 / 4`` [A] (motor power grows
    as thrust^1.5 for a propeller), ``ocv`` linear from ``v_full`` at soc 1 to ``v_empty`` at soc 0,
    ``d soc / dt = -I / (3600 capacity_ah)``. Defaults: hover at command ~44000 draws ~2.3 A, so a full
    cell hovers ~6.5 min (the Crazyflie's stated ~7 min) and sags ~0.3 V under hover load. These
    numbers are assumptions stated here, not a measurement; the point is that pm.vbat moves.
    """

    v_full: float = 4.2
    v_empty: float = 3.3
    capacity_ah: float = 0.25
    r_ohm: float = 0.13
    i_idle: float = 0.1
    i_motors: float = 4.0
    soc: float = 0.9
    current_a: float = 0.1

    def ocv(self) -> float:
        return self.v_empty + (self.v_full - self.v_empty) * max(self.soc, 0.0)

    def step(self, command: float, dt: float) -> None:
        self.current_a = self.i_idle + self.i_motors * max(command, 0.0) / 65535.0 * math.sqrt(
            max(command, 0.0) / 65535.0)
        self.soc = max(self.soc - self.current_a * dt / (3600.0 * self.capacity_ah), 0.0)

    @property
    def vbat(self) -> float:
        return self.ocv() - self.r_ohm * self.current_a

    @classmethod
    def at_rest_voltage(cls, v: float) -> Battery:
        """A battery whose unloaded voltage is ``v`` [V] now."""
        b = cls()
        b.soc = float(np.clip((v + b.r_ohm * b.i_idle - b.v_empty) / (b.v_full - b.v_empty), 0.0, 1.0))
        return b
