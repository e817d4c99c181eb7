"""``repro steptest CONFIG --out DIR``: an open-loop step test of the scenario's plant, for ``repro identify``.

One vehicle of the configured plant (``[plant]``, with its wind and gust) starts at hover at the
scenario's first initial position and flies a doublet on phi_ref, theta_ref and the thrust
(:class:`repro.core.identification.StepTestPlan`), sampled every ``--period`` seconds, then, from a fresh
hover, the saturation probe (:func:`repro.core.identification.saturation_probe_inputs`: +-angle_max on phi_ref)
where the plant reports its rotors. Writes ``DIR/steptest.npz`` (t, x, u, and probe_u, probe_x, probe_clipped;
no pickle) and ``DIR/meta.json`` (config, plan, versions, git revision).
"""

from __future__ import annotations

import dataclasses


def add_parser(sub):
    p = sub.add_parser("steptest", help="open-loop step test of a scenario's plant (input for `repro identify`)")
    p.add_argument("config", help="scenario TOML file; its [plant] section chooses the vehicle")
    p.add_argument("--out", required=True, help="directory to write (steptest.npz, meta.json)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, VALUE parsed as TOML (e.g. plant.kind=rotorpy)")
    p.add_argument("--include", action="append", default=[], metavar="FRAGMENT",
                   help="merge a TOML fragment over the config (e.g. the one `repro identify --toml` wrote)")
    p.add_argument("--period", type=float, default=0.01,
                   help="sample period [s] (default 0.01: RotorPy's native step; resolves a ~30 ms dead time)")
    p.add_argument("--angle-step", type=float, default=0.1, help="phi_ref / theta_ref doublet amplitude [rad]")
    p.add_argument("--thrust-step", type=float, default=1.0, help="thrust doublet amplitude [m/s^2]")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    import numpy as np

    from repro.core import identification
    from repro.errors import ConfigError
    from repro.io import results
    from repro.io.atomic import atomic_write
    from repro.io.config import load_scenario
    from repro.sim.simulate import make_plant

    s = load_scenario(args.config, overrides=args.set, include=args.include)
    if not (0 < args.period <= s.nmpc.h) or (s.plant.kind == "rotorpy" and
                                               abs(args.period / s.plant.dt - round(args.period / s.plant.dt)) > 1e-9):
        raise ConfigError(f"--period: expected a multiple of plant.dt = {s.plant.dt} s and at most nmpc.h = "
                          f"{s.nmpc.h} s, got {args.period}")
    m = s.model.params()
    for name, amp, limit in (("--angle-step", args.angle_step, m.angle_max),
                             ("--thrust-step", args.thrust_step, min(m.g - m.thrust_min, m.thrust_max - m.g))):
        if not 0 < amp <= limit:
            raise ConfigError(f"{name}: expected a value in (0, {limit:.3g}] (inside the input box), got {amp}")
    plan = identification.StepTestPlan(angle_step=args.angle_step, thrust_step=args.thrust_step)
    u = identification.step_test_inputs(plan, args.period, 1, m.g)
    x0 = np.zeros((1, 9))
    x0[0, :3] = s.scenario.initial_positions[0]
    t, x = identification.run_step_test(make_plant(s, h=args.period, n_agents=1), x0, u)
    # the saturation probe, from a fresh hover: the largest attitude step the input box allows (RotorPy's plants
    # report clipped rotor commands; the toolkit's own plant has no rotors and records no probe)
    probe_u = identification.saturation_probe_inputs(m.angle_max, args.period, m.g)
    probe = identification.run_saturation_probe(make_plant(s, h=args.period, n_agents=1), x0, probe_u)
    arrays = {"t": t, "x": x, "u": u}
    if probe is not None:
        arrays |= {"probe_u": probe_u, "probe_x": probe[0], "probe_clipped": probe[1]}
    out = Path(args.out)
    atomic_write(out / "steptest.npz", lambda fh: np.savez_compressed(fh, **arrays))
    results.atomic_write_json(out / "meta.json", {
        "kind": "steptest", "plant": s.plant.kind, "period_s": args.period, "plan": dataclasses.asdict(plan),
        "saturation_probe_rad": m.angle_max if probe is not None else None,
        "source": s.source, "config": s.to_dict(), "versions": results.versions(),
        "git_revision": results.git_revision()})
    print(f"{s.name}: step test of the {s.plant.kind} plant ({u.shape[0]} samples of {args.period} s) -> "
          f"{out / 'steptest.npz'}")
    if probe is not None:
        print(f"  saturation probe: +-{m.angle_max:g} rad on phi_ref, a rotor command clipped in "
              f"{100 * float(np.mean(probe[1] > 0)):.1f} % of its {probe_u.shape[0]} samples")
    return 0
