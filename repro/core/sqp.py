"""Globalisation of full SQP (``solver.mode = "sqp"``): a backtracking line search on a merit function.

An undamped SQP step (the whole QP solution) overshoots at start-up, where the tangent-plane
models of the norm constraints and the thrust direction are poor far from the iterate, and the
iteration then cycles between active sets. Each QP step ``d = (du, dx, ds)`` is therefore scaled
by ``alpha`` in {1, 1/2, 1/4, ...}, chosen on the **single-shooting merit** of the inputs, for a
batch of B UAVs in the local frame of :mod:`repro.core.qp`::

    phi(u) = ½ Σ P_xu w² + q_xuᵀ w  +  Σ_{l,f} (q_s s_lf + ½ p_s s_lf²),
    w = (x(u), u),  x_0 measured,  x_{l+1} = x_l + h f(x_l, u_l)   (the model's Euler roll-out),
    s_lf = c max(0, violation of the rows of family f at stage l)  (c = slack_scale)

i.e. the objective of the QP of :mod:`repro.core.qp` with the states eliminated through the *nonlinear*
dynamics and the slacks at their optimal value for the *nonlinear* constraints (area, speed
``||v_l|| <= v_lim``, obstacle ``||p_xy - c_m|| >= r_o``, reciprocal ``||Θ̃_l^-1 (p_l - p̂_j)|| >= 1``).
Because it involves no multipliers, there is no penalty parameter to tune. The QP is the
Gauss-Newton model of ``phi`` at a dynamically consistent iterate (its objective at d = 0 is
``phi``; its constraint rows are the first-order models of the constraints), so a QP step that
lowers the model's objective is a descent direction of ``phi``, and an Armijo condition with the
model's decrease is well posed. After the search, the states are re-simulated from the accepted
inputs (the next iterate is consistent). A fixed point (``d = 0``) is a KKT point of the NLP that
IPOPT solves in :mod:`repro.benchmarks.ipopt`.

Pure numpy: no solver, no I/O.
"""

from __future__ import annotations

import numpy as np

from repro.core import dynamics
from repro.core.qp import NS, QPData, QPLayout

#: QP steps (max |d| over states and inputs) at most this long are taken in full: the local phase
LOCAL_STEP = 1e-2
#: Armijo constant: accepted steps lower phi by at least this fraction of the model's decrease
ARMIJO = 1e-4
#: smallest step tried; if none down to it lowers phi enough, the best one tried is taken
ALPHA_MIN = 2.0**-10


def rollout(x0: np.ndarray, u: np.ndarray, h: float, params) -> np.ndarray:
    """States (B, N+1, 9) of the Euler model from ``x0`` (B, 9) under inputs ``u`` (B, N, 4).

    The same recursion as N calls of :func:`repro.core.dynamics.euler_step`, without the loop: every
    component of the model obeys a scalar linear recursion ``y_{l+1} = α y_l + β_l`` once the
    components it depends on are known (angles: α = 1 - h/τ, β = h K u/τ; yaw: α = 1, β = h ψ̇;
    velocity: α = 1 - h d_i, β = h (T_l (R_l e3)_i - g δ_i3); position: α = 1, β = h v_l), so
    ``y = α^l y_0 + L_α β`` with the lower-triangular ``L_α[l, k] = α^(l-1-k)`` (k < l), solved for
    all stages by one product per group. Equal to the loop up to rounding (tested to 1e-12).
    """
    B, N = u.shape[0], u.shape[1]
    alpha, power, L = _recursions(params, h, N)
    x = np.empty((B, N + 1, x0.shape[-1]))
    beta = np.empty((B, N, 9))
    beta[..., 6] = (h * params.k_phi / params.tau_phi) * u[..., 1]
    beta[..., 7] = (h * params.k_theta / params.tau_theta) * u[..., 2]
    beta[..., 8] = h * u[..., 3]
    _solve(x, x0, beta, power, L, slice(6, 9))
    d = dynamics.thrust_direction(x[:, :N, 6], x[:, :N, 7], x[:, :N, 8])  # (B, N, 3) at stages 0..N-1
    beta[..., 3:6] = h * (d * u[..., :1])
    beta[..., 5] -= h * params.g
    _solve(x, x0, beta, power, L, slice(3, 6))
    beta[..., 0:3] = h * x[:, :N, 3:6]
    _solve(x, x0, beta, power, L, slice(0, 3))
    return x


def _solve(x, x0, beta, power, L, comp: slice) -> None:
    """``x[:, :, comp] = α^l x0 + L_α β`` for the components ``comp`` (in place)."""
    x[:, :, comp] = power[None, :, comp] * x0[:, None, comp] + np.einsum("clk,bkc->blc", L[comp], beta[..., comp])


