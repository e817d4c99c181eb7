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

from repro.solvers.status import QPStatus

_FROM_CLARABEL = {"Solved": QPStatus.SOLVED, "AlmostSolved": QPStatus.INACCURATE,
                  "PrimalInfeasible": QPStatus.INFEASIBLE, "MaxIterations": QPStatus.MAX_ITER}


def solve_qp(P_triu: sp.csc_matrix, q, A: sp.csc_matrix, lo, hi, tol: float = 1e-8):
    """Solve min ½xᵀPx + qᵀx s.t. lo <= Ax <= hi. Returns (x, y, status, iterations, seconds).

    Equality rows go to a zero cone, finite one-sided bounds to the non-negative cone; rows with
    both bounds infinite are dropped. ``y`` is the multiplier of ``lo <= Ax <= hi`` in OSQP's
    convention (Px + q + Aᵀy = 0; y > 0 at an active upper bound), so it can warm-start OSQP.
    """
    t0 = time.perf_counter()
    eq = np.isfinite(lo) & np.isfinite(hi) & (lo == hi)
    up = np.isfinite(hi) & ~eq
    dn = np.isfinite(lo) & ~eq
    A = A.tocsr()
    M = sp.vstack([A[eq], A[up], -A[dn]]).tocsc()
    b = np.concatenate([hi[eq], hi[up], -lo[dn]])
    cones = [clarabel.ZeroConeT(int(eq.sum())), clarabel.NonnegativeConeT(int(up.sum() + dn.sum()))]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
    sol = clarabel.DefaultSolver(P_triu, np.asarray(q, float), M, b, cones, settings).solve()
    status = _FROM_CLARABEL.get(str(sol.status), QPStatus.FAILED)
    z = np.array(sol.z)
    n_eq, n_up = int(eq.sum()), int(up.sum())
    y = np.zeros(A.shape[0])
    y[eq] = z[:n_eq]
    y[up] += z[n_eq : n_eq + n_up]
    y[dn] -= z[n_eq + n_up :]
    return np.array(sol.x), y, status, int(sol.iterations), time.perf_counter() - t0
