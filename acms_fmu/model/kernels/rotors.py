"""The rotors' speed dynamics: each rotor's speed w_i follows its command with a first-order
lag, w_dot_i = (w_cmd_i - w_i) / tau (``rotors.time_constant``), and makes the thrust
k_f w_i^2 along its axis and the drag torque Gamma_i k_m w_i^2 = Gamma_i k k_f w_i^2 (eq. 30's
column A_i per newton, ``layout.ROTOR_WRENCH``).

With tau > 0 the speeds are part of the plant's state, y = [xi, xi_dot, w] (16 + n); with
tau = 0 (the paper's ideal actuators) they are not, and the held inputs carry the wrench of
the commanded thrusts themselves (``forces.pack_inputs``). A speed below zero in the state is
a rotor not started: the first step starts it at its command (``start_rotors``), so that a
flight that begins in trim begins with its rotors at trim speed.

With a spin inertia J_r (``rotors.inertia``) each rotor carries the angular momentum
h_i = J_r w_i s_i relative to the UAV (s_i = -Gamma_i n_i, ``layout.ROTOR_SPIN``), and the
UAV feels minus its rate in the inertial frame, tau_i = -J_r (w_dot_i s_i + w_i omega^q x s_i):
the spin-up reaction and the gyroscopic torque (Mahony, Kumar, Corke, IEEE RAM 2012, eq. 7's
rotor term), ``rotor_inertia_forces``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .attitude import euler_frames
from .forces import INPUT_BODY_FORCE, INPUT_ROTOR_SPEED
from .layout import (
    MODEL_ROTORS,
    MODEL_SCALARS,
    ROTOR_SPIN,
    ROTOR_WRENCH,
    SCALAR_ROTOR_INERTIA,
    SCALAR_ROTOR_TIME_CONSTANT,
    SCALAR_THRUST_COEFFICIENT,
)

#: entries of the rigid state [xi, xi_dot] before the rotor speeds
RIGID_STATE = 16


@njit(cache=True)
def rotor_speeds(y, inp, model):
    """The rotors' speeds (rad/s) in effect: the state's (with a lag), else the commanded."""
    n = model[MODEL_ROTORS].shape[0]
    if y.shape[0] > RIGID_STATE:
        return y[RIGID_STATE : RIGID_STATE + n]
    return inp[INPUT_ROTOR_SPEED : INPUT_ROTOR_SPEED + n]


@njit(cache=True)
def rotor_lag(y, inp, model, out):
    """Writes the speeds' rates (w_cmd - w) / tau into out[16:] and returns the held inputs
    with the body wrench sum_i A_i k_f w_i^2 of the state's speeds (a copy)."""
    rotors, scalars = model[MODEL_ROTORS], model[MODEL_SCALARS]
    n = rotors.shape[0]
    tau, k_f = scalars[SCALAR_ROTOR_TIME_CONSTANT], scalars[SCALAR_THRUST_COEFFICIENT]
    held = inp.copy()
    for r in range(6):
        held[INPUT_BODY_FORCE + r] = 0.0
    for j in range(n):
        w = y[RIGID_STATE + j]
        out[RIGID_STATE + j] = (inp[INPUT_ROTOR_SPEED + j] - w) / tau
        thrust = k_f * w * w
        for r in range(6):
            held[INPUT_BODY_FORCE + r] += rotors[j, ROTOR_WRENCH + r] * thrust
    return held


@njit(cache=True)
def rotor_inertia_forces(xi, xi_dot, speeds, rates, model, u):
    """Adds to u (8,) the generalized force of the rotors' spin momentum on the UAV: the torque
    -J_r sum_i (w_dot_i s_i + w_i omega^q x s_i) in F_q (see the module), mapped by Q^T to the
    Euler-angle rows. ``speeds`` (rad/s) as ``rotor_speeds`` gives them, ``rates`` (rad/s^2)
    their rates, or an empty array for ideal rotors (a speed held over a step has none)."""
    rotors = model[MODEL_ROTORS]
    j_r = model[MODEL_SCALARS][SCALAR_ROTOR_INERTIA]
    _, Q, _ = euler_frames(xi, xi_dot)
    wx = Q[0, 0] * xi_dot[3] + Q[0, 1] * xi_dot[4] + Q[0, 2] * xi_dot[5]
    wy = Q[1, 0] * xi_dot[3] + Q[1, 1] * xi_dot[4] + Q[1, 2] * xi_dot[5]
    wz = Q[2, 0] * xi_dot[3] + Q[2, 1] * xi_dot[4] + Q[2, 2] * xi_dot[5]
    tx = ty = tz = 0.0
    for j in range(rotors.shape[0]):
        sx, sy, sz = rotors[j, ROTOR_SPIN], rotors[j, ROTOR_SPIN + 1], rotors[j, ROTOR_SPIN + 2]
        w = speeds[j]
        rate = rates[j] if rates.shape[0] > 0 else 0.0
        tx -= rate * sx + w * (wy * sz - wz * sy)
        ty -= rate * sy + w * (wz * sx - wx * sz)
        tz -= rate * sz + w * (wx * sy - wy * sx)
    for i in range(3):
        u[3 + i] += j_r * (Q[0, i] * tx + Q[1, i] * ty + Q[2, i] * tz)


@njit(cache=True)
def settle_rotors(y_start, y, inp, h, model):
    """Sets the rotors' speeds of y, a step of h (s) from y_start, to the exact solution of
    their lag under the held command, w_cmd + (w0 - w_cmd) exp(-h / tau) (the integrators'
    stages see their own estimates: the thrust is integrated to the method's order, the speed
    exactly). Nothing without speeds in the state."""
    if y.shape[0] <= RIGID_STATE:
        return
    decay = math.exp(-h / model[MODEL_SCALARS][SCALAR_ROTOR_TIME_CONSTANT])
    for j in range(y.shape[0] - RIGID_STATE):
        w_cmd = inp[INPUT_ROTOR_SPEED + j]
        y[RIGID_STATE + j] = w_cmd + (y_start[RIGID_STATE + j] - w_cmd) * decay


@njit(cache=True)
def start_rotors(y, inp):
    """y with rotors not yet started (a speed < 0) at their commanded speeds (the same y if
    none is)."""
    if y.shape[0] <= RIGID_STATE or y[RIGID_STATE] >= 0.0:
        return y
    started = y.copy()
    for j in range(y.shape[0] - RIGID_STATE):
        started[RIGID_STATE + j] = inp[INPUT_ROTOR_SPEED + j]
    return started


def initial_rotor_speeds(n_rotors: int) -> np.ndarray:
    """The rotor part of an initial state: not started (each starts at its first command)."""
    return np.full(n_rotors, -1.0)