def _recursions(params, h: float, N: int):
    """α (9,), α^l (N+1, 9) and L_α (9, N+1, N) of :func:`rollout`, cached per (params, h, N)."""
    key = (params, h, N)
    if key not in _RECURSIONS:
        alpha = np.ones(9)
        alpha[3:6] = 1.0 - h * np.asarray(params.drag_array, float)
        alpha[6] = 1.0 - h / params.tau_phi
        alpha[7] = 1.0 - h / params.tau_theta
        l = np.arange(N + 1)[:, None]
        k = np.arange(N)[None, :]
        e = np.maximum(l - 1 - k, 0)
        L = np.where(k < l, alpha[:, None, None] ** e, 0.0)  # (9, N+1, N)
        _RECURSIONS[key] = (alpha, alpha[None, :] ** l, L)
    return _RECURSIONS[key]


_RECURSIONS: dict = {}


def violations(layout: QPLayout, data: QPData, x: np.ndarray) -> np.ndarray:
    """Largest violation per stage and slack family, (B, N, 4) [m or m/s], of the nonlinear constraints.

    ``x`` (B, N+1, 9) states in the local frame. Stages 1..N (index 0 is stage 1), families in the
    order of :data:`repro.core.qp.SLACK_FAMILIES`; the same rows as the QP's (stage-1 positions free, unused
    slots and unflagged stages ignored).
    """
    B, N = x.shape[0], layout.N
    v = np.zeros((B, N, NS))
    p = x[:, 2:, :3]  # stages 2..N
    area = np.maximum(data.p_min[:, None, :] - p, p - data.p_max[:, None, :]).max(axis=-1)
    v[:, 1:, 0] = area
    v[:, :, 1] = _norm(x[:, 1:, 3:6]) - data.v_limit
    if layout.M:
        dist = _norm(p[:, :, None, :2] - data.obstacles[:, None, :, :2])  # (B, N-1, M)
        gap = np.where(data.obstacle_used[:, None, :], data.obstacles[:, None, :, 2] - dist, -np.inf)
        v[:, 1:, 2] = gap.max(axis=-1)
    if layout.J:
        pj = np.moveaxis(data.neighbours[:, :, 2:], 1, 2)  # (B, N-1, J, 3)
        e = _norm((p[:, :, None, :] - pj) / data.theta_tilde[2:, None, :])
        act = np.moveaxis(data.rec_active[:, :, 2:], 1, 2)
        v[:, 1:, 3] = np.where(act, 1.0 - e, -np.inf).max(axis=-1)
    return np.maximum(v, 0.0)


