"""Compiled (numba) kernels of the coupled Euler-Lagrange model.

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

Every model kernel takes the model constants as one argument ``model``: a plain tuple of
six arrays laid out as the ``MODEL_*`` and ``SCALAR_*`` index constants below say, built
once per parameter set by :func:`acms_fmu.model.dynamics.model_constants`. (Not a
``typing.NamedTuple``: numba types a NamedTuple argument in Python at every call from
Python, about 3 us, a plain tuple in C.) The held inputs (``INPUT_*``), the outputs of :func:`plant_outputs`
(``OUT_*``) and the plant's output block (``BLOCK_*``) are laid out by index constants
too; numba compiles module-level integers in as constants.
"""
from __future__ import annotations

import itertools
import math

import numpy as np
from numba import njit

from .stops import Stop

# --- layouts: the model constants, the held inputs, the allocation constants --------------

#: Positions in the model-constants tuple (see :func:`acms_fmu.model.dynamics.model_constants`).
#: Per arm body (backbone quadrature nodes, then disks): its s / l, mass (kg), transverse
#: and axial inertia (kg m^2) about its own axes; then the UAV's 3x3 inertia (kg m^2, F_q)
#: and the scalars (one float64 array: numba passes six arrays in a tuple faster than 19 items).
(MODEL_BODY_SIGMA, MODEL_BODY_MASS, MODEL_BODY_INERTIA_TRANSVERSE, MODEL_BODY_INERTIA_AXIAL, MODEL_UAV_INERTIA,
 MODEL_SCALARS) = range(6)
#: Positions in model[MODEL_SCALARS]: arm length l (m), arm base below the UAV centre (m), UAV
#: mass (kg), gravity (m/s^2), bending stiffness k_el (N m/rad, eq. 22 corrected), bending
#: damping mu_b (N m s/rad, eq. 12 corrected), ground plane on (1) or off (0), its height (m),
#: stiffness (N/m), damping (N s/m), friction coefficient (-), slip speed (m/s), landing-gear
#: height and radius (m), the bending end stop's angle (rad), stiffness (N m/rad) and damping
#: (N m s/rad: critical times arm.stop_damping_ratio, see ``dynamics.stop_damping``).
(SCALAR_ARM_LENGTH, SCALAR_BASE_OFFSET, SCALAR_UAV_MASS, SCALAR_GRAVITY, SCALAR_BENDING_STIFFNESS,
 SCALAR_BENDING_DAMPING, SCALAR_GROUND_ON, SCALAR_GROUND_HEIGHT, SCALAR_GROUND_STIFFNESS, SCALAR_GROUND_DAMPING,
 SCALAR_GROUND_FRICTION, SCALAR_GROUND_SLIP_SPEED, SCALAR_GEAR_HEIGHT, SCALAR_GEAR_RADIUS, SCALAR_STOP_ANGLE,
 SCALAR_STOP_STIFFNESS, SCALAR_STOP_DAMPING) = range(17)
SCALAR_COUNT = SCALAR_STOP_DAMPING + 1

#: Offsets in the held input vector of :func:`input_forces` (sizes in the comments):
#: generalized forces u_gen (8; its arm part, 2, from INPUT_U_ARM), the rotors' body force F (3)
#: and torque tau (3) in F_q, a world torque on the UAV (3) and a world force at the arm tip (3).
INPUT_U, INPUT_BODY_FORCE, INPUT_BODY_TORQUE, INPUT_WORLD_TORQUE, INPUT_TIP_FORCE = 0, 8, 11, 14, 17
INPUT_U_ARM = 6
INPUT_SIZE = INPUT_TIP_FORCE + 3

#: Positions in the rotor-allocation tuple of :func:`allocate_thrusts` (``RotorAllocator.constants``):
#: A (6 x n, eq. 30), its pseudo-inverse, its null space (n x (n - 6), orthonormal columns), the
#: row-weighted A, the row weights (6,) and the largest thrust t_max (N).
ROTOR_A, ROTOR_PINV, ROTOR_NULL, ROTOR_WEIGHTED_A, ROTOR_WEIGHTS, ROTOR_T_MAX = range(6)
#: Positions in the tendon-allocation tuple of :func:`tendon_tensions` (``TendonAllocator.constants``):
#: the rule (0 force-sector, 1 Table 2), D_ten (2 x 3, eq. 35), the tendons in counter-clockwise
#: order, their directions (rad, in [0, 2 pi)) and the largest tension f_max (N).
TENDON_RULE, TENDON_D_TEN, TENDON_ORDER, TENDON_ANGLES, TENDON_F_MAX = range(5)


# --- constant-curvature arm kinematics (eqs. 6-8; eq. 8 corrected: the exact J_o; see
# --- kinematics for the formulas) ---------------------------------------------------------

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


# --- multirotor attitude (eqs. 1-3) --------------------------------------------------------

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


# The small 3-vector helpers are plain compiled functions: LLVM inlines them into every
# caller anyway, while numba's own inlining (inline="always") typed and lowered them again
# at every call site, about a third of the plant's compile time. Only the large per-body
# pieces that LLVM would leave as calls (_euler, _section, _arm_body, ...) are inlined by
# numba: as calls returning many tuples they made a model evaluation about 40 % slower.

@njit(cache=True)
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True)
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True)
def _axpy(alpha, x, y):
    """alpha x + y for 3-tuples."""
    return (alpha * x[0] + y[0], alpha * x[1] + y[1], alpha * x[2] + y[2])


@njit(cache=True)
def _add(x, y):
    return (x[0] + y[0], x[1] + y[1], x[2] + y[2])


@njit(cache=True)
def _comb(a, x, b, y):
    """a x + b y for 2-column combinations such as J u_dot."""
    return (a * x[0] + b * y[0], a * x[1] + b * y[1], a * x[2] + b * y[2])


@njit(cache=True)
def _inertia_mul(it, di, t, x):
    """(it I + di t t^T) x: the inertia of an axisymmetric body about its axis t."""
    return _axpy(di * _dot(t, x), t, (it * x[0], it * x[1], it * x[2]))


@njit(cache=True)
def _matvec3(A, x):
    return (A[0, 0] * x[0] + A[0, 1] * x[1] + A[0, 2] * x[2],
            A[1, 0] * x[0] + A[1, 1] * x[1] + A[1, 2] * x[2],
            A[2, 0] * x[0] + A[2, 1] * x[1] + A[2, 2] * x[2])


@njit(cache=True)
def _matvec(A, x):
    """A x for a small dense matrix. Loops rather than numba's BLAS-backed ``@``, which costs
    far more to compile (per operand layout) and, at these sizes, more per call."""
    m, n = A.shape
    y = np.empty(m)
    for i in range(m):
        s = 0.0
        for j in range(n):
            s += A[i, j] * x[j]
        y[i] = s
    return y


@njit(cache=True)
def _put(dst, at, src, start, n):
    """dst[at:at + n] = src[start:start + n] as a loop: numba's slice assignment links in the
    string formatting of its shape-mismatch error, seconds of compiling per caller."""
    for i in range(n):
        dst[at + i] = src[start + i]


@njit(cache=True)
def _gradient(A, b, x):
    """A^T (b - A x): minus the gradient of |A x - b|^2 / 2 (loops, as in :func:`_matvec`:
    no array arithmetic, no transposed layout to compile)."""
    m, n = A.shape
    r = _matvec(A, x)
    g = np.zeros(n)
    for i in range(m):
        r[i] = b[i] - r[i]
        for j in range(n):
            g[j] += A[i, j] * r[i]
    return g


# The allocation's array helpers are loops: numpy's reductions and ufuncs (abs, min, max,
# minimum, maximum) each compile their own machinery into every kernel that uses them,
# seconds in all on a cold cache.

@njit(cache=True)
def _abs_max(a):
    """max |a| over the elements of a (a non-empty array); NaN if any is NaN (as numpy's)."""
    m = 0.0
    for v in a.flat:
        if v != v:
            return v
        m = max(m, abs(v))
    return m


@njit(cache=True)
def _in_box(x, lo, hi):
    """True if lo <= x_i <= hi for every element (False for NaN)."""
    for v in x:
        if not (v >= lo and v <= hi):
            return False
    return True


@njit(cache=True)
def _min(x):
    """The smallest element of a non-empty vector (NaN if one is NaN, as x.min())."""
    m = x[0]
    for v in x:
        if v < m or v != v:
            m = v
    return m


