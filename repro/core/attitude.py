"""The measurement path of a third-party vehicle: its quaternion state -> the model's [p, v, phi, theta, psi].

The model (eq. 1) uses ZYX Euler angles, ``R = Rz(psi) Ry(theta) Rx(phi)`` (body to world, world z up,
thrust along body z). A simulator or a motion-capture system that reports a unit quaternion is
converted here, and only here, so that the loop and the controller see one convention.

Quaternions are scalar-last ``[x, y, z, w]`` here (RotorPy's order) and rotate body vectors into the
world frame. The conversions are :mod:`repro.core.rotations` (NaN-safe wrappers on scipy's ``Rotation``,
scalar first) behind a reordering of the components; scipy's intrinsic ``"ZYX"`` axes are exactly the
product Rz(psi) Ry(theta) Rx(phi).

Numerical core: numpy/scipy only, no files, no prints.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from repro.core import rotations
from repro.errors import ShapeError

__all__ = ["euler_zyx_from_quaternion", "quaternion_from_euler_zyx", "model_state", "unwrap_yaw"]


def euler_zyx_from_quaternion(q) -> np.ndarray:
    """ZYX Euler angles ``[phi, theta, psi]`` (..., 3) [rad] of unit quaternions ``q`` (..., 4) ``[x, y, z, w]``.

    ``theta`` lies in [-pi/2, pi/2] and ``psi`` in (-pi, pi]; use :func:`unwrap_yaw` for a continuous yaw.
    """
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (4,):
        raise ShapeError(f"euler_zyx_from_quaternion: expected quaternions of shape (..., 4), got {q.shape}")
    return rotations.euler_zyx_from_quaternion(q[..., [3, 0, 1, 2]])  # a pure reordering: same numbers to scipy


def quaternion_from_euler_zyx(phi, theta, psi) -> np.ndarray:
    """Unit quaternion ``[x, y, z, w]`` (..., 4) of ``R = Rz(psi) Ry(theta) Rx(phi)`` (angles [rad], broadcast).

    scipy's own sign, not the canonical w >= 0 of :func:`repro.core.rotations.quaternion_from_euler_zyx`:
    this is the initial and commanded attitude of RotorPy vehicles, and keeping scipy's sign keeps
    their runs bit-identical to those made before the rotations module existed.
    """
    phi, theta, psi = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (phi, theta, psi)))
    zyx = np.stack([psi.ravel(), theta.ravel(), phi.ravel()], axis=-1)
    return Rotation.from_euler("ZYX", zyx).as_quat().reshape(phi.shape + (4,))


def unwrap_yaw(psi, psi_prev) -> np.ndarray:
    """The yaw ``psi`` [rad] shifted by a multiple of 2 pi to lie within pi of ``psi_prev`` (continuous yaw)."""
    psi, psi_prev = np.asarray(psi, dtype=float), np.asarray(psi_prev, dtype=float)
    return psi_prev + (psi - psi_prev + np.pi) % (2.0 * np.pi) - np.pi


def model_state(p, v, q, psi_prev=0.0) -> np.ndarray:
    """The model's state (..., 9) = [p m, v m/s, phi, theta, psi rad] from world position ``p`` (..., 3),
    world velocity ``v`` (..., 3) and body-to-world quaternion ``q`` (..., 4) ``[x, y, z, w]``.

    The yaw is unwrapped against ``psi_prev`` (..., ) so that it stays continuous over a flight.
    """
    p, v = np.asarray(p, dtype=float), np.asarray(v, dtype=float)
    if p.shape[-1:] != (3,) or v.shape[-1:] != (3,):
        raise ShapeError(f"model_state: expected p and v of shape (..., 3), got {p.shape} and {v.shape}")
    e = euler_zyx_from_quaternion(q)
    e[..., 2] = unwrap_yaw(e[..., 2], psi_prev)
    return np.concatenate([p, v, e], axis=-1)
