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

The arithmetic is compiled (:mod:`repro.core.condense_kernel`); no solver, no I/O. Shapes: B batch,
N horizon, R constraint rows per UAV, nz = 8 N decision variables.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from repro.core import condense_kernel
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
        self.row_stage = np.ascontiguousarray(stage[self.rows], dtype=np.int64)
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
        self.row_slack = np.full(R, -1, dtype=np.int64)  # the one slack variable of each row
        self.row_slack[self.s_rows] = self.s_cols
        if (self.row_slack < 0).any():
            raise RuntimeError("CondensedLayout: a constraint row without its slack")  # programming error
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
        # the layout arguments of repro.core.condense_kernel.condense_into, in its order
        rb = layout.row_blocks
        i64 = np.int64
        self.kernel_args = (
            _AD_ROWS.astype(i64), _AD_COLS.astype(i64), self.dyn_A.start, _BD_ROWS.astype(i64),
            _BD_COLS.astype(i64), self.dyn_B.start,
            np.array([rb["init"].start, rb["dyn"].start, rb["inputs"].start, rb["slack"].start, layout.n_x,
                      layout.s0], dtype=i64),
            np.ascontiguousarray(self.px), np.ascontiguousarray(self.pu), np.ascontiguousarray(self.ps),
            np.zeros((NU * N, NU * N)) if self.pu_extra is None else np.ascontiguousarray(self.pu_extra),
            self.rows.astype(i64), self.row_stage.astype(i64), self.x_entries.astype(i64), self.x_target.astype(i64),
            self.s_entries.astype(i64), self.s_rows.astype(i64), self.s_cols.astype(i64))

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
    a (B, N+1, 9) and G (B, N+1, 9, 4N): the states ``x = a + G u``. A row with no finite bound
    constrains nothing, and its input coefficients in C are 0.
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


def workspace(cl: CondensedLayout, K: int) -> dict:
    """The output arrays of a condensing of K QPs, reused from call to call (one set per K).

    Why: these arrays are 0.1-0.5 MB each for a batch, above glibc's mmap threshold, so fresh ones
    cost page faults on every call (measured: they tripled the time of a numpy condensing).
    """
    ws = cl.__dict__.setdefault("_ws", {})
    if K not in ws:
        N, nz, R = cl.layout.N, cl.nz, cl.n_rows
        ws[K] = {"H": np.empty((K, nz, nz)), "f": np.empty((K, nz)), "z_lo": np.empty((K, nz)),
                 "z_hi": np.empty((K, nz)), "C": np.empty((K, R, nz)), "lo": np.empty((K, R)),
                 "hi": np.empty((K, R)), "a": np.empty((K, N + 1, NX)), "G": np.empty((K, N + 1, NX, NU * N)),
                 "keep": np.empty((K, R), dtype=np.bool_), "finite": np.empty((K, R), dtype=np.bool_),
                 "cols": np.empty((K, nz), dtype=np.bool_)}
    return ws[K]


def condense(cl: CondensedLayout, vals: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray,
             members: np.ndarray | None = None) -> CondensedQP:
    """Condense a batch of sparse QPs given by :func:`repro.core.qp.linearise_coo` (values in COO order).

    ``vals`` (B, nnz), ``q`` (B, n_var), ``lo``/``hi`` (B, n_con); ``members`` (K,) the batch rows to
    condense (all B if None). Returns :class:`CondensedQP` of K QPs, whose arrays are the layout's
    workspace: valid until the next call with the same K. The equations and the loops that
    exploit their structure are in :func:`repro.core.condense_kernel.condense_into` (compiled).
    """
    members = np.arange(vals.shape[0], dtype=np.int64) if members is None else np.asarray(members, np.int64)
    ws = workspace(cl, members.size)
    condense_kernel.condense_into(ws["H"], ws["f"], ws["z_lo"], ws["z_hi"], ws["C"], ws["lo"], ws["hi"], ws["a"],
                                  ws["G"], members, vals, q, lo, hi, *cl.kernel_args)
    return CondensedQP(H=ws["H"], f=ws["f"], z_lo=ws["z_lo"], z_hi=ws["z_hi"], C=ws["C"], lo=ws["lo"], hi=ws["hi"],
                       a=ws["a"], G=ws["G"])


def screen(cl: CondensedLayout, qp: CondensedQP, z_guess: np.ndarray, margin: float,
           active_rows: np.ndarray | None = None, have_active: np.ndarray | None = None):
    """Rows worth handing to an active-set solver, and the variables they involve, for a batch.

    A row is kept if it has a finite bound within ``margin`` of its value at ``z_guess`` (K, nz)
    (the linearisation point), or is flagged in ``active_rows`` (K, R) (the previous active set;
    only for the members where ``have_active`` (K,) is set, all if it is None). Inputs are always
    kept; a slack only if a kept row involves it (otherwise it is 0 at the optimum). Returns
    ``rows`` (K, R) and ``cols`` (K, nz) bool, workspace arrays valid until the next call (the rows
    with a finite bound are :func:`finite_rows`). Leaving
    rows out is a relaxation: the solver must check them at its solution
    (:meth:`repro.solvers.daqp_backend.DAQPBackend.solve_dense`).
    """
    K = qp.f.shape[0]
    ws = workspace(cl, K)
    if active_rows is None:
        active_rows, have_active = np.zeros((K, cl.n_rows), np.int32), np.zeros(K, np.bool_)
    elif have_active is None:
        have_active = np.ones(K, np.bool_)
    condense_kernel.screen_into(ws["keep"], ws["cols"], ws["finite"], qp.C, qp.lo, qp.hi,
                                np.ascontiguousarray(z_guess, float), float(margin),
                                np.ascontiguousarray(active_rows, np.int32),
                                np.ascontiguousarray(have_active, np.bool_), cl.row_stage, cl.row_slack,
                                NU * cl.layout.N)
    return ws["keep"], ws["cols"]


def finite_rows(cl: CondensedLayout, K: int) -> np.ndarray:
    """(K, R) bool: the rows with a finite bound, as found by the last :func:`screen` of K QPs."""
    return workspace(cl, K)["finite"]


def expand(cl: CondensedLayout, qp: CondensedQP, z: np.ndarray) -> np.ndarray:
    """Decision vectors (K, n_var) of the sparse QP from condensed solutions ``z`` (K, nz) (a fresh array)."""
    w = np.empty((z.shape[0], cl.layout.n_var))
    condense_kernel.expand_into(w, qp.a, qp.G, np.ascontiguousarray(z, float), cl.layout.n_x, cl.layout.s0)
    return w
