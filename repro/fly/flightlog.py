"""The flight log, written as the flight goes: one flushed line per tick, so a crash loses nothing.

Files in the flight directory (all CSV, one header row unless stated):

- ``poses.csv`` -- the accepted motion-capture poses as a Vicon Tracker export (``Objects`` section,
  rate 1/h, ``Global Angle <name>:<name>`` groups with quaternion ``RX,RY,RZ,RW`` (x, y, z, w) and
  ``TX,TY,TZ`` [mm]; frame k + 1 is tick k), readable by :func:`repro.io.vicon.read_vicon` and so by
  ``repro replay``. A tick without an accepted pose is an empty (occluded) cell group.
- ``commands.csv`` -- ``t_s, uav, mode, T_mps2, phi_ref_rad, theta_ref_rad, psi_dot_ref_rad_s, roll_deg,
  pitch_deg, yawrate_dps, thrust, command, detail``: every command the setpoint streamer sent, at the
  time it sent it. ``command = attitude``: the NMPC input the vehicle was given and the attitude
  setpoint sent for it (thrust 0 under ``--dry-run``; the input log for identification); any other
  ``command`` (``hl_takeoff``, ``hl_go_to``, ``hl_land``, ``hl_stop``, ``notify_setpoint_stop``,
  ``emergency_stop``) is a call to the on-board commander, its target in ``detail``.
- ``ticks.csv`` -- ``k, t_s, period_s, compute_s, compute_cpu_s, late``: the control loop's timing:
  tick start on the flight clock, time since the previous tick start, controller time (state read to
  command posted) in wall time and in the loop thread's CPU time (their gap is time lost to other
  threads and processes), and whether the command was posted after the next tick's start.
- ``health.csv`` -- ``t_s, uav, mode, vbat_v, link_quality_pct, latency_ms``: each vehicle at every
  control tick: its mode, battery, radio link quality and round-trip latency (empty: no reading).
- ``events.csv`` -- ``t_s, uav, kind, detail``: every supervisor decision (uav 0: all vehicles).

Lines are flushed to the OS at every write (a crash of the process loses nothing; a power cut may
lose what the OS had not yet written).
"""

from __future__ import annotations

import csv
import math
import threading
from pathlib import Path

import numpy as np

from repro.fly.supervisor import Event

COMMAND_COLUMNS = ("t_s", "uav", "mode", "T_mps2", "phi_ref_rad", "theta_ref_rad", "psi_dot_ref_rad_s",
                   "roll_deg", "pitch_deg", "yawrate_dps", "thrust", "command", "detail")
HEALTH_COLUMNS = ("t_s", "uav", "mode", "vbat_v", "link_quality_pct", "latency_ms")
TICK_COLUMNS = ("k", "t_s", "period_s", "compute_s", "compute_cpu_s", "late")
EVENT_COLUMNS = ("t_s", "uav", "kind", "detail")


def _g(v: float) -> str:
    return "" if not math.isfinite(v) else f"{v:.10g}"


class _Csv:
    def __init__(self, path: Path, columns):
        self._fh = path.open("x", newline="")  # never overwrite a previous flight's log
        self._w = csv.writer(self._fh, lineterminator="\n")
        self._w.writerow(columns)
        self._fh.flush()
        self._lock = threading.RLock()  # the streamer thread, the control loop and its signal handler write

    def row(self, values) -> None:
        with self._lock:
            if not self._fh.closed:
                self._w.writerow(values)
                self._fh.flush()

    def close(self) -> None:
        with self._lock:
            self._fh.close()


