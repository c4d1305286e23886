"""Contact of the arm tip with rigid surfaces (issue #22; an addition to the paper).

The tip is a point; each surface (``layout.SURFACE_*`` rows of model[MODEL_SURFACES]: planes,
axis-aligned boxes, cylinders) gives the tip's signed distance phi (< 0 inside) and the
outward unit normal n there (``surface_gap``). In contact (penetration d = -phi > 0):

    f_n = max(k d^e (1 + 3/2 alpha d_dot), 0)      Hunt-Crossley, d_dot = -v . n
    f_t = -mu f_n v_t / sqrt(|v_t|^2 + v_s^2)      regularized Coulomb, v_t = v - (v . n) n

(Hunt & Crossley 1975; the 3/2 alpha of Marhefka & Orin 1999; ``params.ContactParams``),
f = f_n n + f_t in the world frame. The normal force never pulls (no adhesion); with alpha = 0
it is conservative, of potential k d^(e+1) / (e+1). The friction is the ground's regularized
law (``forces.ground_forces``): below mu f_n the tip creeps at |v_t| = v_s r / sqrt(1 - r^2),
r = |f_t| / (mu f_n), and slides above it.

The force acts at the tip through the exact tip Jacobian, as a tip force input does:
J_tip^T f = [f; Q^T (p x R^T f); J_p^T R^T f] (eqs. 27-28, ``forces.input_forces``), with the
tip at x + R p and moving at x_dot + R (omega x p + J_p q_dot), omega = Q phi_dot the body
rates; p and J_p (F_q, 3 x arm coordinates) are the one section's (``section``) or the modal
chain's (``modal``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .attitude import euler_frames
from .layout import (
    MODEL_SCALARS,
    MODEL_SURFACES,
    SCALAR_ARM_LENGTH,
    SCALAR_BASE_OFFSET,
    SURFACE_CENTER,
    SURFACE_DIRECTION,
    SURFACE_DISSIPATION,
    SURFACE_EXPONENT,
    SURFACE_FRICTION,
    SURFACE_HALF_LENGTH,
    SURFACE_HALF_SIZE,
    SURFACE_KIND,
    SURFACE_RADIUS,
    SURFACE_SLIP_SPEED,
    SURFACE_STIFFNESS,
)
from .section import tip_position_jacobian

#: the surface kinds' codes (``params.SURFACE_KINDS``' order)
PLANE, BOX, CYLINDER = 0.0, 1.0, 2.0
#: the contact outputs: world force (3, N), penetration (m, the deepest contact's), slip speed
#: (m/s, the deepest contact's tangential speed)
CONTACT_FORCE, CONTACT_PENETRATION, CONTACT_SLIP = 0, 3, 4
CONTACT_SIZE = CONTACT_SLIP + 1


@njit(cache=True)
def surface_gap(p, row):
    """(phi, n): the signed distance (m, < 0 inside) of the world point p from the surface of
    the ``SURFACE_*`` row, and the outward unit normal (3,) of the nearest face (inside only)."""
    kind = row[SURFACE_KIND]
    c = row[SURFACE_CENTER : SURFACE_CENTER + 3]
    a = row[SURFACE_DIRECTION : SURFACE_DIRECTION + 3]
    d = np.empty(3)
    for i in range(3):
        d[i] = p[i] - c[i]
    n = np.zeros(3)
    if kind == PLANE:
        for i in range(3):
            n[i] = a[i]
        return d[0] * a[0] + d[1] * a[1] + d[2] * a[2], n
    if kind == BOX:
        h = row[SURFACE_HALF_SIZE : SURFACE_HALF_SIZE + 3]
        face, phi, outside = 0, -math.inf, 0.0
        for i in range(3):
            q = abs(d[i]) - h[i]
            if q > phi:
                face, phi = i, q
            outside += max(q, 0.0) ** 2
        if phi >= 0.0:
            return math.sqrt(outside), n
        n[face] = 1.0 if d[face] >= 0.0 else -1.0
        return phi, n
    # CYLINDER
    s = d[0] * a[0] + d[1] * a[1] + d[2] * a[2]
    radial = np.empty(3)
    for i in range(3):
        radial[i] = d[i] - s * a[i]
    rho = math.sqrt(radial[0] ** 2 + radial[1] ** 2 + radial[2] ** 2)
    q_r, q_a = rho - row[SURFACE_RADIUS], abs(s) - row[SURFACE_HALF_LENGTH]
    if q_r >= 0.0 or q_a >= 0.0:
        return math.hypot(max(q_r, 0.0), max(q_a, 0.0)), n
    if q_a > q_r:  # nearer an end cap
        for i in range(3):
            n[i] = a[i] if s >= 0.0 else -a[i]
        return q_a, n
    if rho == 0.0:  # on the axis: any radial direction
        k = 0 if abs(a[0]) < 0.9 else 1
        n[k] = 1.0
        t = n[0] * a[0] + n[1] * a[1] + n[2] * a[2]
        for i in range(3):
            n[i] -= t * a[i]
        rho = math.sqrt(n[0] ** 2 + n[1] ** 2 + n[2] ** 2)
        for i in range(3):
            radial[i] = n[i]
    for i in range(3):
        n[i] = radial[i] / rho
    return q_r, n


@njit(cache=True)
def _penetration(p, v, row):
    """(depth, n, v . n, k depth^e) of the point at p moving at v in the surface of the
    ``SURFACE_*`` row (depth <= 0 and the rest unused out of contact)."""
    phi, n = surface_gap(p, row)
    if phi >= 0.0:
        return -phi, n, 0.0, 0.0
    depth = -phi
    vn = v[0] * n[0] + v[1] * n[1] + v[2] * n[2]
    return depth, n, vn, row[SURFACE_STIFFNESS] * depth ** row[SURFACE_EXPONENT]


@njit(cache=True)
def point_contact(p, v, surfaces):
    """The contact of a point at p (m, world) moving at v (m/s) with the surfaces (rows):
    an array laid out as ``CONTACT_*`` (world force, deepest penetration, its slip speed)."""
    out = np.zeros(CONTACT_SIZE)
    for j in range(surfaces.shape[0]):
        row = surfaces[j]
        depth, n, vn, spring = _penetration(p, v, row)
        if depth <= 0.0:
            continue
        fn = max(spring * (1.0 - 1.5 * row[SURFACE_DISSIPATION] * vn), 0.0)
        vt = np.empty(3)
        for i in range(3):
            vt[i] = v[i] - vn * n[i]
        speed = math.sqrt(vt[0] ** 2 + vt[1] ** 2 + vt[2] ** 2)
        vs = row[SURFACE_SLIP_SPEED]
        s = row[SURFACE_FRICTION] * fn / math.sqrt(speed * speed + vs * vs)
        for i in range(3):
            out[CONTACT_FORCE + i] += fn * n[i] - s * vt[i]
        if depth > out[CONTACT_PENETRATION]:
            out[CONTACT_PENETRATION] = depth
            out[CONTACT_SLIP] = speed
    return out


@njit(cache=True)
def _tip_motion(xi, xi_dot, R, Q, p, jp):
    """The tip's world position and velocity x_dot + R (omega x p + J_p q_dot), omega = Q phi_dot
    (R = R_q, Q of eq. 3 at xi, p (3,) and J_p (3, arm coordinates) the tip's in F_q)."""
    m = jp.shape[1]
    local = np.empty(3)  # omega x p + J_p q_dot, F_q
    w = (
        Q[0, 0] * xi_dot[3] + Q[0, 1] * xi_dot[4] + Q[0, 2] * xi_dot[5],
        Q[1, 0] * xi_dot[3] + Q[1, 1] * xi_dot[4] + Q[1, 2] * xi_dot[5],
        Q[2, 0] * xi_dot[3] + Q[2, 1] * xi_dot[4] + Q[2, 2] * xi_dot[5],
    )
    local[0] = w[1] * p[2] - w[2] * p[1]
    local[1] = w[2] * p[0] - w[0] * p[2]
    local[2] = w[0] * p[1] - w[1] * p[0]
    for i in range(3):
        for c in range(m):
            local[i] += jp[i, c] * xi_dot[6 + c]
    pos, vel = np.empty(3), np.empty(3)
    for i in range(3):
        pos[i] = xi[i] + R[i, 0] * p[0] + R[i, 1] * p[1] + R[i, 2] * p[2]
        vel[i] = xi_dot[i] + R[i, 0] * local[0] + R[i, 1] * local[1] + R[i, 2] * local[2]
    return pos, vel


@njit(cache=True)
def tip_contact(xi, xi_dot, R, Q, p, jp, surfaces, u):
    """The tip's contact (``point_contact``; R = R_q, Q of eq. 3 at xi, p (3,) and J_p
    (3, arm coordinates) the tip's in F_q). Adds J_tip^T f to the generalized forces u (n,)
    and returns the ``CONTACT_*`` array."""
    m = jp.shape[1]
    pos, vel = _tip_motion(xi, xi_dot, R, Q, p, jp)
    out = point_contact(pos, vel, surfaces)
    f = out[CONTACT_FORCE : CONTACT_FORCE + 3]
    if f[0] == 0.0 and f[1] == 0.0 and f[2] == 0.0:
        return out
    fb = np.empty(3)  # R^T f
    for i in range(3):
        fb[i] = R[0, i] * f[0] + R[1, i] * f[1] + R[2, i] * f[2]
    tau = (p[1] * fb[2] - p[2] * fb[1], p[2] * fb[0] - p[0] * fb[2], p[0] * fb[1] - p[1] * fb[0])
    for i in range(3):
        u[i] += f[i]  # R_q R_q^T f (eq. 27)
        u[3 + i] += Q[0, i] * tau[0] + Q[1, i] * tau[1] + Q[2, i] * tau[2]  # Q^T tau (eq. 28 corrected)
    for c in range(m):
        u[6 + c] += jp[0, c] * fb[0] + jp[1, c] * fb[1] + jp[2, c] * fb[2]
    return out


@njit(cache=True)
def tip_contact_matrices(xi, xi_dot, R, Q, p, jp, surfaces):
    """(K, D): J^T K_c J and J^T D_c J (n x n), the tip contact's stiffness and damping
    (``point_contact_matrices``) in the generalized coordinates, through the exact tip
    Jacobian J = [I, -R skew(p) Q, R J_p] (the tip's velocity J xi_dot, ``tip_contact``'s
    arguments); zeros out of contact."""
    m = jp.shape[1]
    n = 6 + m
    K = np.zeros((n, n))
    D = np.zeros((n, n))
    pos, vel = _tip_motion(xi, xi_dot, R, Q, p, jp)
    K_c, D_c = point_contact_matrices(pos, vel, surfaces)
    if K_c[0, 0] + K_c[1, 1] + K_c[2, 2] + D_c[0, 0] + D_c[1, 1] + D_c[2, 2] == 0.0:
        return K, D
    J = np.zeros((3, n))
    for i in range(3):
        J[i, i] = 1.0
        for c in range(3):  # -R skew(p) Q
            s0 = p[1] * Q[2, c] - p[2] * Q[1, c]
            s1 = p[2] * Q[0, c] - p[0] * Q[2, c]
            s2 = p[0] * Q[1, c] - p[1] * Q[0, c]
            J[i, 3 + c] = -(R[i, 0] * s0 + R[i, 1] * s1 + R[i, 2] * s2)
        for c in range(m):
            J[i, 6 + c] = R[i, 0] * jp[0, c] + R[i, 1] * jp[1, c] + R[i, 2] * jp[2, c]
    WJ = np.empty((3, n))
    for M, W in ((K, K_c), (D, D_c)):
        for a in range(3):
            for c in range(n):
                WJ[a, c] = W[a, 0] * J[0, c] + W[a, 1] * J[1, c] + W[a, 2] * J[2, c]
        for r in range(n):
            for c in range(n):
                M[r, c] = J[0, r] * WJ[0, c] + J[1, r] * WJ[1, c] + J[2, r] * WJ[2, c]
    return K, D


@njit(cache=True)
def section_tip_contact(xi, xi_dot, model, u):
    """:func:`tip_contact` of the one-section arm (its tip p, J_p: ``section._tip_position``)
    on the model's surfaces; adds to u (8,), returns the ``CONTACT_*`` array."""
    scalars = model[MODEL_SCALARS]
    p, jp0, jp1 = tip_position_jacobian(xi[6], xi[7], scalars[SCALAR_ARM_LENGTH], scalars[SCALAR_BASE_OFFSET])
    jp = np.empty((3, 2))
    for i in range(3):
        jp[i, 0], jp[i, 1] = jp0[i], jp1[i]
    R, Q, _ = euler_frames(xi, xi_dot)
    return tip_contact(xi, xi_dot, R, Q, np.array(p), jp, model[MODEL_SURFACES], u)


@njit(cache=True)
def point_contact_matrices(p, v, surfaces):
    """(K_c, D_c): the stiffness -df/dp and damping -df/dv (3 x 3, N/m and N s/m, world) of the
    contact force f of :func:`point_contact` at the point p moving at v, in their symmetric
    positive semi-definite part, for an implicit integrator's Newton matrix
    (``genalpha``): the Hunt-Crossley force's d f_n/d depth and 3/2 alpha k d^e along n n^T,
    the regularized friction's mu f_n / s (P - v_t v_t^T / s^2), s = sqrt(|v_t|^2 + v_s^2),
    P = I - n n^T (its exact velocity Jacobian at a fixed f_n). Left out: the friction's change
    with f_n (mu v_t / s times d f_n, not symmetric) and the turning of n on a box's edge or a
    cylinder (the normal's curvature). Zeros out of contact."""
    K = np.zeros((3, 3))
    D = np.zeros((3, 3))
    for j in range(surfaces.shape[0]):
        row = surfaces[j]
        depth, n, vn, spring = _penetration(p, v, row)
        if depth <= 0.0:
            continue
        e = row[SURFACE_EXPONENT]
        damping = 1.0 - 1.5 * row[SURFACE_DISSIPATION] * vn
        fn = spring * damping
        if fn <= 0.0:
            continue
        kn = max(e * spring / depth * damping, 0.0)  # d f_n / d depth
        dn = 1.5 * row[SURFACE_DISSIPATION] * spring  # -d f_n / d (v . n)
        vt = np.empty(3)
        for i in range(3):
            vt[i] = v[i] - vn * n[i]
        vs = row[SURFACE_SLIP_SPEED]
        s2 = vt[0] ** 2 + vt[1] ** 2 + vt[2] ** 2 + vs * vs
        c = row[SURFACE_FRICTION] * fn / math.sqrt(s2)
        for a in range(3):
            for b in range(3):
                nn = n[a] * n[b]
                K[a, b] += kn * nn
                D[a, b] += dn * nn + c * ((1.0 if a == b else 0.0) - nn - vt[a] * vt[b] / s2)
    return K, D


@njit(cache=True)
def approach_speed(p, v, reach, surfaces):
    """m/s: how fast the point at p moving at v (world) closes on the surfaces it touches or
    can reach within ``reach`` seconds: its speed along the normal into a surface it touches, or
    its whole speed toward one it is within |v| reach of (outside a box or a cylinder the
    normal is not known); 0 away from all of them. An implicit integrator's step-size control
    (``genalpha``: the penetration's change in a sub-step bounded)."""
    speed = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
    out = 0.0
    for j in range(surfaces.shape[0]):
        phi, n = surface_gap(p, surfaces[j])
        if phi < 0.0:
            out = max(out, abs(v[0] * n[0] + v[1] * n[1] + v[2] * n[2]))
        elif phi < speed * reach:
            out = max(out, speed)
    return out
