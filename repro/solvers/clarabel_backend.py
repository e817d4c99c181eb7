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


#: the tolerance of the exact backend (Clarabel's gap and feasibility tolerances): far below OSQP's 1e-6
EXACT_TOL = 1e-10


class ExactBackend:
    """Every QP solved by Clarabel (interior point) to :data:`EXACT_TOL`: the "exact RTI" reference of ``make bench``.

    The same RTI (one QP per step, same linearisation and shift), with each QP solved by a solver independent of
    OSQP and DAQP to 1e-10 instead of 1e-6: the closed-loop cost it gives is the one the RTI's iterates would
    reach with exact QP solves, so the production backends' costs are compared with it, not with a stored number.
    """

    def __init__(self, P: sp.csc_matrix, A: sp.csc_matrix, settings=None, tol: float = EXACT_TOL):
        self._P = sp.triu(P, format="csc")
        self._indices, self._indptr, self._shape = A.indices.copy(), A.indptr.copy(), A.shape
        self._tol = tol
        self._cache: dict = {}

    def solve(self, q, lo, hi, Ax, warm_x=None, warm_y=None):
        from repro.core.status import QPSolution

        A = sp.csc_matrix((np.asarray(Ax, float), self._indices, self._indptr), shape=self._shape)
        x, y, status, iterations, seconds = solve_qp(self._P, q, A, lo, hi, tol=self._tol, cache=self._cache)
        return QPSolution(x=x, y=y, status=status, iterations=iterations, solve_time_s=seconds)


def make_exact_backend(P, A, settings) -> ExactBackend:
    """Backend factory of :class:`ExactBackend` for :class:`repro.core.rti.RTIController`."""
    return ExactBackend(P, A, settings)
