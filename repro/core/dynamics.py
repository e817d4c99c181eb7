"""The 9-state quadrotor model of eq. (1), its discretisations and analytic Jacobians.

State ``x = [p(3), v(3), phi, theta, psi]`` and input ``u = [T, phi_ref, theta_ref, psi_rate]``
(docs/model.md#dynamics); T is a mass-normalised thrust in m/s^2. The rotation is ZYX,
``R = Rz(psi) Ry(theta) Rx(phi)`` with body-z thrust (choice A1, docs/errata.md#a1).

Every function broadcasts over leading axes: ``x`` has shape ``(..., 9)`` and ``u`` ``(..., 4)``,
and the leading shapes broadcast as in numpy. The NMPC linearises all agents and stages in one
call, so nothing here loops over samples.

This module is numerical core: it imports only numpy, :mod:`repro.errors` and its compiled integrators
(:mod:`repro.core.dynamics_kernel`, the same expressions in the same order).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from repro.core import dynamics_kernel
from repro.errors import ConfigError, ShapeError

__all__ = [
    "NX",
    "NU",
    "QuadrotorParams",
    "rotation_zyx",
    "thrust_direction",
    "f",
    "jacobians",
    "euler_step",
    "euler_jacobians",
    "rk4_step",
]

NX = 9
"""Number of states ``[p(3), v(3), phi, theta, psi]``."""
NU = 4
"""Number of inputs ``[T, phi_ref, theta_ref, psi_rate]``."""


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters and input bounds of one UAV (paper Table I).

    Parameters
    ----------
    tau_phi, tau_theta : float
        Attitude time constants of (1c), (1d) [s].
    k_phi, k_theta : float
        Attitude gains of (1c), (1d) [-].
    drag : tuple of 3 float
        Diagonal of the damping matrix D_a [1/s].
    g : float
        Gravitational acceleration [m/s^2].
    thrust_min, thrust_max : float
        Bounds of the normalised thrust T [m/s^2].
    angle_max : float
        Bound of |phi_ref| and |theta_ref| [rad].
    yaw_rate_max : float
        Bound of |psi_rate| [rad/s].
    """

    tau_phi: float = 0.116
    tau_theta: float = 0.116
    k_phi: float = 1.0
    k_theta: float = 1.0
    drag: tuple[float, float, float] = (0.1, 0.1, 0.2)
    g: float = 9.81
    thrust_min: float = 5.0
    thrust_max: float = 15.0
    angle_max: float = 0.4
    yaw_rate_max: float = 0.1

    def __post_init__(self) -> None:
        drag = tuple(float(d) for d in np.atleast_1d(np.asarray(self.drag, dtype=float)))
        if len(drag) != 3:
            raise ConfigError(f"QuadrotorParams.drag: expected 3 values (d_x, d_y, d_z), got {self.drag!r}")
        # Frozen dataclass: normalise drag to a hashable tuple of floats.
        object.__setattr__(self, "drag", drag)
        for name in ("tau_phi", "tau_theta", "g", "angle_max", "yaw_rate_max"):
            if not float(getattr(self, name)) > 0.0:
                raise ConfigError(f"QuadrotorParams.{name}: expected > 0, got {getattr(self, name)!r}")
        for name in ("k_phi", "k_theta"):
            if float(getattr(self, name)) == 0.0:
                raise ConfigError(f"QuadrotorParams.{name}: expected a non-zero gain, got 0")
        if not 0.0 <= self.thrust_min < self.thrust_max:
            raise ConfigError(
                "QuadrotorParams: expected 0 <= thrust_min < thrust_max, "
                f"got thrust_min={self.thrust_min!r}, thrust_max={self.thrust_max!r}"
            )

    @property
    def u_min(self) -> np.ndarray:
        """Lower input bound ``[T_min, -angle_max, -angle_max, -yaw_rate_max]``, shape (4,)."""
        return np.array([self.thrust_min, -self.angle_max, -self.angle_max, -self.yaw_rate_max])

    @property
    def u_max(self) -> np.ndarray:
        """Upper input bound ``[T_max, angle_max, angle_max, yaw_rate_max]``, shape (4,)."""
        return np.array([self.thrust_max, self.angle_max, self.angle_max, self.yaw_rate_max])

    @property
    def drag_array(self) -> np.ndarray:
        """Diagonal of D_a as an array, shape (3,) [1/s]."""
        return np.asarray(self.drag, dtype=float)


def _check_xu(x, u, where: str) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if x.ndim < 1 or x.shape[-1] != NX:
        raise ShapeError(f"{where}: state x expected shape (..., {NX}), got {x.shape}")
    if u.ndim < 1 or u.shape[-1] != NU:
        raise ShapeError(f"{where}: input u expected shape (..., {NU}), got {u.shape}")
    try:
        if x.shape[:-1] != u.shape[:-1]:
            np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    except ValueError as e:
        raise ShapeError(
            f"{where}: leading shapes of x {x.shape[:-1]} and u {u.shape[:-1]} do not broadcast"
        ) from e
    return x, u


