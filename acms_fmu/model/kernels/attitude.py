"""The multirotor's attitude (eqs. 1-3): R_q, Q and Q_dot of the Euler angles, the one
rotation-to-quaternion conversion and the one angle-wrapping convention of the package."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import angles


@njit(cache=True, inline="always")
def euler_frames(xi, xi_dot):
    """R_q, Q, omega^q = Q phi_dot and Q_dot phi_dot, Q_dot."""
    r, p, y = xi[3], xi[4], xi[5]
    rd, pd = xi_dot[3], xi_dot[4]
    cr, sr = math.cos(r), math.sin(r)
    cp, sp = math.cos(p), math.sin(p)
    cy, sy = math.cos(y), math.sin(y)
    R = np.empty((3, 3))
    R[0, 0] = cy * cp
    R[0, 1] = cy * sp * sr - sy * cr
    R[0, 2] = cy * sp * cr + sy * sr
    R[1, 0] = sy * cp
    R[1, 1] = sy * sp * sr + cy * cr
    R[1, 2] = sy * sp * cr - cy * sr
    R[2, 0] = -sp
    R[2, 1] = cp * sr
    R[2, 2] = cp * cr
    Q = np.zeros((3, 3))
    Q[0, 0] = 1.0
    Q[0, 2] = -sp
    Q[1, 1] = cr
    Q[1, 2] = sr * cp
    Q[2, 1] = -sr
    Q[2, 2] = cr * cp
    Qd = np.zeros((3, 3))
    Qd[0, 2] = -cp * pd
    Qd[1, 1] = -sr * rd
    Qd[1, 2] = cr * cp * rd - sr * sp * pd
    Qd[2, 1] = -cr * rd
    Qd[2, 2] = -sr * cp * rd - cr * sp * pd
    return R, Q, Qd


@njit(cache=True, inline="always")
def body_airspeed(R, xi_dot, wind):
    """The UAV's airspeed in F_q (m/s, 3-tuple), R_q^T (p_q_dot - wind), for the wind (world,
    m/s, 3 numbers) and R_q of ``euler_frames``."""
    rel = (xi_dot[0] - wind[0], xi_dot[1] - wind[1], xi_dot[2] - wind[2])
    return (
        R[0, 0] * rel[0] + R[1, 0] * rel[1] + R[2, 0] * rel[2],
        R[0, 1] * rel[0] + R[1, 1] * rel[1] + R[2, 1] * rel[2],
        R[0, 2] * rel[0] + R[1, 2] * rel[1] + R[2, 2] * rel[2],
    )


@njit(cache=True)
def rotation_quaternion(R):
    """The unit quaternion (w, x, y, z), w >= 0, of the rotation matrix R (3, 3): Shepperd's
    method, from the trace when it is positive, else from the largest diagonal term (no division
    by a small number at any angle). The plant's attitude and its arm tip's orientation."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        qw, qx, qy, qz = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        qw, qx, qy, qz = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        qw, qx, qy, qz = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        qw, qx, qy, qz = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    if qw < 0.0:
        return -qw, -qx, -qy, -qz
    return qw, qx, qy, qz


#: An angle (rad; a float or an array) wrapped to (-pi, pi], the range of atan2: the one
#: wrapping convention of the package (controller errors, reports), compiled
wrap_angle = njit(cache=True)(angles.wrap_angle)
