"""An emulated Crazyflie: a fake firmware that speaks CRTP to the stock cflib, and follows the real one.

It is registered as a cflib link driver under its own URI scheme, ``emu://<id>``, so
``cflib.crazyflie.Crazyflie.open_link("emu://1")`` runs cflib's real connection sequence and packet
code against it: the link-control sink and echo (cflib's ping), link quality through the driver's
statistics callback, the platform protocol and firmware versions, the log and parameter TOCs (V2),
parameter reads and writes, log blocks, the memory count, attitude setpoints (port 3), the generic
commander's stop and notify-stop, the high-level commander (port 8: takeoff, land, go_to, stop), the
supervisor (emergency stop, its watchdog, the state bitfield) and the localization service (extpos,
extpose, the legacy emergency stop and watchdog).

What it does with them is :mod:`repro.fly.firmware`, written from the firmware's sources and citing
them: packets are stamped on **arrival** on the flight clock (``commanderSetSetpoint``), the thrust lock
and the 0.5 s level-out / 2 s motors-off watchdog of ``supervisor.c``, the logging signs of
``stabilizer.c`` (``ctrltarget.*``, ``stabilizer.*``: pitch positive nose up), the high-level planner
flying closed loop on the onboard estimator (Kalman, fed only by external poses,
``kalman.resetEstimation``), a battery that sags with thrust and time.

The vehicle is either the toolkit's model (``vehicle="model"``: :class:`repro.core.plant.ModelPlant`)
or RotorPy's Crazyflie (``vehicle="rotorpy"``: :class:`repro.sim.rotorpy_plant.RotorPyPlant`, a vehicle
this toolkit did not write), stepped at ``dt`` (0.01 s) with a flat floor at z = 0. The motor map of
the vehicle is its own "true" one (``thrust``), which a test may make differ from the robot file's.

Faults a test can inject: ``signs`` (a firmware that decodes an axis with the other sign),
``response`` (a vehicle that turns the other way from what its firmware logs: an axis only a measured
response can catch), ``drop_link()``, ``link_quality``, the battery.
"""

from __future__ import annotations

import math
import queue
import socket
import struct
import threading
import time

import numpy as np

from repro.core.dynamics import QuadrotorParams
from repro.core.rotations import euler_zyx_from_quaternion, quaternion_from_euler_zyx
from repro.errors import ReproError
from repro.fly import firmware as fwm
from repro.fly.setpoint import ThrustMap

PROTOCOL_VERSION = 12
#: what the platform service answers to a firmware-version request (VERSION_GET_FIRMWARE)
FIRMWARE_VERSION = "2025.02"
SCHEME = "emu"
#: kept for callers of the first emulator; the values are the firmware's (repro.fly.firmware)
WATCHDOG_LEVEL_S = fwm.WDT_STABILIZE_S
WATCHDOG_STOP_S = fwm.WDT_SHUTDOWN_S
#: physics step of the emulated vehicle [s] (RotorPy's native step)
PHYSICS_DT = 0.01
#: an emulated vehicle further behind the wall clock than this [s] cannot keep real time: EmulationTooSlow
MAX_LAG_S = 0.5

# CRTP ports and channels (cflib.crtp.crtpstack.CRTPPort and the subsystems' constants)
_PARAM, _COMMANDER, _MEM, _LOG, _LOC, _GENERIC, _HL, _SUPERVISOR, _PLATFORM, _LINK = 2, 3, 4, 5, 6, 7, 8, 9, 13, 15
_LOG_TYPES = {"float": 0x07, "uint8_t": 0x01, "uint16_t": 0x02}
_PARAM_TYPES = {"float": (0x06, "<f"), "uint8_t": (0x08, "<B"), "uint32_t": (0x0A, "<L")}
_LOG_FMT = {0x07: "<f", 0x01: "<B", 0x02: "<H", 0x03: "<L", 0x04: "<b", 0x05: "<h", 0x06: "<i"}

#: log TOC of the emulated firmware: (group, name, type) -- names as in the firmware's LOG_ADD
LOG_VARIABLES = (("pm", "vbat", "float"), ("stabilizer", "roll", "float"), ("stabilizer", "pitch", "float"),
                 ("stabilizer", "yaw", "float"), ("stabilizer", "thrust", "float"),
                 ("ctrltarget", "roll", "float"), ("ctrltarget", "pitch", "float"),
                 ("ctrltarget", "yaw", "float"), ("stateEstimate", "x", "float"), ("stateEstimate", "y", "float"),
                 ("stateEstimate", "z", "float"), ("stateEstimate", "vx", "float"),
                 ("stateEstimate", "vy", "float"), ("stateEstimate", "vz", "float"),
                 ("stateEstimate", "yaw", "float"), ("supervisor", "info", "uint16_t"), ("pm", "state", "uint8_t"))
