"""repro.core.rotations against independent constructions: rotation matrices written out from the angle definitions,
Rodrigues' formula, the Hamilton product, round trips on hypothesis-sampled rotations, NaN rows and gimbal lock.

Tolerances: every oracle here is a handful of double-precision trigonometric products, as is scipy's side, so
matrices and quaternions agree to a few ulp (~1e-15); 1e-12 leaves room for the norm of a 3x3 product. Angles
read back from a quaternion go through atan2/arcsin, which lose digits near |theta| = pi/2 (an error of
eps / cos(theta), 1.5e-14 at |theta| = 1.56); 1e-9 covers the sampled range.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from repro.core import rotations
from repro.core.dynamics import rotation_zyx
from repro.errors import ShapeError

EXACT = 1e-12
ANGLE = 1e-9


def rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def matrix(q):
    """Rotation matrix of a unit quaternion (w, x, y, z), written out (body to world)."""
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def rodrigues(v):
    """R = I + sin(t) K + (1 - cos(t)) K^2 for the rotation vector v = t k."""
    t = np.linalg.norm(v)
    if t == 0:
        return np.eye(3)
    k = v / t
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(t) * kx + (1 - np.cos(t)) * kx @ kx


def hamilton(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def conj(q):
    return q * np.array([1, -1, -1, -1])


angle = st.floats(-3.1, 3.1)
tilt = st.floats(-1.56, 1.56)
unit_quaternion = st.tuples(*[st.floats(-1, 1)] * 4).map(np.array).filter(lambda q: np.linalg.norm(q) > 0.1)


@settings(max_examples=200, deadline=None)
@given(angle, tilt, angle)
def test_zyx_quaternion_is_rz_ry_rx_and_reads_back(phi, theta, psi):
    q = rotations.quaternion_from_euler_zyx([phi, theta, psi])
    assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < EXACT
    np.testing.assert_allclose(matrix(q), rz(psi) @ ry(theta) @ rx(phi), atol=EXACT)
    np.testing.assert_allclose(matrix(q), rotation_zyx(phi, theta, psi), atol=EXACT)  # the model's own matrix
    np.testing.assert_allclose(rotations.euler_zyx_from_quaternion(q), [phi, theta, psi], atol=ANGLE)
    np.testing.assert_allclose(rotations.euler_zyx_from_quaternion(-3.0 * q), [phi, theta, psi], atol=ANGLE)


@settings(max_examples=200, deadline=None)
@given(unit_quaternion)
def test_zyx_angles_of_any_quaternion_rebuild_its_matrix(q):
    e = rotations.euler_zyx_from_quaternion(q)
    assert -np.pi / 2 - ANGLE <= e[1] <= np.pi / 2 + ANGLE
    # within 1e-7 rad of gimbal lock scipy treats theta as +-pi/2 and sets phi = 0 (the module docstring), which
    # moves the matrix by up to that much; elsewhere the angles rebuild it to rounding
    tol = EXACT if np.pi / 2 - abs(e[1]) > 1e-6 else 1e-6
    np.testing.assert_allclose(rz(e[2]) @ ry(e[1]) @ rx(e[0]), matrix(q / np.linalg.norm(q)), atol=tol)


@settings(max_examples=200, deadline=None)
@given(st.tuples(*[st.floats(-3, 3)] * 3).map(np.array))
def test_rotation_vector_matches_rodrigues_and_round_trips(v):
    q = rotations.quaternion_from_rotvec(v)
    np.testing.assert_allclose(matrix(q), rodrigues(v), atol=EXACT)
    np.testing.assert_allclose(rotations.quaternion_from_rotvec(np.rad2deg(v), degrees=True), q, atol=EXACT)
    back = rotations.rotvec_from_quaternion(q)
    if np.linalg.norm(v) < np.pi - 1e-6:  # angles in [0, pi): the rotation vector is unique
        np.testing.assert_allclose(back, v, atol=ANGLE)
    np.testing.assert_allclose(rodrigues(back), rodrigues(v), atol=EXACT)


def test_tiny_rotation_vectors_keep_their_digits():
    v = np.array([[1e-12, 0, 0], [0, 3e-9, 0], [0, 0, 0.0]])
    q = rotations.quaternion_from_rotvec(v)
    np.testing.assert_allclose(q[:, 1:], v / 2, rtol=1e-12, atol=0)  # sin(t/2) = t/2 to O(t^3)
    np.testing.assert_allclose(rotations.rotvec_from_quaternion(q), v, rtol=1e-12, atol=0)


@settings(max_examples=200, deadline=None)
@given(angle, angle, angle)
def test_xyz_quaternion_is_rx_ry_rz(a, b, c):
    q = rotations.quaternion_from_euler_xyz([a, b, c])
    np.testing.assert_allclose(matrix(q), rx(a) @ ry(b) @ rz(c), atol=EXACT)
    np.testing.assert_allclose(rotations.quaternion_from_euler_xyz(np.rad2deg([a, b, c]), degrees=True), q,
                               atol=EXACT)


@settings(max_examples=100, deadline=None)
@given(angle, tilt, angle)
def test_matrix_round_trip(phi, theta, psi):
    r = rz(psi) @ ry(theta) @ rx(phi)
    q = rotations.quaternion_from_matrix(r)
    np.testing.assert_allclose(matrix(q), r, atol=EXACT)
    np.testing.assert_allclose(rotations.matrix_from_quaternion(q), r, atol=EXACT)


@settings(max_examples=100, deadline=None)
@given(unit_quaternion)
def test_scalar_last_reordering_normalises_and_canonicalises(q):
    xyzw = 2.5 * np.array([q[1], q[2], q[3], q[0]])
    w = rotations.wxyz_from_xyzw(xyzw)
    expected = q / np.linalg.norm(q) * (1 if q[0] >= 0 else -1)
    assert w[0] >= 0
    if abs(q[0]) > 1e-9:  # at w = 0 the sign is a free choice
        np.testing.assert_allclose(w, expected, atol=EXACT)
    np.testing.assert_allclose(rotations.xyzw_from_wxyz(w)[[3, 0, 1, 2]], w, atol=EXACT)


@settings(max_examples=100, deadline=None)
@given(unit_quaternion, unit_quaternion)
def test_slerp_turns_at_constant_rate_about_one_axis_the_short_way(a, b):
    q0, q1 = a / np.linalg.norm(a), b / np.linalg.norm(b)
    tau = np.linspace(0, 1, 9)
    out = rotations.slerp(q0, q1, tau)
    rel = hamilton(conj(q0), q1)
    rel = rel if rel[0] >= 0 else -rel  # the shorter arc: |angle| <= pi
    total = 2 * np.arctan2(np.linalg.norm(rel[1:]), rel[0])
    for t, q in zip(tau, out, strict=True):
        step = hamilton(conj(q0), q)
        step = step if step[0] >= 0 else -step
        np.testing.assert_allclose(2 * np.arctan2(np.linalg.norm(step[1:]), step[0]), t * total, atol=ANGLE)
        if 1e-3 < total < np.pi - 1e-3 and t > 0:  # the same axis as the whole turn (at pi both ways are short)
            np.testing.assert_allclose(step[1:] / np.linalg.norm(step[1:]), rel[1:] / np.linalg.norm(rel[1:]),
                                       atol=1e-7)
    np.testing.assert_allclose(matrix(out[0]), matrix(q0), atol=EXACT)
    np.testing.assert_allclose(matrix(out[-1]), matrix(q1), atol=EXACT)


CONVERSIONS = [
    (rotations.quaternion_from_euler_zyx, 3),
    (rotations.euler_zyx_from_quaternion, 4),
    (rotations.quaternion_from_rotvec, 3),
    (rotations.rotvec_from_quaternion, 4),
    (rotations.quaternion_from_euler_xyz, 3),
    (rotations.wxyz_from_xyzw, 4),
    (rotations.xyzw_from_wxyz, 4),
    (rotations.matrix_from_quaternion, 4),
]


@pytest.mark.parametrize(("convert", "n"), CONVERSIONS)
def test_nan_rows_give_nan_rows_and_leave_the_others_alone(convert, n):
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (2, 5, n))
    a[0, 1, 0] = np.nan
    a[1, 3] = np.nan
    if n == 4:
        a[1, 4] = 0.0  # a zero quaternion is no rotation
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning, no exception
        out = convert(a)
    bad = np.zeros((2, 5), dtype=bool)
    bad[0, 1] = bad[1, 3] = True
    bad[1, 4] = n == 4
    assert out.shape[:2] == (2, 5)
    assert np.isnan(out[bad]).all()
    good = out[~bad]
    assert np.isfinite(good).all()
    np.testing.assert_array_equal(good, convert(a[~bad]))  # row by row: the NaN rows change nothing else


def test_matrix_with_nan_gives_nan_and_slerp_with_a_nan_end_gives_nan():
    m = np.stack([np.eye(3), np.full((3, 3), np.nan)])
    q = rotations.quaternion_from_matrix(m)
    np.testing.assert_array_equal(q[0], [1, 0, 0, 0])
    assert np.isnan(q[1]).all()
    assert np.isnan(rotations.slerp([np.nan, 0, 0, 1], [1, 0, 0, 0], [0.0, 0.5])).all()
    assert np.isnan(rotations.slerp([0, 0, 0, 0], [1, 0, 0, 0], [0.5])).all()
    out = rotations.slerp([1, 0, 0, 0], [0, 0, 0, 1], [0.5, np.nan, 1.5])
    assert np.isfinite(out[0]).all() and np.isnan(out[1:]).all()  # no extrapolation


@pytest.mark.parametrize("theta", [np.pi / 2, -np.pi / 2])
def test_gimbal_lock_rows_read_back_without_warning(theta):
    psi, phi = 0.7, -0.4
    q = rotations.quaternion_from_euler_zyx([[phi, theta, psi], [0.1, 0.2, 0.3]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        e = rotations.euler_zyx_from_quaternion(q)
    assert e[0, 0] == 0.0  # only psi -/+ phi is determined; phi is set to 0
    assert abs(e[0, 1] - theta) < 1e-7  # arcsin-like at the pole: sqrt(eps)
    np.testing.assert_allclose(rz(e[0, 2]) @ ry(e[0, 1]) @ rx(e[0, 0]), rz(psi) @ ry(theta) @ rx(phi), atol=1e-7)
    np.testing.assert_allclose(e[1], [0.1, 0.2, 0.3], atol=ANGLE)  # the other row is unaffected


def test_wrong_shapes_are_refused():
    with pytest.raises(ShapeError, match=r"expected shape \(\.\.\., 3\)"):
        rotations.quaternion_from_euler_zyx([1.0, 2.0])
    with pytest.raises(ShapeError, match=r"\(\.\.\., 4\)"):
        rotations.euler_zyx_from_quaternion(np.zeros((2, 3)))
    with pytest.raises(ShapeError, match=r"\(\.\.\., 3, 3\)"):
        rotations.quaternion_from_matrix(np.zeros((3, 2)))
    with pytest.raises(ShapeError, match="slerp"):
        rotations.slerp(np.zeros((2, 4)), [1, 0, 0, 0], [0.5])
