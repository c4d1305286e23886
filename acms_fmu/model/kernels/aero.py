"""Aerodynamic forces relative to the air (an addition to the paper, docs/model.md
"Aerodynamics"): with v_a = R_q^T (p_q_dot - v_wind) the UAV's airspeed in F_q and
omega^q its body rate,

- body drag at the centre of mass, F = -|v_a| diag(c_x, c_y, c_z) v_a, c = rho/2 C_d A per
  body axis (rotorpy's parasitic drag);
- rotor drag at each hub r_i, with the hub's airspeed v_i = v_a + omega^q x r_i split along the
  rotor's axis n_i: H_i = -w_i (k_d (v_i - (v_i . n_i) n_i) + k_z (v_i . n_i) n_i) (rotorpy's
  H-force and induced inflow, there for n_i = e3), with its moment r_i x H_i;
- the backbone's cross-flow drag, per unit length -rho/2 C_d d |v_n| v_n with v_n the part of
  the backbone's airspeed normal to its tangent t, integrated at the Gauss-Legendre nodes
  (``layout.MODEL_BODY_DRAG``: rho/2 C_d d w_i) and mapped by each node's Jacobian.

The wind is uniform over the vehicle (one velocity held over a step, ``forces.INPUT_WIND``).
All forces enter as J^T F, the power u . xi_dot of their generalized force being
sum F . v over the points they act at.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .attitude import body_airspeed, euler_frames
from .forces import INPUT_WIND
from .layout import (
    MODEL_BODY_DRAG,
    MODEL_BODY_SIGMA,
    MODEL_ROTORS,
    MODEL_SCALARS,
    ROTOR_AXIS,
    ROTOR_POSITION,
    SCALAR_ARM_LENGTH,
    SCALAR_BASE_OFFSET,
    SCALAR_BODY_DRAG,
    SCALAR_ROTOR_DRAG,
    SCALAR_ROTOR_INFLOW,
)
from .linalg import add, comb, cross, dot, matvec3
from .rigid import to_xi_rows
from .section import cross_flow_drag, curvature_functions, section_position_jacobian


@njit(cache=True)
def aero_forces(xi, xi_dot, inp, speeds, model, backbone):
    """Generalized forces (8,) of the air at the state (xi, xi_dot), for the held wind
    (``inp``) and the rotor speeds ``speeds`` (rad/s); the backbone's drag too if ``backbone``
    (the plant's step takes it in the body sums instead, ``rigid.acceleration_in_air``)."""
    scalars, rotors, drag = model[MODEL_SCALARS], model[MODEL_ROTORS], model[MODEL_BODY_DRAG]
    R, Q, _ = euler_frames(xi, xi_dot)
    wb = matvec3(Q, (xi_dot[3], xi_dot[4], xi_dot[5]))
    va = body_airspeed(R, xi_dot, inp[INPUT_WIND : INPUT_WIND + 3])
    nu = np.zeros(8)  # F_q force, torque and the arm's two, then W^T
    speed = math.sqrt(dot(va, va))
    for i in range(3):
        nu[i] -= speed * scalars[SCALAR_BODY_DRAG + i] * va[i]
    k_d, k_z = scalars[SCALAR_ROTOR_DRAG], scalars[SCALAR_ROTOR_INFLOW]
    if k_d != 0.0 or k_z != 0.0:
        for j in range(rotors.shape[0]):
            r = (rotors[j, ROTOR_POSITION], rotors[j, ROTOR_POSITION + 1], rotors[j, ROTOR_POSITION + 2])
            a = (rotors[j, ROTOR_AXIS], rotors[j, ROTOR_AXIS + 1], rotors[j, ROTOR_AXIS + 2])
            v = add(va, cross(wb, r))
            axial = dot(v, a)
            w = speeds[j]
            h = (
                -w * (k_d * (v[0] - axial * a[0]) + k_z * axial * a[0]),
                -w * (k_d * (v[1] - axial * a[1]) + k_z * axial * a[1]),
                -w * (k_d * (v[2] - axial * a[2]) + k_z * axial * a[2]),
            )
            m = cross(r, h)
            for i in range(3):
                nu[i] += h[i]
                nu[3 + i] += m[i]
    length, offset = scalars[SCALAR_ARM_LENGTH], scalars[SCALAR_BASE_OFFSET]
    sigma = model[MODEL_BODY_SIGMA]
    ux, uy = xi[6], xi[7]
    for b in range(drag.shape[0] if backbone else 0):
        c = drag[b]
        if c == 0.0:
            continue
        # the section's point, tangent and J_p (eqs. 6-8; a force needs no J_o)
        a = sigma[b]
        w = a * a * (ux * ux + uy * uy)
        c1, c1p, _, c2, c2p, _, _, _, _ = curvature_functions(w)
        p, jp0, jp1 = section_position_jacobian(ux, uy, a, length, offset, c1, c1p, c2, c2p)
        t = (a * c2 * ux, a * c2 * uy, -(1.0 - w * c1))
        f = cross_flow_drag(c, add(add(va, cross(wb, p)), comb(xi_dot[6], jp0, xi_dot[7], jp1)), t)
        m = cross(p, f)
        for i in range(3):
            nu[i] += f[i]
            nu[3 + i] += m[i]
        nu[6] += dot(jp0, f)
        nu[7] += dot(jp1, f)
    u = np.empty(8)
    to_xi_rows(R, Q, nu, u)
    return u
