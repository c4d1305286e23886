"""Integration of eq. 24 under held inputs (see ``integrators``; the paper's sec. 6 used a
5th-order RK at 0.01 s) and the one step of the one-section plant (``plant_step``: its
checks and stop codes, ``stops``) that ``Plant``, the compiled loop and the plant FMU take."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..stops import Stop
from .aero import aero_forces
from .contact import section_tip_contact
from .forces import GROUND_MAX_STEP, INPUT_WIND, ground_forces, ground_within_reach, input_forces
from .layout import MODEL_SCALARS, MODEL_SURFACES, SCALAR_AERO_ON, SCALAR_ROTOR_INERTIA
from .linalg import put, all_finite
from .rigid import acceleration_in_air
from .rotors import RIGID_STATE, rotor_inertia_forces, rotor_lag, rotor_speeds, settle_rotors, start_rotors


@njit(cache=True)
def applied_forces(y, inp, model, out, backbone_drag):
    """Generalized forces (8,) on the state y = [xi, xi_dot(, w)]: the held inputs' (see
    :func:`input_forces`; with the rotors' speeds in the state, their wrench, and their rates
    into out[16:], ``rotors.rotor_lag``), the ground's, the tip's contact (``contact``), the
    air's (``aero``; on the backbone only with ``backbone_drag``: :func:`state_derivative` takes
    that in the body sums) and the rotors' spin momentum's (``rotors.rotor_inertia_forces``)."""
    xi = y[0:8]
    xi_dot = y[8:16]
    held = rotor_lag(y, inp, model, out) if y.shape[0] > RIGID_STATE else inp
    u = input_forces(xi, held, model)
    ground = ground_forces(xi, xi_dot, model)
    for i in range(8):
        u[i] += ground[i]
    if model[MODEL_SURFACES].shape[0] > 0:
        section_tip_contact(xi, xi_dot, model, u)
    if model[MODEL_SCALARS][SCALAR_AERO_ON] != 0.0:
        air = aero_forces(xi, xi_dot, inp, rotor_speeds(y, inp, model), model, backbone_drag)
        for i in range(8):
            u[i] += air[i]
    if model[MODEL_SCALARS][SCALAR_ROTOR_INERTIA] != 0.0:
        rotor_inertia_forces(xi, xi_dot, rotor_speeds(y, inp, model), out[RIGID_STATE:], model, u)
    return u


@njit(cache=True)
def state_derivative(y, inp, model):
    """d/dt [xi, xi_dot(, w)] (eq. 24 as a first-order system, and the rotors' lag) for the
    held inputs ``inp`` (see :func:`applied_forces`)."""
    xi = y[0:8]
    xi_dot = y[8:16]
    out = np.empty(y.shape[0])
    put(out, 0, xi_dot, 0, 8)
    u = applied_forces(y, inp, model, out, False)
    wind = (inp[INPUT_WIND], inp[INPUT_WIND + 1], inp[INPUT_WIND + 2])
    in_air = model[MODEL_SCALARS][SCALAR_AERO_ON] != 0.0
    put(out, 8, acceleration_in_air(xi, xi_dot, u, model, wind, in_air), 0, 8)
    return out


@njit(cache=True)
def rk4_advance(y, inp, dt, max_step, model):
    """Advance y by dt with RK4 sub-steps no longer than max_step, and no longer than
    ``GROUND_MAX_STEP`` while the ground is within reach (``ground_within_reach``: in flight
    the ground's stiffness does not limit the step). Returns the new y."""
    if ground_within_reach(y[0:8], y[8:16], dt, model):
        max_step = min(max_step, GROUND_MAX_STEP)
    n = max(1, int(math.ceil(dt / max_step - 1e-9)))
    h = dt / n
    y = y.copy()
    for _ in range(n):
        k1 = state_derivative(y, inp, model)
        k2 = state_derivative(_stage(y, 0.5 * h, k1), inp, model)
        k3 = state_derivative(_stage(y, 0.5 * h, k2), inp, model)
        k4 = state_derivative(_stage(y, h, k3), inp, model)
        y_start = y.copy() if y.shape[0] > RIGID_STATE else y
        for i in range(y.shape[0]):
            y[i] = y[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        settle_rotors(y_start, y, inp, h, model)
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
_E1, _E3, _E4, _E5, _E6, _E7 = (
    71.0 / 57600.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
)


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
            settle_rotors(y, y5, inp, h, model)
            y = y5
            k1 = k7
            accepted += 1
            fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err**-0.2))
        else:
            fac = max(0.2, 0.9 * err**-0.2)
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
    dopri5's ValueError propagates. ``Plant`` calls the method's own step (``STEPS``): a
    plant FMU compiles only its integrator on a cold cache."""
    if method == 0:
        return rk4_step(y, inp, dt, max_step, rtol, atol, h, max_substeps, bending_limit, model)
    return dopri5_step(y, inp, dt, max_step, rtol, atol, h, max_substeps, bending_limit, model)


@njit(cache=True)
def rk4_step(y, inp, dt, max_step, rtol, atol, h, max_substeps, bending_limit, model):
    """:func:`plant_step` by rk4 (rtol, atol unused, h returned as it came)."""
    if dt / max_step > max_substeps:  # in floating point: no integer overflow
        return Stop.TOO_MANY_SUBSTEPS, y.copy(), h
    return _checked(rk4_advance(start_rotors(y, inp), inp, dt, max_step, model), h, bending_limit)


@njit(cache=True)
def dopri5_step(y, inp, dt, max_step, rtol, atol, h, max_substeps, bending_limit, model):
    """:func:`plant_step` by dopri5."""
    if dt / max_step > max_substeps:
        return Stop.TOO_MANY_SUBSTEPS, y.copy(), h
    y_new, h, _ = dopri5_advance(start_rotors(y, inp), inp, dt, max_step, rtol, atol, h, max_substeps, model)
    return _checked(y_new, h, bending_limit)


@njit(cache=True)
def _checked(y_new, h, bending_limit):
    """(the stop code of a step that ended in y_new, y_new, h): non-finite, or bent past bending_limit."""
    if not all_finite(y_new):
        return Stop.NON_FINITE, y_new, h
    if math.hypot(y_new[6], y_new[7]) > bending_limit:
        return Stop.BENT_TOO_FAR, y_new, h
    return Stop.STEPPED, y_new, h


#: The plant step of each integrator, by ``INTEGRATORS.index`` (ros2 is the modal arm's).
STEPS = (rk4_step, dopri5_step)
