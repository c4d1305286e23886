"""Frame conversions against independent rotation arithmetic (scipy)."""

import math

import numpy as np
from hypothesis import given, strategies as st
from scipy.spatial.transform import Rotation

from acms_fmu.bridge.frames import (
    M_FRD_FLU,
    M_NED_ENU,
    enu_to_ned,
    euler_enu_flu_to_ned_frd,
    flu_to_frd,
    geodetic_from_enu,
    ned_to_enu,
    quat_enu_flu_to_ned_frd,
    quat_ned_frd_to_enu_flu,
)

angles = st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(-math.pi, math.pi))


def scipy_quat(R):
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    q = np.array([w, x, y, z])
    return q if q[0] >= 0 else -q


@given(angles, st.lists(st.floats(-10, 10), min_size=3, max_size=3))
def test_quaternion_matches_matrix_conversion(ang, v):
    roll, pitch, yaw = ang
    R_enu_flu = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    R_ned_frd = M_NED_ENU @ R_enu_flu @ M_FRD_FLU.T
    q_enu = scipy_quat(R_enu_flu)
    q_ned = quat_enu_flu_to_ned_frd(q_enu)
    np.testing.assert_allclose(q_ned, scipy_quat(R_ned_frd), atol=1e-12)
    np.testing.assert_allclose(quat_ned_frd_to_enu_flu(q_ned), q_enu, atol=1e-12)
    # a body vector expressed in the world agrees in both conventions
    v = np.asarray(v)
    np.testing.assert_allclose(enu_to_ned(R_enu_flu @ v), R_ned_frd @ flu_to_frd(v), atol=1e-12)
    # Euler angles: the NED/FRD ones rebuild the same rotation
    r2, p2, y2 = euler_enu_flu_to_ned_frd(roll, pitch, yaw)
    np.testing.assert_allclose(Rotation.from_euler("ZYX", [y2, p2, r2]).as_matrix(), R_ned_frd, atol=1e-12)


def test_vectors_and_involutions():
    np.testing.assert_array_equal(enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_array_equal(flu_to_frd([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    v = np.random.default_rng(0).normal(size=(5, 3))
    np.testing.assert_array_equal(ned_to_enu(enu_to_ned(v)), v)
    # level, facing east in ENU (yaw 0) is facing east in NED: yaw_ned = 90 deg
    assert euler_enu_flu_to_ned_frd(0.0, 0.0, 0.0)[2] == math.pi / 2
    np.testing.assert_allclose(quat_enu_flu_to_ned_frd([1, 0, 0, 0]), scipy_quat(M_NED_ENU @ M_FRD_FLU.T), atol=1e-15)


def test_geodetic_flat_earth():
    lat, lon, alt = geodetic_from_enu(0.0, 1000.0, 5.0, 47.0, 8.0, 400.0)
    assert math.isclose(lat - 47.0, math.degrees(1000.0 / 6371000.0), rel_tol=1e-9) and lon == 8.0 and alt == 405.0
    lat, lon, _ = geodetic_from_enu(1000.0, 0.0, 0.0, 60.0, 8.0, 0.0)
    assert math.isclose(lon - 8.0, 2 * math.degrees(1000.0 / 6371000.0), rel_tol=1e-12)  # cos 60 = 1/2
