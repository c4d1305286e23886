"""A PD controller with gravity compensation for the ACMS: an example of your own controller.

    acms simulate helix --controller examples.pd_controller:PDController
    acms build-controller-fmu examples.pd_controller:PDController --out pd.fmu
    acms cosim helix --controller-fmu pd.fmu

(from the repository's root: the working directory is searched for ``examples``).

The law, in the generalized coordinates xi = [x, y, z, roll, pitch, yaw, ux, uy]::

    e = xi - xi_d  (Euler angles wrapped),   e_dot = xi_dot - xi_d_dot
    u = G^(xi) + B^(xi) xi_d_ddot - K_p e - K_d e_dot

G^ is the controller's model of gravity and of the arm's elasticity (``gravity_vector``,
the G of eq. 24), B^ its mass matrix (``mass_matrix``): the acceleration feed-forward
that lets it follow the helix without lagging behind (``feedforward=False`` drops it).
No adaptation, no sliding surface: against the adaptive sliding-mode controller it shows
what the model terms alone do. Gains: per axis i, K_p = b_i omega_i^2 and
K_d = 2 zeta b_i omega_i, with b_i the diagonal of B^ at the level vehicle with a
straight arm, so that the linearised axis b s^2 + K_d s + K_p has its poles at
omega_i (zeta = 1: critically damped). u goes to the actuators as the built-in
controller does: the UAV's part through the body wrench to the rotor thrust allocation,
the arm's part to the tendon tensions (acms_fmu.control.allocation).

Options (``[controller.options]`` in a scenario, or ``--set controller.options.KEY=V``):
``bandwidth`` (8 numbers, rad/s), ``damping_ratio``, ``feedforward``, ``tendon_rule``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from acms_fmu.control.allocation import RotorAllocator, TendonAllocator, body_wrench_from_generalized
from acms_fmu.model.dynamics import ACMSModel
from acms_fmu.model.kernels.attitude import wrap_angle
from acms_fmu.model.kinematics import angles_from_bending
from acms_fmu.model.params import ACMSParams, ParameterError

#: Closed-loop bandwidths (rad/s) of x y z roll pitch yaw ux uy: those of the built-in
#: controller (position well inside the thrust margin, the arm below its bending mode).
BANDWIDTH = (4.0, 4.0, 4.0, 12.0, 12.0, 12.0, 6.0, 6.0)
ANGLES = slice(3, 6)  # roll, pitch, yaw in xi


@dataclass
class PDCommands:
    thrusts: np.ndarray  # N, one per rotor
    tensions: np.ndarray  # N, one per tendon
    thrust_saturated: bool  # the wrench asked for is outside what the rotors can give
    tension_clipped: bool  # a tension was clipped at 0 or at its maximum


class PDController:
    """u = G^(xi) + B^(xi) xi_d_ddot - K_p e - K_d e_dot, allocated to thrusts and tensions."""

    def __init__(
        self,
        nominal: ACMSParams,
        bandwidth=BANDWIDTH,
        damping_ratio: float = 1.0,
        feedforward: bool = True,
        tendon_rule: str = "force-sector",
    ):
        w = np.asarray(bandwidth, dtype=float)
        if w.shape != (8,) or not np.all(np.isfinite(w) & (w > 0)):
            raise ParameterError(f"controller.options.bandwidth = {bandwidth!r} is invalid: 8 numbers > 0 (rad/s)")
        if not (math.isfinite(damping_ratio) and damping_ratio > 0):
            raise ParameterError(f"controller.options.damping_ratio = {damping_ratio!r} is invalid: must be > 0")
        self.model = ACMSModel(nominal)
        b = np.diag(self.model.mass_matrix(np.zeros(8)))  # kg, kg m^2: generalized inertia per axis
        self.kp = b * w**2  # N/m, N m/rad
        self.kd = 2.0 * damping_ratio * b * w  # N s/m, N m s/rad
        self.feedforward = bool(feedforward)
        self.rotors = RotorAllocator(nominal)
        self.tendons = TendonAllocator(nominal, tendon_rule)

    def update(self, xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt: float) -> PDCommands:
        """Thrusts and tensions (N) for the state and reference at this step (dt unused:
        the law has no memory)."""
        xi, xi_dot = np.asarray(xi, dtype=float), np.asarray(xi_dot, dtype=float)
        e = xi - xi_d
        e[ANGLES] = wrap_angle(e[ANGLES])
        u = self.model.gravity_vector(xi) - self.kp * e - self.kd * (xi_dot - xi_d_dot)
        if self.feedforward:
            u += self.model.mass_matrix(xi) @ np.asarray(xi_d_ddot, dtype=float)
        rotors = self.rotors.solve(body_wrench_from_generalized(xi, u))
        q2 = angles_from_bending(xi[6], xi[7])[1]  # bending direction (table2 rule)
        tendons = self.tendons.solve(u[6:8], q2)
        return PDCommands(rotors.thrusts, tendons.tensions, not rotors.feasible, tendons.clipped)
