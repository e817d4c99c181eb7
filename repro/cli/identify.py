"""``repro identify DIR [--toml FILE]``: fit the NMPC's model to a step test or a saved run.

``DIR`` is a ``repro steptest`` directory (steptest.npz) or a ``repro simulate`` run directory
(run.npz: its commanded inputs and true states). Fits dead time, tau and K per attitude axis, the
thrust lag and the drag by least squares (:func:`repro.core.identification.identify`), prints the
parameters with the fit quality, and writes a TOML fragment for a vehicle config with ``--toml``.
"""

from __future__ import annotations

import json


def add_parser(sub):
    p = sub.add_parser("identify", help="fit dead time, tau, K, thrust lag and drag to a step test or a run")
    p.add_argument("record", help="directory with steptest.npz (repro steptest) or run.npz (repro simulate)")
    p.add_argument("--toml", help="write the identified [model] / [nmpc] values as a TOML fragment to this file")
    p.add_argument("--control-period", type=float, default=0.05, metavar="H",
                   help="the NMPC's step nmpc.h [s] (default 0.05): the speed margin covers the velocity the model "
                        "mispredicts over H plus the dead time")
    p.set_defaults(func=run)


def _load(record):
    from pathlib import Path

    import numpy as np

    from repro.errors import DataFormatError

    root = Path(record)
    for name in ("steptest.npz", "run.npz"):
        path = root / name
        if path.is_file():
            try:
                with np.load(path, allow_pickle=False) as data:
                    missing = [k for k in ("t", "x", "u") if k not in data.files]
                    if missing:
                        raise DataFormatError(f"{path}: expected arrays t, x, u; missing {missing}")
                    return path, data["t"], data["x"], data["u"]
            except (OSError, ValueError) as exc:
                if isinstance(exc, DataFormatError):
                    raise
                raise DataFormatError(f"{path}: not a readable .npz record ({exc})") from None
    raise DataFormatError(f"{root}: expected a directory with steptest.npz (repro steptest) or run.npz "
                          f"(repro simulate)")


def run(args) -> int:
    from repro.core import identification
    from repro.errors import ConfigError
    from repro.io.atomic import atomic_write_text

    if not 0 < args.control_period <= 10.0:
        raise ConfigError(f"--control-period: expected a control step in (0, 10] s, got {args.control_period}")
    path, t, x, u = _load(args.record)
    fit = identification.identify(t, x, u)
    dead = 0.5 * (fit.phi.dead_time + fit.theta.dead_time)
    err = identification.velocity_prediction_error(t, x, u, identification.model_params(fit), dead,
                                                   args.control_period + dead)
    margin = (identification.speed_margin(*err), *err)
    print(f"identified from {path} ({fit.samples} vehicle-samples, h = {t[1] - t[0]:.4g} s)")
    for name in ("phi", "theta"):
        a = getattr(fit, name)
        print(f"  {name:5s}: dead time {1e3 * a.dead_time:6.1f} ms  tau {1e3 * a.tau:6.1f} ms  K {a.gain:.4f}  "
              f"fit RMS {a.rms:.2e} rad  R^2 {a.r2:.4f}")
    print(f"  thrust lag tau_T {1e3 * fit.thrust_tau:.1f} ms  drag [{', '.join(f'{d:.4f}' for d in fit.drag)}] 1/s  "
          f"velocity fit RMS {fit.velocity_rms:.2e} m/s  R^2 {fit.velocity_r2:.4f}")
    print(f"  velocity mispredicted over h + dead time = {args.control_period + dead:.4g} s: horizontal "
          f"{err[0]:.4f}, vertical {err[1]:.4f} m/s -> speed_margin {margin[0]:.4g} m/s")
    if args.toml:
        atomic_write_text(args.toml, identification.toml_fragment(fit, str(path), margin))
        print(f"wrote {args.toml}")
    else:
        print(json.dumps({**fit.as_dict(), "speed_margin_m_s": margin[0], "velocity_error_m_s": list(err)}, indent=1))
    return 0
