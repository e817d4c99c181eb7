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

from repro.core import condense
from repro.core.qp import NU
from repro.core.status import QPStatus
from repro.solvers import daqp_kernels as kernels
from repro.solvers import daqp_native

ACTIVE, LOWER = kernels.ACTIVE, kernels.LOWER
#: a bound beyond this is infinite for DAQP
_INF = 1e30
#: multipliers below this fraction of the largest one do not enter the next warm start
_LAM_THRESHOLD = 1e-9
_MAX_SCREEN_ROUNDS = 4
#: violation of a left-out row accepted at the solution: DAQP's own primal tolerance
_PRIMAL_TOL = 1e-6
_FROM_DAQP = {1: QPStatus.SOLVED, 2: QPStatus.SOLVED, -1: QPStatus.INFEASIBLE, -4: QPStatus.MAX_ITER}
#: exit flags meaning "this working set was unusable": solve again without it (cycling, overdetermined start)
_RETRY_COLD = daqp_native.RETRY_COLD


@dataclass
class DenseSolution:
    """A condensed QP's solution: ``z`` (nz,), ``active`` = (bound flags (nz,), row flags (R,)) int32."""

    z: np.ndarray
    active: tuple[np.ndarray, np.ndarray]
    status: QPStatus
    iterations: int
    solve_time_s: float


@dataclass
class DenseBatch:
    """K condensed QPs' solutions: ``z`` (K, nz), active-set flags ``bounds`` (K, nz) and ``flags`` (K, R)
    int32, ``status`` (K QPStatus), ``iterations`` (K,) int64, ``solve_time_s`` each (the batch's share)."""

    z: np.ndarray
    bounds: np.ndarray
    flags: np.ndarray
    status: list
    iterations: np.ndarray
    solve_time_s: float


