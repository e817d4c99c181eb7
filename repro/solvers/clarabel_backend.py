"""Interior-point fallback (Clarabel) for the few QPs that ADMM converges on too slowly.

Near cylinders, with inputs saturated, OSQP can need 10^4-10^5 ADMM iterations (100 ms and more)
on our 180-variable QPs; Clarabel solves the same QPs in 13-17 interior-point iterations (about
2.5 ms, set-up included; measured on the hardest QPs of the hexagon run). The OSQP backend calls
:func:`solve_qp` only when OSQP has not converged within ``solver.max_iter``.
"""

from __future__ import annotations

import time

import clarabel
import numpy as np
import scipy.sparse as sp

from repro.core.status import QPStatus

_FROM_CLARABEL = {"Solved": QPStatus.SOLVED, "AlmostSolved": QPStatus.INACCURATE,
                  "PrimalInfeasible": QPStatus.INFEASIBLE, "MaxIterations": QPStatus.MAX_ITER}


#: bounds at or beyond this are infinite: Clarabel's presolve drops such rows
_INF_BOUND = 1e30


def _structure(A: sp.csc_matrix, eq: np.ndarray):
    """Stacked matrix pattern ``[A_eq; A_ineq; -A_ineq]`` of ``A``'s pattern, and where its entries come from."""
    ids = sp.csc_matrix((np.arange(1, A.nnz + 1, dtype=float), A.indices, A.indptr), shape=A.shape).tocsr()
    stack = sp.vstack([ids[eq], ids[~eq], -ids[~eq]]).tocsc()
    stack.sort_indices()
    source = np.abs(stack.data).astype(np.int64) - 1
    sign = np.sign(stack.data)
    cones = [clarabel.ZeroConeT(int(eq.sum())), clarabel.NonnegativeConeT(2 * int((~eq).sum()))]
    return stack.indices, stack.indptr, stack.shape, source, sign, cones


def solve_qp(P_triu: sp.csc_matrix, q, A: sp.csc_matrix, lo, hi, tol: float = 1e-8, cache: dict | None = None):
    """Solve min ½xᵀPx + qᵀx s.t. lo <= Ax <= hi. Returns (x, y, status, iterations, seconds).

    Equality rows go to a zero cone and every other row to two non-negative-cone rows; infinite
    bounds are left to Clarabel's presolve, which drops those rows. The stacked pattern depends only
    on ``A``'s pattern and which rows are equalities, so with a ``cache`` dict it is built once and
    later calls only gather the values (the per-UAV backend keeps one). ``y`` is the multiplier of
    ``lo <= Ax <= hi`` in OSQP's convention (Px + q + Aᵀy = 0; y > 0 at an active upper bound), so
    it can warm-start OSQP.
    """
    t0 = time.perf_counter()
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    eq = np.isfinite(lo) & np.isfinite(hi) & (lo == hi)
    key = (A.shape, A.nnz, eq.tobytes())
    cache = {} if cache is None else cache
    if key not in cache:
        cache.clear()  # one pattern per backend: keep the newest only
        cache[key] = _structure(A, eq)
    indices, indptr, shape, source, sign, cones = cache[key]
    M = sp.csc_matrix((sign * np.asarray(A.data, float)[source], indices, indptr), shape=shape)
    b = np.concatenate([hi[eq], np.minimum(hi[~eq], _INF_BOUND), np.minimum(-lo[~eq], _INF_BOUND)])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
    sol = clarabel.DefaultSolver(P_triu, np.asarray(q, float), M, b, cones, settings).solve()
    status = _FROM_CLARABEL.get(str(sol.status), QPStatus.FAILED)
    z = np.array(sol.z)
    n_eq, n_in = int(eq.sum()), int((~eq).sum())
    y = np.zeros(A.shape[0])
    y[eq] = z[:n_eq]
    y[~eq] = z[n_eq : n_eq + n_in] - z[n_eq + n_in :]
    return np.array(sol.x), y, status, int(sol.iterations), time.perf_counter() - t0
