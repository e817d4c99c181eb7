"""The numpy formulations the compiled kernels replaced, kept as test oracles.

:func:`linearise_coo_numpy` is the array-expression version of :func:`repro.core.qp.linearise_coo`
(now :mod:`repro.core.linearise_kernel`) and :func:`condense_numpy` that of :func:`repro.core.condense.condense`
(now :mod:`repro.core.condense_kernel`): batched numpy products in place of loops. The kernels must agree
with them within floating-point reassociation (the tests state the tolerance).
"""

from __future__ import annotations

import numpy as np

from repro.core.condense import CondensedLayout, CondensedQP
from repro.core.dynamics import QuadrotorParams
from repro.core.qp import (
    _AD_COLS,
    _AD_ROWS,
    _BD_COLS,
    _BD_ROWS,
    INF,
    NS,
    NU,
    NX,
    QPData,
    QPLayout,
    _dynamics_constants,
    input_rate_linear,
)

_EX = np.array([1.0, 0.0, 0.0])
_EZ = np.array([0.0, 0.0, 1.0])


def linearise_coo_numpy(layout: QPLayout, data: QPData, x_lin: np.ndarray, u_lin: np.ndarray, params: QuadrotorParams,
                  h: float):
    """The numpy formulation of :func:`repro.core.qp.linearise_coo` (the compiled kernel's oracle).
    """
    N, M, J = layout.N, layout.M, layout.J
    B = data.x0.shape[0]
    w = layout.weights
    template, idx_a, idx_b, lo0, hi0, q_slack = _dynamics_constants(layout, params, h)
    vals = np.empty((B, layout.nnz))
    vals[:] = template
    lo = np.empty((B, layout.n_con))
    lo[:] = lo0
    hi = np.empty((B, layout.n_con))
    hi[:] = hi0
    rb = layout.row_blocks

    # init
    lo[:, rb["init"]] = data.x0
    hi[:, rb["init"]] = data.x0
    # Euler dynamics linearised at (x̄_l, ū_l): x_{l+1} - A_l x_l - B_l u_l = c_l. Only the thrust
    # direction varies: with d = R(φ,θ,ψ) e3 and J_d = dd/d(φ,θ,ψ),
    # A_l[v, ang] = h T J_d, B_l[v, T] = h d, and c_l = h (-g e3 - T J_d ang̅) on the v rows, 0 elsewhere.
    ang = x_lin[:, :N, 6:9]
    thrust = u_lin[..., 0]
    cf, sf = np.cos(ang[..., 0]), np.sin(ang[..., 0])
    ct, st = np.cos(ang[..., 1]), np.sin(ang[..., 1])
    cp, sp_ = np.cos(ang[..., 2]), np.sin(ang[..., 2])
    jd = np.empty((B, N, 3, 3))  # d(R e3)/d(φ, θ, ψ), rows x, y, z
    cpst, spst = cp * st, sp_ * st  # shared products (same rounding as the expanded expressions)
    jd[..., 0, 0] = -cpst * sf + sp_ * cf
    jd[..., 1, 0] = -spst * sf - cp * cf
    jd[..., 2, 0] = -ct * sf
    jd[..., 0, 1] = cp * ct * cf
    jd[..., 1, 1] = sp_ * ct * cf
    jd[..., 2, 1] = -st * cf
    jd[..., 0, 2] = -spst * cf + cp * sf
    jd[..., 1, 2] = cpst * cf + sp_ * sf
    jd[..., 2, 2] = 0.0
    d = np.empty((B, N, 3))  # R e3 = (dR e3/dψ)_y, -(dR e3/dψ)_x, cθ cφ: exactly, so copied
    d[..., 0] = jd[..., 1, 2]
    d[..., 1] = -jd[..., 0, 2]
    d[..., 2] = ct * cf
    hT = (h * thrust)[..., None, None]
    vals[:, idx_a] = -(hT * jd).reshape(B, -1)
    vals[:, idx_b] = -(h * d).reshape(B, -1)
    c = np.zeros((B, N, NX))
    c[..., 3:6] = -hT[..., 0] * np.einsum("bnij,bnj->bni", jd, ang)
    c[..., 5] -= h * params.g
    lo[:, rb["dyn"]] = c.reshape(B, -1)
    hi[:, rb["dyn"]] = lo[:, rb["dyn"]]
    # area: side 0 lower bound p_min, side 1 upper bound p_max (stage 1 is fixed by x_0: left unbounded)
    area_lo = lo[:, rb["area"]].reshape(B, N, 3, 2)
    area_hi = hi[:, rb["area"]].reshape(B, N, 3, 2)
    area_lo[:, 1:, :, 0] = data.p_min[:, None, :]
    area_hi[:, 1:, :, 1] = data.p_max[:, None, :]
    # speed: tangent of the ball at the linearisation velocity (outer approximation, hence the margin)
    vbar = x_lin[:, 1:, 3:6]
    vn = np.sqrt(np.einsum("bnk,bnk->bn", vbar, vbar))[..., None]
    nrm = np.where(vn > 1e-9, vbar / np.maximum(vn, 1e-9), _EX)
    vals[:, layout.blocks["speed_v"]] = nrm.reshape(B, -1)
    hi[:, rb["speed"]] = data.v_limit
    # Stage 1 positions are p_0 + h v_0, fixed by the measured state whatever the inputs: a
    # position constraint there cannot change the optimal (x, u) and would only force a slack
    # (and hard, slow QPs) after plant-model mismatch. Its rows stay unbounded.
    if M:  # obstacles: half-space tangent to the inflated disc at the point nearest the linearised position
        dxy = x_lin[:, 1:, None, :2] - data.obstacles[:, None, :, :2]  # (B, N, M, 2)
        dn = np.sqrt(np.einsum("bnmk,bnmk->bnm", dxy, dxy))[..., None]
        n_obs = np.where(dn > 1e-9, dxy / np.maximum(dn, 1e-9), _EX[:2])
        vals[:, layout.blocks["obs_p"]] = n_obs.reshape(B, -1)
        bound = data.obstacles[:, None, :, 2] + np.einsum("bnmk,bmk->bnm", n_obs[:, 1:], data.obstacles[..., :2])
        obs_lo = lo[:, rb["obstacle"]].reshape(B, N, M)
        obs_lo[:, 1:] = np.where(data.obstacle_used[:, None, :], bound, -INF)
    if J:  # reciprocal: half-space tangent to the outer ellipsoid around the predicted neighbour
        th = data.theta_tilde[1:]  # (N, 3)
        pj = data.neighbours[:, :, 1:].transpose(0, 2, 1, 3)  # (B, N, J, 3)
        y = (x_lin[:, 1:, None, :3] - pj) / th[None, :, None, :]
        yn = np.sqrt(np.einsum("bnjk,bnjk->bnj", y, y))[..., None]
        yhat = np.where(yn > 1e-9, y / np.maximum(yn, 1e-9), _EZ)
        a = yhat / th[None, :, None, :]  # gradient direction in p
        vals[:, layout.blocks["rec_p"]] = a.reshape(B, -1)
        act = data.rec_active[:, :, 1:].transpose(0, 2, 1).copy()
        act[:, 0] = False  # stage 1: fixed by x_0
        bound = 1.0 + np.einsum("bnjk,bnjk->bnj", a, pj)
        lo[:, rb["reciprocal"]] = np.where(act, bound, -INF).reshape(B, -1)

    # linear cost: -2 Q x_ref, -2 Qu u_ref, l1 on slacks
    q = np.empty((B, layout.n_var))
    q[:, : layout.n_x] = (-2.0 * np.asarray(w.q_diag) * data.x_ref).reshape(B, -1)
    q[:, layout.n_x : layout.s0] = np.tile(-2.0 * data.u_ref * np.asarray(w.qu_diag), (1, N))
    q[:, layout.s0 :] = q_slack
    if w.du_diag is not None and data.u_prev is not None and np.any(w.du_diag):
        q[:, layout.u0 : layout.u0 + NU] += input_rate_linear(data.u_prev, w.du_diag)
    return vals, q, lo, hi




