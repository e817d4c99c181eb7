"""DAQP backend: the only module that imports ``daqp`` (a dual active-set solver for small dense QPs).

It solves the input-condensed QP of :mod:`repro.core.condense`::

    min ½ zᵀ H z + fᵀ z   s.t.  z_lo <= z <= z_hi  (inputs, slacks >= 0),   lo <= C z <= hi

exactly (an active-set solver stops at a vertex of the active set, to its primal/dual tolerances
of 1e-6 by default, far inside OSQP's 1e-5 relative ones). The slacks stay decision variables
with their exact-penalty cost, so the soft constraints are the sparse QP's. Rows whose two
bounds are infinite (unused obstacle / neighbour slots, stage 1 positions) are dropped before the
call. A warm start marks the previous step's active constraints (flags ``ACTIVE | LOWER`` per
DAQP's ``sense``); if DAQP rejects that working set it is solved again cold.

``DAQPBackend`` is used in two ways: as the backend of ``solver.backend = "daqp"`` (the controller
sees ``condensed = True``), and as OSQP's ``dense_fallback`` for the rare QPs ADMM does not finish.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import daqp
import numpy as np

from repro.core.status import QPStatus

#: DAQP's ``sense`` flags (DAQP documentation, "parameters")
ACTIVE, LOWER = 1, 2
#: a bound beyond this is infinite for DAQP
_INF = 1e30
#: multipliers below this fraction of the largest one do not enter the next warm start
_LAM_THRESHOLD = 1e-9
_MAX_SCREEN_ROUNDS = 4
#: violation of a left-out row accepted at the solution: DAQP's own primal tolerance
_PRIMAL_TOL = 1e-6
_FROM_DAQP = {1: QPStatus.SOLVED, 2: QPStatus.SOLVED, -1: QPStatus.INFEASIBLE, -4: QPStatus.MAX_ITER}
#: exit flags meaning "this working set was unusable": solve again without it (cycling, overdetermined start)
_RETRY_COLD = (-2, -6)


@dataclass
class DenseSolution:
    """A condensed QP's solution: ``z`` (nz,), ``active`` = (bound flags (nz,), row flags (R,)) int32."""

    z: np.ndarray
    active: tuple[np.ndarray, np.ndarray]
    status: QPStatus
    iterations: int
    solve_time_s: float


_THREADPOOLS = None


def one_blas_thread():
    """Context limiting BLAS to one thread: the condensed path's products are small (40 x 100 x 40
    for N = 10), and a threaded OpenBLAS spends more time waking threads than multiplying (measured
    on 2 cores: a 160 x 440 Gram product 3.3 ms CPU with 2 threads, 0.42 ms with 1). Entering it costs
    ~11 µs (threadpoolctl finds the libraries once)."""
    global _THREADPOOLS
    if _THREADPOOLS is None:
        from threadpoolctl import ThreadpoolController

        _THREADPOOLS = ThreadpoolController()
    return _THREADPOOLS.limit(limits=1, user_api="blas")


