"""rotorpy's multirotor wrench and rotor dynamics, written out from its source as a reference.

rotorpy 3.0 (PyPI ``rotorpy``, Folk et al., "RotorPy: A Python-based Multirotor Simulator with
Aerodynamics for Education and Research", 2023) is not a test dependency: it requires cvxopt,
gymnasium, pandas and timed_count. These are the equations of its ``rotorpy/vehicles/
multirotor.py`` (``Multirotor._s_dot_fn`` and ``compute_body_wrench``, 3.0.0) transcribed
line by line in numpy, with its AscTec Hummingbird parameters (``hummingbird_params.py``).
Not transcribed: the translational lift k_h and the flapping moment k_flap (this project does
not model them; the comparison sets them to 0, as rotorpy's ``aero = False`` would not).
"""

from __future__ import annotations

import numpy as np

#: rotorpy 3.0 hummingbird_params.quad_params, the entries the wrench and rotors use
HUMMINGBIRD = {
    "mass": 0.500,
    "Ixx": 3.65e-3,
    "Iyy": 3.68e-3,
    "Izz": 7.03e-3,
    "arm_length": 0.17,
    "c_Dx": 0.5e-2,
    "c_Dy": 0.5e-2,
    "c_Dz": 1e-2,  # N/(m/s)^2
    "k_eta": 5.57e-06,
    "k_m": 1.36e-07,
    "k_d": 1.19e-04,
    "k_z": 2.32e-04,
    "tau_m": 0.005,
    "rotor_speed_min": 0.0,
    "rotor_speed_max": 1500.0,
}


def plant_overrides(p: dict, radius: float, air_density: float) -> dict:
    """This model's parameter overrides (``ACMSParams.replace`` keys) for a rotorpy quadrotor's
    parameters p (its ``quad_params``, or HUMMINGBIRD above): 4 uncanted rotors at radius (m),
    its k_eta, k_m, speeds, tau_m, k_d, k_z, mass, inertia and body drag (rotorpy's
    D = -|v_a| diag(c_D) v_a is this model's rho/2 C_d A |v_a| v_a with C_d = 1)."""
    return {
        "rotors.count": 4,
        "rotors.radius": radius,
        "rotors.cant_deg": 0.0,
        "rotors.torque_ratio": p["k_m"] / p["k_eta"],
        "rotors.max_speed": float(p["rotor_speed_max"]),
        "rotors.max_thrust": p["k_eta"] * p["rotor_speed_max"] ** 2,
        "rotors.time_constant": p["tau_m"],
        "rotors.drag_coefficient": p["k_d"],
        "rotors.inflow_coefficient": p["k_z"],
        "uav.mass": p["mass"],
        "uav.inertia": [p["Ixx"], p["Iyy"], p["Izz"]],
        "uav.drag_coefficient": 1.0,
        "uav.frontal_area": [2.0 * p[f"c_D{a}"] / air_density for a in "xyz"],
    }


def hat(s):
    """rotorpy's ``hat_map``: of (3,) a 3x3 matrix, of (N, 3) the (3, 3, N) stack."""
    if len(s.shape) > 1:
        z = np.zeros(s.shape[0])
        return np.array([[z, -s[:, 2], s[:, 1]], [s[:, 2], z, -s[:, 0]], [-s[:, 1], s[:, 0], z]])
    return np.array([[0.0, -s[2], s[1]], [s[2], 0.0, -s[0]], [-s[1], s[0], 0.0]])


def body_wrench(p, rotor_geometry, rotor_dir, body_rates, rotor_speeds, body_airspeed):
    """rotorpy's ``compute_body_wrench`` (aero on, k_h = k_flap = 0): (FtotB, MtotB), body frame.

    rotor_geometry: (n, 3) hub positions (m); rotor_dir: (n,) +-1; body_airspeed: R^T (v - wind)."""
    local_airspeeds = body_airspeed[:, np.newaxis] + hat(body_rates) @ rotor_geometry.T
    T = np.array([0, 0, p["k_eta"]])[:, np.newaxis] * rotor_speeds**2
    drag_matrix = np.diag([p["c_Dx"], p["c_Dy"], p["c_Dz"]])
    rotor_drag_matrix = np.diag([p["k_d"], p["k_d"], p["k_z"]])
    D = -np.linalg.norm(body_airspeed) * drag_matrix @ body_airspeed
    H = -rotor_speeds * (rotor_drag_matrix @ local_airspeeds)
    M_force = -np.einsum("ijk, ik->j", hat(rotor_geometry), T + H)
    M_yaw = rotor_dir * (np.array([0, 0, p["k_m"]])[:, np.newaxis] * rotor_speeds**2)
    FtotB = np.sum(T + H, axis=1) + D
    MtotB = M_force + np.sum(M_yaw, axis=1)
    return FtotB, MtotB, D


def rotor_speeds(p, w0, w_cmd, t):
    """rotorpy's rotor ODE rotor_accel = (w_cmd - w) / tau_m (its command clipped to the speed
    range first), solved: the speeds at times t (len(t), n)."""
    w_cmd = np.clip(w_cmd, p["rotor_speed_min"], p["rotor_speed_max"])
    decay = np.exp(-np.asarray(t)[:, None] / p["tau_m"])
    return w_cmd + (w0 - w_cmd) * decay
