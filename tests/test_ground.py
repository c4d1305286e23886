"""The optional ground plane: the vehicle rests on its landing gear, reads -g, lifts off."""

import math

import numpy as np
import pytest

from acms_fmu import ACMSModel, ACMSParams, Plant
from acms_fmu.model.plant import IntegratorSettings
from acms_fmu.model.kernels.outputs import OUT_SPECIFIC_FORCE, plant_outputs
from acms_fmu.bridge.sensors import SensorSuite

GROUNDED = ACMSParams().replace(**{"environment.ground": True})


def settle(model, seconds, thrust=0.0, force=(0, 0, 0), xi0=None):
    xi0 = xi0 if xi0 is not None else np.array([0, 0, model.params.uav.gear_height, 0, 0, 0, 0, 0])
    plant = Plant(model, xi0)
    for _ in range(int(round(seconds / 0.01))):
        plant.step(0.01, thrusts=[thrust] * 8, force=force)
    return plant


def test_ground_is_off_by_default():
    model = ACMSModel()
    assert not model.params.environment.ground
    np.testing.assert_array_equal(model.ground_force(np.array([0, 0, -5.0, 0, 0, 0, 0, 0]), np.zeros(8)), 0)


def test_default_gear_clears_the_hanging_arm():
    p = ACMSParams()
    assert p.uav.gear_height > p.arm.length + p.arm.base_offset


def test_vehicle_rests_still_and_reads_minus_g():
    model = ACMSModel(GROUNDED)
    plant = settle(model, 3.0)
    k = GROUNDED.environment.ground_stiffness
    expected_z = GROUNDED.uav.gear_height - model.total_mass * model.gravity / (4 * k)
    assert plant.xi[2] == pytest.approx(expected_z, abs=1e-5)
    assert np.max(np.abs(plant.xi_dot)) < 1e-5
    np.testing.assert_allclose(plant.xi[3:6], 0, atol=1e-9)
    o = plant_outputs(plant.state, plant.actuation.input_vector(thrusts=[0] * 8), model.constants)
    acc = SensorSuite().accelerometer(o[OUT_SPECIFIC_FORCE : OUT_SPECIFIC_FORCE + 3])
    assert acc[2] == pytest.approx(-9.80665, abs=1e-4)
    np.testing.assert_allclose(acc[0:2], 0, atol=1e-6)


def test_lifts_off_only_when_thrust_exceeds_weight():
    model = ACMSModel(GROUNDED)
    hover = model.total_mass * model.gravity / (8 * math.cos(math.radians(25)))
    below = settle(model, 2.0, thrust=0.95 * hover)
    assert below.xi[2] < GROUNDED.uav.gear_height  # still on the gear
    above = settle(model, 2.0, thrust=1.1 * hover)
    assert above.xi[2] > GROUNDED.uav.gear_height + 0.1 and above.xi_dot[2] > 0


def test_friction_holds_a_small_push_and_yields_to_a_large_one():
    model = ACMSModel(GROUNDED)
    weight = model.total_mass * model.gravity
    mu = GROUNDED.environment.ground_friction
    small = settle(model, 2.0, force=(0.3 * mu * weight, 0, 0))
    slip = GROUNDED.environment.ground_slip_speed
    assert abs(small.xi_dot[0]) < 0.5 * slip  # creeps at most (regularized friction)
    assert np.max(np.abs(small.xi_dot[3:6])) < 1e-3  # and does not chatter (the arm may swing)
    large = settle(model, 2.0, force=(2.0 * mu * weight, 0, 0))
    assert large.xi_dot[0] > 1.0


def test_ground_force_does_work_only_against_motion():
    """Contact dissipates: moving into the ground with damping, the power is negative."""
    model = ACMSModel(GROUNDED)
    xi = np.array([0, 0, GROUNDED.uav.gear_height - 0.01, 0.1, -0.05, 0, 0, 0])
    xi_dot = np.array([0.2, 0, -0.3, 0, 0, 0, 0, 0])
    u = model.ground_force(xi, xi_dot)
    assert u[2] > 0 and u @ xi_dot < 0


@pytest.mark.parametrize("height, sink_rate", [(1.0, 0.0), (0.3, 12.0)])
def test_short_steps_only_near_the_ground_change_no_landing(height, sink_rate):
    """The one-section rk4 plant takes the ground's 1 ms sub-steps only while a foot is within
    reach of it (kernels.forces.ground_within_reach): a drop onto the gear, free fall at
    4 ms sub-steps then contact at 1 ms, lands as a plant held to 1 ms throughout does (RK4
    is exact for the free fall's parabola). Were the reach too short, the fast drop would
    meet the ground in a 4 ms sub-step (unstable at k = 4e4 N/m per foot) and differ."""
    model = ACMSModel(GROUNDED)
    xi0 = np.array([0, 0, GROUNDED.uav.gear_height + height, 0, 0, 0, 0.3, 0])
    v0 = np.array([0, 0, -sink_rate, 0, 0, 0, 0, 0])
    adaptive, held = Plant(model, xi0, v0), Plant(model, xi0, v0, integrator=IntegratorSettings("rk4", max_step=1e-3))
    assert adaptive.max_step > 1e-3 == held.max_step
    zs = []
    for _ in range(500):  # 2 s at the PX4 bridge's 4 ms step
        adaptive.step(0.004, thrusts=[0.0] * 8)
        held.step(0.004, thrusts=[0.0] * 8)
        zs.append(adaptive.xi[2])
    assert min(zs) < GROUNDED.uav.gear_height  # it landed
    np.testing.assert_allclose(adaptive.xi, held.xi, atol=2e-4)
    np.testing.assert_allclose(adaptive.xi_dot, held.xi_dot, atol=2e-3)
