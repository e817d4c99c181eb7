"""Compiled integration of the 9-state model of eq. (1): Euler (eq. 2, the NMPC's model) and RK4 (the plant).

The controller rolls its plan out with Euler steps and the simulated plant integrates eq. (1) with
RK4 sub-steps, a handful of (B, 9) states at a time: with numpy array expressions (:func:`repro.core.
dynamics.f`) the dispatch of some twenty calls per evaluation set the time (measured ~50 µs per
evaluation, 5 s of a 43 s *letters* run). Here the same expressions, in the same order, are a loop
compiled by numba, so results are bit-identical to :mod:`repro.core.dynamics`' numpy formulation:
``ṗ = v``, ``v̇ = R e3 T - D_a v - g e3``, ``φ̇ = (k_φ φ_ref - φ) / τ_φ`` (θ alike), ``ψ̇ = ψ_rate``.
Pure: no I/O; outputs in arrays the caller owns.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def _f_into(xdot, x, u, drag, g, k_phi, k_theta, tau_phi, tau_theta):  # pragma: no cover (compiled)
    """``xdot = f(x, u)`` of eq. (1) for one sample (9,) / (4,), in :func:`repro.core.dynamics.f`'s order."""
    cf, sf = math.cos(x[6]), math.sin(x[6])
    ct, st = math.cos(x[7]), math.sin(x[7])
    cp, sp = math.cos(x[8]), math.sin(x[8])
    T = u[0]
    for i in range(3):
        xdot[i] = x[3 + i]
    xdot[3] = (cp * st * cf + sp * sf) * T - drag[0] * x[3]
    xdot[4] = (sp * st * cf - cp * sf) * T - drag[1] * x[4]
    xdot[5] = ((ct * cf) * T - drag[2] * x[5]) - g
    xdot[6] = (k_phi * u[1] - x[6]) / tau_phi
    xdot[7] = (k_theta * u[2] - x[7]) / tau_theta
    xdot[8] = u[3]


@njit(cache=True, error_model="numpy")
def euler_steps_into(out, x, u, h, drag, g, k_phi, k_theta, tau_phi, tau_theta):  # pragma: no cover (compiled)
    """Forward-Euler steps ``out[b] = x[b] + h f(x[b], u[b])`` (eq. 2) for x, out (B, 9), u (B, 4)."""
    xdot = np.empty(9)
    for b in range(x.shape[0]):
        _f_into(xdot, x[b], u[b], drag, g, k_phi, k_theta, tau_phi, tau_theta)
        for i in range(9):
            out[b, i] = x[b, i] + h * xdot[i]


@njit(cache=True, error_model="numpy")
def rk4_steps_into(out, x, u, h, substeps, drag, g, k_phi, k_theta, tau_phi, tau_theta):  # pragma: no cover
    """``substeps`` classical RK4 steps of length ``h / substeps`` with u held, for x, out (B, 9), u (B, 4):
    ``y += (dt/6) (k1 + 2 k2 + 2 k3 + k4)`` with the stages of :func:`repro.core.dynamics.rk4_step`."""
    dt = h / substeps
    k1, k2, k3, k4 = np.empty(9), np.empty(9), np.empty(9), np.empty(9)
    y, tmp = np.empty(9), np.empty(9)
    for b in range(x.shape[0]):
        ub = u[b]
        for i in range(9):
            y[i] = x[b, i]
        for _ in range(substeps):
            _f_into(k1, y, ub, drag, g, k_phi, k_theta, tau_phi, tau_theta)
            for i in range(9):
                tmp[i] = y[i] + 0.5 * dt * k1[i]
            _f_into(k2, tmp, ub, drag, g, k_phi, k_theta, tau_phi, tau_theta)
            for i in range(9):
                tmp[i] = y[i] + 0.5 * dt * k2[i]
            _f_into(k3, tmp, ub, drag, g, k_phi, k_theta, tau_phi, tau_theta)
            for i in range(9):
                tmp[i] = y[i] + dt * k3[i]
            _f_into(k4, tmp, ub, drag, g, k_phi, k_theta, tau_phi, tau_theta)
            for i in range(9):
                y[i] = y[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        for i in range(9):
            out[b, i] = y[i]
