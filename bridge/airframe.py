"""A PX4 SITL airframe file for the tilted-rotor octorotor, generated from the parameters.

It has what PX4's own SITL airframes have (``ROMFS/px4fmu_common/init.d-posix/airframes``,
e.g. ``10016_none_iris``, ``10019_omnicopter``): the shell header with ``@name`` and
``@type``, the multicopter defaults (``rc.mc_defaults``), ``MAV_TYPE``, the control
allocation geometry, the thrust curve, the hover thrust and the output functions of
pwm_out_sim (``PWM_MAIN_FUNCn``, the outputs SITL sends in HIL_ACTUATOR_CONTROLS).

Geometry: PX4 describes rotor n (from 0) by its position CA_ROTORn_PX/PY/PZ and thrust axis
CA_ROTORn_AX/AY/AZ in body FRD, its thrust coefficient CT and moment ratio KM, and models
its thrust as CT u a and its moment as CT (p x a) - CT KM a
(``src/modules/control_allocator/VehicleActuatorEffectiveness/ActuatorEffectivenessRotors.cpp``).
Our rotors are canted tangentially, but PX4's allocator cannot be given that tilt: it
divides the thrust columns of its pseudo-inverse by the mean norm of each rotor's 3-D
thrust row (``ControlAllocationPseudoInverse.cpp``), so the horizontal components shrink the
vertical authority and hovering would need a collective command of about 1.4 (beyond 1,
and beyond MPC_THR_HOVER's 0.8 maximum). The airframe therefore gives PX4 each rotor's
vertical thrust (axis -z, CT = T_max cos(cant)) and places it so that its roll, pitch and
yaw moments are exactly ours: with m the rotor's moment per newton (r x f + Gamma_i k f in
FRD) and l = cos(cant), PX = m_y / l, PY = -m_x / l, KM = m_z / l. Only the rotors'
horizontal forces stay outside PX4's model (they cancel at equal thrusts).
"""

from __future__ import annotations

import numpy as np

from acms_fmu.model.rotor_geometry import allocation_matrix, rotor_axes, rotor_positions
from acms_fmu.model.params import ACMSParams

from .frames import flu_to_frd
from .mapping import ActuatorMapping

AIRFRAME_ID = 22001  # PX4 leaves 22000-22999 to custom airframes
AIRFRAME_NAME = "none_acms_octa"  # "none_": PX4 starts no simulator of its own, it connects to ours
MAV_TYPE_OCTOROTOR = 14
CA_AIRFRAME_MULTIROTOR = 0
MOTOR_FUNCTION = 101  # PX4 output function Motor1 (src/lib/mixer_module/output_functions.yaml)
ACTUATOR_SET_FUNCTION = 301  # Offboard Actuator Set 1, set by MAV_CMD_DO_SET_ACTUATOR param1
THRUST_MODEL_QUADRATIC = 1.0  # THR_MDL_FAC: thrust ~ u^2, the bridge's motor curve
SMALL_MIX_ENTRY = 1e-3  # PX4 zeroes smaller allocation entries (ControlAllocationPseudoInverse.cpp)


def rotor_table(params: ACMSParams) -> list[dict]:
    """CA_ROTORn_* values per rotor (body FRD; PX, PY, PZ, KM in m, CT in N): the upright
    rotor with our rotor's vertical thrust and moments."""
    A = allocation_matrix(params.rotors)  # FLU, per newton: [f; r x f + Gamma k f]
    forces, moments = flu_to_frd(A[0:3].T), flu_to_frd(A[3:6].T)
    hubs = flu_to_frd(rotor_positions(params.rotors))
    rows = []
    for f, m, hub in zip(forces, moments, hubs):
        lift = -f[2]  # FRD z points down
        rows.append(
            {
                "px": m[1] / lift,
                "py": -m[0] / lift,
                "pz": hub[2],
                "ax": 0.0,
                "ay": 0.0,
                "az": -1.0,
                "ct": params.rotors.max_thrust * lift,
                "km": m[2] / lift,
            }
        )
    return rows


def true_rotors(params: ACMSParams) -> list[dict]:
    """What rotor n (from 0; the paper's rotor n + 1) really is, in body FRD: its hub (m),
    its canted thrust axis (unit) and its spin sign Gamma (+1 / -1 as in eq. 30)."""
    r = params.rotors
    hubs, axes = flu_to_frd(rotor_positions(r)), flu_to_frd(rotor_axes(r))
    return [{"hub": hub, "axis": axis, "spin": spin} for hub, axis, spin in zip(hubs, axes, r.gamma)]


def effectiveness(params: ACMSParams) -> np.ndarray:
    """PX4's 6 x n effectiveness (rows: moment FRD, then thrust FRD) per unit actuator value."""
    cols = []
    for row in rotor_table(params):
        p = np.array([row["px"], row["py"], row["pz"]])
        a = np.array([row["ax"], row["ay"], row["az"]])
        cols.append(row["ct"] * np.concatenate([np.cross(p, a) - row["km"] * a, a]))
    return np.array(cols).T


