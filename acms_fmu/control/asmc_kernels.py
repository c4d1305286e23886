"""The compiled adaptive sliding mode controller (eqs. 36-40; eq. 37 corrected; see ``asmc``):
the model terms of eq. 39, the sliding-mode force, one controller step with its allocation,
and the adaptation of eq. 40."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..model.kernels.attitude import wrap_angle
from ..model.kernels.forces import INPUT_BODY_FORCE, INPUT_SIZE, INPUT_U_ARM, body_wrench, input_forces
from ..model.kernels.layout import MODEL_SCALARS, SCALAR_BENDING_DAMPING, SCALAR_BENDING_STIFFNESS
from ..model.kernels.linalg import matvec, put
from ..model.kernels.rigid import mass_gravity_coriolis_times, to_xi_rows
from ..model.kernels.section import STRAIGHT_ARM
from .allocation_kernels import ROTOR_A, TENDON_D_TEN, allocate_thrusts, tendon_tensions


@njit(cache=True)
def model_force(xi, xi_dot, xr_dot, xr_ddot, model):
    """B xr_ddot + C(xi, xi_dot) xr_dot + G + dD/dxi_dot(xr_dot) in one pass (eq. 39's model
    terms; the damping term, eq. 12, is an addition).

    Uses B = W^T M_b W and C = W^T C_half without forming either in xi coordinates, and
    C_half xr_dot without forming C_half.
    """
    scalars = model[MODEL_SCALARS]
    M, G, cv, R, Q = mass_gravity_coriolis_times(xi, xi_dot, model, xr_dot)
    # W xr_ddot = [R^T a_pos, Q a_att, a_arm]
    v = np.empty(8)
    for i in range(3):
        v[i] = R[0, i] * xr_ddot[0] + R[1, i] * xr_ddot[1] + R[2, i] * xr_ddot[2]
        v[3 + i] = Q[i, 0] * xr_ddot[3] + Q[i, 1] * xr_ddot[4] + Q[i, 2] * xr_ddot[5]
    v[6] = xr_ddot[6]
    v[7] = xr_ddot[7]
    f = matvec(M, v) + cv + G
    out = np.empty(8)
    to_xi_rows(R, Q, f, out)
    k_el, mu_b = scalars[SCALAR_BENDING_STIFFNESS], scalars[SCALAR_BENDING_DAMPING]
    out[6] += k_el * xi[6] + mu_b * xr_dot[6]
    out[7] += k_el * xi[7] + mu_b * xr_dot[7]
    return out


@njit(cache=True)
def sliding_mode_force(xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, gains, delta, model):
    """Eqs. 36-39 (eq. 37 corrected): returns u, the body wrench it asks for, e and S.

    ``gains`` = (lam, kp, kv, stiffness_at_reference): lam, kp, kv each (8,) (eqs. 37, 39);
    with stiffness_at_reference (a bool) the arm's elastic term of G is k_el xi_d rather than
    k_el xi (``asmc.ControllerGains.arm_stiffness_at_reference``). ``delta`` the adaptation
    estimate (8,). Euler-angle errors are wrapped by :func:`wrap_angle`.
    """
    lam, kp, kv, stiffness_at_reference = gains
    e, e_dot, xr_dot, xr_ddot, S = np.empty(8), np.empty(8), np.empty(8), np.empty(8), np.empty(8)
    for i in range(8):  # loops, not array expressions: numba compiles each of those apart
        e[i] = wrap_angle(xi[i] - xi_d[i]) if 3 <= i < 6 else xi[i] - xi_d[i]
        e_dot[i] = xi_dot[i] - xi_d_dot[i]
        xr_dot[i] = xi_d_dot[i] - lam[i] * e[i]  # eq. 37
        xr_ddot[i] = xi_d_ddot[i] - lam[i] * e_dot[i]
        S[i] = e_dot[i] + lam[i] * e[i]  # eq. 38
    u = model_force(xi, xi_dot, xr_dot, xr_ddot, model)
    if stiffness_at_reference:  # the arm's own stiffness stays in the loop: k_el xi_d, not k_el xi
        k_el = model[MODEL_SCALARS][SCALAR_BENDING_STIFFNESS]
        u[6] += k_el * (xi_d[6] - xi[6])
        u[7] += k_el * (xi_d[7] - xi[7])
    for i in range(8):
        u[i] = u[i] - kv[i] * e_dot[i] - kp[i] * e[i] + delta[i]  # eq. 39
    return u, body_wrench(xi, u), e, S


@njit(cache=True)
def asmc_command(xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, gains, delta, model, rotors, tendons):
    """Eqs. 36-39 and the allocation (inverse of eqs. 30 and 35) in one pass.

    ``gains`` = (lam, kp, kv, stiffness_at_reference) (see :func:`sliding_mode_force`), ``delta`` the adaptation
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
    put(inp, INPUT_U_ARM, matvec(tendons[TENDON_D_TEN], f), 0, 2)
    put(inp, INPUT_BODY_FORCE, matvec(rotors[ROTOR_A], thrusts), 0, 6)  # body force, then torque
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


def _flush_stale_cache() -> None:
    """These kernels link in compiled code of the model kernels and the allocation kernels (``compiled_cache``)."""
    import sys

    from ..model import kernels
    from . import allocation_kernels
    from ..model.compiled_cache import compiled, flush_when_changed

    flush_when_changed(compiled(sys.modules[__name__]), [*kernels.MODULES, allocation_kernels], "asmc_kernels")


_flush_stale_cache()