def _norm(a: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis (np.linalg.norm's overhead dominates at these sizes)."""
    return np.sqrt(np.einsum("...k,...k->...", a, a))


def merit(layout: QPLayout, data: QPData, q: np.ndarray, x: np.ndarray, u: np.ndarray, with_slack: bool = False):
    """phi (B,) of the module docstring at states ``x`` (B, N+1, 9) and inputs ``u`` (B, N, 4).

    ``q`` (B, n_var) is the QP's linear cost (:func:`repro.core.qp.linearise_coo`); the constant terms of
    the tracking cost are left out (they cancel in every comparison). With ``with_slack`` also the
    slack variables (B, 4N) at their value for ``x`` (``slack_scale`` x :func:`violations`).
    """
    B = x.shape[0]
    xu = np.concatenate([x.reshape(B, -1), u.reshape(B, -1)], axis=1)
    pd = layout.pdiag
    s = layout.weights.slack_scale * violations(layout, data, x).reshape(B, -1)
    phi = (0.5 * np.einsum("bi,i,bi->b", xu, pd[: layout.s0], xu) + np.einsum("bi,bi->b", q[:, : layout.s0], xu)
           + 0.5 * np.einsum("bi,i,bi->b", s, pd[layout.s0 :], s) + np.einsum("bi,bi->b", q[:, layout.s0 :], s))
    return (phi, s) if with_slack else phi


def model_decrease(layout: QPLayout, q: np.ndarray, rows: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                   w_lin: np.ndarray, w_qp: np.ndarray) -> np.ndarray:
    """Decrease (B,) of the QP's objective from the linearisation point to the QP solution.

    At ``w_lin`` the slacks are set to their smallest feasible value for the QP's own rows
    (``rows`` (B, n_con) = A w_lin without its slack columns); at ``w_qp`` they are the QP's.
    """
    B, pd = w_lin.shape[0], layout.pdiag

    def objective(w):
        return 0.5 * np.einsum("bi,i,bi->b", w, pd, w) + np.einsum("bi,bi->b", q, w)

    viol = np.maximum(np.nan_to_num(lo - rows, neginf=0.0), np.nan_to_num(rows - hi, neginf=0.0))
    w0 = w_lin.copy()
    w0[:, layout.s0 :] = layout.weights.slack_scale * _family_max(layout, viol).reshape(B, -1)
    return objective(w0) - objective(w_qp)


def _family_max(layout: QPLayout, viol: np.ndarray) -> np.ndarray:
    """(B, N, 4) largest violation per stage and family of the soft rows of ``viol`` (B, n_con)."""
    B, N, rb = viol.shape[0], layout.N, layout.row_blocks
    out = np.zeros((B, N, NS))
    out[..., 0] = viol[:, rb["area"]].reshape(B, N, 6).max(axis=-1)
    out[..., 1] = viol[:, rb["speed"]]
    if layout.M:
        out[..., 2] = viol[:, rb["obstacle"]].reshape(B, N, layout.M).max(axis=-1)
    if layout.J:
        out[..., 3] = viol[:, rb["reciprocal"]].reshape(B, N, layout.J).max(axis=-1)
    return np.maximum(out, 0.0)


def line_search(layout: QPLayout, data: QPData, q: np.ndarray, u_lin: np.ndarray, du: np.ndarray,
                decrease: np.ndarray, h: float, params, x_lin: np.ndarray | None = None,
                rolled: np.ndarray | None = None):
    """Backtracking Armijo search on phi along ``du`` (B, N, 4) from ``u_lin``; all members at once.

    ``x_lin`` (B, N+1, 9) with ``rolled`` (B,) bool: the members whose ``x_lin`` is the roll-out
    of their ``u_lin`` (it is not rolled out again). Inputs stay in
    their box: it is convex and both ends of the step lie in it. Returns ``alpha`` (B,), the
    accepted inputs (B, N, 4), their roll-out (B, N+1, 9) and its slack variables (B, 4N).
    """
    x0 = data.x0
    if x_lin is None or rolled is None or not rolled.all():
        x_start = rollout(x0, u_lin, h, params)
        if x_lin is not None and rolled is not None:
            x_start[rolled] = x_lin[rolled]
    else:
        x_start = x_lin
    phi0 = merit(layout, data, q, x_start, u_lin)
    need = ARMIJO * np.maximum(decrease, 0.0)
    B = u_lin.shape[0]
    alpha = np.ones(B)
    best_alpha, best_phi = alpha.copy(), np.full(B, np.inf)
    u_out, x_out = np.empty_like(u_lin), np.empty((B,) + (u_lin.shape[1] + 1, x0.shape[-1]))
    s_out = np.empty((B, q.shape[1] - layout.s0))
    todo = np.ones(B, dtype=bool)
    a = 1.0
    while todo.any() and a >= ALPHA_MIN:
        u_try = u_lin + a * du
        x_try = rollout(x0, u_try, h, params)
        phi, s_try = merit(layout, data, q, x_try, u_try, with_slack=True)
        better = todo & (phi < best_phi)
        best_alpha[better], best_phi[better] = a, phi[better]
        ok = todo & (phi <= phi0 - a * need)
        alpha[ok], u_out[ok], x_out[ok], s_out[ok] = a, u_try[ok], x_try[ok], s_try[ok]
        todo &= ~ok
        a *= 0.5
    if todo.any():  # no step lowered phi enough: the best one tried
        u_out[todo] = u_lin[todo] + best_alpha[todo, None, None] * du[todo]
        x_out[todo] = rollout(x0[todo], u_out[todo], h, params)
        s_out[todo] = layout.weights.slack_scale * violations(layout, data, x_out)[todo].reshape(-1, s_out.shape[1])
        alpha[todo] = best_alpha[todo]
    return alpha, u_out, x_out, s_out


def constraint_rows(layout: QPLayout, vals: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``A w`` (B, n_con) with the slack columns left out; ``vals`` (B, nnz) in COO order."""
    r, c = _coo_index(layout)
    keep = c < layout.s0
    prod = vals[:, keep] * w[:, c[keep]]
    out = np.zeros((w.shape[0], layout.n_con))
    for b in range(w.shape[0]):
        out[b] = np.bincount(r[keep], weights=prod[b], minlength=layout.n_con)
    return out


def _coo_index(layout: QPLayout):
    """Row and column of every COO entry of the layout (cached on it)."""
    cache = layout.__dict__
    if "_coo_rc" not in cache:
        from repro.core.condense import CondensedLayout

        cache["_coo_rc"] = CondensedLayout._coo(layout)
    return cache["_coo_rc"]