@njit(cache=True)
def _clip(x, lo, hi):
    """x clipped to [lo, hi] elementwise, a new array (as np.minimum(np.maximum(x, lo), hi))."""
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        v = x[i]
        if v < lo:
            v = lo
        if v > hi:
            v = hi
        out[i] = v
    return out


# --- section kinematics with time derivatives (eqs. 6-10; J_p_dot, J_o_dot for eq. 26) ------

@njit(cache=True, inline="always")
def _section_position(ux, uy, a, length, offset, c1, c1p, c2, c2p):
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


@njit(cache=True)
def _tip_position(ux, uy, length, offset):
    """Tip position p and the columns of J_p (the section s = l, F_q 3-tuples): all that the
    tip force and the tip outputs need of :func:`_section`."""
    c1, c1p, _, c2, c2p, _, _, _, _ = curvature_functions(ux * ux + uy * uy)
    return _section_position(ux, uy, 1.0, length, offset, c1, c1p, c2, c2p)


@njit(cache=True, inline="always")
def _section(ux, uy, uxd, uyd, a, length, offset):
    """Arm section at s = a l, all in F_q, as 3-tuples: p, t, the columns of J_p, J_o and
    of their time derivatives J_p_dot, J_o_dot (the constant-curvature formulas)."""
    a2 = a * a
    w = a2 * (ux * ux + uy * uy)
    d = ux * uxd + uy * uyd
    c1, c1p, c1pp, c2, c2p, c2pp, c5, c5p, _ = curvature_functions(w)
    wd = 2.0 * a2 * d
    la2 = length * a2
    p, jp0, jp1 = _section_position(ux, uy, a, length, offset, c1, c1p, c2, c2p)
    t = (a * c2 * ux, a * c2 * uy, -(1.0 - w * c1))
    # time derivatives (w_dot = 2 a^2 u.u_dot)
    g1 = 2.0 * a2 * la2
    e2 = 2.0 * a2 * c1pp * d
    zz = -2.0 * length * a * a2
    jpd0 = (g1 * (c1p * d + e2 * ux * ux + c1p * 2.0 * uxd * ux),
            g1 * (e2 * uy * ux + c1p * (uyd * ux + uy * uxd)),
            zz * (2.0 * a2 * c2pp * d * ux + c2p * uxd))
    jpd1 = (g1 * (e2 * ux * uy + c1p * (uxd * uy + ux * uyd)),
            g1 * (c1p * d + e2 * uy * uy + c1p * 2.0 * uyd * uy),
            zz * (2.0 * a2 * c2pp * d * uy + c2p * uyd))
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
    vy = _cross(v, y)
    vvy = _cross(v, vy)
    vdy = _cross(vd, y)
    col = (a * (y[0] + c1 * vy[0] + c5 * vvy[0]),
           a * (y[1] + c1 * vy[1] + c5 * vvy[1]),
           a * (y[2] + c1 * vy[2] + c5 * vvy[2]))
    s1 = _cross(vd, vy)
    s2 = _cross(v, vdy)
    cold = (a * (c1d * vy[0] + c1 * vdy[0] + c5d * vvy[0] + c5 * (s1[0] + s2[0])),
            a * (c1d * vy[1] + c1 * vdy[1] + c5d * vvy[1] + c5 * (s1[1] + s2[1])),
            a * (c1d * vy[2] + c1 * vdy[2] + c5d * vvy[2] + c5 * (s1[2] + s2[2])))
    return col, cold


@njit(cache=True)
def _add_body_force(out, p, jp0, jp1, jo0, jo1, f, tau):
    """out += L^T f + L_w^T tau (nu coordinates) for a force f and torque tau on an arm body
    at p, with L = [I, -skew(p), J_p] and L_w = [0, I, J_o] (F_q components)."""
    pxf = _cross(p, f)
    for i in range(3):
        out[i] += f[i]
        out[3 + i] += pxf[i] + tau[i]
    out[6] += _dot(jp0, f) + _dot(jo0, tau)
    out[7] += _dot(jp1, f) + _dot(jo1, tau)


# --- eq. 19: mass matrix by the Kane sum over the bodies (UAV, backbone nodes, disks; the
# --- kinetic energy of eqs. 13-18 discretized), with eq. 26's Coriolis terms (Kane
# --- factorization) and the gravity part of G (eqs. 20-23, 25) -------------------------------

# Three sums over the same bodies, one per use, so that each FMU compiles only the one it
# calls (the plant the bias, the controller the product C_half v; each takes seconds to
# compile on a cold cache): :func:`_mass_bias_gravity`, :func:`_mass_gravity_coriolis_times`
# and :func:`_coriolis_half`. All sums are in F_q components and nu coordinates.

@njit(cache=True, inline="always")
def _frame_rates(xi, xi_dot, model):
    """R_q, Q, Q_dot, the body rates omega^q = Q phi_dot, Q_dot phi_dot and gravity in F_q
    (R_q^T g e3): what every body sum starts from."""
    g = model[MODEL_SCALARS][SCALAR_GRAVITY]
    R, Q, Qd = _euler(xi, xi_dot)
    phid = (xi_dot[3], xi_dot[4], xi_dot[5])
    gb = (g * R[2, 0], g * R[2, 1], g * R[2, 2])
    return R, Q, Qd, _matvec3(Q, phid), _matvec3(Qd, phid), gb


@njit(cache=True, inline="always")
def _arm_body(model, b, xi, xi_dot, wb):
    """Arm body b: its mass m, transverse inertia ti, axial minus transverse inertia di, its
    section (see :func:`_section`) and its velocity pd, arm and total angular velocity wr, ws."""
    scalars = model[MODEL_SCALARS]
    m, ti = model[MODEL_BODY_MASS][b], model[MODEL_BODY_INERTIA_TRANSVERSE][b]
    di = model[MODEL_BODY_INERTIA_AXIAL][b] - ti
    uxd, uyd = xi_dot[6], xi_dot[7]
    sec = _section(xi[6], xi[7], uxd, uyd, model[MODEL_BODY_SIGMA][b], scalars[SCALAR_ARM_LENGTH],
                   scalars[SCALAR_BASE_OFFSET])
    _, _, jp0, jp1, jo0, jo1, _, _, _, _ = sec
    pd = _comb(uxd, jp0, uyd, jp1)
    wr = _comb(uxd, jo0, uyd, jo1)
    return m, ti, di, sec, pd, wr, _add(wb, wr)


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
    pxg = _cross(p, gb)
    for i in range(3):
        G[3 + i] += m * pxg[i]
    G[6] += m * _dot(jp0, gb)
    G[7] += m * _dot(jp1, gb)
    pp = _dot(p, p)
    for i in range(3):
        for j in range(i, 3):
            M[3 + i, 3 + j] += m * ((pp if i == j else 0.0) - p[i] * p[j]) + di * t[i] * t[j] \
                + (ti if i == j else 0.0)
    ibjo0 = _inertia_mul(ti, di, t, jo0)
    ibjo1 = _inertia_mul(ti, di, t, jo1)
    pxj0 = _cross(p, jp0)
    pxj1 = _cross(p, jp1)
    for i in range(3):
        M[i, 6] += m * jp0[i]
        M[i, 7] += m * jp1[i]
        M[3 + i, 6] += m * pxj0[i] + ibjo0[i]
        M[3 + i, 7] += m * pxj1[i] + ibjo1[i]
    M[6, 6] += m * _dot(jp0, jp0) + _dot(jo0, ibjo0)
    M[6, 7] += m * _dot(jp0, jp1) + _dot(jo0, ibjo1)
    M[7, 7] += m * _dot(jp1, jp1) + _dot(jo1, ibjo1)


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
def _mass_bias_gravity(xi, xi_dot, model):
    """M_b (8x8), the bias h_nu = C xi_dot (Kane: the J_dot xi_dot terms), G_nu and the
    arm's first moment (kg m, F_q); and R_q, Q."""
    R, Q, Qd, wb, qdp, gb = _frame_rates(xi, xi_dot, model)
    Iq = model[MODEL_UAV_INERTIA]
    M, G = _uav_mass_gravity(model, gb)
    h = np.zeros(8)
    hq = _add(_matvec3(Iq, qdp), _cross(wb, _matvec3(Iq, wb)))
    for i in range(3):
        h[3 + i] += hq[i]
    uxd, uyd = xi_dot[6], xi_dot[7]
    m_arm = 0.0
    first = (0.0, 0.0, 0.0)
    for b in range(model[MODEL_BODY_SIGMA].shape[0]):
        m, ti, di, sec, pd, wr, ws = _arm_body(model, b, xi, xi_dot, wb)
        p, t, jp0, jp1, jo0, jo1, jpd0, jpd1, jod0, jod1 = sec
        # bias accelerations (the J_dot xi_dot terms), F_q components
        bl = _add(_add(_cross(wb, _cross(wb, p)), _axpy(2.0, _cross(wb, pd), _cross(qdp, p))),
                  _comb(uxd, jpd0, uyd, jpd1))
        ba = _add(_add(qdp, _comb(uxd, jod0, uyd, jod1)), _cross(wb, wr))
        fl = (m * bl[0], m * bl[1], m * bl[2])
        fa = _add(_inertia_mul(ti, di, t, ba), _cross(ws, _inertia_mul(ti, di, t, ws)))
        _add_body_force(h, p, jp0, jp1, jo0, jo1, fl, fa)
        _add_body_mass_gravity(M, G, m, ti, di, p, t, jp0, jp1, jo0, jo1, gb)
        m_arm += m
        first = _axpy(m, p, first)
    _add_arm_translation(M, G, m_arm, first, gb)
    return M, h, G, first, R, Q


