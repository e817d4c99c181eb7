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
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from repro.core.scenario import Scenario
from repro.errors import ConfigError
from repro.fly.clock import VirtualClock, WallClock
from repro.fly.flightlog import FlightLog
from repro.fly.plant import CrazyfliePlant, FlightAborted, FlightEnded, TakeoffRefused
from repro.fly.poses import EmulatedSource, FaultyPoses, MocapSource, PoseFaults, ReplaySource
from repro.fly.robots import Robot, emulated_robots, load_robots, robot_table
from repro.fly.setpoint import Limits, ThrustMap
from repro.fly.supervisor import Event, SafetyLimits, Supervisor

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
    ``emu://``) or ``"udp"`` (cflib's own UDP driver to the firmwares served on 127.0.0.1);
    ``vehicle``: the emulated vehicle's dynamics (``"model"``: the toolkit's, ``"rotorpy"``: RotorPy's
    Crazyflie); ``motor_scale``: the true motors are this much stronger than the robot's assumed map;
    ``subjects``: the motion-capture name of each emulated vehicle (default: the robot's; a permutation
    emulates swapped rigid-body names); ``start_offsets``: where each vehicle stands relative to the
    floor point below its start [m] (``(n, 3)``: swapped vehicles, a vehicle off its mark); ``yaw0``: the
    vehicles' yaw at power-on [rad].
    """

    thrust: ThrustMap | None = None
    battery_v: float = 4.1
    yaw_sign: float = -1.0
    on_ground: bool = True
    transport: str = "driver"
    vehicle: str = "model"
    motor_scale: float = 1.0
    subjects: tuple[str, ...] | None = None
    start_offsets: tuple | None = None
    yaw0: float = 0.0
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
    #: refuse to arm when the controller's first solve (after its compile) takes longer [s]; None: h
    max_solve_s: float | None = None
    #: the motion-capture system's latency [s], as its maker declares it (it enters the timing statement)
    mocap_latency_s: float = 0.005
    #: where the e-stop and land-all keys are read from (None: stdin when it is a terminal)
    keys: object | None = None
    #: on a virtual clock, charge the controller's measured compute time to the clock (off by default: a
    #: loaded test machine would then decide an emulated flight; the wall-clock rehearsal shows real timing)
    charge_compute: bool = False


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
    offsets = np.zeros((len(robots), 3)) if em.start_offsets is None else np.asarray(em.start_offsets, float)
    for k, (r, p0) in enumerate(zip(robots, np.asarray(s.scenario.initial_positions, float), strict=True)):
        x0 = np.zeros(9)
        x0[:3] = p0 + offsets[k]
        if em.on_ground:
            x0[2] = offsets[k, 2]
        x0[8] = em.yaw0
        true = em.thrust or r.thrust
        if em.motor_scale != 1.0:  # motors stronger (or weaker) than the robot's map: F_true = scale * F_map
            true = ThrustMap(mass_kg=true.mass_kg, coeffs=tuple(em.motor_scale * c for c in true.coeffs))
        fw = emulator.EmulatedCrazyflie(r.uri, s.model.params(), s.nmpc.h, x0, thrust=true, yaw_sign=em.yaw_sign,
                                        battery_v=em.battery_v, clock=clock, **({"vehicle": em.vehicle} | em.firmware))
        emulator.register(fw)
        fws.append(fw)
    return fws


def _pose_source(opts: FlightOptions, robots, fws, clock, seed: int = 0):
    kind = opts.mocap
    if kind == "sim":
        if not fws:
            raise ConfigError("--mocap sim: the emulated vehicles' poses need --link sim")
        names = opts.emulation.subjects or [r.name for r in robots]
        src = EmulatedSource(dict(zip(names, fws, strict=True)), clock, seed=seed)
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


def warm_controller(s: Scenario, backend_factory, *, say=None) -> tuple[float, float]:
    """Build the swarm's controller and solve :data:`WARM_SOLVES` times from the initial state, before
    anything is armed.

    The first solves compile the numba kernels (tens of seconds after an install or a kernel edit; the
    compiled code then stays in this process and in numba's cache); the last is what a flying tick
    costs. Returns (compile time: every solve but the last [s], the last solve [s]) in wall time.
    """
    from repro.sim.simulate import Swarm

    if say is not None:
        say("compiling and timing the controller before arming (the first run after an install or an edit of "
            "a kernel takes tens of seconds)")
    swarm = Swarm(s, backend_factory)
    n = s.n_agents
    x = np.zeros((n, 9))
    x[:, :3] = np.asarray(s.scenario.initial_positions, float)
    z, zv = x[:, :3].copy(), np.zeros((n, 3))
    times = []
    for k in range(WARM_SOLVES):  # the first solves compile (cold start, then the warm-started paths)
        t0 = time.perf_counter()
        swarm.step(k, s.phase_at(0.0), x, z, zv)
        times.append(time.perf_counter() - t0)
    if say is not None:
        say(f"controller ready: {sum(times[:-1]):.2f} s to compile, then a solve takes {times[-1] * 1e3:.1f} ms")
    return sum(times[:-1]), times[-1]


#: solves of the warm-up (the cold first step and the warm-started ones compile different kernels)
WARM_SOLVES = 4


class _Signals:
    """SIGINT and SIGTERM during a flight (installed only in the main thread).

    Before anything is armed the first one interrupts at once (nothing flies). Once the plant exists,
    the first one asks the streamer to land every vehicle (closed loop, on board) and the flight ends
    when all are down; a second one while landing is ignored (logged and printed): the landing goes on.
    The e-stop key (``e`` then Enter) is the way to stop the motors at once.
    """

    def __init__(self, say):
        self.plant = None
        self.say = say
        self._old = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False

    def _handle(self, signum, frame):
        name = "Ctrl-C" if signum == signal.SIGINT else "SIGTERM"
        plant = self.plant
        if plant is None:
            raise KeyboardInterrupt(name)
        if plant.abort_reason is None and not plant.landing:
            plant.request_land(name)
            self.say(f"{name}: landing every vehicle (closed loop, on board); a second {name} does not stop "
                     "the landing; 'e' + Enter stops every motor at once")
        else:
            plant.log.events([Event(plant.clock.now(), 0, "signal_ignored", f"{name} while landing: the landing "
                                    "goes on")])
            self.say(f"{name} again: ignored, the landing goes on ('e' + Enter: emergency stop)")


def _read_keys(stream, plant_ref, say) -> None:
    """The keys, one per line: ``e`` emergency stop of every vehicle, ``l`` land every vehicle."""
    for line in stream:
        key = line.strip().lower()
        plant = plant_ref()
        if plant is None:
            continue
        if key == "e":
            plant.request_estop("e-stop key")
            say("e-stop: every motor stopped")
        elif key == "l":
            plant.request_land("land-all key")
            say("land-all: every vehicle lands")


def _say(msg: str) -> None:
    print(f"repro fly: {msg}", file=sys.stderr, flush=True)


def fly(s: Scenario, out_dir, opts: FlightOptions, *, backend_factory=None, progress=None, say=_say) -> FlightResult:
    """Fly scenario ``s``; the log goes to ``out_dir`` as the flight goes. See the module docstring."""
    with _Signals(say) as sigs:
        return _fly(s, out_dir, opts, backend_factory, progress, say, sigs)


def _fly(s, out_dir, opts, backend_factory, progress, say, sigs) -> FlightResult:
    from repro.core import analysis
    from repro.fly.link import SwarmLink
    from repro.io import results
    from repro.sim.simulate import simulate

    _check_scenario(s)
    if not (np.isfinite(opts.takeoff_s) and 0.0 < opts.takeoff_s <= 30.0):
        raise ConfigError(f"--takeoff-s: expected a take-off duration in (0, 30] s, got {opts.takeoff_s:g}")
    robots = robots_for(s, opts)
    if opts.fast and (opts.link != "sim" or opts.mocap in MOCAP_KINDS):
        raise ConfigError("--fast: a virtual clock is for emulated vehicles only; expected --link sim and "
                          "--mocap sim or replay:LOG")
    if opts.emulation.transport not in ("driver", "udp"):
        raise ConfigError(f"emulation.transport: expected 'driver' or 'udp', got {opts.emulation.transport!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if (out / "poses.csv").exists():
        raise ConfigError(f"{out}: already holds a flight log (poses.csv); expected a new directory")
    kind = opts.mocap  # the pose source's options, checked before the controller's warm-up
    if kind.startswith("replay:") and not Path(kind.split(":", 1)[1]).is_file():
        raise ConfigError(f"--mocap {kind}: expected an existing Vicon CSV export, got no such file")
    if not (kind == "sim" or kind.startswith("replay:") or kind in MOCAP_KINDS):
        raise ConfigError(f"--mocap: expected one of {list(MOCAP_KINDS) + ['replay:LOG', 'sim']}, got {kind!r}")
    if backend_factory is None:
        from repro.io.runner import default_backend

        backend_factory = default_backend()
    h = s.nmpc.h
    first_s, solve_s = warm_controller(s, backend_factory, say=say)
    budget = h if opts.max_solve_s is None else opts.max_solve_s
    if solve_s > budget:
        raise TakeoffRefused(f"take-off refused: the controller's solve took {solve_s * 1e3:.1f} ms after its compile, "
                             f"expected <= {budget * 1e3:.1f} ms (one control period); nothing was armed")
    clock = VirtualClock() if opts.fast else WallClock()
    fws = make_emulators(s, robots, opts.emulation, clock) if opts.link == "sim" else []
    servers = []
    if fws and opts.emulation.transport == "udp":
        from repro.fly.emulator import UdpFirmwareServer

        servers = [UdpFirmwareServer(fw) for fw in fws]
    runner = None
    if fws and not opts.fast:
        for fw in fws:  # a real vehicle runs whether or not the ground station looks at it
            fw.start(clock)
    elif fws:  # on the virtual clock too: the vehicles move on even when nothing reads them
        runner = clock.periodic(0.01, lambda: [fw.advance_to(clock.now()) for fw in fws], name="emulated-vehicles")
    uris = [srv.uri for srv in servers] if servers else [r.uri for r in robots]
    link = poses = log = None
    plant = None
    try:
        poses = _pose_source(opts, robots, fws, clock, s.scenario.seed)
        link = SwarmLink(uris, log_blocks=(ESTIMATE_LOG,), log_period_ms=50, optional_log_blocks=(("supervisor.info",),))
        results.atomic_write_json(out / "meta.json", {
            "scenario": s.name, "source": str(s.source), "config": s.to_dict(), "seed": s.scenario.seed,
            "robots": [robot_table(r) for r in robots], "versions": results.versions(),
            "git_revision": results.git_revision(),
            "options": {"mocap": opts.mocap, "link": opts.link, "robots": opts.robots, "dry_run": opts.dry_run,
                        "fast": opts.fast, "takeoff_s": opts.takeoff_s, "mocap_latency_s": opts.mocap_latency_s},
            "controller": {"first_solve_s": first_s, "solve_s": solve_s}})
        log = FlightLog(out, [r.name for r in robots], 1.0 / h)
        sup = Supervisor(len(robots), opts.safety or safety_limits(s), [r.land_battery_v for r in robots])
        plant = CrazyfliePlant(robots, link, poses, clock, h, s.model.params(), log, sup, opts.limits,
                               dry_run=opts.dry_run, takeoff_s=opts.takeoff_s, charge_compute=opts.charge_compute,
                               timing=lambda lk=link: timing_statement(s, solve_s, opts.mocap_latency_s, lk))
        link = poses = log = None  # the plant owns and closes them now
        sigs.plant = plant
        keys = opts.keys if opts.keys is not None else (sys.stdin if sys.stdin is not None and sys.stdin.isatty()
                                                        else None)
        if keys is not None:
            threading.Thread(target=_read_keys, args=(keys, lambda: sigs.plant, say), daemon=True,
                             name="flight-keys").start()
        try:
            res = simulate(s, backend_factory, plant=plant, progress=progress)
        except (FlightEnded, FlightAborted) as exc:
            return FlightResult(out, False, str(exc), None, fws)
        # frame k + 1 is the read ending tick k, the replay counts its start from the first frame, and the
        # formation's first state is the read ending tick formation_start_k - 1
        results.atomic_write_text(out / "replay.toml",
                                  replay_config_text(s, robots, (plant.formation_start_k - 1) * h))
        summary = analysis.summarize(s, res)
        results.save_run(out / "run", res, s, summary=summary, extra={"flight": str(out)})
        return FlightResult(out, True, f"{s.name}: flew {len(res.t) - 1} ticks", res, fws)
    finally:
        sigs.plant = None
        for obj in (log, link, poses):
            if obj is not None:
                obj.close()
        from repro.fly import emulator

        if runner is not None:
            runner.stop()
        for fw in fws:
            fw.stop()
            emulator.unregister(fw)
        for srv in servers:
            srv.close()


#: the log block of every vehicle: battery and the on-board estimate (5 floats: within a block's 26 bytes)
ESTIMATE_LOG = ("pm.vbat", "stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "stateEstimate.yaw")


def timing_statement(s: Scenario, solve_s: float, mocap_latency_s: float, link) -> tuple[str, float]:
    """The delays of the loop against the model's ``nmpc.input_delay``: the measured solve, the declared
    motion-capture latency and the radio's one-way latency (half cflib's p95 round trip, when measured).
    Returns the statement and the total [s]."""
    rtt = [v for v in link.latency_ms if v is not None]
    radio = max(rtt) / 2e3 if rtt else None
    total = solve_s + mocap_latency_s + (radio or 0.0)
    radio_txt = f"{radio * 1e3:.1f} ms" if radio is not None else "not measured"
    return (f"nmpc.input_delay = {s.nmpc.input_delay * 1e3:.1f} ms in the model; measured solve {solve_s * 1e3:.1f} ms"
            f" + declared mocap latency {mocap_latency_s * 1e3:.1f} ms + radio one way {radio_txt} = "
            f"{total * 1e3:.1f} ms"), total
