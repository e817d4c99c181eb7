"""``repro identify DIR [--toml FILE]``: fit the NMPC's model to a step test or a saved run.

``DIR`` is a ``repro steptest`` directory (steptest.npz) or a ``repro simulate`` run directory
(run.npz: its commanded inputs and true states). Fits dead time, tau and K per attitude axis, the
thrust lag and the drag by least squares (:func:`repro.core.identification.identify`), and the attitude as a
lag with a resonant pair (:func:`~repro.core.identification.fit_resonant`); derives the speed margin and the
obstacle and pair margins (a tube) from the model's misprediction over the record; prints it all with the fit
quality, and with ``--toml`` writes the whole vehicle fragment (``[plant]`` as the record was flown, ``[model]``,
``[nmpc]`` dead time, margins and, where the attitude rings or the step test's saturation probe clipped a rotor,
the input-rate weight), each value beside the measurement it comes from. Refuses (no fragment) when neither
attitude fit, or the thrust-lag and drag fit, explains the record, or when the record is shorter than the longest
prediction window.
"""

from __future__ import annotations

import json


MIN_VELOCITY_R2 = 0.95
"""Below this (the one-sample-ahead velocity fit of thrust lag and drag) ``repro identify`` writes no fragment:
RotorPy's PX4 SIH quadrotor at plant.dt = 0.005 s fits R^2 -0.26 (thrust lag at the 1 s bound), and the margins
derived from that model would be 0.41 m/s and 0.54 m, numbers from a model that does not describe the record."""

MIN_ATTITUDE_R2 = 0.95
"""Below this (the better of the two attitude fits, per axis) ``repro identify`` writes no fragment: measured on
RotorPy's Crazyflie brushless parameter set at plant.dt = 0.01 s (kd_att 362: its PD loop is unstable at that step),
R^2 0.64 / 0.89, a vehicle that rings at 7.6 Hz with damping 0.01; on its Crazyflie 0.99999."""


def add_parser(sub):
    p = sub.add_parser("identify", help="fit dead time, tau, K, thrust lag and drag to a step test or a run")
    p.add_argument("record", help="directory with steptest.npz (repro steptest) or run.npz (repro simulate)")
    p.add_argument("--toml", help="write the identified [model] / [nmpc] values as a TOML fragment to this file")
    p.add_argument("--control-period", type=float, default=0.05, metavar="H",
                   help="the NMPC's step nmpc.h [s] (default 0.05): the speed margin covers the velocity the model "
                        "mispredicts over H plus the dead time")
    p.add_argument("--horizon", type=int, default=10, metavar="N",
                   help="the NMPC's horizon nmpc.horizon (default 10): the position the model mispredicts over "
                        "N H plus the dead time is reported beside the tube (which covers 2 H plus the dead time)")
    p.set_defaults(func=run)


def _plant(path):
    """The ``[plant]`` table of the config the record was flown with (its meta.json), or None."""
    import json as _json

    meta = path.parent / "meta.json"
    try:
        plant = _json.loads(meta.read_text(encoding="utf-8")).get("config", {}).get("plant")
    except (OSError, ValueError, AttributeError):
        return None
    if not isinstance(plant, dict) or plant.get("kind") == "model":
        return None  # the toolkit's own plant: nothing to name
    return {k: plant[k] for k in ("kind", "airframe", "aero", "dt", "params") if k in plant}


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
                    probe = None
                    if "probe_clipped" in data.files or "probe_u" in data.files:
                        if not {"probe_clipped", "probe_u"} <= set(data.files):
                            raise DataFormatError(f"{path}: expected both probe_u and probe_clipped (the saturation "
                                                  "probe of repro steptest), found one")
                        probe = data["probe_clipped"]
                    angle = float(np.abs(data["probe_u"][..., 1]).max()) if probe is not None else None
                    return path, data["t"], data["x"], data["u"], (None if probe is None else (angle, probe))
            except (OSError, ValueError) as exc:
                if isinstance(exc, DataFormatError):
                    raise
                raise DataFormatError(f"{path}: not a readable .npz record ({exc})") from None
    raise DataFormatError(f"{root}: expected a directory with steptest.npz (repro steptest) or run.npz "
                          f"(repro simulate)")


