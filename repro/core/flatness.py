"""Reference attitude and thrust from a desired acceleration, by differential flatness (docs/model.md#flatness).

For (1b) with ZYX rotation and body-z thrust, the specific force ``f = a + D_a v + g e3`` fixes
the thrust ``T_r = ||f||`` and, for a given yaw ``psi_r``, the roll and pitch that align
``R e3`` with ``f``. The steady state of (1c), (1d) then gives the reference inputs
``phi_ref = phi_bar / K_phi``, ``theta_ref = theta_bar / K_theta``.

Numerical core: imports only numpy and other core modules.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from repro.core.dynamics import QuadrotorParams
from repro.errors import ConfigError, ShapeError

__all__ = ["THRUST_REFS", "FlatAttitude", "flat_attitude", "reference_attitude"]

THRUST_REFS = ("g", "flat")
"""Allowed values of ``thrust_ref``: the paper's ``T_r = g`` (A4, default) or the flat ``||f||``."""


class FlatAttitude(NamedTuple):
    """Unclipped flat outputs; each field has the broadcast leading shape (...)."""

    phi: np.ndarray
    """Roll phi_bar [rad]."""
    theta: np.ndarray
    """Pitch theta_bar [rad]."""
    thrust: np.ndarray
    """Thrust magnitude ||f|| [m/s^2]."""


def flat_attitude(a, v, psi_r, params: QuadrotorParams) -> FlatAttitude:
    """Exact (unclipped) roll, pitch and thrust that realise acceleration ``a`` in (1b).

    Parameters
    ----------
    a : array_like, shape (..., 3)
        Desired acceleration [m/s^2] (``u_f[k]``).
    v : array_like, shape (..., 3)
        Velocity [m/s] (``z_v[k]``), for the drag term.
    psi_r : array_like, shape (...)
        Reference yaw [rad].
    params : QuadrotorParams

    Returns
    -------
    FlatAttitude
        ``phi = asin(-f_b,y / T)``, ``theta = atan2(f_b,x, f_b,z)``, ``thrust = ||f||`` with
        ``f_b = Rz(psi_r)^T f`` (docs/model.md#flatness).
    """
    a = np.asarray(a, dtype=float)
    v = np.asarray(v, dtype=float)
    psi_r = np.asarray(psi_r, dtype=float)
    for name, arr in (("a", a), ("v", v)):
        if arr.ndim < 1 or arr.shape[-1] != 3:
            raise ShapeError(f"flatness.flat_attitude: {name} expected shape (..., 3), got {arr.shape}")
    try:
        np.broadcast_shapes(a.shape[:-1], v.shape[:-1], psi_r.shape)
    except ValueError as e:
        raise ShapeError(
            f"flatness.flat_attitude: leading shapes of a {a.shape[:-1]}, v {v.shape[:-1]} and "
            f"psi_r {psi_r.shape} do not broadcast"
        ) from e
    force = a + params.drag_array * v
    force[..., 2] += params.g
    cp, sp = np.cos(psi_r), np.sin(psi_r)
    fb_x = cp * force[..., 0] + sp * force[..., 1]
    fb_y = -sp * force[..., 0] + cp * force[..., 1]
    fb_z = force[..., 2]
    thrust = np.linalg.norm(force, axis=-1)
    # atan2 form of asin(-f_b,y / T): well defined and accurate near |phi| = pi/2 and at T = 0.
    phi = np.arctan2(-fb_y, np.hypot(fb_x, fb_z))
    theta = np.arctan2(fb_x, fb_z)
    return FlatAttitude(phi=phi, theta=theta, thrust=thrust)


def reference_attitude(
    a, v, psi_r, params: QuadrotorParams, thrust_ref: str = "g"
) -> tuple[np.ndarray, np.ndarray]:
    """Attitude and input references of the NMPC cost, docs/model.md#flatness (A4 for the thrust).

    Parameters
    ----------
    a : array_like, shape (..., 3)
        Desired acceleration [m/s^2].
    v : array_like, shape (..., 3)
        Velocity [m/s].
    psi_r : array_like, shape (...)
        Reference yaw [rad].
    params : QuadrotorParams
    thrust_ref : {"g", "flat"}, optional
        ``"g"`` (paper, default): ``T_r = g``. ``"flat"``: ``T_r = ||f||`` clipped to
        ``[thrust_min, thrust_max]``.

    Returns
    -------
    x_att_ref : ndarray, shape (..., 3)
        ``[phi_bar, theta_bar, psi_r]``, angles clipped to ``±angle_max`` [rad].
    u_ref : ndarray, shape (..., 4)
        ``[T_r, phi_bar / K_phi, theta_bar / K_theta, 0]``.

    Raises
    ------
    ConfigError
        If ``thrust_ref`` is not one of :data:`THRUST_REFS`.

    See Also
    --------
    flat_attitude : the unclipped values.
    """
    if thrust_ref not in THRUST_REFS:
        raise ConfigError(
            f"flatness.reference_attitude: thrust_ref expected one of {list(THRUST_REFS)}, got {thrust_ref!r}"
        )
    flat = flat_attitude(a, v, psi_r, params)
    lead = flat.phi.shape
    phi = np.clip(flat.phi, -params.angle_max, params.angle_max)
    theta = np.clip(flat.theta, -params.angle_max, params.angle_max)
    x_att = np.stack([phi, theta, np.broadcast_to(np.asarray(psi_r, dtype=float), lead)], axis=-1)
    if thrust_ref == "g":
        thrust = np.full(lead, params.g)
    else:
        thrust = np.clip(flat.thrust, params.thrust_min, params.thrust_max)
    u_ref = np.stack([thrust, phi / params.k_phi, theta / params.k_theta, np.zeros(lead)], axis=-1)
    return x_att, u_ref
