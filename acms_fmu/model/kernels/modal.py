"""Compiled (numba) kernels of the coupled model with the arm in curvature modes (issue #14).

Generalized coordinates xi = [x, y, z, roll, pitch, yaw, q] with q = [ux_0, uy_0, ux_1,
uy_1, ...] the arm's modal coordinates (``arm_modes``: shifted-Legendre curvature modes on a
chain of constant-curvature pieces), n = 6 + 2 modes of them. The model is the one of
``rigid`` (eqs. 19, 24-26) with the arm's bodies carried through the modal chain: each body
b (backbone nodes, disks) at p_b in F_q with the chain's exact J_p, J_o (3 x 2 modes) and
their rates, the local Jacobians L = [I, -skew(p), J_p], L_w = [0, I, J_o] in the local
velocities nu = W xi_dot, W = blkdiag(R_q^T, Q, I), and

    B = W^T M_nu W,  M_nu = sum m L^T L + L_w^T I_b L_w (+ the UAV),
    C = W^T (A W + M_nu W_dot),  A = sum m L^T (skew(w) L + L_dot)
                                      + L_w^T (I_b (skew(w) L_w + L_w_dot) + skew(w_b) I_b L_w),

the Kane factorization (C xi_dot is the Christoffel form, B_dot - 2 C is skew), w = Q phi_dot
the UAV's body rates, w_b the body's. C xi_dot (the bias) is summed per body without forming
C, as ``rigid`` does. G adds the weight's W^T sum m L^T g_q to the elastic K q of the
modes (diagonal, ``ModalArm.stiffness_matrix``); the damping is Kelvin-Voigt, D q_dot with D
diagonal (``ModalArm.damping_matrix``). Every formula is regular at the straight arm q = 0.

The model constants are one plain tuple laid out as the ``MODAL_*`` positions say (built by
:func:`acms_fmu.model.modal_dynamics.modal_constants`); the held inputs as the
``MODAL_INPUT_*`` offsets say. It calls the one-section kernels ``curvature_functions``
(``section``), ``cholesky_solve``, ``all_finite`` (``linalg``) and ``ground_forces``
(``forces``): numba keys its cache on each function's own file, so this module flushes its
cache when any of the package's ``MODULES`` changes (``compiled_cache.flush_when_changed``, at
the end). Its plant steps by rk4 and ros2 (and ``genalpha``'s) are ``step.plant_step`` for the modal plant,
dispatched by ``modal_step``.

Integration: the modes make the state stiff (3 modes with disks: 1.9, 10.6 and 46 Hz, and
Kelvin-Voigt damping over-damps the top mode into an eigenvalue of about -1180 1/s). Classical
RK4 (:func:`modal_rk4_advance`) is stable only for sub-steps below 2.8 / 1180 s = 2.4 ms.
:func:`modal_ros2_advance` is the linearly implicit two-stage Rosenbrock W-method ROS2
(Verwer, Spee, Blom, Hundsdorfer, SIAM J. Sci. Comput. 20, 1999): second order for any
approximation of the Jacobian, and L-stable in the part it treats implicitly. Its matrix is
the exact Jacobian of the elastic and damping forces, which are linear in the state
(K q, D q_dot), with the mass matrix frozen over the step. Modes too fast for the step are
damped rather than resolved (the top one is over-damped physically anyway); the step is set
by the accuracy of the slow motion: it runs at the plant's 0.01 s, two model evaluations and
three n x n solves a step, and converges at second order (tests/test_modal_dynamics.py: 8e-3
rad in the second mode after 0.3 s at 0.01 s, 1.8e-3 at 5 ms). Everything non-stiff (the UAV,
gravity, Coriolis, inputs) is integrated as by Heun's second-order method. ROS2's damping of
the modes it does not resolve costs accuracy (the bare arm's 24 Hz mode: its tip step's first
peak 5 % low): the modal plant's default is the generalized-alpha method of ``genalpha``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..stops import Stop
from .contact import CONTACT_SIZE, tip_contact, tip_contact_matrices
from .forces import ground_forces
from .layout import MODEL_SURFACES
from .attitude import euler_frames
from .linalg import all_finite, cholesky_solve, matvec, matvec_transposed
from .section import curvature_functions, stop_dissipation

# --- layouts: the model constants and the held inputs ---------------------------------------

#: Positions in the modal model-constants tuple. Chain: coefficients C_j of the piece means
#: (pieces, modes) and the pieces' lengths (m). Bodies (sorted by piece, then fraction): their
#: piece (int64) and fraction of it, mass (kg) and transverse inertia (kg m^2; axial twice that,
#: I_b = I_t (1 + t t^T)). Tendons: the body index of each disk (int64, in order), the holes'
#: offsets d_i in the section frame (tendons, 3), the holes in the base plate in F_q
#: (tendons, 3), the continuous-routing generalized force per tension (2 modes, tendons).
#: The modes' stiffness and damping diagonals (2 modes,), the UAV's inertia (3x3, F_q), the
#: scalars (``MODAL_SCALAR_*``), and the constant-curvature model's own constants tuple (for
#: ``forces.ground_forces``, which reads the pose only).
(
    MODAL_COEF,
    MODAL_PIECE_LENGTHS,
    MODAL_BODY_SEG,
    MODAL_BODY_SIGMA,
    MODAL_BODY_MASS,
    MODAL_BODY_INERTIA,
    MODAL_DISK_BODY,
    MODAL_HOLES,
    MODAL_BASE_HOLES,
    MODAL_CONTINUOUS_TENDONS,
    MODAL_STIFFNESS,
    MODAL_DAMPING,
    MODAL_UAV_INERTIA,
    MODAL_SCALARS,
    MODAL_GROUND,
) = range(15)
#: Positions in model[MODAL_SCALARS]: UAV mass (kg), gravity (m/s^2), arm base below the UAV
#: centre (m), routing (0 continuous, 1 through the disks), the tip's body index, the bending
#: end stop's total turning (rad), stiffness (N m/rad) and damping (N m s/rad).
(
    MODAL_SCALAR_UAV_MASS,
    MODAL_SCALAR_GRAVITY,
    MODAL_SCALAR_BASE_OFFSET,
    MODAL_SCALAR_ROUTING,
    MODAL_SCALAR_TIP_BODY,
    MODAL_SCALAR_STOP_ANGLE,
    MODAL_SCALAR_STOP_STIFFNESS,
    MODAL_SCALAR_STOP_DAMPING,
) = range(8)
MODAL_SCALAR_COUNT = MODAL_SCALAR_STOP_DAMPING + 1
ROUTING_CONTINUOUS, ROUTING_DISKS = 0.0, 1.0

#: Offsets in the modal held-input vector (sizes in the comments): the rotors' body force (3)
#: and torque (3) in F_q, a world torque on the UAV (3), a world force at the arm tip (3), the
#: three tendon tensions (3, N: with disk routing their generalized force depends on the shape,
#: so the tensions themselves are held), then generalized forces u_gen (n = 6 + 2 modes).
(
    MODAL_INPUT_BODY_FORCE,
    MODAL_INPUT_BODY_TORQUE,
    MODAL_INPUT_WORLD_TORQUE,
    MODAL_INPUT_TIP_FORCE,
    MODAL_INPUT_TENSIONS,
    MODAL_INPUT_U,
) = 0, 3, 6, 9, 12, 15


def modal_input_size(n: int) -> int:
    """Length of the held-input vector for n generalized coordinates."""
    return MODAL_INPUT_U + n


#: ROS2's gamma = 1 + 1 / sqrt(2): the L-stable choice (Verwer et al. 1999).
ROS2_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)


# --- the modal chain (arm_modes): pieces of constant curvature with exact Jacobians ----------


@njit(cache=True, inline="always")
def _rotation_factor(v0, v1, w, c1, c2, E):
    """E = expm(skew(v)) = I + c2 K + c1 K^2 = (1 - c1 w) I + c1 v v^T + c2 skew(v) for
    v = (v0, v1, 0), w = |v|^2."""
    d = 1.0 - c1 * w
    E[0, 0] = d + c1 * v0 * v0
    E[0, 1] = c1 * v0 * v1
    E[0, 2] = c2 * v1
    E[1, 0] = E[0, 1]
    E[1, 1] = d + c1 * v1 * v1
    E[1, 2] = -c2 * v0
    E[2, 0] = -c2 * v1
    E[2, 1] = c2 * v0
    E[2, 2] = d


@njit(cache=True)
def _piece(bx, by, bxd, byd, a, h, ps, E, jps, jos, jpsd, josd):
    """The CC piece of bending (bx, by) and length h at fraction a, in its own chart (the
    formulas of ``kinematics``, written out in scalars: this is the inner loop): position ps,
    rotation factor E = expm(skew(v)) (R_s = E R0), J_p and J_o per (bx, by), and their time
    derivatives for the bending rate (bxd, byd)."""
    a2 = a * a
    w = a2 * (bx * bx + by * by)
    wd = 2.0 * a2 * (bx * bxd + by * byd)
    c1, c1p, c1pp, c2, c2p, c2pp, c5, c5p, _ = curvature_functions(w)
    ps[0] = h * a2 * c1 * bx
    ps[1] = h * a2 * c1 * by
    ps[2] = -h * a * c2
    # J_p[i, k] = h a^2 (c1 delta_ik + f b_i b_k) (i < 2),  J_p[2, k] = z b_k
    f = 2.0 * a2 * c1p
    z = -2.0 * h * a * a2 * c2p
    fd = 2.0 * a2 * c1pp * wd
    zd = -2.0 * h * a * a2 * c2pp * wd
    c1d = c1p * wd
    b = (bx, by)
    bd = (bxd, byd)
    for k in range(2):
        for i in range(2):
            jps[i, k] = h * a2 * ((c1 if i == k else 0.0) + f * b[i] * b[k])
            jpsd[i, k] = h * a2 * ((c1d if i == k else 0.0) + fd * b[i] * b[k] + f * (bd[i] * b[k] + b[i] * bd[k]))
        jps[2, k] = z * b[k]
        jpsd[2, k] = zd * b[k] + z * bd[k]
    v0, v1 = a * by, -a * bx  # v = a (by, -bx, 0)
    v0d, v1d = a * byd, -a * bxd
    _rotation_factor(v0, v1, w, c1, c2, E)
    # J_o e_k = a (y + c1 v x y + c5 v x (v x y)),  y = (0, -1, 0) and (1, 0, 0)
    c5d = c5p * wd
    for k in range(2):
        y0, y1 = (0.0, -1.0) if k == 0 else (1.0, 0.0)
        q2 = v0 * y1 - v1 * y0  # v x y = (0, 0, q2) as v and y lie in the plane
        q2d = v0d * y1 - v1d * y0
        jos[0, k] = a * (y0 + c5 * v1 * q2)
        jos[1, k] = a * (y1 - c5 * v0 * q2)
        jos[2, k] = a * c1 * q2
        josd[0, k] = a * (c5d * v1 * q2 + c5 * (v1d * q2 + v1 * q2d))
        josd[1, k] = -a * (c5d * v0 * q2 + c5 * (v0d * q2 + v0 * q2d))
        josd[2, k] = a * (c1d * q2 + c1 * q2d)


@njit(cache=True)
def arm_chain(q, qd, coef, piece_lengths, pt_seg, pt_sigma, offset):
    """Positions (P, 3), rotations (P, 3, 3), J_p, J_o (P, 3, 2 modes) of the points (piece
    pt_seg[k], fraction pt_sigma[k] of it; sorted by piece), and J_p_dot, J_o_dot for the
    rates qd."""
    return _chain_rates(q, qd, coef, piece_lengths, pt_seg, pt_sigma, offset, True)[:6]


@njit(cache=True, inline="always")
def _store_point(k, x, R, Jp, Jo, Jpd, Jod, a_p, a_o, pos, rot, jp, jo, jpd, jod, ap, ao):
    """Point k of :func:`_chain_rates`' outputs takes position x, rotation R, the Jacobians and
    their rates (as many columns as the outputs have) and the bias accelerations a_p, a_o."""
    for i in range(3):
        pos[k, i] = x[i]
        ap[k, i] = a_p[i]
        ao[k, i] = a_o[i]
        for c in range(3):
            rot[k, i, c] = R[i, c]
        for c in range(jp.shape[2]):
            jp[k, i, c] = Jp[i, c]
            jo[k, i, c] = Jo[i, c]
        for c in range(jpd.shape[2]):
            jpd[k, i, c] = Jpd[i, c]
            jod[k, i, c] = Jod[i, c]


@njit(cache=True)
def _chain_rates(q, qd, coef, piece_lengths, pt_seg, pt_sigma, offset, full_rates):
    """:func:`arm_chain`'s (positions, rotations, J_p, J_o, J_p_dot, J_o_dot) and the bias
    accelerations a_p = J_p_dot qd, a_o = J_o_dot qd (P, 3), carried through the chain as
    vectors: a_p+ = a_p - p_dot_s x omega - p_s x a_o + (F J_s)_dot b_dot. Without
    ``full_rates`` the J_dot matrices are not formed (no columns): the equations of motion
    need only the biases, the Coriolis matrix the matrices."""
    n2 = q.size
    nr = n2 if full_rates else 0
    modes = n2 // 2
    pieces = coef.shape[0]
    npts = pt_seg.size
    pos = np.zeros((npts, 3))
    rot = np.zeros((npts, 3, 3))
    jp = np.zeros((npts, 3, n2))
    jo = np.zeros((npts, 3, n2))
    jpd = np.zeros((npts, 3, nr))
    jod = np.zeros((npts, 3, nr))
    ap = np.zeros((npts, 3))
    ao = np.zeros((npts, 3))
    ap_run = np.zeros(3)  # at the piece's start
    ao_run = np.zeros(3)
    apn = np.empty(3)
    aon = np.empty(3)
    R = np.zeros((3, 3))  # frame at the piece's start
    R[0, 0], R[1, 1], R[2, 2] = 1.0, -1.0, -1.0  # R0
    p = np.array([0.0, 0.0, -offset])
    Jp = np.zeros((3, n2))
    Jo = np.zeros((3, n2))
    Jpd = np.zeros((3, nr))
    Jod = np.zeros((3, nr))
    F = np.empty((3, 3))
    E = np.empty((3, 3))
    ps = np.empty(3)
    jps = np.empty((3, 2))
    jos = np.empty((3, 2))
    jpsd = np.empty((3, 2))
    josd = np.empty((3, 2))
    dp = np.empty(3)
    pn = np.empty(3)  # p + dp: the piece's end
    dpd = np.empty(3)
    om = np.empty(3)
    fjp = np.empty((3, 2))
    fjo = np.empty((3, 2))
    fjpd = np.empty((3, 2))  # d/dt (F J_p,s) = omega x (F J_p,s) + F J_p,s_dot, likewise for J_o
    fjod = np.empty((3, 2))
    Rn = np.empty((3, 3))
    Jpn = np.empty((3, n2))
    Jon = np.empty((3, n2))
    Jpdn = np.empty((3, nr))
    Jodn = np.empty((3, nr))
    k = 0
    for j in range(pieces):
        bx = 0.0
        by = 0.0
        bxd = 0.0
        byd = 0.0
        for m in range(modes):
            bx += coef[j, m] * q[2 * m]
            by += coef[j, m] * q[2 * m + 1]
            bxd += coef[j, m] * qd[2 * m]
            byd += coef[j, m] * qd[2 * m + 1]
        for i in range(3):  # F = R R0;  omega = J_o qd at the piece's start
            F[i, 0], F[i, 1], F[i, 2] = R[i, 0], -R[i, 1], -R[i, 2]
            om[i] = 0.0
            for c in range(n2):
                om[i] += Jo[i, c] * qd[c]
        while k < npts and pt_seg[k] == j and pt_sigma[k] == 0.0:
            # a point at the piece's start (the chain's bodies are there) takes the start's
            # values: the piece at fraction 0 is the identity (ps, J_s and their rates 0, E = I)
            _store_point(k, p, R, Jp, Jo, Jpd, Jod, ap_run, ao_run, pos, rot, jp, jo, jpd, jod, ap, ao)
            k += 1
        while True:
            # points at the piece's end (the disks) take the end's values, computed once
            last = not (k < npts and pt_seg[k] == j and pt_sigma[k] < 1.0)
            _piece(bx, by, bxd, byd, 1.0 if last else pt_sigma[k], piece_lengths[j], ps, E, jps, jos, jpsd, josd)
            for i in range(3):
                dp[i] = F[i, 0] * ps[0] + F[i, 1] * ps[1] + F[i, 2] * ps[2]
                for c in range(3):  # R_s = F E R0
                    sgn = 1.0 if c == 0 else -1.0
                    Rn[i, c] = sgn * (F[i, 0] * E[0, c] + F[i, 1] * E[1, c] + F[i, 2] * E[2, c])
                for c in range(2):
                    fjp[i, c] = F[i, 0] * jps[0, c] + F[i, 1] * jps[1, c] + F[i, 2] * jps[2, c]
                    fjo[i, c] = F[i, 0] * jos[0, c] + F[i, 1] * jos[1, c] + F[i, 2] * jos[2, c]
                    fjpd[i, c] = F[i, 0] * jpsd[0, c] + F[i, 1] * jpsd[1, c] + F[i, 2] * jpsd[2, c]
                    fjod[i, c] = F[i, 0] * josd[0, c] + F[i, 1] * josd[1, c] + F[i, 2] * josd[2, c]
            for c in range(2):
                x0, x1, x2 = fjp[0, c], fjp[1, c], fjp[2, c]
                fjpd[0, c] += om[1] * x2 - om[2] * x1
                fjpd[1, c] += om[2] * x0 - om[0] * x2
                fjpd[2, c] += om[0] * x1 - om[1] * x0
                x0, x1, x2 = fjo[0, c], fjo[1, c], fjo[2, c]
                fjod[0, c] += om[1] * x2 - om[2] * x1
                fjod[1, c] += om[2] * x0 - om[0] * x2
                fjod[2, c] += om[0] * x1 - om[1] * x0
            for i in range(3):  # d/dt dp = omega x dp + F J_p,s b_dot
                dpd[i] = fjp[i, 0] * bxd + fjp[i, 1] * byd
            dpd[0] += om[1] * dp[2] - om[2] * dp[1]
            dpd[1] += om[2] * dp[0] - om[0] * dp[2]
            dpd[2] += om[0] * dp[1] - om[1] * dp[0]
            for i in range(3):
                apn[i] = ap_run[i] + fjpd[i, 0] * bxd + fjpd[i, 1] * byd
                aon[i] = ao_run[i] + fjod[i, 0] * bxd + fjod[i, 1] * byd
            apn[0] -= (dpd[1] * om[2] - dpd[2] * om[1]) + (dp[1] * ao_run[2] - dp[2] * ao_run[1])
            apn[1] -= (dpd[2] * om[0] - dpd[0] * om[2]) + (dp[2] * ao_run[0] - dp[0] * ao_run[2])
            apn[2] -= (dpd[0] * om[1] - dpd[1] * om[0]) + (dp[0] * ao_run[1] - dp[1] * ao_run[0])
            for c in range(n2):
                # J_p - skew(dp) J_o: the lever of the piece's base rotation (and its rate)
                Jpn[0, c] = Jp[0, c] - (dp[1] * Jo[2, c] - dp[2] * Jo[1, c])
                Jpn[1, c] = Jp[1, c] - (dp[2] * Jo[0, c] - dp[0] * Jo[2, c])
                Jpn[2, c] = Jp[2, c] - (dp[0] * Jo[1, c] - dp[1] * Jo[0, c])
                for i in range(3):
                    Jon[i, c] = Jo[i, c]
            for c in range(nr):
                Jpdn[0, c] = (
                    Jpd[0, c] - (dpd[1] * Jo[2, c] - dpd[2] * Jo[1, c]) - (dp[1] * Jod[2, c] - dp[2] * Jod[1, c])
                )
                Jpdn[1, c] = (
                    Jpd[1, c] - (dpd[2] * Jo[0, c] - dpd[0] * Jo[2, c]) - (dp[2] * Jod[0, c] - dp[0] * Jod[2, c])
                )
                Jpdn[2, c] = (
                    Jpd[2, c] - (dpd[0] * Jo[1, c] - dpd[1] * Jo[0, c]) - (dp[0] * Jod[1, c] - dp[1] * Jod[0, c])
                )
                for i in range(3):
                    Jodn[i, c] = Jod[i, c]
            for m in range(modes):
                cm = coef[j, m]
                for i in range(3):
                    Jpn[i, 2 * m] += fjp[i, 0] * cm
                    Jpn[i, 2 * m + 1] += fjp[i, 1] * cm
                    Jon[i, 2 * m] += fjo[i, 0] * cm
                    Jon[i, 2 * m + 1] += fjo[i, 1] * cm
                    if full_rates:
                        Jpdn[i, 2 * m] += fjpd[i, 0] * cm
                        Jpdn[i, 2 * m + 1] += fjpd[i, 1] * cm
                        Jodn[i, 2 * m] += fjod[i, 0] * cm
                        Jodn[i, 2 * m + 1] += fjod[i, 1] * cm
            for i in range(3):
                pn[i] = p[i] + dp[i]
            while k < npts and pt_seg[k] == j and (last or pt_sigma[k] < 1.0):
                _store_point(k, pn, Rn, Jpn, Jon, Jpdn, Jodn, apn, aon, pos, rot, jp, jo, jpd, jod, ap, ao)
                k += 1
                if not last:
                    break
            if last:
                for i in range(3):
                    p[i] += dp[i]
                    ap_run[i] = apn[i]
                    ao_run[i] = aon[i]
                    for c in range(3):
                        R[i, c] = Rn[i, c]
                    for c in range(n2):
                        Jp[i, c] = Jpn[i, c]
                        Jo[i, c] = Jon[i, c]
                    for c in range(nr):
                        Jpd[i, c] = Jpdn[i, c]
                        Jod[i, c] = Jodn[i, c]
                break
    return pos, rot, jp, jo, jpd, jod, ap, ao


@njit(cache=True)
def arm_terms(q, qd, coef, piece_lengths, body_seg, body_sigma, offset, mass, inertia, gravity):
    """Kane's sums over the bodies, base fixed: B, C (2 modes)^2, the weight's generalized force
    dV/dq and its potential V = -sum m g . p. Each body has the inertia I = I_t (1 + t t^T)."""
    pos, rot, jp, jo, jpd, jod = arm_chain(q, qd, coef, piece_lengths, body_seg, body_sigma, offset)
    n2 = q.size
    B = np.zeros((n2, n2))
    C = np.zeros((n2, n2))
    G = np.zeros(n2)
    V = 0.0
    ij = np.empty((3, n2))  # I J_o
    ijd = np.empty((3, n2))  # I J_o_dot + omega x I J_o
    for b in range(mass.size):
        m, it = mass[b], inertia[b]
        t0, t1, t2 = rot[b, 0, 2], rot[b, 1, 2], rot[b, 2, 2]
        w0 = w1 = w2 = 0.0
        for c in range(n2):
            w0 += jo[b, 0, c] * qd[c]
            w1 += jo[b, 1, c] * qd[c]
            w2 += jo[b, 2, c] * qd[c]
        for c in range(n2):
            a = t0 * jo[b, 0, c] + t1 * jo[b, 1, c] + t2 * jo[b, 2, c]
            x0, x1, x2 = it * (jo[b, 0, c] + t0 * a), it * (jo[b, 1, c] + t1 * a), it * (jo[b, 2, c] + t2 * a)
            ij[0, c], ij[1, c], ij[2, c] = x0, x1, x2
            a = t0 * jod[b, 0, c] + t1 * jod[b, 1, c] + t2 * jod[b, 2, c]
            ijd[0, c] = it * (jod[b, 0, c] + t0 * a) + w1 * x2 - w2 * x1
            ijd[1, c] = it * (jod[b, 1, c] + t1 * a) + w2 * x0 - w0 * x2
            ijd[2, c] = it * (jod[b, 2, c] + t2 * a) + w0 * x1 - w1 * x0
        for r in range(n2):
            G[r] -= m * (jp[b, 0, r] * gravity[0] + jp[b, 1, r] * gravity[1] + jp[b, 2, r] * gravity[2])
            for c in range(n2):
                for i in range(3):
                    B[r, c] += m * jp[b, i, r] * jp[b, i, c] + jo[b, i, r] * ij[i, c]
                    C[r, c] += m * jp[b, i, r] * jpd[b, i, c] + jo[b, i, r] * ijd[i, c]
        V -= m * (pos[b, 0] * gravity[0] + pos[b, 1] * gravity[1] + pos[b, 2] * gravity[2])
    return B, C, G, V


@njit(cache=True)
def routed_tendons(pos, rot, jp, jo, holes, base):
    """Lengths (tendons,) and dL/dq (tendons, 2 modes) of tendons in straight segments between
    successive holes: base[i] in the base plate, then pos[j] + rot[j] holes[i] at each disk."""
    return _routed_tendons_at(pos, rot, jp, jo, np.arange(pos.shape[0]), holes, base)


@njit(cache=True)
def _routed_tendons_at(pos, rot, jp, jo, disks, holes, base):
    """:func:`routed_tendons` through the points disks (indices into pos, rot, jp, jo, in
    order) of a chain: no copies of the disks' rows."""
    nt = holes.shape[0]
    n2 = jp.shape[2]
    lengths = np.zeros(nt)
    grads = np.zeros((nt, n2))
    prev = np.empty(3)
    prev_j = np.empty((3, n2))
    h = np.empty(3)
    jh = np.empty((3, n2))
    rd = np.empty(3)
    for t in range(nt):
        prev[:] = base[t]
        prev_j[:, :] = 0.0  # the base plate does not move with q
        for j in disks:
            for i in range(3):
                rd[i] = rot[j, i, 0] * holes[t, 0] + rot[j, i, 1] * holes[t, 1] + rot[j, i, 2] * holes[t, 2]
                h[i] = pos[j, i] + rd[i]
            for c in range(n2):  # the hole moves with J_p + J_o x (R d)
                jh[0, c] = jp[j, 0, c] + jo[j, 1, c] * rd[2] - jo[j, 2, c] * rd[1]
                jh[1, c] = jp[j, 1, c] + jo[j, 2, c] * rd[0] - jo[j, 0, c] * rd[2]
                jh[2, c] = jp[j, 2, c] + jo[j, 0, c] * rd[1] - jo[j, 1, c] * rd[0]
            e0, e1, e2 = h[0] - prev[0], h[1] - prev[1], h[2] - prev[2]
            norm = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            lengths[t] += norm
            for c in range(n2):
                grads[t, c] += (
                    e0 * (jh[0, c] - prev_j[0, c]) + e1 * (jh[1, c] - prev_j[1, c]) + e2 * (jh[2, c] - prev_j[2, c])
                ) / norm
            prev[:] = h
            prev_j[:, :] = jh
    return lengths, grads