@njit(cache=True)
def _mass_gravity_coriolis_times(xi, xi_dot, model, v):
    """M_b (8x8), G_nu and C_half v (8,) for a vector v in xi coordinates, with C = W^T C_half
    (eq. 39 needs C xr_dot; the product costs a fifth of the matrix); and R_q, Q."""
    R, Q, Qd, wb, _, gb = _frame_rates(xi, xi_dot, model)
    Iq = model[MODEL_UAV_INERTIA]
    M, G = _uav_mass_gravity(model, gb)
    cv = np.zeros(8)
    # the attitude part of v as its F_q images Q v_att, Q_dot v_att
    v_att = (v[3], v[4], v[5])
    e_v, ed_v = _matvec3(Q, v_att), _matvec3(Qd, v_att)
    col = _add(_matvec3(Iq, _add(ed_v, _cross(wb, e_v))), _cross(wb, _matvec3(Iq, e_v)))
    for i in range(3):
        cv[3 + i] += col[i]
    m_arm = 0.0
    first = (0.0, 0.0, 0.0)
    for b in range(model[MODEL_BODY_SIGMA].shape[0]):
        m, ti, di, sec, pd, _, ws = _arm_body(model, b, xi, xi_dot, wb)
        p, t, jp0, jp1, jo0, jo1, jpd0, jpd1, jod0, jod1 = sec
        _add_body_mass_gravity(M, G, m, ti, di, p, t, jp0, jp1, jo0, jo1, gb)
        m_arm += m
        first = _axpy(m, p, first)
        _coriolis_body_times(cv, m, ti, di, t, p, pd, wb, ws, e_v, ed_v, v[6], v[7], jp0, jp1, jo0, jo1, jpd0,
                             jpd1, jod0, jod1)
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
        col = _add(_matvec3(Iq, _add(ed, _cross(wb, e))), _cross(wb, _matvec3(Iq, e)))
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
            colA = _add(_add(_cross(e, pd), _cross(ed, p)), _cross(_cross(p, e), wb))
            colW = _add(ed, _cross(wb, e))
            jw = e
        else:
            jpk, jok = (jp0, jo0) if j == 3 else (jp1, jo1)
            jpdk, jodk = (jpd0, jod0) if j == 3 else (jpd1, jod1)
            colA = _add(jpdk, _cross(wb, jpk))
            colW = _add(jodk, _cross(wb, jok))
            jw = jok
        mA = (m * colA[0], m * colA[1], m * colA[2])
        Y = _add(_inertia_mul(ti, di, t, colW), _cross(ws, _inertia_mul(ti, di, t, jw)))
        pxa = _cross(p, mA)
        col = 3 + j
        for i in range(3):
            C[i, col] += mA[i]
            C[3 + i, col] += pxa[i] + Y[i]
        C[6, col] += _dot(jp0, mA) + _dot(jo0, Y)
        C[7, col] += _dot(jp1, mA) + _dot(jo1, Y)


@njit(cache=True)
def _coriolis_body_times(cv, m, ti, di, t, p, pd, wb, ws, e_v, ed_v, v6, v7, jp0, jp1, jo0, jo1, jpd0, jpd1, jod0,
                         jod1):
    """Adds one arm body's C_half v to cv: :func:`_coriolis_body`'s columns are linear in
    the column's direction, so their combination with the weights v is one column built
    from the combined directions (e_v = Q v_att, ed_v = Q_dot v_att and v6, v7 on the arm)."""
    jp_v, jo_v = _comb(v6, jp0, v7, jp1), _comb(v6, jo0, v7, jo1)
    jpd_v, jod_v = _comb(v6, jpd0, v7, jpd1), _comb(v6, jod0, v7, jod1)
    colA = _add(_add(_add(_cross(e_v, pd), _cross(ed_v, p)), _cross(_cross(p, e_v), wb)),
                _add(jpd_v, _cross(wb, jp_v)))
    colW = _add(_add(ed_v, _cross(wb, e_v)), _add(jod_v, _cross(wb, jo_v)))
    jw = _add(e_v, jo_v)
    mA = (m * colA[0], m * colA[1], m * colA[2])
    Y = _add(_inertia_mul(ti, di, t, colW), _cross(ws, _inertia_mul(ti, di, t, jw)))
    _add_body_force(cv, p, jp0, jp1, jo0, jo1, mA, Y)


@njit(cache=True)
def _to_xi_rows(R, Q, v, out):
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
    scalars = model[MODEL_SCALARS]
    M, h, G, first, R, Q = _mass_bias_gravity(xi, xi_dot, model)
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
        _to_xi_rows(R, Q, T[:, j], col)
        for i in range(j + 1):
            B[i, j] = col[i]
    for i in range(8):  # exact symmetry
        for j in range(i):
            B[i, j] = B[j, i]
    hx = np.empty(8)
    _to_xi_rows(R, Q, h, hx)
    Gx = np.empty(8)
    _to_xi_rows(R, Q, G, Gx)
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
    U = g * (m_tot * xi[2] + R[2, 0] * first[0] + R[2, 1] * first[1] + R[2, 2] * first[2]) \
        + 0.5 * k_el * (xi[6] ** 2 + xi[7] ** 2)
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
        _to_xi_rows(R, Q, C[:, j], col)
        for i in range(8):
            out[i, j] = col[i]
    return out


# --- equations of motion: eq. 24 with eq. 12's damping (corrected: D = mu_b |u_dot|^2 / 2) ---

