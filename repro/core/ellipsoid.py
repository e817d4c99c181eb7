"""Error ball and outer ellipsoid of the reciprocal collision constraint (docs/model.md#prediction,
docs/model.md#ellipsoid, E15).

The collision model is ``C = {s : ||Theta^-1 s|| <= 1}`` with ``Theta = diag(theta)``; the
neighbour's prediction error lies in the ball ``B = {s : ||s|| <= r_hat}``. Kurzhanski-Valyi gives
``E(Q1) + E(Q2) ⊆ E((1 + 1/p) Q1 + (1 + p) Q2)`` for every ``p > 0`` on *shape matrices*
(``Q_B = r_hat^2 I``, ``Q_C = Theta^2``); the trace-minimising ``p`` yields :func:`outer_semi_axes`.
The paper's printed formula swaps the coefficients (erratum E15): :func:`printed_semi_axes`.

All ellipsoids here are axis-aligned and given by their semi-axes, shape ``(..., 3)``.

Numerical core: imports only numpy.
"""

from __future__ import annotations

import numpy as np

from repro.errors import ConfigError, ShapeError

__all__ = [
    "error_ball_radius",
    "outer_semi_axes",
    "printed_semi_axes",
    "support_margin",
    "ellipsoidal_distance",
]


def _semi_axes(theta, where: str) -> np.ndarray:
    theta = np.asarray(theta, dtype=float)
    if theta.ndim < 1 or theta.shape[-1] != 3:
        raise ShapeError(f"{where}: semi-axes theta expected shape (..., 3), got {theta.shape}")
    if not np.all(theta > 0.0):
        raise ConfigError(f"{where}: semi-axes theta expected > 0, got {theta.tolist()}")
    return theta


def _radius(r_hat, where: str) -> np.ndarray:
    r_hat = np.asarray(r_hat, dtype=float)
    if not np.all(r_hat >= 0.0):
        raise ConfigError(f"{where}: ball radius r_hat expected >= 0, got min {np.min(r_hat)!r}")
    return r_hat


def error_ball_radius(l, h: float, thrust_max: float, m_r: float) -> np.ndarray:
    """Radius of the neighbour's prediction-error ball, ``r_hat[l] = ½ T_max min(l h, M_r h)^2``.

    docs/model.md#prediction (E14: ``T_max`` is the thrust bound; the radius is a true bound only for l <= M_r).

    Parameters
    ----------
    l : array_like of int, shape (...)
        Horizon step(s), ``l >= 0``.
    h : float
        Sample period [s].
    thrust_max : float
        Maximum normalised thrust [m/s^2].
    m_r : float
        Saturation step M_r [-].

    Returns
    -------
    ndarray, shape (...)
        Radius [m].
    """
    l = np.asarray(l, dtype=float)
    if not np.all(l >= 0.0):
        raise ConfigError(f"ellipsoid.error_ball_radius: horizon step l expected >= 0, got min {np.min(l)!r}")
    return 0.5 * thrust_max * np.minimum(l * h, m_r * h) ** 2


def outer_semi_axes(theta, r_hat) -> np.ndarray:
    """Trace-optimal outer ellipsoid of ``B(r_hat) ⊕ C(Theta)``, docs/model.md#ellipsoid (corrected eq. 13).

    ``theta_tilde_k^2 = theta_k^2 + r_hat^2 + r_hat (s + theta_k^2 / s)`` with
    ``s = sqrt(tr Theta^2 / 3)``; this is ``(1 + 1/beta) r_hat^2 I + (1 + beta) Theta^2`` at
    ``beta = r_hat / s`` and equals ``Theta`` exactly at ``r_hat = 0``.

    Parameters
    ----------
    theta : array_like, shape (..., 3)
        Semi-axes of the collision ellipsoid [m].
    r_hat : array_like, shape (...)
        Ball radius [m], broadcast against ``theta[..., 0]``.

    Returns
    -------
    ndarray, shape broadcast(theta[..., 0], r_hat) + (3,)
        Semi-axes theta_tilde [m].
    """
    theta = _semi_axes(theta, "ellipsoid.outer_semi_axes")
    r = _radius(r_hat, "ellipsoid.outer_semi_axes")[..., None]
    th2 = theta**2
    s = np.sqrt(np.sum(th2, axis=-1, keepdims=True) / 3.0)
    # Written without 1/beta, so r_hat = 0 needs no special case.
    return np.sqrt(th2 + r**2 + r * (s + th2 / s))