# --- attitude and small vector helpers ----------------------------------------------------


@njit(cache=True, inline="always")
def _cross3(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True, inline="always")
def _inertia_times(it, t, x, out):
    """I_b x = it (x + t (t . x)): an axisymmetric body of axial inertia 2 it about t."""
    a = t[0] * x[0] + t[1] * x[1] + t[2] * x[2]
    for i in range(3):
        out[i] = it * (x[i] + t[i] * a)


@njit(cache=True)
def _to_xi_matrix(M, R, Q, right):
    """W^T M (and W^T M W if ``right``), W = blkdiag(R^T, Q, I)."""
    n = M.shape[0]
    T = M.copy()
    if right:
        for i in range(n):
            a = (M[i, 0], M[i, 1], M[i, 2])
            b = (M[i, 3], M[i, 4], M[i, 5])
            for j in range(3):
                T[i, j] = a[0] * R[j, 0] + a[1] * R[j, 1] + a[2] * R[j, 2]
                T[i, 3 + j] = b[0] * Q[0, j] + b[1] * Q[1, j] + b[2] * Q[2, j]
    out = T.copy()
    for j in range(n):
        for i in range(3):
            out[i, j] = R[i, 0] * T[0, j] + R[i, 1] * T[1, j] + R[i, 2] * T[2, j]
            out[3 + i, j] = Q[0, i] * T[3, j] + Q[1, i] * T[4, j] + Q[2, i] * T[5, j]
    return out


