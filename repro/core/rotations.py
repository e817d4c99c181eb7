"""Rotations: thin NaN-safe wrappers on :class:`scipy.spatial.transform.Rotation` in the toolkit's conventions.

Conventions (used by the model, the Vicon reader and the replay):

- quaternions are scalar first, ``(w, x, y, z)``, unit norm, rotating body vectors into the world frame;
  every quaternion returned here is canonical, ``w >= 0`` (q and -q are the same rotation);
- the model's attitude is ZYX Euler angles ``(phi, theta, psi)`` with R = Rz(psi) Ry(theta) Rx(phi)
  (:func:`repro.core.dynamics.rotation_zyx`), which is scipy's intrinsic ``"ZYX"`` sequence read backwards;
- a rotation vector (Vicon's "helical" angles) is axis times angle [rad];
- Euler ``XYZ`` angles ``(rx, ry, rz)`` mean R = Rx(rx) Ry(ry) Rz(rz), scipy's intrinsic ``"XYZ"``.

NaN semantics, the reason these wrappers exist: scipy raises on a NaN or zero quaternion and
warns at gimbal lock. Here every function works row by row over the leading axes, and a row with a
NaN in it (or a quaternion of zero norm, which is no rotation) gives NaN out; it never raises and never
turns into the identity. At gimbal lock (|theta| = pi/2) only psi - phi (theta = pi/2) or psi + phi
(theta = -pi/2) is determined; :func:`euler_zyx_from_quaternion` then sets phi = 0, as scipy does,
without a warning. scipy takes a rotation within about 1e-7 rad of the lock as locked, so there the
angles rebuild the rotation to about 1e-7 rather than to rounding.

Numerical core: numpy and scipy only, no files, no prints.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from repro.errors import ShapeError

__all__ = [
    "canonical",
    "wxyz_from_xyzw",
    "xyzw_from_wxyz",
    "quaternion_from_euler_zyx",
    "euler_zyx_from_quaternion",
    "quaternion_from_rotvec",
    "rotvec_from_quaternion",
    "quaternion_from_euler_xyz",
    "quaternion_from_matrix",
    "matrix_from_quaternion",
    "slerp",
]


def _last_axis(a, n: int, what: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim == 0 or a.shape[-1] != n:
        raise ShapeError(f"{what}: expected shape (..., {n}), got {a.shape}")
    return a


def _row_wise(a: np.ndarray, row_shape: tuple[int, ...], out_shape: tuple[int, ...], convert, *,
              quaternion: bool = False) -> np.ndarray:
    """Apply ``convert`` to the rows of ``a`` (..., *row_shape) that hold a rotation; NaN rows elsewhere.

    ``convert`` maps an (m, *row_shape) array of valid rows to an (m, *out_shape) array. A row is
    valid when it is finite and, for a quaternion, of non-zero norm.
    """
    lead = a.shape[: a.ndim - len(row_shape)]
    flat = a.reshape((-1, *row_shape))
    ok = np.isfinite(flat).reshape(flat.shape[0], -1).all(axis=1)
    if quaternion:
        with np.errstate(invalid="ignore"):
            ok &= np.linalg.norm(np.where(ok[:, None], flat, 0.0), axis=1) > 0.0
    out = np.full((flat.shape[0], *out_shape), np.nan)
    if ok.any():
        out[ok] = convert(flat[ok])
    return out.reshape(lead + out_shape)


def canonical(q) -> np.ndarray:
    """Quaternions ``(w, x, y, z)`` flipped to ``w >= 0`` (q and -q are the same rotation); NaN rows pass through.

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 4)
    """
    q = _last_axis(q, 4, "quaternions")
    return np.where(q[..., :1] < 0, -q, q) + 0.0  # + 0.0 turns -0.0 into 0.0


def _scipy_quat(r: Rotation) -> np.ndarray:
    """Canonical ``(w, x, y, z)`` of scipy rotations (scipy stores ``(x, y, z, w)``)."""
    return canonical(r.as_quat()[:, [3, 0, 1, 2]])


def _to_scipy(q: np.ndarray) -> Rotation:
    """scipy rotations of valid ``(w, x, y, z)`` rows (normalised by scipy)."""
    return Rotation.from_quat(q[:, [1, 2, 3, 0]])


def wxyz_from_xyzw(q) -> np.ndarray:
    """Scalar-last quaternions ``(x, y, z, w)`` (scipy, RotorPy, the Vicon SDK) as unit ``(w, x, y, z)``, w >= 0.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Any non-zero norm; normalised here. NaN or zero rows give NaN.

    Returns
    -------
    ndarray, shape (..., 4)
    """
    q = _last_axis(q, 4, "quaternions")
    return _row_wise(q, (4,), (4,), lambda v: _scipy_quat(Rotation.from_quat(v)), quaternion=True)


def xyzw_from_wxyz(q) -> np.ndarray:
    """Unit scalar-last ``(x, y, z, w)``, w >= 0, of quaternions ``(w, x, y, z)`` (NaN or zero rows give NaN).

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 4)
    """
    q = _last_axis(q, 4, "quaternions")
    return _row_wise(q, (4,), (4,), lambda v: _scipy_quat(_to_scipy(v))[:, [1, 2, 3, 0]], quaternion=True)


def quaternion_from_euler_zyx(angles) -> np.ndarray:
    """Quaternions of the model's ZYX Euler angles: R = Rz(psi) Ry(theta) Rx(phi).

    Parameters
    ----------
    angles : array_like, shape (..., 3)
        ``(phi, theta, psi)`` [rad], the attitude states of :mod:`repro.core.dynamics`.

    Returns
    -------
    ndarray, shape (..., 4)
        ``(w, x, y, z)``, w >= 0; NaN rows where the input has NaN.
    """
    a = _last_axis(angles, 3, "ZYX Euler angles")
    return _row_wise(a, (3,), (4,), lambda v: _scipy_quat(Rotation.from_euler("ZYX", v[:, ::-1])))


def _as_euler(r: Rotation, seq: str) -> np.ndarray:
    with warnings.catch_warnings():  # gimbal lock: scipy sets the third angle to 0 (module docstring)
        warnings.filterwarnings("ignore", message="Gimbal lock detected", category=UserWarning)
        return r.as_euler(seq)


def euler_zyx_from_quaternion(q) -> np.ndarray:
    """The model's ZYX Euler angles ``(phi, theta, psi)`` [rad] of quaternions ``(w, x, y, z)``.

    Inverse of :func:`quaternion_from_euler_zyx` for |theta| < pi/2: phi, psi in [-pi, pi], theta in
    [-pi/2, pi/2]. At gimbal lock phi = 0 (module docstring).

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Any non-zero norm; normalised here.

    Returns
    -------
    ndarray, shape (..., 3)
        NaN rows where the input has NaN or zero norm.
    """
    q = _last_axis(q, 4, "quaternions")
    return _row_wise(q, (4,), (3,), lambda v: _as_euler(_to_scipy(v), "ZYX")[:, ::-1], quaternion=True)


def quaternion_from_rotvec(rotvec, *, degrees: bool = False) -> np.ndarray:
    """Quaternions of rotation vectors (Vicon's helical angles: axis times angle).

    Parameters
    ----------
    rotvec : array_like, shape (..., 3)
        [rad], or [deg] with ``degrees``.
    degrees : bool

    Returns
    -------
    ndarray, shape (..., 4)
        ``(w, x, y, z)``, w >= 0; NaN rows where the input has NaN.
    """
    v = _last_axis(rotvec, 3, "rotation vectors")
    return _row_wise(v, (3,), (4,), lambda r: _scipy_quat(Rotation.from_rotvec(r, degrees=degrees)))


def rotvec_from_quaternion(q) -> np.ndarray:
    """Rotation vectors [rad] (angle in [0, pi]) of quaternions ``(w, x, y, z)``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Any non-zero norm; normalised here.

    Returns
    -------
    ndarray, shape (..., 3)
        NaN rows where the input has NaN or zero norm.
    """
    q = _last_axis(q, 4, "quaternions")
    return _row_wise(q, (4,), (3,), lambda v: _to_scipy(v).as_rotvec(), quaternion=True)


def quaternion_from_euler_xyz(angles, *, degrees: bool = False) -> np.ndarray:
    """Quaternions of intrinsic X-Y-Z Euler angles: R = Rx(rx) Ry(ry) Rz(rz).

    Parameters
    ----------
    angles : array_like, shape (..., 3)
        ``(rx, ry, rz)`` [rad], or [deg] with ``degrees``.
    degrees : bool

    Returns
    -------
    ndarray, shape (..., 4)
        ``(w, x, y, z)``, w >= 0; NaN rows where the input has NaN.
    """
    a = _last_axis(angles, 3, "XYZ Euler angles")
    return _row_wise(a, (3,), (4,), lambda v: _scipy_quat(Rotation.from_euler("XYZ", v, degrees=degrees)))


def quaternion_from_matrix(m) -> np.ndarray:
    """Quaternions ``(w, x, y, z)``, w >= 0, of rotation matrices (body to world).

    Parameters
    ----------
    m : array_like, shape (..., 3, 3)
        Proper rotation matrices; scipy projects a slightly non-orthogonal one onto the nearest rotation.

    Returns
    -------
    ndarray, shape (..., 4)
        NaN where a matrix has a NaN entry.
    """
    m = np.asarray(m, dtype=float)
    if m.ndim < 2 or m.shape[-2:] != (3, 3):
        raise ShapeError(f"rotation matrices: expected shape (..., 3, 3), got {m.shape}")
    return _row_wise(m, (3, 3), (4,), lambda v: _scipy_quat(Rotation.from_matrix(v)))


def matrix_from_quaternion(q) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions ``(w, x, y, z)`` (any non-zero norm; NaN or zero rows give NaN).

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    q = _last_axis(q, 4, "quaternions")
    return _row_wise(q, (4,), (3, 3), lambda v: _to_scipy(v).as_matrix(), quaternion=True)


def slerp(q0, q1, tau) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc between two rotations (scipy's ``Slerp``).

    Parameters
    ----------
    q0, q1 : array_like, shape (4,)
        End quaternions ``(w, x, y, z)`` (any non-zero norm).
    tau : array_like, shape (k,)
        Fractions in [0, 1] (0 gives ``q0``, 1 gives ``q1``).

    Returns
    -------
    ndarray, shape (k, 4)
        Unit quaternions with w >= 0: q0 exp(tau log(q0^-1 q1)). All NaN when an end is NaN or zero;
        NaN where tau is NaN or outside [0, 1].
    """
    q0, q1 = _last_axis(q0, 4, "q0"), _last_axis(q1, 4, "q1")
    if q0.shape != (4,) or q1.shape != (4,):
        raise ShapeError(f"slerp: expected end quaternions of shape (4,), got {q0.shape} and {q1.shape}")
    tau = np.asarray(tau, dtype=float)
    if tau.ndim != 1:
        raise ShapeError(f"slerp: expected fractions of shape (k,), got {tau.shape}")
    out = np.full((tau.size, 4), np.nan)
    ends = np.stack([q0, q1])
    if not (np.isfinite(ends).all() and (np.linalg.norm(ends, axis=1) > 0).all()):
        return out
    ok = (tau >= 0.0) & (tau <= 1.0)  # False for NaN; scipy's Slerp does not extrapolate
    if ok.any():
        out[ok] = _scipy_quat(Slerp([0.0, 1.0], _to_scipy(ends))(tau[ok]))
    return out
