"""An emulated Crazyflie: a small fake firmware that speaks CRTP to the stock cflib.

It is registered as a cflib link driver under its own URI scheme, ``emu://<id>``, so
``cflib.crazyflie.Crazyflie.open_link("emu://1")`` runs cflib's real connection sequence and packet
code against it: the link-control sink and echo, the platform protocol version, the log and parameter
TOCs (V2), parameter reads and writes, log blocks (create, start, stop, delete, periodic data), the
memory count, attitude setpoints (port 3), the generic commander's stop and notify-stop, the
supervisor's emergency stop and external poses.

The firmware facts it reproduces (crazyflie-firmware, as gathered for this emulator):

- thrust is locked until a zero-thrust setpoint arrives;
- a motor command below 1000 is zero, above 60000 it is clamped;
- 500 ms without a setpoint: the vehicle levels and thrust is locked again (it falls); 2 s: motors stop;
- the stop setpoint and the emergency stop lock the vehicle until reboot (here: until ``reset``);
- the wire pitch is the negated cflib pitch; a positive cflib pitch is nose down (toward body +x);
- the yaw-rate sign of this emulated firmware is a constructor argument (it differs between versions).

Its vehicle is the toolkit's own model (:class:`repro.core.plant.ModelPlant`, one UAV) with a flat floor at
z = 0, stepped at the control period on the caller's clock (:meth:`EmulatedCrazyflie.advance_to`);
its poses feed the ``sim`` pose source. The motor map of the emulated vehicle is its own "true" one
(``thrust``), which a test may make differ from the robot file's assumed map.
"""

from __future__ import annotations

import math
import queue
import socket
import struct
import threading

import numpy as np

from repro.core.dynamics import QuadrotorParams
from repro.core.plant import ModelPlant
from repro.core.rotations import quaternion_from_euler_zyx
from repro.fly.setpoint import THRUST_CLAMP, THRUST_DEAD, ThrustMap

PROTOCOL_VERSION = 12
SCHEME = "emu"
WATCHDOG_LEVEL_S = 0.5
WATCHDOG_STOP_S = 2.0

# CRTP ports and channels (cflib.crtp.crtpstack.CRTPPort and the subsystems' constants)
_PARAM, _COMMANDER, _MEM, _LOG, _LOC, _GENERIC, _SUPERVISOR, _PLATFORM, _LINK = 2, 3, 4, 5, 6, 7, 9, 13, 15
_LOG_TYPES = {"float": 0x07, "uint8_t": 0x01, "uint16_t": 0x02}
_PARAM_TYPES = {"float": (0x06, "<f"), "uint8_t": (0x08, "<B")}
_LOG_FMT = {0x07: "<f", 0x01: "<B", 0x02: "<H"}

#: log TOC of the emulated firmware: (group, name, type)
LOG_VARIABLES = (("pm", "vbat", "float"), ("stabilizer", "roll", "float"), ("stabilizer", "pitch", "float"),
                 ("stabilizer", "yaw", "float"), ("stabilizer", "thrust", "float"),
                 ("ctrltarget", "roll", "float"), ("ctrltarget", "pitch", "float"),
                 ("ctrltarget", "yaw", "float"))
#: parameter TOC: (group, name, type, read-only, default)
PARAMETERS = (("emu", "mass", "float", True, 0.034), ("commander", "enHighLevel", "uint8_t", False, 0))

