"""The input-rate cost term of the QP (nmpc.du_diag): its quadratic and linear parts against the sum it defines."""

import numpy as np
import pytest

from repro.core.qp import NU, QPLayout, QPWeights, input_rate_hessian, input_rate_linear

N = 6


def _weights(du):
    return QPWeights(np.arange(1.0, 10.0), np.array([1.0, 2.0, 3.0, 4.0]), 1e5, 1e3, 0.1, np.ones(4), du_diag=du)


def test_rate_term_equals_the_sum_of_squared_input_changes():
    rng = np.random.default_rng(7)
    du = np.array([1.0, 300.0, 250.0, 50.0])
    hess = input_rate_hessian(N, du).toarray()
    assert np.allclose(hess, hess.T)
    for _ in range(20):
        u = rng.normal(size=(N, NU))
        u_prev = rng.normal(size=NU)
        direct = sum((u[l] - (u_prev if l == 0 else u[l - 1])) @ np.diag(du) @ (u[l] - (u_prev if l == 0 else u[l - 1]))
                     for l in range(N))
        w = u.ravel()
        qp = 0.5 * w @ hess @ w + input_rate_linear(u_prev[None], du)[0] @ w[:NU] + u_prev @ np.diag(du) @ u_prev
        assert qp == pytest.approx(direct, rel=1e-12)  # an identity: round-off only


def test_layout_adds_the_term_and_zero_weight_leaves_eq_18():
    off, on = QPLayout(N, 2, 3, _weights(None)), QPLayout(N, 2, 3, _weights(np.array([1.0, 300, 300, 50])))
    zero = QPLayout(N, 2, 3, _weights(np.zeros(4)))
    assert (off.P != zero.P).nnz == 0
    diff = (on.P - off.P).toarray()
    block = diff[on.u0 : on.s0, on.u0 : on.s0]
    assert np.allclose(block, input_rate_hessian(N, np.array([1.0, 300, 300, 50])).toarray())
    diff[on.u0 : on.s0, on.u0 : on.s0] = 0.0
    assert not diff.any()  # nothing outside the input block changes


def test_condensed_layout_carries_the_rate_term():
    from repro.core.condense import CondensedLayout

    du = np.array([20.0, 1000.0, 1000.0, 50.0])
    assert CondensedLayout(QPLayout(N, 2, 3, _weights(None))).pu_extra is None
    extra = CondensedLayout(QPLayout(N, 2, 3, _weights(du))).pu_extra
    h = input_rate_hessian(N, du).toarray()
    assert np.allclose(extra, h)  # the diagonal Q_u stays in pdiag; everything the rate term adds is carried
