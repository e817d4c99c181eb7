"""``repro fly SCENARIO --mocap ... --link ... --out DIR``: fly the scenario's formation on Crazyflies.

Real vehicles (``--link radio|udp`` with ``--robots ROBOTS.toml`` and a motion-capture system) or
emulated ones (``--link sim``: a fake firmware per UAV behind cflib's own packet code). The log is
written as the flight goes (docs/hardware.md lists the files and the hardware checklist).
``--check-signs`` is the props-off sign check instead of a flight.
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
                   help="props off: command each axis in turn and print stabilizer.* and ctrltarget.* read back")
    p.add_argument("--fast", action="store_true", help="emulated vehicles on a virtual clock (no waiting)")
    p.add_argument("--takeoff-s", type=float, default=3.0, help="take-off duration [s]")
    p.add_argument("--out", help="flight directory (created; must not hold a flight log); required unless "
                   "--check-signs")
    p.set_defaults(func=run)


def run(args) -> int:
    import json

    from repro.fly.flight import FlightOptions, fly
    from repro.io.config import load_scenario

    s = load_scenario(args.scenario)
    opts = FlightOptions(mocap=args.mocap, link=args.link, robots=args.robots, dry_run=args.dry_run,
                         fast=args.fast, mocap_host=args.mocap_host, takeoff_s=args.takeoff_s)
    if args.check_signs:
        from repro.fly.signs import check_signs

        for line in check_signs(s, opts):
            print(line)
        return 0
    if not args.out:
        from repro.errors import ConfigError

        raise ConfigError("--out: expected the flight directory to write the log to")
    from repro.io.paths import output_dir

    output_dir(args.out, "--out")  # --dry-run flies the same path: zero thrust is its only difference
    res = fly(s, args.out, opts)
    print(f"{res.message}; log in {res.out_dir}")
    if not res.completed:
        return 1
    from repro.core import analysis

    summary = analysis.summarize(s, res.result)
    print(json.dumps({k: summary.get(k) for k in ("min_dij", "min_dim", "final_eps_f_per_edge", "final_max_eps_v",
                                                  "failed_solves")}, indent=1))
    return 0
