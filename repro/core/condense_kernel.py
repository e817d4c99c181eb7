"""Compiled condensing (:func:`repro.core.condense.condense`), screening and expansion: loops over UAVs and stages.

The equations are those of :mod:`repro.core.condense`: with x_0 fixed and ``x_{l+1} = A_l x_l + B_l u_l + c_l``,

    x_l = a_l + G_l u,   a_0 = x_0,  a_{l+1} = A_l a_l + c_l,
    G_{l+1}[:, :4l] = A_l G_l[:, :4l],  G_{l+1}[:, 4l:4l+4] = B_l   (block lower triangular),
    H_uu = sum_l G_lᵀ diag(p_x,l) G_l + P_u,   f_u = sum_l G_lᵀ (p_x,l ∘ a_l + q_x,l) + q_u,
    C_r = [c_rᵀ G_{l_r} | slack coefficient],   lo'_r = lo_r - c_rᵀ a_{l_r}   (and hi'),

evaluated with the structure written out: A_l only on its pattern, G_l only on its first 4l columns,
H's upper triangle only over the stages that touch both columns, then mirrored. numpy's batched
products (kept as the test oracle, ``tests/numpy_reference.py``) sum in another order, so the two
agree to rounding, not bit for bit. Pure: no I/O, outputs in arrays the caller owns.
"""

from __future__ import annotations

import numpy as np
from numba import njit

NX, NU = 9, 4


