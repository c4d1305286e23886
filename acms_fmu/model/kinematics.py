"""Kinematics of the UAV (Euler angles) and of the constant-curvature arm.

Conventions (docs/options.md, "Conventions"): world ENU, body FLU,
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

(the functions often called c3 and c4 are 2 dc1/dw and 2 dc2/dw). The series are summed to machine
precision for bending angles up to ``MAX_BENDING`` (3 pi).
"""

from __future__ import annotations

import math

import numpy as np

from .kernels.section import MAX_BENDING, STRAIGHT_ARM as STRAIGHT, arm_section, curvature_functions, section_rotation

__all__ = [
    "MAX_BENDING",
    "STRAIGHT",
    "arm_section",
    "curvature_functions",
    "section_rotation",
    "rotation_matrix",
    "euler_rate_matrix",
    "world_rate_matrix",
    "bending_from_angles",
    "angles_from_bending",
]


# --- UAV attitude (numpy; the compiled dynamics has its own inline copies) --------------


def rotation_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R_q = Rz(yaw) Ry(pitch) Rx(roll): body FLU to world ENU."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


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