@njit(cache=True)
def _to_xi_vector(v, R, Q):
    """W^T v: from local (nu) rows to xi rows."""
    out = v.copy()
    for i in range(3):
        out[i] = R[i, 0] * v[0] + R[i, 1] * v[1] + R[i, 2] * v[2]
        out[3 + i] = Q[0, i] * v[3] + Q[1, i] * v[4] + Q[2, i] * v[5]
    return out


@njit(cache=True)
def body_chain(xi, xi_dot, model, full_rates):
    """The chain at every body (:func:`_chain_rates`, F_q)."""
    scalars = model[MODAL_SCALARS]
    return _chain_rates(
        xi[6:],
        xi_dot[6:],
        model[MODAL_COEF],
        model[MODAL_PIECE_LENGTHS],
        model[MODAL_BODY_SEG],
        model[MODAL_BODY_SIGMA],
        scalars[MODAL_SCALAR_BASE_OFFSET],
        full_rates,
    )


# --- eq. 19 and eq. 26 over the modal chain's bodies ------------------------------------------


@njit(cache=True)
def _local_terms(xi, xi_dot, model, chain, want_c):
    """In local (nu) rows: M_nu (n x n), the bias h_nu = C xi_dot (W^T h_nu in xi rows), the
    weight's G_nu, the arm's first moment (kg m, F_q); and with ``want_c`` the matrix A of the
    module docstring (zeros otherwise). Also R_q, Q, Q_dot."""
    pos, rot, jp, jo, jpd, jod, ap, ao = chain
    n = xi.size
    n2 = n - 6
    scalars = model[MODAL_SCALARS]
    m_q, g = scalars[MODAL_SCALAR_UAV_MASS], scalars[MODAL_SCALAR_GRAVITY]
    mass, inertia, Iq = model[MODAL_BODY_MASS], model[MODAL_BODY_INERTIA], model[MODAL_UAV_INERTIA]
    qd = xi_dot[6:]
    R, Q, Qd = euler_frames(xi, xi_dot)
    phid = xi_dot[3:6]
    wb = matvec(Q, phid)  # the UAV's body rates omega^q
    qdp = matvec(Qd, phid)  # its bias angular acceleration
    gb = np.array([g * R[2, 0], g * R[2, 1], g * R[2, 2]])  # R^T (g e3)
    M = np.zeros((n, n))
    h = np.zeros(n)
    G = np.zeros(n)
    A = np.zeros((n, n))
    for i in range(3):
        M[i, i] = m_q
        G[i] = m_q * gb[i]
        for j in range(3):
            M[3 + i, 3 + j] = Iq[i, j]
    iw = matvec(Iq, wb)
    hq = matvec(Iq, qdp)
    x = np.empty(3)
    _cross3(wb, iw, x)
    for i in range(3):
        h[3 + i] = hq[i] + x[i]
    if want_c:  # the UAV's m skew(w) and I skew(w) + skew(w) I
        for i in range(3):
            A[i, (i + 1) % 3] = -m_q * wb[(i + 2) % 3]
            A[i, (i + 2) % 3] = m_q * wb[(i + 1) % 3]
        e = np.zeros(3)
        for j in range(3):
            e[:] = 0.0
            e[j] = 1.0
            _cross3(wb, e, x)
            y = matvec(Iq, x)
            z = np.empty(3)
            _cross3(wb, matvec(Iq, e), z)
            for i in range(3):
                A[3 + i, 3 + j] += y[i] + z[i]
    m_arm = 0.0
    first = np.zeros(3)
    work = np.empty((12, 3))  # 3-vectors: position, axis, rates, bias accelerations, forces, scratch
    p, t, pd, wr, ws, bl, ba, fl, fa, tmp, tmp2, col = (
        work[0],
        work[1],
        work[2],
        work[3],
        work[4],
        work[5],
        work[6],
        work[7],
        work[8],
        work[9],
        work[10],
        work[11],
    )
    ijo = np.empty((3, n2))
    X = np.empty((3, n))
    Y = np.empty((3, n))
    for b in range(mass.size):
        m, it = mass[b], inertia[b]
        if m == 0.0 and it == 0.0:
            continue  # a point of interest (the tip) without mass
        for i in range(3):
            p[i] = pos[b, i]
            t[i] = rot[b, i, 2]
            pd[i] = 0.0
            wr[i] = 0.0
            bl[i] = ap[b, i]
            ba[i] = qdp[i] + ao[b, i]
            for c in range(n2):
                pd[i] += jp[b, i, c] * qd[c]
                wr[i] += jo[b, i, c] * qd[c]
            ws[i] = wb[i] + wr[i]
        # bias accelerations (J_dot xi_dot, F_q): w x (w x p) + 2 w x p_dot + Q_dot phi_dot x p + J_p_dot q_dot
        _cross3(wb, p, tmp)
        _cross3(wb, tmp, tmp2)
        _cross3(wb, pd, tmp)
        for i in range(3):
            bl[i] += tmp2[i] + 2.0 * tmp[i]
        _cross3(qdp, p, tmp)
        for i in range(3):
            bl[i] += tmp[i]
            fl[i] = m * bl[i]
        _cross3(wb, wr, tmp)
        for i in range(3):
            ba[i] += tmp[i]
        _inertia_times(it, t, ba, fa)
        _inertia_times(it, t, ws, tmp)
        _cross3(ws, tmp, tmp2)
        for i in range(3):
            fa[i] += tmp2[i]
        # h += L^T fl + L_w^T fa, G += L^T m g_q
        _cross3(p, fl, tmp)
        _cross3(p, gb, tmp2)
        for i in range(3):
            h[i] += fl[i]
            h[3 + i] += tmp[i] + fa[i]
            G[i] += m * gb[i]
            G[3 + i] += m * tmp2[i]
        for c in range(n2):
            s_h = 0.0
            s_g = 0.0
            for i in range(3):
                s_h += jp[b, i, c] * fl[i] + jo[b, i, c] * fa[i]
                s_g += jp[b, i, c] * gb[i]
            h[6 + c] += s_h
            G[6 + c] += m * s_g
        m_arm += m
        for i in range(3):
            first[i] += m * p[i]
        # M_nu: the attitude block, the couplings and the arm block (upper triangle)
        pp = p[0] * p[0] + p[1] * p[1] + p[2] * p[2]
        for i in range(3):
            for j in range(3):
                M[3 + i, 3 + j] += m * ((pp if i == j else 0.0) - p[i] * p[j]) + it * (
                    (1.0 if i == j else 0.0) + t[i] * t[j]
                )
        for c in range(n2):
            for i in range(3):
                tmp[i] = jo[b, i, c]
                col[i] = jp[b, i, c]
            _inertia_times(it, t, tmp, tmp2)
            _cross3(p, col, tmp)
            for i in range(3):
                ijo[i, c] = tmp2[i]
                M[i, 6 + c] += m * col[i]
                M[3 + i, 6 + c] += m * tmp[i] + tmp2[i]
        for r in range(n2):
            for c in range(r, n2):
                s = 0.0
                for i in range(3):
                    s += m * jp[b, i, r] * jp[b, i, c] + jo[b, i, r] * ijo[i, c]
                M[6 + r, 6 + c] += s
        if want_c:
            # X = skew(w) L + L_dot, Y = I_b (skew(w) L_w + L_w_dot) + skew(w_b) I_b L_w
            for j in range(n):
                for i in range(3):
                    col[i] = 0.0
                if j < 3:
                    col[j] = 1.0
                    _cross3(wb, col, tmp)
                    for i in range(3):
                        X[i, j] = tmp[i]
                        Y[i, j] = 0.0
                elif j < 6:
                    col[j - 3] = 1.0
                    _cross3(p, col, tmp)
                    _cross3(wb, tmp, tmp2)
                    _cross3(pd, col, tmp)
                    for i in range(3):
                        X[i, j] = -tmp2[i] - tmp[i]
                    _cross3(wb, col, tmp)
                    _inertia_times(it, t, tmp, tmp2)
                    _inertia_times(it, t, col, tmp)
                    _cross3(ws, tmp, fa)
                    for i in range(3):
                        Y[i, j] = tmp2[i] + fa[i]
                else:
                    c = j - 6
                    for i in range(3):
                        col[i] = jp[b, i, c]
                    _cross3(wb, col, tmp)
                    for i in range(3):
                        X[i, j] = tmp[i] + jpd[b, i, c]
                        col[i] = jo[b, i, c]
                    _cross3(wb, col, tmp)
                    for i in range(3):
                        tmp[i] += jod[b, i, c]
                    _inertia_times(it, t, tmp, tmp2)
                    for i in range(3):
                        tmp[i] = ijo[i, c]
                    _cross3(ws, tmp, fa)
                    for i in range(3):
                        Y[i, j] = tmp2[i] + fa[i]
            for j in range(n):
                for i in range(3):
                    tmp[i] = X[i, j]
                _cross3(p, tmp, tmp2)
                for i in range(3):
                    A[i, j] += m * X[i, j]
                    A[3 + i, j] += m * tmp2[i] + Y[i, j]
                for c in range(n2):
                    s = 0.0
                    for i in range(3):
                        s += m * jp[b, i, c] * X[i, j] + jo[b, i, c] * Y[i, j]
                    A[6 + c, j] += s
    # the arm's linear blocks: m_arm I and -skew(first moment)
    for i in range(3):
        M[i, i] += m_arm
        M[i, 3 + (i + 1) % 3] += first[(i + 2) % 3]
        M[i, 3 + (i + 2) % 3] -= first[(i + 1) % 3]
    for i in range(n):
        for j in range(i):
            M[i, j] = M[j, i]
    return M, h, G, first, A, R, Q, Qd


