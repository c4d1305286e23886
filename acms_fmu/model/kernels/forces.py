"""The held inputs of the one-section plant: their layout (``INPUT_*``), their generalized
forces (eqs. 27-29; eq. 28 corrected: u_att = Q^T tau) and its inverse for the rotors'
wrench (``body_wrench``), the ground's forces, and the one packing of an input block
(thrusts, tensions, external loads, wind) into them (eqs. 30, 35) that every caller uses
(``pack_inputs``: the plant FMU, the compiled loop, ``Actuation.input_vector``)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .attitude import euler_frames
from ..params import MAX_ROTORS
from .layout import (
    MODEL_ROTORS,
    MODEL_SCALARS,
    ROTOR_WRENCH,
    SCALAR_ARM_LENGTH,
    SCALAR_BASE_OFFSET,
    SCALAR_GEAR_HEIGHT,
    SCALAR_GEAR_RADIUS,
    SCALAR_GROUND_DAMPING,
    SCALAR_GROUND_FRICTION,
    SCALAR_GROUND_HEIGHT,
    SCALAR_GROUND_ON,
    SCALAR_GROUND_SLIP_SPEED,
    SCALAR_GROUND_STIFFNESS,
    SCALAR_MAX_THRUST,
    SCALAR_ROTOR_MAX_SPEED,
    SCALAR_ROTOR_MIN_SPEED,
    SCALAR_ROTOR_TIME_CONSTANT,
    SCALAR_THRUST_COEFFICIENT,
)
from .linalg import add, cross, dot, matvec3, put
from .section import tip_position_jacobian


#: Offsets in the held input vector of :func:`input_forces` (sizes in the comments):
#: generalized forces u_gen (8; its arm part, 2, from INPUT_U_ARM), the rotors' body force F (3)
#: and torque tau (3) in F_q (the ideal rotors' only: with a speed lag the state's speeds make
#: it, ``rotors``), a world torque on the UAV (3), a world force at the arm tip (3), the wind
#: velocity (3, world, m/s) and the rotors' commanded speeds (rad/s, MAX_ROTORS places).
(INPUT_U, INPUT_BODY_FORCE, INPUT_BODY_TORQUE, INPUT_WORLD_TORQUE, INPUT_TIP_FORCE, INPUT_WIND, INPUT_ROTOR_SPEED) = (
    0,
    8,
    11,
    14,
    17,
    20,
    23,
)
INPUT_U_ARM = 6
INPUT_SIZE = INPUT_ROTOR_SPEED + MAX_ROTORS

#: The input block of :func:`pack_inputs` (the plant FMU's inputs, in the order it declares
#: them): (name, size) with None for the rotor count n.
INPUT_BLOCK = (("thrust", None), ("tension", 3), ("force", 3), ("torque", 3), ("tip_force", 3), ("wind", 3))
#: N and N m, the largest external force or torque component an input may ask (far beyond any
#: load on a 3.5 kg vehicle; 1e308 N overflowed the state), and m/s the largest wind component
#: (twice the fastest gust measured at the ground, 113 m/s, Barrow Island 1996, WMO)
MAX_EXTERNAL_LOAD = 1e6
MAX_WIND_SPEED = 250.0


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
    R, Q, _ = euler_frames(xi, np.zeros(8))
    u = inp[INPUT_U : INPUT_U + 8].copy()
    F = (inp[INPUT_BODY_FORCE], inp[INPUT_BODY_FORCE + 1], inp[INPUT_BODY_FORCE + 2])
    tw = (inp[INPUT_WORLD_TORQUE], inp[INPUT_WORLD_TORQUE + 1], inp[INPUT_WORLD_TORQUE + 2])
    ft = (inp[INPUT_TIP_FORCE], inp[INPUT_TIP_FORCE + 1], inp[INPUT_TIP_FORCE + 2])
    # world vectors to F_q: R^T x
    twb = (
        R[0, 0] * tw[0] + R[1, 0] * tw[1] + R[2, 0] * tw[2],
        R[0, 1] * tw[0] + R[1, 1] * tw[1] + R[2, 1] * tw[2],
        R[0, 2] * tw[0] + R[1, 2] * tw[1] + R[2, 2] * tw[2],
    )
    tau = (inp[INPUT_BODY_TORQUE] + twb[0], inp[INPUT_BODY_TORQUE + 1] + twb[1], inp[INPUT_BODY_TORQUE + 2] + twb[2])
    if ft[0] != 0.0 or ft[1] != 0.0 or ft[2] != 0.0:
        ftb = (
            R[0, 0] * ft[0] + R[1, 0] * ft[1] + R[2, 0] * ft[2],
            R[0, 1] * ft[0] + R[1, 1] * ft[1] + R[2, 1] * ft[2],
            R[0, 2] * ft[0] + R[1, 2] * ft[1] + R[2, 2] * ft[2],
        )
        p, jp0, jp1 = tip_position_jacobian(xi[6], xi[7], scalars[SCALAR_ARM_LENGTH], scalars[SCALAR_BASE_OFFSET])
        F = add(F, ftb)
        tau = add(tau, cross(p, ftb))
        u[6] += dot(jp0, ftb)
        u[7] += dot(jp1, ftb)
    for i in range(3):
        u[i] += R[i, 0] * F[0] + R[i, 1] * F[1] + R[i, 2] * F[2]
        u[3 + i] += Q[0, i] * tau[0] + Q[1, i] * tau[1] + Q[2, i] * tau[2]
    return u


@njit(cache=True)
def body_wrench(xi, u):
    """Invert eqs. 27-28: [F; tau] = [R_q^T u_pos; Q^-T u_att] (Q singular at pitch = +-90 deg)."""
    R, _, _ = euler_frames(xi, np.zeros(8))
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
    R, Q, _ = euler_frames(xi, xi_dot)
    wb = matvec3(Q, (xi_dot[3], xi_dot[4], xi_dot[5]))
    a = rg / math.sqrt(2.0)
    for sx, sy in ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)):
        b = (sx * a, sy * a, -h)
        rb = matvec3(R, b)
        pz = xi[2] + rb[2]
        d = z0 - pz
        if d <= 0.0:
            continue
        vb = matvec3(R, cross(wb, b))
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
        Fb = (
            R[0, 0] * F[0] + R[1, 0] * F[1] + R[2, 0] * F[2],
            R[0, 1] * F[0] + R[1, 1] * F[1] + R[2, 1] * F[2],
            R[0, 2] * F[0] + R[1, 2] * F[1] + R[2, 2] * F[2],
        )
        tq = cross(b, Fb)
        for i in range(3):
            u[3 + i] += Q[0, i] * tq[0] + Q[1, i] * tq[1] + Q[2, i] * tq[2]
    return u


#: Longest internal step (s) while a landing-gear foot may touch the ground: contact and
#: friction modes reach about 1000 1/s, and RK4 is stable for |lambda h| < 2.8.
GROUND_MAX_STEP = 1e-3
#: m, clearance beyond a step's reach of the feet within which the ground's step applies
#: (covers the feet's acceleration over a step: 0.05 m is 6 g over 0.01 s, 160 g over 1 ms)
GROUND_BAND = 0.05


@njit(cache=True)
def ground_within_reach(xi, xi_dot, dt, model):
    """True when the ground is on and a landing-gear foot may touch it within dt (s): its
    lowest foot is nearer the ground than the distance any foot can travel in dt at the
    present speeds (|v| + |w| r_foot) plus ``GROUND_BAND``. Far from it the ground exerts no
    force and its step limit (``GROUND_MAX_STEP``) need not apply."""
    scalars = model[MODEL_SCALARS]
    if scalars[SCALAR_GROUND_ON] == 0.0:
        return False
    h, rg = scalars[SCALAR_GEAR_HEIGHT], scalars[SCALAR_GEAR_RADIUS]
    R, Q, _ = euler_frames(xi, xi_dot)
    a = rg / math.sqrt(2.0)
    lowest = math.inf
    for sx, sy in ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)):
        lowest = min(lowest, xi[2] + matvec3(R, (sx * a, sy * a, -h))[2])
    wb = matvec3(Q, (xi_dot[3], xi_dot[4], xi_dot[5]))
    speed = math.sqrt(dot(xi_dot[0:3], xi_dot[0:3])) + math.sqrt(dot(wb, wb)) * math.sqrt(rg * rg + h * h)
    return lowest - scalars[SCALAR_GROUND_HEIGHT] < speed * dt + GROUND_BAND


def input_block_names(n_rotors: int) -> list[str]:
    """The names of the input block's values (``thrust[1]`` ..., as the plant FMU's variables)."""
    return [f"{name}[{i + 1}]" for name, size in INPUT_BLOCK for i in range(size or n_rotors)]


@njit(cache=True)
def pack_inputs(block, D_ten, t_max, f_max, model):
    """Held input vector from an input block [thrust (n), tension (3), force (3), torque (3),
    tip force (3), wind (3)] (``INPUT_BLOCK``; thrusts in N): each thrust limited to the
    rotors' speed range, k_f [w_min^2, w_max^2], and its speed command w = sqrt(T / k_f); the
    ideal rotors' (rotors.time_constant = 0) body wrench A T (eq. 30); u_arm = D_ten F_ten
    (eqs. 29, 35); the loads and the wind. Returns (inp, 0) or (inp, index + 1 of the first
    value refused: non-finite, a thrust outside [0, t_max], a tension outside [0, f_max], a
    load beyond MAX_EXTERNAL_LOAD or a wind beyond MAX_WIND_SPEED)."""
    rotors, scalars = model[MODEL_ROTORS], model[MODEL_SCALARS]
    n = rotors.shape[0]
    tension, force, torque, tip_force, wind = n, n + 3, n + 6, n + 9, n + 12  # offsets in the block
    for i in range(block.shape[0]):
        v = block[i]
        if not math.isfinite(v):
            return np.zeros(INPUT_SIZE), i + 1
        if i < tension:
            if v < 0.0 or v > t_max:
                return np.zeros(INPUT_SIZE), i + 1
        elif i < force:
            if v < 0.0 or v > f_max:
                return np.zeros(INPUT_SIZE), i + 1
        elif abs(v) > (MAX_EXTERNAL_LOAD if i < wind else MAX_WIND_SPEED):
            return np.zeros(INPUT_SIZE), i + 1
    inp = np.zeros(INPUT_SIZE)
    k_f = scalars[SCALAR_THRUST_COEFFICIENT]
    w_min = scalars[SCALAR_ROTOR_MIN_SPEED]
    t_min, t_top = k_f * w_min * w_min, scalars[SCALAR_MAX_THRUST]
    thrust = np.empty(n)
    for j in range(n):
        t = min(max(block[j], t_min), t_top)  # a thrust in range stays as it is, bit for bit
        thrust[j] = t
        inp[INPUT_ROTOR_SPEED + j] = min(max(math.sqrt(t / k_f), w_min), scalars[SCALAR_ROTOR_MAX_SPEED])
    if scalars[SCALAR_ROTOR_TIME_CONSTANT] == 0.0:  # ideal rotors: the thrust is the command
        for r in range(6):
            s = 0.0
            for j in range(n):
                s += rotors[j, ROTOR_WRENCH + r] * thrust[j]
            inp[INPUT_BODY_FORCE + r] = s  # the body torque follows the body force
    for r in range(2):
        inp[INPUT_U_ARM + r] = (
            D_ten[r, 0] * block[tension] + D_ten[r, 1] * block[tension + 1] + D_ten[r, 2] * block[tension + 2]
        )
    put(inp, INPUT_U, block, force, 3)
    put(inp, INPUT_WORLD_TORQUE, block, torque, 3)
    put(inp, INPUT_TIP_FORCE, block, tip_force, 3)
    put(inp, INPUT_WIND, block, wind, 3)
    return inp, 0
