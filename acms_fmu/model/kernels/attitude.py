"""The multirotor's attitude (eqs. 1-3): R_q, Q and Q_dot of the Euler angles, and the one
angle-wrapping convention of the package."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _euler(xi, xi_dot):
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


@njit(cache=True)
def wrap_angle(a):
    """An angle (rad; a float or an array) wrapped to (-pi, pi], the range of atan2: the one
    wrapping convention of the package (controller errors, reports)."""
    return -((-a + math.pi) % (2.0 * math.pi) - math.pi)
