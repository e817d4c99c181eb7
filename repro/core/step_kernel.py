"""Compiled parts of an RTI step around its QP (:meth:`repro.core.rti.RTIController.prepare` and ``finish``).

Before the QP is linearised, each step shifts the previous plan by one stage, predicts the sensed
UAVs at constant velocity, runs the first-collision check (docs/model.md#collision-check) and moves
everything into each UAV's local frame (origin at its measured position). These are some thirty
small array operations per step; as numpy expressions their dispatch cost more than the arithmetic
(measured ~40 µs per step on *single*). Here they are one compiled loop writing into arrays the
caller owns:

* shifted plan: ``x̄_l = x*_{l+1}`` (l < N), ``x̄_N = x*_N + h f(x*_N, u*_{N-1})`` (Euler, eq. 2),
  ``ū_l = u*_{l+1}``, ``ū_{N-1} = u*_{N-1}``, and ``x̄_0`` the measured state;
* predictions ``p̂_j[l] = p_j + (l h) v_j``;
* check ``c_jl = ||Θ̃_l^{-1}(p̄_l - p̂_j[l])||`` against ``threshold = 1 + check_margin``, with the
  modes of :meth:`repro.core.rti.RTIController.collision_check` (its numpy formulation is the
  test oracle);
* the local frame: positions minus the UAV's own measured position.

After the solve, :func:`finish_into` moves the plan back to the absolute frame, finds each member's
largest slack and its family, and clips the applied input to the box.

Every expression is evaluated in the order of the numpy formulation (the norm's squares summed
first to last, as numpy's reduction does), so the results are identical to the bit. Pure: no I/O,
no allocation of outputs; compiled on first use and cached on disk.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from repro.core.dynamics_kernel import _f_into

#: ``reciprocal_mode`` values as the kernel's integer codes
MODES = {"horizon": 0, "all": 1, "first": 2}


@njit(cache=True, error_model="numpy")
def prepare_into(x_bar, u_bar, x_lin, x0, x_ref_l, obst_l, p_min_l, p_max_l, neigh_l, rec_active, have_plan,
                 x_plan, u_plan, x, x_ref, obstacles, others_p, others_v, others_used, steps, theta_tilde, p_min,
                 p_max, mode, threshold, h, drag, g, k_phi, k_theta, tau_phi, tau_theta):  # pragma: no cover
    """Fill the step's arrays (B leading; N stages, J neighbour and M obstacle slots) in place.

    Outputs: ``x_bar`` (B, N+1, 9) and ``u_bar`` (B, N, 4) the shifted plan (absolute; when
    ``have_plan`` is false they hold the first step's roll-out already and only ``x_bar[:, 0]`` is
    set), ``x_lin`` the same states in the local frame, ``x0`` (B, 9), ``x_ref_l`` (B, N+1, 9),
    ``obst_l`` (B, M, 3), ``p_min_l``/``p_max_l`` (B, 3), ``neigh_l`` (B, J, N+1, 3) predictions,
    local, and ``rec_active`` (B, J, N+1) bool. Inputs: the previous plan ``x_plan``/``u_plan``,
    the :class:`repro.core.rti.ControllerInput` arrays, ``steps`` (N+1,) = l h [s], ``theta_tilde``
    (N+1, 3), the position box ``p_min``/``p_max`` (3,), ``mode`` (:data:`MODES`), ``threshold`` and
    the model constants of :func:`repro.core.dynamics.kernel_constants`.
    """
    B, N1, nx = x_bar.shape
    N = N1 - 1
    J = others_p.shape[1]
    M = obstacles.shape[1]
    xdot = x_bar[0, 0].copy()
    for b in range(B):
        if have_plan:
            for l in range(N):
                for a in range(nx):
                    x_bar[b, l, a] = x_plan[b, l + 1, a]
            _f_into(xdot, x_plan[b, N], u_plan[b, N - 1], drag, g, k_phi, k_theta, tau_phi, tau_theta)
            for a in range(nx):
                x_bar[b, N, a] = x_plan[b, N, a] + h * xdot[a]
            for l in range(N - 1):
                for a in range(u_bar.shape[2]):
                    u_bar[b, l, a] = u_plan[b, l + 1, a]
            for a in range(u_bar.shape[2]):
                u_bar[b, N - 1, a] = u_plan[b, N - 1, a]
        for a in range(nx):
            x_bar[b, 0, a] = x[b, a]
            x0[b, a] = x[b, a]
        o0, o1, o2 = x[b, 0], x[b, 1], x[b, 2]
        x0[b, 0] = 0.0
        x0[b, 1] = 0.0
        x0[b, 2] = 0.0
        for l in range(N1):
            for a in range(nx):
                x_lin[b, l, a] = x_bar[b, l, a]
                x_ref_l[b, l, a] = x_ref[b, l, a]
            x_lin[b, l, 0] -= o0
            x_lin[b, l, 1] -= o1
            x_lin[b, l, 2] -= o2
            x_ref_l[b, l, 0] -= o0
            x_ref_l[b, l, 1] -= o1
            x_ref_l[b, l, 2] -= o2
        for m in range(M):
            obst_l[b, m, 0] = obstacles[b, m, 0] - o0
            obst_l[b, m, 1] = obstacles[b, m, 1] - o1
            obst_l[b, m, 2] = obstacles[b, m, 2]
        for a in range(3):
            p_min_l[b, a] = p_min[a] - x[b, a]
            p_max_l[b, a] = p_max[a] - x[b, a]
        for j in range(J):
            first = True
            for l in range(N1):
                d2 = 0.0
                for a in range(3):
                    p = others_p[b, j, a] + steps[l] * others_v[b, j, a]
                    neigh_l[b, j, l, a] = p - x[b, a]
                    d = (x_bar[b, l, a] - p) / theta_tilde[l, a]
                    d2 = d2 + d * d if a > 0 else d * d
                if l < 2 or not others_used[b, j]:
                    flag = False  # p̂[0], p̂[1] are fixed by the measured state: no constraint can act there
                elif mode == 0:
                    flag = True
                else:
                    flag = math.sqrt(d2) < threshold
                    if mode == 2:
                        flag = flag and first
                        if flag:
                            first = False
                rec_active[b, j, l] = flag


@njit(cache=True, error_model="numpy")
def finish_into(u_apply, max_slack, slack_family, n_reciprocal, x_sol, u_sol, s_sol, origin, rec_active, slack_scale,
                n_families, u_min, u_max):  # pragma: no cover (compiled)
    """The step's outputs from its solution, in place (B leading).

    ``x_sol`` (B, N+1, 9) is moved to the absolute frame (``+ origin`` (B, 3) on the positions);
    ``max_slack`` (B,) = max(0, max_i s_i / slack_scale) over ``s_sol`` (B, N, NS) and ``slack_family``
    (B,) the family (flat index mod ``n_families``) of the first largest one, -1 if none is positive;
    ``n_reciprocal`` (B,) counts ``rec_active`` (B, J, N+1); ``u_apply`` (B, 4) is ``u_sol[:, 0]``
    clipped to [u_min, u_max] (NaN stays NaN, as with numpy's minimum / maximum).
    """
    B = x_sol.shape[0]
    for b in range(B):
        for l in range(x_sol.shape[1]):
            for a in range(3):
                x_sol[b, l, a] += origin[b, a]
        best = -np.inf
        arg = 0
        i = 0
        for l in range(s_sol.shape[1]):
            for f in range(s_sol.shape[2]):
                v = s_sol[b, l, f] / slack_scale
                if v > best or (i == 0) or (math.isnan(v) and not math.isnan(best)):
                    best, arg = v, i
                i += 1
        max_slack[b] = best if best >= 0.0 or math.isnan(best) else 0.0  # np.maximum(best, 0)
        slack_family[b] = arg % n_families if best > 0.0 else -1
        count = 0
        for j in range(rec_active.shape[1]):
            for l in range(rec_active.shape[2]):
                count += rec_active[b, j, l]
        n_reciprocal[b] = count
        for a in range(u_sol.shape[2]):
            v = u_sol[b, 0, a]
            if v < u_min[a]:
                v = u_min[a]
            if v > u_max[a]:
                v = u_max[a]
            u_apply[b, a] = v
