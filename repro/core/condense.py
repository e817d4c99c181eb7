"""Condensing: eliminate the states of the sparse QP of :mod:`repro.core.qp`, leaving a dense QP in the inputs.

With x_0 fixed and the linearised Euler dynamics ``x_{l+1} = A_l x_l + B_l u_l + c_l`` (the
``dyn`` rows of :class:`repro.core.qp.QPLayout`), every state is affine in the inputs::

    x_l = a_l + sum_{k<l} G_{l,k} u_k,   a_0 = x_0, a_{l+1} = A_l a_l + c_l,
    G_{l+1,k} = A_l G_{l,k} (k < l),  G_{l+1,l} = B_l,

so ``G`` is block lower triangular and is built stage by stage by batched products (B UAVs at
once, only the k < l blocks), never by a generic solve. Substituting into the QP gives, in
``z = [u (4N) | s (4N)]`` (the same slack variables and exact-penalty cost as the sparse QP)::

    min ½ zᵀ H z + fᵀ z   s.t.  u_min <= u <= u_max,  s >= 0,  lo' <= C z <= hi'
    H_uu = Gᵀ P_x G + P_u,  f_u = Gᵀ (P_x a + q_x) + q_u,   H_ss = P_s, f_s = q_s

where every constraint row r of the sparse QP (area, speed, obstacle, reciprocal) involves the
states of one stage ``l_r`` only: ``C_r = [c_rᵀ G_{l_r} | slack coefficient]`` and
``lo' = lo - c_rᵀ a_{l_r}``. The row coefficients are read from the sparse QP's own values
(COO order of the layout), so both paths linearise through the same code and solve the same QP.

Pure numpy: no solver, no I/O. Shapes: B batch, N horizon, R constraint rows per UAV,
nz = 8 N decision variables.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from repro.core.qp import _AD_COLS, _AD_ROWS, _BD_COLS, _BD_ROWS, NS, NU, NX, QPLayout

#: the constraint row blocks that are kept as rows of the condensed QP (in the layout's order)
ROW_BLOCKS = ("area", "speed", "obstacle", "reciprocal")
#: COO value blocks of those rows: (block holding state coefficients, block holding the slack coefficient)
_ENTRY_BLOCKS = (("area_p", "area_s"), ("speed_v", "speed_s"), ("obs_p", "obs_s"), ("rec_p", "rec_s"))


class CondensedLayout:
    """Index maps from a :class:`repro.core.qp.QPLayout` to its condensed QP (built once per layout).

    Attributes
    ----------
    rows : (R,) int   rows of the sparse QP kept as condensed rows (the ROW_BLOCKS), grouped by stage
    row_stage : (R,) int   the stage l_r (1..N) whose states row r involves (non-decreasing)
    nz : int   number of condensed variables, 8 N
    """

    def __init__(self, layout: QPLayout):
        self.layout = layout
        N = layout.N
        self.nz = (NU + NS) * N
        rb = layout.row_blocks
        rows = np.concatenate([np.arange(rb[b].start, rb[b].stop) for b in ROW_BLOCKS])
        r_all, c_all = self._coo(layout)
        # the stage of each row (all its state entries are at one stage), then the rows grouped by
        # stage: the condensed rows of stage l are then one (rows per stage x 9) block times G_l
        stage = np.full(layout.n_con, -1)
        for xb, _ in _ENTRY_BLOCKS:
            if xb in layout.blocks:
                e = np.arange(layout.blocks[xb].start, layout.blocks[xb].stop)
                stage[r_all[e]] = c_all[e] // NX
        if (stage[rows] < 1).any():
            raise RuntimeError("CondensedLayout: a constraint row without state entries")  # programming error
        self.rows = rows[np.argsort(stage[rows], kind="stable")]
        self.row_stage = stage[self.rows]
        R = self.rows.size
        counts = np.bincount(self.row_stage, minlength=N + 1)
        if np.any(counts[1:] != counts[1]):
            raise RuntimeError("CondensedLayout: constraint rows are not one set per stage 1..N")  # programming error
        self.rows_per_stage = int(counts[1])
        pos = np.full(layout.n_con, -1)
        pos[self.rows] = np.arange(R)
        x_ent, x_dst, s_ent, s_row, s_col = [], [], [], [], []
        for xb, sb in _ENTRY_BLOCKS:
            if xb not in layout.blocks:
                continue
            e = np.arange(layout.blocks[xb].start, layout.blocks[xb].stop)
            x_ent.append(e)
            x_dst.append(pos[r_all[e]] * NX + c_all[e] % NX)
            e = np.arange(layout.blocks[sb].start, layout.blocks[sb].stop)
            s_ent.append(e)
            s_row.append(pos[r_all[e]])
            s_col.append(NU * N + (c_all[e] - layout.s0))
        self.x_entries = np.concatenate(x_ent)  # COO entries of state coefficients ...
        self.x_target = np.concatenate(x_dst)  # ... and where they go in the (R, 9) coefficient array
        self.s_entries = np.concatenate(s_ent)
        self.s_rows = np.concatenate(s_row)
        self.s_cols = np.concatenate(s_col)
        self.n_rows = R
        # which slack variable each row involves (one per row): (R, nz) incidence for the row screening
        self.slack_of_row = np.zeros((R, self.nz), dtype=bool)
        self.slack_of_row[self.s_rows, self.s_cols] = True
        # the state coefficients of a row are all at one stage: its row of G is gathered per stage
        self.dyn_A = layout.blocks["dyn_A"]
        self.dyn_B = layout.blocks["dyn_B"]
        # Hessian diagonal split into states / inputs / slacks
        self.px = layout.pdiag[: layout.n_x].reshape(N + 1, NX)
        self.pu = layout.pdiag[layout.n_x : layout.s0]
        self.ps = layout.pdiag[layout.s0 :]
        # off-diagonal input Hessian (the input-rate term of qp.input_rate_hessian), None when the cost has none
        p_uu = layout.P[layout.u0 : layout.s0, layout.u0 : layout.s0].toarray() - np.diag(self.pu)
        self.pu_extra = p_uu if np.any(p_uu) else None
        # stage shift of the warm-start active set: rows and slack/input bounds of stage l+1 -> stage l
        self.shift_rows = _stage_shift(self.row_stage, N)
        self.shift_vars = np.concatenate([_stage_shift(np.repeat(np.arange(N), NU), N - 1),
                                          NU * N + _stage_shift(np.repeat(np.arange(N), NS), N - 1)])

    @staticmethod
    def _coo(layout: QPLayout):
        """Row and column of every COO entry (inverse of the layout's CSC permutation)."""
        A = layout.pattern(layout.csc_perm + 1.0)  # CSC position i holds COO entry csc_perm[i]
        coo = A.tocoo()
        order = coo.data.astype(np.int64) - 1
        r = np.empty(layout.nnz, dtype=np.int64)
        c = np.empty(layout.nnz, dtype=np.int64)
        r[order], c[order] = coo.row, coo.col
        return r, c


def _stage_shift(stage: np.ndarray, last: int) -> np.ndarray:
    """For each item at ``stage``, the index of the same item one stage later (itself at the last stage).

    Items of one stage are consecutive blocks of equal size within each family, so the item one
    stage later is ``index + (items per stage)`` of its family; found here by matching positions.
    """
    idx = np.arange(stage.size)
    out = idx.copy()
    for l in range(last):
        here, nxt = idx[stage == l], idx[stage == l + 1]
        if here.size == nxt.size:
            out[here] = nxt
    return out


@dataclass
class CondensedQP:
    """A batch of dense QPs ``min ½zᵀHz + fᵀz, z_lo <= z <= z_hi, lo <= C z <= hi`` and the state map.

    Shapes: H (B, nz, nz), f (B, nz), z_lo/z_hi (B, nz), C (B, R, nz), lo/hi (B, R),
    a (B, N+1, 9) and G (B, N+1, 9, 4N): the states ``x = a + G u``.
    """

    H: np.ndarray
    f: np.ndarray
    z_lo: np.ndarray
    z_hi: np.ndarray
    C: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    a: np.ndarray
    G: np.ndarray

    def states(self, u: np.ndarray) -> np.ndarray:
        """(B, N+1, 9) states of inputs ``u`` (B, 4N) by the condensed dynamics."""
        return self.a + np.einsum("blkm,bm->blk", self.G, u)


#: rows of the augmented state [x; 1]: the affine term c_l rides in the propagation matrix
NA = NX + 1


def _workspace(cl: CondensedLayout, B: int) -> dict:
    """Arrays of a batch of B reused from call to call, their structural zeros and ones written once.

    Why: these arrays are 0.1-0.5 MB each, above glibc's mmap threshold, so fresh ones cost page
    faults on every call; measured, that tripled the time of :func:`condense` (1.5 ms against 0.5
    ms for B = 7, CPU time).
    """
    ws = cl.__dict__.setdefault("_ws", {})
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


def condense(cl: CondensedLayout, vals: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> CondensedQP:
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


def screen(cl: CondensedLayout, qp: CondensedQP, z_guess: np.ndarray, margin: float,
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


def expand(cl: CondensedLayout, qp: CondensedQP, z: np.ndarray) -> np.ndarray:
    """Decision vectors (B, n_var) of the sparse QP from condensed solutions ``z`` (B, nz)."""
    nu = NU * cl.layout.N
    x = qp.states(z[:, :nu])
    return cl.layout.join(x, z[:, :nu].reshape(-1, cl.layout.N, NU), z[:, nu:].reshape(-1, cl.layout.N, NS))
