"""A reference trajectory of your own: copy this file, rename the class, write p_d(t).

    acms simulate helix --set trajectory.class=my_trajectory:MyTrajectory \
        --set trajectory.options.height=2.0

As it stands: a smooth climb to ``height`` over ``rise_time`` (a half cosine, so the
velocity starts and ends at zero) with the arm bent to ``q1`` toward ``q2``, then a
hold. Units and the contract are in :mod:`acms_fmu.control.interfaces`.
"""

from __future__ import annotations

import math

import numpy as np


class MyTrajectory:
    """Built as ``MyTrajectory(**options)`` from the scenario's [trajectory.options]."""

    def __init__(self, height: float = 1.0, rise_time: float = 5.0, q1: float = 0.5, q2: float = 0.0):
        self.height, self.rise_time = float(height), float(rise_time)  # m, s
        self.q1, self.q2 = float(q1), float(q2)  # rad: the arm's bending angle and its direction

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(xi_d, xi_d_dot, xi_d_ddot) at t (s); xi = [x, y, z, roll, pitch, yaw, ux, uy]."""
        w = math.pi / self.rise_time
        s = min(t, self.rise_time)
        rising = t < self.rise_time
        xi_d, xi_d_dot, xi_d_ddot = np.zeros(8), np.zeros(8), np.zeros(8)
        xi_d[2] = 0.5 * self.height * (1.0 - math.cos(w * s))  # m
        xi_d_dot[2] = 0.5 * self.height * w * math.sin(w * s) if rising else 0.0  # m/s
        xi_d_ddot[2] = 0.5 * self.height * w * w * math.cos(w * s) if rising else 0.0  # m/s^2
        xi_d[6:8] = self.q1 * math.cos(self.q2), self.q1 * math.sin(self.q2)  # (ux, uy), held
        return xi_d, xi_d_dot, xi_d_ddot
