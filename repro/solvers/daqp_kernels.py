"""Compiled glue of the DAQP backend: the reduced problem handed to DAQP, the check of the rows left
out, and the next warm start's flags.

:meth:`repro.solvers.daqp_backend.DAQPBackend.solve_dense` gives DAQP only the rows and variables
the screening kept (``keep``, ``cols``). Gathering those sub-matrices, bounds and warm-start flags,
then checking the rows left out at the solution, are a dozen small numpy calls per QP whose dispatch
cost more than DAQP's solve itself (measured ~85 µs per step beside a ~55 µs DAQP call). Here each
is one compiled loop. DAQP's conventions (its ``sense`` flags, finite bounds) are those of
:mod:`repro.solvers.daqp_backend`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: DAQP's ``sense`` flags (DAQP documentation, "parameters")
ACTIVE, LOWER = 1, 2


@njit(cache=True, error_model="numpy")
def reduced_problem(H, f, z_lo, z_hi, C, lo, hi, keep, cols, warm_bounds, warm_rows, warm, inf):  # pragma: no cover
    """DAQP's data for the variables ``cols`` (nz,) and rows ``keep`` (R,) of a condensed QP.

    Returns ``Hr`` (n, n), ``fr`` (n,), ``A`` (m, n), ``bu``/``bl`` (n + m,) (simple bounds first,
    clipped to ±``inf``), ``sense`` (n + m,) int32 (the warm start's flags if ``warm``, else 0) and
    the index arrays ``ci`` (n,), ``ki`` (m,).
    """
    ci = np.flatnonzero(cols)
    ki = np.flatnonzero(keep)
    n, m = ci.size, ki.size
    Hr = np.empty((n, n))
    A = np.empty((m, n))
    fr = np.empty(n)
    bu = np.empty(n + m)
    bl = np.empty(n + m)
    sense = np.zeros(n + m, dtype=np.int32)
    for i in range(n):
        c = ci[i]
        fr[i] = f[c]
        bu[i] = min(z_hi[c], inf)
        bl[i] = max(z_lo[c], -inf)
        if warm:
            sense[i] = warm_bounds[c]
        for j in range(n):
            Hr[i, j] = H[c, ci[j]]
    for i in range(m):
        r = ki[i]
        bu[n + i] = min(hi[r], inf)
        bl[n + i] = max(lo[r], -inf)
        if warm:
            sense[n + i] = warm_rows[r]
        for j in range(n):
            A[i, j] = C[r, ci[j]]
    return Hr, fr, A, bu, bl, sense, ci, ki


@njit(cache=True, error_model="numpy")
def after_solve(x, lam, ci, keep, cols, C, lo, hi, finite, tol, threshold, check):  # pragma: no cover (compiled)
    """What follows a DAQP call on the reduced problem of ``ci`` (n,) variables and the rows ``keep``.

    Returns ``z`` (nz,): ``x`` (n,) at the variables ``ci``, 0 elsewhere (the variables left out);
    ``added``: if ``check``, the finite rows left out that ``z`` violates by more than ``tol`` are
    added to ``keep`` and the variables they involve to ``cols`` (in place), and counted; and the
    active-set flags ``(bounds (nz,), rows (R,))`` int32 from the multipliers ``lam`` (the first n on
    the variables, the rest on the kept rows, in order): ``ACTIVE`` (+ ``LOWER`` for a negative one)
    where |λ| exceeds ``threshold`` times max(1, max |λ|). A variable left out (a slack no kept row
    involves) sits at its bound s = 0: flagged active at its lower bound.
    """
    R, nz = C.shape
    z = np.zeros(nz)
    for i in range(ci.size):
        z[ci[i]] = x[i]
    big = 1.0
    for i in range(lam.size):
        big = max(big, abs(lam[i]))
    cut = threshold * big
    bounds = np.full(nz, ACTIVE | LOWER, dtype=np.int32)
    rows = np.zeros(R, dtype=np.int32)
    k = 0
    for c in range(nz):
        if cols[c]:
            v = lam[k]
            bounds[c] = (ACTIVE + (LOWER if v < 0.0 else 0)) if abs(v) > cut else 0
            k += 1
    for r in range(R):
        if keep[r]:
            v = lam[k]
            rows[r] = (ACTIVE + (LOWER if v < 0.0 else 0)) if abs(v) > cut else 0
            k += 1
    added = 0
    if check:
        for r in range(R):
            if keep[r] or not finite[r]:
                continue
            g = 0.0
            for c in range(nz):
                g += C[r, c] * z[c]
            if g > hi[r] + tol or g < lo[r] - tol:
                keep[r] = True
                added += 1
                for c in range(nz):
                    if C[r, c] != 0.0:
                        cols[c] = True
    return z, added, bounds, rows
