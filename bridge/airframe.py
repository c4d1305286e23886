"""A PX4 airframe snippet for the tilted octarotor, generated from the parameters.

PX4's control allocation describes each rotor by its position CA_ROTORn_PX/PY/PZ and
thrust axis CA_ROTORn_AX/AY/AZ in the body FRD frame, its thrust coefficient CA_ROTORn_CT
(thrust = CT u^2, the bridge's motor curve) and moment ratio CA_ROTORn_KM; PX4 models a
rotor's moment as CT u^2 (r x a - KM a). Our rotor i yields r x f + Gamma_i k f, so
KM = -Gamma_i k. The tendons ride on servo outputs 1-3.
"""
from __future__ import annotations

import numpy as np

from acms_fmu.actuation import rotor_axes, rotor_positions
from acms_fmu.frames import flu_to_frd
from acms_fmu.params import ACMSParams

MOTOR_FUNCTION = 101  # PX4 output function Motor1
SERVO_FUNCTION = 201  # Servo1


def rotor_table(params: ACMSParams) -> list[dict]:
    r = params.rotors
    pos, axes = flu_to_frd(rotor_positions(r)), flu_to_frd(rotor_axes(r))
    return [{"px": p[0], "py": p[1], "pz": p[2], "ax": a[0], "ay": a[1], "az": a[2], "ct": r.max_thrust,
             "km": -g * r.torque_ratio} for p, a, g in zip(pos, axes, r.gamma)]


def px4_airframe(params: ACMSParams | None = None, tendon_channels=(8, 9, 10)) -> str:
    params = params or ACMSParams()
    lines = ["# acms-fmu: tilted-rotor octarotor with a tendon-driven arm (generated; PX4 v1.14+)",
             f"# {params.rotors.count} rotors, cant {params.rotors.cant_deg} deg, radius {params.rotors.radius} m",
             "param set-default CA_AIRFRAME 7  # Motors (6DOF)",
             f"param set-default CA_ROTOR_COUNT {params.rotors.count}"]
    for i, row in enumerate(rotor_table(params)):
        for key in ("px", "py", "pz", "ax", "ay", "az", "ct", "km"):
            lines.append(f"param set-default CA_ROTOR{i}_{key.upper()} {row[key]:.6f}")
    lines.append("# simulator outputs: HIL_ACTUATOR_CONTROLS channel n carries output function HIL_ACT_FUNC(n+1)")
    for i in range(params.rotors.count):
        lines.append(f"param set-default HIL_ACT_FUNC{i + 1} {MOTOR_FUNCTION + i}  # Motor{i + 1}")
    for j, ch in enumerate(tendon_channels):
        lines.append(f"param set-default HIL_ACT_FUNC{ch + 1} {SERVO_FUNCTION + j}  # Servo{j + 1}: tendon {j + 1}")
    return "\n".join(lines) + "\n"


def effectiveness(params: ACMSParams) -> np.ndarray:
    """PX4's 6 x n effectiveness (FRD) rebuilt from the snippet's rotor table, per unit CT u^2."""
    cols = []
    for row in rotor_table(params):
        r = np.array([row["px"], row["py"], row["pz"]])
        a = np.array([row["ax"], row["ay"], row["az"]])
        cols.append(np.concatenate([a, np.cross(r, a) - row["km"] * a]))
    return np.array(cols).T