@njit(cache=True)
def _xi_terms(xi, xi_dot, model, chain):
    """B (eq. 19), C xi_dot (eq. 26), G (weight and the modes' K q) and U in xi rows."""
    d, grad = stop_penetration(xi, model)
    return _xi_terms_at(xi, xi_dot, model, chain, d, grad)


@njit(cache=True)
def _xi_terms_at(xi, xi_dot, model, chain, d, grad):
    """:func:`_xi_terms` with the end stop's ``stop_penetration`` (d, grad) at xi given."""
    M, h, Gl, first, _, R, Q, _ = _local_terms(xi, xi_dot, model, chain, False)
    scalars = model[MODAL_SCALARS]
    g = scalars[MODAL_SCALAR_GRAVITY]
    B = _to_xi_matrix(M, R, Q, True)
    n = xi.size
    for i in range(n):  # exact symmetry
        for j in range(i):
            B[i, j] = B[j, i]
    m_tot = scalars[MODAL_SCALAR_UAV_MASS] + model[MODAL_BODY_MASS].sum()
    for i in range(3):  # the translational block is exact without the round trip R (m I) R^T
        for j in range(3):
            B[i, j] = m_tot if i == j else 0.0
    G = _to_xi_vector(Gl, R, Q)
    G[0] = 0.0
    G[1] = 0.0
    G[2] = m_tot * g
    K = model[MODAL_STIFFNESS]
    U = g * (m_tot * xi[2] + R[2, 0] * first[0] + R[2, 1] * first[1] + R[2, 2] * first[2])
    for c in range(n - 6):
        G[6 + c] += K[c] * xi[6 + c]
        U += 0.5 * K[c] * xi[6 + c] ** 2
    if d > 0.0:  # the end stop's spring, k_s d^2 / 2 past the limit, its gradient k_s d grad
        k_s = scalars[MODAL_SCALAR_STOP_STIFFNESS]
        for c in range(n - 6):
            G[6 + c] += k_s * d * grad[c]
        U += 0.5 * k_s * d * d
    return B, _to_xi_vector(h, R, Q), G, U


