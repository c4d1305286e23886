import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

import reference as ref
from conftest import BENDING
from acms_fmu.model.kinematics import (
    MAX_BENDING,
    angles_from_bending,
    arm_section,
    bending_from_angles,
    curvature_functions,
    euler_rate_matrix,
    rotation_matrix,
    section_rotation,
    world_rate_matrix,
)


@pytest.mark.parametrize("x", [1e-3, 1e-2, 0.1, 0.5, 1.0, 2.0, math.pi, 5.0, 2 * math.pi, MAX_BENDING])
def test_series_match_closed_forms(x):
    c1, c1p, _, c2, c2p, _, c5, _, _ = curvature_functions(x * x)
    assert c1 == pytest.approx((1 - math.cos(x)) / x**2, rel=1e-10, abs=1e-15)
    assert c2 == pytest.approx(math.sin(x) / x, rel=1e-10, abs=1e-14)
    assert c5 == pytest.approx((x - math.sin(x)) / x**3, rel=1e-10, abs=1e-15)
    # the c3 and c4 of the literature are 2 dc1/dw and 2 dc2/dw
    if x >= 0.1:
        c3 = (x * math.sin(x) - 2 * (1 - math.cos(x))) / x**4
        c4 = (x * math.cos(x) - math.sin(x)) / x**3
    else:  # the closed forms cancel catastrophically here: Taylor series
        c3 = -1 / 12 + x**2 / 180 - x**4 / 6720
        c4 = -1 / 3 + x**2 / 30 - x**4 / 840
    assert 2 * c1p == pytest.approx(c3, rel=1e-6, abs=1e-12)
    assert 2 * c2p == pytest.approx(c4, rel=1e-8, abs=1e-13)


def test_series_limits_at_zero():
    c1, c1p, c1pp, c2, c2p, c2pp, c5, c5p, _ = curvature_functions(0.0)
    assert (c1, c2, c5) == (0.5, 1.0, 1 / 6)
    assert 2 * c1p == pytest.approx(-1 / 12) and 2 * c2p == pytest.approx(-1 / 3)
    assert c5p == pytest.approx(-1 / 120)


@given(st.floats(0.05, 10.0))
def test_series_derivatives_are_consistent(w):
    h = 1e-5 * max(w, 1)
    f = lambda v: np.array(curvature_functions(v))
    d = (f(w + h) - f(w - h)) / (2 * h)
    v = f(w)
    np.testing.assert_allclose(d[[0, 3, 6]], v[[1, 4, 7]], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(d[[1, 4]], v[[2, 5]], rtol=1e-5, atol=1e-11)


@given(BENDING, st.floats(-math.pi, math.pi), st.floats(0, 1))
def test_arm_section_against_classic_constant_curvature(theta, phi, sigma):
    l, off = 0.5, 0.02
    u = theta * np.array([math.cos(phi), math.sin(phi)])
    p, t, jp, jo = arm_section(u[0], u[1], sigma, l, off)
    np.testing.assert_allclose(p, ref.cc_point(theta, phi, sigma * l, l, off), atol=1e-14)
    Rs = ref.cc_rotation(theta, phi, sigma * l, l)
    np.testing.assert_allclose(section_rotation(u[0], u[1], sigma), Rs, atol=1e-14)
    np.testing.assert_allclose(t, Rs[:, 2], atol=1e-14)
    # tangent is the arc-length derivative of the backbone (unit speed)
    if 0.01 < sigma < 0.99:
        dp = ref.fd4(lambda e: ref.cc_point(theta, phi, sigma * l + e, l, off), 1e-4)
        np.testing.assert_allclose(dp, t, atol=1e-9)

    # Jacobians against finite differences of the independent formulas
    def point(uu):
        return ref.cc_point(math.hypot(*uu), math.atan2(uu[1], uu[0]), sigma * l, l, off)

    def frame(uu):
        return ref.cc_rotation(math.hypot(*uu), math.atan2(uu[1], uu[0]), sigma * l, l)

    for k in range(2):
        e = np.eye(2)[k]
        np.testing.assert_allclose(jp[:, k], ref.fd4(lambda h: point(u + h * e), 1e-4), atol=1e-9)
        Rd = ref.fd4(lambda h: frame(u + h * e), 1e-4)
        W = Rd @ Rs.T  # angular velocity (F_q) per unit u_k rate
        np.testing.assert_allclose(jo[:, k], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-8)


def test_straight_arm_hangs_down():
    p, t, jp, jo = arm_section(0.0, 0.0, 1.0, 0.5, 0.0)
    np.testing.assert_array_equal(p, [0, 0, -0.5])
    np.testing.assert_array_equal(t, [0, 0, -1])
    # bending toward +x moves the tip toward +x by l/2 per rad, and turns the tip about -y
    np.testing.assert_allclose(jp, [[0.25, 0], [0, 0.25], [0, 0]])
    np.testing.assert_allclose(jo, [[0, 1], [-1, 0], [0, 0]])


@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(-math.pi, math.pi))
def test_euler_matrices(roll, pitch, yaw):
    xi = np.array([0, 0, 0, roll, pitch, yaw, 0, 0])
    R = rotation_matrix(roll, pitch, yaw)
    np.testing.assert_allclose(R, ref.uav_rotation(xi), atol=1e-14)
    Q = euler_rate_matrix(roll, pitch)
    for k in range(3):
        e = np.zeros(8)
        e[3 + k] = 1.0
        np.testing.assert_allclose(Q[:, k], ref.body_rates(xi, e), atol=1e-9)
    np.testing.assert_allclose(world_rate_matrix(roll, pitch, yaw), R @ Q, atol=1e-15)


