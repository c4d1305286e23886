"""The rotors' geometry: hubs, thrust axes and eq. 30's allocation matrix (corrected) of the
tilted rotors, from their parameters. Below ``dynamics`` (its rotor table) and ``actuation``."""

from __future__ import annotations

import math

import numpy as np

from .params import RotorParams


def rotor_angles(rotors: RotorParams) -> np.ndarray:
    """th_i = i 2 pi / n for rotor i = 1..n (rotor n on +X_q), rad."""
    n = rotors.count
    return np.arange(1, n + 1) * (2.0 * math.pi / n)


def rotor_positions(rotors: RotorParams) -> np.ndarray:
    """Rotor hubs r_i in F_q (n, 3), m."""
    th = rotor_angles(rotors)
    return rotors.radius * np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)])


def rotor_axes(rotors: RotorParams) -> np.ndarray:
    """Unit thrust directions in F_q (n, 3): tilted tangentially by the cant angle."""
    th = rotor_angles(rotors)
    c = math.radians(rotors.cant_deg)
    gam = np.asarray(rotors.gamma, dtype=float)
    return np.column_stack(
        [-gam * np.sin(th) * math.sin(c), gam * np.cos(th) * math.sin(c), np.full_like(th, math.cos(c))]
    )


def allocation_matrix(rotors: RotorParams) -> np.ndarray:
    """A (6 x n) with body wrench [F; tau] = A T (eq. 30 with the lost d restored).

    Column i is [f_i; r_i x f_i + Gamma_i k f_i] for unit thrust.
    """
    f = rotor_axes(rotors)
    r = rotor_positions(rotors)
    gam = np.asarray(rotors.gamma, dtype=float)[:, None]
    tau = np.cross(r, f) + gam * rotors.torque_ratio * f
    return np.vstack([f.T, tau.T])
