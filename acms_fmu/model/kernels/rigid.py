"""The body sums of the one-section model: B, C and G of eq. 24 (eqs. 19, 20-26) and its
acceleration.

The ACMS is a set of rigid bodies: the UAV, the backbone sampled at Gauss-Legendre
nodes (mass rho A w_i, section inertia rho I_s w_i diag(1, 1, 2)) and the disks (thin
disks at s = j l / n). Each body's world velocity is v = J xi_dot, its angular velocity
omega = J_w xi_dot. Then (eqs. 19, 24-26)

    B = sum m J^T J + J_w^T I_w J_w
    C = sum m J^T J_dot + J_w^T (I_w J_w_dot + skew(omega) I_w J_w)

which is the Kane / Newton-Euler factorization of the Coriolis matrix: C xi_dot equals
the Christoffel form of eq. 26 and B_dot - 2C is skew-symmetric. All body quantities are
taken in F_q components; with W = blkdiag(R_q^T, Q, I_2) the local Jacobians are
L = [I, -skew(p), J_p] and L_w = [0, I, J_o], and J = R_q L W.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .attitude import body_airspeed, euler_frames
from .layout import (
    MODEL_BODY_DRAG,
    MODEL_BODY_INERTIA_AXIAL,
    MODEL_BODY_INERTIA_TRANSVERSE,
    MODEL_BODY_MASS,
    MODEL_BODY_SIGMA,
    MODEL_SCALARS,
    MODEL_UAV_INERTIA,
    SCALAR_ARM_LENGTH,
    SCALAR_BASE_OFFSET,
    SCALAR_BENDING_DAMPING,
    SCALAR_BENDING_STIFFNESS,
    SCALAR_GRAVITY,
    SCALAR_STOP_ANGLE,
    SCALAR_STOP_DAMPING,
    SCALAR_STOP_STIFFNESS,
    SCALAR_UAV_MASS,
)
from .linalg import add, axpy, comb, cross, dot, inertia_mul, matvec3, cholesky_solve
from .section import cross_flow_drag, section_kinematics, stop_dissipation, stop_penetration


@njit(cache=True)
def _add_body_force(out, p, jp0, jp1, jo0, jo1, f, tau):
    """out += L^T f + L_w^T tau (nu coordinates) for a force f and torque tau on an arm body
    at p, with L = [I, -skew(p), J_p] and L_w = [0, I, J_o] (F_q components)."""
    pxf = cross(p, f)
    for i in range(3):
        out[i] += f[i]
        out[3 + i] += pxf[i] + tau[i]
    out[6] += dot(jp0, f) + dot(jo0, tau)
    out[7] += dot(jp1, f) + dot(jo1, tau)


# Three sums over the same bodies, one per use, so that each FMU compiles only the one it
# calls (the plant the bias, the controller the product C_half v; each takes seconds to
# compile on a cold cache): :func:`_mass_bias_gravity`, :func:`mass_gravity_coriolis_times`
# and :func:`_coriolis_half`. All sums are in F_q components and nu coordinates.


@njit(cache=True, inline="always")
def _frame_rates(xi, xi_dot, model):
    """R_q, Q, Q_dot, the body rates omega^q = Q phi_dot, Q_dot phi_dot and gravity in F_q
    (R_q^T g e3): what every body sum starts from."""
    g = model[MODEL_SCALARS][SCALAR_GRAVITY]
    R, Q, Qd = euler_frames(xi, xi_dot)
    phid = (xi_dot[3], xi_dot[4], xi_dot[5])
    gb = (g * R[2, 0], g * R[2, 1], g * R[2, 2])
    return R, Q, Qd, matvec3(Q, phid), matvec3(Qd, phid), gb


@njit(cache=True, inline="always")
def _arm_body(model, b, xi, xi_dot, wb):
    """Arm body b: its mass m, transverse inertia ti, axial minus transverse inertia di, its
    section (see :func:`section_kinematics`) and its velocity pd, arm and total angular velocity wr, ws."""
    scalars = model[MODEL_SCALARS]
    m, ti = model[MODEL_BODY_MASS][b], model[MODEL_BODY_INERTIA_TRANSVERSE][b]
    di = model[MODEL_BODY_INERTIA_AXIAL][b] - ti
    uxd, uyd = xi_dot[6], xi_dot[7]
    sec = section_kinematics(
        xi[6], xi[7], uxd, uyd, model[MODEL_BODY_SIGMA][b], scalars[SCALAR_ARM_LENGTH], scalars[SCALAR_BASE_OFFSET]
    )
    _, _, jp0, jp1, jo0, jo1, _, _, _, _ = sec
    pd = comb(uxd, jp0, uyd, jp1)
    wr = comb(uxd, jo0, uyd, jo1)
    return m, ti, di, sec, pd, wr, add(wb, wr)


@njit(cache=True, inline="always")
def _uav_mass_gravity(model, gb):
    """M_b and G_nu of the UAV alone (the arm's bodies are added by :func:`_add_body_mass_gravity`)."""
    m_q, Iq = model[MODEL_SCALARS][SCALAR_UAV_MASS], model[MODEL_UAV_INERTIA]
    M = np.zeros((8, 8))
    G = np.zeros(8)
    for i in range(3):
        M[i, i] += m_q
        G[i] += m_q * gb[i]
        for j in range(3):
            M[3 + i, 3 + j] += Iq[i, j]
    return M, G


@njit(cache=True, inline="always")
def _add_body_mass_gravity(M, G, m, ti, di, p, t, jp0, jp1, jo0, jo1, gb):
    """Adds one arm body's rotational and arm blocks to M_b (upper triangle) and its gravity
    moments to G_nu; the translational blocks wait for :func:`_add_arm_translation`."""
    pxg = cross(p, gb)
    for i in range(3):
        G[3 + i] += m * pxg[i]
    G[6] += m * dot(jp0, gb)
    G[7] += m * dot(jp1, gb)
    pp = dot(p, p)
    for i in range(3):
        for j in range(i, 3):
            M[3 + i, 3 + j] += m * ((pp if i == j else 0.0) - p[i] * p[j]) + di * t[i] * t[j] + (ti if i == j else 0.0)
    ibjo0 = inertia_mul(ti, di, t, jo0)
    ibjo1 = inertia_mul(ti, di, t, jo1)
    pxj0 = cross(p, jp0)
    pxj1 = cross(p, jp1)
    for i in range(3):
        M[i, 6] += m * jp0[i]
        M[i, 7] += m * jp1[i]
        M[3 + i, 6] += m * pxj0[i] + ibjo0[i]
        M[3 + i, 7] += m * pxj1[i] + ibjo1[i]
    M[6, 6] += m * dot(jp0, jp0) + dot(jo0, ibjo0)
    M[6, 7] += m * dot(jp0, jp1) + dot(jo0, ibjo1)
    M[7, 7] += m * dot(jp1, jp1) + dot(jo1, ibjo1)


@njit(cache=True, inline="always")
def _add_arm_translation(M, G, m_arm, first, gb):
    """The arm's linear blocks, m_arm I and -skew(first moment), and its weight; then M_b's
    lower triangle mirrored from the upper."""
    for i in range(3):
        M[i, i] += m_arm
        G[i] += m_arm * gb[i]
    M[0, 4] += first[2]
    M[0, 5] -= first[1]
    M[1, 3] -= first[2]
    M[1, 5] += first[0]
    M[2, 3] += first[1]
    M[2, 4] -= first[0]
    for i in range(8):
        for j in range(i):
            M[i, j] = M[j, i]


@njit(cache=True)
def _mass_bias_gravity(xi, xi_dot, model, wind, in_air):
    """M_b (8x8), the bias h_nu = C xi_dot (Kane: the J_dot xi_dot terms), G_nu and the
    arm's first moment (kg m, F_q); and R_q, Q. ``in_air``: minus the backbone's cross-flow
    drag in the wind (world, m/s, 3-tuple) joins the bias, computed here because this loop
    has each body's kinematics (``aero`` would compute them again)."""
    R, Q, Qd, wb, qdp, gb = _frame_rates(xi, xi_dot, model)
    drag = model[MODEL_BODY_DRAG]
    va = body_airspeed(R, xi_dot, wind) if in_air else (0.0, 0.0, 0.0)
    Iq = model[MODEL_UAV_INERTIA]
    M, G = _uav_mass_gravity(model, gb)
    h = np.zeros(8)
    hq = add(matvec3(Iq, qdp), cross(wb, matvec3(Iq, wb)))
    for i in range(3):
        h[3 + i] += hq[i]
    uxd, uyd = xi_dot[6], xi_dot[7]
    m_arm = 0.0
    first = (0.0, 0.0, 0.0)
    for b in range(model[MODEL_BODY_SIGMA].shape[0]):
        m, ti, di, sec, pd, wr, ws = _arm_body(model, b, xi, xi_dot, wb)
        p, t, jp0, jp1, jo0, jo1, jpd0, jpd1, jod0, jod1 = sec
        # bias accelerations (the J_dot xi_dot terms), F_q components
        bl = add(add(cross(wb, cross(wb, p)), axpy(2.0, cross(wb, pd), cross(qdp, p))), comb(uxd, jpd0, uyd, jpd1))
        ba = add(add(qdp, comb(uxd, jod0, uyd, jod1)), cross(wb, wr))
        fl = (m * bl[0], m * bl[1], m * bl[2])
        fa = add(inertia_mul(ti, di, t, ba), cross(ws, inertia_mul(ti, di, t, ws)))
        _add_body_force(h, p, jp0, jp1, jo0, jo1, fl, fa)
        if in_air and drag[b] != 0.0:
            f = cross_flow_drag(drag[b], add(add(va, cross(wb, p)), pd), t)
            _add_body_force(h, p, jp0, jp1, jo0, jo1, (-f[0], -f[1], -f[2]), (0.0, 0.0, 0.0))
        _add_body_mass_gravity(M, G, m, ti, di, p, t, jp0, jp1, jo0, jo1, gb)
        m_arm += m
        first = axpy(m, p, first)
    _add_arm_translation(M, G, m_arm, first, gb)
    return M, h, G, first, R, Q


@njit(cache=True)
def mass_gravity_coriolis_times(xi, xi_dot, model, v):
    """M_b (8x8), G_nu and C_half v (8,) for a vector v in xi coordinates, with C = W^T C_half
    (eq. 39 needs C xr_dot; the product costs a fifth of the matrix); and R_q, Q."""
    R, Q, Qd, wb, _, gb = _frame_rates(xi, xi_dot, model)
    Iq = model[MODEL_UAV_INERTIA]
    M, G = _uav_mass_gravity(model, gb)
    cv = np.zeros(8)
    # the attitude part of v as its F_q images Q v_att, Q_dot v_att
    v_att = (v[3], v[4], v[5])
    e_v, ed_v = matvec3(Q, v_att), matvec3(Qd, v_att)
    col = add(matvec3(Iq, add(ed_v, cross(wb, e_v))), cross(wb, matvec3(Iq, e_v)))
    for i in range(3):
        cv[3 + i] += col[i]
    m_arm = 0.0
    first = (0.0, 0.0, 0.0)
    for b in range(model[MODEL_BODY_SIGMA].shape[0]):
        m, ti, di, sec, pd, _, ws = _arm_body(model, b, xi, xi_dot, wb)
        p, t, jp0, jp1, jo0, jo1, jpd0, jpd1, jod0, jod1 = sec
        _add_body_mass_gravity(M, G, m, ti, di, p, t, jp0, jp1, jo0, jo1, gb)
        m_arm += m
        first = axpy(m, p, first)
        _coriolis_body_times(
            cv, m, ti, di, t, p, pd, wb, ws, e_v, ed_v, v[6], v[7], jp0, jp1, jo0, jo1, jpd0, jpd1, jod0, jod1
        )
    _add_arm_translation(M, G, m_arm, first, gb)
    return M, G, cv, R, Q


@njit(cache=True)
def _coriolis_half(xi, xi_dot, model):
    """C_half (8x8) with C = W^T C_half in xi coordinates; and R_q, Q."""
    R, Q, Qd, wb, _, _ = _frame_rates(xi, xi_dot, model)
    Iq = model[MODEL_UAV_INERTIA]
    C = np.zeros((8, 8))
    # I Q_dot + I skew(wb) Q + skew(wb) I Q   (rows 3:6, columns 3:6 in xi)
    for j in range(3):
        e = (Q[0, j], Q[1, j], Q[2, j])
        ed = (Qd[0, j], Qd[1, j], Qd[2, j])
        col = add(matvec3(Iq, add(ed, cross(wb, e))), cross(wb, matvec3(Iq, e)))
        for i in range(3):
            C[3 + i, 3 + j] += col[i]
    for b in range(model[MODEL_BODY_SIGMA].shape[0]):
        m, ti, di, sec, pd, _, ws = _arm_body(model, b, xi, xi_dot, wb)
        p, t, jp0, jp1, jo0, jo1, jpd0, jpd1, jod0, jod1 = sec
        _coriolis_body(C, m, ti, di, t, p, pd, wb, ws, Q, Qd, jp0, jp1, jo0, jo1, jpd0, jpd1, jod0, jod1)
    return C, R, Q


@njit(cache=True)
def _coriolis_body(C, m, ti, di, t, p, pd, wb, ws, Q, Qd, jp0, jp1, jo0, jo1, jpd0, jpd1, jod0, jod1):
    """Adds one arm body's L^T m A + L_w^T (I A_w + skew(ws) I J_w) to C_half, where
    A = J_dot + skew(wb) J and A_w likewise are the F_q forms of the world J_dot."""
    for j in range(5):
        if j < 3:
            e = (Q[0, j], Q[1, j], Q[2, j])
            ed = (Qd[0, j], Qd[1, j], Qd[2, j])
            colA = add(add(cross(e, pd), cross(ed, p)), cross(cross(p, e), wb))
            colW = add(ed, cross(wb, e))
            jw = e
        else:
            jpk, jok = (jp0, jo0) if j == 3 else (jp1, jo1)
            jpdk, jodk = (jpd0, jod0) if j == 3 else (jpd1, jod1)
            colA = add(jpdk, cross(wb, jpk))
            colW = add(jodk, cross(wb, jok))
            jw = jok
        mA = (m * colA[0], m * colA[1], m * colA[2])
        Y = add(inertia_mul(ti, di, t, colW), cross(ws, inertia_mul(ti, di, t, jw)))
        pxa = cross(p, mA)
        col = 3 + j
        for i in range(3):
            C[i, col] += mA[i]
            C[3 + i, col] += pxa[i] + Y[i]
        C[6, col] += dot(jp0, mA) + dot(jo0, Y)
        C[7, col] += dot(jp1, mA) + dot(jo1, Y)


@njit(cache=True)
def _coriolis_body_times(
    cv, m, ti, di, t, p, pd, wb, ws, e_v, ed_v, v6, v7, jp0, jp1, jo0, jo1, jpd0, jpd1, jod0, jod1
):
    """Adds one arm body's C_half v to cv: :func:`_coriolis_body`'s columns are linear in
    the column's direction, so their combination with the weights v is one column built
    from the combined directions (e_v = Q v_att, ed_v = Q_dot v_att and v6, v7 on the arm)."""
    jp_v, jo_v = comb(v6, jp0, v7, jp1), comb(v6, jo0, v7, jo1)
    jpd_v, jod_v = comb(v6, jpd0, v7, jpd1), comb(v6, jod0, v7, jod1)
    colA = add(add(add(cross(e_v, pd), cross(ed_v, p)), cross(cross(p, e_v), wb)), add(jpd_v, cross(wb, jp_v)))
    colW = add(add(ed_v, cross(wb, e_v)), add(jod_v, cross(wb, jo_v)))
    jw = add(e_v, jo_v)
    mA = (m * colA[0], m * colA[1], m * colA[2])
    Y = add(inertia_mul(ti, di, t, colW), cross(ws, inertia_mul(ti, di, t, jw)))
    _add_body_force(cv, p, jp0, jp1, jo0, jo1, mA, Y)


@njit(cache=True)
def to_xi_rows(R, Q, v, out):
    """out = W^T v, W = blkdiag(R_q^T, Q, I_2): from F_q (nu) components to xi rows."""
    for i in range(3):
        out[i] = R[i, 0] * v[0] + R[i, 1] * v[1] + R[i, 2] * v[2]
        out[3 + i] = Q[0, i] * v[3] + Q[1, i] * v[4] + Q[2, i] * v[5]
    out[6] = v[6]
    out[7] = v[7]


@njit(cache=True)
def dynamics_terms(xi, xi_dot, model):
    """B (eq. 19), C xi_dot (eq. 26), G (eq. 25 with eq. 22's elastic term corrected:
    k_el u) and U (eq. 20)."""
    return dynamics_terms_in_air(xi, xi_dot, model, (0.0, 0.0, 0.0), False)


@njit(cache=True)
def dynamics_terms_in_air(xi, xi_dot, model, wind, in_air):
    """:func:`dynamics_terms`; with ``in_air``, minus the backbone's drag in the wind (world,
    m/s, 3-tuple; ``aero``) in the bias C xi_dot."""
    scalars = model[MODEL_SCALARS]
    M, h, G, first, R, Q = _mass_bias_gravity(xi, xi_dot, model, wind, in_air)
    # B = W^T M W, W = blkdiag(R^T, Q, I): columns first (T = M W), then rows (W^T T)
    T = np.empty((8, 8))
    for i in range(8):
        for j in range(3):
            T[i, j] = M[i, 0] * R[j, 0] + M[i, 1] * R[j, 1] + M[i, 2] * R[j, 2]
            T[i, 3 + j] = M[i, 3] * Q[0, j] + M[i, 4] * Q[1, j] + M[i, 5] * Q[2, j]
        T[i, 6] = M[i, 6]
        T[i, 7] = M[i, 7]
    B = np.empty((8, 8))
    col = np.empty(8)
    for j in range(8):
        to_xi_rows(R, Q, T[:, j], col)
        for i in range(j + 1):
            B[i, j] = col[i]
    for i in range(8):  # exact symmetry
        for j in range(i):
            B[i, j] = B[j, i]
    hx = np.empty(8)
    to_xi_rows(R, Q, h, hx)
    Gx = np.empty(8)
    to_xi_rows(R, Q, G, Gx)
    # the translational blocks are exact without the rotation round trip R (m I) R^T
    m_arm = 0.0
    for m in model[MODEL_BODY_MASS]:  # a loop, as in _mass_bias_gravity (no numpy reduction)
        m_arm += m
    m_tot = scalars[SCALAR_UAV_MASS] + m_arm
    for i in range(3):
        for j in range(3):
            B[i, j] = m_tot if i == j else 0.0
    Gx[0] = 0.0
    Gx[1] = 0.0
    g = scalars[SCALAR_GRAVITY]
    Gx[2] = m_tot * g
    k_el = scalars[SCALAR_BENDING_STIFFNESS]
    Gx[6] += k_el * xi[6]
    Gx[7] += k_el * xi[7]
    # U = g e3 . (m_tot p_q + R_q first) + k_el theta^2 / 2
    U = g * (m_tot * xi[2] + R[2, 0] * first[0] + R[2, 1] * first[1] + R[2, 2] * first[2]) + 0.5 * k_el * (
        xi[6] ** 2 + xi[7] ** 2
    )
    d, nx, ny = stop_penetration(xi[6], xi[7], scalars[SCALAR_STOP_ANGLE])
    if d > 0.0:  # the end stop's spring, k_s d^2 / 2 past the limit (nothing below it)
        k_s = scalars[SCALAR_STOP_STIFFNESS]
        Gx[6] += k_s * d * nx
        Gx[7] += k_s * d * ny
        U += 0.5 * k_s * d * d
    return B, hx, Gx, U


@njit(cache=True)
def coriolis_matrix(xi, xi_dot, model):
    """C(xi, xi_dot) with B_dot - 2C skew-symmetric (Kane factorization of eq. 26)."""
    C, R, Q = _coriolis_half(xi, xi_dot, model)
    out = np.empty((8, 8))
    col = np.empty(8)
    for j in range(8):
        to_xi_rows(R, Q, C[:, j], col)
        for i in range(8):
            out[i, j] = col[i]
    return out


@njit(cache=True, inline="always")
def subtract_damping(xi, xi_dot, scalars, rhs):
    """rhs[6:8] -= dD/du_dot (eq. 12 corrected: mu_b u_dot) and the end stop's dissipative
    part (its spring is in G); the stop adds nothing short of the limit."""
    mu_b = scalars[SCALAR_BENDING_DAMPING]
    rhs[6] -= mu_b * xi_dot[6]
    rhs[7] -= mu_b * xi_dot[7]
    d, nx, ny = stop_penetration(xi[6], xi[7], scalars[SCALAR_STOP_ANGLE])
    if d > 0.0:
        f = stop_dissipation(
            d, nx * xi_dot[6] + ny * xi_dot[7], scalars[SCALAR_STOP_STIFFNESS], scalars[SCALAR_STOP_DAMPING]
        )
        rhs[6] -= f * nx
        rhs[7] -= f * ny


@njit(cache=True)
def acceleration(xi, xi_dot, u, model):
    """xi_ddot from eq. 24: B xi_ddot = u - C xi_dot - G - dD/dxi_dot (eq. 12 damping)."""
    return acceleration_in_air(xi, xi_dot, u, model, (0.0, 0.0, 0.0), False)


@njit(cache=True)
def acceleration_in_air(xi, xi_dot, u, model, wind, in_air):
    """:func:`acceleration` with, for ``in_air``, the backbone's drag in the wind (world, m/s,
    3-tuple) added to u (see :func:`dynamics_terms_in_air`)."""
    scalars = model[MODEL_SCALARS]
    B, h, G, _ = dynamics_terms_in_air(xi, xi_dot, model, wind, in_air)
    rhs = np.empty(8)
    for i in range(8):
        rhs[i] = u[i] - h[i] - G[i]
    subtract_damping(xi, xi_dot, scalars, rhs)
    return cholesky_solve(B, rhs)
