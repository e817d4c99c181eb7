"""Pose sources shaped like ``motioncapture``: every ``read()`` returns the latest pose of each rigid body.

A source maps subject name -> :class:`Pose` (time stamp on the flight clock, position [m], unit
quaternion (w, x, y, z)). As in ``motioncapture``, an occluded body is simply missing; a pose may be
old (the supervisor, not the source, decides what is stale). Three sources:

- :class:`MocapSource` -- a real system through ``motioncapture`` (vicon, optitrack, qualisys, vrpn),
  read in a child process: with no server, vicon and optitrack block forever inside the library
  (holding the interpreter lock), so the connection gets a deadline and ``read`` never waits;
- :class:`ReplaySource` -- a Vicon CSV (:func:`repro.io.vicon.read_vicon`) streamed as if live: at clock
  time t it gives the log's sample at ``t_first + t``;
- :class:`EmulatedSource` -- the poses of emulated Crazyflies (:mod:`repro.fly.emulator`), which it
  steps to the clock's time.

:class:`FaultyPoses` wraps any source to inject dropouts (body missing over an interval), NaN poses
and jumps (a position offset for one sample), to test the supervisor on a stream.
"""

from __future__ import annotations

import sys
import threading
from dataclasses import dataclass, field

import numpy as np

from repro.errors import ReproError


class MocapError(ReproError, RuntimeError):
    """The motion-capture system cannot be reached or stopped delivering frames."""


@dataclass(frozen=True)
class Pose:
    """One rigid-body pose: ``t`` [s] on the flight clock, ``p`` (3,) [m], ``q`` (4,) unit (w, x, y, z)."""

    t: float
    p: np.ndarray
    q: np.ndarray


def _mocap_worker(kind: str, hostname: str) -> int:
    """Child process (``python -m repro.fly.poses KIND HOST``): one JSON line per frame on stdout,
    ``{name: [x, y, z, qw, qx, qy, qz]}``, or ``{"error": message}`` before exiting."""
    import json

    try:
        import motioncapture

        mc = motioncapture.connect(kind, {"hostname": hostname})
        while True:
            mc.waitForNextFrame()
            frame = {name: [float(v) for v in body.position] + [float(body.rotation.w), float(body.rotation.x),
                                                                float(body.rotation.y), float(body.rotation.z)]
                     for name, body in mc.rigidBodies.items()}
            sys.stdout.write(json.dumps(frame) + "\n")
            sys.stdout.flush()
    except (BrokenPipeError, KeyboardInterrupt):
        return 0
    except Exception as exc:
        sys.stdout.write(json.dumps({"error": f"{type(exc).__name__}: {exc}"}) + "\n")
        sys.stdout.flush()
        return 1


