"""Linearise one agent's OCP at an iterate into a sparse QP with a fixed sparsity pattern.

The QP is written in a **local frame** whose origin is the UAV's measured position (docs/numerics.md#prototype,
docs/numerics.md#performance:
OSQP's relative tolerances scale with the data, so absolute coordinates solve far-away UAVs
loosely). Decision vector, for horizon N::

    w = [x_0 .. x_N (9 each) | u_0 .. u_{N-1} (4 each) | s_1 .. s_N (4 each)]

``s_l`` holds one non-negative slack per stage and constraint family (area, speed, obstacle,
reciprocal): exact-penalty soft constraints, so every QP is feasible; inputs stay hard.
The penalty is ``w_f (slack_l1 v + slack_l2 v^2)`` on the violation ``v`` [m or m/s]; the slack
*variable* is ``s = slack_scale v``, a pure change of units chosen for the solver's conditioning
(the optimum in (x, u) does not depend on it). With ``slack_scale = 100`` the slack's linear cost
``w_f slack_l1 / slack_scale`` (100-1000) and hence the multipliers of the always-active ``s >= 0``
rows sit in the range of the tracking cost (2-600) instead of 1e5-1e6, which is what OSQP's
scaling and its duality-gap test need to stop at the median in ~20 instead of ~90 iterations.

Rows of ``A`` (``l <= A w <= u``), in this order:

=============  ================  ======================================================
block          rows              meaning
=============  ================  ======================================================
init           9                 x_0 = measured state (local frame)
dynamics       9 N               x_{l+1} - A_l x_l - B_l u_l = c_l (Euler, eq. 2, linearised)
inputs         4 N               u_min <= u_l <= u_max (hard, eq. 17)
slack          4 N               s >= 0
area           6 N               p_min <= p_l +- s/scale <= p_max, l = 2..N (eq. 15)
speed          N                 n_l . v_l - s/scale <= v_max - margin (eq. 16, tangent)
obstacle       M N               n . (L_o p_l - c_m) + s/scale >= r_o, l = 2..N (eq. 12, tangent half-space)
reciprocal     J N               a . (p_l - p_j[l]) + s/scale >= 1, flagged l >= 2 (eq. 14, tangent half-space)
=============  ================  ======================================================

Obstacle and reciprocal rows exist for ``M`` obstacle and ``J`` neighbour *slots* at every stage,
whether used or not, so the pattern never changes; unused rows get infinite bounds.
In the paper's ``reciprocal_mode = "first"`` only the first flagged stage of each neighbour is
given finite bounds. Position rows of stage 1 stay unbounded: p_1 = p_0 + h v_0 is fixed by the
measured state, so a constraint there could not change (x, u) and would only force a slack.
Unbounded rows keep their (tangent) coefficients: zeroing them was measured to slow ADMM down,
at the price that they enter OSQP's scaling (a ~1e-7 effect on the solution). The Gauss-Newton
Hessian ``P`` is constant.

Everything here is vectorised over a leading batch axis ``B`` (UAVs linearised together): the
per-UAV path is the same code with ``B = 1``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from repro.core import dynamics, linearise_kernel
from repro.core.dynamics import QuadrotorParams

NX, NU, NS = 9, 4, 4
INF = np.inf
#: slack families, in their order inside s_l
SLACK_FAMILIES = ("area", "speed", "obstacle", "reciprocal")

# Structural non-zeros of the Euler Jacobians (independent of the values, so the pattern is fixed).
_AD_ROWS, _AD_COLS = np.nonzero(
    np.eye(NX)
    + np.block([[np.zeros((3, 3)), np.eye(3), np.zeros((3, 3))],
                [np.zeros((3, 3)), np.eye(3), np.ones((3, 3))],
                [np.zeros((3, 9))]])
)
_BD_ROWS = np.array([3, 4, 5, 6, 7, 8])
_BD_COLS = np.array([0, 0, 0, 1, 2, 3])


@dataclass(frozen=True)
class QPWeights:
    """Cost weights of eq. (18) and the exact-penalty slack weights.

    ``slack_l1`` [1/m] and ``slack_l2`` [1/m^2] weigh the violation ``v`` itself; ``slack_scale``
    only sets the unit of the slack variable ``s = slack_scale v``.
    """

    q_diag: np.ndarray  # (9,)
    qu_diag: np.ndarray  # (4,)
    slack_l1: float
    slack_l2: float
    slack_scale: float
    slack_weights: np.ndarray = field(default_factory=lambda: np.ones(NS))  # (4,) per slack family
    du_diag: np.ndarray | None = None  # (4,) input-rate weight R_d of input_rate_hessian; None/zeros = off

    @property
    def slack_linear(self) -> np.ndarray:
        """(4,) linear cost per unit of the slack *variable*: ``w_f slack_l1 / slack_scale``."""
        return self.slack_l1 * np.asarray(self.slack_weights, float) / self.slack_scale

    @property
    def slack_quadratic(self) -> np.ndarray:
        """(4,) quadratic cost per unit² of the slack variable: ``w_f slack_l2 / slack_scale²``."""
        return self.slack_l2 * np.asarray(self.slack_weights, float) / self.slack_scale**2


class QPLayout:
    """Index maps and the fixed sparsity pattern of one agent's QP.

    Parameters
    ----------
    horizon : int
        N.
    n_obstacles : int
        Obstacle slots M (cylinders perceived at once).
    n_neighbours : int
        Neighbour slots J (other UAVs avoided at once).
    weights : QPWeights
    """

    def __init__(self, horizon: int, n_obstacles: int, n_neighbours: int, weights: QPWeights):
        N, M, J = horizon, n_obstacles, n_neighbours
        self.N, self.M, self.J = N, M, J
        self.weights = weights
        self.ix = lambda l, a=0: l * NX + a  # noqa: E731  (index helpers, documented above)
        self.n_x = NX * (N + 1)
        self.n_u = NU * N
        self.n_var = self.n_x + self.n_u + NS * N
        self.u0 = self.n_x  # first input column
        self.s0 = self.n_x + self.n_u  # first slack column

        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        self.blocks: dict[str, slice] = {}  # entry ranges (COO order) of the value blocks
        self.row_blocks: dict[str, slice] = {}
        n_rows = 0
        n_ent = 0

        def add(name, r, c, nrows):
            nonlocal n_rows, n_ent
            r = np.asarray(r).ravel() + n_rows
            c = np.asarray(c).ravel()
            rows.append(r)
            cols.append(c)
            self.blocks[name] = slice(n_ent, n_ent + r.size)
            n_ent += r.size
            return r

        def rows_start(name, nrows):
            nonlocal n_rows
            self.row_blocks[name] = slice(n_rows, n_rows + nrows)
            n_rows += nrows

        L = np.arange(N)
        # init: x_0
        add("init", np.arange(NX), np.arange(NX), NX)
        rows_start("init", NX)
        # dynamics rows r = 9 l + a: +x_{l+1}, -A_l x_l, -B_l u_l
        a = np.arange(NX)
        add("dyn_next", (NX * L[:, None] + a).ravel(), (NX * (L[:, None] + 1) + a).ravel(), 0)
        add("dyn_A", NX * L[:, None] + _AD_ROWS, NX * L[:, None] + _AD_COLS, 0)
        add("dyn_B", NX * L[:, None] + _BD_ROWS, self.u0 + NU * L[:, None] + _BD_COLS, 0)
        rows_start("dyn", NX * N)
        # inputs
        add("inputs", np.arange(NU * N), self.u0 + np.arange(NU * N), 0)
        rows_start("inputs", NU * N)
        # slack >= 0
        add("slack", np.arange(NS * N), self.s0 + np.arange(NS * N), 0)
        rows_start("slack", NS * N)
        # area: row 6(l-1) + 2*axis + side; side 0: p + s/sc >= p_min, side 1: p - s/sc <= p_max
        ax = np.arange(3)
        r_area = (6 * L[:, None, None] + 2 * ax[None, :, None] + np.arange(2)[None, None, :])
        c_p = np.broadcast_to(NX * (L[:, None, None] + 1) + ax[None, :, None], r_area.shape)
        c_s = np.broadcast_to(self.s0 + NS * L[:, None, None] + 0, r_area.shape)
        add("area_p", r_area, c_p, 0)
        add("area_s", r_area, c_s, 0)
        rows_start("area", 6 * N)
        # speed: n . v_l - s/sc <= vmax
        add("speed_v", np.repeat(L, 3), (NX * (L[:, None] + 1) + 3 + ax).ravel(), 0)
        add("speed_s", L, self.s0 + NS * L + 1, 0)
        rows_start("speed", N)
        # obstacles: row l*M + m; entries on p_x, p_y, slack
        if M:
            r_obs = (M * L[:, None] + np.arange(M)).ravel()  # (N*M,)
            lstage = np.repeat(L, M)
            add("obs_p", np.repeat(r_obs, 2), (NX * (lstage[:, None] + 1) + np.arange(2)).ravel(), 0)
            add("obs_s", r_obs, self.s0 + NS * lstage + 2, 0)
        rows_start("obstacle", M * N)
        if J:
            r_rec = (J * L[:, None] + np.arange(J)).ravel()
            lstage = np.repeat(L, J)
            add("rec_p", np.repeat(r_rec, 3), (NX * (lstage[:, None] + 1) + ax).ravel(), 0)
            add("rec_s", r_rec, self.s0 + NS * lstage + 3, 0)
        rows_start("reciprocal", J * N)
        self.n_con = n_rows
        self.nnz = n_ent

        r_all = np.concatenate(rows)
        c_all = np.concatenate(cols)
        # Map COO entry order -> CSC data order, by converting entry ids (1-based, never zero).
        ids = sp.csc_matrix((np.arange(1, self.nnz + 1, dtype=float), (r_all, c_all)),
                            shape=(self.n_con, self.n_var))
        ids.sort_indices()
        if ids.nnz != self.nnz:
            raise RuntimeError("QPLayout: duplicate entries in the constraint pattern")  # programming error
        self.csc_perm = ids.data.astype(np.int64) - 1
        self.A_indptr = ids.indptr.copy()
        self.A_indices = ids.indices.copy()

        # constant entries (template) and constant bounds
        t = np.zeros(self.nnz)
        t[self.blocks["init"]] = 1.0
        t[self.blocks["dyn_next"]] = 1.0
        t[self.blocks["inputs"]] = 1.0
        t[self.blocks["slack"]] = 1.0
        t[self.blocks["area_p"]] = 1.0
        inv = 1.0 / weights.slack_scale
        t[self.blocks["area_s"]] = np.tile([inv, -inv], 3 * N)
        t[self.blocks["speed_s"]] = -inv
        if M:
            t[self.blocks["obs_s"]] = inv
        if J:
            t[self.blocks["rec_s"]] = inv
        self.template = t

        # constant Hessian (Gauss-Newton: P = 2 blkdiag(Q, .., Q, Q_u, .., slack quadratic)), upper triangle
        pdiag = np.concatenate([
            np.tile(2.0 * np.asarray(weights.q_diag, float), N + 1),
            np.tile(2.0 * np.asarray(weights.qu_diag, float), N),
            np.tile(2.0 * weights.slack_quadratic, N),
        ])
        self.P = sp.diags(pdiag).tocsc()
        self.pdiag = pdiag
        if weights.du_diag is not None and np.any(weights.du_diag):
            P = sp.lil_matrix(self.P)
            P[self.u0 : self.s0, self.u0 : self.s0] += input_rate_hessian(N, weights.du_diag)
            self.P = P.tocsc()

    # ------------------------------------------------------------------------------------------
    def pattern(self, data: np.ndarray | None = None) -> sp.csc_matrix:
        """The constraint matrix with this layout's fixed pattern (``data`` in CSC order)."""
        if data is None:
            data = self.template[self.csc_perm]
        return sp.csc_matrix((data, self.A_indices, self.A_indptr), shape=(self.n_con, self.n_var))

    def split(self, w: np.ndarray):
        """Split decision vectors (..., n_var) into x (..., N+1, 9), u (..., N, 4), s (..., N, 4)."""
        lead = w.shape[:-1]
        x = w[..., : self.n_x].reshape(lead + (self.N + 1, NX))
        u = w[..., self.n_x : self.s0].reshape(lead + (self.N, NU))
        s = w[..., self.s0 :].reshape(lead + (self.N, NS))
        return x, u, s

    def join(self, x: np.ndarray, u: np.ndarray, s: np.ndarray | None = None) -> np.ndarray:
        lead = x.shape[:-2]
        if s is None:
            s = np.zeros(lead + (self.N, NS))
        return np.concatenate([x.reshape(lead + (-1,)), u.reshape(lead + (-1,)), s.reshape(lead + (-1,))], axis=-1)