_WAKE = object()
_FIRMWARES: dict[str, EmulatedCrazyflie] = {}
_registry_lock = threading.Lock()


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
        The emulated vehicle's model.
    h : float
        Physics step [s] (the control period).
    x0 : array_like (9,)
        Initial model state.
    thrust : ThrustMap
        The vehicle's true motor map (c -> F); ``hover_trim`` is ignored.
    yaw_sign : float
        Model psi_dot per wire yaw rate (+1 or -1; the firmware version's convention).
    battery_v : float
        Battery voltage the firmware reports [V].
    """

    def __init__(self, uri: str, params: QuadrotorParams, h: float, x0, *, thrust: ThrustMap | None = None,
                 yaw_sign: float = -1.0, battery_v: float = 4.1):
        self.uri = uri
        self.params = params
        self.h = float(h)
        self.thrust_map = thrust or ThrustMap()
        self.yaw_sign = float(yaw_sign)
        self.battery_v = float(battery_v)
        self._plant = ModelPlant(params, h, 1, integrator="rk4", substeps=2)
        self._lock = threading.RLock()
        self.outbox: queue.Queue = queue.Queue()
        self.link_up = True
        self.reset(x0)

    # ---------------------------------------------------------------- vehicle
    def reset(self, x0, t: float = 0.0) -> None:
        with self._lock:
            self.x = self._plant.reset(np.asarray(x0, float).reshape(1, 9))[0]
            self.t = float(t)
            self.wire = (0.0, 0.0, 0.0, 0)  # roll, pitch, yawrate, thrust as received
            self.last_setpoint_t: float | None = None
            self.thrust_locked = True
            self.locked_until_reboot = False
            self.setpoints = 0
            self.extposes = 0
            self.params_values = {f"{g}.{n}": d for g, n, _, _, d in PARAMETERS}
            self._blocks: dict[int, dict] = {}

    def _input(self) -> tuple[np.ndarray, float]:
        """Model input held over the next physics step, and the motor command in force."""
        age = math.inf if self.last_setpoint_t is None else self.t - self.last_setpoint_t
        if self.locked_until_reboot or self.thrust_locked or age > WATCHDOG_LEVEL_S:
            if age > WATCHDOG_LEVEL_S and not self.locked_until_reboot:
                self.thrust_locked = True  # re-locked: a fresh zero-thrust setpoint is needed
            return np.array([0.0, 0.0, 0.0, 0.0]), 0.0
        roll, pitch, yawrate, c = self.wire
        c = 0.0 if c < THRUST_DEAD else float(min(c, THRUST_CLAMP))
        T = float(self.thrust_map.force(c)) / self.thrust_map.mass_kg if c else 0.0
        return np.array([T, math.radians(roll), -math.radians(pitch), self.yaw_sign * math.radians(yawrate)]), c

    def advance_to(self, t: float) -> None:
        """Integrate the vehicle up to time ``t`` [s] in steps of h, holding the input in force."""
        with self._lock:
            while self.t + self.h <= t + 1e-9:
                u, _ = self._input()
                on_ground = self.x[2] <= 1e-9 and u[0] <= self.params.g
                psi = self.x[8]
                x = self._plant.step(u[None, :], self.t)[0]
                if x[2] < 0.0 or on_ground:  # the floor: no penetration, no sliding, level, no turning
                    x[2] = max(x[2], 0.0)
                    x[3:8] = 0.0
                    x[8] = psi
                    self._plant.reset(x[None, :])
                self.x = x
                self.t += self.h
                self._emit_logs()

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) [m] and quaternion (w, x, y, z) of the vehicle now."""
        with self._lock:
            return self.x[:3].copy(), quaternion_from_euler_zyx(self.x[6:9])

    def _log_value(self, name: str) -> float:
        roll, pitch, yawrate, c = self.wire
        return {"pm.vbat": self.battery_v, "stabilizer.roll": math.degrees(self.x[6]),
                "stabilizer.pitch": math.degrees(self.x[7]), "stabilizer.yaw": math.degrees(self.x[8]),
                "stabilizer.thrust": float(self._input()[1]), "ctrltarget.roll": roll,
                "ctrltarget.pitch": -pitch, "ctrltarget.yaw": yawrate}[name]

    def _emit_logs(self) -> None:
        ms = int(round(self.t * 1000))
        for ident, b in self._blocks.items():
            if not b["started"] or self.t + 1e-9 < b["next"]:
                continue
            b["next"] = self.t + b["period"]
            data = bytes([ident, ms & 0xFF, (ms >> 8) & 0xFF, (ms >> 16) & 0xFF])
            for var, fetch in b["vars"]:
                data += struct.pack(_LOG_FMT[fetch], self._log_value(var))
            self.outbox.put(_packet(_LOG, 2, data))

    # ---------------------------------------------------------------- CRTP
    def handle(self, pk) -> None:
        """Process one packet from cflib; answers go to :attr:`outbox`."""
        with self._lock:
            if not self.link_up:
                return
            port, ch, d = pk.port, pk.channel, bytes(pk.data)
            reply = {_LINK: self._linkctrl, _PLATFORM: self._platform, _LOG: self._logging, _PARAM: self._param,
                     _MEM: self._mem, _COMMANDER: self._commander, _GENERIC: self._generic,
                     _SUPERVISOR: self._supervisor, _LOC: self._localization}.get(port, lambda ch, d: None)(ch, d)
            if reply is not None:
                self.outbox.put(_packet(port, reply[0], reply[1]))

    def _linkctrl(self, ch, d):
        if ch == 0:
            return 0, d  # echo
        if ch == 1:
            return 1, b"Bitcraze Crazyflie" + bytes(12)
        return None

    def _platform(self, ch, d):
        if ch == 1 and d[:1] == b"\x00":
            return 1, bytes([0, PROTOCOL_VERSION])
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
        if ch == 2 and not ro:  # write: store, echo
            self.params_values[f"{g}.{n}"] = struct.unpack(fmt, d[2:])[0]
        if ch in (1, 2):
            value = struct.pack(fmt, self.params_values[f"{g}.{n}"])
            return ch, d[:2] + (b"\0" if ch == 1 else b"") + value  # read replies carry a status byte
        return None

    def _mem(self, ch, d):
        if ch == 0 and d[:1] == b"\x01":
            return 0, bytes([1, 0])  # no memories
        return None

    def _commander(self, ch, d):
        roll, pitch, yawrate, thrust = struct.unpack("<fffH", d[:14])
        self.wire = (roll, pitch, yawrate, thrust)
        self.last_setpoint_t = self.t
        self.setpoints += 1
        if thrust == 0 and not self.locked_until_reboot:
            self.thrust_locked = False  # a zero-thrust setpoint unlocks
        return None

    def _generic(self, ch, d):
        if ch == 0 and d[:1] == b"\x00":  # TYPE_STOP: motors off, locked until reboot
            self.locked_until_reboot = True
        elif ch == 1 and d[:1] == b"\x00":  # notify setpoint stop: the setpoint lapses (watchdog takes over)
            self.last_setpoint_t = -math.inf
        return None

    def _supervisor(self, ch, d):
        if d[:1] == b"\x03":  # emergency stop
            self.locked_until_reboot = True
        return None

    def _localization(self, ch, d):
        self.extposes += 1
        return None

    def drop_link(self) -> None:
        """Emulate a lost radio link: nothing goes through any more (the driver reports the error)."""
        with self._lock:
            self.link_up = False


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

        def send_packet(self, pk):
            self.fw.handle(pk)

        def receive_packet(self, wait=0):
            if not self.fw.link_up:
                if not self._reported and self._error_cb is not None:
                    self._reported = True
                    self._error_cb(f"{self.uri}: emulated link lost")
                return None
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