class FlightLog:
    """Streaming writer of the files above into ``out_dir`` (which must exist and hold no flight log).

    Parameters
    ----------
    out_dir : Path
    names : list of str
        Subject names, index i = UAV i + 1.
    rate_hz : float
        Tick rate 1/h [Hz] (the Vicon file's frame rate).
    """

    def __init__(self, out_dir, names: list[str], rate_hz: float):
        out = Path(out_dir)
        self.names = list(names)
        self._poses = out.joinpath("poses.csv").open("x", newline="")
        labels = []
        for name in self.names:
            labels += [f"Global Angle {name}:{name}"] + [""] * 6
        self._poses.write("\n".join(["Objects", f"{float(rate_hz):.10g}", ",".join(["", ""] + labels) + ",",
                                     ",".join(["Frame", "Sub Frame"] + ["RX", "RY", "RZ", "RW", "TX", "TY", "TZ"]
                                              * len(self.names)),
                                     ",".join(["", ""] + ["", "", "", "", "mm", "mm", "mm"] * len(self.names))])
                          + "\n")
        self._poses.flush()
        self._commands = _Csv(out / "commands.csv", COMMAND_COLUMNS)
        self._ticks = _Csv(out / "ticks.csv", TICK_COLUMNS)
        self._events = _Csv(out / "events.csv", EVENT_COLUMNS)
        self._health = _Csv(out / "health.csv", HEALTH_COLUMNS)
        self.n_events = 0

    def pose_row(self, k: int, poses: list) -> None:
        """Tick k's poses (one :class:`~repro.fly.poses.Pose` or None per vehicle) as frame k + 1."""
        cells = [str(k + 1), "0"]
        for pose in poses:
            if pose is None or not (np.isfinite(pose.p).all() and np.isfinite(pose.q).all()):
                cells += [""] * 7
            else:
                w, x, y, z = pose.q
                cells += [_g(x), _g(y), _g(z), _g(w)] + [_g(c * 1e3) for c in pose.p]
        self._poses.write(",".join(cells) + "\n")
        self._poses.flush()

    def command_row(self, t: float, uav: int, mode: str, u, sp) -> None:
        """An attitude setpoint ``sp`` sent for model input ``u`` (4,)."""
        self._commands.row([_g(t), uav, mode] + [_g(float(v)) for v in u]
                           + [_g(sp.roll_deg), _g(sp.pitch_deg), _g(sp.yawrate_dps), sp.thrust, "attitude", ""])

    def hl_row(self, t: float, uav: int, mode: str, command: str, detail: str) -> None:
        """A call to the on-board commander (or the supervisor port): ``command`` and its target."""
        self._commands.row([_g(t), uav, mode] + [""] * 8 + [command, detail])

    def health_row(self, t: float, uav: int, mode: str, vbat, quality, latency) -> None:
        self._health.row([_g(t), uav, mode] + ["" if v is None else _g(float(v)) for v in (vbat, quality, latency)])

    def tick_row(self, k: int, t: float, period: float, compute: float, compute_cpu: float, late: bool) -> None:
        self._ticks.row([k, _g(t), _g(period), _g(compute), _g(compute_cpu), int(late)])

    def events(self, events: list[Event]) -> None:
        for e in events:
            self._events.row([_g(e.t), e.uav, e.kind, e.detail])
        self.n_events += len(events)

    def close(self) -> None:
        for f in (self._commands, self._ticks, self._events, self._health):
            f.close()
        self._poses.close()


def read_commands(path) -> dict[str, np.ndarray]:
    """``commands.csv`` as columns (t_s, uav, ... as arrays; mode as str)."""
    import pandas as pd

    df = pd.read_csv(path)
    return {c: df[c].to_numpy() for c in COMMAND_COLUMNS}


def hover_trim(commands_path, uav: int, *, t_from: float, t_to: float | None = None) -> tuple[int, int]:
    """Measured hover trim of ``uav`` from a hover flight's ``commands.csv``: the median motor command it
    was sent in mode FLY over [t_from, t_to] [s] (a steady hover needs F(c) = m g whatever the assumed
    thrust map, so the command itself is the trim). Returns (trim, number of samples)."""
    c = read_commands(commands_path)
    sel = (c["uav"] == uav) & (c["mode"] == "FLY") & (c["command"] == "attitude") & (c["t_s"] >= t_from)
    if t_to is not None:
        sel &= c["t_s"] <= t_to
    if not sel.any():
        from repro.errors import DataFormatError

        raise DataFormatError(f"{commands_path}: no FLY command of UAV {uav} in [{t_from}, {t_to}] s")
    return int(round(float(np.median(c["thrust"][sel])))), int(sel.sum())


def max_altitudes(out_dir) -> dict[str, float]:
    """Highest accepted z [m] of each subject in a flight directory's ``poses.csv`` (NaN: never seen)."""
    from repro.io.vicon import read_vicon

    frames = read_vicon(Path(out_dir) / "poses.csv").frames
    return {str(name): float(g["z_m"].max()) if g["z_m"].notna().any() else math.nan
            for name, g in frames.groupby("subject")}