@njit(cache=True)
def cholesky_solve(B, rhs):
    """Solve B x = rhs for symmetric positive definite B (small, dense)."""
    n = B.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = B[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            raise np.linalg.LinAlgError("mass matrix is not positive definite")
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = B[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    y = np.empty(n)
    for i in range(n):
        s = rhs[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    return x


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


@njit(cache=True, inline="always")
def _subtract_damping(xi, xi_dot, scalars, rhs):
    """rhs[6:8] -= dD/du_dot (eq. 12 corrected: mu_b u_dot) and the end stop's dissipative
    part (its spring is in G); the stop adds nothing short of the limit."""
    mu_b = scalars[SCALAR_BENDING_DAMPING]
    rhs[6] -= mu_b * xi_dot[6]
    rhs[7] -= mu_b * xi_dot[7]
    d, nx, ny = stop_penetration(xi[6], xi[7], scalars[SCALAR_STOP_ANGLE])
    if d > 0.0:
        f = stop_dissipation(d, nx * xi_dot[6] + ny * xi_dot[7], scalars[SCALAR_STOP_STIFFNESS],
                             scalars[SCALAR_STOP_DAMPING])
        rhs[6] -= f * nx
        rhs[7] -= f * ny


@njit(cache=True)
def acceleration(xi, xi_dot, u, model):
    """xi_ddot from eq. 24: B xi_ddot = u - C xi_dot - G - dD/dxi_dot (eq. 12 damping)."""
    scalars = model[MODEL_SCALARS]
    B, h, G, _ = dynamics_terms(xi, xi_dot, model)
    rhs = np.empty(8)
    for i in range(8):
        rhs[i] = u[i] - h[i] - G[i]
    _subtract_damping(xi, xi_dot, scalars, rhs)
    return cholesky_solve(B, rhs)


# --- generalized forces of the inputs (eqs. 27-29; eq. 28 corrected: u_att = Q^T tau) -------

@njit(cache=True)
def input_forces(xi, inp, model):
    """Generalized forces of the held inputs at the state xi.

    ``inp`` is laid out as the ``INPUT_*`` offsets say: u_gen (8, generalized, e.g. the
    tendons' D_ten F_ten of eq. 29 and world forces on the UAV), body force F and torque
    tau of the rotors (F_q), a world torque on the UAV, a world force at the arm tip.
    Eqs. 27-28: u_pos = R_q F, u_att = Q^T tau; a world torque enters as T_q^T tau_w, a
    tip force as J_tip^T f.
    """
    scalars = model[MODEL_SCALARS]
    R, Q, _ = _euler(xi, np.zeros(8))
    u = inp[INPUT_U:INPUT_U + 8].copy()
    F = (inp[INPUT_BODY_FORCE], inp[INPUT_BODY_FORCE + 1], inp[INPUT_BODY_FORCE + 2])
    tw = (inp[INPUT_WORLD_TORQUE], inp[INPUT_WORLD_TORQUE + 1], inp[INPUT_WORLD_TORQUE + 2])
    ft = (inp[INPUT_TIP_FORCE], inp[INPUT_TIP_FORCE + 1], inp[INPUT_TIP_FORCE + 2])
    # world vectors to F_q: R^T x
    twb = (R[0, 0] * tw[0] + R[1, 0] * tw[1] + R[2, 0] * tw[2],
           R[0, 1] * tw[0] + R[1, 1] * tw[1] + R[2, 1] * tw[2],
           R[0, 2] * tw[0] + R[1, 2] * tw[1] + R[2, 2] * tw[2])
    tau = (inp[INPUT_BODY_TORQUE] + twb[0], inp[INPUT_BODY_TORQUE + 1] + twb[1], inp[INPUT_BODY_TORQUE + 2] + twb[2])
    if ft[0] != 0.0 or ft[1] != 0.0 or ft[2] != 0.0:
        ftb = (R[0, 0] * ft[0] + R[1, 0] * ft[1] + R[2, 0] * ft[2],
               R[0, 1] * ft[0] + R[1, 1] * ft[1] + R[2, 1] * ft[2],
               R[0, 2] * ft[0] + R[1, 2] * ft[1] + R[2, 2] * ft[2])
        p, jp0, jp1 = _tip_position(xi[6], xi[7], scalars[SCALAR_ARM_LENGTH], scalars[SCALAR_BASE_OFFSET])
        F = _add(F, ftb)
        tau = _add(tau, _cross(p, ftb))
        u[6] += _dot(jp0, ftb)
        u[7] += _dot(jp1, ftb)
    for i in range(3):
        u[i] += R[i, 0] * F[0] + R[i, 1] * F[1] + R[i, 2] * F[2]
        u[3 + i] += Q[0, i] * tau[0] + Q[1, i] * tau[1] + Q[2, i] * tau[2]
    return u


@njit(cache=True)
def ground_forces(xi, xi_dot, model):
    """Generalized forces of the ground plane on the four landing-gear feet (zero if off).

    Per foot in contact (penetration d > 0): normal force N = max(k d - c v_z, 0) and
    regularized Coulomb friction -mu N v_t / sqrt(|v_t|^2 + v_slip^2) against the foot's
    horizontal velocity. Each force enters as J_foot^T F. (An addition to the paper.)
    """
    scalars = model[MODEL_SCALARS]
    u = np.zeros(8)
    if scalars[SCALAR_GROUND_ON] == 0.0:
        return u
    z0, k, c = scalars[SCALAR_GROUND_HEIGHT], scalars[SCALAR_GROUND_STIFFNESS], scalars[SCALAR_GROUND_DAMPING]
    mu, vs = scalars[SCALAR_GROUND_FRICTION], scalars[SCALAR_GROUND_SLIP_SPEED]
    h, rg = scalars[SCALAR_GEAR_HEIGHT], scalars[SCALAR_GEAR_RADIUS]
    R, Q, _ = _euler(xi, xi_dot)
    wb = _matvec3(Q, (xi_dot[3], xi_dot[4], xi_dot[5]))
    a = rg / math.sqrt(2.0)
    for sx, sy in ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)):
        b = (sx * a, sy * a, -h)
        rb = _matvec3(R, b)
        pz = xi[2] + rb[2]
        d = z0 - pz
        if d <= 0.0:
            continue
        vb = _matvec3(R, _cross(wb, b))
        vx, vy, vz = xi_dot[0] + vb[0], xi_dot[1] + vb[1], xi_dot[2] + vb[2]
        n = k * d - c * vz
        if n <= 0.0:
            continue
        s = mu * n / math.sqrt(vx * vx + vy * vy + vs * vs)
        F = (-s * vx, -s * vy, n)
        u[0] += F[0]
        u[1] += F[1]
        u[2] += F[2]
        # body torque b x (R^T F), generalized by Q^T
        Fb = (R[0, 0] * F[0] + R[1, 0] * F[1] + R[2, 0] * F[2],
              R[0, 1] * F[0] + R[1, 1] * F[1] + R[2, 1] * F[2],
              R[0, 2] * F[0] + R[1, 2] * F[1] + R[2, 2] * F[2])
        tq = _cross(b, Fb)
        for i in range(3):
            u[3 + i] += Q[0, i] * tq[0] + Q[1, i] * tq[1] + Q[2, i] * tq[2]
    return u


@njit(cache=True)
def state_derivative(y, inp, model):
    """d/dt [xi, xi_dot] (eq. 24 as a first-order system) for the held inputs ``inp`` (see
    :func:`input_forces`) and the ground."""
    xi = y[0:8]
    xi_dot = y[8:16]
    out = np.empty(16)
    _put(out, 0, xi_dot, 0, 8)
    u = input_forces(xi, inp, model)
    ground = ground_forces(xi, xi_dot, model)
    for i in range(8):
        u[i] += ground[i]
    _put(out, 8, acceleration(xi, xi_dot, u, model), 0, 8)
    return out


# --- adaptive sliding mode control (eqs. 36-40; eq. 37 corrected) ----------------------------

@njit(cache=True)
def wrap_angle(a):
    """An angle (rad; a float or an array) wrapped to (-pi, pi], the range of atan2: the one
    wrapping convention of the package (controller errors, reports)."""
    return -((-a + math.pi) % (2.0 * math.pi) - math.pi)


@njit(cache=True)
def model_force(xi, xi_dot, xr_dot, xr_ddot, model):
    """B xr_ddot + C(xi, xi_dot) xr_dot + G + dD/dxi_dot(xr_dot) in one pass (eq. 39's model
    terms; the damping term, eq. 12, is an addition).

    Uses B = W^T M_b W and C = W^T C_half without forming either in xi coordinates, and
    C_half xr_dot without forming C_half.
    """
    scalars = model[MODEL_SCALARS]
    M, G, cv, R, Q = _mass_gravity_coriolis_times(xi, xi_dot, model, xr_dot)
    # W xr_ddot = [R^T a_pos, Q a_att, a_arm]
    v = np.empty(8)
    for i in range(3):
        v[i] = R[0, i] * xr_ddot[0] + R[1, i] * xr_ddot[1] + R[2, i] * xr_ddot[2]
        v[3 + i] = Q[i, 0] * xr_ddot[3] + Q[i, 1] * xr_ddot[4] + Q[i, 2] * xr_ddot[5]
    v[6] = xr_ddot[6]
    v[7] = xr_ddot[7]
    f = _matvec(M, v) + cv + G
    out = np.empty(8)
    _to_xi_rows(R, Q, f, out)
    k_el, mu_b = scalars[SCALAR_BENDING_STIFFNESS], scalars[SCALAR_BENDING_DAMPING]
    out[6] += k_el * xi[6] + mu_b * xr_dot[6]
    out[7] += k_el * xi[7] + mu_b * xr_dot[7]
    return out


@njit(cache=True)
def body_wrench(xi, u):
    """Invert eqs. 27-28: [F; tau] = [R_q^T u_pos; Q^-T u_att] (Q singular at pitch = +-90 deg)."""
    R, _, _ = _euler(xi, np.zeros(8))
    cr, sr = math.cos(xi[3]), math.sin(xi[3])
    cp, sp = math.cos(xi[4]), math.sin(xi[4])
    w = np.empty(6)
    for i in range(3):
        w[i] = R[0, i] * u[0] + R[1, i] * u[1] + R[2, i] * u[2]
    # Q^T tau = u_att, Q^T = [[1, 0, 0], [0, cr, -sr], [-sp, sr cp, cr cp]]
    tx = u[3]
    b = (u[5] + sp * tx) / cp  # sr ty + cr tz
    w[3] = tx
    w[4] = cr * u[4] + sr * b
    w[5] = -sr * u[4] + cr * b
    return w


@njit(cache=True)
def sliding_mode_force(xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, gains, delta, model):
    """Eqs. 36-39 (eq. 37 corrected): returns u, the body wrench it asks for, e and S.

    ``gains`` = (lam, kp, kv), each (8,) (eqs. 37, 39); ``delta`` the adaptation estimate
    (8,). Euler-angle errors are wrapped by :func:`wrap_angle`.
    """
    lam, kp, kv = gains
    e, e_dot, xr_dot, xr_ddot, S = np.empty(8), np.empty(8), np.empty(8), np.empty(8), np.empty(8)
    for i in range(8):  # loops, not array expressions: numba compiles each of those apart
        e[i] = wrap_angle(xi[i] - xi_d[i]) if 3 <= i < 6 else xi[i] - xi_d[i]
        e_dot[i] = xi_dot[i] - xi_d_dot[i]
        xr_dot[i] = xi_d_dot[i] - lam[i] * e[i]  # eq. 37
        xr_ddot[i] = xi_d_ddot[i] - lam[i] * e_dot[i]
        S[i] = e_dot[i] + lam[i] * e[i]  # eq. 38
    u = model_force(xi, xi_dot, xr_dot, xr_ddot, model)
    for i in range(8):
        u[i] = u[i] - kv[i] * e_dot[i] - kp[i] * e[i] + delta[i]  # eq. 39
    return u, body_wrench(xi, u), e, S


# --- outputs: eq. 24's xi_ddot, the energies (K of eq. 19, U of eq. 20), the body rates (eq. 3),
# --- the tip position (eq. 5) and velocity (eq. 9) ---------------------------------------------

#: Offsets in the output vector of :func:`plant_outputs` (sizes in the comments): xi_ddot (8),
#: kinetic and potential energy (1 each), body rates (3), quaternion (4), tip position (3) and
#: velocity (3), specific force (3).
(OUT_XI_DDOT, OUT_KINETIC, OUT_POTENTIAL, OUT_BODY_RATE, OUT_QUATERNION, OUT_TIP_POSITION, OUT_TIP_VELOCITY,
 OUT_SPECIFIC_FORCE) = 0, 8, 9, 10, 13, 17, 20, 23
OUTPUT_SIZE = OUT_SPECIFIC_FORCE + 3


@njit(cache=True)
def _kinematic_outputs(xi, xi_dot, model, out):
    """The outputs that need no model evaluation: body rates, quaternion, tip position and
    velocity into out (at their ``OUT_*`` offsets). Returns R_q."""
    scalars = model[MODEL_SCALARS]
    R, Q, _ = _euler(xi, xi_dot)
    wb = _matvec3(Q, (xi_dot[3], xi_dot[4], xi_dot[5]))
    out[OUT_BODY_RATE], out[OUT_BODY_RATE + 1], out[OUT_BODY_RATE + 2] = wb
    # rotation matrix -> quaternion (Shepperd's method, w >= 0)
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
        qw, qx, qy, qz = -qw, -qx, -qy, -qz
    out[OUT_QUATERNION], out[OUT_QUATERNION + 1], out[OUT_QUATERNION + 2], out[OUT_QUATERNION + 3] = qw, qx, qy, qz
    p, jp0, jp1 = _tip_position(xi[6], xi[7], scalars[SCALAR_ARM_LENGTH], scalars[SCALAR_BASE_OFFSET])
    vrel = _add(_cross(wb, p), _comb(xi_dot[6], jp0, xi_dot[7], jp1))  # F_q components
    for i in range(3):
        out[OUT_TIP_POSITION + i] = xi[i] + R[i, 0] * p[0] + R[i, 1] * p[1] + R[i, 2] * p[2]
        out[OUT_TIP_VELOCITY + i] = xi_dot[i] + R[i, 0] * vrel[0] + R[i, 1] * vrel[1] + R[i, 2] * vrel[2]
    return R


@njit(cache=True)
def plant_outputs(y, inp, model):
    """Everything an FMU or a sensor reads off the state y under the held inputs inp.

    At the ``OUT_*`` offsets: xi_ddot, kinetic and potential energy (J), body rates
    omega^q (rad/s), attitude quaternion [w, x, y, z] (body to world), tip position and
    velocity (world, m, m/s), and the specific force of the UAV body in F_q (m/s^2,
    what an accelerometer at the centre of mass reads: R^T (a + g e3)).
    """
    scalars = model[MODEL_SCALARS]
    xi = y[0:8]
    xi_dot = y[8:16]
    B, h, G, U = dynamics_terms(xi, xi_dot, model)
    rhs = input_forces(xi, inp, model)
    ground = ground_forces(xi, xi_dot, model)
    for i in range(8):
        rhs[i] = rhs[i] + ground[i] - h[i] - G[i]
    _subtract_damping(xi, xi_dot, scalars, rhs)
    acc = cholesky_solve(B, rhs)
    out = np.empty(OUTPUT_SIZE)
    _put(out, OUT_XI_DDOT, acc, 0, 8)
    k = 0.0
    for i in range(8):
        for j in range(8):
            k += xi_dot[i] * B[i, j] * xi_dot[j]
    out[OUT_KINETIC] = 0.5 * k
    out[OUT_POTENTIAL] = U
    R = _kinematic_outputs(xi, xi_dot, model, out)
    a = (acc[0], acc[1], acc[2] + scalars[SCALAR_GRAVITY])
    for i in range(3):
        out[OUT_SPECIFIC_FORCE + i] = R[0, i] * a[0] + R[1, i] * a[1] + R[2, i] * a[2]
    return out


#: The plant's output block (:func:`plant_output_block`): (physical quantity, size) in order.
#: Which FMU variable shows which quantity is the FMU layer's business, not the kernels'.
OUTPUT_BLOCK = (("position", 3), ("euler", 3), ("quaternion", 4), ("velocity", 3), ("body_rate", 3),
                ("xi", 8), ("xi_dot", 8), ("q1", 1), ("q2", 1), ("tip_position", 3), ("tip_velocity", 3),
                ("specific_force", 3), ("energy", 1), ("kinetic_energy", 1), ("potential_energy", 1))
#: Offsets of those quantities in the block (running sums of the sizes above).
_BLOCK_OFFSETS = tuple(itertools.accumulate((size for _, size in OUTPUT_BLOCK), initial=0))
(BLOCK_POSITION, BLOCK_EULER, BLOCK_QUATERNION, BLOCK_VELOCITY, BLOCK_BODY_RATE, BLOCK_XI, BLOCK_XI_DOT, BLOCK_Q1,
 BLOCK_Q2, BLOCK_TIP_POSITION, BLOCK_TIP_VELOCITY, BLOCK_SPECIFIC_FORCE, BLOCK_ENERGY, BLOCK_KINETIC_ENERGY,
 BLOCK_POTENTIAL_ENERGY) = _BLOCK_OFFSETS[:-1]
OUTPUT_BLOCK_SIZE = _BLOCK_OFFSETS[-1]
#: The part of the block that needs a model evaluation (specific force and energies), [start, stop).
OUTPUT_BLOCK_DYNAMIC = (BLOCK_SPECIFIC_FORCE, OUTPUT_BLOCK_SIZE)


@njit(cache=True)
def plant_output_block(y, inp, model, dynamic):
    """Every plant output in the order of ``OUTPUT_BLOCK`` (one array for the FMU); q1 =
    hypot(ux, uy) and q2 = atan2(uy, ux) are eq. 4's arm angles (q2 = 0 when straight).

    With ``dynamic`` False the ``OUTPUT_BLOCK_DYNAMIC`` part is left NaN and the model is
    not evaluated (the kinematic outputs cost a tenth of it)."""
    if dynamic:
        o = plant_outputs(y, inp, model)
    else:
        o = np.full(OUTPUT_SIZE, np.nan)
        _kinematic_outputs(y[0:8], y[8:16], model, o)
    b = np.empty(OUTPUT_BLOCK_SIZE)
    _put(b, BLOCK_POSITION, y, 0, 3)
    _put(b, BLOCK_EULER, y, 3, 3)
    _put(b, BLOCK_QUATERNION, o, OUT_QUATERNION, 4)
    _put(b, BLOCK_VELOCITY, y, 8, 3)
    _put(b, BLOCK_BODY_RATE, o, OUT_BODY_RATE, 3)
    _put(b, BLOCK_XI, y, 0, 8)
    _put(b, BLOCK_XI_DOT, y, 8, 8)
    q1 = math.hypot(y[6], y[7])
    b[BLOCK_Q1] = q1
    b[BLOCK_Q2] = math.atan2(y[7], y[6]) if q1 >= STRAIGHT_ARM else 0.0
    _put(b, BLOCK_TIP_POSITION, o, OUT_TIP_POSITION, 3)
    _put(b, BLOCK_TIP_VELOCITY, o, OUT_TIP_VELOCITY, 3)
    _put(b, BLOCK_SPECIFIC_FORCE, o, OUT_SPECIFIC_FORCE, 3)
    b[BLOCK_ENERGY] = o[OUT_KINETIC] + o[OUT_POTENTIAL]
    b[BLOCK_KINETIC_ENERGY] = o[OUT_KINETIC]
    b[BLOCK_POTENTIAL_ENERGY] = o[OUT_POTENTIAL]
    return b


@njit(cache=True)
def all_finite(v):
    """True if no element of v is NaN or infinite (numpy's isfinite + all costs ~4 us here)."""
    for x in v.flat:
        if not math.isfinite(x):
            return False
    return True


# --- actuator inputs and tendon allocation (eqs. 29-35, Table 2) ------------------------------

@njit(cache=True)
def pack_inputs(block, A, D_ten, t_max, f_max):
    """Held input vector from the plant FMU's input block [thrust (n), tension (3), force (3),
    torque (3), tip force (3)]: body wrench A T (eq. 30), u_arm = D_ten F_ten (eqs. 29, 35).
    Returns (inp, 0) or (inp, index of the first bad value + 1)."""
    n = A.shape[1]
    tension, force, torque, tip_force = n, n + 3, n + 6, n + 9  # offsets in the block
    for i in range(block.shape[0]):
        v = block[i]
        if not math.isfinite(v):
            return np.zeros(INPUT_SIZE), i + 1
        if i < tension and (v < 0.0 or v > t_max):
            return np.zeros(INPUT_SIZE), i + 1
        if tension <= i < force and (v < 0.0 or v > f_max):
            return np.zeros(INPUT_SIZE), i + 1
    inp = np.zeros(INPUT_SIZE)
    for r in range(6):
        s = 0.0
        for j in range(n):
            s += A[r, j] * block[j]
        inp[INPUT_BODY_FORCE + r] = s  # the body torque follows the body force
    for r in range(2):
        inp[INPUT_U_ARM + r] = (D_ten[r, 0] * block[tension] + D_ten[r, 1] * block[tension + 1]
                                + D_ten[r, 2] * block[tension + 2])
    _put(inp, INPUT_U, block, force, 3)
    _put(inp, INPUT_WORLD_TORQUE, block, torque, 3)
    _put(inp, INPUT_TIP_FORCE, block, tip_force, 3)
    return inp, 0


@njit(cache=True)
def tendon_tensions(ux, uy, q2, tendons):
    """Tensions >= 0 for the arm force (ux, uy), inverting eq. 35 (D_ten F = u_arm): rule 0 =
    force-sector, 1 = Table 2 by q2.

    ``tendons`` is laid out as the ``TENDON_*`` positions say. Returns (tensions (3,), clipped).
    """
    rule, D_ten, order = tendons[TENDON_RULE], tendons[TENDON_D_TEN], tendons[TENDON_ORDER]
    angles, f_max = tendons[TENDON_ANGLES], tendons[TENDON_F_MAX]
    f = np.zeros(3)
    if rule == 0:
        if ux == 0.0 and uy == 0.0:
            return f, False
        a = math.atan2(uy, ux) % (2.0 * math.pi)
        i, j = order[0], order[1]
        for k in range(3):
            lo, hi = angles[order[k]], angles[order[(k + 1) % 3]]
            if (a - lo) % (2.0 * math.pi) <= (hi - lo) % (2.0 * math.pi):
                i, j = order[k], order[(k + 1) % 3]
                break
    else:
        deg = math.degrees(q2) % 360.0
        if deg < 120.0:
            i, j = 0, 1
        elif deg < 240.0:
            i, j = 1, 2
        else:
            i, j = 0, 2
    a0, b0, c0, d0 = D_ten[0, i], D_ten[1, i], D_ten[0, j], D_ten[1, j]
    det = a0 * d0 - b0 * c0
    fi = (d0 * ux - c0 * uy) / det
    fj = (a0 * uy - b0 * ux) / det
    clipped = fi < -1e-12 or fj < -1e-12 or fi > f_max or fj > f_max
    f[i] = min(max(fi, 0.0), f_max)
    f[j] = min(max(fj, 0.0), f_max)
    return f, clipped


# --- the controller's step: eqs. 36-39 with the allocation (inverses of eqs. 30 and 35), eq. 40

@njit(cache=True)
def asmc_command(xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, gains, delta, model, rotors, tendons):
    """Eqs. 36-39 and the allocation (inverse of eqs. 30 and 35) in one pass.

    ``gains`` = (lam, kp, kv) (see :func:`sliding_mode_force`), ``delta`` the adaptation
    estimate, ``model`` the model constants, ``rotors`` and ``tendons`` the allocation
    constants of :func:`allocate_thrusts` and :func:`tendon_tensions`.
    Returns (u, delivered, e, S, thrusts, feasible, shortfall, tensions, clipped): u is the
    generalized force asked for, ``delivered`` the one the allocated thrusts and tensions
    produce (eqs. 27-30).
    """
    u, w, e, S = sliding_mode_force(xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, gains, delta, model)
    thrusts, feasible, shortfall = allocate_thrusts(w, rotors)
    q1 = math.hypot(xi[6], xi[7])
    q2 = math.atan2(xi[7], xi[6]) if q1 >= STRAIGHT_ARM else 0.0
    f, clipped = tendon_tensions(u[6], u[7], q2, tendons)
    inp = np.zeros(INPUT_SIZE)
    _put(inp, INPUT_U_ARM, _matvec(tendons[TENDON_D_TEN], f), 0, 2)
    _put(inp, INPUT_BODY_FORCE, _matvec(rotors[ROTOR_A], thrusts), 0, 6)  # body force, then torque
    delivered = input_forces(xi, inp, model)
    return u, delivered, e, S, thrusts, feasible, shortfall, f, clipped


@njit(cache=True)
def adapt_estimate(delta, k_pi, S, dt, freeze_uav, freeze_arm, delta_max):
    """Eq. 40 over dt (forward Euler): delta - k_Pi S dt, clamped to +-delta_max, with the
    UAV axes (0-5) or the arm axes (6, 7) frozen on request. Returns the new estimate."""
    out = np.empty(8)
    for i in range(8):
        frozen = freeze_uav if i < 6 else freeze_arm
        d = delta[i] if frozen else delta[i] - k_pi[i] * S[i] * dt
        out[i] = min(max(d, -delta_max[i]), delta_max[i])
    return out


# --- integrators of eq. 24 (see integrators.py; the paper's sec. 6 used a 5th-order RK at 0.01 s)

@njit(cache=True)
def rk4_advance(y, inp, dt, max_step, model):
    """Advance y by dt with RK4 sub-steps no longer than max_step. Returns the new y."""
    n = max(1, int(math.ceil(dt / max_step - 1e-9)))
    h = dt / n
    y = y.copy()
    for _ in range(n):
        k1 = state_derivative(y, inp, model)
        k2 = state_derivative(_stage(y, 0.5 * h, k1), inp, model)
        k3 = state_derivative(_stage(y, 0.5 * h, k2), inp, model)
        k4 = state_derivative(_stage(y, h, k3), inp, model)
        for i in range(y.shape[0]):
            y[i] = y[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return y


@njit(cache=True)
def _stage(y, h, k):
    """y + h k, a new array (a loop: numba compiles every array expression apart)."""
    out = np.empty(y.shape[0])
    for i in range(y.shape[0]):
        out[i] = y[i] + h * k[i]
    return out


# Dormand-Prince 5(4) tableau (Hairer, Norsett, Wanner, "Solving ODEs I", table 5.2)
_A21 = 1.0 / 5.0
_A31, _A32 = 3.0 / 40.0, 9.0 / 40.0
_A41, _A42, _A43 = 44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0
_A51, _A52, _A53, _A54 = 19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0
_A61, _A62, _A63, _A64, _A65 = 9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0
_B1, _B3, _B4, _B5, _B6 = 35.0 / 384.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0
# difference between the 5th- and 4th-order weights
_E1, _E3, _E4, _E5, _E6, _E7 = (71.0 / 57600.0, -71.0 / 16695.0, 71.0 / 1920.0,
                                -17253.0 / 339200.0, 22.0 / 525.0, -1.0 / 40.0)


@njit(cache=True)
def dopri5_advance(y, inp, dt, max_step, rtol, atol, h0, max_tries, model):
    """Advance y by dt adaptively. Returns (y, suggested next step, accepted steps).

    Raises if the step size underflows or more than max_tries steps (accepted or rejected)
    are tried (the state is then not changed by the caller).
    """
    t = 0.0
    y = y.copy()
    h = min(h0 if h0 > 0.0 else max_step, max_step, dt)
    k1 = state_derivative(y, inp, model)
    accepted = 0
    tries = 0
    while t < dt * (1.0 - 1e-12):
        tries += 1
        if tries > max_tries:
            raise ValueError("dopri5: more internal steps than integrator.max_substeps")
        last = False
        if t + h >= dt * (1.0 - 1e-12):
            h = dt - t
            last = True
        # the stages as loops, as in rk4_advance
        n = y.shape[0]
        stage = np.empty(n)
        for i in range(n):
            stage[i] = y[i] + h * (_A21 * k1[i])
        k2 = state_derivative(stage, inp, model)
        for i in range(n):
            stage[i] = y[i] + h * (_A31 * k1[i] + _A32 * k2[i])
        k3 = state_derivative(stage, inp, model)
        for i in range(n):
            stage[i] = y[i] + h * (_A41 * k1[i] + _A42 * k2[i] + _A43 * k3[i])
        k4 = state_derivative(stage, inp, model)
        for i in range(n):
            stage[i] = y[i] + h * (_A51 * k1[i] + _A52 * k2[i] + _A53 * k3[i] + _A54 * k4[i])
        k5 = state_derivative(stage, inp, model)
        for i in range(n):
            stage[i] = y[i] + h * (_A61 * k1[i] + _A62 * k2[i] + _A63 * k3[i] + _A64 * k4[i] + _A65 * k5[i])
        k6 = state_derivative(stage, inp, model)
        y5 = np.empty(n)
        for i in range(n):
            y5[i] = y[i] + h * (_B1 * k1[i] + _B3 * k3[i] + _B4 * k4[i] + _B5 * k5[i] + _B6 * k6[i])
        k7 = state_derivative(y5, inp, model)
        err = 0.0
        for i in range(n):
            sc = atol + rtol * max(abs(y[i]), abs(y5[i]))
            err_i = h * (_E1 * k1[i] + _E3 * k3[i] + _E4 * k4[i] + _E5 * k5[i] + _E6 * k6[i] + _E7 * k7[i])
            err += (err_i / sc) ** 2
        err = math.sqrt(err / y.shape[0])
        if not math.isfinite(err):
            err = 1e10
        if err <= 1.0:
            t = dt if last else t + h
            y = y5
            k1 = k7
            accepted += 1
            fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err ** -0.2))
        else:
            fac = max(0.2, 0.9 * err ** -0.2)
        h = min(h * fac, max_step)
        if h < 1e-14 * max(dt, 1.0):
            raise ValueError("dopri5: step size underflow")
    return y, h, accepted