class DAQPBackend:
    """One UAV's DAQP solver with its settings (stateless between calls: the controller keeps the warm start).

    Parameters
    ----------
    settings : repro.io.config.SolverConfig
        ``daqp_iter_limit`` if present; DAQP's own tolerances otherwise.
    """

    condensed = True
    #: context the controller condenses and solves in (see :func:`one_blas_thread`)
    dense_context = staticmethod(one_blas_thread)

    def __init__(self, settings=None):
        self._kw = {"iter_limit": int(getattr(settings, "daqp_iter_limit", 1000))}

    def solve(self, *args, **kwargs):  # the sparse interface: this backend only takes condensed QPs
        raise TypeError("DAQPBackend solves condensed QPs (solve_dense); the controller condenses for it")

    def solve_dense(self, H, f, z_lo, z_hi, C, lo, hi, warm_active=None, rows=None, cols=None,
                    finite=None) -> DenseSolution:
        """Solve one condensed QP exactly.

        ``warm_active`` is a previous :attr:`DenseSolution.active` (or None). ``rows`` (R,) and
        ``cols`` (nz,) bool (from :func:`repro.core.condense.screen`) name the rows and variables to hand
        to DAQP; every other finite row is checked at the solution and added if violated (then
        solved again). That is exact: a solution of a relaxation that satisfies the rows left out
        solves the full QP. Without ``rows`` every row with a finite bound is used. ``finite``
        (R,) bool, if given, marks the rows with a finite bound (the controller has them for the
        whole batch at once).
        """
        t0 = time.perf_counter()
        if finite is None:
            finite = np.isfinite(lo) | np.isfinite(hi)
        keep = finite if rows is None else rows
        if cols is None:
            cols = np.ones(H.shape[0], dtype=bool)
        iters = 0
        for k in range(_MAX_SCREEN_ROUNDS + 1):
            if k == _MAX_SCREEN_ROUNDS:
                keep, cols = finite, np.ones(H.shape[0], dtype=bool)  # last resort: everything
            z, flag, it, lam, n = self._solve_rows(H, f, z_lo, z_hi, C, lo, hi, keep, cols, warm_active)
            iters += it
            if flag not in (1, 2) or keep is finite:
                break
            r = C @ z
            bad = finite & ~keep & ((r > hi + _PRIMAL_TOL) | (r < lo - _PRIMAL_TOL))
            if not bad.any():
                break
            keep = keep | bad
            cols = cols | np.any(C[bad] != 0.0, axis=0)
        status = _FROM_DAQP.get(int(flag), QPStatus.FAILED)
        return DenseSolution(z=z, active=self._flags(lam, cols, keep, n), status=status, iterations=iters,
                             solve_time_s=time.perf_counter() - t0)

    def _solve_rows(self, H, f, z_lo, z_hi, C, lo, hi, keep, cols, warm_active):
        """DAQP on the rows ``keep`` and the variables ``cols`` (the others are 0)."""
        # integer takes: 4-5x faster than np.ix_ on boolean masks for these 40-100 x 80 matrices
        ci, ki = np.flatnonzero(cols), np.flatnonzero(keep)
        A = C.take(ki, axis=0).take(ci, axis=1)
        Hr = H.take(ci, axis=0).take(ci, axis=1)
        bu = np.concatenate([z_hi.take(ci), hi.take(ki)])
        bl = np.concatenate([z_lo.take(ci), lo.take(ki)])
        np.minimum(bu, _INF, out=bu)
        np.maximum(bl, -_INF, out=bl)
        fr = f.take(ci)
        if warm_active is None:
            sense = np.zeros(bu.size, dtype=np.int32)
        else:
            sense = np.concatenate([warm_active[0].take(ci), warm_active[1].take(ki)])
        x, _, flag, info = daqp.solve(Hr, fr, A, bu, bl, sense, **self._kw)
        iters = int(info["iterations"])
        if flag in _RETRY_COLD and warm_active is not None:
            x, _, flag, info = daqp.solve(Hr, fr, A, bu, bl, np.zeros(bu.size, dtype=np.int32), **self._kw)
            iters += int(info["iterations"])
        z = np.zeros(H.shape[0])
        z[ci] = x
        return z, int(flag), iters, info["lam"], ci.size

    @staticmethod
    def _flags(lam, cols, keep, n):
        """Active-set flags (bounds (nz,), rows (R,)) from DAQP's multipliers (the first ``n`` on the
        variables ``cols``, the rest on the rows ``keep``), thresholded."""
        # a multiplier that is zero to rounding marks no active constraint for the next start
        lam = np.asarray(lam)
        mag = np.abs(lam)
        on = mag > _LAM_THRESHOLD * max(1.0, float(mag.max(initial=0.0)))
        flags = on.astype(np.int32) * (ACTIVE + LOWER * (lam < 0.0))
        bounds = np.full(cols.size, ACTIVE | LOWER, dtype=np.int32)  # a slack left out sits at its bound s = 0
        bounds[cols] = flags[:n]
        rows = np.zeros(keep.size, dtype=np.int32)
        rows[keep] = flags[n:]
        return bounds, rows


def make_backend(P=None, A=None, settings=None) -> DAQPBackend:
    """Factory passed into :mod:`repro.core.rti` (same signature as the OSQP one; P and A are not needed)."""
    return DAQPBackend(settings)
