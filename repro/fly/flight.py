"""One flight: build link, pose source, supervisor, log and plant, then run the toolkit's closed loop.

:func:`fly` is what ``repro fly`` calls. The controller is :func:`repro.sim.simulate.simulate` with a
:class:`~repro.fly.plant.CrazyfliePlant` as its plant, so the flight runs the same
:class:`~repro.sim.simulate.Swarm` as every simulation, at the scenario's h. The flight directory gets the
streaming log (:mod:`repro.fly.flightlog`), ``meta.json`` (config, robots, versions, git revision,
options), ``replay.toml`` (``repro replay DIR/poses.csv --config DIR/replay.toml`` replays the flight)
and, when the scenario ran to its end, ``run/`` (the run arrays, as ``repro simulate`` writes them).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from repro.core.scenario import Scenario
from repro.errors import ConfigError
from repro.fly.clock import VirtualClock, WallClock
from repro.fly.flightlog import FlightLog
from repro.fly.plant import CrazyfliePlant, FlightEnded
from repro.fly.poses import EmulatedSource, FaultyPoses, MocapSource, PoseFaults, ReplaySource
from repro.fly.robots import Robot, emulated_robots, load_robots, robot_table
from repro.fly.setpoint import Limits, ThrustMap
from repro.fly.supervisor import SafetyLimits, Supervisor

MOCAP_KINDS = ("vicon", "optitrack", "qualisys", "vrpn")
LINKS = ("radio", "udp", "sim")
#: margin of the geofence around the scenario's room [m]
GEOFENCE_MARGIN_M = 0.3


@dataclass(frozen=True)
class Emulation:
    """How the emulated vehicles of ``--link sim`` differ from the robots file (tests inject faults here).

    ``thrust``: their true motor map (default: the robot's assumed one); ``battery_v`` [V]; ``yaw_sign``:
    the emulated firmware's yaw-rate convention; ``on_ground``: start on the floor below the initial
    positions (then the flight takes off) or at them; ``transport``: ``"driver"`` (cflib's driver list,
    ``emu://``) or ``"udp"`` (cflib's own UDP driver to the firmwares served on 127.0.0.1).
    """

    thrust: ThrustMap | None = None
    battery_v: float = 4.1
    yaw_sign: float = -1.0
    on_ground: bool = True
    transport: str = "driver"
    #: the emulator's own options (repro.fly.emulator.EmulatedCrazyflie): signs, response, vehicle, ...
    firmware: dict = field(default_factory=dict)


@dataclass
class FlightOptions:
    """Options of one flight (the CLI's flags)."""

    mocap: str = "sim"
    link: str = "sim"
    robots: str | None = None
    dry_run: bool = False
    fast: bool = False
    mocap_host: str = "localhost"
    takeoff_s: float = 3.0
    pose_faults: PoseFaults = field(default_factory=PoseFaults)
    emulation: Emulation = field(default_factory=Emulation)
    safety: SafetyLimits | None = None
    limits: Limits = field(default_factory=Limits)


@dataclass
class FlightResult:
    """What a flight produced: its directory, whether the scenario ran to its end, and the run arrays."""

    out_dir: Path
    completed: bool
    message: str
    result: object | None = None
    emulators: list = field(default_factory=list)


def _check_scenario(s: Scenario) -> None:
    default = type(s.faults)()
    changed = [f.name for f in dataclasses.fields(default) if getattr(s.faults, f.name) != getattr(default, f.name)]
    if changed:
        raise ConfigError(f"{s.source}: faults.{changed[0]}: a flight takes no simulated faults (real ones are the "
                          f"supervisor's), got {getattr(s.faults, changed[0])!r}; expected the default")


def safety_limits(s: Scenario) -> SafetyLimits:
    """Default supervisor limits for scenario ``s``: its room plus a margin, the floor at z = -0.1 m."""
    lo = np.asarray(s.scenario.p_min, float) - GEOFENCE_MARGIN_M
    hi = np.asarray(s.scenario.p_max, float) + GEOFENCE_MARGIN_M
    return SafetyLimits(geofence_min=(float(lo[0]), float(lo[1]), -0.1), geofence_max=tuple(float(v) for v in hi))


def robots_for(s: Scenario, opts: FlightOptions) -> list[Robot]:
    """The robots of a flight: the robots file, or with ``--link sim`` one emulated vehicle per UAV."""
    if opts.link not in LINKS:
        raise ConfigError(f"--link: expected one of {list(LINKS)}, got {opts.link!r}")
    if opts.robots is not None:
        return load_robots(opts.robots, s.n_agents, opts.link, s.scenario.initial_positions)
    if opts.link != "sim":
        raise ConfigError(f"--robots: --link {opts.link} needs a robots file (ROBOTS.toml: one [[robot]] per UAV)")
    return emulated_robots(s.n_agents)


def make_emulators(s: Scenario, robots: list[Robot], em: Emulation, clock=None) -> list:
    """One registered :class:`~repro.fly.emulator.EmulatedCrazyflie` per robot, at (or below) its UAV's
    initial position; the caller unregisters them."""
    from repro.fly import emulator

    fws = []
    for r, p0 in zip(robots, np.asarray(s.scenario.initial_positions, float), strict=True):
        x0 = np.zeros(9)
        x0[:3] = p0
        if em.on_ground:
            x0[2] = 0.0
        fw = emulator.EmulatedCrazyflie(r.uri, s.model.params(), s.nmpc.h, x0, thrust=em.thrust or r.thrust,
                                        yaw_sign=em.yaw_sign, battery_v=em.battery_v, clock=clock, **em.firmware)
        emulator.register(fw)
        fws.append(fw)
    return fws


def _pose_source(opts: FlightOptions, robots, fws, clock):
    kind = opts.mocap
    if kind == "sim":
        if not fws:
            raise ConfigError("--mocap sim: the emulated vehicles' poses need --link sim")
        src = EmulatedSource({r.name: fw for r, fw in zip(robots, fws, strict=True)}, clock)
    elif kind.startswith("replay:"):
        path = Path(kind.split(":", 1)[1])
        if not path.is_file():
            raise ConfigError(f"--mocap replay:{path}: expected an existing Vicon CSV export, got no such file")
        src = ReplaySource(path, clock)
        if missing := sorted({r.name for r in robots} - set(src.subjects)):
            raise ConfigError(f"--mocap {kind}: expected a subject for every robot, got none for {missing} "
                              f"(the log has {src.subjects})")
        if fws:  # the emulated vehicles still run on the clock (their watchdogs, their logs)
            src = _Stepping(src, fws, clock)
    elif kind in MOCAP_KINDS:
        src = MocapSource(kind, opts.mocap_host, clock)
    else:
        raise ConfigError(f"--mocap: expected one of {list(MOCAP_KINDS) + ['replay:LOG', 'sim']}, got {kind!r}")
    faults = opts.pose_faults
    return FaultyPoses(src, faults, clock) if faults.any() else src


class _Stepping:
    """A pose source that also steps emulated vehicles it does not read (replayed poses, emulated link)."""

    def __init__(self, source, fws, clock):
        self.source, self.fws, self.clock = source, fws, clock
        self.subjects = getattr(source, "subjects", [])

    def read(self):
        for fw in self.fws:
            fw.advance_to(self.clock.now())
        return self.source.read()

    def close(self):
        self.source.close()


def replay_config_text(s: Scenario, robots: list[Robot], start_s: float) -> str:
    """``replay.toml`` of a flight: its scenario, subjects -> UAVs, and the formation start [s of log time]."""
    lines = ["# Written by repro fly: replay this flight with", "#   repro replay poses.csv --config replay.toml",
             f"scenario = {json.dumps(str(Path(s.source).resolve()))}", "", "[subjects]"]
    lines += [f"{r.name} = {r.uav}" for r in robots]
    lines += ["", "[replay]", f"start = {start_s!r}", "max_interpolate_gap_s = 0.2",
              f"c19_time_s = {float(s.sim.duration) - s.nmpc.h!r}  # the formation's last tick (C19 at its end)", ""]
    return "\n".join(lines)


def fly(s: Scenario, out_dir, opts: FlightOptions, *, backend_factory=None, progress=None) -> FlightResult:
    """Fly scenario ``s``; the log goes to ``out_dir`` as the flight goes. See the module docstring."""
    from repro.core import analysis
    from repro.fly.link import SwarmLink
    from repro.io import results
    from repro.sim.simulate import simulate

    _check_scenario(s)
    robots = robots_for(s, opts)
    if opts.fast and (opts.link != "sim" or opts.mocap in MOCAP_KINDS):
        raise ConfigError("--fast: a virtual clock is for emulated vehicles only; expected --link sim and "
                          "--mocap sim or replay:LOG")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if (out / "poses.csv").exists():
        raise ConfigError(f"{out}: already holds a flight log (poses.csv); expected a new directory")
    clock = VirtualClock() if opts.fast else WallClock()
    if opts.emulation.transport not in ("driver", "udp"):
        raise ConfigError(f"emulation.transport: expected 'driver' or 'udp', got {opts.emulation.transport!r}")
    fws = make_emulators(s, robots, opts.emulation, clock) if opts.link == "sim" else []
    servers = []
    if fws and opts.emulation.transport == "udp":
        from repro.fly.emulator import UdpFirmwareServer

        servers = [UdpFirmwareServer(fw) for fw in fws]
    uris = [srv.uri for srv in servers] if servers else [r.uri for r in robots]
    link = poses = log = None
    try:
        poses = _pose_source(opts, robots, fws, clock)
        link = SwarmLink(uris)
        h = s.nmpc.h
        results.atomic_write_json(out / "meta.json", {
            "scenario": s.name, "source": str(s.source), "config": s.to_dict(), "seed": s.scenario.seed,
            "robots": [robot_table(r) for r in robots], "versions": results.versions(),
            "git_revision": results.git_revision(),
            "options": {"mocap": opts.mocap, "link": opts.link, "robots": opts.robots, "dry_run": opts.dry_run,
                        "fast": opts.fast, "takeoff_s": opts.takeoff_s}})
        log = FlightLog(out, [r.name for r in robots], 1.0 / h)
        sup = Supervisor(len(robots), opts.safety or safety_limits(s))
        plant = CrazyfliePlant(robots, link, poses, clock, h, s.model.params(), log, sup, opts.limits,
                               dry_run=opts.dry_run, takeoff_s=opts.takeoff_s if opts.emulation.on_ground or
                               opts.link != "sim" else 0.0)
        link = poses = log = None  # the plant owns and closes them now
        if backend_factory is None:
            from repro.io.runner import default_backend

            backend_factory = default_backend()
        try:
            res = simulate(s, backend_factory, plant=plant, progress=progress)
        except FlightEnded as exc:
            return FlightResult(out, False, str(exc), None, fws)
        # frame k + 1 is tick k, and the replay counts its start from the first frame
        results.atomic_write_text(out / "replay.toml", replay_config_text(s, robots, plant.formation_start_k * h))
        summary = analysis.summarize(s, res)
        results.save_run(out / "run", res, s, summary=summary, extra={"flight": str(out)})
        return FlightResult(out, True, f"{s.name}: flew {len(res.t) - 1} ticks", res, fws)
    finally:
        for obj in (log, link, poses):
            if obj is not None:
                obj.close()
        from repro.fly import emulator

        for fw in fws:
            emulator.unregister(fw)
        for srv in servers:
            srv.close()