class MocapSource:
    """A motion-capture system through ``motioncapture.connect(kind, {"hostname": host})``.

    The library runs in a child process: with no server, its vicon and optitrack backends block
    inside C++ *holding the interpreter lock*, so a thread with a deadline would hang the flight
    too. The child writes one JSON line per frame (data only); a receiving thread stamps each frame
    with ``clock.now()`` on arrival, and ``read`` never waits.

    Parameters
    ----------
    kind : {"vicon", "optitrack", "qualisys", "vrpn"}
    hostname : str
    clock
        The flight clock.
    connect_timeout_s : float
        Deadline for the first frame [s]; past it the child is killed and :class:`MocapError` raised.
    """

    def __init__(self, kind: str, hostname: str, clock, *, connect_timeout_s: float = 5.0):
        import importlib.util
        import subprocess

        if importlib.util.find_spec("motioncapture") is None:
            raise MocapError("motioncapture is not installed: pip install 'mracon-repro[fly]'")
        self.kind, self.hostname, self.clock = kind, hostname, clock
        self._latest: dict[str, Pose] = {}
        self._lock = threading.Lock()
        self._error: str | None = None
        self._first = threading.Event()
        self._proc = subprocess.Popen([sys.executable, "-m", "repro.fly.poses", kind, hostname],
                                      stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      text=True)  # errors come back as JSON; a killed child only prints noise
        self._thread = threading.Thread(target=self._receive, daemon=True, name=f"mocap-{kind}")
        self._thread.start()
        where = f"{kind} at {hostname!r}"
        if not self._first.wait(connect_timeout_s):
            self.close()
            raise MocapError(f"{where}: no frame with a rigid body within {connect_timeout_s:g} s; expected a "
                             "running, reachable motion-capture server tracking the vehicles")
        if self._error is not None:
            self.close()
            raise MocapError(f"{where}: {self._error}")

    def _receive(self) -> None:
        import json

        for line in self._proc.stdout:
            msg = json.loads(line)
            if "error" in msg and isinstance(msg["error"], str):
                self._error = msg["error"]
                break
            t = self.clock.now()
            poses = {name: Pose(t, np.array(v[:3], float), np.array(v[3:], float)) for name, v in msg.items()}
            with self._lock:
                self._latest.update(poses)
            if any(np.all(np.isfinite(pz.p)) for pz in poses.values()):
                self._first.set()  # connected = a rigid body seen (VRPN with no server sends empty frames)
        if self._error is None:
            self._error = "the motion-capture reader stopped"
        self._first.set()

    def read(self) -> dict[str, Pose]:
        if self._error is not None:
            raise MocapError(f"{self.kind} at {self.hostname!r}: stopped delivering frames ({self._error})")
        with self._lock:
            return dict(self._latest)

    def close(self) -> None:
        if self._proc.poll() is None:
            self._proc.kill()
        self._proc.wait(timeout=5.0)


class ReplaySource:
    """A Vicon CSV streamed as a live source on ``clock``.

    At clock time t the source gives, for each subject, the log's latest sample at or before
    ``t_first + t`` (stamped with that sample's time on the clock's axis); missing samples of the log
    are missing bodies. Past the end of the log every body is missing (stale).
    """

    def __init__(self, path, clock, *, rotation: str = "helical"):
        from repro.io.vicon import read_vicon

        log = read_vicon(path, rotation=rotation)
        self.clock = clock
        self.rate_hz = float(log.rate_hz)
        f = log.frames
        self.subjects = list(log.subjects)
        first = f["time_s"].min()
        self._t = {}
        self._pq = {}
        for name in self.subjects:
            rows = f[f["subject"] == name]
            self._t[name] = rows["time_s"].to_numpy() - first
            self._pq[name] = rows[["x_m", "y_m", "z_m", "qw", "qx", "qy", "qz"]].to_numpy(float)

    def read(self) -> dict[str, Pose]:
        now = self.clock.now()
        out = {}
        for name in self.subjects:
            t = self._t[name]
            k = int(np.searchsorted(t, now + 1e-9, side="right")) - 1
            if k < 0 or k >= len(t) - 1 and now - t[-1] > 1.0 / self.rate_hz:
                continue
            row = self._pq[name][k]
            if np.isnan(row).any():
                continue  # occluded in the log
            out[name] = Pose(float(t[k]), row[:3].copy(), row[3:].copy())
        return out

    def close(self) -> None:
        pass


