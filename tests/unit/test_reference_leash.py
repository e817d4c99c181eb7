"""The reference model's anti-windup (``law.leash``, :func:`repro.core.reference.leash`).

Checked against eq. (3) stepped by hand, not against the function's own formula: inside the radius the
reference is eq. (3) exactly; a UAV held in place by an obstacle (its position fixed here) under a constant
formation push keeps its reference within the radius, where eq. (3) alone lets it run away quadratically;
the tangential part of z_v - v is kept. Off (0) by default, so the paper runs are unchanged.
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from repro.core import reference
from repro.core.scenario import LawConfig

finite = st.floats(-5.0, 5.0, allow_nan=False)
vec = st.tuples(finite, finite, finite).map(np.array)


def test_off_by_default():
    assert LawConfig().leash == 0.0


@given(z=vec, zv=vec, p=vec, v=vec)
@settings(max_examples=200, deadline=None)
def test_inside_the_radius_nothing_changes_and_outside_it_lands_on_the_sphere(z, zv, p, v):
    radius = 0.3
    z2, zv2 = reference.leash(z[None], zv[None], p[None], v[None], radius)
    gap = np.linalg.norm(z - p)
    if gap <= radius:
        assert np.array_equal(z2[0], z) and np.array_equal(zv2[0], zv)
        return
    d = (z - p) / gap
    assert np.isclose(np.linalg.norm(z2[0] - p), radius)
    assert np.allclose(np.cross(z2[0] - p, d), 0.0, atol=1e-12)  # moved along the gap, not sideways
    rel = zv2[0] - v
    assert rel @ d <= 1e-12  # no longer running away from the vehicle
    tangential = (zv - v) - ((zv - v) @ d) * d
    assert np.allclose(rel - (rel @ d) * d, tangential, atol=1e-12)  # tangential motion kept
    if (zv - v) @ d <= 0.0:  # already coming back: the velocity is left alone
        assert np.array_equal(zv2[0], zv)


def test_a_held_uav_keeps_its_reference_within_reach_where_eq3_runs_away():
    h, radius = 0.05, 0.2
    p, v = np.zeros((1, 3)), np.zeros((1, 3))  # held by an obstacle
    u_f = np.array([[0.3, 0.1, 0.0]])  # the formation keeps pushing
    z, zv = np.zeros((1, 3)), np.zeros((1, 3))
    zl, zvl = z.copy(), zv.copy()
    for _ in range(200):  # 10 s
        z, zv = z + h * zv, zv + h * u_f  # eq. (3) by hand
        zl, zvl = reference.leash(*reference.reference_step(zl, zvl, u_f, h), p, v, radius)
    assert np.linalg.norm(z - p) > 10.0  # the windup: 0.5 |u_f| t^2
    assert np.linalg.norm(zl - p) <= radius + 1e-12
    assert np.linalg.norm(zvl) < 0.02  # bounded: at most one step of u_f beyond the sphere
