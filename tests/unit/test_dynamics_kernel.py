"""The compiled Euler and RK4 integrators (repro.core.dynamics_kernel) against numpy's formulation.

The oracle is the numpy expression of each step written here from :func:`repro.core.dynamics.f`
(the array path, which stays numpy): the kernels evaluate the same expressions in the same order,
so the results must be identical to the last bit (tolerance 0), for any leading shape.
"""

import numpy as np
import pytest

from repro.core import dynamics
from repro.core.dynamics import QuadrotorParams

PARAMS = QuadrotorParams(drag=(0.1, 0.2, 0.3), k_phi=1.1, tau_theta=0.2)


def rk4_numpy(x, u, h, params, substeps):
    dt = h / substeps
    y = np.broadcast_to(x, np.broadcast_shapes(x.shape[:-1], u.shape[:-1]) + (9,)).copy()
    for _ in range(substeps):
        k1 = dynamics.f(y, u, params)
        k2 = dynamics.f(y + 0.5 * dt * k1, u, params)
        k3 = dynamics.f(y + 0.5 * dt * k2, u, params)
        k4 = dynamics.f(y + dt * k3, u, params)
        y = y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return y


@pytest.mark.parametrize("shape", [(), (7,), (3, 5)])
def test_integrators_match_numpy_bit_for_bit(shape):
    rng = np.random.default_rng(len(shape))
    x = rng.normal(0.0, 1.0, shape + (9,))
    u = rng.normal(0.0, 1.0, shape + (4,)) + [9.81, 0.0, 0.0, 0.0]
    np.testing.assert_array_equal(dynamics.euler_step(x, u, 0.05, PARAMS), x + 0.05 * dynamics.f(x, u, PARAMS))
    for substeps in (1, 5):
        np.testing.assert_array_equal(dynamics.rk4_step(x, u, 0.05, PARAMS, substeps),
                                      rk4_numpy(x, u, 0.05, PARAMS, substeps))


def test_integrators_broadcast_one_state_over_many_inputs():
    rng = np.random.default_rng(3)
    x = rng.normal(0.0, 1.0, 9)
    u = rng.normal(0.0, 1.0, (4, 4)) + [9.81, 0.0, 0.0, 0.0]
    got = dynamics.rk4_step(x, u, 0.05, PARAMS)
    assert got.shape == (4, 9)
    np.testing.assert_array_equal(got, rk4_numpy(x, u, 0.05, PARAMS, 5))