#: rows of the augmented state [x; 1]: the affine term c_l rides in the propagation matrix
NA = NX + 1


def _workspace(cl: CondensedLayout, B: int) -> dict:
    """Arrays of a batch of B reused from call to call, their structural zeros and ones written once.

    Why: these arrays are 0.1-0.5 MB each, above glibc's mmap threshold, so fresh ones cost page
    faults on every call; measured, that tripled the time of :func:`condense` (1.5 ms against 0.5
    ms for B = 7, CPU time).
    """
    ws = cl.__dict__.setdefault("_ws_numpy", {})
    if B not in ws:
        N, nu, Rs = cl.layout.N, NU * cl.layout.N, cl.rows_per_stage
        d = np.arange(cl.nz)
        H = np.zeros((B, cl.nz, cl.nz))
        H[:, d[nu:], d[nu:]] = cl.ps  # slack block: constant and diagonal
        A = np.zeros((B, N, NA, NA))
        A[:, :, NX, NX] = 1.0
        aG = np.zeros((B, N + 1, NA, 1 + nu))
        aG[:, :, NX, 0] = 1.0
        px = np.zeros((N + 1, NA))
        px[:, :NX] = cl.px
        ws.clear()  # one batch size per controller: keep the newest only
        ws[B] = {"A": A, "Bm": np.zeros((B, N, NA, NU)), "aG": aG, "Gw": np.empty((B, (N + 1) * NA, 1 + nu)),
                 "px": px.reshape(-1), "v": np.zeros((B, N + 1, NA)), "H": H, "f": np.empty((B, cl.nz)),
                 "coef": np.zeros((B, cl.n_rows * NA)), "Cu": np.empty((B, N, Rs, 1 + nu)),
                 "C": np.zeros((B, cl.n_rows, cl.nz)),
                 # flat positions in one stage's (NA, NA) / (NA, NU) block, and in the (R, NA) row coefficients
                 "iA": _AD_ROWS * NA + _AD_COLS, "ic": np.arange(NX) * NA + NX, "iB": _BD_ROWS * NU + _BD_COLS,
                 "icoef": (cl.x_target // NX) * NA + cl.x_target % NX,
                 "Hdiag": np.einsum("bii->bi", H)[:, :nu]}  # a writable view of H's input diagonal
    return ws[B]


def condense_numpy(cl: CondensedLayout, vals: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> CondensedQP:
    """Condense a batch of sparse QPs given by :func:`repro.core.qp.linearise_coo` (values in COO order).

    ``vals`` (B, nnz), ``q`` (B, n_var), ``lo``/``hi`` (B, n_con). Returns :class:`CondensedQP`,
    whose arrays are the layout's workspace: valid until the next call with the same B.

    The states are propagated in the augmented form ``[x_{l+1}; 1] = [[A_l, c_l], [0, 1]] [x_l; 1]
    + [B_l; 0] u_l``, with ``[a | G]`` side by side, so that one product per stage carries both
    (fewer, larger products: the Python call overhead, not the flops, is what costs here).
    """
    lay = cl.layout
    B, N, nu = vals.shape[0], lay.N, NU * lay.N
    rb = lay.row_blocks
    ws = _workspace(cl, B)
    A, Bm, aG = ws["A"], ws["Bm"], ws["aG"]
    Af = A.reshape(B, N, NA * NA)
    Af[:, :, ws["iA"]] = -vals[:, cl.dyn_A].reshape(B, N, _AD_ROWS.size)
    Af[:, :, ws["ic"]] = lo[:, rb["dyn"]].reshape(B, N, NX)
    Bm.reshape(B, N, NA * NU)[:, :, ws["iB"]] = -vals[:, cl.dyn_B].reshape(B, N, _BD_ROWS.size)
    aG[:, 0, :NX, 0] = lo[:, rb["init"]]
    for l in range(N):  # block lower triangular: only the columns of inputs k < l are non-zero (never written)
        k = 1 + NU * l
        aG[:, l + 1, :, :k] = np.matmul(A[:, l], aG[:, l, :, :k])
        aG[:, l + 1, :, k : k + NU] = Bm[:, l]
    a, G = aG[:, :, :NX, 0], aG[:, :, :NX, 1:]
    # cost: states substituted (P is diagonal: a weighted Gram matrix of G, one batched matmul; the
    # constant row of the augmented state has weight 0)
    aGf = aG.reshape(B, (N + 1) * NA, 1 + nu)
    Gw = np.multiply(aGf, ws["px"][None, :, None], out=ws["Gw"])
    H = ws["H"]
    H[:, :nu, :nu] = np.matmul(Gw[:, :, 1:].transpose(0, 2, 1), aGf[:, :, 1:])
    ws["Hdiag"] += cl.pu
    v = ws["v"]  # P_x a + q_x, padded
    np.multiply(cl.px, a, out=v[:, :, :NX])
    v[:, :, :NX] += q[:, : lay.n_x].reshape(B, N + 1, NX)
    if cl.pu_extra is not None:  # the input-rate term of qp.input_rate_hessian (off the diagonal)
        H[:, :nu, :nu] += cl.pu_extra
    f = ws["f"]
    f[:, :nu] = np.matmul(v.reshape(B, 1, -1), aGf[:, :, 1:])[:, 0] + q[:, lay.n_x : lay.s0]
    f[:, nu:] = q[:, lay.s0 :]
    # constraint rows (grouped by stage): the coefficients on one stage's states times that stage's
    # [a | G]: column 0 is the rows' value at u = 0 (their bounds' shift), the rest their input coefficients
    coef = ws["coef"]
    coef[:, ws["icoef"]] = vals[:, cl.x_entries]
    coef = coef.reshape(B, N, cl.rows_per_stage, NA)
    rows_aG = np.matmul(coef, aG[:, 1:], out=ws["Cu"]).reshape(B, cl.n_rows, 1 + nu)
    C = ws["C"]
    C[:, :, :nu] = rows_aG[:, :, 1:]
    C[:, cl.s_rows, cl.s_cols] = vals[:, cl.s_entries]
    shift = rows_aG[:, :, 0]
    z_lo = np.concatenate([lo[:, rb["inputs"]], lo[:, rb["slack"]]], axis=1)
    z_hi = np.concatenate([hi[:, rb["inputs"]], hi[:, rb["slack"]]], axis=1)
    return CondensedQP(H=H, f=f, z_lo=z_lo, z_hi=z_hi, C=C, lo=lo[:, cl.rows] - shift, hi=hi[:, cl.rows] - shift,
                       a=a, G=G)


def screen_numpy(cl: CondensedLayout, qp: CondensedQP, z_guess: np.ndarray, margin: float,
           active_rows: np.ndarray | None = None):
    """Rows worth handing to an active-set solver, and the variables they involve, for a batch.

    A row is kept if it has a finite bound within ``margin`` of its value at ``z_guess`` (B, nz)
    (the linearisation point), or is flagged in ``active_rows`` (B, R) (the previous active set).
    Inputs are always kept; a slack only if a kept row involves it (otherwise it is 0 at the
    optimum). Returns ``rows`` (B, R) and ``cols`` (B, nz) bool. Leaving rows out is a relaxation:
    the solver must check them at its solution (:meth:`repro.solvers.daqp_backend.DAQPBackend.solve_dense`).
    """
    g = np.matmul(qp.C, z_guess[..., None])[..., 0]
    finite = np.isfinite(qp.lo) | np.isfinite(qp.hi)
    rows = finite & ((g - qp.lo < margin) | (qp.hi - g < margin))
    if active_rows is not None:
        rows |= finite & (active_rows != 0)
    cols = np.matmul(rows.astype(np.float64), cl.slack_of_row) > 0.0
    cols[:, : NU * cl.layout.N] = True
    return rows, cols


def expand_numpy(cl: CondensedLayout, qp: CondensedQP, z: np.ndarray) -> np.ndarray:
    """Decision vectors (B, n_var) of the sparse QP from condensed solutions ``z`` (B, nz)."""
    nu = NU * cl.layout.N
    x = qp.states(z[:, :nu])
    return cl.layout.join(x, z[:, :nu].reshape(-1, cl.layout.N, NU), z[:, nu:].reshape(-1, cl.layout.N, NS))
