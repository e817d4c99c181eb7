"""Compiled glue of the DAQP backend: the reduced problems handed to DAQP, the check of the rows left
out, and the next warm start's flags, for a batch of condensed QPs at once.

:meth:`repro.solvers.daqp_backend.DAQPBackend.solve_dense_batch` gives DAQP only the rows and variables
the screening kept (``keep``, ``cols``). Gathering those sub-matrices, bounds and warm-start flags,
then checking the rows left out at the solution, are a dozen small numpy calls per QP whose dispatch
cost more than DAQP's solve itself (measured ~85 µs per step beside a ~55 µs DAQP call). Here each
is one compiled loop over the batch. DAQP's conventions (its ``sense`` flags, finite bounds) are those of
:mod:`repro.solvers.daqp_backend`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: DAQP's ``sense`` flags (DAQP documentation, "parameters")
ACTIVE, LOWER = 1, 2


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


@njit(cache=True, error_model="numpy")
def reduced_problems(members, H, f, z_lo, z_hi, C, lo, hi, keep, cols, warm_bounds, warm_rows, warm,
                     inf):  # pragma: no cover (compiled)
    """DAQP's data for the variables ``cols[k]`` and rows ``keep[k]`` of the batch rows ``members`` (J,) of
    K condensed QPs, in flat buffers (simple bounds first in ``bubuf``/``blbuf``, clipped to ±``inf``).

    Member j's problem has ``n_j`` variables and ``m_j`` rows; ``offsets`` (J + 1, 4) int64 holds where
    its data start in ``Hbuf`` (n_j²), ``Abuf`` (m_j n_j), the vectors ``fbuf``/``cibuf`` (n_j) and
    ``bubuf``/``blbuf``/``sensebuf`` (n_j + m_j); row J the totals. ``warm`` (K,) bool says whose
    ``warm_bounds`` (K, nz) / ``warm_rows`` (K, R) flags start DAQP.
    """
    J = members.size
    offsets = np.zeros((J + 1, 4), dtype=np.int64)
    for j in range(J):
        k = members[j]
        n = 0
        for c in range(cols.shape[1]):
            n += cols[k, c]
        m = 0
        for r in range(keep.shape[1]):
            m += keep[k, r]
        offsets[j + 1, 0] = offsets[j, 0] + n * n
        offsets[j + 1, 1] = offsets[j, 1] + m * n
        offsets[j + 1, 2] = offsets[j, 2] + n
        offsets[j + 1, 3] = offsets[j, 3] + n + m
    Hbuf = np.empty(offsets[J, 0])
    Abuf = np.empty(offsets[J, 1])
    fbuf = np.empty(offsets[J, 2])
    cibuf = np.empty(offsets[J, 2], dtype=np.int64)
    bubuf = np.empty(offsets[J, 3])
    blbuf = np.empty(offsets[J, 3])
    sensebuf = np.zeros(offsets[J, 3], dtype=np.int32)
    for j in range(J):
        k = members[j]
        ci = np.flatnonzero(cols[k])
        ki = np.flatnonzero(keep[k])
        n, m = ci.size, ki.size
        oH, oA, ov, ob = offsets[j, 0], offsets[j, 1], offsets[j, 2], offsets[j, 3]
        for i in range(n):
            c = ci[i]
            cibuf[ov + i] = c
            fbuf[ov + i] = f[k, c]
            bubuf[ob + i] = min(z_hi[k, c], inf)
            blbuf[ob + i] = max(z_lo[k, c], -inf)
            if warm[k]:
                sensebuf[ob + i] = warm_bounds[k, c]
            for i2 in range(n):
                Hbuf[oH + i * n + i2] = H[k, c, ci[i2]]
        for i in range(m):
            r = ki[i]
            bubuf[ob + n + i] = min(hi[k, r], inf)
            blbuf[ob + n + i] = max(lo[k, r], -inf)
            if warm[k]:
                sensebuf[ob + n + i] = warm_rows[k, r]
            for i2 in range(n):
                Abuf[oA + i * n + i2] = C[k, r, ci[i2]]
    return Hbuf, Abuf, fbuf, cibuf, bubuf, blbuf, sensebuf, offsets


@njit(cache=True, error_model="numpy")
def after_solves(members, xbuf, lambuf, offsets, keep, cols, C, lo, hi, finite, exit_flag, full, tol, threshold, z,
                 bounds, rows):  # pragma: no cover (compiled)
    """:func:`after_solve` for the batch rows ``members`` (J,), whose DAQP solutions and multipliers are
    laid out in ``xbuf`` / ``lambuf`` by ``offsets`` (from :func:`reduced_problems`; the variables of
    member j at ``cibuf``, the same layout). Writes ``z`` (K, nz), ``bounds`` (K, nz), ``rows`` (K, R)
    of each member, adds violated rows where its DAQP call succeeded (``exit_flag`` (K,) 1 or 2) and not
    every finite row was used (``full`` (K,) bool false), and returns how many per member.
    """
    J = members.size
    added = np.zeros(J, dtype=np.int64)
    for j in range(J):
        k = members[j]
        ov, ob = offsets[j, 2], offsets[j, 3]
        n = offsets[j + 1, 2] - ov
        zk, a, bk, rk = after_solve(xbuf[ov : ov + n], lambuf[ob : offsets[j + 1, 3]], _cols_index(cols[k], n),
                                    keep[k], cols[k], C[k], lo[k], hi[k], finite[k], tol, threshold,
                                    (exit_flag[k] == 1 or exit_flag[k] == 2) and not full[k])
        z[k] = zk
        bounds[k] = bk
        rows[k] = rk
        added[j] = a
    return added


@njit(cache=True, error_model="numpy")
def _cols_index(cols, n):  # pragma: no cover (compiled)
    """The indices of the ``n`` set entries of ``cols`` (the variables a reduced problem kept)."""
    out = np.empty(n, dtype=np.int64)
    k = 0
    for c in range(cols.size):
        if cols[c]:
            out[k] = c
            k += 1
    return out