def rotation_zyx(phi, theta, psi) -> np.ndarray:
    """Rotation matrix ``R = Rz(psi) Ry(theta) Rx(phi)`` (body to world, choice A1, docs/errata.md#a1).

    Parameters
    ----------
    phi, theta, psi : array_like, broadcastable shapes (...)
        Roll, pitch and yaw [rad].

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    phi, theta, psi = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (phi, theta, psi)))
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    r = np.empty(phi.shape + (3, 3))
    r[..., 0, 0] = cp * ct
    r[..., 0, 1] = cp * st * sf - sp * cf
    r[..., 0, 2] = cp * st * cf + sp * sf
    r[..., 1, 0] = sp * ct
    r[..., 1, 1] = sp * st * sf + cp * cf
    r[..., 1, 2] = sp * st * cf - cp * sf
    r[..., 2, 0] = -st
    r[..., 2, 1] = ct * sf
    r[..., 2, 2] = ct * cf
    return r


def thrust_direction(phi, theta, psi) -> np.ndarray:
    """Thrust direction ``R e3`` in the world frame (docs/model.md#dynamics).

    Parameters
    ----------
    phi, theta, psi : array_like, broadcastable shapes (...)
        Roll, pitch and yaw [rad].

    Returns
    -------
    ndarray, shape (..., 3)
        ``[c_psi s_theta c_phi + s_psi s_phi, s_psi s_theta c_phi - c_psi s_phi, c_theta c_phi]``.
    """
    phi, theta, psi = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (phi, theta, psi)))
    return _thrust_direction(phi, theta, psi)


def _thrust_direction(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """:func:`thrust_direction` of float arrays of one shape (no conversion: the hot path of :func:`f`)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    return np.stack([cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf], axis=-1)


def f(x, u, params: QuadrotorParams) -> np.ndarray:
    """Continuous-time dynamics ``xdot = f(x, u)``, eq. (1a)-(1e).

    Parameters
    ----------
    x : array_like, shape (..., 9)
        State ``[p, v, phi, theta, psi]`` [m, m/s, rad].
    u : array_like, shape (..., 4)
        Input ``[T, phi_ref, theta_ref, psi_rate]`` [m/s^2, rad, rad, rad/s].
    params : QuadrotorParams

    Returns
    -------
    ndarray, shape broadcast(x[..., 0], u[..., 0]) + (9,)
    """
    x, u = _check_xu(x, u, "dynamics.f")
    lead = x.shape[:-1]
    if u.shape[:-1] != lead:  # (the common equal-shape case skips the broadcasting: ~10 µs of 50 per call)
        lead = np.broadcast_shapes(lead, u.shape[:-1])
        x = np.broadcast_to(x, lead + (NX,))
        u = np.broadcast_to(u, lead + (NU,))
    xdot = np.empty(lead + (NX,))
    xdot[..., 0:3] = x[..., 3:6]
    xdot[..., 3:6] = (
        _thrust_direction(x[..., 6], x[..., 7], x[..., 8]) * u[..., 0:1] - params.drag_array * x[..., 3:6]
    )
    xdot[..., 5] -= params.g
    xdot[..., 6] = (params.k_phi * u[..., 1] - x[..., 6]) / params.tau_phi
    xdot[..., 7] = (params.k_theta * u[..., 2] - x[..., 7]) / params.tau_theta
    xdot[..., 8] = u[..., 3]
    return xdot


def jacobians(x, u, params: QuadrotorParams) -> tuple[np.ndarray, np.ndarray]:
    """Analytic continuous-time Jacobians ``A_c = df/dx`` and ``B_c = df/du`` of eq. (1).

    Parameters
    ----------
    x : array_like, shape (..., 9)
        State [m, m/s, rad].
    u : array_like, shape (..., 4)
        Input [m/s^2, rad, rad, rad/s].
    params : QuadrotorParams

    Returns
    -------
    A_c : ndarray, shape (..., 9, 9)
    B_c : ndarray, shape (..., 9, 4)
    """
    x, u = _check_xu(x, u, "dynamics.jacobians")
    lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    phi, theta, psi = (np.broadcast_to(x[..., k], lead) for k in (6, 7, 8))
    thrust = np.broadcast_to(u[..., 0], lead)
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)

    a = np.zeros(lead + (NX, NX))
    idx = np.arange(3)
    a[..., idx, idx + 3] = 1.0  # p_dot = v
    a[..., idx + 3, idx + 3] = -params.drag_array
    # d(R e3)/d(phi, theta, psi), scaled by T: columns 6, 7, 8 of rows 3..5.
    a[..., 3, 6] = thrust * (-cp * st * sf + sp * cf)
    a[..., 4, 6] = thrust * (-sp * st * sf - cp * cf)
    a[..., 5, 6] = thrust * (-ct * sf)
    a[..., 3, 7] = thrust * (cp * ct * cf)
    a[..., 4, 7] = thrust * (sp * ct * cf)
    a[..., 5, 7] = thrust * (-st * cf)
    a[..., 3, 8] = thrust * (-sp * st * cf + cp * sf)
    a[..., 4, 8] = thrust * (cp * st * cf + sp * sf)
    a[..., 6, 6] = -1.0 / params.tau_phi
    a[..., 7, 7] = -1.0 / params.tau_theta

    b = np.zeros(lead + (NX, NU))
    b[..., 3, 0] = cp * st * cf + sp * sf
    b[..., 4, 0] = sp * st * cf - cp * sf
    b[..., 5, 0] = ct * cf
    b[..., 6, 1] = params.k_phi / params.tau_phi
    b[..., 7, 2] = params.k_theta / params.tau_theta
    b[..., 8, 3] = 1.0
    return a, b


