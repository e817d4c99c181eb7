"""The compiled linearisation (repro.core.linearise_kernel) against the numpy formulation it replaced.

The oracle is ``tests/numpy_reference.py``: the same equations as batched array expressions. Both
evaluate the same expressions; only the summation order of a 3-term dot product may differ (numpy's
``einsum`` order depends on the machine's SIMD width), so they agree to a few units in the last place:
the tolerance is 1e-14 relative (about 50 ulp) with an absolute floor of 1e-14 for entries near 0.
On this project's machine they are bit-identical, which keeps the OSQP path's runs unchanged.
The equations themselves are checked against finite differences and sampled points in test_qp.py.
"""

import dataclasses

import numpy as np
import pytest
from numpy_reference import linearise_coo_numpy

from repro.core import qp
from repro.core.qp import NU, NX, QPData, QPLayout

from .test_qp import PARAMS, THETA, WEIGHTS, H, J, M, N

RTOL = ATOL = 1e-14


def random_batch(rng, B: int) -> tuple[QPData, np.ndarray, np.ndarray]:
    """B agents with random obstacles, neighbours, flags and linearisation points (some degenerate)."""
    x0 = rng.normal(0.0, 1.0, (B, NX))
    x0[:, :3] = 0.0
    x_ref = rng.normal(0.0, 1.0, (B, N + 1, NX))
    obstacles = rng.normal(0.0, 1.0, (B, M, 3))
    neighbours = rng.normal(0.0, 1.0, (B, J, N + 1, 3))
    x_lin = rng.normal(0.0, 0.5, (B, N + 1, NX))
    u_lin = rng.normal(0.0, 1.0, (B, N, NU)) + [PARAMS.g, 0, 0, 0]
    # degenerate points: zero velocity, a UAV on an obstacle's axis and on a neighbour's prediction
    x_lin[0, 2, 3:6] = 0.0
    obstacles[0, 0, :2] = x_lin[0, 3, :2]
    neighbours[-1, 0, 4] = x_lin[-1, 4, :3]
    data = QPData(x0=x0, x_ref=x_ref, u_ref=rng.normal(0.0, 1.0, (B, NU)), p_min=rng.normal(-3.0, 1.0, (B, 3)),
                  p_max=rng.normal(3.0, 1.0, (B, 3)), v_limit=2.3, obstacles=obstacles,
                  obstacle_used=rng.random((B, M)) < 0.6, neighbours=neighbours,
                  rec_active=rng.random((B, J, N + 1)) < 0.4, theta_tilde=np.tile(THETA, (N + 1, 1)) * 1.3,
                  u_prev=rng.normal(0.0, 1.0, (B, NU)))
    return data, x_lin, u_lin


@pytest.mark.parametrize("rate", [False, True])
@pytest.mark.parametrize("B", [1, 4])
def test_kernel_matches_the_numpy_formulation(B, rate):
    weights = dataclasses.replace(WEIGHTS, du_diag=np.array([0.1, 1.0, 1.0, 0.5]) if rate else None)
    layout = QPLayout(N, M, J, weights)
    for seed in range(20):
        data, x_lin, u_lin = random_batch(np.random.default_rng(seed), B)
        got = qp.linearise_coo(layout, data, x_lin, u_lin, PARAMS, H)
        want = linearise_coo_numpy(layout, data, x_lin, u_lin, PARAMS, H)
        for name, g, w in zip(("vals", "q", "lo", "hi"), got, want, strict=True):
            assert g.shape == w.shape, name
            np.testing.assert_array_equal(np.isfinite(g), np.isfinite(w), err_msg=name)
            np.testing.assert_allclose(g, w, rtol=RTOL, atol=ATOL, err_msg=f"{name}, seed {seed}")


def test_kernel_fills_the_callers_buffers():
    """With ``out`` the arrays passed in are filled (no fresh ones) and hold what a fresh call returns,
    whatever they held before (every entry is written each call)."""
    layout = QPLayout(N, M, J, WEIGHTS)
    data, x_lin, u_lin = random_batch(np.random.default_rng(7), 3)
    fresh = qp.linearise_coo(layout, data, x_lin, u_lin, PARAMS, H)
    out = tuple(np.full_like(a, np.nan) for a in fresh)
    got = qp.linearise_coo(layout, data, x_lin, u_lin, PARAMS, H, out=out)
    for g, o, f in zip(got, out, fresh, strict=True):
        assert g is o
        np.testing.assert_array_equal(g, f)
