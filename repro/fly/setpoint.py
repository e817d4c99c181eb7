"""The command mapper: NMPC input (T, phi_ref, theta_ref, psi_dot_ref) -> Crazyflie attitude setpoint.

This module is the one place that owns the conversion from the toolkit's model to the Crazyflie's
attitude mode, ``cflib``'s ``Commander.send_setpoint(roll [deg], pitch [deg], yawrate [deg/s],
thrust [uint16])``. Pure: no I/O, no cflib import.

Sign convention (owned here and nowhere else):

- model ``phi > 0`` (rotation about body +x, thrust tilted toward -y) -> cflib ``roll = +deg(phi)``;
- model ``theta > 0`` (thrust tilted toward +x, nose down) -> cflib ``pitch = +deg(theta)``: a
  positive cflib pitch is nose down, acceleration toward body +x. cflib then *negates* the pitch
  when it packs the packet, so the byte on the wire is ``-deg(theta)`` (:func:`commander_payload`);
- model ``psi_dot > 0`` (counter-clockwise seen from above, z up) -> cflib ``yawrate =
  yaw_rate_sign * deg(psi_dot)``. The firmware's sign of this axis has flipped between firmware
  versions, so it is a per-robot setting, checked on hardware with ``repro fly --check-signs``.

Thrust: the model's T is a mass-specific thrust [m/s^2]; the vehicle takes a motor command
c in 0..65535. A per-robot :class:`ThrustMap` holds a motor fit F(c) [N] (total, four motors) and the
measured hover trim c_hover; the fit is rescaled so that T = g maps exactly to c_hover (two published
fits for the same 34 g vehicle put hover 15 % apart, so the fit alone is not trusted):
``F_fit(c) = T * F_fit(c_hover) / g``, solved for c. The firmware treats c < 1000 as zero and clamps
at 60000; in flight the command is kept in ``[thrust_min, thrust_max]``.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

#: firmware facts (crazyflie-firmware): thrust below this is treated as zero; above THRUST_CLAMP is clamped
THRUST_DEAD = 1000
THRUST_CLAMP = 60000
#: cflib's full-scale motor command
THRUST_FULL_SCALE = 65535
#: sign from model angle to the argument of cflib's send_setpoint (see the module docstring)
ROLL_TO_CFLIB = 1.0
PITCH_TO_CFLIB = 1.0
#: cflib negates pitch when packing (Commander.send_setpoint: struct.pack('<fffH', roll, -pitch, ...))
CFLIB_PITCH_ON_WIRE = -1.0
#: CRTP port of the attitude commander and the layout of its payload
COMMANDER_PORT = 3
COMMANDER_FORMAT = "<fffH"


@dataclass(frozen=True)
class ThrustMap:
    """Motor command <-> total thrust of one vehicle.

    Parameters
    ----------
    mass_kg : float
        Vehicle mass [kg].
    coeffs : (a0, a1, a2)
        Total thrust fit F(c) = a0 + a1 c + a2 c^2 [N] with c = command / 65535 in [0, 1]; must be
        increasing on [0, 1].
    hover_trim : int or None
        Measured motor command at hover; None trusts the fit (only for emulation or a first hover).
    """

    mass_kg: float = 0.034
    coeffs: tuple[float, float, float] = (0.0, 0.0, 0.743)
    hover_trim: int | None = None

    def force(self, command) -> np.ndarray:
        """Fitted total thrust F(c) [N] of motor command(s) ``command`` (0..65535)."""
        c = np.asarray(command, dtype=float) / THRUST_FULL_SCALE
        a0, a1, a2 = self.coeffs
        return a0 + a1 * c + a2 * c * c

    def command(self, accel_mps2: float, g: float) -> float:
        """Motor command (float, unclamped) giving mass-specific thrust ``accel_mps2`` [m/s^2].

        With a hover trim the fit is rescaled so that ``accel_mps2 == g`` returns the trim exactly.
        """
        target = (accel_mps2 * float(self.force(self.hover_trim)) / g if self.hover_trim is not None
                  else accel_mps2 * self.mass_kg)
        a0, a1, a2 = self.coeffs
        if a2 == 0.0:
            c = (target - a0) / a1
        else:
            disc = max(a1 * a1 - 4.0 * a2 * (a0 - target), 0.0)
            c = (-a1 + math.sqrt(disc)) / (2.0 * a2)
        return c * THRUST_FULL_SCALE

    def accel(self, command: float, g: float) -> float:
        """Inverse of :meth:`command`: mass-specific thrust [m/s^2] the map assumes for ``command``."""
        f = float(self.force(command))
        return f * g / float(self.force(self.hover_trim)) if self.hover_trim is not None else f / self.mass_kg


@dataclass(frozen=True)
class Limits:
    """Clamps applied to every flying setpoint: tilt [deg], yaw rate [deg/s], motor command range."""

    max_tilt_deg: float = 25.0
    max_yaw_rate_dps: float = 90.0
    thrust_min: int = 10001
    thrust_max: int = THRUST_CLAMP


@dataclass(frozen=True)
class Setpoint:
    """The arguments of cflib's ``Commander.send_setpoint``: roll [deg], pitch [deg] (positive = nose
    down), yaw rate [deg/s] and the motor command (uint16)."""

    roll_deg: float
    pitch_deg: float
    yawrate_dps: float
    thrust: int


def to_setpoint(u, thrust_map: ThrustMap, limits: Limits, *, yaw_rate_sign: float, g: float,
                zero_thrust: bool = False) -> Setpoint:
    """Map one NMPC input ``u`` (4,) = [T m/s^2, phi_ref rad, theta_ref rad, psi_dot_ref rad/s].

    Angles are clamped to ``limits.max_tilt_deg`` each, the yaw rate to ``limits.max_yaw_rate_dps``,
    the motor command to ``[thrust_min, thrust_max]`` (a non-positive or non-finite T gives 0).
    ``zero_thrust=True`` (``--dry-run``) sends the same angles with motor command 0.
    """
    T, phi, theta, psi_dot = (float(v) for v in u)
    tilt = limits.max_tilt_deg
    roll = float(np.clip(ROLL_TO_CFLIB * math.degrees(phi), -tilt, tilt)) if math.isfinite(phi) else 0.0
    pitch = float(np.clip(PITCH_TO_CFLIB * math.degrees(theta), -tilt, tilt)) if math.isfinite(theta) else 0.0
    yr = yaw_rate_sign * math.degrees(psi_dot) if math.isfinite(psi_dot) else 0.0
    yr = float(np.clip(yr, -limits.max_yaw_rate_dps, limits.max_yaw_rate_dps))
    if zero_thrust or not math.isfinite(T) or T <= 0.0:
        thrust = 0
    else:
        thrust = int(round(np.clip(thrust_map.command(T, g), limits.thrust_min, limits.thrust_max)))
    return Setpoint(roll, pitch, yr, thrust)


def commander_payload(sp: Setpoint) -> bytes:
    """The 14-byte payload cflib puts on the wire for ``sp`` (CRTP port 3, channel 0): float32 roll,
    float32 ``-pitch`` (cflib's negation), float32 yaw rate, uint16 thrust, little endian."""
    return struct.pack(COMMANDER_FORMAT, sp.roll_deg, CFLIB_PITCH_ON_WIRE * sp.pitch_deg, sp.yawrate_dps,
                       sp.thrust)
