"""``repro trace RUN --uav I --out DIR``: the vehicle-trace figure of one UAV of a saved run (docs/vehicle.md).

Reads only the run directory (run.npz + meta.json, :func:`repro.io.results.load_run`; the scenario from the
config the run recorded) and writes ``DIR/trace_<scenario>_uav<I>.{png,pdf}``
(:func:`repro.plotting.vehicle.vehicle_trace`). Fly the run with ``--set sim.trace=true`` on a plant that
reports telemetry (``[plant] kind = "rotorpy"``).
"""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("trace", help="plot tilt, thrust, rotor saturation and the obstacle row of one UAV of a run")
    p.add_argument("run", help="run directory written by `repro simulate` (with sim.trace = true)")
    p.add_argument("--uav", type=int, required=True, help="UAV id (1-based)")
    p.add_argument("--out", required=True, help="directory for the figure")
    p.add_argument("--from", dest="t0", type=float, default=None, help="start of the time axis [s]")
    p.add_argument("--to", dest="t1", type=float, default=None, help="end of the time axis [s]")
    p.set_defaults(func=run)


def run(args) -> int:
    from repro.io.config import scenario_from_dict
    from repro.io.results import load_run
    from repro.plotting import style
    from repro.plotting.vehicle import vehicle_trace

    res, meta = load_run(args.run)
    s = scenario_from_dict(meta["config"], source=f"{args.run}/meta.json")
    t_range = None
    if args.t0 is not None or args.t1 is not None:
        t_range = (res.t[0] if args.t0 is None else args.t0, res.t[-1] if args.t1 is None else args.t1)
    plot = vehicle_trace(s, res, args.uav, t_range)
    paths = style.save(plot.figure, args.out, f"trace_{s.name}_uav{args.uav}", close=True)
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