def euler_step(x, u, h: float, params: QuadrotorParams) -> np.ndarray:
    """Forward-Euler step ``x[k+1] = x[k] + h f(x[k], u[k])``, eq. (2) (the NMPC model).

    Parameters
    ----------
    x : array_like, shape (..., 9)
    u : array_like, shape (..., 4)
    h : float
        Sample period [s].
    params : QuadrotorParams

    Returns
    -------
    ndarray, shape (..., 9)
    """
    x, u = _check_xu(x, u, "dynamics.euler_step")
    xs, us, lead = _samples(x, u)
    out = np.empty_like(xs)
    dynamics_kernel.euler_steps_into(out, xs, us, float(h), *kernel_constants(params))
    return out.reshape(lead + (NX,))


def euler_jacobians(x, u, h: float, params: QuadrotorParams) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of the Euler step, ``A_d = I + h A_c`` and ``B_d = h B_c`` (eq. 2).

    Parameters
    ----------
    x : array_like, shape (..., 9)
    u : array_like, shape (..., 4)
    h : float
        Sample period [s].
    params : QuadrotorParams

    Returns
    -------
    A_d : ndarray, shape (..., 9, 9)
    B_d : ndarray, shape (..., 9, 4)
    """
    a, b = jacobians(x, u, params)
    a *= h
    a[..., np.arange(NX), np.arange(NX)] += 1.0
    b *= h
    return a, b


def rk4_step(x, u, h: float, params: QuadrotorParams, substeps: int = 5) -> np.ndarray:
    """Advance the plant by ``h`` with classical RK4, zero-order-hold input (docs/model.md#euler).

    Parameters
    ----------
    x : array_like, shape (..., 9)
    u : array_like, shape (..., 4)
        Held constant over the interval.
    h : float
        Interval length [s].
    params : QuadrotorParams
    substeps : int, optional
        Number of RK4 sub-steps of length ``h / substeps`` (default 5).

    Returns
    -------
    ndarray, shape broadcast(x[..., 0], u[..., 0]) + (9,)
    """
    x, u = _check_xu(x, u, "dynamics.rk4_step")
    if isinstance(substeps, bool) or not isinstance(substeps, int | np.integer) or substeps < 1:
        raise ConfigError(f"dynamics.rk4_step: substeps expected an integer >= 1, got {substeps!r}")
    xs, us, lead = _samples(x, u)
    out = np.empty_like(xs)
    # y += (dt/6)(k1 + 2 k2 + 2 k3 + k4), dt = h / substeps, per sample (compiled: repro.core.dynamics_kernel)
    dynamics_kernel.rk4_steps_into(out, xs, us, float(h), int(substeps), *kernel_constants(params))
    return out.reshape(lead + (NX,))


def _samples(x: np.ndarray, u: np.ndarray):
    """``x``, ``u`` broadcast to (n, 9), (n, 4) C-contiguous float arrays, and their leading shape."""
    lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    xs = np.ascontiguousarray(np.broadcast_to(x, lead + (NX,)), dtype=float).reshape(-1, NX)
    us = np.ascontiguousarray(np.broadcast_to(u, lead + (NU,)), dtype=float).reshape(-1, NU)
    return xs, us, lead


def kernel_constants(params: QuadrotorParams) -> tuple:
    """The model constants ``(drag (3,), g, k_φ, k_θ, τ_φ, τ_θ)`` in the order of the kernels of
    :mod:`repro.core.dynamics_kernel`."""
    return (params.drag_array, float(params.g), float(params.k_phi), float(params.k_theta), float(params.tau_phi),
            float(params.tau_theta))
