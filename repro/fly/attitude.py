"""Model attitude <-> motion-capture quaternion, through scipy's ``Rotation``.

The model's attitude is ZYX Euler angles (phi, theta, psi), R = Rz(psi) Ry(theta) Rx(phi); motion
capture gives unit quaternions, here scalar first (w, x, y, z) as everywhere in the toolkit. Kept
apart from :mod:`repro.replays.pipeline` (which holds the same conversions) because that module imports
pandas and scipy.signal, seconds of start-up on every flight and emulated vehicle.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def quaternion_from_euler(angles) -> np.ndarray:
    """(w, x, y, z), w >= 0, of ZYX Euler angles ``(phi, theta, psi)`` [rad], shape (..., 3) -> (..., 4)."""
    a = np.asarray(angles, float)
    q = Rotation.from_euler("ZYX", a[..., ::-1].reshape(-1, 3)).as_quat()[:, [3, 0, 1, 2]]
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(a.shape[:-1] + (4,))


def euler_from_quaternion(q) -> np.ndarray:
    """ZYX Euler angles ``(phi, theta, psi)`` [rad] of quaternions (w, x, y, z), shape (..., 4) -> (..., 3)."""
    q = np.asarray(q, float)
    e = Rotation.from_quat(q.reshape(-1, 4)[:, [1, 2, 3, 0]]).as_euler("ZYX")[:, ::-1]
    return e.reshape(q.shape[:-1] + (3,))
