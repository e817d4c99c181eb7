"""DAQP's C routine called from compiled code: a batch of condensed QPs solved in one compiled call.

``daqp.solve`` (the Python wrapper) fills three C structs and calls ``daqp_quadprog(result, problem,
settings)``, which sets DAQP up, solves and frees its workspace. Its Cython shell around that call
costs about as much as DAQP's own solve on *single* (docs/numerics.md#profile). The installed extension
exports ``daqp_quadprog``; :func:`solve_rounds` calls it from numba with the same structs, the same
arrays and the same settings, so its results are the wrapper's to the bit (tests/unit/test_daqp_native.py
compares both on random QPs and on the paper runs).

The structs' layout is DAQP's ABI, which changes between versions (0.11 added ``time_limit``,
``w_soft``, ``eq_reduction``, ``presolve`` to the settings). It is pinned to :data:`VERIFIED_VERSION`,
where it was read from the wrapper's own call (gdb on ``daqp_quadprog``: the 136 settings bytes and the
80-byte problem). With any other version, or where the symbol cannot be bound, :data:`AVAILABLE` is false,
:data:`REASON` says why, and the backend keeps the wrapper.

Layouts (x86-64, bytes)::

    DAQPProblem  (80): int n, m, ms; double *H, *f, *A, *bupper, *blower; int *sense, *break_points; int nh,
                       problem_type
    DAQPSettings(136): double primal_tol, dual_tol, zero_tol, pivot_tol, progress_tol; int cycle_tol,
                       iter_limit; double fval_bound, eps_prox, eta_prox, rho_soft, rel_subopt, abs_subopt,
                       sing_tol, refactor_tol, time_limit, w_soft; int eq_reduction, presolve
    DAQPResult   (64): double *x, *lam; double fval, soft_slack; int exitflag, iter, nodes; double solve_time,
                       setup_time
"""

from __future__ import annotations

import importlib.metadata
import platform

import daqp
import numpy as np
from numba import njit, types

from repro.core import condense_kernel
from repro.solvers import daqp_kernels as kernels

#: the DAQP release whose struct layouts were read from its wrapper's call
VERIFIED_VERSION = "0.11.0"
#: DAQPSettings, field by field (name, numpy type) at the offsets above; the values are the wrapper's defaults
SETTINGS_DTYPE = np.dtype([("primal_tol", "<f8"), ("dual_tol", "<f8"), ("zero_tol", "<f8"), ("pivot_tol", "<f8"),
                           ("progress_tol", "<f8"), ("cycle_tol", "<i4"), ("iter_limit", "<i4"),
                           ("fval_bound", "<f8"), ("eps_prox", "<f8"), ("eta_prox", "<f8"), ("rho_soft", "<f8"),
                           ("rel_subopt", "<f8"), ("abs_subopt", "<f8"), ("sing_tol", "<f8"),
                           ("refactor_tol", "<f8"), ("time_limit", "<f8"), ("w_soft", "<f8"),
                           ("eq_reduction", "<i4"), ("presolve", "<i4")])
#: exit flags after which the warm working set is dropped and the QP solved again cold (cycling, overdetermined)
RETRY_COLD = (-2, -6)


def _bind() -> tuple[bool, str, object]:
    """Whether ``daqp_quadprog`` can be called here: ``(available, reason, numba external function)``."""
    version = importlib.metadata.version("daqp")
    if version != VERIFIED_VERSION:
        return False, f"daqp {version} installed; the C structs are verified for {VERIFIED_VERSION} only", None
    if platform.machine() not in ("x86_64", "AMD64") or np.dtype(np.intp).itemsize != 8:
        return False, f"the struct layout is verified on x86-64 only, not {platform.machine()}", None
    try:
        import llvmlite.binding as llvm

        llvm.load_library_permanently(daqp.__file__)
        if not llvm.address_of_symbol("daqp_quadprog"):
            return False, f"{daqp.__file__} does not export daqp_quadprog", None
    except (OSError, RuntimeError) as exc:
        return False, f"cannot load {daqp.__file__}: {exc}", None
    return True, "", types.ExternalFunction("daqp_quadprog", types.int32(types.intp, types.intp, types.intp))


AVAILABLE, REASON, _quadprog_c = _bind()