@njit(cache=True)
def plant_step(y, inp, dt, max_step, method, rtol, atol, h, max_substeps, bending_limit, model):
    """One step of the one-section plant by dt (s) under the held inputs inp, as ``Plant``,
    the compiled loop and the plant FMU take it: refused when it needs more than
    max_substeps internal steps of at most max_step (s), ends non-finite or bends the arm past
    bending_limit (rad, |u|). method is ``integrators.INTEGRATORS.index``'s (0 rk4, 1 dopri5);
    h (s) is dopri5's step suggestion. Returns (stops.Stop, the new or refused y, the next h);
    dopri5's ValueError propagates."""
    if dt / max_step > max_substeps:  # in floating point: no integer overflow
        return Stop.TOO_MANY_SUBSTEPS, y.copy(), h
    if method == 0:
        y_new = rk4_advance(y, inp, dt, max_step, model)
    else:
        y_new, h, _ = dopri5_advance(y, inp, dt, max_step, rtol, atol, h, max_substeps, model)
    if not all_finite(y_new):
        return Stop.NON_FINITE, y_new, h
    if math.hypot(y_new[6], y_new[7]) > bending_limit:
        return Stop.BENT_TOO_FAR, y_new, h
    return Stop.STEPPED, y_new, h


# --- bounded thrust allocation: the inverse of eq. 30 (see allocation.py) -------------------

