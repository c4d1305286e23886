"""rotorpy itself as the anchor of the world model (issue 21): its ``Multirotor`` with its
AscTec Hummingbird parameters beside this project's plant configured as that vehicle, the
same rotor speed commands and the same constant wind, stepped side by side.

rotorpy 3.0 (PyPI ``rotorpy``, Folk et al., "RotorPy: A Python-based Multirotor Simulator with
Aerodynamics for Education and Research", 2023) is called, not transcribed (that is
tests/rotorpy_reference.py): ``Multirotor(quad_params, initial_state, 'cmd_motor_speeds',
aero=True, integrator_kwargs=...)``, ``.step(state, {'cmd_motor_speeds': w}, dt)`` and
``.compute_body_wrench(body_rates, rotor_speeds, body_airspeed)``. Used by
benchmarks/bench_rotorpy.py and tests/test_rotorpy.py; needs ``pip install rotorpy``.

Frames, mapped explicitly: rotorpy's world frame has z up (its weight is (0, 0, -m g)) and its
rotors thrust along body +z, as this model's world ENU and body FLU; so positions, velocities
and the wind pass unchanged, rotorpy's attitude quaternion q = [i, j, k, w] (scalar last,
scipy's ``Rotation.from_quat``) is ``Rotation.from_matrix(R_q)`` of this model's
R_q = Rz(yaw) Ry(pitch) Rx(roll) (body to world), and its body rates w are Q (roll, pitch,
yaw)_dot (eq. 3, ``kinematics.euler_rate_matrix``).

What differs from rotorpy's shipped Hummingbird, and why (the nearest this model allows):
- the rotor hubs: this model places rotor i at i 90 deg ("+" layout, rotor 4 on +X), rotorpy's
  Hummingbird at 45 deg ("x"); rotorpy is given this model's hubs (same 0.17 m arm), its
  spins (1, -1, 1, -1) go to ``rotors.spin_signs``;
- the translational lift k_h = 3.39e-3 kg/m is set to 0 in rotorpy: this model has none
  (docs/model.md "Aerodynamics", not modelled);
- gravity: rotorpy's 9.81 m/s^2 is this plant's ``environment.gravity``;
- the arm: this plant always carries one; here it weighs 1e-6 kg (1 / 500 000 of the UAV,
  no disks, its stiffness and damping scaled so that its own mode stays slow and damped for
  the integrators), so that its pull on the UAV (of order 1e-5 N) is far below what is compared.
"""

from __future__ import annotations

import copy
import math

import numpy as np

import rotorpy_reference as rp
from acms_fmu.model.dynamics import ACMSModel
from acms_fmu.model.kernels import aero, forces, step
from acms_fmu.model.kinematics import rotation_matrix
from acms_fmu.model.params import ACMSParams
from acms_fmu.model.plant import IntegratorSettings, Plant
from acms_fmu.model.rotor_geometry import rotor_positions

#: m/s, the constant wind (world) both fly in
WIND = np.array([3.0, -2.0, 0.5])
#: kg, the arm's mass here: negligible beside the Hummingbird's 0.5 kg
ARM_MASS = 1e-9
#: rad/s, the arm's bending mode |omega| with ARM_MASS (slow for a 1 ms .. 10 ms step)
ARM_OMEGA = 10.0


def rotorpy_available() -> bool:
    try:
        import rotorpy.vehicles.multirotor  # noqa: F401
    except ImportError:
        return False
    return True