class DAQPBackend:
    """One UAV's DAQP solver with its settings (stateless between calls: the controller keeps the warm start).

    Parameters
    ----------
    settings : repro.core.scenario.SolverConfig
        ``daqp_iter_limit`` if present; DAQP's own tolerances otherwise.
    native : bool, optional
        Call DAQP's C routine from compiled code (:mod:`repro.solvers.daqp_native`; the same routine, data
        and settings as ``daqp.solve``, bit-identical and without its Python wrapper). Default: where
        :data:`repro.solvers.daqp_native.AVAILABLE` (the installed DAQP's struct layout is the verified
        one); otherwise, or with ``False``, every QP goes through ``daqp.solve``.
    """

    condensed = True

    def __init__(self, settings=None, native: bool | None = None):
        self._kw = {"iter_limit": int(getattr(settings, "daqp_iter_limit", 1000))}
        self.native = daqp_native.AVAILABLE if native is None else bool(native) and daqp_native.AVAILABLE
        self._settings_block = daqp_native.settings_block(self._kw["iter_limit"]) if self.native else None

    def solve(self, *args, **kwargs):  # the sparse interface: this backend only takes condensed QPs
        raise TypeError("DAQPBackend solves condensed QPs (solve_dense); the controller condenses for it")

    def solve_dense(self, H, f, z_lo, z_hi, C, lo, hi, warm_active=None, rows=None, cols=None,
                    finite=None) -> DenseSolution:
        """Solve one condensed QP exactly (:meth:`solve_dense_batch` of one QP).

        ``warm_active`` is a previous :attr:`DenseSolution.active` (or None). ``rows`` (R,) and
        ``cols`` (nz,) bool (from :func:`repro.core.condense.screen`) name the rows and variables to hand
        to DAQP; every other finite row is checked at the solution and added if violated (then
        solved again). That is exact: a solution of a relaxation that satisfies the rows left out
        solves the full QP. Without ``rows`` every row with a finite bound is used. ``finite``
        (R,) bool, if given, marks the rows with a finite bound.
        """
        one = (lambda a: None if a is None else np.asarray(a)[None])  # noqa: E731
        (sol,) = self.solve_dense_batch(one(H), one(f), one(z_lo), one(z_hi), one(C), one(lo), one(hi),
                                        warm=[warm_active], rows=one(rows), cols=one(cols), finite=one(finite))
        return sol

    def solve_dense_batch(self, H, f, z_lo, z_hi, C, lo, hi, warm, rows=None, cols=None,
                          finite=None) -> list[DenseSolution]:
        """Solve K condensed QPs exactly, one DAQP call each (the arrays of :class:`repro.core.condense.CondensedQP`,
        K leading; ``warm`` a list of K previous active sets or None; ``rows`` (K, R), ``cols`` (K, nz),
        ``finite`` (K, R) as in :meth:`solve_dense`): :meth:`solve_dense_arrays` with one
        :class:`DenseSolution` per QP.
        """
        K, nz = f.shape
        has = np.array([a is not None for a in warm], dtype=np.bool_)
        wb = np.zeros((K, nz), dtype=np.int32)
        wr = np.zeros((K, lo.shape[1]), dtype=np.int32)
        for k in np.flatnonzero(has):
            wb[k], wr[k] = warm[k]
        b = self.solve_dense_arrays(H, f, z_lo, z_hi, C, lo, hi, wb, wr, has, rows=rows, cols=cols, finite=finite)
        return [DenseSolution(z=b.z[k], active=(b.bounds[k], b.flags[k]), status=b.status[k],
                              iterations=int(b.iterations[k]), solve_time_s=b.solve_time_s) for k in range(K)]

    def solve_dense_arrays(self, H, f, z_lo, z_hi, C, lo, hi, warm_bounds, warm_rows, have_warm, rows=None,
                           cols=None, finite=None) -> DenseBatch:
        """:meth:`solve_dense_batch` with the warm starts and the results as arrays (the controller's hot path).

        ``warm_bounds`` (K, nz) and ``warm_rows`` (K, R) int32 are previous active-set flags, used where
        ``have_warm`` (K,) bool is set. The reduced problems of all K are gathered by one compiled call,
        and what follows the DAQP calls (solutions, warm-start flags, the check of the rows left out) by
        another, so that the Python per QP is the DAQP call itself. QPs whose solution violates a row
        left out are solved again with it, at most ``_MAX_SCREEN_ROUNDS`` times, then with every finite
        row. ``solve_time_s`` is the batch's wall time shared equally.
        """
        t0 = time.perf_counter()
        K, nz = f.shape
        R = lo.shape[1]
        if finite is None:
            finite = np.isfinite(lo) | np.isfinite(hi)
        keep = finite.copy() if rows is None else np.array(rows, dtype=np.bool_)
        cols = np.ones((K, nz), dtype=np.bool_) if cols is None else np.array(cols, dtype=np.bool_)
        full = np.ones(K, dtype=np.bool_) if rows is None else np.zeros(K, dtype=np.bool_)
        z = np.zeros((K, nz))
        bounds = np.zeros((K, nz), dtype=np.int32)
        flags = np.zeros((K, R), dtype=np.int32)
        exit_flag = np.zeros(K, dtype=np.int64)
        iters = np.zeros(K, dtype=np.int64)
        if self.native:  # the rounds below, in one compiled call
            daqp_native.solve_rounds(H, f, z_lo, z_hi, C, lo, hi, keep, cols, full, finite, warm_bounds, warm_rows,
                                     have_warm, _INF, _PRIMAL_TOL, _LAM_THRESHOLD, _MAX_SCREEN_ROUNDS,
                                     self._settings_block, z, bounds, flags, exit_flag, iters)
            return self._batch(z, bounds, flags, exit_flag, iters, t0)
        todo = np.arange(K, dtype=np.int64)
        for rnd in range(_MAX_SCREEN_ROUNDS + 1):
            if rnd == _MAX_SCREEN_ROUNDS:  # last resort: everything
                keep[todo], cols[todo], full[todo] = finite[todo], True, True
            Hb, Ab, fb, _, bub, blb, senseb, off = kernels.reduced_problems(todo, H, f, z_lo, z_hi, C, lo, hi, keep,
                                                                            cols, warm_bounds, warm_rows, have_warm,
                                                                            _INF)
            xs, lams = [], []
            o = off.tolist()  # (Python ints: numpy scalar arithmetic per slice is measurable at this rate)
            for j, k in enumerate(todo.tolist()):
                (h0, a0, v0, b0), (h1, a1, v1, b1) = o[j], o[j + 1]
                n = v1 - v0
                x, flag, it, lam = self._daqp(Hb[h0:h1].reshape(n, n), fb[v0:v1], Ab[a0:a1].reshape(b1 - b0 - n, n),
                                              bub[b0:b1], blb[b0:b1], senseb[b0:b1], bool(have_warm[k]))
                exit_flag[k] = flag
                iters[k] += it
                xs.append(x)
                lams.append(lam)
            added = kernels.after_solves(todo, _flat(xs), _flat(lams), off, keep, cols, C, lo, hi, finite, exit_flag,
                                         full, _PRIMAL_TOL, _LAM_THRESHOLD, z, bounds, flags)
            todo = todo[added > 0]
            if not todo.size:
                break
        return self._batch(z, bounds, flags, exit_flag, iters, t0)

    def condense_and_solve(self, cl, vals, q, lo, hi, members, u_guess, act_bounds, act_rows, act_have,
                           margin: float):
        """The RTI step's first QP of the consecutive ``members`` (K,), from the sparse QPs to the solutions, in
        one compiled call (:func:`repro.solvers.daqp_native.condense_and_solve`): ``(w (K, n_var), DenseBatch)``,
        the previous active sets ``act_bounds`` (K, nz), ``act_rows`` (K, R), ``act_have`` (K,) (views of the
        controller's, unshifted) replaced by the new ones. None where the native call is unavailable (the
        controller then takes the step by step path, which gives the same numbers). ``solve_time_s`` here
        includes the condensing and the screening.
        """
        if not self.native:
            return None
        t0 = time.perf_counter()
        K = members.size
        ws = condense.workspace(cl, K)
        w = np.empty((K, cl.layout.n_var))
        exit_flag, iters = np.zeros(K, np.int64), np.zeros(K, np.int64)
        z, bounds, flags = daqp_native.condense_and_solve(
            ws["H"], ws["f"], ws["z_lo"], ws["z_hi"], ws["C"], ws["lo"], ws["hi"], ws["a"], ws["G"], ws["keep"],
            ws["cols"], ws["finite"], members, vals, q, lo, hi, cl.kernel_args, u_guess, act_bounds, act_rows,
            act_have, cl.shift_vars, cl.shift_rows, float(margin), cl.row_stage, cl.row_slack, NU * cl.layout.N,
            cl.layout.n_x, cl.layout.s0, _INF, _PRIMAL_TOL, _LAM_THRESHOLD, _MAX_SCREEN_ROUNDS,
            self._settings_block, w, exit_flag, iters)
        return w, self._batch(z, bounds, flags, exit_flag, iters, t0)

    @staticmethod
    def _batch(z, bounds, flags, exit_flag, iters, t0) -> DenseBatch:
        """The batch's result from its arrays (``t0`` the perf_counter at its start)."""
        status = [_FROM_DAQP.get(e, QPStatus.FAILED) for e in exit_flag.tolist()]
        return DenseBatch(z=z, bounds=bounds, flags=flags, status=status, iterations=iters,
                          solve_time_s=(time.perf_counter() - t0) / z.shape[0])

    def _daqp(self, Hr, fr, A, bu, bl, sense, warm: bool):
        """One DAQP call (again cold if the warm working set was unusable): ``(x, exit flag, iterations, λ)``."""
        x, _, flag, info = daqp.solve(Hr, fr, A, bu, bl, sense, **self._kw)
        iters = int(info["iterations"])
        if flag in _RETRY_COLD and warm:
            x, _, flag, info = daqp.solve(Hr, fr, A, bu, bl, np.zeros(bu.size, dtype=np.int32), **self._kw)
            iters += int(info["iterations"])
        return x, int(flag), iters, info["lam"]


def _flat(parts: list) -> np.ndarray:
    """The float arrays ``parts`` end to end (an empty list gives an empty array)."""
    if len(parts) == 1:  # (one QP: its own array, no concatenation)
        return np.asarray(parts[0], dtype=np.float64)
    return np.concatenate(parts).astype(np.float64, copy=False) if parts else np.zeros(0)


def make_backend(P=None, A=None, settings=None) -> DAQPBackend:
    """Factory passed into :mod:`repro.core.rti` (same signature as the OSQP one; P and A are not needed)."""
    return DAQPBackend(settings)
