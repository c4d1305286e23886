"""The generated PX4 airframe against PX4's rules (tests/px4_standin.py names the PX4 file
of each): parameter names PX4 SITL has, a complete SITL airframe file, and PX4's own
allocation and thrust model applied to its hover command giving our plant's hover thrust."""

import math
import re

import numpy as np
import pytest

from acms_fmu import ACMSParams
from acms_fmu.model.rotor_geometry import allocation_matrix, rotor_axes, rotor_positions
from acms_fmu.bridge.frames import flu_to_frd
from acms_fmu.bridge.airframe import AIRFRAME_ID, AIRFRAME_NAME, effectiveness as airframe_effectiveness, px4_airframe
from acms_fmu.bridge.mapping import ActuatorMapping
from px4_standin import (
    CA_AIRFRAME_MULTIROTOR,
    FUNCTION_ACTUATOR_SET1,
    FUNCTION_MOTOR1,
    MAV_TYPE_OCTOROTOR,
    MPC_THR_HOVER_RANGE,
    PX4_SITL_PARAMETERS,
    allocation,
    effectiveness,
    parse_airframe,
    px4_controls,
)

PARAMS = ACMSParams()
TEXT = px4_airframe(PARAMS)
AIRFRAME = parse_airframe(TEXT)
MAPPING = ActuatorMapping(PARAMS.rotors.count, PARAMS.rotors.max_thrust, PARAMS.tendons.max_tension)


def plant_wrench(controls) -> np.ndarray:
    """[F; tau] on the plant (FLU) for HIL_ACTUATOR_CONTROLS values PX4 sends armed."""
    thrusts, _ = MAPPING.apply(controls, 128 | 1)
    return allocation_matrix(PARAMS.rotors) @ thrusts


def test_every_parameter_is_one_px4_sitl_has():
    unknown = sorted(set(AIRFRAME) - set(PX4_SITL_PARAMETERS))
    assert not unknown, f"not PX4 SITL parameters: {unknown}"
    assert "HIL_ACT_FUNC1" not in TEXT  # HITL only: SITL's outputs are pwm_out_sim's PWM_MAIN_FUNCn


def test_rotor_values_are_in_px4s_ranges():
    """control_allocator/module.yaml: positions and axes in [-100, 100], CT in [0, 100], KM in [-1, 1]."""
    for i in range(int(AIRFRAME["CA_ROTOR_COUNT"])):
        assert all(-100 <= AIRFRAME[f"CA_ROTOR{i}_{k}"] <= 100 for k in ("PX", "PY", "PZ", "AX", "AY", "AZ"))
        assert 0 < AIRFRAME[f"CA_ROTOR{i}_CT"] <= 100 and -1 <= AIRFRAME[f"CA_ROTOR{i}_KM"] <= 1


def test_file_is_complete_as_px4s_sitl_airframes():
    lines = TEXT.splitlines()
    assert lines[0] == "#!/bin/sh" and any(line.startswith("# @name ") for line in lines)
    assert any(line.startswith("# @type ") for line in lines)
    assert ". ${R}etc/init.d/rc.mc_defaults" in lines  # as 10016_none_iris, 10019_omnicopter
    assert AIRFRAME["MAV_TYPE"] == MAV_TYPE_OCTOROTOR and AIRFRAME["CA_AIRFRAME"] == CA_AIRFRAME_MULTIROTOR
    assert AIRFRAME["CA_ROTOR_COUNT"] == 8 and AIRFRAME["THR_MDL_FAC"] == 1.0
    assert MPC_THR_HOVER_RANGE[0] <= AIRFRAME["MPC_THR_HOVER"] <= MPC_THR_HOVER_RANGE[1]
    assert [AIRFRAME[f"PWM_MAIN_FUNC{i}"] for i in range(1, 9)] == [FUNCTION_MOTOR1 + i for i in range(8)]
    assert [AIRFRAME[f"PWM_MAIN_FUNC{ch + 1}"] for ch in MAPPING.tendon_channels] == [
        FUNCTION_ACTUATOR_SET1 + j for j in range(3)
    ]
    assert f"{AIRFRAME_ID}_{AIRFRAME_NAME}" == "22001_none_acms_octa"


