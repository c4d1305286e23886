"""Time integration of the ACMS state y = [xi, xi_dot] under held inputs.

The inputs ``inp`` are held over a step; their layout is that of
``_kernels.input_forces`` (generalized forces, body-fixed rotor wrench, world torque,
tip force), so rotor thrusts turn with the UAV within a step.

Two compiled integrators:

- ``rk4``: classical fixed-step Runge-Kutta 4; a communication step dt is split into
  ceil(dt / max_step) equal sub-steps.
- ``dopri5``: embedded Dormand-Prince 5(4) (the paper used a 5th-order Runge-Kutta at
  0.01 s) with per-component error control ``atol + rtol |y|``, first-same-as-last, and
  a maximum internal step. It lands exactly on the end of the communication step.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._kernels import state_derivative

INTEGRATORS = ("rk4", "dopri5")


class IntegrationError(RuntimeError):
    """The integrator could not advance the state (non-finite state or step underflow)."""


@njit(cache=True)
def rk4_advance(y, inp, dt, max_step, model):
    """Advance y by dt with RK4 sub-steps no longer than max_step. Returns the new y."""
    n = max(1, int(math.ceil(dt / max_step - 1e-9)))
    h = dt / n
    y = y.copy()
    for _ in range(n):
        k1 = state_derivative(y, inp, model)
        k2 = state_derivative(y + 0.5 * h * k1, inp, model)
        k3 = state_derivative(y + 0.5 * h * k2, inp, model)
        k4 = state_derivative(y + h * k3, inp, model)
        y = y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return y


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
def dopri5_advance(y, inp, dt, max_step, rtol, atol, h0, model):
    """Advance y by dt adaptively. Returns (y, suggested next step, accepted steps).

    Raises if the step size underflows (the state is then not changed by the caller).
    """
    t = 0.0
    y = y.copy()
    h = min(h0 if h0 > 0.0 else max_step, max_step, dt)
    k1 = state_derivative(y, inp, model)
    accepted = 0
    while t < dt * (1.0 - 1e-12):
        last = False
        if t + h >= dt * (1.0 - 1e-12):
            h = dt - t
            last = True
        k2 = state_derivative(y + h * (_A21 * k1), inp, model)
        k3 = state_derivative(y + h * (_A31 * k1 + _A32 * k2), inp, model)
        k4 = state_derivative(y + h * (_A41 * k1 + _A42 * k2 + _A43 * k3), inp, model)
        k5 = state_derivative(y + h * (_A51 * k1 + _A52 * k2 + _A53 * k3 + _A54 * k4), inp, model)
        k6 = state_derivative(y + h * (_A61 * k1 + _A62 * k2 + _A63 * k3 + _A64 * k4 + _A65 * k5), inp, model)
        y5 = y + h * (_B1 * k1 + _B3 * k3 + _B4 * k4 + _B5 * k5 + _B6 * k6)
        k7 = state_derivative(y5, inp, model)
        err_vec = h * (_E1 * k1 + _E3 * k3 + _E4 * k4 + _E5 * k5 + _E6 * k6 + _E7 * k7)
        err = 0.0
        for i in range(y.shape[0]):
            sc = atol + rtol * max(abs(y[i]), abs(y5[i]))
            err += (err_vec[i] / sc) ** 2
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
