"""Independent computations the model is checked against.

Nothing here calls the model's kinematics or dynamics: positions come from the classic
constant-curvature formulas in (theta, phi), rotations from scipy, velocities from
finite differences of positions and orientations, and the arm's bodies from our own
Gauss-Legendre quadrature.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from acms_fmu.model.params import ACMSParams

R0 = np.diag([1.0, -1.0, -1.0])


def uav_rotation(xi) -> np.ndarray:
    roll, pitch, yaw = xi[3:6]
    return Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()


def body_rates(xi, xi_dot) -> np.ndarray:
    """omega^q from finite differences of R_q along xi + t xi_dot (4th order)."""
    Rd = fd4(lambda t: uav_rotation(xi + t * xi_dot), 1e-3)
    W = uav_rotation(xi).T @ Rd
    return np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2


def cc_point(theta: float, phi: float, s: float, length: float, offset: float = 0.0) -> np.ndarray:
    """Constant-curvature backbone point in F_q (arm hanging along -Z_q)."""
    if theta == 0.0:
        return np.array([0.0, 0.0, -s - offset])
    rho = length / theta  # radius of curvature
    a = s / rho
    vers = 2.0 * math.sin(a / 2) ** 2  # 1 - cos a without cancellation
    return np.array([rho * vers * math.cos(phi), rho * vers * math.sin(phi), -rho * math.sin(a) - offset])


def cc_rotation(theta: float, phi: float, s: float, length: float) -> np.ndarray:
    """Section frame: bend by s theta / l about the axis (sin phi, -cos phi, 0), then R0."""
    a = s * theta / length
    return Rotation.from_rotvec(a * np.array([math.sin(phi), -math.cos(phi), 0.0])).as_matrix() @ R0


def bodies(params: ACMSParams):
    """(s, mass, inertia diag in the section frame) of every arm body, independently built."""
    arm = params.arm
    x, w = np.polynomial.legendre.leggauss(arm.quadrature_nodes)
    s = 0.5 * arm.length * (x + 1)
    seg = 0.5 * arm.length * w
    area = math.pi * arm.backbone_radius**2
    i_area = math.pi * arm.backbone_radius**4 / 4
    out = [
        (si, arm.density * area * wi, arm.density * i_area * wi * np.array([1.0, 1.0, 2.0])) for si, wi in zip(s, seg)
    ]
    for j in range(1, arm.disk_count + 1):
        i_t = arm.disk_mass * arm.disk_radius**2 / 4
        out.append((j * arm.length / arm.disk_count, arm.disk_mass, np.array([i_t, i_t, 2 * i_t])))
    return out


def body_poses(params: ACMSParams, xi):
    """World (position, rotation, mass, inertia diag) of the UAV and every arm body."""
    R = uav_rotation(xi)
    theta, phi = math.hypot(xi[6], xi[7]), math.atan2(xi[7], xi[6])
    out = [(np.asarray(xi[0:3], float), R, params.uav.mass, np.asarray(params.uav.inertia, float))]
    for s, m, I in bodies(params):
        p = cc_point(theta, phi, s, params.arm.length, params.arm.base_offset)
        out.append((xi[0:3] + R @ p, R @ cc_rotation(theta, phi, s, params.arm.length), m, I))
    return out


def fd4(f, h):
    """4th-order central difference of f at 0."""
    return (-f(2 * h) + 8 * f(h) - 8 * f(-h) + f(-2 * h)) / (12 * h)


def body_velocities(params: ACMSParams, xi, xi_dot, h=1e-3):
    """Per body: (position, world velocity, world angular velocity, rotation, mass, inertia).

    Velocities are 4th-order finite differences of the poses along xi + t xi_dot.
    """
    xi, xi_dot = np.asarray(xi, float), np.asarray(xi_dot, float)
    shifted = {t: body_poses(params, xi + t * xi_dot) for t in (-2 * h, -h, h, 2 * h)}
    out = []
    for b, (r, Rb, m, I) in enumerate(body_poses(params, xi)):
        v = fd4(lambda t: shifted[t][b][0], h)
        Rd = fd4(lambda t: shifted[t][b][1], h)
        W = Rd @ Rb.T
        w = np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2
        out.append((r, v, w, Rb, m, I))
    return out


def kinetic_energy(params, xi, xi_dot) -> float:
    """Sum over the UAV, the backbone's quadrature points and the disks."""
    k = 0.0
    for _, v, w, Rb, m, I in body_velocities(params, xi, xi_dot):
        k += 0.5 * m * v @ v + 0.5 * w @ (Rb @ np.diag(I) @ Rb.T) @ w
    return k


def momenta(params, xi, xi_dot):
    """World linear momentum and angular momentum about the world origin."""
    P = np.zeros(3)
    H = np.zeros(3)
    for r, v, w, Rb, m, I in body_velocities(params, xi, xi_dot):
        P += m * v
        H += m * np.cross(r, v) + Rb @ np.diag(I) @ Rb.T @ w
    return P, H


def center_of_mass(params, xi) -> np.ndarray:
    poses = body_poses(params, xi)
    mt = sum(m for _, _, m, _ in poses)
    return sum(m * r for r, _, m, _ in poses) / mt