def plant_params(qp: dict) -> ACMSParams:
    """This model's parameters for rotorpy's quad_params qp (4 uncanted rotors, the masses,
    inertia, k_eta, k_m, k_d, k_z, tau_m, speed range and body drag; the arm negligible)."""
    base = ACMSParams()
    rho = base.environment.air_density
    arm = base.arm
    length = arm.length
    inertia = ARM_MASS * length**2 / 3.0  # a thin rod about its base, kg m^2
    stiffness = inertia * ARM_OMEGA**2  # N m/rad
    return base.replace(
        **{
            **rp.plant_overrides(qp, _arm_length(qp), rho),
            "rotors.spin_signs": tuple(int(s) for s in qp["rotor_directions"]),
            "rotors.min_speed": float(qp["rotor_speed_min"]),
            "environment.gravity": 9.81,  # rotorpy's Multirotor.g
            "arm.disk_count": 0,
            "arm.density": ARM_MASS / (arm.area * length),
            "arm.elastic_factor": stiffness / (arm.youngs_modulus * arm.second_moment / length),
            "arm.bending_damping": 2.0 * math.sqrt(stiffness * inertia),  # critical
            "arm.stop_stiffness": 0.0,
        }
    )


def _arm_length(qp: dict) -> float:
    return float(np.linalg.norm(next(iter(qp["rotor_pos"].values()))))


def rotorpy_params(qp: dict, params: ACMSParams) -> dict:
    """rotorpy's quad_params with this model's rotor hubs and no translational lift (k_h)."""
    out = copy.deepcopy(qp)
    hubs = rotor_positions(params.rotors)
    out["rotor_pos"] = {f"r{i + 1}": hubs[i].copy() for i in range(hubs.shape[0])}
    out["k_h"] = 0.0
    out["motor_noise_std"] = 0.0
    return out


def commands(t: float, hover: float) -> np.ndarray:
    """rad/s, the rotor speed commands at time t: a step from hover to 1.04 hover (all four,
    0 <= t < 0.3 s), then each rotor a different sinusoid about 1.02 hover (3 % at 1.5 .. 3 Hz)."""
    if t < 0.3:
        return np.full(4, 1.04 * hover)
    phase = np.array([0.0, 1.3, 2.6, 3.9])
    freq = np.array([1.5, 2.0, 2.5, 3.0])
    return hover * (1.02 + 0.03 * np.sin(2.0 * math.pi * freq * (t - 0.3) + phase))


NAMES = ("speeds", "thrust", "drag", "force", "moment", "x", "v", "R")
SHAPES = ((4,), (), (3,), (3,), (3,), (3,), (3,), (3, 3))


def _records(n: int) -> dict:
    return {nm: np.empty((n,) + sh) for nm, sh in zip(NAMES, SHAPES)}


def hover_speed(qp: dict) -> float:
    """rad/s, each rotor's speed holding the vehicle's weight: sqrt(m g / (4 k_eta))."""
    return math.sqrt(qp["mass"] * 9.81 / (4 * qp["k_eta"]))


def fly_rotorpy(duration: float, dt: float, integrator_kwargs: dict | None = None, wind=WIND) -> dict:
    """rotorpy's Multirotor (Hummingbird, ``rotorpy_params``) flown for ``duration`` s in steps
    of ``dt`` s under ``commands`` (held over each step) from rest at hover speed, in ``wind``;
    per step (after it): rotor speeds (n, 4), collective thrust (n,), body drag (n, 3, body
    frame), total body force and moment of the rotors and the air (n, 3), position, velocity
    (n, 3, world) and attitude R (n, 3, 3), from rotorpy's own state and wrench function.
    ``integrator_kwargs`` go to its scipy ``solve_ivp`` (None: rotorpy's RK45 defaults)."""
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor
    from scipy.spatial.transform import Rotation

    qp = rotorpy_params(quad_params, plant_params(quad_params))
    hover = hover_speed(qp)
    wind = np.asarray(wind, dtype=float)
    state = {
        "x": np.zeros(3),
        "v": np.zeros(3),
        "q": np.array([0.0, 0.0, 0.0, 1.0]),
        "w": np.zeros(3),
        "wind": wind.copy(),
        "rotor_speeds": np.full(4, hover),
    }
    vehicle = Multirotor(
        qp,
        initial_state=copy.deepcopy(state),
        control_abstraction="cmd_motor_speeds",
        aero=True,
        enable_ground=False,
        integrator_kwargs=integrator_kwargs,
    )
    n = int(round(duration / dt))
    rec = _records(n)
    for i in range(n):
        state = vehicle.step(state, {"cmd_motor_speeds": commands(i * dt, hover)}, dt)
        state["wind"] = wind.copy()  # rotorpy's wind is set by the caller (as its simulate's wind profile)
        R = Rotation.from_quat(state["q"]).as_matrix()  # q = [i, j, k, w]
        airspeed = R.T @ (state["v"] - wind)
        F, M = vehicle.compute_body_wrench(state["w"], state["rotor_speeds"], airspeed)
        rec["speeds"][i], rec["force"][i], rec["moment"][i] = state["rotor_speeds"], F, M
        rec["thrust"][i] = vehicle.compute_body_wrench(np.zeros(3), state["rotor_speeds"], np.zeros(3))[0][2]
        rec["drag"][i] = vehicle.compute_body_wrench(state["w"], np.zeros(4), airspeed)[0]  # rotors at rest: D
        rec["x"][i], rec["v"][i], rec["R"][i] = state["x"], state["v"], R
    return rec


