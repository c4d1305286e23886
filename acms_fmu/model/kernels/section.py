"""The constant-curvature arm section (eqs. 6-8; eq. 8 corrected: the exact J_o; see
``kinematics`` for the formulas): the curvature series, a point's position, rotation and
Jacobians at s = sigma l, and the bending end stop (at arm.max_bending) along |u|."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .linalg import cross


#: Bending angle (rad) below which the arm counts as straight and q2 is reported as 0.
STRAIGHT_ARM = 1e-9

#: Largest bending angle theta (rad) for which the series are accurate to ~1e-13.
MAX_BENDING = 3.0 * math.pi

_N_TERMS = 30  # enough for w = (3 pi)^2: the last term is below 1e-19


def _series(offset: int) -> np.ndarray:
    """Coefficients of sum_k (-1)^k w^k / (2k + offset)!."""
    return np.array([(-1.0) ** k / math.factorial(2 * k + offset) for k in range(_N_TERMS)])


_C1 = _series(2)  # (1 - cos x) / x^2
_C2 = _series(1)  # sin x / x
_C5 = _series(3)  # (x - sin x) / x^3


@njit(cache=True)
def _terms(w):
    """Series terms that reach machine precision at w (the tail is below 1e-25 relative):
    16 up to bending 2.5 rad, 24 up to 6.3 rad, all 30 beyond."""
    if w < 6.5:
        return 16
    if w < 40.0:
        return 24
    return _N_TERMS


@njit(cache=True)
def _horner2(c, w, n):
    """Value, first and second derivative in w of sum_{k < n} c[k] w^k."""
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
    n = _terms(w)
    c1, c1p, c1pp = _horner2(_C1, w, n)
    c2, c2p, c2pp = _horner2(_C2, w, n)
    c5, c5p, c5pp = _horner2(_C5, w, n)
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


@njit(cache=True)
def _cross6(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def _orientation_jacobian(ux, uy, a, c1, c5):
    # J_o e_k = a (y + c1 v x y + c5 v x (v x y)) with y = P e_k, v = a (uy, -ux, 0)
    v0, v1, v2 = a * uy, -a * ux, 0.0
    jo = np.empty((3, 2))
    for k in range(2):
        y0, y1, y2 = (0.0, -1.0, 0.0) if k == 0 else (1.0, 0.0, 0.0)
        q0, q1, q2 = _cross6(v0, v1, v2, y0, y1, y2)
        r0, r1, r2 = _cross6(v0, v1, v2, q0, q1, q2)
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


@njit(cache=True, inline="always")
def section_position_jacobian(ux, uy, a, length, offset, c1, c1p, c2, c2p):
    """p and the columns of J_p of the section s = a l (F_q, 3-tuples), from the curvature
    functions c1, c2 and their derivatives at w = a^2 |u|^2."""
    a2 = a * a
    la2 = length * a2
    p = (la2 * c1 * ux, la2 * c1 * uy, -length * a * c2 - offset)
    # J_p[i, k] = l a^2 (c1 delta_ik + 2 a^2 c1' u_i u_k),  J_p[2, k] = -2 l a^3 c2' u_k
    f = 2.0 * a2 * c1p
    z = -2.0 * length * a * a2 * c2p
    jp0 = (la2 * (c1 + f * ux * ux), la2 * f * uy * ux, z * ux)
    jp1 = (la2 * f * ux * uy, la2 * (c1 + f * uy * uy), z * uy)
    return p, jp0, jp1


@njit(cache=True, inline="always")
def cross_flow_drag(c, v, t):
    """The drag (N, 3-tuple) on a piece of backbone with tangent t moving at v relative to the
    air: -c |v_n| v_n with v_n the part of v normal to t and c = rho/2 C_d d w (kg/m: the
    piece's length w, ``layout.MODEL_BODY_DRAG``); a cylinder in cross-flow (docs/model.md 5.6)."""
    along = v[0] * t[0] + v[1] * t[1] + v[2] * t[2]
    vn = (v[0] - along * t[0], v[1] - along * t[1], v[2] - along * t[2])
    s = -c * math.sqrt(vn[0] * vn[0] + vn[1] * vn[1] + vn[2] * vn[2])
    return s * vn[0], s * vn[1], s * vn[2]


@njit(cache=True)
def tip_position_jacobian(ux, uy, length, offset):
    """Tip position p and the columns of J_p (the section s = l, F_q 3-tuples): all that the
    tip force and the tip outputs need of :func:`section_kinematics`."""
    c1, c1p, _, c2, c2p, _, _, _, _ = curvature_functions(ux * ux + uy * uy)
    return section_position_jacobian(ux, uy, 1.0, length, offset, c1, c1p, c2, c2p)


@njit(cache=True, inline="always")
def section_kinematics(ux, uy, uxd, uyd, a, length, offset):
    """Arm section at s = a l, all in F_q, as 3-tuples: p, t, the columns of J_p, J_o and
    of their time derivatives J_p_dot, J_o_dot (the constant-curvature formulas)."""
    a2 = a * a
    w = a2 * (ux * ux + uy * uy)
    d = ux * uxd + uy * uyd
    c1, c1p, c1pp, c2, c2p, c2pp, c5, c5p, _ = curvature_functions(w)
    wd = 2.0 * a2 * d
    la2 = length * a2
    p, jp0, jp1 = section_position_jacobian(ux, uy, a, length, offset, c1, c1p, c2, c2p)
    t = (a * c2 * ux, a * c2 * uy, -(1.0 - w * c1))
    # time derivatives (w_dot = 2 a^2 u.u_dot)
    g1 = 2.0 * a2 * la2
    e2 = 2.0 * a2 * c1pp * d
    zz = -2.0 * length * a * a2
    jpd0 = (
        g1 * (c1p * d + e2 * ux * ux + c1p * 2.0 * uxd * ux),
        g1 * (e2 * uy * ux + c1p * (uyd * ux + uy * uxd)),
        zz * (2.0 * a2 * c2pp * d * ux + c2p * uxd),
    )
    jpd1 = (
        g1 * (e2 * ux * uy + c1p * (uxd * uy + ux * uyd)),
        g1 * (c1p * d + e2 * uy * uy + c1p * 2.0 * uyd * uy),
        zz * (2.0 * a2 * c2pp * d * uy + c2p * uyd),
    )
    # J_o e_k = a (y + c1 v x y + c5 v x (v x y)), y = P e_k, v = a P u
    v = (a * uy, -a * ux, 0.0)
    vd = (a * uyd, -a * uxd, 0.0)
    c1d = c1p * wd
    c5d = c5p * wd
    y0 = (0.0, -1.0, 0.0)
    y1 = (1.0, 0.0, 0.0)
    jo0, jod0 = _jo_column(a, v, vd, y0, c1, c5, c1d, c5d)
    jo1, jod1 = _jo_column(a, v, vd, y1, c1, c5, c1d, c5d)
    return p, t, jp0, jp1, jo0, jo1, jpd0, jpd1, jod0, jod1


@njit(cache=True)
def _jo_column(a, v, vd, y, c1, c5, c1d, c5d):
    vy = cross(v, y)
    vvy = cross(v, vy)
    vdy = cross(vd, y)
    col = (
        a * (y[0] + c1 * vy[0] + c5 * vvy[0]),
        a * (y[1] + c1 * vy[1] + c5 * vvy[1]),
        a * (y[2] + c1 * vy[2] + c5 * vvy[2]),
    )
    s1 = cross(vd, vy)
    s2 = cross(v, vdy)
    cold = (
        a * (c1d * vy[0] + c1 * vdy[0] + c5d * vvy[0] + c5 * (s1[0] + s2[0])),
        a * (c1d * vy[1] + c1 * vdy[1] + c5d * vvy[1] + c5 * (s1[1] + s2[1])),
        a * (c1d * vy[2] + c1 * vdy[2] + c5d * vvy[2] + c5 * (s1[2] + s2[2])),
    )
    return col, cold


@njit(cache=True)
def stop_penetration(ux, uy, stop_angle):
    """(d, nx, ny): how far (rad) the bending theta = |u| is past the end stop at
    ``stop_angle``, d = theta - stop_angle (<= 0 short of it), and the bending direction
    n = u / theta = d theta / du along which the stop pushes back (0 for the straight arm)."""
    theta = math.hypot(ux, uy)
    if theta == 0.0:
        return -stop_angle, 0.0, 0.0
    return theta - stop_angle, ux / theta, uy / theta


@njit(cache=True)
def stop_dissipation(d, rate, k_s, c_s):
    """The end stop's dissipative force (N m, along +theta; to subtract) at penetration d > 0
    (rad) and penetration rate (rad/s): the damper c_s rate, except that the stop only ever
    pushes (as the ground's feet: a tendon against its spool cannot pull the arm back in), so
    the spring k_s d and the damper together never go below zero."""
    f = c_s * rate
    if k_s * d + f < 0.0:
        f = -k_s * d
    return f