@njit(cache=True, error_model="numpy")
def condense_into(H, f, z_lo, z_hi, C, clo, chi, a, G, members, vals, q, lo, hi, ad_rows, ad_cols, e_dyn_a,
                  bd_rows, bd_cols, e_dyn_b, row_offsets, px, pu, ps, pu_extra, rows, row_stage, x_entries,
                  x_target, s_entries, s_rows, s_cols):  # pragma: no cover (compiled)
    """Condense the sparse QPs of batch rows ``members`` (K,) of ``vals``/``q``/``lo``/``hi`` into slot k.

    Outputs (K leading): ``H`` (nz, nz), ``f`` (nz,), ``z_lo``/``z_hi`` (nz,), ``C`` (R, nz),
    ``clo``/``chi`` (R,), ``a`` (N+1, 9), ``G`` (N+1, 9, 4N). ``row_offsets`` holds the starts of the
    sparse QP's row blocks init, dyn, inputs, slack and the columns n_x, s0 of its inputs and slacks.
    ``pu_extra`` (4N, 4N) is the input Hessian's off-diagonal part (zeros when the cost has none).
    Rows without a finite bound (unused obstacle or neighbour slots, unflagged stages) constrain
    nothing: their input coefficients are left 0 (only their slack coefficient is written).
    """
    K = members.size
    N1 = a.shape[1]
    N = N1 - 1
    nu = NU * N
    nz = f.shape[1]
    R = rows.size
    r_init, r_dyn, r_inp, r_slk, n_x, s0 = row_offsets[0], row_offsets[1], row_offsets[2], row_offsets[3], \
        row_offsets[4], row_offsets[5]
    nA, nB = ad_rows.size, bd_rows.size
    Bl = np.zeros((NX, NU))
    v = np.empty((N1, NX))
    W = np.empty((NX, NX))
    WA = np.empty((NX, NX))
    WB = np.empty((NX, NU))
    wv = np.empty(NX)
    wn = np.empty(NX)
    coef = np.zeros((R, NX))
    for k in range(K):
        b = members[k]
        # propagation: a_l, G_l (only the k < l input blocks are non-zero)
        for i in range(NX):
            a[k, 0, i] = lo[b, r_init + i]
        G[k, 0, :, :] = 0.0
        for l in range(N):
            c0 = 4 * l
            for i in range(NX):
                a[k, l + 1, i] = lo[b, r_dyn + NX * l + i]
            nxt = G[k, l + 1]
            nxt[:, :] = 0.0
            for e in range(nA):  # a_{l+1} = A_l a_l + c_l, G_{l+1}[:, :4l] = A_l G_l[:, :4l], A_l on its pattern
                ae = -vals[b, e_dyn_a + nA * l + e]
                r_, c_ = ad_rows[e], ad_cols[e]
                a[k, l + 1, r_] += ae * a[k, l, c_]
                src = G[k, l, c_]
                dst = nxt[r_]
                for col in range(c0):
                    dst[col] += ae * src[col]
            for e in range(nB):  # G_{l+1}[:, 4l:4l+4] = B_l
                nxt[bd_rows[e], c0 + bd_cols[e]] = -vals[b, e_dyn_b + nB * l + e]
        # cost, by a backward recursion (O(N^2) instead of the O(N^3) sum of G_lᵀ P_l G_l):
        #   W_N = P_N, W_l = P_l + A_lᵀ W_{l+1} A_l   (so W_m = sum_{l>=m} Φ(l,m)ᵀ P_l Φ(l,m)),
        #   w_N = v_N, w_l = v_l + A_lᵀ w_{l+1},   v_l = P_l a_l + q_x,l,
        #   H_jk = G_{k+1,j}ᵀ W_{k+1} B_k (j <= k, G_{k+1,k} = B_k),   f_k = B_kᵀ w_{k+1} + q_u,k.
        for l in range(N1):
            for i in range(NX):
                v[l, i] = px[l, i] * a[k, l, i] + q[b, NX * l + i]
        Hk = H[k]
        Hk[:, :] = 0.0
        W[:, :] = 0.0
        for i in range(NX):
            W[i, i] = px[N, i]
            wv[i] = v[N, i]
        for kk in range(N - 1, -1, -1):
            for e in range(nB):  # B_k from its pattern
                Bl[bd_rows[e], bd_cols[e]] = -vals[b, e_dyn_b + nB * kk + e]
            WB[:, :] = 0.0  # W_{k+1} B_k
            for e in range(nB):
                be = Bl[bd_rows[e], bd_cols[e]]
                for i in range(NX):
                    WB[i, bd_cols[e]] += W[i, bd_rows[e]] * be
            c0 = NU * kk
            for c in range(NU):  # f_k = B_kᵀ w_{k+1} + q_u
                f[k, c0 + c] = q[b, n_x + c0 + c]
            for e in range(nB):
                f[k, c0 + bd_cols[e]] += Bl[bd_rows[e], bd_cols[e]] * wv[bd_rows[e]]
            for c in range(NU):  # H_kk = B_kᵀ W B_k
                for e in range(nB):
                    Hk[c0 + bd_cols[e], c0 + c] += Bl[bd_rows[e], bd_cols[e]] * WB[bd_rows[e], c]
            g = G[k, kk + 1]
            for c1 in range(c0):  # H_jk, j < k: G_{k+1}[:, :4k]ᵀ (W B_k)
                for c in range(NU):
                    t = 0.0
                    for i in range(NX):
                        t += g[i, c1] * WB[i, c]
                    Hk[c1, c0 + c] = t
            if kk == 0:
                break
            # W_k = P_k + A_kᵀ W_{k+1} A_k and w_k = v_k + A_kᵀ w_{k+1}, A_k on its pattern
            WA[:, :] = 0.0
            for e in range(nA):
                ae = -vals[b, e_dyn_a + nA * kk + e]
                for i in range(NX):
                    WA[i, ad_cols[e]] += W[i, ad_rows[e]] * ae
            W[:, :] = 0.0
            wn[:] = 0.0
            for e in range(nA):
                ae = -vals[b, e_dyn_a + nA * kk + e]
                r_, c_ = ad_rows[e], ad_cols[e]
                for j in range(NX):
                    W[c_, j] += ae * WA[r_, j]
                wn[c_] += ae * wv[r_]
            for i in range(NX):
                W[i, i] += px[kk, i]
                wv[i] = v[kk, i] + wn[i]
        for c1 in range(nu):  # the lower triangle, the input weights and the input-rate term
            Hk[c1, c1] += pu[c1] + pu_extra[c1, c1]
            for c2 in range(c1 + 1, nu):
                h12 = Hk[c1, c2] + pu_extra[c1, c2]
                Hk[c1, c2] = h12
                Hk[c2, c1] = h12
        for c1 in range(nu, nz):
            Hk[c1, c1] = ps[c1 - nu]
            f[k, c1] = q[b, s0 + (c1 - nu)]
        # bounds of the condensed variables: the inputs' box and s >= 0
        for i in range(nu):
            z_lo[k, i] = lo[b, r_inp + i]
            z_hi[k, i] = hi[b, r_inp + i]
        for i in range(nz - nu):
            z_lo[k, nu + i] = lo[b, r_slk + i]
            z_hi[k, nu + i] = hi[b, r_slk + i]
        # constraint rows: the coefficients on their stage's states times that stage's [a | G]
        for e in range(x_entries.size):
            coef[x_target[e] // NX, x_target[e] % NX] = vals[b, x_entries[e]]
        for r in range(R):
            st = row_stage[r]
            sh = 0.0
            for i in range(NX):
                sh += coef[r, i] * a[k, st, i]
            clo[k, r] = lo[b, rows[r]] - sh
            chi[k, r] = hi[b, rows[r]] - sh
            crow = C[k, r]
            crow[:] = 0.0
            if not (np.isfinite(clo[k, r]) or np.isfinite(chi[k, r])):
                continue  # a row without a bound (unused slot, unflagged stage) constrains nothing: left 0
            for i in range(NX):
                ci = coef[r, i]
                if ci != 0.0:
                    g = G[k, st, i]
                    for col in range(NU * st):
                        crow[col] += ci * g[col]
        for e in range(s_entries.size):
            C[k, s_rows[e], s_cols[e]] = vals[b, s_entries[e]]


@njit(cache=True, error_model="numpy")
def screen_into(keep, cols, finite_out, C, clo, chi, z_guess, margin, prev_rows, have_prev, row_stage, row_slack,
                nu):  # pragma: no cover (compiled)
    """Rows worth handing to an active-set solver (:func:`repro.core.condense.screen`), for K condensed QPs.

    ``finite_out`` (K, R) bool: the row has a finite bound. ``keep`` (K, R) bool: a finite bound within
    ``margin`` of the row's value at ``z_guess`` (K, nz), or flagged in ``prev_rows`` (K, R) where
    ``have_prev`` (K,) is set. ``cols`` (K, nz) bool: the inputs and the slacks of kept rows. A row of
    stage l involves only the inputs before it (the first 4 l columns) and its slack ``row_slack`` (R,):
    its value is summed over those alone.
    """
    K, R = clo.shape
    for k in range(K):
        for c in range(z_guess.shape[1]):
            cols[k, c] = c < nu
        for r in range(R):
            lo_, hi_ = clo[k, r], chi[k, r]
            finite = np.isfinite(lo_) or np.isfinite(hi_)
            finite_out[k, r] = finite
            if not finite:
                keep[k, r] = False
                continue
            sc = row_slack[r]
            g = C[k, r, sc] * z_guess[k, sc]
            for c in range(NU * row_stage[r]):
                g += C[k, r, c] * z_guess[k, c]
            kept = (g - lo_ < margin) or (hi_ - g < margin) or (have_prev[k] and prev_rows[k, r] != 0)
            keep[k, r] = kept
            if kept:
                cols[k, sc] = True


@njit(cache=True, error_model="numpy")
def expand_into(w, a, G, z, n_x, s0):  # pragma: no cover (compiled)
    """Sparse decision vectors ``w`` (K, n_var) = [x = a + G u | u | s] of condensed solutions ``z`` (K, nz)."""
    K, N1, _, nu = G.shape
    for k in range(K):
        for l in range(N1):
            for i in range(NX):
                s = a[k, l, i]
                for c in range(NU * l):
                    s += G[k, l, i, c] * z[k, c]
                w[k, NX * l + i] = s
        for c in range(nu):
            w[k, n_x + c] = z[k, c]
        for c in range(w.shape[1] - s0):
            w[k, s0 + c] = z[k, nu + c]