_EPS = 2.220446049250313e-16
#: Sweeps of the Jacobi SVD in _lstsq_columns: it converges quadratically, in under 10 for these sizes.
_JACOBI_SWEEPS = 60


@njit(cache=True)
def _lstsq_columns(A, b, cols, k):
    """Least-squares solution (least-norm if rank deficient) over the columns cols[:k] of A.

    x = V S^+ U^T b from a one-sided Jacobi SVD (Hestenes 1958; Demmel & Veselic, SIAM J.
    Matrix Anal. Appl. 13, 1992) of those columns: plane rotations V orthogonalize the
    columns in place, their norms are the singular values, and those below 1e-12 of the
    largest count as zero (LAPACK gelsd's rcond). For the small problems here (6 or fewer
    rows, 16 or fewer columns) it is as accurate as np.linalg.lstsq and compiles in a
    fraction of its time (the FMUs compile the kernels on first use).
    """
    if k == 0:
        return np.zeros(0)
    m = A.shape[0]
    U = np.empty((m, k))
    for i in range(m):
        for j in range(k):
            U[i, j] = A[i, cols[j]]
    V = np.eye(k)
    tol = m * _EPS
    for _ in range(_JACOBI_SWEEPS):
        rotated = False
        for p in range(k - 1):
            for q in range(p + 1, k):
                alpha, beta, gamma = 0.0, 0.0, 0.0
                for i in range(m):
                    alpha += U[i, p] * U[i, p]
                    beta += U[i, q] * U[i, q]
                    gamma += U[i, p] * U[i, q]
                if abs(gamma) <= tol * math.sqrt(alpha * beta):
                    continue  # already orthogonal to working precision (or a zero column)
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for i in range(m):
                    up, uq = U[i, p], U[i, q]
                    U[i, p], U[i, q] = c * up - s * uq, s * up + c * uq
                for i in range(k):
                    vp, vq = V[i, p], V[i, q]
                    V[i, p], V[i, q] = c * vp - s * vq, s * vp + c * vq
        if not rotated:
            break
    norms = np.empty(k)
    for j in range(k):
        sq = 0.0
        for i in range(m):
            sq += U[i, j] * U[i, j]
        norms[j] = math.sqrt(sq)
    cut = 1e-12 * _abs_max(norms)
    x = np.zeros(k)
    for j in range(k):
        if norms[j] > cut:
            # column j of U is s_j u_j: its share of x is V_j (u_j . b) / s_j = V_j (U_j . b) / s_j^2
            ub = 0.0
            for i in range(m):
                ub += U[i, j] * b[i]
            f = ub / (norms[j] * norms[j])
            for i in range(k):
                x[i] += f * V[i, j]
    return x


