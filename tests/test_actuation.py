import math

import numpy as np
from hypothesis import given, strategies as st

import reference as ref
from conftest import states
from acms_fmu import ACMSParams, Actuation, IntegratorSettings, Plant
from acms_fmu.model.actuation import tip_jacobian


def tip_world(params, xi):
    theta, phi = math.hypot(xi[6], xi[7]), math.atan2(xi[7], xi[6])
    p = ref.cc_point(theta, phi, params.arm.length, params.arm.length, params.arm.base_offset)
    return xi[0:3] + ref.uav_rotation(xi) @ p


@given(states(), st.lists(st.floats(-5, 5), min_size=9, max_size=9))
def test_external_loads_do_their_virtual_work(model, state, loads):
    """u . xi_dot equals the physical power of each load, with velocities from independent poses."""
    xi, xi_dot = state
    params = model.params
    f, tau, f_tip = np.split(np.asarray(loads), 3)
    act = Actuation(params)
    u = act.external_forces(xi, force=f, torque=tau, tip_force=f_tip)
    v_tip = ref.fd4(lambda t: tip_world(params, xi + t * xi_dot), 1e-4)
    omega_world = ref.uav_rotation(xi) @ ref.body_rates(xi, xi_dot)
    power = f @ xi_dot[0:3] + tau @ omega_world + f_tip @ v_tip
    assert abs(u @ xi_dot - power) <= 1e-7 * (1 + abs(power))
    # the numpy tip Jacobian agrees with the compiled path
    np.testing.assert_allclose(act.external_forces(xi, tip_force=f_tip), tip_jacobian(params, xi).T @ f_tip, atol=1e-12)


def test_body_fixed_thrust_turns_with_the_uav(model):
    """Thrusts are held in F_q over a step: a spinning UAV's thrust turns with it."""
    xi0 = np.array([0, 0, 0, 0.0, 0.3, 0, 0, 0])
    xd0 = np.array([0, 0, 0, 3.0, 0, 0, 0, 0])  # fast roll
    act = Actuation(model.params)
    thrusts = np.full(8, 5.0)
    held_thrust = Plant(model, xi0, xd0, IntegratorSettings("dopri5", rtol=1e-11, atol=1e-12))
    held_thrust.step(0.05, thrusts=thrusts)
    held_u = Plant(model, xi0, xd0, IntegratorSettings("dopri5", rtol=1e-11, atol=1e-12))
    held_u.step(0.05, act.generalized_forces(xi0, thrusts, [0, 0, 0]))
    # rolling turns the thrust sideways: the y velocity differs
    assert abs(held_thrust.xi_dot[1] - held_u.xi_dot[1]) > 1e-3
    # and it is what re-evaluating the world force every 10 us gives (that reference
    # lags the rotation by half a step, an error proportional to its step)
    fine = Plant(model, xi0, xd0, IntegratorSettings("rk4", max_step=1e-5))
    for _ in range(5000):
        fine.step(1e-5, act.generalized_forces(fine.xi, thrusts, [0, 0, 0]))
    np.testing.assert_allclose(held_thrust.state, fine.state, atol=6e-5)
    # a straight arm under thrust along its own axis does not bend
    np.testing.assert_allclose(held_thrust.xi[6:8], 0, atol=1e-12)


def test_input_vector_refuses_bad_values():
    act = Actuation(ACMSParams())
    for kwargs in ({"thrusts": [1.0] * 7}, {"tensions": [1.0, math.nan, 0]}, {"tip_force": [math.inf, 0, 0]}):
        try:
            act.input_vector(**kwargs)
        except ValueError as exc:
            assert next(iter(kwargs)) in str(exc)
        else:
            raise AssertionError(f"{kwargs} accepted")