def hover_thrust(params: ACMSParams) -> float:
    """MPC_THR_HOVER: the collective thrust command (PX4's normalized thrust setpoint, -z in
    FRD) whose allocation holds the vehicle's weight.

    PX4 allocates with the pseudo-inverse of the effectiveness and divides its thrust
    columns by the mean norm of the actuators' thrust rows (ControlAllocationPseudoInverse
    ``updateControlAllocationMatrixScale``); with THR_MDL_FAC 1 the rotors' thrust is then
    linear in the command, so the hover command is the weight over the lift per unit command.
    """
    B = effectiveness(params)
    mix = np.linalg.pinv(B)
    mix[:, 3:6] /= np.mean(np.linalg.norm(mix[:, 3:6], axis=1))
    mix[np.abs(mix) < SMALL_MIX_ENTRY] = 0.0
    u_per_command = mix[:, 5] * -1.0  # thrust setpoint z = -1
    lift_per_command = -(B[5] @ u_per_command)  # up is -z in FRD
    return params.total_mass * params.environment.gravity / lift_per_command


def _vector(v) -> str:
    return "(" + ", ".join(f"{round(x, 6) + 0.0:.6f}" for x in v) + ")"  # + 0.0: no "-0"


def px4_airframe(params: ACMSParams | None = None, mapping: ActuatorMapping | None = None) -> str:
    """The airframe file's text (for ``ROMFS/px4fmu_common/init.d-posix/airframes/``)."""
    params = params or ACMSParams()
    r = params.rotors
    mapping = mapping or ActuatorMapping.from_params(params)
    lines = [
        "#!/bin/sh",
        "#",
        "# @name ACMS tilted-rotor octorotor with a tendon-driven continuum arm (acms-fmu)",
        "#",
        "# @type Octorotor +",
        "# @class Copter",
        "#",
        f"# Generated by `acms bridge airframe`: {r.count} rotors on a {r.radius} m circle, canted {r.cant_deg} deg,",
        f"# {r.max_thrust} N each at full command; mass {params.total_mass:.4f} kg. The simulator is",
        "# `acms bridge px4` (PX4's simulator_mavlink connects to it on TCP 4560).",
        "#",
        "",
        ". ${R}etc/init.d/rc.mc_defaults",
        "",
        f"param set-default MAV_TYPE {MAV_TYPE_OCTOROTOR}  # octorotor",
        "",
        "# control allocation in body FRD. The real rotors are canted tangentially (their axes below);",
        "# PX4's allocator normalizes thrust by each rotor's 3-D thrust row, which with these axes would",
        "# ask for a hover command above 1, so PX4 gets upright rotors (AZ -1) with the real rotors'",
        "# vertical thrust (CT = max thrust x cos cant) placed to give their roll, pitch and yaw moments",
        "# (PX, PY, KM); only their horizontal forces, which cancel at equal thrusts, are left out.",
        f"param set-default CA_AIRFRAME {CA_AIRFRAME_MULTIROTOR}  # Multirotor",
        f"param set-default CA_ROTOR_COUNT {r.count}",
    ]
    for i, (row, real) in enumerate(zip(rotor_table(params), true_rotors(params))):
        lines.append(
            f"# rotor {i}: hub {_vector(real['hub'])} m, real axis {_vector(real['axis'])}, spin {real['spin']:+d}"
        )
        for key in ("px", "py", "pz", "ax", "ay", "az", "ct", "km"):
            lines.append(f"param set-default CA_ROTOR{i}_{key.upper()} {round(row[key], 6) + 0.0:.6f}")  # no "-0"
    lines += [
        "",
        "# thrust curve: the bridge's rotors give CT u^2, PX4 inverts it; hover from mass and geometry",
        f"param set-default THR_MDL_FAC {THRUST_MODEL_QUADRATIC:g}",
        f"param set-default MPC_THR_HOVER {hover_thrust(params):.4f}",
        "",
        "# outputs (pwm_out_sim): HIL_ACTUATOR_CONTROLS channel n-1 carries PWM_MAIN_FUNCn",
    ]
    for i in range(r.count):
        lines.append(f"param set-default PWM_MAIN_FUNC{i + 1} {MOTOR_FUNCTION + i}  # Motor{i + 1}")
    for j, ch in enumerate(mapping.tendon_channels):
        lines.append(
            f"param set-default PWM_MAIN_FUNC{ch + 1} {ACTUATOR_SET_FUNCTION + j}"
            f"  # Offboard Actuator Set {j + 1}: tendon {j + 1} (MAV_CMD_DO_SET_ACTUATOR param{j + 1})"
        )
    return "\n".join(lines) + "\n"