@njit(cache=True)
def _index(cols, k, j):
    for i in range(k):
        if cols[i] == j:
            return i
    return -1


@njit(cache=True)
def nnls(A, b):
    """min |A x - b| subject to x >= 0 (Lawson & Hanson, "Solving Least Squares Problems",
    1974, ch. 23, algorithm NNLS). The columns of A should be of comparable scale (rank
    decisions use a relative 1e-12 cut-off). Returns x."""
    m, n = A.shape
    x = np.zeros(n)
    passive = np.zeros(n, dtype=np.bool_)
    blocked = np.zeros(n, dtype=np.bool_)
    cols = np.empty(n, dtype=np.int64)
    # round-off level of the gradient A^T (b - A x), in its own units (scale-free)
    tol = 10.0 * _EPS * max(m, n) * _abs_max(A) * _abs_max(b)
    for _ in range(3 * n):
        w = _gradient(A, b, x)
        j_new, w_max = -1, tol
        for j in range(n):
            if not passive[j] and not blocked[j] and w[j] > w_max:
                j_new, w_max = j, w[j]
        if j_new < 0:
            break
        passive[j_new] = True
        for it in range(n + 1):
            k = np.int64(0)  # not a literal: one compiled _lstsq_columns, not two
            for j in range(n):
                if passive[j]:
                    cols[k] = j
                    k += 1
            if k == 0:
                break
            z = _lstsq_columns(A, b, cols, k)
            if it == 0 and z[_index(cols, k, j_new)] <= 0.0:
                passive[j_new] = False  # round-off: the new variable would not grow; skip it
                blocked[j_new] = True
                break
            if _min(z) > 0.0:
                for i in range(k):
                    x[cols[i]] = z[i]
                blocked[:] = False
                break
            # step from x towards z until the first passive variable reaches 0; it leaves
            alpha, hit = 2.0, -1
            for i in range(k):
                if z[i] <= 0.0:
                    xj = x[cols[i]]
                    a = xj / (xj - z[i])
                    if a < alpha:
                        alpha, hit = a, cols[i]
            for i in range(k):
                j = cols[i]
                x[j] += alpha * (z[i] - x[j])
                if j == hit or x[j] <= 0.0:
                    x[j] = 0.0
                    passive[j] = False
    return x