def settings_block(iter_limit: int) -> np.ndarray:
    """The DAQPSettings bytes ``daqp.solve(..., iter_limit=iter_limit)`` passes, as (17,) float64 (136 bytes).

    Every other field is the wrapper's own keyword default (read from ``daqp.solve``), so a changed default
    changes both paths alike.
    """
    names = daqp.solve.__code__.co_varnames[: daqp.solve.__code__.co_argcount]
    defaults = dict(zip(names[len(names) - len(daqp.solve.__defaults__):], daqp.solve.__defaults__, strict=True))
    rec = np.zeros(1, SETTINGS_DTYPE)
    for field in SETTINGS_DTYPE.names:
        rec[field] = iter_limit if field == "iter_limit" else defaults[field]
    return rec.view(np.float64).copy()


if AVAILABLE:
    @njit(cache=True, error_model="numpy")
    def _quadprog(H, f, A, bu, bl, sense, n, mA, x, lam, settings, prob, res):  # pragma: no cover (compiled)
        """One ``daqp_quadprog`` call on the contiguous arrays given (all alive for the call: they are arguments):
        ``x`` (n,) and ``lam`` (n + mA,) are zeroed first, as the wrapper's fresh arrays are. ``(exit flag,
        iterations)``."""
        m = bu.size
        x[:] = 0.0
        lam[:] = 0.0
        prob[:] = 0
        prob[0] = n | (m << 32)
        prob[1] = m - mA  # ms (simple bounds)
        prob[2] = H.ctypes.data
        prob[3] = f.ctypes.data
        prob[4] = A.ctypes.data if mA > 0 else 0
        prob[5] = bu.ctypes.data if m > 0 else 0
        prob[6] = bl.ctypes.data if m > 0 else 0
        prob[7] = sense.ctypes.data if m > 0 else 0
        res[:] = 0
        res[0] = x.ctypes.data
        res[1] = lam.ctypes.data if m > 0 else 0
        _quadprog_c(res.ctypes.data, prob.ctypes.data, settings.ctypes.data)
        flag = res[4] & 0xFFFFFFFF
        if flag >= 0x80000000:
            flag -= 0x100000000
        return flag, (res[4] >> 32) & 0xFFFFFFFF

    @njit(cache=True, error_model="numpy")
    def solve_rounds(H, f, z_lo, z_hi, C, lo, hi, keep, cols, full, finite, warm_bounds, warm_rows, have_warm,
                     inf, tol, threshold, max_rounds, settings, z, bounds, flags, exit_flag,
                     iters):  # pragma: no cover (compiled)
        """:meth:`repro.solvers.daqp_backend.DAQPBackend.solve_dense_arrays`'s rounds in one compiled call.

        Each round gathers the reduced problems of the QPs still to do (:func:`~repro.solvers.daqp_kernels.
        reduced_problems`), calls DAQP on each (again cold, from ``sense = 0``, after an exit flag in
        :data:`RETRY_COLD` from a warm start), and adds the violated rows left out
        (:func:`~repro.solvers.daqp_kernels.after_solves`); after ``max_rounds`` every finite row. Writes
        ``z`` (K, nz), ``bounds`` (K, nz), ``flags`` (K, R), ``exit_flag`` (K,), ``iters`` (K,) and updates
        ``keep``, ``cols``, ``full`` in place, exactly as the Python loop does.
        """
        K = f.shape[0]
        prob = np.zeros(10, np.int64)
        res = np.zeros(8, np.int64)
        todo = np.arange(K)
        for rnd in range(max_rounds + 1):
            if rnd == max_rounds:  # last resort: everything
                for k in todo:
                    keep[k] = finite[k]
                    cols[k] = True
                    full[k] = True
            Hb, Ab, fb, _, bub, blb, senseb, off = kernels.reduced_problems(todo, H, f, z_lo, z_hi, C, lo, hi,
                                                                            keep, cols, warm_bounds, warm_rows,
                                                                            have_warm, inf)
            J = todo.size
            xbuf = np.zeros(off[J, 2])
            lambuf = np.zeros(off[J, 3])
            for j in range(J):
                k = todo[j]
                h0, a0, v0, b0 = off[j, 0], off[j, 1], off[j, 2], off[j, 3]
                h1, a1, v1, b1 = off[j + 1, 0], off[j + 1, 1], off[j + 1, 2], off[j + 1, 3]
                n = v1 - v0
                mA = b1 - b0 - n
                flag, it = _quadprog(Hb[h0:h1], fb[v0:v1], Ab[a0:a1], bub[b0:b1], blb[b0:b1], senseb[b0:b1], n,
                                     mA, xbuf[v0:v1], lambuf[b0:b1], settings, prob, res)
                if (flag == RETRY_COLD[0] or flag == RETRY_COLD[1]) and have_warm[k]:
                    cold = np.zeros(b1 - b0, np.int32)
                    flag2, it2 = _quadprog(Hb[h0:h1], fb[v0:v1], Ab[a0:a1], bub[b0:b1], blb[b0:b1], cold, n, mA,
                                           xbuf[v0:v1], lambuf[b0:b1], settings, prob, res)
                    flag = flag2
                    it += it2
                exit_flag[k] = flag
                iters[k] += it
            added = kernels.after_solves(todo, xbuf, lambuf, off, keep, cols, C, lo, hi, finite, exit_flag, full,
                                         tol, threshold, z, bounds, flags)
            todo = todo[added > 0]
            if todo.size == 0:
                break

    @njit(cache=True, error_model="numpy")
    def condense_and_solve(ws_H, ws_f, ws_zlo, ws_zhi, ws_C, ws_lo, ws_hi, ws_a, ws_G, ws_keep, ws_cols, ws_finite,
                           members, vals, q, lo, hi, layout_args, u_guess, act_bounds, act_rows, act_have, shift_vars,
                           shift_rows, margin, row_stage, row_slack, nu, n_x, s0, inf, tol, threshold, max_rounds,
                           settings, w, exit_flag, iters):  # pragma: no cover (compiled)
        """One RTI chunk of K members from their sparse QPs to their solutions, in one compiled call.

        The steps of :meth:`repro.core.rti.RTIController._condense_and_solve` on its first QP of a step, in its
        order and on the same kernels: condense (:func:`repro.core.condense_kernel.condense_into` into the
        layout's workspace ``ws_*``), shift the previous active sets ``act_bounds`` (K, nz) / ``act_rows``
        (K, R) by one stage (``shift_vars``, ``shift_rows``), screen at the linearisation point ``u_guess``
        (K, 4N) (:func:`~repro.core.condense_kernel.screen_into`), solve (:func:`solve_rounds`), store the
        next active sets in place (zero where DAQP did not solve, exit flag not 1 or 2; ``act_have`` (K,)
        says which), and expand to ``w`` (K, n_var) (:func:`~repro.core.condense_kernel.expand_into`).
        Writes ``exit_flag`` and ``iters`` (K,); returns the solutions ``z`` (K, nz) and their active-set flags
        ``bounds`` (K, nz), ``flags`` (K, R).
        """
        condense_kernel.condense_into(ws_H, ws_f, ws_zlo, ws_zhi, ws_C, ws_lo, ws_hi, ws_a, ws_G, members, vals, q,
                                      lo, hi, *layout_args)
        K, nz = ws_f.shape
        R = ws_lo.shape[1]
        wb = act_bounds[:, shift_vars]  # (copies: the active sets are overwritten below)
        wr = act_rows[:, shift_rows]
        have = act_have.copy()
        guess = np.zeros((K, nz))
        guess[:, : u_guess.shape[1]] = u_guess
        condense_kernel.screen_into(ws_keep, ws_cols, ws_finite, ws_C, ws_lo, ws_hi, guess, margin, wr, have,
                                    row_stage, row_slack, nu)
        keep = ws_keep.copy()
        cols = ws_cols.copy()
        full = np.zeros(K, np.bool_)
        z = np.zeros((K, nz))
        bounds = np.zeros((K, nz), np.int32)
        flags = np.zeros((K, R), np.int32)
        solve_rounds(ws_H, ws_f, ws_zlo, ws_zhi, ws_C, ws_lo, ws_hi, keep, cols, full, ws_finite, wb, wr, have,
                     inf, tol, threshold, max_rounds, settings, z, bounds, flags, exit_flag, iters)
        for k in range(K):
            ok = exit_flag[k] == 1 or exit_flag[k] == 2
            act_have[k] = ok
            for c in range(nz):
                act_bounds[k, c] = bounds[k, c] if ok else 0
            for r in range(R):
                act_rows[k, r] = flags[k, r] if ok else 0
        condense_kernel.expand_into(w, ws_a, ws_G, z, n_x, s0)
        return z, bounds, flags
