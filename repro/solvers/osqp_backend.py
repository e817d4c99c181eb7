"""OSQP backend: the only module that imports ``osqp``.

One :class:`OSQPBackend` per UAV: set up once with the fixed pattern, then updated in place
(``q``, ``l``, ``u``, ``Ax``) and warm-started every control step. A QP that OSQP does not solve
within ``max_iter`` goes to the fallback: with ``solver.fallback = "daqp"`` the controller hands
the member's condensed QP to :attr:`OSQPBackend.dense_fallback` (an active-set solve, exact), with
``"clarabel"`` the sparse QP is solved here by interior point.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp

from repro.core.status import QPSolution, QPStatus
from repro.errors import ConfigError

_FROM_OSQP = {
    "OSQP_SOLVED": QPStatus.SOLVED,
    "OSQP_SOLVED_INACCURATE": QPStatus.INACCURATE,
    "OSQP_MAX_ITER_REACHED": QPStatus.MAX_ITER,
    "OSQP_PRIMAL_INFEASIBLE": QPStatus.INFEASIBLE,
    "OSQP_PRIMAL_INFEASIBLE_INACCURATE": QPStatus.INFEASIBLE,
}
_SETTINGS = ("eps_abs", "eps_rel", "max_iter", "polishing", "warm_starting", "check_termination",
             "adaptive_rho_interval", "scaling", "rho", "sigma", "check_dualgap")
_BOOL_SETTINGS = ("polishing", "warm_starting", "check_dualgap")


#: the calls of OSQP's extension solver object the hot path uses (osqp >= 1.0); without them the wrapper's
_EXT_CALLS = ("update_data_vec", "update_data_mat", "solve", "info", "solution")
#: OSQP's status values mapped once (an enum look-up per solve is measurable at this rate)
_BY_VALUE = {int(s.value): _FROM_OSQP.get(s.name, QPStatus.FAILED) for s in osqp.SolverStatus}


def _status(info) -> QPStatus:
    return _BY_VALUE.get(int(info.status_val), QPStatus.FAILED)


class OSQPBackend:
    """Holds one OSQP problem with a fixed pattern.

    Parameters
    ----------
    P : scipy.sparse.csc_matrix
        Constant Hessian (upper triangle is used).
    A : scipy.sparse.csc_matrix
        Constraint matrix whose pattern stays fixed.
    settings : object with the attributes named in ``_SETTINGS`` (a :class:`repro.core.scenario.SolverConfig`).
    """

    def __init__(self, P: sp.csc_matrix, A: sp.csc_matrix, settings):
        self._indptr = A.indptr.copy()
        self._indices = A.indices.copy()
        self._prob = osqp.OSQP()
        kw = {name: getattr(settings, name) for name in _SETTINGS}
        for name in _BOOL_SETTINGS:
            kw[name] = bool(kw[name])
        self._setup_args = (sp.triu(P, format="csc"), A, kw)
        self._ready = False
        self._ext = None  # OSQP's extension solver, once set up (see solve)
        self._inf = float(osqp.constant("OSQP_INFTY"))
        fallback = getattr(settings, "fallback", "none")
        # The budget of the next solve: max_iter, or the shorter max_iter_after_fallback after a QP OSQP left
        # unsolved. Unsolved QPs come in runs (20-30 consecutive steps near a cylinder with saturated inputs
        # on *single*); neither the previous step's exact dual nor one shifted by a stage let ADMM finish them
        # in 100 iterations, while the fallback solves each exactly. 100 iterations per step of such a run
        # (0.7 ms of a 0.35 ms median step) made *single*'s p95 / median 3.1; with 40 it was 1.9 (20 never
        # left the run: a solved step needs 20-25).
        # (the shorter of the two: a test or a --set may lower max_iter below it)
        self._budgets = (int(kw["max_iter"]), min(int(kw["max_iter"]),
                                                  int(getattr(settings, "max_iter_after_fallback", kw["max_iter"]))))
        self._budget_short = False  # the budget OSQP is set up with (max_iter)
        self._short = False  # the last solve left its QP unsolved and a fallback took it: use the short budget
        self._has_fallback = fallback in ("daqp", "clarabel")
        self._fallback = fallback == "clarabel"
        if self._fallback:
            try:
                import clarabel  # noqa: F401  (optional: fail here, at set-up, not in the middle of a run)
            except ImportError:
                raise ConfigError('solver.fallback = "clarabel" needs the clarabel package (pip install clarabel); '
                                  'the default "daqp" needs nothing extra') from None
        self._fallback_cache: dict = {}
        #: the condensed-QP solver the controller hands unsolved QPs to (``solver.fallback = "daqp"``)
        self.dense_fallback = None
        if fallback == "daqp":
            from repro.solvers.daqp_backend import DAQPBackend

            self.dense_fallback = DAQPBackend(settings)

    def _setup(self, q, lo, hi, Ax):
        P, A, kw = self._setup_args
        A = sp.csc_matrix((np.array(Ax), self._indices, self._indptr), shape=A.shape)
        # OSQP's wrapper keeps pointers into the arrays it was set up with: keep them alive.
        self._keep = (P, A, np.array(q), np.array(lo), np.array(hi))
        self._prob.setup(P=self._keep[0], q=self._keep[2], A=self._keep[1], l=self._keep[3], u=self._keep[4],
                         verbose=False, **kw)
        self._ready = True

    def solve(self, q, lo, hi, Ax, warm_x=None, warm_y=None) -> QPSolution:
        """Update the numbers (pattern unchanged), warm-start and solve."""
        if not self._ready:
            self._setup(q, lo, hi, Ax)
            ext = getattr(self._prob, "_solver", None)
            self._ext = ext if all(hasattr(ext, a) for a in _EXT_CALLS) else None
        elif self._ext is not None:
            # The extension's own calls, with the clipping to ±OSQP_INFTY the wrapper's update does:
            # the same data reach the same C code, while the wrapper's per-call bookkeeping (its
            # derivative cache, constant look-ups, an info namespace per solve) was measured at
            # ~25 % of a step on the letters run. Fresh copies, as below.
            self._ext.update_data_vec(q=np.array(q), l=np.maximum(lo, -self._inf), u=np.minimum(hi, self._inf))
            self._ext.update_data_mat(P_x=None, P_i=None, A_x=np.array(Ax), A_i=None)
        else:
            # Fresh copies: with views into the caller's 2-D arrays, OSQP 1.1.3's update was seen to
            # read wrong data (QPs reported infeasible that solve from a fresh setup).
            self._prob.update(q=np.array(q), l=np.array(lo), u=np.array(hi), Ax=np.array(Ax))
        if self._short != self._budget_short:  # (only where the budget changes: at a run's first and last QP)
            self._prob.update_settings(max_iter=self._budgets[self._short])
            self._budget_short = self._short
        if warm_x is not None:
            self._prob.warm_start(x=np.array(warm_x), y=None if warm_y is None else np.array(warm_y))
        if self._ext is not None:
            self._ext.solve()
            info, sol = self._ext.info, self._ext.solution
        else:
            res = self._prob.solve(raise_error=False)  # a non-converged solve is data: the fallback takes it
            info, sol = res.info, res
        status = _status(info)
        seconds = float(info.solve_time) + float(info.update_time)
        iterations = int(info.iter)
        self._short = status is not QPStatus.SOLVED and self._has_fallback
        if status is not QPStatus.SOLVED and self._fallback:
            from repro.solvers.clarabel_backend import solve_qp

            P, A, _ = self._setup_args
            A = sp.csc_matrix((np.asarray(Ax, float), self._indices, self._indptr), shape=A.shape)
            x, y, fb_status, _, fb_seconds = solve_qp(P, q, A, lo, hi, cache=self._fallback_cache)
            if fb_status.usable:
                return QPSolution(x=x, y=y, status=fb_status, iterations=iterations,
                                  solve_time_s=seconds + fb_seconds, fallback=True)
        return QPSolution(x=np.array(sol.x), y=np.array(sol.y), status=status, iterations=iterations,
                          solve_time_s=seconds)


def make_backend(P, A, settings) -> OSQPBackend:
    """Factory passed into :mod:`repro.core.rti` (the core never imports osqp)."""
    return OSQPBackend(P, A, settings)
