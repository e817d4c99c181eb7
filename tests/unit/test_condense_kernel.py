"""The compiled condensing, screening and expansion (repro.core.condense_kernel) against numpy's.

The oracle is ``tests/numpy_reference.py``: the same equations as batched matrix products (BLAS).
The two sum in different orders, so they agree to rounding: every entry within 1e-12 times the
largest entry of its array (the products are sums of at most 11 stages x 9 states, each term of
magnitude up to that largest entry, so reassociation error is ~100 ulp of it). The equations
themselves are checked independently in test_condense.py (the condensing as a change of variables
at sampled points, and the condensed QP's optimum against Clarabel's on the sparse QP).
"""

import dataclasses

import numpy as np
import pytest
from numpy_reference import condense_numpy, expand_numpy, screen_numpy

from repro.core import qp
from repro.core.condense import CondensedLayout, condense, expand, screen
from repro.core.qp import QPLayout

from .test_linearise_kernel import random_batch
from .test_qp import PARAMS, WEIGHTS, H, J, M, N

RTOL = 1e-12
FIELDS = ("H", "f", "z_lo", "z_hi", "C", "lo", "hi", "a", "G")


def _unbounded_rows_zeroed(want: dict) -> dict:
    """The oracle's arrays with what the kernel leaves out: the input coefficients of rows with no
    finite bound (they constrain nothing, so the kernel does not compute them) set to 0."""
    free = ~(np.isfinite(want["lo"]) | np.isfinite(want["hi"]))
    C = want["C"].copy()
    nu = C.shape[-1] // 2
    C[..., :nu][free] = 0.0
    return {**want, "C": C}


def _close(got, want, what):
    finite = np.isfinite(want)
    np.testing.assert_array_equal(np.isfinite(got), finite, err_msg=what)
    np.testing.assert_array_equal(got[~finite], want[~finite], err_msg=what)
    scale = max(1.0, float(np.max(np.abs(want[finite]), initial=0.0)))
    np.testing.assert_allclose(got[finite], want[finite], rtol=0.0, atol=RTOL * scale, err_msg=what)


@pytest.mark.parametrize("rate", [False, True])
def test_condensing_matches_the_numpy_formulation(rate):
    weights = dataclasses.replace(WEIGHTS, du_diag=np.array([0.1, 1.0, 1.0, 0.5]) if rate else None)
    layout = QPLayout(N, M, J, weights)
    cl = CondensedLayout(layout)
    for seed in range(10):
        rng = np.random.default_rng(seed)
        data, x_lin, u_lin = random_batch(rng, 4)
        vals, q, lo, hi = qp.linearise_coo(layout, data, x_lin, u_lin, PARAMS, H)
        want = condense_numpy(cl, vals, q, lo, hi)
        want = _unbounded_rows_zeroed({f: getattr(want, f).copy() for f in FIELDS})
        assert (~(np.isfinite(want["lo"]) | np.isfinite(want["hi"]))).any()  # the case is exercised
        got = condense(cl, vals, q, lo, hi)
        for f in FIELDS:
            _close(getattr(got, f), want[f], f"{f}, seed {seed}")
        # a subset of members lands in slots 0.. in the given order
        members = np.array([3, 1])
        sub = condense(cl, vals, q, lo, hi, members)
        for f in FIELDS:
            _close(getattr(sub, f), want[f][members], f"{f} of members, seed {seed}")
        z = rng.normal(0.0, 1.0, (4, cl.nz))
        got = condense(cl, vals, q, lo, hi)
        _close(expand(cl, got, z), expand_numpy(cl, condense_numpy(cl, vals, q, lo, hi), z), "expand")


def test_screening_matches_the_numpy_formulation():
    layout = QPLayout(N, M, J, WEIGHTS)
    cl = CondensedLayout(layout)
    rng = np.random.default_rng(11)
    data, x_lin, u_lin = random_batch(rng, 4)
    vals, q, lo, hi = qp.linearise_coo(layout, data, x_lin, u_lin, PARAMS, H)
    ref = condense_numpy(cl, vals, q, lo, hi)
    got = condense(cl, vals, q, lo, hi)
    prev = (rng.random((4, cl.n_rows)) < 0.2).astype(np.int32)
    for margin in (0.05, 0.5, 5.0):
        z = np.concatenate([u_lin.reshape(4, -1), np.zeros((4, cl.nz - u_lin[0].size))], axis=1)
        z += rng.normal(0.0, 0.1, z.shape)
        for active in (None, prev):
            rows, cols = screen(cl, got, z, margin, active)
            want_rows, want_cols = screen_numpy(cl, ref, z, margin, active)
            np.testing.assert_array_equal(rows, want_rows)
            np.testing.assert_array_equal(cols, want_cols)
        # the previous active set of only some members
        have = np.array([True, False, True, False])
        rows, _ = screen(cl, got, z, margin, prev, have)
        want_on, _ = screen_numpy(cl, ref, z, margin, prev)
        want_off, _ = screen_numpy(cl, ref, z, margin, None)
        np.testing.assert_array_equal(rows, np.where(have[:, None], want_on, want_off))
