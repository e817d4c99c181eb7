"""``repro fly SCENARIO --mocap ... --link ... --out DIR``: fly the scenario's formation on Crazyflies.

Real vehicles (``--link radio|udp`` with ``--robots ROBOTS.toml`` and a motion-capture system) or
emulated ones (``--link sim``: a fake firmware per UAV behind cflib's own packet code). The log is
written as the flight goes (docs/hardware.md lists the files and the hardware checklist).
``--check-signs`` is the sign check instead of a flight (``--props-on``: with the measured response).

During a flight: Ctrl-C (or SIGTERM) lands every vehicle, closed loop on board, and the command returns
once all are down; a second Ctrl-C while they land is ignored. ``e`` then Enter stops every motor at
once (emergency stop); ``l`` then Enter lands every vehicle.
"""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("fly", help="fly a scenario on Crazyflies (real, or emulated with --link sim)")
    p.add_argument("scenario", help="scenario TOML file (e.g. configs/fly/triangle.toml)")
    p.add_argument("--robots", help="ROBOTS.toml: subject name, UAV id, cflib URI and thrust map per vehicle "
                   "(default with --link sim: one emulated vehicle per UAV)")
    p.add_argument("--mocap", required=True, help="pose source: vicon, optitrack, qualisys, vrpn, replay:LOG.csv "
                   "(a Vicon CSV streamed as live) or sim (the emulated vehicles)")
    p.add_argument("--mocap-host", default="localhost", help="motion-capture server address")
    p.add_argument("--link", required=True, choices=["radio", "udp", "sim"], help="how to reach the vehicles")
    p.add_argument("--dry-run", action="store_true", help="zero thrust on every setpoint, everything else live")
    p.add_argument("--check-signs", action="store_true",
                   help="props off: command each axis in turn and compare the firmware's decoded setpoint "
                   "(ctrltarget.*) with its convention; exit 1 unless every axis agrees")
    p.add_argument("--props-on", action="store_true",
                   help="with --check-signs: also fly each vehicle (props on) and measure each axis' response by "
                   "motion capture (docs/hardware.md, step 5)")
    p.add_argument("--sim-vehicle", choices=["model", "rotorpy"], default="model",
                   help="with --link sim: the emulated vehicles' dynamics, the toolkit's model or RotorPy's Crazyflie "
                   "(a vehicle this toolkit did not write; needs the [vehicle] extra)")
    p.add_argument("--fast", action="store_true", help="emulated vehicles on a virtual clock (no waiting)")
    p.add_argument("--takeoff-s", type=float, default=3.0, help="on-board take-off duration [s], in (0, 30]")
    p.add_argument("--mocap-latency-ms", type=float, default=5.0,
                   help="the motion-capture system's declared latency [ms] (it enters the pre-flight timing statement)")
    p.add_argument("--out", help="flight directory (created; must not hold a flight log); required unless "
                   "--check-signs")
    p.epilog = ("During a flight: Ctrl-C or SIGTERM lands every vehicle (on board, closed loop) and returns when all "
                "are down; a second Ctrl-C while landing is ignored. 'e' + Enter: emergency stop of every motor; "
                "'l' + Enter: land every vehicle. Exit status 0: flown to the end; 1: ended early (the log says "
                "why) or nothing flew; 2: refused (one line).")
    p.set_defaults(func=run)


