"""Pre-flight checks of ``repro fly``: each returns the lines that refuse the take-off (empty: pass).

Pure functions of what the ground station measured; :class:`repro.fly.plant.CrazyfliePlant` gathers
the measurements, runs them in order, and refuses with the first failing check's lines:

1. :func:`standing` -- each vehicle's motion-capture pose: near its assigned start (a swapped pair of
   vehicles), upright and at floor height (a Y-up stream, a rigid body defined on its side), its yaw
   near the start yaw of the model (0: the scenario's initial state);
2. :func:`firmware` -- the CRTP protocol version, with the robot's yaw-rate sign checked against the
   sign that version's firmware uses (:data:`YAW_RATE_SIGN_BY_PROTOCOL`), and the parameters the flight
   sets (estimator, Kalman reset, high-level commander);
3. the batteries (:func:`repro.fly.supervisor.battery_check`);
4. :func:`estimator` -- after the on-board Kalman filter was reset at the motion-capture pose and fed
   extpose for a while, its estimate (``stateEstimate.x/y/z/yaw``) must agree with motion capture:
   this checks the whole extpose path (units, quaternion order w-last, the firmware's yaw sign).

Swapped rigid-body *names* (the body called cf1 carries cf2's radio) cannot be seen from poses at
rest; the take-off catches them (:mod:`repro.fly.streamer`: vehicles rise one after the other, and the
body that rises must be the one commanded).
"""

from __future__ import annotations

import math

import numpy as np

from repro.fly.supervisor import angle_diff_deg, tilt_deg, yaw_deg

#: standing checks: horizontal distance to the assigned start [m], floor height band [m], tilt [deg], yaw [deg]
START_TOLERANCE_M = 0.2
FLOOR_Z_M = (-0.05, 0.10)
UPRIGHT_DEG = 10.0
START_YAW_DEG = 20.0
#: estimator check: position [m] and yaw [deg] agreement of the on-board estimate with motion capture
ESTIMATE_TOLERANCE_M = 0.05
ESTIMATE_YAW_DEG = 5.0

#: cflib ``send_setpoint(yawrate)`` -> model psi_dot sign, by CRTP protocol version. Every stored
#: crazyflie-firmware attitude controller integrates the legacy setpoint's yaw rate as
#: ``attitudeDesired.yaw -= attitudeRate.yaw * dt`` (controller_pid.c): a positive yawrate turns the
#: vehicle clockwise seen from above, the opposite of the model's psi_dot > 0, hence -1. A protocol
#: outside this table is refused until a sign check (``--check-signs``) has been run on it and the
#: table extended.
YAW_RATE_SIGN_BY_PROTOCOL = {v: -1.0 for v in range(4, 13)}
#: parameters the flight sets on every vehicle (estimator selection and reset, extpose trust)
REQUIRED_PARAMS = ("stabilizer.estimator", "kalman.resetEstimation", "kalman.initialX", "kalman.initialY",
                   "kalman.initialZ", "kalman.initialYaw")
#: the Kalman estimator's index in ``stabilizer.estimator`` (1 complementary, 2 Kalman)
KALMAN = 2


def standing(names: list[str], poses: list, starts: np.ndarray) -> list[str]:
    """Lines refusing the take-off for the poses (p (3,), q (4,) w-first, or None) of vehicles ``names``
    that should stand below ``starts`` (n, 3) [m]."""
    out = []
    starts = np.asarray(starts, float)
    for i, (name, pose) in enumerate(zip(names, poses, strict=True)):
        if pose is None:
            out.append(f"UAV {i + 1} ({name}): no motion-capture pose; expected the rigid body {name!r} in view")
            continue
        p, q = np.asarray(pose.p, float), np.asarray(pose.q, float)
        tilt = tilt_deg(q)
        if tilt > UPRIGHT_DEG:
            out.append(f"UAV {i + 1} ({name}): tilted {tilt:.0f} deg, expected upright (<= {UPRIGHT_DEG:g} deg; a Y-up "
                       "stream or a rigid body defined on its side?)")
            continue
        if not FLOOR_Z_M[0] <= p[2] <= FLOOR_Z_M[1]:
            out.append(f"UAV {i + 1} ({name}): z = {p[2]:.3f} m, expected on the floor ({FLOOR_Z_M[0]:g}..{FLOOR_Z_M[1]:g}"
                       " m; a Y-up stream, or not in the metre units of a z-up frame?)")
            continue
        d = float(np.linalg.norm(p[:2] - starts[i, :2]))
        if d > START_TOLERANCE_M:
            near = [names[j] for j in range(len(names)) if j != i
                    and np.linalg.norm(p[:2] - starts[j, :2]) <= START_TOLERANCE_M]
            hint = f" (that is {near[0]}'s start: swapped vehicles?)" if near else ""
            out.append(f"UAV {i + 1} ({name}): {d:.2f} m from its start {np.round(starts[i, :2], 2).tolist()}, expected "
                       f"<= {START_TOLERANCE_M:g} m{hint}")
            continue
        yaw = yaw_deg(q)
        if abs(yaw) > START_YAW_DEG:
            out.append(f"UAV {i + 1} ({name}): yaw {yaw:.0f} deg, expected facing +x (|yaw| <= {START_YAW_DEG:g} deg; "
                       "a rigid body defined with another front, or a flipped marker set?)")
    return out


