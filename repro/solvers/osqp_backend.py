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


def _status(info) -> QPStatus:
    try:
        name = osqp.SolverStatus(info.status_val).name
    except ValueError:
        return QPStatus.FAILED
    return _FROM_OSQP.get(name, QPStatus.FAILED)


class OSQPBackend:
    """Holds one OSQP problem with a fixed pattern.

    Parameters
    ----------
    P : scipy.sparse.csc_matrix
        Constant Hessian (upper triangle is used).
    A : scipy.sparse.csc_matrix
        Constraint matrix whose pattern stays fixed.
    settings : object with the attributes named in ``_SETTINGS`` (a :class:`repro.io.config.SolverConfig`).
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
        fallback = getattr(settings, "fallback", "none")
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
        else:
            # Fresh copies: with views into the caller's 2-D arrays, OSQP 1.1.3's update was seen to
            # read wrong data (QPs reported infeasible that solve from a fresh setup).
            self._prob.update(q=np.array(q), l=np.array(lo), u=np.array(hi), Ax=np.array(Ax))
        if warm_x is not None:
            self._prob.warm_start(x=np.array(warm_x), y=None if warm_y is None else np.array(warm_y))
        res = self._prob.solve(raise_error=False)  # a non-converged solve is data: the fallback takes it
        status = _status(res.info)
        seconds = float(res.info.solve_time) + float(res.info.update_time)
        if status is not QPStatus.SOLVED and self._fallback:
            from repro.solvers.clarabel_backend import solve_qp

            P, A, _ = self._setup_args
            A = sp.csc_matrix((np.asarray(Ax, float), self._indices, self._indptr), shape=A.shape)
            x, y, fb_status, _, fb_seconds = solve_qp(P, q, A, lo, hi, cache=self._fallback_cache)
            if fb_status.usable:
                return QPSolution(x=x, y=y, status=fb_status, iterations=int(res.info.iter),
                                  solve_time_s=seconds + fb_seconds, fallback=True)
        return QPSolution(x=np.array(res.x), y=np.array(res.y), status=status, iterations=int(res.info.iter),
                          solve_time_s=seconds)


def make_backend(P, A, settings) -> OSQPBackend:
    """Factory passed into :mod:`repro.core.rti` (the core never imports osqp)."""
    return OSQPBackend(P, A, settings)