def fly_plant(duration: float, dt: float, integrator: IntegratorSettings, wind=WIND) -> dict:
    """:func:`fly_rotorpy`'s flight through this project's plant (``plant_params``), the
    commands given as thrusts k_eta w_cmd^2 (the plant's rotor command), the records from its
    state and its compiled force kernels."""
    from rotorpy.vehicles.hummingbird_params import quad_params

    params = plant_params(quad_params)
    k = params.rotors.thrust_coefficient
    hover = hover_speed(quad_params)
    wind = np.asarray(wind, dtype=float)
    plant = Plant(ACMSModel(params), integrator=integrator)
    y = plant.state
    y[16:] = hover  # the rotors' state at hover, as rotorpy's
    plant.state = y
    n = int(round(duration / dt))
    rec = _records(n)
    for i in range(n):
        w_cmd = commands(i * dt, hover)
        inp = plant.actuation.input_vector(thrusts=k * w_cmd**2, wind=wind)
        y = plant.step_inputs(dt, inp)
        xi, xi_dot, speeds = y[0:8], y[8:16], y[16:]
        wrench = forces.body_wrench(xi, step.applied_forces(y, inp, plant.model.constants, np.empty(y.size), True))
        rec["speeds"][i], rec["force"][i], rec["moment"][i] = speeds, wrench[:3], wrench[3:]
        rec["thrust"][i] = k * np.sum(speeds**2)
        rec["drag"][i] = forces.body_wrench(
            xi, aero.aero_forces(xi, xi_dot, inp, np.zeros(4), plant.model.constants, True)
        )[:3]
        rec["x"][i], rec["v"][i], rec["R"][i] = xi[0:3], xi_dot[0:3], rotation_matrix(*xi[3:6])
    return rec


def differences(a: dict, b: dict) -> dict:
    """The largest differences of flight a from flight b over the run: relative for the rotor
    speeds (per rotor), collective thrust, body drag and total body force (vector norms);
    absolute for position (m), velocity (m/s) and attitude (rad, the angle of R_a^T R_b)."""
    n = a["x"].shape[0]

    def rel(name):
        d = np.linalg.norm((a[name] - b[name]).reshape(n, -1), axis=1)
        return float(np.max(d / np.linalg.norm(b[name].reshape(n, -1), axis=1)))

    cos = (np.einsum("nij,nij->n", a["R"], b["R"]) - 1.0) / 2.0
    return {
        "speeds": float(np.max(np.abs(a["speeds"] - b["speeds"]) / b["speeds"])),
        "thrust": rel("thrust"),
        "drag": rel("drag"),
        "force": rel("force"),
        "position": float(np.max(np.linalg.norm(a["x"] - b["x"], axis=1))),
        "velocity": float(np.max(np.linalg.norm(a["v"] - b["v"], axis=1))),
        "attitude": float(np.max(np.arccos(np.clip(cos, -1.0, 1.0)))),
    }