#: ``supervisor.info`` bit of a locked firmware (supervisor.c; cflib's ``BIT_IS_LOCKED``)
SUPERVISOR_LOCKED_BIT = 6


def firmware(names: list[str], protocols: list[int], yaw_signs: list[float], missing_params: list[list[str]],
             supervisor_info: list | None = None) -> list[str]:
    """Lines refusing the take-off for the firmware's protocol versions, the robots' yaw-rate signs, the
    parameters each firmware lacks, and a firmware whose supervisor reports it locked (``supervisor.info``,
    None where the firmware does not log it)."""
    out = []
    info = supervisor_info if supervisor_info is not None else [None] * len(names)
    for i, (name, bits) in enumerate(zip(names, info, strict=True)):
        if bits is not None and int(bits) >> SUPERVISOR_LOCKED_BIT & 1:
            out.append(f"UAV {i + 1} ({name}): its firmware is locked (an emergency stop, or the previous flight's "
                       "emergency-stop watchdog); expected a vehicle power-cycled since")
    for i, (name, v, sign, missing) in enumerate(zip(names, protocols, yaw_signs, missing_params, strict=True)):
        want = YAW_RATE_SIGN_BY_PROTOCOL.get(v)
        if want is None:
            out.append(f"UAV {i + 1} ({name}): CRTP protocol version {v}, expected one of "
                       f"{min(YAW_RATE_SIGN_BY_PROTOCOL)}..{max(YAW_RATE_SIGN_BY_PROTOCOL)} (run --check-signs on it "
                       "before extending repro.fly.checks.YAW_RATE_SIGN_BY_PROTOCOL)")
        elif sign != want:
            out.append(f"UAV {i + 1} ({name}): yaw_rate_sign = {sign:g}, expected {want:g} for protocol version {v}")
        if missing:
            out.append(f"UAV {i + 1} ({name}): the firmware has no parameter {missing[0]}; expected the Kalman "
                       "estimator and the high-level commander")
    return out


def estimator(names: list[str], estimates: list, poses: list) -> list[str]:
    """Lines refusing the take-off where the on-board estimate (x, y, z [m], yaw [deg], or None) disagrees
    with the motion-capture pose."""
    out = []
    for i, (name, est, pose) in enumerate(zip(names, estimates, poses, strict=True)):
        if est is None or pose is None or not all(v is not None and math.isfinite(v) for v in est):
            out.append(f"UAV {i + 1} ({name}): no on-board estimate (stateEstimate.x/y/z/yaw); expected the "
                       "Kalman estimator's log")
            continue
        d = float(np.linalg.norm(np.asarray(est[:3]) - pose.p))
        dyaw = abs(angle_diff_deg(float(est[3]), yaw_deg(pose.q)))
        if d > ESTIMATE_TOLERANCE_M or dyaw > ESTIMATE_YAW_DEG:
            out.append(f"UAV {i + 1} ({name}): on-board estimate {np.round(est[:3], 3).tolist()} m, yaw {est[3]:.1f} deg; "
                       f"motion capture {np.round(pose.p, 3).tolist()} m, yaw {yaw_deg(pose.q):.1f} deg; expected within "
                       f"{ESTIMATE_TOLERANCE_M:g} m and {ESTIMATE_YAW_DEG:g} deg (extpose not reaching the estimator?)")
    return out