@njit(cache=True)
def bvls(A, b, lo, hi):
    """min |A x - b| subject to lo <= x <= hi (Stark & Parker, "Bounded-variable least
    squares: an algorithm and applications", Computational Statistics 10, 1995).

    Starts with every variable at its lower bound. Each pass frees the bound variable whose
    gradient most wants it inside, solves the free set exactly and, where that solution
    crosses bounds, steps back to the first bound crossed and binds that variable. Ends
    when the Kuhn-Tucker conditions hold. The bounds must be finite (it starts on them) and
    the columns of A of comparable scale (rank decisions use a relative 1e-12 cut-off).
    Returns x.
    """
    m, n = A.shape
    x = lo.copy()
    state = np.full(n, -1, dtype=np.int64)  # -1 at lo, +1 at hi, 0 free
    blocked = np.zeros(n, dtype=np.bool_)
    cols = np.empty(n, dtype=np.int64)
    # round-off level of the gradient A^T (b - A x) over the box, in its own units
    a_max = _abs_max(A)
    x_max = max(_abs_max(lo), _abs_max(hi))
    tol = 10.0 * _EPS * max(m, n) * a_max * (_abs_max(b) + a_max * x_max)
    for _ in range(4 * n + 10):
        w = _gradient(A, b, x)
        j_new, w_max = -1, tol
        for j in range(n):
            if not blocked[j] and ((state[j] == -1 and w[j] > w_max) or (state[j] == 1 and -w[j] > w_max)):
                j_new, w_max = j, abs(w[j])
        if j_new < 0:
            break
        came_from = state[j_new]
        state[j_new] = 0
        for it in range(n + 1):
            k = np.int64(0)  # not a literal: one compiled _lstsq_columns, not two
            rhs = b.copy()
            for j in range(n):
                if state[j] == 0:
                    cols[k] = j
                    k += 1
                else:
                    for i in range(m):
                        rhs[i] -= A[i, j] * x[j]
            z = _lstsq_columns(A, rhs, cols, k)
            if it == 0:
                zj = z[_index(cols, k, j_new)]
                if (came_from == -1 and zj <= lo[j_new]) or (came_from == 1 and zj >= hi[j_new]):
                    state[j_new] = came_from  # round-off: it would not move inwards; skip it
                    blocked[j_new] = True
                    break
            alpha, hit, side = 1.0, -1, 0
            for i in range(k):
                j = cols[i]
                # a free variable that a rounding error left on or past its bound gives
                # a = 0 (no step backwards, no division by z - x = 0)
                if z[i] < lo[j]:
                    a = (lo[j] - x[j]) / (z[i] - x[j]) if x[j] > lo[j] else 0.0
                    if a < alpha:
                        alpha, hit, side = a, j, -1
                elif z[i] > hi[j]:
                    a = (hi[j] - x[j]) / (z[i] - x[j]) if x[j] < hi[j] else 0.0
                    if a < alpha:
                        alpha, hit, side = a, j, 1
            if hit < 0:  # the free set's solution is inside the bounds: take it as it is
                for i in range(k):
                    x[cols[i]] = z[i]
                blocked[:] = False
                break
            for i in range(k):
                j = cols[i]
                x[j] += alpha * (z[i] - x[j])
            x[hit], state[hit] = (lo[hit], -1) if side == -1 else (hi[hit], 1)
            for i in range(k):  # others that landed on a bound (ties)
                j = cols[i]
                if state[j] == 0:
                    if x[j] <= lo[j]:
                        x[j], state[j] = lo[j], -1
                    elif x[j] >= hi[j]:
                        x[j], state[j] = hi[j], 1
    for j in range(n):  # steps land on bounds up to round-off
        x[j] = min(max(x[j], lo[j]), hi[j])
    return x


@njit(cache=True)
def _least_norm_in_box(t, null, t_max):
    """min |T| over T = t + N z with 0 <= T <= t_max, for t orthogonal to the null space
    N of A (so every such T has A T = A t). Returns (T, found)."""
    n, k = null.shape
    tol = 1e-9 * t_max
    if k == 0:
        if _in_box(t, -tol, t_max + tol):
            return _clip(t, 0.0, t_max), True
        return t, False
    # |T|^2 = |t|^2 + |z|^2: least-distance programming min |z| s.t. G z >= h with
    # G = [N; -N], h = [-t; t - t_max], solved by NNLS on E = [G^T; h^T], f = e_{k+1}
    # (Lawson & Hanson ch. 23)
    E = np.zeros((k + 1, 2 * n))
    for j in range(n):
        for i in range(k):
            E[i, j] = null[j, i]
            E[i, n + j] = -null[j, i]
        E[k, j] = -t[j]
        E[k, n + j] = t[j] - t_max
    f = np.zeros(k + 1)
    f[k] = 1.0
    r = _matvec(E, nnls(E, f)) - f
    if abs(r[k]) >= 1e-12:
        T = t - _matvec(null, r[:k] / r[k])
        if _in_box(T, -1e-6 * t_max, t_max * (1.0 + 1e-6)):
            return _clip(T, 0.0, t_max), True
    return t, False


@njit(cache=True)
def allocate_thrusts(w, rotors):
    """Thrusts 0 <= T <= t_max for the body wrench w, A T = w (eq. 30; see allocation.py).

    ``rotors`` is laid out as the ``ROTOR_*`` positions say.

    Returns (T, feasible, shortfall): the least-norm exact solution when one exists within
    the bounds; else the least-norm one among the weighted bounded least-squares optima
    (they all deliver the same wrench, the projection of w on the reachable set, so the
    second stage makes the split unique and continuous in w) and its residual.
    A non-finite wrench gives NaN thrusts (which the plant refuses).
    """
    A, pinv, null, WA = rotors[ROTOR_A], rotors[ROTOR_PINV], rotors[ROTOR_NULL], rotors[ROTOR_WEIGHTED_A]
    weights, t_max = rotors[ROTOR_WEIGHTS], rotors[ROTOR_T_MAX]
    n = A.shape[1]
    if not all_finite(w):
        return np.full(n, np.nan), False, np.inf
    t = _matvec(pinv, w)
    if _in_box(t, 0.0, t_max):  # the common case: the least-norm solution is inside
        return t, True, 0.0
    T, found = _least_norm_in_box(t, null, t_max)
    if found:
        return T, True, 0.0
    # infeasible: min |W (A T - w)| over the box, then the least-norm T delivering the same
    ww = np.empty(6)
    for i in range(6):
        ww[i] = weights[i] * w[i]
    T = _clip(bvls(WA, ww, np.zeros(n), np.full(n, t_max)), 0.0, t_max)
    unique, found = _least_norm_in_box(_matvec(pinv, _matvec(A, T)), null, t_max)
    if found:
        T = unique
    delivered = _matvec(WA, T)
    square = 0.0
    for i in range(6):
        square += (delivered[i] - ww[i]) ** 2
    return T, False, math.sqrt(square)


def _flush_stale_cache() -> None:
    """plant_step compiles in the stop codes."""
    from . import stops
    from .compiled_cache import flush_when_changed

    flush_when_changed([plant_step], [stops], "kernels")


_flush_stale_cache()
