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
from repro.solvers import daqp_kernels as kernels

ACTIVE, LOWER = kernels.ACTIVE, kernels.LOWER
_NO_FLAGS = np.zeros(0, dtype=np.int32)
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


class DAQPBackend:
    """One UAV's DAQP solver with its settings (stateless between calls: the controller keeps the warm start).

    Parameters
    ----------
    settings : repro.io.config.SolverConfig
        ``daqp_iter_limit`` if present; DAQP's own tolerances otherwise.
    """

    condensed = True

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
        full = rows is None
        keep = finite.copy() if full else np.array(rows, dtype=np.bool_)
        cols = np.ones(H.shape[0], dtype=np.bool_) if cols is None else np.array(cols, dtype=np.bool_)
        iters = 0
        for k in range(_MAX_SCREEN_ROUNDS + 1):
            if k == _MAX_SCREEN_ROUNDS:  # last resort: everything
                full, keep, cols = True, finite.copy(), np.ones(H.shape[0], dtype=np.bool_)
            x, flag, it, lam, ci = self._solve_rows(H, f, z_lo, z_hi, C, lo, hi, keep, cols, warm_active)
            iters += it
            check = flag in (1, 2) and not full
            # the flags are those of the rows and variables of this solve (taken before rows are added)
            z, added, *active = kernels.after_solve(x, lam, ci, keep, cols, C, lo, hi, finite, _PRIMAL_TOL,
                                                    _LAM_THRESHOLD, check)
            if not added:
                break
        status = _FROM_DAQP.get(int(flag), QPStatus.FAILED)
        return DenseSolution(z=z, active=tuple(active), status=status, iterations=iters,
                             solve_time_s=time.perf_counter() - t0)

    def _solve_rows(self, H, f, z_lo, z_hi, C, lo, hi, keep, cols, warm_active):
        """DAQP on the rows ``keep`` and the variables ``cols`` (the others are 0):
        ``(x, flag, iterations, λ, ci)``, x and λ on the variables ``ci`` and the kept rows."""
        warm = warm_active is not None
        wb, wr = warm_active if warm else (_NO_FLAGS, _NO_FLAGS)
        Hr, fr, A, bu, bl, sense, ci, _ = kernels.reduced_problem(H, f, z_lo, z_hi, C, lo, hi, keep, cols, wb, wr,
                                                                  warm, _INF)
        x, _, flag, info = daqp.solve(Hr, fr, A, bu, bl, sense, **self._kw)
        iters = int(info["iterations"])
        if flag in _RETRY_COLD and warm:
            x, _, flag, info = daqp.solve(Hr, fr, A, bu, bl, np.zeros(bu.size, dtype=np.int32), **self._kw)
            iters += int(info["iterations"])
        return np.asarray(x, dtype=np.float64), int(flag), iters, np.asarray(info["lam"], dtype=np.float64), ci


def make_backend(P=None, A=None, settings=None) -> DAQPBackend:
    """Factory passed into :mod:`repro.core.rti` (same signature as the OSQP one; P and A are not needed)."""
    return DAQPBackend(settings)