class EmulatedSource:
    """Poses of emulated Crazyflies (subject name -> :class:`~repro.fly.emulator.EmulatedCrazyflie`),
    each stepped to ``clock.now()`` before it is read, with a motion-capture system's noise: Gaussian,
    ``noise_m`` [m] on each coordinate and ``noise_rad`` on each axis of the attitude (a live system's
    pose is never bit-identical twice; the supervisor reads a repeated pose as a frozen stream)."""

    def __init__(self, firmwares: dict, clock, *, noise_m: float = 2e-4, noise_rad: float = 1e-3, seed: int = 0):
        self.firmwares = dict(firmwares)
        self.clock = clock
        self.noise_m, self.noise_rad = float(noise_m), float(noise_rad)
        self._rng = np.random.default_rng([seed, 0x9C])
        self._last: dict[str, Pose] = {}

    def read(self) -> dict[str, Pose]:
        now = self.clock.now()
        out = {}
        for name, fw in self.firmwares.items():
            last = self._last.get(name)
            if last is not None and last.t == now:
                out[name] = last  # one frame per instant
                continue
            fw.advance_to(now)
            p, q = fw.pose()
            p = p + self._rng.normal(0.0, self.noise_m, 3)
            dq = np.concatenate([[1.0], 0.5 * self._rng.normal(0.0, self.noise_rad, 3)])
            w1, x1, y1, z1 = q
            w2, x2, y2, z2 = dq
            q = np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                          w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])
            out[name] = self._last[name] = Pose(now, p, q / np.linalg.norm(q))
        return out

    def close(self) -> None:
        pass


@dataclass
class PoseFaults:
    """Faults to inject into a pose stream (times on the flight clock [s]).

    ``dropouts``: (subject, t_start, t_end) -- the body is missing over [t_start, t_end);
    ``nans``: (subject, t_start, t_end) -- its pose is NaN over the interval;
    ``jumps``: (subject, t_start, t_end, (dx, dy, dz)) -- its position is offset over the interval [m];
    ``yaw_flips``: (subject, t_start, t_end) -- its orientation turned 180 deg about world z;
    ``frozen``: (subject, t_start, t_end) -- the last pose before t_start re-sent with the current time stamp.
    """

    dropouts: list = field(default_factory=list)
    nans: list = field(default_factory=list)
    jumps: list = field(default_factory=list)
    #: (subject, t_start, t_end): its yaw is off by 180 deg (a symmetric marker set fitted the wrong way round)
    yaw_flips: list = field(default_factory=list)
    #: (subject, t_start, t_end): the stream re-sends its last pose from before t_start, freshly stamped
    frozen: list = field(default_factory=list)

    def any(self) -> bool:
        return bool(self.dropouts or self.nans or self.jumps or self.yaw_flips or self.frozen)


class FaultyPoses:
    """``source`` with :class:`PoseFaults` applied on ``clock``'s time."""

    def __init__(self, source, faults: PoseFaults, clock):
        self.source, self.faults, self.clock = source, faults, clock
        self.subjects = getattr(source, "subjects", [])
        self._held: dict[str, Pose] = {}

    def read(self) -> dict[str, Pose]:
        now = self.clock.now()
        out = self.source.read()
        for name, t0, t1 in self.faults.frozen:
            if now < t0 and name in out:
                self._held[name] = out[name]
            elif t0 <= now < t1 and name in self._held:
                old = self._held[name]
                out[name] = Pose(out[name].t if name in out else now, old.p.copy(), old.q.copy())
        for name, t0, t1 in self.faults.yaw_flips:
            if t0 <= now < t1 and name in out:
                w, x, y, z = out[name].q  # Rz(pi) * q: (0, 0, 0, 1) * (w, x, y, z)
                out[name] = Pose(out[name].t, out[name].p, np.array([-z, -y, x, w]))
        for name, t0, t1 in self.faults.dropouts:
            if t0 <= now < t1:
                out.pop(name, None)
        for name, t0, t1 in self.faults.nans:
            if t0 <= now < t1 and name in out:
                out[name] = Pose(out[name].t, np.full(3, np.nan), np.full(4, np.nan))
        for name, t0, t1, dp in self.faults.jumps:
            if t0 <= now < t1 and name in out:
                out[name] = Pose(out[name].t, out[name].p + np.asarray(dp, float), out[name].q)
        return out

    def close(self) -> None:
        self.source.close()


if __name__ == "__main__":
    sys.exit(_mocap_worker(sys.argv[1], sys.argv[2]))
