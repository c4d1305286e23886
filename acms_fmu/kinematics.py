"""Kinematics of the UAV (Euler angles) and of the constant-curvature arm.

Conventions (``../shared/reference/model.md``): world ENU, body FLU,
R_q = Rz(yaw) Ry(pitch) Rx(roll); body rates omega^q = Q phi_dot (eq. 3).

The arm is described in the bending-vector chart u = (ux, uy) = theta (cos phi, sin phi),
which is smooth at the straight arm theta = 0. With sigma = s / l and
w = (sigma theta)^2, all the arm's kinematics is written through power series in w,
so there is no branch and no division at theta = 0:

    c1(w) = (1 - cos x) / x^2,  c2(w) = sin x / x,  c5(w) = (x - sin x) / x^3,  x^2 = w

    p(s)  = l [sigma^2 c1 ux, sigma^2 c1 uy, -sigma c2]                  (position in F_q)
    t(s)  = [sigma c2 ux, sigma c2 uy, -(1 - w c1)]                       (unit tangent)
    R_s   = expm(skew(v)) R0,  v = sigma (uy, -ux, 0),  R0 = diag(1, -1, -1)
    J_p   = dp/du,  J_o = sigma (I + c1 K + c5 K^2) P,  K = skew(v),  P = [[0,1],[-1,0],[0,0]]

(model.md's c3 and c4 are 2 dc1/dw and 2 dc2/dw). The series are summed to machine
precision for bending angles up to ``MAX_BENDING`` (3 pi).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Largest bending angle theta (rad) for which the series are accurate to ~1e-13.
MAX_BENDING = 3.0 * math.pi

#: Bending angle (rad) below which the arm counts as straight and q2 is reported as 0.
STRAIGHT = 1e-9

_N_TERMS = 30  # enough for w = (3 pi)^2: the last term is below 1e-19


def _series(offset: int) -> np.ndarray:
    """Coefficients of sum_k (-1)^k w^k / (2k + offset)!."""
    return np.array([(-1.0) ** k / math.factorial(2 * k + offset) for k in range(_N_TERMS)])


_C1 = _series(2)  # (1 - cos x) / x^2
_C2 = _series(1)  # sin x / x
_C5 = _series(3)  # (x - sin x) / x^3


@njit(cache=True, inline="always")
def _horner2(c, w):
    """Value, first and second derivative in w of sum_k c[k] w^k."""
    n = c.shape[0]
    f = c[n - 1]
    d1 = 0.0
    d2 = 0.0
    for k in range(n - 2, -1, -1):
        d2 = d2 * w + d1
        d1 = d1 * w + f
        f = f * w + c[k]
    return f, d1, 2.0 * d2


@njit(cache=True)
def curvature_functions(w):
    """(c1, c1', c1'', c2, c2', c2'', c5, c5', c5'') at w = x^2; primes are d/dw."""
    c1, c1p, c1pp = _horner2(_C1, w)
    c2, c2p, c2pp = _horner2(_C2, w)
    c5, c5p, c5pp = _horner2(_C5, w)
    return c1, c1p, c1pp, c2, c2p, c2pp, c5, c5p, c5pp


@njit(cache=True)
def arm_section(ux, uy, sigma, length, offset):
    """Position p (3), tangent t (3), J_p (3x2) and J_o (3x2) of the section s = sigma l, in F_q.

    ``offset`` moves the arm base down along -Z_q (m).
    """
    a = sigma
    a2 = a * a
    w = a2 * (ux * ux + uy * uy)
    c1, c1p, _, c2, c2p, _, c5, _, _ = curvature_functions(w)
    p = np.empty(3)
    p[0] = length * a2 * c1 * ux
    p[1] = length * a2 * c1 * uy
    p[2] = -length * a * c2 - offset
    t = np.empty(3)
    t[0] = a * c2 * ux
    t[1] = a * c2 * uy
    t[2] = -(1.0 - w * c1)
    u = (ux, uy)
    jp = np.empty((3, 2))
    for k in range(2):
        for i in range(2):
            jp[i, k] = length * a2 * ((c1 if i == k else 0.0) + 2.0 * a2 * c1p * u[i] * u[k])
        jp[2, k] = -2.0 * length * a * a2 * c2p * u[k]
    jo = _orientation_jacobian(ux, uy, a, c1, c5)
    return p, t, jp, jo


@njit(cache=True, inline="always")
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def _orientation_jacobian(ux, uy, a, c1, c5):
    # J_o e_k = a (y + c1 v x y + c5 v x (v x y)) with y = P e_k, v = a (uy, -ux, 0)
    v0, v1, v2 = a * uy, -a * ux, 0.0
    jo = np.empty((3, 2))
    for k in range(2):
        y0, y1, y2 = (0.0, -1.0, 0.0) if k == 0 else (1.0, 0.0, 0.0)
        q0, q1, q2 = _cross(v0, v1, v2, y0, y1, y2)
        r0, r1, r2 = _cross(v0, v1, v2, q0, q1, q2)
        jo[0, k] = a * (y0 + c1 * q0 + c5 * r0)
        jo[1, k] = a * (y1 + c1 * q1 + c5 * r1)
        jo[2, k] = a * (y2 + c1 * q2 + c5 * r2)
    return jo


@njit(cache=True)
def section_rotation(ux, uy, sigma):
    """R_s^q = expm(skew(v)) R0 of the section s = sigma l (columns n_s, b_s, t_s; eq. 7)."""
    w = sigma * sigma * (ux * ux + uy * uy)
    c1, _, _, c2, _, _, _, _, _ = curvature_functions(w)
    v = np.array([sigma * uy, -sigma * ux, 0.0])
    k = np.zeros((3, 3))
    k[0, 1], k[0, 2], k[1, 2] = -v[2], v[1], -v[0]
    k[1, 0], k[2, 0], k[2, 1] = v[2], -v[1], v[0]
    e = np.eye(3) + c2 * k + c1 * (k @ k)
    r0 = np.diag(np.array([1.0, -1.0, -1.0]))
    return e @ r0


# --- UAV attitude (numpy; the compiled dynamics has its own inline copies) --------------

def rotation_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R_q = Rz(yaw) Ry(pitch) Rx(roll): body FLU to world ENU."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def euler_rate_matrix(roll: float, pitch: float) -> np.ndarray:
    """Q of eq. 3: body rates omega^q = Q [roll_dot, pitch_dot, yaw_dot]."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    return np.array([[1.0, 0.0, -sp], [0.0, cr, sr * cp], [0.0, -sr, cr * cp]])


def world_rate_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """T_q of eq. 2: world rates omega = T_q phi_dot = R_q Q phi_dot."""
    return rotation_matrix(roll, pitch, yaw) @ euler_rate_matrix(roll, pitch)


# --- chart conversions ----------------------------------------------------------------

def bending_from_angles(q1, q2, q1_dot=0.0, q2_dot=0.0, q1_ddot=0.0, q2_ddot=0.0):
    """Paper's (q1 = theta, q2 = phi) and derivatives -> (u, u_dot, u_ddot), each (2,)."""
    c, s = math.cos(q2), math.sin(q2)
    e = np.array([c, s])  # radial direction
    n = np.array([-s, c])  # its derivative d e / d q2
    u = q1 * e
    u_dot = q1_dot * e + q1 * q2_dot * n
    u_ddot = (q1_ddot - q1 * q2_dot**2) * e + (2.0 * q1_dot * q2_dot + q1 * q2_ddot) * n
    return u, u_dot, u_ddot


def angles_from_bending(ux, uy, ux_dot=0.0, uy_dot=0.0):
    """(ux, uy) and rates -> (q1, q2, q1_dot, q2_dot); q2 in (-pi, pi].

    At the straight arm q2 is undefined: below ``STRAIGHT`` rad of bending (round-off
    level) it is reported as 0 and q2_dot as 0.
    """
    q1 = math.hypot(ux, uy)
    if q1 < STRAIGHT:
        return q1, 0.0, math.hypot(ux_dot, uy_dot), 0.0
    q2 = math.atan2(uy, ux)
    q1_dot = (ux * ux_dot + uy * uy_dot) / q1
    q2_dot = (ux * uy_dot - uy * ux_dot) / (q1 * q1)
    return q1, q2, q1_dot, q2_dot
