"""A thin layer over cflib for the swarm: connect every vehicle, send setpoints, watch the links, stop.

The only module that calls cflib's Crazyflie API (the emulator's driver is cflib's other user). It
holds one ``cflib.crazyflie.Crazyflie`` per robot and:

- connects them all with a deadline (``fully_connected``: TOCs and parameters downloaded);
- logs ``pm.vbat`` (battery) and, for the sign check, ``stabilizer.*`` and ``ctrltarget.*``;
- watches ``connection_lost`` (after a link loss cflib's ``send_setpoint`` silently does nothing);
- sends the attitude setpoint, the zero-thrust unlock, ``send_notify_setpoint_stop`` (the correct
  end of a stream of low-level setpoints: ``send_stop_setpoint`` alone locks the vehicle until reboot,
  and the high-level commander only takes over after it), the supervisor's emergency stop and its
  watchdog, the arming request and external poses (``send_extpose(x, y, z, qx, qy, qz, qw)``, w last);
- drives the on-board high-level commander (``takeoff``, ``go_to``, ``land``, ``stop``) and sets
  parameters (``param.set_value``: estimator, Kalman reset);
- reports each link's quality [%] (``link_statistics.link_quality_updated``) and round-trip latency
  [ms] (``link_statistics.latency.latency_updated``, a p95 of cflib's echo pings), and the firmware's
  CRTP protocol version (``platform.get_protocol_version``).
"""

from __future__ import annotations

import logging
import threading
import time

from repro.errors import ReproError
from repro.fly.setpoint import Setpoint


class LinkError(ReproError, RuntimeError):
    """A vehicle cannot be reached, or cflib is missing."""


_drivers_ready = False
START_LOG_TIMEOUT_S = 2.0


def _init_cflib():
    global _drivers_ready
    try:
        import cflib.crtp
    except ImportError as exc:
        raise LinkError("cflib is not installed: pip install 'mracon-repro[fly]'") from exc
    if not _drivers_ready:
        cflib.crtp.init_drivers()
        _drivers_ready = True
    logging.getLogger("cflib").setLevel(logging.ERROR)  # its TOC cache warnings are not ours to show