def test_px4s_hover_command_gives_the_plants_hover_thrust():
    """MPC_THR_HOVER through PX4's allocation, thrust model and pwm_out_sim, then the
    bridge's mapping and the plant's rotors: the weight within 1 %, no torque."""
    wrench = plant_wrench(px4_controls(AIRFRAME, AIRFRAME["MPC_THR_HOVER"]))
    weight = PARAMS.total_mass * PARAMS.environment.gravity
    assert wrench[2] == pytest.approx(weight, rel=0.01)
    np.testing.assert_allclose(wrench[[0, 1, 3, 4, 5]], 0.0, atol=0.01 * weight)


def test_px4s_torque_commands_turn_the_plant_the_same_way():
    """A normalized roll, pitch or yaw command gives a plant torque about that axis (FRD),
    with little about the others."""
    hover = AIRFRAME["MPC_THR_HOVER"]
    for axis in range(3):
        cmd = np.zeros(3)
        cmd[axis] = 0.1
        tau = flu_to_frd(plant_wrench(px4_controls(AIRFRAME, hover, torque=cmd))[3:6])
        assert tau[axis] > 0.05 and np.all(np.abs(np.delete(tau, axis)) < 0.1 * tau[axis])


def test_moments_and_lift_equal_the_plants_in_frd():
    """PX4's effectiveness of the file (per normalized thrust c, T = T_max c) has our
    allocation's moments and vertical force; only the horizontal rotor forces, which
    cancel at equal thrusts, are outside it."""
    B = effectiveness(AIRFRAME)
    A = allocation_matrix(PARAMS.rotors) * PARAMS.rotors.max_thrust
    A_frd = np.vstack([flu_to_frd(A[3:6].T).T, flu_to_frd(A[0:3].T).T])  # moment, then force, as PX4
    np.testing.assert_allclose(B[[0, 1, 2, 5]], A_frd[[0, 1, 2, 5]], atol=5e-6)  # 6-digit file values
    np.testing.assert_allclose(B[3:5], 0.0)
    np.testing.assert_allclose(A_frd[3:5].sum(axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(airframe_effectiveness(PARAMS), B, atol=5e-6)


def test_the_true_tilted_axes_would_not_hover_under_px4s_normalization():
    """Why the file gives PX4 upright rotors: with the real canted axes PX4's thrust
    normalization leaves a hover command above 1 (ControlAllocationPseudoInverse.cpp)."""
    tilted = dict(AIRFRAME)
    A = allocation_matrix(PARAMS.rotors)
    f, m = flu_to_frd(A[0:3].T), flu_to_frd(A[3:6].T)
    for i in range(8):
        p = np.cross(f[i], m[i]) / (f[i] @ f[i])  # a point on the rotor's line of action
        tilted.update({f"CA_ROTOR{i}_{k}": v for k, v in zip(("AX", "AY", "AZ"), f[i])})
        tilted.update({f"CA_ROTOR{i}_{k}": v for k, v in zip(("PX", "PY", "PZ"), p)})
        tilted[f"CA_ROTOR{i}_CT"] = PARAMS.rotors.max_thrust
    B = effectiveness(tilted)
    lift_per_command = -(B[5] @ (allocation(B) @ [0, 0, 0, 0, 0, -1.0]))
    assert PARAMS.total_mass * PARAMS.environment.gravity / lift_per_command > 1.0


def test_tendons_follow_px4s_actuator_set_over_the_full_range():
    """MAV_CMD_DO_SET_ACTUATOR param1-3 in [-1, 1] arrive on the tendon channels through
    pwm_out_sim: -1 slack, 0 half, +1 full tension; never set (NaN) is 0, half."""
    hover = AIRFRAME["MPC_THR_HOVER"]
    for value, fraction in ((-1.0, 0.0), (0.0, 0.5), (1.0, 1.0), (0.5, 0.75), (math.nan, 0.5)):
        controls = px4_controls(AIRFRAME, hover, actuator_set=(value, value, value, math.nan, math.nan, math.nan))
        _, tensions = MAPPING.apply(controls, 128 | 1)
        np.testing.assert_allclose(tensions, fraction * PARAMS.tendons.max_tension, atol=0.1)
    _, tensions = MAPPING.apply(px4_controls(AIRFRAME, hover, actuator_set=(1.0,) * 6, armed=False), 1)
    np.testing.assert_array_equal(tensions, 0.0)  # disarmed: PX4 sends zeros, the bridge slackens


def test_each_rotor_against_the_plants_parameters():
    """Per rotor, from params.rotors and model.actuation: the file's comment names the real
    hub, canted axis and spin; PX4's upright rotor carries its vertical thrust (CT = T_max
    cos cant), its yaw moment (KM = -Gamma (d tan cant + k) in FRD: the cant's moment arm
    and the drag torque, both with the spin sign) and sits at the hub's angle."""
    r = PARAMS.rotors
    cant = math.radians(r.cant_deg)
    hubs, axes = flu_to_frd(rotor_positions(r)), flu_to_frd(rotor_axes(r))
    comments = re.findall(
        r"^# rotor (\d+): hub \(([^)]*)\) m, real axis \(([^)]*)\), spin ([+-]1)$", TEXT, re.MULTILINE
    )
    assert [int(c[0]) for c in comments] == list(range(r.count))
    for i, (_, hub, axis, spin) in enumerate(comments):
        np.testing.assert_allclose([float(v) for v in hub.split(",")], hubs[i], atol=1e-6)
        np.testing.assert_allclose([float(v) for v in axis.split(",")], axes[i], atol=1e-6)
        assert axes[i][2] == pytest.approx(-math.cos(cant)) and int(spin) == r.gamma[i]
        row = {k: AIRFRAME[f"CA_ROTOR{i}_{k}"] for k in ("PX", "PY", "PZ", "AX", "AY", "AZ", "CT", "KM")}
        assert (row["AX"], row["AY"], row["AZ"]) == (0.0, 0.0, -1.0)
        assert row["CT"] == pytest.approx(r.max_thrust * math.cos(cant), abs=1e-6)
        assert row["KM"] == pytest.approx(-r.gamma[i] * (r.radius * math.tan(cant) + r.torque_ratio), abs=1e-6)
        direction = np.array([row["PX"], row["PY"]]) / math.hypot(row["PX"], row["PY"])
        np.testing.assert_allclose(direction, hubs[i][:2] / r.radius, atol=1e-5)
        assert row["PZ"] == pytest.approx(hubs[i][2], abs=1e-6)


def test_hover_thrust_and_outputs_from_the_plants_parameters():
    """MPC_THR_HOVER is the weight over the upright rotors' full lift (PX4 normalizes each
    equal rotor to 1 per unit thrust command, THR_MDL_FAC 1 makes it linear in the command);
    PWM_MAIN_FUNC 1-8 are the motors and the tendon channels Offboard Actuator Set 1-3."""
    r = PARAMS.rotors
    weight = PARAMS.total_mass * PARAMS.environment.gravity
    assert AIRFRAME["MPC_THR_HOVER"] == pytest.approx(
        weight / (r.count * r.max_thrust * math.cos(math.radians(r.cant_deg))), abs=1e-4
    )
    assert AIRFRAME["THR_MDL_FAC"] == 1.0
    assert MAPPING.control_for_thrust(r.max_thrust / 4) == pytest.approx(0.5)  # the bridge's rotors: T ~ u^2
    assert [AIRFRAME[f"PWM_MAIN_FUNC{ch + 1}"] for ch in MAPPING.tendon_channels] == [301, 302, 303]