@njit(cache=True)
def modal_dynamics_terms(xi, xi_dot, model):
    """(B, C xi_dot, G, U) at (xi, xi_dot): eqs. 19, 26, 25 and 20 over the modal chain."""
    return _xi_terms(xi, xi_dot, model, body_chain(xi, xi_dot, model, False))


@njit(cache=True)
def modal_coriolis_matrix(xi, xi_dot, model):
    """C(xi, xi_dot) = W^T (A W + M_nu W_dot) (Kane factorization: B_dot - 2 C skew)."""
    M, _, _, _, A, R, Q, Qd = _local_terms(xi, xi_dot, model, body_chain(xi, xi_dot, model, True), True)
    n = xi.size
    wb = matvec(Q, xi_dot[3:6])
    # W_dot = blkdiag(-skew(w) R^T, Q_dot, 0)
    Wd = np.zeros((n, n))
    for i in range(3):
        for j in range(3):
            Wd[i, j] = -(wb[(i + 1) % 3] * R[j, (i + 2) % 3] - wb[(i + 2) % 3] * R[j, (i + 1) % 3])
            Wd[3 + i, 3 + j] = Qd[i, j]
    MWd = np.zeros((n, n))
    for i in range(n):
        for j in range(6):
            for k in range(6):
                MWd[i, j] += M[i, k] * Wd[k, j]
    return _to_xi_matrix(A, R, Q, True) + _to_xi_matrix(MWd, R, Q, False)