def input_rate_hessian(horizon: int, du_diag: np.ndarray) -> sp.csc_matrix:
    """Hessian (N*4, N*4) over the stacked inputs of the input-rate cost
    ``sum_{l=0}^{N-1} (u_l - u_{l-1})^T R_d (u_l - u_{l-1})``, ``R_d = diag(du_diag)``, with ``u_{-1}``
    the input applied at the previous step (data: its linear part is :func:`input_rate_linear`).

    In the QP's convention (cost ``w^T P w / 2 + q^T w``) this is ``2 D^T R_d D`` with D the first
    difference; it is block tridiagonal: ``4 R_d`` on the diagonal (``2 R_d`` for the last stage) and
    ``-2 R_d`` beside it. An additive term: with ``du_diag = 0`` the QP is eq. (18) unchanged.
    """
    r = sp.diags(np.asarray(du_diag, float))
    diff = sp.eye(horizon) - sp.eye(horizon, k=-1)  # row l: u_l - u_{l-1} (u_{-1} is data)
    d = sp.kron(diff, sp.eye(NU))
    return (2.0 * d.T @ sp.kron(sp.eye(horizon), r) @ d).tocsc()


def input_rate_linear(u_prev: np.ndarray, du_diag: np.ndarray) -> np.ndarray:
    """Linear cost (B, 4) on u_0 of the input-rate term: ``-2 R_d u_prev`` for the previous input ``u_prev`` (B, 4)."""
    return -2.0 * np.asarray(du_diag, float) * u_prev


