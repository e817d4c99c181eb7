"""scipy-based attitude conversions of repro.fly against the toolkit's closed-form ones (an independent oracle)."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from repro.fly.attitude import euler_from_quaternion, quaternion_from_euler
from repro.replays.pipeline import euler_zyx_to_quaternion, quaternion_to_euler_zyx

angle = st.floats(-3.1, 3.1)


@given(angle, st.floats(-1.5, 1.5), angle)
def test_matches_the_closed_form_conversions(phi, theta, psi):
    a = np.array([phi, theta, psi])
    q = quaternion_from_euler(a)
    # both are canonical (w >= 0); at w = 0 the sign is free, so compare up to sign
    ref = euler_zyx_to_quaternion(a)
    assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) < 1e-12  # double rounding of a few trig calls
    # 1e-9: arcsin loses digits near |theta| = 1.5 rad
    np.testing.assert_allclose(euler_from_quaternion(q), quaternion_to_euler_zyx(q), atol=1e-9)
    np.testing.assert_allclose(euler_from_quaternion(q), a, atol=1e-9)