def run(args) -> int:
    import json

    from repro.errors import ConfigError
    from repro.fly.flight import Emulation, FlightOptions, fly
    from repro.io.config import load_scenario
    from repro.io.paths import output_dir

    s = load_scenario(args.scenario)
    if args.sim_vehicle != "model" and args.link != "sim":
        raise ConfigError(f"--sim-vehicle {args.sim_vehicle}: emulated dynamics need --link sim, "
                          f"got --link {args.link}")
    opts = FlightOptions(mocap=args.mocap, link=args.link, robots=args.robots, dry_run=args.dry_run,
                         fast=args.fast, mocap_host=args.mocap_host, takeoff_s=args.takeoff_s,
                         mocap_latency_s=args.mocap_latency_ms / 1e3,
                         emulation=Emulation(firmware={"vehicle": args.sim_vehicle}))
    if args.check_signs:
        from repro.fly.signs import check_signs

        lines = check_signs(s, opts, props_on=args.props_on)
        for line in lines:
            print(line.text)
        bad = [ln for ln in lines if ln.verdict != "agrees"]
        print(f"sign check: {len(lines) - len(bad)} of {len(lines)} lines agree"
              + ("" if not bad else "; do not fly: " + ", ".join(f"{ln.robot} {ln.stage} {ln.axis}" for ln in bad)))
        return 1 if bad else 0
    if not args.out:
        raise ConfigError("--out: expected the flight directory to write the log to")
    if args.link == "sim" and not args.fast:
        _check_real_time(s, args.sim_vehicle)
    output_dir(args.out, "--out")  # --dry-run flies the same path: zero thrust is its only difference
    res = fly(s, args.out, opts)
    print(f"{res.message}; log in {res.out_dir}")
    if not res.completed:
        return 1
    if not args.dry_run and (grounded := nothing_flew(s, res.out_dir)):
        print(f"repro fly: FAILED: {grounded}; the scenario ran on vehicles that did not fly (events.csv)")
        return 1
    lag = max((fw.lag_s for fw in res.emulators), default=0.0)
    if not args.fast and lag > MAX_EMULATION_LAG_S:
        print(f"repro fly: FAILED: the emulated vehicles fell {lag:.2f} s behind the wall clock (expected at most "
              f"{MAX_EMULATION_LAG_S:g} s): not a real-time rehearsal; use --fast, fewer vehicles or "
              "--sim-vehicle model")
        return 1
    from repro.core import analysis

    summary = analysis.summarize(s, res.result)
    print(json.dumps({k: summary.get(k) for k in ("min_dij", "min_dim", "final_eps_f_per_edge", "final_max_eps_v",
                                                  "failed_solves")}, indent=1))
    return 0


#: a vehicle "flew" when it reached this fraction of its initial height above the floor
FLEW_FRACTION = 0.5
#: a wall-clock rehearsal whose emulated vehicles fell further behind the clock than this [s] is not real time
MAX_EMULATION_LAG_S = 0.1


def nothing_flew(s, out_dir) -> str | None:
    """Which vehicles never reached ``FLEW_FRACTION`` of their initial height in the log, as one clause (None:
    all flew). A formation "flown" on vehicles still on the floor is a failure, not a flight."""
    import json
    from pathlib import Path

    import numpy as np

    from repro.fly.flightlog import max_altitudes

    heights = max_altitudes(out_dir)
    z0 = np.asarray(s.scenario.initial_positions, float)[:, 2]
    robots = json.loads((Path(out_dir) / "meta.json").read_text())["robots"]
    low = []
    for r in robots:
        z, got = z0[r["uav"] - 1], heights.get(r["name"], float("nan"))
        if not got >= FLEW_FRACTION * z:
            low.append(f"{r['name']} reached {got:.2f} m of its {z:.2f} m")
    return "; ".join(low) or None


#: a wall-clock rehearsal is refused when the emulated physics would take more than this share of real time
MAX_PHYSICS_LOAD = 0.5


def _check_real_time(s, vehicle: str) -> None:
    """Refuse a wall-clock rehearsal whose emulated vehicles cannot keep real time on this machine."""
    from repro.errors import ConfigError
    from repro.fly import emulator

    cost = emulator.physics_cost(s.model.params(), vehicle)
    load = s.n_agents * cost / emulator.PHYSICS_DT
    if load > MAX_PHYSICS_LOAD:
        raise ConfigError(f"--sim-vehicle {vehicle}: {s.n_agents} emulated vehicles need "
                          f"{s.n_agents * cost * 1e3:.1f} ms "
                          f"of physics per {emulator.PHYSICS_DT * 1e3:g} ms on this machine ({load:.0%} of real time, "
                          f"expected at most {MAX_PHYSICS_LOAD:.0%}); a wall-clock rehearsal would fall behind: "
                          "add --fast, or use --sim-vehicle model")