# --- generalized forces of the inputs (eqs. 27-29), the tendons, the ground ------------------


@njit(cache=True)
def _tendon_forces(tensions, model, chain):
    """Generalized arm forces (2 modes,) of the tendon tensions (N) as routed."""
    n2 = model[MODAL_STIFFNESS].size
    out = np.zeros(n2)
    if tensions[0] == 0.0 and tensions[1] == 0.0 and tensions[2] == 0.0:
        return out
    if model[MODAL_SCALARS][MODAL_SCALAR_ROUTING] == ROUTING_CONTINUOUS:
        Dc = model[MODAL_CONTINUOUS_TENDONS]
        for c in range(n2):
            out[c] = Dc[c, 0] * tensions[0] + Dc[c, 1] * tensions[1] + Dc[c, 2] * tensions[2]
        return out
    pos, rot, jp, jo = chain[0], chain[1], chain[2], chain[3]
    d = model[MODAL_DISK_BODY]
    _, grads = _routed_tendons_at(pos, rot, jp, jo, d, model[MODAL_HOLES], model[MODAL_BASE_HOLES])
    for c in range(n2):
        out[c] = -(grads[0, c] * tensions[0] + grads[1, c] * tensions[1] + grads[2, c] * tensions[2])
    return out


@njit(cache=True)
def _input_forces(xi, inp, model, chain):
    n = xi.size
    R, Q, _ = euler_frames(xi, np.zeros(n))
    u = inp[MODAL_INPUT_U : MODAL_INPUT_U + n].copy()
    F = inp[MODAL_INPUT_BODY_FORCE : MODAL_INPUT_BODY_FORCE + 3].copy()
    tw = inp[MODAL_INPUT_WORLD_TORQUE : MODAL_INPUT_WORLD_TORQUE + 3]
    tau = inp[MODAL_INPUT_BODY_TORQUE : MODAL_INPUT_BODY_TORQUE + 3] + matvec_transposed(R, tw)
    ft = inp[MODAL_INPUT_TIP_FORCE : MODAL_INPUT_TIP_FORCE + 3]
    if ft[0] != 0.0 or ft[1] != 0.0 or ft[2] != 0.0:  # J_tip^T f through the exact tip Jacobian
        tip = int(model[MODAL_SCALARS][MODAL_SCALAR_TIP_BODY])
        ftb = matvec_transposed(R, ft)
        p = chain[0][tip].copy()
        x = np.empty(3)
        _cross3(p, ftb, x)
        for i in range(3):
            F[i] += ftb[i]
            tau[i] += x[i]
        for c in range(n - 6):
            u[6 + c] += chain[2][tip, 0, c] * ftb[0] + chain[2][tip, 1, c] * ftb[1] + chain[2][tip, 2, c] * ftb[2]
    u[0:3] += matvec(R, F)  # eq. 27
    u[3:6] += matvec_transposed(Q, tau)  # eq. 28 corrected
    u[6:] += _tendon_forces(inp[MODAL_INPUT_TENSIONS : MODAL_INPUT_TENSIONS + 3], model, chain)
    return u


@njit(cache=True)
def modal_input_forces(xi, inp, model):
    """Generalized forces (n,) of the held inputs (``MODAL_INPUT_*`` layout) at xi: u_gen, R_q F,
    Q^T tau (body and world torques), J_tip^T f at the tip, the tendons as routed."""
    return _input_forces(xi, inp, model, body_chain(xi, np.zeros(xi.size), model, False))


@njit(cache=True)
def modal_ground_forces(xi, xi_dot, model):
    """The landing gear on the ground: ``forces.ground_forces`` on the pose (the feet are on
    the UAV; the arm does not touch the ground there either)."""
    u = np.zeros(xi.size)
    g = ground_forces(xi[0:8], xi_dot[0:8], model[MODAL_GROUND])
    u[0:6] = g[0:6]
    return u


