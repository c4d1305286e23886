import math

import numpy as np
import pytest

from acms_fmu import IntegratorSettings, ParameterError, Plant
from acms_fmu.model.integrators import IntegrationError


def test_rk4_and_dopri5_agree(model):
    xi0 = np.array([0, 0, 1, 0.2, -0.1, 0.3, 0.5, -0.2])
    xd0 = np.array([0.1, 0, 0, 0.3, 0.1, 0, 1.0, 0.5])
    u = model.gravity_vector(np.zeros(8))
    a = Plant(model, xi0, xd0, IntegratorSettings("rk4", max_step=0.0025))
    b = Plant(model, xi0, xd0, IntegratorSettings("dopri5", rtol=1e-11, atol=1e-12))
    for _ in range(100):
        a.step(0.01, u)
        b.step(0.01, u)
    assert a.time == pytest.approx(1.0) and b.time == pytest.approx(1.0)
    np.testing.assert_allclose(a.state, b.state, atol=1e-7)


def test_free_fall_of_straight_arm_is_exact():
    """A straight, still arm on a level UAV falls with it and stays straight (theta = 0 is ordinary)."""
    plant = Plant()
    for _ in range(100):
        plant.step(0.01, np.zeros(8))
    np.testing.assert_allclose(plant.xi[0:2], 0, atol=0)
    assert plant.xi[2] == pytest.approx(-0.5 * 9.80665, rel=1e-12)
    np.testing.assert_allclose(plant.xi[3:8], 0, atol=1e-15)


def test_sub_steps_follow_max_step(model):
    u = model.gravity_vector(np.zeros(8))
    xi0 = np.array([0, 0, 0, 0, 0, 0, 1.0, 0])
    one = Plant(model, xi0, integrator=IntegratorSettings("rk4", max_step=0.01))
    four = Plant(model, xi0, integrator=IntegratorSettings("rk4", max_step=0.0025))
    fine = Plant(model, xi0, integrator=IntegratorSettings("rk4", max_step=0.0025))
    one.step(0.01, u)
    for _ in range(4):
        fine.step(0.0025, u)
    four.step(0.01, u)
    np.testing.assert_allclose(four.state, fine.state, atol=1e-15)
    assert np.max(np.abs(one.state - fine.state)) > 0


def test_bad_inputs_leave_state_untouched(model):
    plant = Plant(model, np.array([0, 0, 0, 0.1, 0, 0, 0.2, 0]))
    before = plant.state
    for bad in ([math.nan] + [0.0] * 7, [math.inf] * 8, [0.0] * 7):
        with pytest.raises(ValueError):
            plant.step(0.01, bad)
    with pytest.raises(ValueError):
        plant.step(-0.01, np.zeros(8))
    np.testing.assert_array_equal(plant.state, before)
    assert plant.time == 0.0


def test_integration_failure_is_reported_and_state_kept(model):
    plant = Plant(model, np.zeros(8))
    before = plant.state
    with pytest.raises(IntegrationError):
        plant.step(0.01, np.array([0, 0, 0, 0, 0, 0, 1e300, 1e300]))
    np.testing.assert_array_equal(plant.state, before)


def test_integrator_settings_are_validated():
    with pytest.raises(ParameterError, match="integrator.method"):
        IntegratorSettings("euler")
    with pytest.raises(ParameterError, match="integrator.max_step"):
        IntegratorSettings(max_step=0.0)


def test_warm_up_changes_nothing(model):
    for method in ("rk4", "dopri5"):
        plant = Plant(model, xi0=[0.1, 0.2, 0.3, 0.1, -0.1, 0.2, 0.5, -0.3], integrator=IntegratorSettings(method))
        plant.step(0.01, thrusts=[5.0] * 8)
        before = plant.snapshot()
        plant.warm_up()
        after = plant.snapshot()
        np.testing.assert_array_equal(after[0], before[0])
        assert after[1:] == before[1:]