class SwarmLink:
    """cflib connections to the vehicles at ``uris`` (index i is UAV i + 1)."""

    def __init__(self, uris: list[str], *, connect_timeout_s: float = 10.0,
                 log_blocks: tuple[tuple[str, ...], ...] = (("pm.vbat",),), log_period_ms: int = 100,
                 optional_log_blocks: tuple[tuple[str, ...], ...] = ()):
        _init_cflib()
        from cflib.crazyflie import Crazyflie

        self.uris = list(uris)
        self.cfs = []
        self.lost = [False] * len(uris)
        self.lost_reason = [""] * len(uris)
        self.values: list[dict[str, float]] = [{} for _ in uris]
        self.link_quality: list[float | None] = [None] * len(uris)
        self.latency_ms: list[float | None] = [None] * len(uris)
        self._lock = threading.Lock()
        done = [threading.Event() for _ in uris]
        failed: list[str | None] = [None] * len(uris)
        try:
            for i, uri in enumerate(self.uris):
                cf = Crazyflie(rw_cache=None)
                cf.fully_connected.add_callback(lambda _uri, e=done[i]: e.set())
                cf.connection_failed.add_callback(lambda _uri, msg, i=i: (failed.__setitem__(i, msg), done[i].set()))
                cf.connection_lost.add_callback(lambda _uri, msg, i=i: self._on_lost(i, msg))
                cf.link_statistics.link_quality_updated.add_callback(
                    lambda q, i=i: self.link_quality.__setitem__(i, float(q)))
                cf.link_statistics.latency.latency_updated.add_callback(
                    lambda ms, i=i: self.latency_ms.__setitem__(i, float(ms)))
                self.cfs.append(cf)
                cf.open_link(uri)
            for i, uri in enumerate(self.uris):
                if not done[i].wait(connect_timeout_s):
                    raise LinkError(f"{uri}: not connected within {connect_timeout_s:g} s; expected a powered "
                                    "Crazyflie on this address (check the radio dongle, channel and address)")
                if failed[i] is not None:
                    raise LinkError(f"{uri}: connection failed: {failed[i]}")
            for i in range(len(self.uris)):
                for variables in log_blocks:  # a block carries at most 26 bytes of data: 6 floats
                    self._start_log(i, variables, log_period_ms)
                for variables in optional_log_blocks:  # only where the firmware has them (older ones lack some)
                    if all(self.cfs[i].log.toc.get_element_by_complete_name(v) is not None for v in variables):
                        self._start_log(i, variables, log_period_ms)
        except BaseException:
            self.close()
            raise

    def _on_lost(self, i: int, msg: str) -> None:
        with self._lock:
            self.lost[i] = True
            self.lost_reason[i] = str(msg)

    def _start_log(self, i: int, variables, period_ms: int) -> None:
        from cflib.crazyflie.log import LogConfig

        conf = LogConfig(name="repro", period_in_ms=period_ms)
        for v in variables:
            conf.add_variable(v, "float")
        self.cfs[i].log.add_config(conf)

        def store(_ts, data, _conf, i=i):
            with self._lock:
                self.values[i].update(data)

        conf.data_received_cb.add_callback(store)
        conf.start()
        deadline = time.monotonic() + START_LOG_TIMEOUT_S  # cflib starts the block from its own thread
        while not conf.started and time.monotonic() < deadline:
            time.sleep(0.002)
        if not conf.started:
            raise LinkError(f"{self.uris[i]}: log block {list(variables)} not started within "
                            f"{START_LOG_TIMEOUT_S:g} s; "
                            "expected these variables in the firmware's log TOC")

    def value(self, i: int, name: str) -> float | None:
        """Latest logged value of ``name`` from vehicle i (None before the first log packet)."""
        with self._lock:
            return self.values[i].get(name)

    def forget(self, i: int, name: str) -> None:
        """Drop the stored value of ``name`` from vehicle i (the next reading is a fresh one)."""
        with self._lock:
            self.values[i].pop(name, None)

    def wait_value(self, i: int, name: str, timeout_s: float) -> float | None:
        """The value of ``name`` from vehicle i, waiting up to ``timeout_s`` [wall s] for one to arrive."""
        end = time.monotonic() + timeout_s
        while (v := self.value(i, name)) is None and time.monotonic() < end:
            time.sleep(0.002)
        return v

    def link_ok(self) -> list[bool]:
        with self._lock:
            return [not x for x in self.lost]

    def send(self, i: int, sp: Setpoint) -> None:
        if not self.lost[i]:
            self.cfs[i].commander.send_setpoint(sp.roll_deg, sp.pitch_deg, sp.yawrate_dps, sp.thrust)

    def unlock(self, i: int) -> None:
        """The zero-thrust setpoint that releases the firmware's thrust lock."""
        self.send(i, Setpoint(0.0, 0.0, 0.0, 0))

    def notify_stop(self, i: int) -> None:
        if not self.lost[i]:
            self.cfs[i].commander.send_notify_setpoint_stop()

    def emergency_stop(self, i: int) -> None:
        if not self.lost[i]:
            self.cfs[i].supervisor.send_emergency_stop()

    def emergency_stop_watchdog(self, i: int) -> None:
        """Feed the firmware's emergency-stop watchdog: once fed, the motors stop unless it is fed again
        within its timeout (the last resort when this process dies without landing)."""
        if not self.lost[i]:
            self.cfs[i].supervisor.send_emergency_stop_watchdog()

    def arm(self, i: int) -> None:
        if not self.lost[i]:
            self.cfs[i].supervisor.send_arming_request(True)

    def protocol_version(self, i: int) -> int:
        return int(self.cfs[i].platform.get_protocol_version())

    def has_param(self, i: int, name: str) -> bool:
        group, _, var = name.partition(".")
        return self.cfs[i].param.toc.get_element(group, var) is not None

    def set_param(self, i: int, name: str, value) -> None:
        if not self.lost[i]:
            self.cfs[i].param.set_value(name, value)

    def get_param(self, i: int, name: str):
        """The parameter's value as cflib last read it (a string, as cflib keeps it; None if unknown)."""
        return self.cfs[i].param.values.get(name.partition(".")[0], {}).get(name.partition(".")[2])

    def hl_takeoff(self, i: int, z: float, duration_s: float, yaw: float | None = 0.0) -> None:
        if not self.lost[i]:
            self.cfs[i].high_level_commander.takeoff(z, duration_s, yaw=yaw)

    def hl_go_to(self, i: int, p, yaw: float, duration_s: float) -> None:
        if not self.lost[i]:
            self.cfs[i].high_level_commander.go_to(float(p[0]), float(p[1]), float(p[2]), yaw, duration_s)

    def hl_land(self, i: int, z: float, duration_s: float) -> None:
        if not self.lost[i]:
            self.cfs[i].high_level_commander.land(z, duration_s, yaw=None)

    def hl_stop(self, i: int) -> None:
        if not self.lost[i]:
            self.cfs[i].high_level_commander.stop()

    def send_extpose(self, i: int, p, q_wxyz) -> None:
        """Forward a motion-capture pose to the on-board estimator (cflib takes w last)."""
        if not self.lost[i]:
            w, x, y, z = (float(v) for v in q_wxyz)
            self.cfs[i].extpos.send_extpose(float(p[0]), float(p[1]), float(p[2]), x, y, z, w)

    def close(self) -> None:
        for cf in self.cfs:
            try:
                cf.close_link()
            except Exception:  # closing a dead link must not hide the error that brought us here
                pass
        self.cfs = []