@given(
    st.floats(1e-3, 3.0), st.floats(-3.1, 3.1), st.floats(-2, 2), st.floats(-2, 2), st.floats(-5, 5), st.floats(-5, 5)
)
def test_chart_conversions(q1, q2, q1d, q2d, q1dd, q2dd):
    u, ud, udd = bending_from_angles(q1, q2, q1d, q2d, q1dd, q2dd)
    back = angles_from_bending(u[0], u[1], ud[0], ud[1])
    np.testing.assert_allclose(back, [q1, q2, q1d, q2d], rtol=1e-9, atol=1e-9)

    # derivatives along the path q(t) = q + t q_dot + t^2/2 q_ddot
    def path(t):
        return bending_from_angles(q1 + t * q1d + 0.5 * t * t * q1dd, q2 + t * q2d + 0.5 * t * t * q2dd)[0]

    np.testing.assert_allclose(ref.fd4(path, 1e-3), ud, atol=1e-8)
    np.testing.assert_allclose((path(1e-3) - 2 * path(0) + path(-1e-3)) / 1e-6, udd, atol=1e-4)


def test_straight_arm_conversion_is_defined():
    assert angles_from_bending(0.0, 0.0, 0.3, -0.4) == (0.0, 0.0, 0.5, 0.0)
    q1, q2, _, _ = angles_from_bending(1e-17, 3e-17)  # round-off, not a direction
    assert q2 == 0.0 and q1 < 1e-16


@given(BENDING, st.floats(-math.pi, math.pi), st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), st.floats(-3, 3))
def test_tip_frame_is_the_uav_rotation_times_the_section_frame(theta, phi, roll, pitch, yaw):
    from acms_fmu import ACMSModel

    model = ACMSModel()
    xi = np.array([0, 0, 0, roll, pitch, yaw, theta * math.cos(phi), theta * math.sin(phi)])
    expected = ref.uav_rotation(xi) @ ref.cc_rotation(theta, phi, 0.5, 0.5)
    np.testing.assert_allclose(model.tip_frame(xi), expected, atol=1e-13)


def test_rotation_quaternion_against_scipy_in_every_branch():
    """The one rotation-to-quaternion conversion (attitude and tip outputs) against scipy's,
    for random rotations and for half-turns about x, y and z (the three branches without a
    positive trace)."""
    from scipy.spatial.transform import Rotation

    from acms_fmu.model.kernels.attitude import rotation_quaternion

    rotations = list(Rotation.random(200, random_state=7)) + [
        Rotation.from_rotvec(0.999 * math.pi * np.eye(3)[i]) for i in range(3)
    ]
    for r in rotations:
        q = np.array(rotation_quaternion(np.ascontiguousarray(r.as_matrix())))
        x, y, z, w = r.as_quat()
        expected = np.array([w, x, y, z]) * (1.0 if w >= 0 else -1.0)
        assert q[0] >= 0.0 and np.max(np.abs(q - expected)) < 1e-14
