"""rotorpy itself (PyPI ``rotorpy`` 3.0, not a transcription) as the world model's anchor
(issue 21): its Hummingbird flown by its own ``Multirotor`` and by this plant configured as
that vehicle, the same rotor speed commands and constant wind, side by side
(tests/rotorpy_anchor.py; the long run and every integrator: benchmarks/bench_rotorpy.py)."""

from __future__ import annotations

import pytest

import rotorpy_anchor as anchor
from acms_fmu.model.plant import IntegratorSettings

pytestmark = pytest.mark.skipif(
    not anchor.rotorpy_available(), reason="rotorpy is not installed (pip install rotorpy, or the bench extra)"
)

DURATION, STEP = 1.0, 0.01
SHORT = 0.6  # s: the step and 0.3 s of the sinusoids (rotorpy at rtol 1e-10 takes 2 s per flown s)
TIGHT = {"method": "RK45", "rtol": 1e-10, "atol": 1e-12}


def test_rotorpy_as_shipped_agrees_within_one_percent():
    """rotorpy with its own integrator settings (solve_ivp RK45, rtol 1e-3) against the plant
    as it runs (rk4 at 0.01 s): rotor speeds, thrust and body drag within the issue's 1 %
    (measured over 1 s: 2.9e-4, 4.0e-4, 1.8e-3), the trajectory within 4 mm and 4 mrad (measured
    1.1 mm, 1.0 mrad; what that is: rotorpy's RK45 at rtol 1e-3, as the next test shows, and the
    plant's rk4 at 0.01 s, benchmarks/bench_rotorpy.py)."""
    d = anchor.differences(
        anchor.fly_plant(DURATION, STEP, IntegratorSettings("rk4", max_step=STEP)), anchor.fly_rotorpy(DURATION, STEP)
    )
    assert d["speeds"] < 1e-2 and d["thrust"] < 1e-2 and d["drag"] < 1e-2 and d["force"] < 1e-2
    assert d["position"] < 4e-3 and d["attitude"] < 4e-3


def test_rotorpy_tight_agrees_to_integrator_precision():
    """Both integrating finely (rotorpy's RK45 at rtol 1e-10, the plant's rk4 at 1 ms) the two
    models are one: rotor speeds and thrust to 1e-9 (the rotor lag is solved exactly by both),
    body drag and body force to 1e-5, position to 1e-5 m over 0.6 s (measured 1.1e-7 drag, 3e-8 m; what remains
    is rk4's error and the 1e-9 kg arm this plant always carries)."""
    d = anchor.differences(
        anchor.fly_plant(SHORT, STEP, IntegratorSettings("rk4", max_step=1e-3)), anchor.fly_rotorpy(SHORT, STEP, TIGHT)
    )
    assert d["speeds"] < 1e-9 and d["thrust"] < 1e-9
    assert d["drag"] < 1e-5 and d["force"] < 1e-5
    assert d["position"] < 1e-5 and d["velocity"] < 1e-5 and d["attitude"] < 1e-5


def test_rotorpy_wrench_at_one_state():
    """At one moving, tilted, spinning state in the wind, rotorpy's ``compute_body_wrench``
    and this plant's force kernels give the same body force and moment (thrust, rotor drag,
    body drag and the rotors' torques) and the same body drag alone, to 1e-9."""
    import numpy as np
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    from acms_fmu.model.dynamics import ACMSModel
    from acms_fmu.model.kernels import aero, forces, step
    from acms_fmu.model.kinematics import euler_rate_matrix, rotation_matrix
    from acms_fmu.model.plant import Plant

    params = anchor.plant_params(quad_params)
    vehicle = Multirotor(anchor.rotorpy_params(quad_params, params), aero=True)
    plant = Plant(ACMSModel(params))
    k = params.rotors.thrust_coefficient
    xi = np.array([0.0, 0.0, 1.0, 0.1, -0.2, 0.3, 0.0, 0.0])
    xi_dot = np.array([2.0, -1.0, 0.5, 0.4, -0.3, 0.2, 0.0, 0.0])
    speeds = np.array([900.0, 950.0, 1000.0, 1050.0])
    y = np.concatenate([xi, xi_dot, speeds])
    inp = plant.actuation.input_vector(thrusts=k * np.full(4, 800.0) ** 2, wind=anchor.WIND)
    wrench = forces.body_wrench(xi, step.applied_forces(y, inp, plant.model.constants, np.empty(y.size), True))
    rates = euler_rate_matrix(xi[3], xi[4]) @ xi_dot[3:6]
    airspeed = rotation_matrix(*xi[3:6]).T @ (xi_dot[:3] - anchor.WIND)
    F, M = vehicle.compute_body_wrench(rates, speeds, airspeed)
    assert np.allclose(wrench[:3], F, rtol=1e-9, atol=1e-12)
    assert np.allclose(wrench[3:], M, rtol=1e-9, atol=1e-12)
    drag = forces.body_wrench(xi, aero.aero_forces(xi, xi_dot, inp, np.zeros(4), plant.model.constants, True))[:3]
    assert np.allclose(drag, vehicle.compute_body_wrench(rates, np.zeros(4), airspeed)[0], rtol=1e-9, atol=1e-15)