@dataclass
class QPData:
    """Stage-wise problem data of a batch of agents at one control step, in each agent's local frame.

    Shapes use B = batch, N = horizon, M = obstacle slots, J = neighbour slots.
    """

    x0: np.ndarray  # (B, 9) measured state (position 0 in the local frame)
    x_ref: np.ndarray  # (B, N+1, 9) reference states
    u_ref: np.ndarray  # (B, 4) reference input (held)
    p_min: np.ndarray  # (B, 3) box, local frame
    p_max: np.ndarray  # (B, 3)
    v_limit: float  # v_max - speed margin
    obstacles: np.ndarray  # (B, M, 3) local centre x, y and control radius r_o; unused slots ignored
    obstacle_used: np.ndarray  # (B, M) bool
    neighbours: np.ndarray  # (B, J, N+1, 3) predicted neighbour positions, local frame
    rec_active: np.ndarray  # (B, J, N+1) bool: constrain stage l against slot j
    theta_tilde: np.ndarray  # (N+1, 3) outer-ellipsoid semi-axes per stage
    u_prev: np.ndarray | None = None  # (B, 4) input applied at the previous step (input-rate cost only)


def _dynamics_constants(layout: QPLayout, params: QuadrotorParams, h: float):
    """Constant part of the linearised Euler dynamics, cached per (params, h) on the layout.

    Of ``A_d = I + h A_c`` and ``B_d = h B_c`` only the thrust-direction block ``h T d(R e3)/d(φ,θ,ψ)``
    (rows v, cols angles) and ``h R e3`` (rows v, col T) depend on the linearisation point; every
    other entry (1, h, 1 - h d, 1 - h/τ, h K/τ, h) is constant and is written once.
    """
    key = (params, h)
    cache = layout.__dict__.setdefault("_dyn_cache", {})
    if key not in cache:
        a_c, b_c = dynamics.jacobians(np.zeros(NX), np.zeros(NU), params)  # T = 0: no thrust-direction terms
        a_d = np.eye(NX) + h * a_c
        b_d = h * b_c
        a_const = -a_d[_AD_ROWS, _AD_COLS]
        b_const = -b_d[_BD_ROWS, _BD_COLS]
        a_var = np.nonzero((_AD_ROWS >= 3) & (_AD_ROWS < 6) & (_AD_COLS >= 6))[0]  # 9 per stage, row-major
        b_var = np.nonzero(_BD_COLS == 0)[0]  # 3 per stage
        nA, nB = _AD_ROWS.size, _BD_ROWS.size
        t = layout.template.copy()
        t[layout.blocks["dyn_A"]] = np.tile(a_const, layout.N)
        t[layout.blocks["dyn_B"]] = np.tile(b_const, layout.N)
        stages = np.arange(layout.N)[:, None]
        idx_a = (layout.blocks["dyn_A"].start + nA * stages + a_var).ravel()
        idx_b = (layout.blocks["dyn_B"].start + nB * stages + b_var).ravel()
        # constant bounds: inputs, slacks >= 0; everything else is filled per step
        lo = np.full(layout.n_con, -INF)
        hi = np.full(layout.n_con, INF)
        rb = layout.row_blocks
        lo[rb["inputs"]] = np.tile(params.u_min, layout.N)
        hi[rb["inputs"]] = np.tile(params.u_max, layout.N)
        lo[rb["slack"]] = 0.0
        w = layout.weights
        q_s = np.tile(w.slack_linear, layout.N)
        cache[key] = (t, idx_a, idx_b, lo, hi, q_s)
    return cache[key]


