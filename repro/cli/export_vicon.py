"""``repro export-vicon RUN_DIR --format tracker|nexus --out FILE``: a saved run as a *simulated* Vicon log.

The run's states (h = 0.05 s) are interpolated to the mocap rate (positions: cubic Hermite of the
logged positions and velocities; Euler angles: cubic spline, then ZYX -> quaternion), Gaussian
position noise and a few occlusion gaps (0.05-0.3 s) are added, and the result is written with
subjects cf1..cfn through :func:`repro.io.vicon_write.write_vicon` (see :func:`repro.replays.simulated.simulated_log`).
Vicon files carry no comments, so label the output as simulated by its file name.
"""

from __future__ import annotations

import json


def add_parser(sub):
    p = sub.add_parser("export-vicon", help="write a saved run as a simulated Vicon Tracker/Nexus CSV")
    p.add_argument("run_dir", help="run directory written by `repro simulate` (run.npz, meta.json)")
    p.add_argument("--format", choices=("tracker", "nexus"), default="tracker",
                   help="Tracker Objects export or Nexus Segments export (default: tracker)")
    p.add_argument("--out", required=True, help="CSV file to write (name it as simulated, e.g. "
                   "data/simulated_hardware_tracker.csv)")
    p.add_argument("--noise-mm", type=float, default=1.0,
                   help="std of the Gaussian position noise [mm] (default 1)")
    p.add_argument("--gaps", type=int, default=3, help="number of occlusion gaps of 0.05-0.3 s (default 3)")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise and gap generator (default 0)")
    p.add_argument("--rate", type=float, default=100.0, help="mocap frame rate [Hz] (default 100)")
    p.add_argument("--lead-in", type=float, default=0.0, metavar="S",
                   help="seconds of hover at the initial state before the run (real logs start before the "
                   "formation flight; default 0)")
    p.add_argument("--resolution-mm", type=float, default=1e-3,
                   help="round positions to this [mm] before writing (default 0.001; keeps the file small)")
    p.set_defaults(func=run)


def run(args) -> int:
    from repro.io.paths import output_file
    from repro.replays.simulated import export_run_to_vicon

    output_file(args.out, "--out")
    info = export_run_to_vicon(args.run_dir, args.out, format=args.format, noise_mm=args.noise_mm,
                               n_gaps=args.gaps, seed=args.seed, rate_hz=args.rate,
                               resolution_mm=args.resolution_mm, lead_in_s=args.lead_in)
    print(f"wrote simulated Vicon {args.format} log {info['file']} ({info['frames']} frames, "
          f"{len(info['subjects'])} subjects)")
    print(json.dumps({k: info[k] for k in ("scenario", "digest", "seed", "noise_mm", "lead_in_s", "gaps",
                                                       "git_revision")},
                     indent=1))
    return 0
