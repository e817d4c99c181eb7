"""``repro fly --check-signs``: the props-off sign check of every vehicle.

With the propellers removed, each axis is commanded in turn through the same mapper and link as a
flight (thrust 0: the motors stay off) and the firmware's view is read back: ``ctrltarget.*`` (the
setpoint the controller received) and ``stabilizer.*`` (the estimated attitude, which moves when the
operator tilts the vehicle by hand). docs/hardware.md says what each line must show.
"""

from __future__ import annotations

import math
import time

import numpy as np

from repro.core.scenario import Scenario
from repro.fly.setpoint import Limits, to_setpoint

#: (label, model input u with thrust 0, ctrltarget variable, expected sign of it)
AXES = (("roll  phi_ref = +10 deg", [0.0, math.radians(10.0), 0.0, 0.0], "ctrltarget.roll"),
        ("pitch theta_ref = +10 deg (nose down, toward +x)", [0.0, 0.0, math.radians(10.0), 0.0], "ctrltarget.pitch"),
        ("yaw   psi_dot_ref = +30 deg/s (counter-clockwise from above)", [0.0, 0.0, 0.0, math.radians(30.0)],
         "ctrltarget.yaw"))
HOLD_S = 1.0


def check_signs(s: Scenario, opts, *, hold_s: float = HOLD_S) -> list[str]:
    """Command each axis of each vehicle for ``hold_s`` seconds [wall]; one report line per axis."""
    from repro.fly import emulator
    from repro.fly.flight import make_emulators, robots_for
    from repro.fly.link import SwarmLink

    robots = robots_for(s, opts)
    fws = make_emulators(s, robots, opts.emulation) if opts.link == "sim" else []
    g = s.model.params().g
    lines = []
    link = None
    try:
        link = SwarmLink([r.uri for r in robots], log_period_ms=50, log_blocks=(
            ("stabilizer.roll", "stabilizer.pitch", "stabilizer.yaw"),
            ("ctrltarget.roll", "ctrltarget.pitch", "ctrltarget.yaw", "pm.vbat")))
        t0 = time.perf_counter()
        for i, r in enumerate(robots):
            link.unlock(i)
            for label, u, target in AXES:
                sp = to_setpoint(np.asarray(u), r.thrust, Limits(), yaw_rate_sign=r.yaw_rate_sign, g=g)
                end = time.perf_counter() + hold_s
                while time.perf_counter() < end:
                    link.send(i, sp)
                    for fw in fws:
                        fw.advance_to(time.perf_counter() - t0)
                    time.sleep(0.02)
                got = link.value(i, target)
                want = (sp.roll_deg, sp.pitch_deg, sp.yawrate_dps)[AXES.index((label, u, target))]
                stab = ", ".join(f"{k} {link.value(i, f'stabilizer.{k}') or 0.0:+.1f}"
                                 for k in ("roll", "pitch", "yaw"))
                verdict = ("no reading" if got is None else
                           "agrees" if math.copysign(1, got) == math.copysign(1, want) and abs(got) > 1e-6
                           else "OPPOSITE SIGN")
                lines.append(f"{r.name} {label}: sent cflib {target.split('.')[1]} {want:+.1f}, firmware "
                             f"{target} = {'-' if got is None else f'{got:+.1f}'} ({verdict}); stabilizer: {stab}")
            link.send(i, to_setpoint(np.zeros(4), r.thrust, Limits(), yaw_rate_sign=r.yaw_rate_sign, g=g))
            link.notify_stop(i)
    finally:
        if link is not None:
            link.close()
        for fw in fws:
            emulator.unregister(fw)
    return lines