def linearise(layout: QPLayout, data: QPData, x_lin: np.ndarray, u_lin: np.ndarray, params: QuadrotorParams,
              h: float):
    """Fill the QP at the linearisation point (``x_lin`` (B, N+1, 9), ``u_lin`` (B, N, 4)).

    On the NMPC hot path: every quantity is computed for all B agents and N stages at once.

    Returns
    -------
    Ax : ndarray (B, nnz)
        Constraint values in CSC order of :meth:`QPLayout.pattern`.
    q, lo, hi : ndarrays (B, n_var), (B, n_con), (B, n_con)
    """
    vals, q, lo, hi = linearise_coo(layout, data, x_lin, u_lin, params, h)
    return vals[:, layout.csc_perm], q, lo, hi


def linearise_coo(layout: QPLayout, data: QPData, x_lin: np.ndarray, u_lin: np.ndarray, params: QuadrotorParams,
                  h: float, out=None):
    """:func:`linearise` with the constraint values in the layout's COO entry order (``layout.blocks``).

    The condensed path (:mod:`repro.core.condense`) reads the stage-wise Jacobians from these blocks.
    The equations are those of :mod:`repro.core.linearise_kernel` (compiled). ``out``, if given, is a
    tuple ``(vals, q, lo, hi)`` of arrays of the right shapes filled in place (the controller's
    preallocated buffers); otherwise fresh arrays are returned.
    """
    B = data.x0.shape[0]
    # the constants of the last (params, h), found by identity: hashing the params per step is measurable
    last = layout.__dict__.get("_dyn_last")
    if last is None or last[0] is not params or last[1] != h:
        rate_on = layout.weights.du_diag is not None and bool(np.any(layout.weights.du_diag))
        last = layout.__dict__["_dyn_last"] = (params, h, _dynamics_constants(layout, params, h), rate_on)
    template, idx_a, idx_b, lo0, hi0, q_slack = last[2]
    if out is None:
        out = (np.empty((B, layout.nnz)), np.empty((B, layout.n_var)), np.empty((B, layout.n_con)),
               np.empty((B, layout.n_con)))
    vals, q, lo, hi = out
    w = layout.weights
    if last[3] and data.u_prev is not None:
        rate = input_rate_linear(np.asarray(data.u_prev, float), w.du_diag)
    else:
        rate = np.zeros((B, NU))
    offsets = layout.__dict__.get("_kernel_offsets")
    if offsets is None:
        offsets = layout.__dict__.setdefault("_kernel_offsets", linearise_kernel.offsets_of(layout))
    f64 = float
    linearise_kernel.linearise_into(
        vals, q, lo, hi, template, lo0, hi0, q_slack, idx_a, idx_b, offsets, _f(data.x0), _f(x_lin), _f(u_lin),
        _f(data.x_ref), _f(data.u_ref), _f(data.p_min), _f(data.p_max), f64(data.v_limit), _f(data.obstacles),
        np.ascontiguousarray(data.obstacle_used, dtype=np.bool_), _f(data.neighbours),
        np.ascontiguousarray(data.rec_active, dtype=np.bool_), _f(data.theta_tilde), _f(w.q_diag),
        _f(w.qu_diag), rate, f64(h), f64(params.g))
    return vals, q, lo, hi


def _f(a) -> np.ndarray:
    """``a`` as a C-contiguous float64 array (no copy when it already is one): the kernel's argument type."""
    return np.ascontiguousarray(a, dtype=np.float64)