def run(args) -> int:
    import tomllib

    import numpy as np

    from repro.core import identification
    from repro.errors import ConfigError, DataFormatError
    from repro.io.atomic import atomic_write_text

    if not 0 < args.control_period <= 10.0:
        raise ConfigError(f"--control-period: expected a control step in (0, 10] s, got {args.control_period}")
    path, t, x, u, probe = _load(args.record)
    # the fraction of the probe's samples in which a rotor command was clipped (None: no probe in the record)
    saturation = None if probe is None else (probe[0], float(np.mean(np.asarray(probe[1]) > 0)))
    if not 1 <= args.horizon <= 1000:
        raise ConfigError(f"--horizon: expected a horizon of 1..1000 steps, got {args.horizon}")
    fit = identification.identify(t, x, u)
    h = float(t[1] - t[0])
    dead = 0.5 * (fit.phi.dead_time + fit.theta.dead_time)
    model = identification.model_params(fit)
    err = identification.velocity_prediction_error(t, x, u, model, dead, args.control_period + dead)
    margin = (identification.speed_margin(*err), *err)
    # the tube covers the first stage the QP constrains (stage 2, 2 h + dead time ahead): the RTI re-plans from a
    # fresh measurement every h, so the later stages of a plan are never flown; the horizon-long misprediction
    # is reported beside it (a 0.049 m margin from it slowed the hexagon's re-forming past C8 and C15)
    window = 2 * args.control_period + dead
    long_window = args.horizon * args.control_period + dead
    span = float(t[-1] - t[0])
    if max(window, long_window, args.control_period + dead) >= span:
        raise DataFormatError(f"{path}: the record is {span:.4g} s long, shorter than the prediction window of "
                              f"{max(window, long_window):.4g} s (--horizon {args.horizon} x --control-period "
                              f"{args.control_period} + dead time); fly a longer step test or pass a shorter --horizon")
    pos = identification.position_prediction_error(t, x, u, model, dead, window)
    long_pos = identification.position_prediction_error(t, x, u, model, dead, long_window)
    tube = (window, *pos, *identification.tube_margins(pos), long_window, *long_pos)
    resonant = (identification.fit_resonant(u[..., 1], x[..., 6], h, fit.phi),
                identification.fit_resonant(u[..., 2], x[..., 7], h, fit.theta))
    print(f"identified from {path} ({fit.samples} vehicle-samples, h = {h:.4g} s)")
    worst = min((max(getattr(fit, a).r2, r.r2), a) for a, r in zip(("phi", "theta"), resonant, strict=True))
    if not worst[0] >= MIN_ATTITUDE_R2:
        raise DataFormatError(f"{path}: the attitude fit explains only R^2 = {worst[0]:.3f} of {worst[1]} (best of a lag "
                              f"and a lag with a resonant pair; at least {MIN_ATTITUDE_R2} needed): this vehicle's "
                              "attitude loop is not one the NMPC can model, no fragment written (a RotorPy parameter "
                              "set with stiff attitude gains needs a smaller plant.dt)")
    if not fit.velocity_r2 >= MIN_VELOCITY_R2:
        raise DataFormatError(f"{path}: the thrust-lag and drag fit explains only R^2 = {fit.velocity_r2:.3f} of the "
                              f"velocity changes (at least {MIN_VELOCITY_R2} needed; thrust lag "
                              f"{1e3 * fit.thrust_tau:.0f} ms): the margins would come from a model that does not "
                              "describe this vehicle, no fragment written")
    for name, r in zip(("phi", "theta"), resonant, strict=True):
        a = getattr(fit, name)
        print(f"  {name:5s}: dead time {1e3 * a.dead_time:6.1f} ms  tau {1e3 * a.tau:6.1f} ms  K {a.gain:.4f}  "
              f"fit RMS {a.rms:.2e} rad  R^2 {a.r2:.4f}")
        print(f"         lag + resonant pair: dead time {1e3 * r.dead_time:.1f} ms  tau {1e3 * r.tau:.1f} ms  "
              f"omega {r.omega:.2f} rad/s  zeta {r.zeta:.3f} ({r.frequency_hz:.2f} Hz{', rings' if r.rings else ''})  "
              f"K {r.gain:.4f}  RMS {r.rms:.2e} rad  R^2 {r.r2:.6f}")
    print(f"  thrust lag tau_T {1e3 * fit.thrust_tau:.1f} ms  drag [{', '.join(f'{d:.4f}' for d in fit.drag)}] 1/s  "
          f"velocity fit RMS {fit.velocity_rms:.2e} m/s  R^2 {fit.velocity_r2:.4f}")
    print(f"  velocity mispredicted over h + dead time = {args.control_period + dead:.4g} s: horizontal "
          f"{err[0]:.4f}, vertical {err[1]:.4f} m/s -> speed_margin {margin[0]:.4g} m/s")
    print(f"  position mispredicted over 2 h + dead time = {window:.4g} s (the first constrained stage): horizontal "
          f"{pos[0]:.4f}, vertical {pos[1]:.4f} m -> obstacle_margin {tube[3]:.4g} m pair_margin {tube[4]:.4g} m; over"
          f" N h + dead time = {long_window:.4g} s: {long_pos[0]:.4f}, {long_pos[1]:.4f} m")
    plant = _plant(path)
    if saturation is None and (plant or {}).get("kind") == "rotorpy":
        print(f"  no saturation probe in {path.name} (a run, or a step test of an older version): the rate weight "
              "follows the ringing only; `repro steptest` records the probe")
    if saturation is not None:
        print(f"  saturation probe: +-{saturation[0]:g} rad on phi_ref, a rotor command clipped in "
              f"{100 * saturation[1]:.1f} % of its samples")
    fragment = identification.toml_fragment(fit, str(path), margin, plant=plant, tube=tube, resonant=resonant,
                                            saturation=saturation)
    if args.toml:
        atomic_write_text(args.toml, fragment)
        print(f"wrote {args.toml}")
    else:
        print(json.dumps({**fit.as_dict(), "speed_margin_m_s": margin[0], "velocity_error_m_s": list(err),
                          "position_error_m": list(pos), "position_error_horizon_m": list(long_pos),
                          "obstacle_margin_m": tube[3], "pair_margin_m": tube[4],
                          "resonant": [r.__dict__ for r in resonant],
                          "saturation_probe": None if saturation is None else
                          {"angle_rad": saturation[0], "clipped_fraction": saturation[1]},
                          "speed_window_s": args.control_period + dead, "tube_window_s": window,
                          "horizon_window_s": long_window,
                          "du_diag": "du_diag" in tomllib.loads(fragment).get("nmpc", {})}, indent=1))
    return 0