@njit(cache=True)
def modal_tip_contact(xi, xi_dot, model, chain, u):
    """The tip's contact with the surfaces (``contact.tip_contact`` through the chain's exact
    tip Jacobian), added to u; the ``contact.CONTACT_*`` array (zeros without surfaces)."""
    surfaces = model[MODAL_GROUND][MODEL_SURFACES]
    if surfaces.shape[0] == 0:
        return np.zeros(CONTACT_SIZE)
    tip = int(model[MODAL_SCALARS][MODAL_SCALAR_TIP_BODY])
    R, Q, _ = euler_frames(xi, xi_dot)
    return tip_contact(xi, xi_dot, R, Q, chain[0][tip].copy(), chain[2][tip].copy(), surfaces, u)


@njit(cache=True)
def modal_tip_contact_matrices(xi, xi_dot, model, chain):
    """(K, D): the tip contact's generalized stiffness and damping (n x n; ``contact.
    tip_contact_matrices`` through the chain's exact tip Jacobian), 0 x 0 without surfaces."""
    surfaces = model[MODAL_GROUND][MODEL_SURFACES]
    if surfaces.shape[0] == 0:
        return np.zeros((0, 0)), np.zeros((0, 0))
    tip = int(model[MODAL_SCALARS][MODAL_SCALAR_TIP_BODY])
    R, Q, _ = euler_frames(xi, xi_dot)
    return tip_contact_matrices(xi, xi_dot, R, Q, chain[0][tip].copy(), chain[2][tip].copy(), surfaces)


# --- equations of motion and integrators --------------------------------------------------


@njit(cache=True)
def stop_penetration(xi, model):
    """(d, grad): how far (rad) the backbone's total turning is past the end stop (<= 0 short
    of it) and its gradient over the modes (2 modes,): the direction the stop pushes back."""
    theta, grad = modal_total_turning_gradient(xi[6:], model[MODAL_COEF])
    return theta - model[MODAL_SCALARS][MODAL_SCALAR_STOP_ANGLE], grad


@njit(cache=True)
def _subtract_damping(xi, xi_dot, model, rhs):
    """rhs[6:] -= the Kelvin-Voigt D q_dot and the end stop's dissipative part
    (``section.stop_dissipation``; its spring is in G); nothing from the stop short of it."""
    d, grad = stop_penetration(xi, model)
    _subtract_damping_at(xi, xi_dot, model, rhs, d, grad)


@njit(cache=True)
def _subtract_damping_at(xi, xi_dot, model, rhs, d, grad):
    """:func:`_subtract_damping` with the end stop's ``stop_penetration`` (d, grad) at xi given."""
    D = model[MODAL_DAMPING]
    for c in range(xi.size - 6):
        rhs[6 + c] -= D[c] * xi_dot[6 + c]
    if d > 0.0:
        rate = 0.0
        for c in range(xi.size - 6):
            rate += grad[c] * xi_dot[6 + c]
        scalars = model[MODAL_SCALARS]
        f = stop_dissipation(d, rate, scalars[MODAL_SCALAR_STOP_STIFFNESS], scalars[MODAL_SCALAR_STOP_DAMPING])
        for c in range(xi.size - 6):
            rhs[6 + c] -= f * grad[c]


@njit(cache=True)
def modal_forces(y, inp, model):
    """(B, the force side B xi_ddot = u - C xi_dot - G - D q_dot) at the state y = [xi, xi_dot]."""
    B, rhs, _, _, _, _ = _forces(y, inp, model, False)
    return B, rhs


@njit(cache=True)
def modal_forces_stop(y, inp, model):
    """:func:`modal_forces`, the end stop's ``stop_penetration`` (d, grad) and the tip
    contact's stiffness and damping (``modal_tip_contact_matrices``) at y, computed once for
    the model and for an integrator's iteration matrix."""
    return _forces(y, inp, model, True)


@njit(cache=True)
def _forces(y, inp, model, contact_matrices):
    """:func:`modal_forces_stop`, the contact's matrices 0 x 0 unless ``contact_matrices``."""
    n = y.size // 2
    xi, xi_dot = y[:n], y[n:]
    d, grad = stop_penetration(xi, model)
    chain = body_chain(xi, xi_dot, model, False)
    B, h, G, _ = _xi_terms_at(xi, xi_dot, model, chain, d, grad)
    rhs = _input_forces(xi, inp, model, chain) + modal_ground_forces(xi, xi_dot, model) - h - G
    modal_tip_contact(xi, xi_dot, model, chain, rhs)
    if contact_matrices:
        K_c, D_c = modal_tip_contact_matrices(xi, xi_dot, model, chain)
    else:
        K_c, D_c = np.zeros((0, 0)), np.zeros((0, 0))
    _subtract_damping_at(xi, xi_dot, model, rhs, d, grad)
    return B, rhs, d, grad, K_c, D_c


@njit(cache=True)
def modal_acceleration(xi, xi_dot, u, model):
    """xi_ddot from eq. 24 for generalized forces u: B xi_ddot = u - C xi_dot - G - D q_dot."""
    chain = body_chain(xi, xi_dot, model, False)
    B, h, G, _ = _xi_terms(xi, xi_dot, model, chain)
    rhs = u - h - G
    _subtract_damping(xi, xi_dot, model, rhs)
    return cholesky_solve(B, rhs)


@njit(cache=True)
def modal_state_derivative(y, inp, model):
    """d/dt [xi, xi_dot] for the held inputs and the ground."""
    n = y.size // 2
    B, rhs = modal_forces(y, inp, model)
    out = np.empty(2 * n)
    out[:n] = y[n:]
    out[n:] = cholesky_solve(B, rhs)
    return out


@njit(cache=True)
def modal_rk4_advance(y, inp, dt, max_step, model):
    """Advance y by dt with classical RK4 sub-steps no longer than max_step (stable for the
    modes only below about 2.8 / |lambda|max: see the module docstring)."""
    steps = max(1, int(math.ceil(dt / max_step - 1e-9)))
    h = dt / steps
    y = y.copy()
    for _ in range(steps):
        k = modal_state_derivative(y, inp, model)
        total = k.copy()
        for node, weight in ((0.5, 2.0), (0.5, 2.0), (1.0, 1.0)):  # the classical tableau's stages 2-4
            k = modal_state_derivative(y + node * h * k, inp, model)
            total += weight * k
        y = y + (h / 6.0) * total
    return y


@njit(cache=True)
def _ros2_solve(S, B0, r_x, Br_v, gh, K, k_s, g):
    """(I - gamma h J) k = r for J = [[0, I], [-B0^-1 K, -B0^-1 D]] (K, D on the modes, plus the
    end stop's rank-one k_s g g^T, c_s g g^T when it is in J: k_s != 0), given r_x and B0 r_v,
    with S = B0 + gamma h D + (gamma h)^2 K: k_v from S k_v = B0 r_v - gamma h K r_x, then
    k_x = r_x + gamma h k_v."""
    n = r_x.size
    rhs = Br_v.copy()
    for c in range(n - 6):
        rhs[6 + c] -= gh * K[c] * r_x[6 + c]
    if k_s != 0.0:
        along = 0.0
        for c in range(n - 6):
            along += g[c] * r_x[6 + c]
        for c in range(n - 6):
            rhs[6 + c] -= gh * k_s * g[c] * along
    k_v = cholesky_solve(S, rhs)
    return r_x + gh * k_v, k_v