#: parameter TOC: (group, name, type, read-only, default) -- names as in the firmware's PARAM_ADD
PARAMETERS = (("emu", "mass", "float", True, 0.034), ("commander", "enHighLevel", "uint8_t", False, 0),
              ("stabilizer", "estimator", "uint8_t", False, 0), ("stabilizer", "controller", "uint8_t", False, 0),
              ("stabilizer", "stop", "uint8_t", False, 0), ("kalman", "resetEstimation", "uint8_t", False, 0),
              ("kalman", "initialX", "float", False, 0.0), ("kalman", "initialY", "float", False, 0.0),
              ("kalman", "initialZ", "float", False, 0.0), ("kalman", "initialYaw", "float", False, 0.0),
              ("locSrv", "extPosStdDev", "float", False, 0.01), ("locSrv", "extQuatStdDev", "float", False, 4.5e-3),
              ("firmware", "revision0", "uint32_t", True, 0x2025_0200), ("firmware", "modified", "uint8_t", True, 0))
#: stabilizer.estimator value of the Kalman filter (estimator.h: StateEstimatorTypeKalman)
ESTIMATOR_KALMAN = 2

_WAKE = object()
_FIRMWARES: dict[str, EmulatedCrazyflie] = {}
_registry_lock = threading.Lock()


class EmulationTooSlow(ReproError, RuntimeError):
    """An emulated vehicle's physics runs slower than the wall clock it must keep up with."""


def _packet(port: int, channel: int, data: bytes):
    from cflib.crtp.crtpstack import CRTPPacket

    pk = CRTPPacket()
    pk.set_header(port, channel)
    pk.data = bytes(data)
    return pk


def _toc_entry(ident: int, type_byte: int, group: str, name: str) -> bytes:
    return bytes([2, ident & 0xFF, ident >> 8, type_byte]) + group.encode() + b"\0" + name.encode() + b"\0"


