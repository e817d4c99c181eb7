"""Compiled linearisation of the NMPC's QP (:func:`repro.core.qp.linearise_coo`): one loop over UAVs and stages.

The QP data of one step are a few thousand numbers computed from small arrays (N = 10 stages of a
9-state model); written as numpy array expressions, the Python and numpy dispatch of some forty
calls costs more than the arithmetic (measured ~150 µs per UAV step). Here the same equations are
a plain loop compiled by numba, writing into arrays the caller owns:

* dynamics rows, Euler linearised at (x̄_l, ū_l): ``x_{l+1} - A_l x_l - B_l u_l = c_l`` with
  ``A_l[v, ang] = h T J_d``, ``B_l[v, T] = h d``, ``c_l[v] = h (-g e3 - T J_d ang̅)``, where
  ``d = R(φ, θ, ψ) e3`` and ``J_d = ∂d/∂(φ, θ, ψ)``;
* speed rows: the tangent ``n_l = v̄_l / |v̄_l|`` of the speed ball, ``n_l · v_l <= v_limit``;
* obstacle rows: the half-space tangent to the inflated disc at the point nearest p̄_l,
  ``n · p_l >= r_o + n · c_m`` (stages 2..N);
* reciprocal rows: the half-space tangent to the outer ellipsoid Θ̃_l around the predicted
  neighbour, ``a · p_l >= 1 + a · p̂_j[l]``, ``a = ŷ / θ̃_l``, ``y = (p̄_l - p̂_j[l]) / θ̃_l``
  (flagged stages 2..N);
* linear cost ``-2 Q x_ref``, ``-2 Q_u u_ref``, the slacks' L1 weights and the input-rate term.

Every expression is evaluated in the order of the numpy formulation it replaced (kept as the
test oracle in ``tests/numpy_reference.py``), so results agree with it to the last bit except where
a library's ``sin``/``cos`` rounds differently. The kernel is pure: no I/O, no allocation of
outputs. Compiled on first use and cached on disk (``cache=True``), so each machine compiles once.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: positions in the ``offsets`` vector handed to :func:`linearise_into` (see :func:`offsets_of`)
_OFFSET_NAMES = ("init", "dyn", "area", "speed", "obstacle", "reciprocal", "speed_v", "obs_p", "rec_p",
                 "n_x", "s0")


def offsets_of(layout) -> np.ndarray:
    """The row-block and value-block starts of a :class:`repro.core.qp.QPLayout` the kernel needs, (11,) int64."""
    rb, bl = layout.row_blocks, layout.blocks
    starts = [rb[k].start for k in ("init", "dyn", "area", "speed", "obstacle", "reciprocal")]
    starts += [bl[k].start if k in bl else 0 for k in ("speed_v", "obs_p", "rec_p")]
    return np.array(starts + [layout.n_x, layout.s0], dtype=np.int64)


@njit(cache=True, error_model="numpy")
def _dot3(a0, a1, a2, b0, b1, b2):  # pragma: no cover (compiled)
    """``a · b`` of two 3-vectors, summed as ``(a0 b0 + a2 b2) + a1 b1``.

    Why this order: it is the order numpy's ``einsum`` sums a length-3 contraction in on this
    machine (a two-lane SIMD reduction, checked by sampling), which keeps the OSQP path's runs
    bit-identical to the numpy formulation they replaced; any order is equally exact otherwise.
    """
    return (a0 * b0 + a2 * b2) + a1 * b1


@njit(cache=True, error_model="numpy")
def linearise_into(vals, q, lo, hi, template, lo0, hi0, q_slack, idx_a, idx_b, offsets, x0, x_lin, u_lin,
                   x_ref, u_ref, p_min, p_max, v_limit, obstacles, obstacle_used, neighbours, rec_active,
                   theta_tilde, q_diag, qu_diag, rate_lin, h, g):  # pragma: no cover (compiled)
    """Fill ``vals`` (B, nnz) in COO order, ``q`` (B, n_var), ``lo``/``hi`` (B, n_con) in place.

    Inputs are those of :func:`repro.core.qp.linearise_coo` (:class:`repro.core.qp.QPData` fields, local
    frame), with the layout's constants from ``repro.core.qp._dynamics_constants`` (``template``,
    ``lo0``, ``hi0``, ``q_slack``, the variable entries ``idx_a`` (9 N) and ``idx_b`` (3 N)) and
    ``rate_lin`` (B, 4): the input-rate term's linear cost on u_0 (zeros when it is off).
    """
    B, N1, _ = x_lin.shape
    N = N1 - 1
    M = obstacles.shape[1]
    J = neighbours.shape[1]
    r_init, r_dyn, r_area, r_speed, r_obs, r_rec = offsets[0], offsets[1], offsets[2], offsets[3], offsets[4], \
        offsets[5]
    e_speed, e_obs, e_rec, n_x, s0 = offsets[6], offsets[7], offsets[8], offsets[9], offsets[10]
    jd = np.empty((3, 3))
    for b in range(B):
        vals[b, :] = template
        lo[b, :] = lo0
        hi[b, :] = hi0
        for a in range(9):
            lo[b, r_init + a] = x0[b, a]
            hi[b, r_init + a] = x0[b, a]
        for n in range(N):
            phi, theta, psi = x_lin[b, n, 6], x_lin[b, n, 7], x_lin[b, n, 8]
            cf, sf = math.cos(phi), math.sin(phi)
            ct, st = math.cos(theta), math.sin(theta)
            cp, sp = math.cos(psi), math.sin(psi)
            cpst, spst = cp * st, sp * st
            jd[0, 0] = -cpst * sf + sp * cf
            jd[1, 0] = -spst * sf - cp * cf
            jd[2, 0] = -ct * sf
            jd[0, 1] = cp * ct * cf
            jd[1, 1] = sp * ct * cf
            jd[2, 1] = -st * cf
            jd[0, 2] = -spst * cf + cp * sf
            jd[1, 2] = cpst * cf + sp * sf
            jd[2, 2] = 0.0
            hT = h * u_lin[b, n, 0]
            for i in range(3):
                for j in range(3):
                    vals[b, idx_a[9 * n + 3 * i + j]] = -(hT * jd[i, j])
            # d = R e3 = ((∂d/∂ψ)_y, -(∂d/∂ψ)_x, cθ cφ)
            vals[b, idx_b[3 * n]] = -(h * jd[1, 2])
            vals[b, idx_b[3 * n + 1]] = -(h * -jd[0, 2])
            vals[b, idx_b[3 * n + 2]] = -(h * (ct * cf))
            rd = r_dyn + 9 * n
            for a in range(9):
                lo[b, rd + a] = 0.0
            for i in range(3):
                lo[b, rd + 3 + i] = -hT * _dot3(jd[i, 0], jd[i, 1], jd[i, 2], phi, theta, psi)
            lo[b, rd + 5] -= h * g
            for a in range(9):
                hi[b, rd + a] = lo[b, rd + a]
            # area (stage 1 is fixed by x_0: its rows stay unbounded)
            if n >= 1:
                for ax in range(3):
                    lo[b, r_area + 6 * n + 2 * ax] = p_min[b, ax]
                    hi[b, r_area + 6 * n + 2 * ax + 1] = p_max[b, ax]
            # speed: tangent of the ball at the linearisation velocity
            v0, v1, v2 = x_lin[b, n + 1, 3], x_lin[b, n + 1, 4], x_lin[b, n + 1, 5]
            vn = math.sqrt(_dot3(v0, v1, v2, v0, v1, v2))
            if vn > 1e-9:
                vals[b, e_speed + 3 * n] = v0 / vn
                vals[b, e_speed + 3 * n + 1] = v1 / vn
                vals[b, e_speed + 3 * n + 2] = v2 / vn
            else:
                vals[b, e_speed + 3 * n] = 1.0
                vals[b, e_speed + 3 * n + 1] = 0.0
                vals[b, e_speed + 3 * n + 2] = 0.0
            hi[b, r_speed + n] = v_limit
            px, py, pz = x_lin[b, n + 1, 0], x_lin[b, n + 1, 1], x_lin[b, n + 1, 2]
            for m in range(M):  # obstacles
                dx, dy = px - obstacles[b, m, 0], py - obstacles[b, m, 1]
                dn = math.sqrt(dx * dx + dy * dy)
                if dn > 1e-9:
                    nx_, ny_ = dx / dn, dy / dn
                else:
                    nx_, ny_ = 1.0, 0.0
                e = e_obs + 2 * (M * n + m)
                vals[b, e] = nx_
                vals[b, e + 1] = ny_
                if n >= 1 and obstacle_used[b, m]:
                    lo[b, r_obs + M * n + m] = obstacles[b, m, 2] + (nx_ * obstacles[b, m, 0]
                                                                    + ny_ * obstacles[b, m, 1])
            t0, t1, t2 = theta_tilde[n + 1, 0], theta_tilde[n + 1, 1], theta_tilde[n + 1, 2]
            for j in range(J):  # reciprocal
                q0, q1, q2 = neighbours[b, j, n + 1, 0], neighbours[b, j, n + 1, 1], neighbours[b, j, n + 1, 2]
                y0, y1, y2 = (px - q0) / t0, (py - q1) / t1, (pz - q2) / t2
                yn = math.sqrt(_dot3(y0, y1, y2, y0, y1, y2))
                if yn > 1e-9:
                    y0, y1, y2 = y0 / yn, y1 / yn, y2 / yn
                else:
                    y0, y1, y2 = 0.0, 0.0, 1.0
                a0, a1, a2 = y0 / t0, y1 / t1, y2 / t2
                e = e_rec + 3 * (J * n + j)
                vals[b, e] = a0
                vals[b, e + 1] = a1
                vals[b, e + 2] = a2
                if n >= 1 and rec_active[b, j, n + 1]:
                    lo[b, r_rec + J * n + j] = 1.0 + _dot3(a0, a1, a2, q0, q1, q2)
        # linear cost: -2 Q x_ref, -2 Q_u u_ref, L1 on slacks, the input-rate term on u_0
        for l in range(N1):
            for a in range(9):
                q[b, 9 * l + a] = (-2.0 * q_diag[a]) * x_ref[b, l, a]
        for n in range(N):
            for a in range(4):
                q[b, n_x + 4 * n + a] = -2.0 * u_ref[b, a] * qu_diag[a]
        for a in range(4):
            q[b, n_x + a] += rate_lin[b, a]
        for k in range(q_slack.size):
            q[b, s0 + k] = q_slack[k]