@njit(cache=True)
def modal_ros2_advance(y, inp, dt, max_step, model):
    """Advance y by dt with ROS2 steps no longer than max_step (module docstring):

        (I - gamma h J) k1 = f(y),  (I - gamma h J) k2 = f(y + h k1) - 2 k1,
        y+ = y + h (3 k1 + k2) / 2,

    J the Jacobian of the modes' elastic and damping forces with B frozen at the step's start,
    plus the end stop's spring and damper along its direction g when the arm is past the stop
    or could reach it within the step (total turning + 2 h its rate): the stop is far stiffer
    than the modes (``dynamics.stop_dynamics``), and the W-method stays second order for any J.
    An arm that cannot reach the stop within the step gets the J, and so every result, that it
    got without a stop."""
    steps = max(1, int(math.ceil(dt / max_step - 1e-9)))
    h = dt / steps
    n = y.size // 2
    K, D = model[MODAL_STIFFNESS], model[MODAL_DAMPING]
    scalars = model[MODAL_SCALARS]
    gh = ROS2_GAMMA * h
    y = y.copy()
    for _ in range(steps):
        B0, F0 = modal_forces(y, inp, model)
        S = B0.copy()
        for c in range(n - 6):
            S[6 + c, 6 + c] += gh * D[c] + gh * gh * K[c]
        d, g = stop_penetration(y[:n], model)
        rate = 0.0
        for c in range(n - 6):
            rate += g[c] * y[n + 6 + c]
        k_s = 0.0
        if d + 2.0 * h * max(rate, 0.0) > 0.0:
            k_s = scalars[MODAL_SCALAR_STOP_STIFFNESS]
            w = gh * scalars[MODAL_SCALAR_STOP_DAMPING] + gh * gh * k_s
            for a in range(n - 6):
                for b in range(n - 6):
                    S[6 + a, 6 + b] += w * g[a] * g[b]
        k1x, k1v = _ros2_solve(S, B0, y[n:], F0, gh, K, k_s, g)
        y2 = y.copy()
        y2[:n] += h * k1x
        y2[n:] += h * k1v
        B2, F2 = modal_forces(y2, inp, model)
        a2 = cholesky_solve(B2, F2)
        k2x, k2v = _ros2_solve(S, B0, y2[n:] - 2.0 * k1x, matvec(B0, a2 - 2.0 * k1v), gh, K, k_s, g)
        y[:n] += h * (1.5 * k1x + 0.5 * k2x)
        y[n:] += h * (1.5 * k1v + 0.5 * k2v)
    return y


@njit(cache=True)
def modal_rk4_step(y, inp, dt, max_step, rho_inf, newton_tol, h, max_substeps, bending_limit, model):
    """:func:`modal_step.modal_plant_step` by rk4 (rho_inf, newton_tol unused)."""
    if dt / max_step > max_substeps:
        return Stop.TOO_MANY_SUBSTEPS, y.copy(), h
    return modal_checked(modal_rk4_advance(y, inp, dt, max_step, model), h, bending_limit, model)


@njit(cache=True)
def modal_ros2_step(y, inp, dt, max_step, rho_inf, newton_tol, h, max_substeps, bending_limit, model):
    """:func:`modal_step.modal_plant_step` by ros2 (rho_inf, newton_tol unused)."""
    if dt / max_step > max_substeps:
        return Stop.TOO_MANY_SUBSTEPS, y.copy(), h
    return modal_checked(modal_ros2_advance(y, inp, dt, max_step, model), h, bending_limit, model)


@njit(cache=True)
def modal_checked(y_new, h, bending_limit, model):
    """``step._checked`` with the bending as the backbone's total turning."""
    if not all_finite(y_new):
        return Stop.NON_FINITE, y_new, h
    if modal_total_turning(y_new[6 : y_new.size // 2], model[MODAL_COEF]) > bending_limit:
        return Stop.BENT_TOO_FAR, y_new, h
    return Stop.STEPPED, y_new, h


@njit(cache=True)
def modal_tip(y, model):
    """World position (m) and velocity (m/s) of the arm tip in the modal state y = [xi,
    xi_dot] (2 n): the chain's point at the tip body, placed and moved by the UAV's pose,
    v = x_dot + omega x (R p) + R J_p q_dot with omega = R Q phi_dot."""
    n = y.size // 2
    xi, xi_dot = y[:n], y[n:]
    scalars = model[MODAL_SCALARS]
    tip = int(scalars[MODAL_SCALAR_TIP_BODY])
    chain = _chain_rates(
        xi[6:],
        xi_dot[6:],
        model[MODAL_COEF],
        model[MODAL_PIECE_LENGTHS],
        model[MODAL_BODY_SEG][tip : tip + 1],
        model[MODAL_BODY_SIGMA][tip : tip + 1],
        scalars[MODAL_SCALAR_BASE_OFFSET],
        False,
    )
    R, Q, _ = euler_frames(xi, xi_dot)
    arm = matvec(R, chain[0][0])  # R p
    omega = matvec(R, matvec(Q, xi_dot[3:6]))
    swing = np.empty(3)
    _cross3(omega, arm, swing)
    velocity = xi_dot[0:3] + swing + matvec(R, matvec(chain[2][0], xi_dot[6:]))
    return xi[0:3] + arm, velocity


@njit(cache=True)
def modal_total_turning_gradient(q, coef):
    """The backbone's total turning (rad, :func:`modal_total_turning`) and its gradient over
    q (1/rad per modal coordinate): sum_j coef[j, m] b_j / |b_j| (0 for a straight piece)."""
    modes = coef.shape[1]
    total = 0.0
    grad = np.zeros(2 * modes)
    for j in range(coef.shape[0]):
        bx = 0.0
        by = 0.0
        for m in range(modes):
            bx += coef[j, m] * q[2 * m]
            by += coef[j, m] * q[2 * m + 1]
        b = math.sqrt(bx * bx + by * by)
        total += b
        if b > 0.0:
            for m in range(modes):
                grad[2 * m] += coef[j, m] * bx / b
                grad[2 * m + 1] += coef[j, m] * by / b
    return total, grad


@njit(cache=True)
def modal_total_turning(q, coef):
    """The backbone's total turning (rad): the sum over the pieces of their bending angles
    |b_j|, b_j = sum_m coef[j, m] q_m. What ``arm.max_bending`` limits on the modal arm (the
    end stop's measure): it is theta = |u| for a pure mode 0 (the pieces' coefficients of mode
    0 sum to 1), bounds the angle between the base and tip tangents, and, unlike that angle,
    does not wrap past pi (a curled arm reads more, not less)."""
    return modal_total_turning_gradient(q, coef)[0]


@njit(cache=True)
def modal_bending_angle(q, coef):
    """Angle between the base and tip tangents (rad), theta of the CC model, for the modal
    coordinates q and the pieces' mean coefficients ``model[MODAL_COEF]``. The tip's chart is
    F = E_1 ... E_P (each piece's factor of the chain) and t = -F e3, so only F e3 is formed."""
    modes = coef.shape[1]
    f0, f1, f2 = 0.0, 0.0, 1.0
    E = np.empty((3, 3))
    for j in range(coef.shape[0] - 1, -1, -1):
        bx = 0.0
        by = 0.0
        for m in range(modes):
            bx += coef[j, m] * q[2 * m]
            by += coef[j, m] * q[2 * m + 1]
        w = bx * bx + by * by
        c1, _, _, c2, _, _, _, _, _ = curvature_functions(w)
        _rotation_factor(by, -bx, w, c1, c2, E)
        f0, f1, f2 = (
            E[0, 0] * f0 + E[0, 1] * f1 + E[0, 2] * f2,
            E[1, 0] * f0 + E[1, 1] * f1 + E[1, 2] * f2,
            E[2, 0] * f0 + E[2, 1] * f1 + E[2, 2] * f2,
        )
    return math.atan2(math.hypot(f0, f1), f2)


def _flush_stale_cache() -> None:
    """These kernels link in compiled code of the one-section kernels (curvature_functions,
    cholesky_solve, ground_forces, all_finite), and compile in the stop codes."""
    import sys

    from .. import stops
    from ..compiled_cache import compiled, flush_when_changed
    from . import MODULES

    flush_when_changed(compiled(sys.modules[__name__]), [*MODULES, stops], "modal")


_flush_stale_cache()
