"""What the one-section plant reports (:func:`plant_outputs`): eq. 24's xi_ddot, the
energies (K of eq. 19, U of eq. 20), the body rates (eq. 3), the attitude quaternion, the tip
position (eq. 5) and velocity (eq. 9) and the specific force; and the plant FMU's output
block (:func:`plant_output_block`)."""

from __future__ import annotations

import itertools
import math

import numpy as np
from numba import njit

from .attitude import euler_frames, rotation_quaternion
from .layout import MODEL_SCALARS, SCALAR_ARM_LENGTH, SCALAR_BASE_OFFSET, SCALAR_GRAVITY
from .linalg import add, comb, cross, matvec3, put, cholesky_solve
from .rigid import subtract_damping, dynamics_terms
from .section import STRAIGHT_ARM, tip_position_jacobian
from .step import applied_forces


#: Offsets in the output vector of :func:`plant_outputs` (sizes in the comments): xi_ddot (8),
#: kinetic and potential energy (1 each), body rates (3), quaternion (4), tip position (3) and
#: velocity (3), specific force (3).
(
    OUT_XI_DDOT,
    OUT_KINETIC,
    OUT_POTENTIAL,
    OUT_BODY_RATE,
    OUT_QUATERNION,
    OUT_TIP_POSITION,
    OUT_TIP_VELOCITY,
    OUT_SPECIFIC_FORCE,
) = 0, 8, 9, 10, 13, 17, 20, 23
OUTPUT_SIZE = OUT_SPECIFIC_FORCE + 3


@njit(cache=True)
def _kinematic_outputs(xi, xi_dot, model, out):
    """The outputs that need no model evaluation: body rates, quaternion, tip position and
    velocity into out (at their ``OUT_*`` offsets). Returns R_q."""
    scalars = model[MODEL_SCALARS]
    R, Q, _ = euler_frames(xi, xi_dot)
    wb = matvec3(Q, (xi_dot[3], xi_dot[4], xi_dot[5]))
    out[OUT_BODY_RATE], out[OUT_BODY_RATE + 1], out[OUT_BODY_RATE + 2] = wb
    qw, qx, qy, qz = rotation_quaternion(R)
    out[OUT_QUATERNION], out[OUT_QUATERNION + 1], out[OUT_QUATERNION + 2], out[OUT_QUATERNION + 3] = qw, qx, qy, qz
    p, jp0, jp1 = tip_position_jacobian(xi[6], xi[7], scalars[SCALAR_ARM_LENGTH], scalars[SCALAR_BASE_OFFSET])
    vrel = add(cross(wb, p), comb(xi_dot[6], jp0, xi_dot[7], jp1))  # F_q components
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
    rhs = applied_forces(y, inp, model, np.empty(y.shape[0]), True)
    for i in range(8):
        rhs[i] = rhs[i] - h[i] - G[i]
    subtract_damping(xi, xi_dot, scalars, rhs)
    acc = cholesky_solve(B, rhs)
    out = np.empty(OUTPUT_SIZE)
    put(out, OUT_XI_DDOT, acc, 0, 8)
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
OUTPUT_BLOCK = (
    ("position", 3),
    ("euler", 3),
    ("quaternion", 4),
    ("velocity", 3),
    ("body_rate", 3),
    ("xi", 8),
    ("xi_dot", 8),
    ("q1", 1),
    ("q2", 1),
    ("tip_position", 3),
    ("tip_velocity", 3),
    ("specific_force", 3),
    ("energy", 1),
    ("kinetic_energy", 1),
    ("potential_energy", 1),
)
#: Offsets of those quantities in the block (running sums of the sizes above).
_BLOCK_OFFSETS = tuple(itertools.accumulate((size for _, size in OUTPUT_BLOCK), initial=0))
(
    BLOCK_POSITION,
    BLOCK_EULER,
    BLOCK_QUATERNION,
    BLOCK_VELOCITY,
    BLOCK_BODY_RATE,
    BLOCK_XI,
    BLOCK_XI_DOT,
    BLOCK_Q1,
    BLOCK_Q2,
    BLOCK_TIP_POSITION,
    BLOCK_TIP_VELOCITY,
    BLOCK_SPECIFIC_FORCE,
    BLOCK_ENERGY,
    BLOCK_KINETIC_ENERGY,
    BLOCK_POTENTIAL_ENERGY,
) = _BLOCK_OFFSETS[:-1]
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
    put(b, BLOCK_POSITION, y, 0, 3)
    put(b, BLOCK_EULER, y, 3, 3)
    put(b, BLOCK_QUATERNION, o, OUT_QUATERNION, 4)
    put(b, BLOCK_VELOCITY, y, 8, 3)
    put(b, BLOCK_BODY_RATE, o, OUT_BODY_RATE, 3)
    put(b, BLOCK_XI, y, 0, 8)
    put(b, BLOCK_XI_DOT, y, 8, 8)
    q1 = math.hypot(y[6], y[7])
    b[BLOCK_Q1] = q1
    b[BLOCK_Q2] = math.atan2(y[7], y[6]) if q1 >= STRAIGHT_ARM else 0.0
    put(b, BLOCK_TIP_POSITION, o, OUT_TIP_POSITION, 3)
    put(b, BLOCK_TIP_VELOCITY, o, OUT_TIP_VELOCITY, 3)
    put(b, BLOCK_SPECIFIC_FORCE, o, OUT_SPECIFIC_FORCE, 3)
    b[BLOCK_ENERGY] = o[OUT_KINETIC] + o[OUT_POTENTIAL]
    b[BLOCK_KINETIC_ENERGY] = o[OUT_KINETIC]
    b[BLOCK_POTENTIAL_ENERGY] = o[OUT_POTENTIAL]
    return b