class EmulatedCrazyflie:
    """One fake firmware and its vehicle.

    Parameters
    ----------
    uri : str
        ``emu://<id>``; the driver finds the firmware by it.
    params : QuadrotorParams
        The emulated vehicle's model (``vehicle="model"``) and gravity.
    h : float
        The flight's control period [s] (kept for callers; the physics runs at ``dt``).
    x0 : array_like (9,)
        Initial model state.
    thrust : ThrustMap
        The vehicle's true motor map (c -> F); ``hover_trim`` is ignored.
    yaw_sign : float
        The firmware's decode of the wire yaw rate (``attitudeRate.yaw = yaw_sign * wire``; stock -1).
    battery_v : float
        Unloaded battery voltage at boot [V].
    signs : FirmwareSigns, optional
        The whole decode (overrides ``yaw_sign``); stock :data:`repro.fly.firmware.STOCK`.
    response : (3,) of +-1
        Injected fault: the vehicle's roll, pitch, yaw response to attitude-mode setpoints, relative to
        what the firmware decoded and logs (stock (1, 1, 1)).
    clock : object with ``now()``, optional
        The flight clock that stamps packets on arrival (None: the firmware's own time ``t``).
    vehicle : {"model", "rotorpy"}
    dt : float
        Physics step [s].
    generation : {"supervisor", "commander"}
        Where the setpoint watchdog lives (:class:`repro.fly.firmware.Commander`): the current
        supervisor state machine (default) or the earlier commander.c.
    """

    def __init__(self, uri: str, params: QuadrotorParams, h: float, x0, *, thrust: ThrustMap | None = None,
                 yaw_sign: float = -1.0, battery_v: float = 4.1, signs: fwm.FirmwareSigns | None = None,
                 response=(1.0, 1.0, 1.0), clock=None, vehicle: str = "model", dt: float = PHYSICS_DT,
                 generation: str = "supervisor"):
        self.uri = uri
        self.params = params
        self.h = float(h)
        self.dt = float(dt)
        self.thrust_map = thrust or ThrustMap()
        self.onboard_map = ThrustMap()  # what the firmware's own controller assumes (nominal motors)
        self.signs = signs or fwm.FirmwareSigns(yaw=float(yaw_sign))
        self.yaw_sign = self.signs.yaw
        self.response = tuple(float(r) for r in response)
        self.clock = clock
        self.vehicle = vehicle
        self.generation = generation
        self.battery = fwm.Battery.at_rest_voltage(battery_v)
        self.link_quality = 100.0
        self.firmware_version = FIRMWARE_VERSION
        if vehicle == "model":
            from repro.core.plant import ModelPlant

            self._plant = ModelPlant(params, self.dt, 1, integrator="rk4", substeps=1)
        elif vehicle == "rotorpy":
            from repro.sim.rotorpy_plant import RotorPyPlant

            self._plant = RotorPyPlant(self.dt, 1, dt=self.dt)
        else:
            raise ValueError(f"vehicle: expected 'model' or 'rotorpy', got {vehicle!r}")
        self._lock = threading.RLock()
        self.lag_s = 0.0
        self.too_slow: str | None = None
        self.errors: list[str] = []  # packets the emulated firmware could not process (a malformed packet)
        self.outbox: queue.Queue = queue.Queue()
        self.link_up = True
        self._runner: threading.Thread | None = None
        self._stop_runner = threading.Event()
        self.reset(x0)

    # ---------------------------------------------------------------- vehicle
    def reset(self, x0, t: float | None = None) -> None:
        """Reboot: the vehicle at ``x0``, every firmware state as after power-on."""
        with self._lock:
            self.x = self._plant.reset(np.asarray(x0, float).reshape(1, 9))[0]
            self.t = float(t) if t is not None else (float(self.clock.now()) if self.clock is not None else 0.0)
            self.commander = fwm.Commander(self.signs, self.generation)
            self.planner = fwm.Planner()
            self.controller = fwm.PositionController()
            self.estimator = fwm.Estimator()
            self.estimator.reset()
            self.setpoints = 0
            self.extposes = 0
            self.hl_commands: list[str] = []
            self.params_values = {f"{g}.{n}": d for g, n, _, _, d in PARAMETERS}
            self._blocks: dict[int, dict] = {}
            self._motor = 0.0
            self._target = fwm.Target()
            self._last_thrust_t = -math.inf

    @property
    def wire(self):
        """The latest attitude packet as received: (roll, pitch, yawrate, thrust) on the wire."""
        return self.commander.wire

    @property
    def thrust_locked(self) -> bool:
        """True when a non-zero-thrust attitude packet would not spin the motors (locked, or the
        watchdog has dropped the priority so the next packet locks)."""
        c = self.commander
        return c.locked_until_reboot or c.thrust_locked or c.priority == fwm.PRIORITY_DISABLE

    @property
    def locked_until_reboot(self) -> bool:
        return self.commander.locked_until_reboot

    @property
    def battery_v(self) -> float:
        return self.battery.vbat

    @battery_v.setter
    def battery_v(self, v: float) -> None:
        self.battery = fwm.Battery.at_rest_voltage(v)

    def _now(self) -> float:
        return float(self.clock.now()) if self.clock is not None else self.t

    def _input(self) -> tuple[np.ndarray, float]:
        """Model input held over the next physics step, and the motor command in force."""
        was_landing = self.planner.state == "landing"
        hl_ref = self.planner.reference(self.t)
        if hl_ref is None and was_landing:  # the land is over: the vehicle is landed, motors off, not flying
            self.commander.stamp = None
            self._last_thrust_t = -math.inf
        hl = None if hl_ref is None else fwm.Target(source="hl", hl=hl_ref)
        flying = self.t - self._last_thrust_t < 2.0  # supervisor.c: IS_FLYING_HYSTERESIS_THRESHOLD
        target = self.commander.target(self.t, hl, flying)
        self._target = target
        g = self.params.g
        if target.source == "none":
            return np.zeros(4), 0.0
        if target.source == "hl":
            u = self.controller.input(target.hl, self.estimator.p, self.estimator.v, self.estimator.yaw, g, self.dt)
            c = float(np.clip(self.onboard_map.command(u[0], g), 0.0, fwm.MAX_THRUST))
            u[0] = float(self.thrust_map.force(c)) / self.thrust_map.mass_kg
            return u, c
        c = float(target.thrust)
        T = float(self.thrust_map.force(c)) / self.thrust_map.mass_kg if c else 0.0
        r_roll, r_pitch, r_yaw = self.response
        # firmware conventions -> model: roll as is, legacy pitch (nose up) negated, yaw rate counter-clockwise
        return np.array([T, r_roll * math.radians(target.roll_deg), -r_pitch * math.radians(target.pitch_deg),
                         r_yaw * math.radians(target.yawrate_dps)]), c

    def advance_to(self, t: float, raise_lag: bool = True) -> None:
        """Run the firmware and integrate the vehicle up to time ``t`` [s] in steps of ``dt``.

        On a wall clock the integration itself takes time: :attr:`lag_s` records how far the vehicle's
        time was behind the clock when it caught up (a vehicle slower than real time never catches up,
        and a rehearsal on it is not in real time). Past :data:`MAX_LAG_S` it raises
        :class:`EmulationTooSlow` (``raise_lag``; never on the packet path, where cflib holds its send lock)."""
        with self._lock:
            t_call = float(self.clock.now()) if self.clock is not None else None
            n = 0
            while self.t + self.dt <= t + 1e-9:
                self._physics_step()
                n += 1
                # the flight clock moving on while we integrate (a wall clock; a virtual one stands still)
                if t_call is not None and n % 10 == 0 and float(self.clock.now()) - t_call > MAX_LAG_S:
                    self._too_slow(float(self.clock.now()) - t_call, raise_lag)
                    return
            if t_call is not None:
                lag = float(self.clock.now()) - self.t
                self.lag_s = max(self.lag_s, lag)
                if lag > MAX_LAG_S:
                    self._too_slow(lag, raise_lag)

    def _too_slow(self, lag: float, raise_lag: bool) -> None:
        """Catching up takes longer than the time it covers (it would never end): say so, once the caller can hear."""
        self.lag_s = max(self.lag_s, lag)
        self.too_slow = (f"{self.uri}: the emulated vehicle ({self.vehicle}) fell {lag:.2f} s behind the wall clock; "
                         f"expected at most {MAX_LAG_S:g} s: its physics is slower than real time on this machine "
                         "(use --fast, fewer vehicles or --sim-vehicle model)")
        if raise_lag:
            raise EmulationTooSlow(self.too_slow)

    def _physics_step(self) -> None:
        u, c = self._input()
        self._motor = c
        if c > fwm.MIN_THRUST:
            self._last_thrust_t = self.t
        self.battery.step(c, self.dt)
        on_ground = self.x[2] <= 1e-9 and u[0] <= self.params.g
        psi = self.x[8]
        x = self._plant.step(u[None, :], self.t)[0]
        if x[2] < 0.0 or on_ground:  # the floor: no penetration, no sliding, level, no turning
            x[2] = max(x[2], 0.0)
            x[3:8] = 0.0
            x[8] = psi
            self._plant.reset(x[None, :])
        self.x = x
        self.t += self.dt
        self._emit_logs()

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) [m] and quaternion (w, x, y, z) of the vehicle now."""
        with self._lock:
            return self.x[:3].copy(), quaternion_from_euler_zyx(self.x[6:9])

    def start(self, clock=None, period_s: float = 0.005) -> None:
        """Run the firmware on its own thread against ``clock`` (the wall clock), as a real vehicle runs
        whether or not the ground station is looking; :meth:`stop` ends it."""
        if clock is not None:
            self.clock = clock
        if self._runner is not None or self.clock is None:
            return
        self._stop_runner.clear()

        def run():
            while not self._stop_runner.wait(period_s):
                self.advance_to(self.clock.now())

        self._runner = threading.Thread(target=run, daemon=True, name=f"emu-fw-{self.uri}")
        self._runner.start()

    def stop(self) -> None:
        if self._runner is not None:
            self._stop_runner.set()
            self._runner.join(timeout=1.0)
            self._runner = None

    # ---------------------------------------------------------------- logging
    def supervisor_info(self) -> int:
        """``supervisor.info`` bits (supervisor.c updateLogData): 2 auto-arm, 3 can fly, 4 is flying,
        6 locked, 8 high-level active, 9 trajectory finished, 10 high-level disabled."""
        flying = self.t - self._last_thrust_t < 2.0  # IS_FLYING_HYSTERESIS_THRESHOLD
        bits = 1 << 2
        if not self.commander.locked_until_reboot:
            bits |= 1 << 3 | 1 << 1
        if flying:
            bits |= 1 << 4
        if self.commander.locked_until_reboot:
            bits |= 1 << 6
        if self.planner.state != "idle":
            bits |= 1 << 8
        if self.planner.finished(self.t):
            bits |= 1 << 9
        if self.planner.state == "idle":
            bits |= 1 << 10
        return bits

    def _log_value(self, name: str) -> float:
        tg = self._target
        e = self.estimator
        phi, theta, psi = self.x[6:9]
        if name.startswith("stateEstimate."):
            key = name.split(".")[1]
            if key == "yaw":
                return math.degrees(e.yaw)
            return float({"x": e.p[0], "y": e.p[1], "z": e.p[2], "vx": e.v[0], "vy": e.v[1], "vz": e.v[2]}[key])
        return {"pm.vbat": self.battery.vbat, "pm.state": 0 if self.battery.vbat > 3.2 else 3,
                # stabilizer.c: LOG_ADD(stabilizer, roll/pitch/yaw, &state.attitude.*): legacy pitch, nose up +
                "stabilizer.roll": math.degrees(phi), "stabilizer.pitch": -math.degrees(theta),
                "stabilizer.yaw": math.degrees(psi), "stabilizer.thrust": float(self._motor),
                # stabilizer.c: ctrltarget roll/pitch = setpoint.attitude, yaw = setpoint.attitudeRate.yaw
                "ctrltarget.roll": tg.roll_deg, "ctrltarget.pitch": tg.pitch_deg, "ctrltarget.yaw": tg.yawrate_dps,
                "supervisor.info": self.supervisor_info()}[name]

    def _emit_logs(self) -> None:
        ms = int(round(self.t * 1000))
        for ident, b in self._blocks.items():
            if not b["started"] or self.t + 1e-9 < b["next"]:
                continue
            b["next"] = self.t + b["period"]
            data = bytes([ident, ms & 0xFF, (ms >> 8) & 0xFF, (ms >> 16) & 0xFF])
            for var, fetch in b["vars"]:
                value = self._log_value(var)
                fmt = _LOG_FMT[fetch]
                data += struct.pack(fmt, value if fmt == "<f" else int(value))
            self.outbox.put(_packet(_LOG, 2, data))

    # ---------------------------------------------------------------- CRTP
    def handle(self, pk) -> None:
        """Process one packet from cflib, stamped on arrival; answers go to :attr:`outbox`."""
        with self._lock:
            if not self.link_up:
                return
            now = self._now()
            if now > self.t:
                self.advance_to(now, raise_lag=False)  # the firmware has run until the packet arrived
            self._arrival = max(now, self.t)
            port, ch, d = pk.port, pk.channel, bytes(pk.data)
            try:
                self._dispatch(port, ch, d)
            except Exception as exc:  # cflib holds its send lock around us: an exception here would deadlock it
                self.errors.append(f"port {port} channel {ch}: {type(exc).__name__}: {exc}")

    def _dispatch(self, port: int, ch: int, d: bytes) -> None:
        reply = {_LINK: self._linkctrl, _PLATFORM: self._platform, _LOG: self._logging, _PARAM: self._param,
                 _MEM: self._mem, _COMMANDER: self._commander, _GENERIC: self._generic, _HL: self._highlevel,
                 _SUPERVISOR: self._supervisor, _LOC: self._localization}.get(port, lambda ch, d: None)(ch, d)
        if reply is not None:
            self.outbox.put(_packet(port, reply[0], reply[1]))

    def _linkctrl(self, ch, d):
        if ch == 0:
            return 0, d  # echo (cflib's ping measures latency with it)
        if ch == 1:
            return 1, b"Bitcraze Crazyflie" + bytes(12)
        return None

    def _platform(self, ch, d):
        if ch == 1 and d[:1] == b"\x00":
            return 1, bytes([0, PROTOCOL_VERSION])
        if ch == 1 and d[:1] == b"\x01":  # VERSION_GET_FIRMWARE: the version tag
            return 1, b"\x01" + self.firmware_version.encode()[:29]
        return None

    @staticmethod
    def _toc(ch, d, entries):
        if ch != 0:
            return None
        if d[0] == 3:  # CMD_TOC_INFO_V2: count, crc (crc 0: never cached)
            return 0, struct.pack("<BHIBB", 3, len(entries), 0, 16, 16)
        if d[0] == 2:  # CMD_TOC_ITEM_V2
            ident = d[1] | (d[2] << 8)
            if ident < len(entries):
                return 0, _toc_entry(ident, *entries[ident])
        return None

    def _logging(self, ch, d):
        if ch == 0:
            return self._toc(ch, d, [(_LOG_TYPES[t], g, n) for g, n, t in LOG_VARIABLES])
        if ch != 1:
            return None
        cmd = d[0]
        if cmd == 5:  # reset
            self._blocks.clear()
            return 1, bytes([5, 0, 0])
        ident = d[1]
        if cmd == 6:  # create block V2: (storage|fetch, id_lo, id_hi) per variable
            vs = []
            for k in range(2, len(d), 3):
                var = LOG_VARIABLES[d[k + 1] | (d[k + 2] << 8)]
                vs.append((f"{var[0]}.{var[1]}", d[k] & 0x0F))
            self._blocks[ident] = {"vars": vs, "started": False, "period": 0.1, "next": 0.0}
            return 1, bytes([6, ident, 0])
        if cmd == 3 and ident in self._blocks:  # start, period in 10 ms units
            b = self._blocks[ident]
            b.update(started=True, period=max(d[2], 1) * 0.01, next=self.t)
            return 1, bytes([3, ident, 0])
        if cmd in (4, 2):  # stop, delete
            if cmd == 2:
                self._blocks.pop(ident, None)
            elif ident in self._blocks:
                self._blocks[ident]["started"] = False
            return 1, bytes([cmd, ident, 0])
        return 1, bytes([cmd, ident, 2])  # ENOENT

    def _param(self, ch, d):
        entries = [(_PARAM_TYPES[t][0] | (0x40 if ro else 0), g, n) for g, n, t, ro, _ in PARAMETERS]
        if ch == 0:
            return self._toc(ch, d, entries)
        ident = d[0] | (d[1] << 8)
        if ident >= len(PARAMETERS):
            return None
        g, n, t, ro, _ = PARAMETERS[ident]
        fmt = _PARAM_TYPES[t][1]
        if ch == 2 and not ro:  # write: store, act, echo
            self.params_values[f"{g}.{n}"] = struct.unpack(fmt, d[2:])[0]
            self._param_written(f"{g}.{n}")
        if ch in (1, 2):
            value = struct.pack(fmt, self.params_values[f"{g}.{n}"])
            return ch, d[:2] + (b"\0" if ch == 1 else b"") + value  # read replies carry a status byte
        return None

    def _param_written(self, name: str) -> None:
        pv = self.params_values
        if name == "kalman.resetEstimation" and pv[name]:
            # estimator_kalman.c: resetEstimation -> kalmanCoreInit at initialX/Y/Z/Yaw; the flag is cleared
            e = self.estimator
            e.initial = np.array([pv["kalman.initialX"], pv["kalman.initialY"], pv["kalman.initialZ"]], float)
            e.initial_yaw = float(pv["kalman.initialYaw"])
            e.reset()
            pv[name] = 0
        elif name == "stabilizer.stop" and pv[name]:
            self.commander.stop("stabilizer.stop parameter")

    def _mem(self, ch, d):
        if ch == 0 and d[:1] == b"\x01":
            return 0, bytes([1, 0])  # no memories
        return None

    def _commander(self, ch, d):
        roll, pitch, yawrate, thrust = struct.unpack("<fffH", d[:14])
        self.commander.rpyt(self._arrival, roll, pitch, yawrate, thrust)
        self.planner.stop()  # commanderSetSetpoint: a higher-priority setpoint stops the high-level commander
        self.setpoints += 1
        return None

    def _generic(self, ch, d):
        if ch == 0 and d[:1] == b"\x00":  # TYPE_STOP: motors off, locked until reboot
            self.commander.stop("stop setpoint")
        elif ch == 1 and d[:1] == b"\x00":  # META notify setpoint stop (remain_valid_milliseconds)
            remain = struct.unpack("<I", d[1:5])[0] if len(d) >= 5 else 0
            self.commander.notify_stop(self._arrival, remain)
        return None

    def _highlevel(self, ch, d):
        """crtp_commander_high_level.c: the planner plans from the current estimate."""
        cmd = d[0]
        t = self._arrival
        est = (self.estimator.p.copy(), self.estimator.v.copy(), self.estimator.yaw)
        if cmd == 7 or cmd == 8:  # TAKEOFF_2 / LAND_2: <BBff?f group, height, yaw, use current yaw, duration
            _, _, height, yaw, use_current, duration = struct.unpack("<BBff?f", d[:16])
            yaw = None if use_current else yaw
            if cmd == 7:
                self.planner.takeoff(t, est, height, yaw, duration)
                self.controller.integral_z = 0.0
            else:
                self.planner.land(t, est, height, yaw, duration)
            self.hl_commands.append("takeoff" if cmd == 7 else "land")
        elif cmd in (4, 12):  # GO_TO (<BBBfffff) / GO_TO_2 (<BBBBfffff): group, relative, [linear], x, y, z, yaw, T
            if cmd == 4:
                _, _, relative, x, y, z, yaw, duration = struct.unpack("<BBBfffff", d[:23])
            else:
                _, _, relative, _linear, x, y, z, yaw, duration = struct.unpack("<BBBBfffff", d[:24])
            self.planner.go_to(t, est, [x, y, z], yaw, duration, bool(relative))
            self.hl_commands.append("go_to")
        elif cmd == 3:  # STOP: the trajectory ends, motors off
            if self.commander.priority <= fwm.PRIORITY_HIGHLEVEL:
                self.commander.stamp = None  # the high-level setpoint was the one in force: nothing left
            self.planner.stop()
            self.hl_commands.append("stop")
        return None

    def _supervisor(self, ch, d):
        if ch == 0 and d[:1] == b"\x0c":  # CMD_GET_STATE_BITFIELD
            return 0, bytes([0x8C]) + struct.pack("<H", self.supervisor_info())
        if ch == 1 and d[:1] == b"\x01":  # CMD_ARM_SYSTEM: auto-armed firmware, success and armed
            return 1, bytes([0x81, 1, 0 if self.commander.locked_until_reboot else 1])
        if d[:1] == b"\x03":  # emergency stop
            self.commander.stop("emergency stop")
        elif d[:1] == b"\x04":  # emergency-stop watchdog: must be renewed within 1 s once sent
            self.commander.estop_watchdog(self._arrival)
        return None

    def _localization(self, ch, d):
        if ch == 0 and len(d) >= 12:  # POSITION_CH: extpos <fff
            self._extpose(np.array(struct.unpack("<fff", d[:12])), None)
        elif ch == 1 and d[:1] == b"\x08" and len(d) >= 29:  # EXT_POSE <Bfffffff: x, y, z, qx, qy, qz, qw
            x, y, z, qx, qy, qz, qw = struct.unpack("<fffffff", d[1:29])
            self._extpose(np.array([x, y, z]), np.array([qw, qx, qy, qz]))
        elif ch == 1 and d[:1] == b"\x03":  # legacy emergency stop
            self.commander.stop("emergency stop")
        elif ch == 1 and d[:1] == b"\x04":  # legacy emergency-stop watchdog
            self.commander.estop_watchdog(self._arrival)
        return None

    def _extpose(self, p: np.ndarray, q: np.ndarray | None) -> None:
        self.extposes += 1
        if self.params_values["stabilizer.estimator"] != ESTIMATOR_KALMAN:
            return  # only the Kalman filter takes external poses (the complementary filter has no position)
        yaw = None if q is None else float(euler_zyx_from_quaternion(q / np.linalg.norm(q))[2])
        self.estimator.extpose(self._arrival, p, yaw)

    def drop_link(self) -> None:
        """Emulate a lost radio link: nothing goes through any more (the driver reports the error)."""
        with self._lock:
            self.link_up = False


def physics_cost(params: QuadrotorParams, vehicle: str = "model", steps: int = 30) -> float:
    """Wall time [s] one physics step of one emulated vehicle takes on this machine (median of ``steps``
    after a warm-up): with n vehicles, a wall-clock rehearsal needs ``n * physics_cost(...) < PHYSICS_DT``."""
    fw = EmulatedCrazyflie("emu://cost", params, PHYSICS_DT, np.r_[0.0, 0.0, 1.0, np.zeros(6)], vehicle=vehicle)
    fw.commander.rpyt(0.0, 0.0, 0.0, 0.0, 0)
    fw.commander.rpyt(0.0, 0.0, 0.0, 0.0, 40000)
    times = []
    for k in range(steps + 5):
        t0 = time.perf_counter()
        fw._physics_step()
        if k >= 5:
            times.append(time.perf_counter() - t0)
    return float(np.median(times))


class UdpFirmwareServer:
    """Serves one :class:`EmulatedCrazyflie` to cflib's own UDP driver on 127.0.0.1 (loopback only).

    A datagram is one CRTP packet, header byte then payload, both ways (cflib's ``UdpDriver``); the
    vehicle's URI is :attr:`uri`, ``udp://127.0.0.1:<port>`` with a free port chosen by the OS.
    """

    def __init__(self, fw: EmulatedCrazyflie, port: int = 0):
        self.fw = fw
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", port))
        self._sock.settimeout(0.05)
        self.port = self._sock.getsockname()[1]
        self.uri = f"udp://127.0.0.1:{self.port}"
        self._peer = None
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=f, daemon=True, name=f"emu-udp-{self.port}")
                         for f in (self._receive, self._send)]
        for t in self._threads:
            t.start()

    def _receive(self) -> None:
        from cflib.crtp.crtpstack import CRTPPacket

        while not self._stop.is_set():
            try:
                data, self._peer = self._sock.recvfrom(64)
            except (TimeoutError, OSError):
                continue
            if data:
                self.fw.handle(CRTPPacket(data[0], data[1:]))

    def _send(self) -> None:
        while not self._stop.is_set():
            try:
                pk = self.fw.outbox.get(timeout=0.05)
            except queue.Empty:
                continue
            if pk is not _WAKE and self._peer is not None:
                try:
                    self._sock.sendto(bytes([pk.header]) + bytes(pk.data), self._peer)
                except OSError:
                    pass  # the client went away; cflib sees silence, as with a real vehicle

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=1.0)
        self._sock.close()


def register(fw: EmulatedCrazyflie) -> None:
    """Make ``fw`` reachable by cflib at ``fw.uri`` (and install the ``emu://`` driver once)."""
    install_driver()
    with _registry_lock:
        _FIRMWARES[fw.uri] = fw


def unregister(fw: EmulatedCrazyflie) -> None:
    with _registry_lock:
        if _FIRMWARES.get(fw.uri) is fw:
            del _FIRMWARES[fw.uri]


def install_driver() -> None:
    """Register :class:`EmuDriver` in cflib's driver list (idempotent; other drivers stay)."""
    import cflib.crtp

    if not any(getattr(c, "__name__", "") == "EmuDriver" for c in cflib.crtp.CLASSES):
        cflib.crtp.CLASSES.insert(0, _driver_class())


def _driver_class():
    from cflib.crtp.crtpdriver import CRTPDriver
    from cflib.crtp.exceptions import WrongUriType

    class EmuDriver(CRTPDriver):
        """cflib link driver for ``emu://<id>``: packets go to the registered :class:`EmulatedCrazyflie`."""

        def connect(self, uri, radio_link_statistics_callback, link_error_callback):
            if not uri.startswith(f"{SCHEME}://"):
                raise WrongUriType("not an emulated Crazyflie")
            with _registry_lock:
                fw = _FIRMWARES.get(uri)
            if fw is None:
                raise WrongUriType(f"no emulated Crazyflie at {uri}")
            self.fw, self.uri, self._error_cb, self._reported = fw, uri, link_error_callback, False
            self._stats_cb, self._stats_t = radio_link_statistics_callback, 0.0

        def send_packet(self, pk):
            self.fw.handle(pk)

        def receive_packet(self, wait=0):
            if not self.fw.link_up:
                if not self._reported and self._error_cb is not None:
                    self._reported = True
                    self._error_cb(f"{self.uri}: emulated link lost")
                return None
            now = time.monotonic()
            if self._stats_cb is not None and now - self._stats_t > 0.1:  # as the radio driver: ~10 Hz
                self._stats_t = now
                self._stats_cb({"link_quality": float(self.fw.link_quality)})
            try:
                pk = self.fw.outbox.get(timeout=None if wait < 0 else wait) if wait else self.fw.outbox.get_nowait()
            except queue.Empty:
                return None
            return None if pk is _WAKE else pk

        def get_status(self):
            return "emulated"

        def get_name(self):
            return "emulated Crazyflie"

        def scan_interface(self, address=None):
            with _registry_lock:
                return [[uri, ""] for uri in _FIRMWARES]

        def close(self):
            self.fw.outbox.put(_WAKE)  # cflib's receiving thread waits in receive_packet: let it see the close

    return EmuDriver