def printed_semi_axes(theta, r_hat) -> np.ndarray:
    """Outer ellipsoid as printed in eq. (13), coefficients swapped (erratum E15).

    ``theta_tilde_k^2 = (1 + beta) r_hat^2 + (1 + 1/beta) theta_k^2`` with
    ``beta = sqrt(3 r_hat^2 / tr Theta^2)``. A valid but loose outer bound, kept only to
    demonstrate the erratum.

    Parameters
    ----------
    theta : array_like, shape (..., 3)
        Semi-axes of the collision ellipsoid [m].
    r_hat : array_like, shape (...)
        Ball radius [m].

    Returns
    -------
    ndarray, shape broadcast(theta[..., 0], r_hat) + (3,)
        Semi-axes [m]; **NaN where r_hat = 0**, where the formula is undefined (1/beta).
    """
    theta = _semi_axes(theta, "ellipsoid.printed_semi_axes")
    r = _radius(r_hat, "ellipsoid.printed_semi_axes")[..., None]
    th2 = theta**2
    beta = np.sqrt(3.0 * r**2 / np.sum(th2, axis=-1, keepdims=True))
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.sqrt((1.0 + beta) * r**2 + (1.0 + 1.0 / beta) * th2)
    return np.where(beta > 0.0, out, np.nan)


def support_margin(theta_outer, theta, r_hat, directions) -> np.ndarray:
    """Support-function margin ``h_E(d) - (h_C(d) + r_hat ||d||)`` of an outer ellipsoid.

    For an axis-aligned ellipsoid with semi-axes ``t`` the support function is ``||t * d||``;
    the ball's is ``r_hat ||d||``. The outer ellipsoid contains ``B ⊕ C`` iff the margin is
    ``>= 0`` for every direction.

    Parameters
    ----------
    theta_outer : array_like, shape (..., 3)
        Semi-axes of the candidate outer ellipsoid [m].
    theta : array_like, shape (..., 3)
        Semi-axes of the collision ellipsoid [m].
    r_hat : array_like, shape (...)
        Ball radius [m].
    directions : array_like, shape (..., 3)
        Directions d (unit vectors in the intended use).

    Returns
    -------
    ndarray, broadcast leading shape of all inputs
        Margin [m].
    """
    d = np.asarray(directions, dtype=float)
    t_out = np.asarray(theta_outer, dtype=float)
    t_c = np.asarray(theta, dtype=float)
    for name, arr in (("theta_outer", t_out), ("theta", t_c), ("directions", d)):
        if arr.ndim < 1 or arr.shape[-1] != 3:
            raise ShapeError(f"ellipsoid.support_margin: {name} expected shape (..., 3), got {arr.shape}")
    r = np.asarray(r_hat, dtype=float)
    return (
        np.linalg.norm(t_out * d, axis=-1)
        - np.linalg.norm(t_c * d, axis=-1)
        - r * np.linalg.norm(d, axis=-1)
    )


def ellipsoidal_distance(dp, theta) -> np.ndarray:
    """Ellipsoidal distance ``||Theta^-1 dp||`` (docs/model.md#metrics; 1 on the ellipsoid's surface).

    Parameters
    ----------
    dp : array_like, shape (..., 3)
        Relative position(s) [m].
    theta : array_like, shape (..., 3)
        Semi-axes [m], broadcast against ``dp``.

    Returns
    -------
    ndarray, shape (...)
    """
    dp = np.asarray(dp, dtype=float)
    if dp.ndim < 1 or dp.shape[-1] != 3:
        raise ShapeError(f"ellipsoid.ellipsoidal_distance: dp expected shape (..., 3), got {dp.shape}")
    theta = _semi_axes(theta, "ellipsoid.ellipsoidal_distance")
    return np.linalg.norm(dp / theta, axis=-1)
