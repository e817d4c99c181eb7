"""The measurement path quaternion -> the model's ZYX Euler angles, against an independent construction."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from repro.core import attitude, dynamics


def _quaternion_from_matrix(r: np.ndarray) -> np.ndarray:
    """Shepperd's method written out here (not scipy): [x, y, z, w] of a rotation matrix."""
    tr = np.trace(r)
    k = int(np.argmax([tr, r[0, 0], r[1, 1], r[2, 2]]))
    if k == 0:
        w = 0.5 * np.sqrt(1 + tr)
        q = [(r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w), (r[1, 0] - r[0, 1]) / (4 * w), w]
    else:
        i = k - 1
        j, m = (i + 1) % 3, (i + 2) % 3
        a = 0.5 * np.sqrt(1 + r[i, i] - r[j, j] - r[m, m])
        q = [0.0, 0.0, 0.0, (r[m, j] - r[j, m]) / (4 * a)]
        q[i], q[j], q[m] = a, (r[j, i] + r[i, j]) / (4 * a), (r[m, i] + r[i, m]) / (4 * a)
    return np.asarray(q)


angles = st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))


@settings(max_examples=200, deadline=None)
@given(angles)
def test_euler_from_quaternion_inverts_the_models_rotation(a):
    phi, theta, psi = a
    q = _quaternion_from_matrix(dynamics.rotation_zyx(phi, theta, psi))
    # 1e-9 rad: both sides are closed-form double-precision trigonometry away from gimbal lock (|theta| <= 1.5)
    assert np.allclose(attitude.euler_zyx_from_quaternion(q), [phi, theta, psi], atol=1e-9)
    assert np.allclose(attitude.euler_zyx_from_quaternion(-q), [phi, theta, psi], atol=1e-9)  # q and -q agree


def test_quaternion_from_euler_gives_the_models_matrix():
    rng = np.random.default_rng(3)
    e = rng.uniform([-1.2, -1.2, -3], [1.2, 1.2, 3], size=(50, 3))
    q = attitude.quaternion_from_euler_zyx(e[:, 0], e[:, 1], e[:, 2])
    for qi, ei in zip(q, e, strict=True):
        x, y, z, w = qi
        r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        assert np.allclose(r, dynamics.rotation_zyx(*ei), atol=1e-12)


def test_model_state_unwraps_yaw_and_keeps_p_v():
    q = attitude.quaternion_from_euler_zyx(0.1, -0.2, np.pi - 0.05)
    q_next = attitude.quaternion_from_euler_zyx(0.1, -0.2, -np.pi + 0.05)  # +0.1 rad past the +-pi cut
    x0 = attitude.model_state([1, 2, 3], [4, 5, 6], q, psi_prev=0.0)
    x1 = attitude.model_state([1, 2, 3], [4, 5, 6], q_next, psi_prev=x0[8])
    assert np.allclose(x0[:6], [1, 2, 3, 4, 5, 6])
    assert x1[8] == pytest.approx(np.pi + 0.05, abs=1e-12)  # continuous, not a jump of -2 pi
    assert attitude.unwrap_yaw(4 * np.pi + 0.3, 0.0) == pytest.approx(0.3)
