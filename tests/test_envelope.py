"""The plant's operating envelope: the arm's bending limit (its end stop), the default maximum
tension that fits it, and a bounded amount of work per step (issue 11, items 6 and 7)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from acms_fmu import ACMSModel, ACMSParams, IntegratorSettings, Plant
from acms_fmu.model.integrators import IntegrationError
from acms_fmu.model.params import ParameterError

P = ACMSParams()
HOVER = P.total_mass * P.environment.gravity / (P.rotors.count * math.cos(math.radians(P.rotors.cant_deg)))


def bending(plant: Plant) -> float:
    return math.hypot(*plant.xi[6:8])


def test_the_default_maximum_tension_holds_the_arm_within_its_limit():
    # one tendon at F_max balances the bending stiffness at no more than arm.max_bending
    assert P.tendons.max_tension * P.tendons.offset <= P.arm.bending_stiffness * P.arm.max_bending
    assert P.arm.max_bending == pytest.approx(math.pi)


@pytest.mark.parametrize("thrusts", [[HOVER] * 8, [P.rotors.max_thrust] * 4 + [HOVER] * 4])
def test_in_range_inputs_never_bend_the_arm_past_its_stop_unnoticed(thrusts):
    """Held at the input limits (the issue's case: tension at its maximum, half the rotors
    at T_max), the arm overshoots into its end stop, which holds it within 0.2 rad of
    arm.max_bending (tests/test_bending_stop.py sizes the overshoot) while the vehicle
    hovers. Half the rotors at T_max spin the uncontrolled vehicle up until the arm is flung
    1 rad past the stop (by 1.73 s): that step is refused by name with the state kept; the
    mass matrix never gets to fail."""
    plant = Plant(ACMSModel(P))
    refused = None
    for _ in range(300):  # 3 s
        before = plant.snapshot()
        try:
            plant.step(0.01, thrusts=thrusts, tensions=[P.tendons.max_tension, 0, 0])
        except IntegrationError as exc:
            refused = str(exc)
            np.testing.assert_array_equal(plant.snapshot()[0], before[0])
            break
        assert bending(plant) <= plant.bending_limit
        if thrusts == [HOVER] * 8:
            assert bending(plant) <= P.arm.max_bending + 0.2
    assert (refused is None) == (thrusts == [HOVER] * 8)
    assert refused is None or "1 rad past its end stop at arm.max_bending" in refused


def test_a_start_far_past_the_limit_and_an_invalid_limit_are_refused():
    Plant(ACMSModel(P), np.array([0, 0, 0, 0, 0, 0, 3.0, 1.5]))  # 3.35 rad: into the stop, which pushes back
    with pytest.raises(ValueError, match="1 rad past arm.max_bending"):
        Plant(ACMSModel(P), np.array([0, 0, 0, 0, 0, 0, 4.0, 1.5]))  # 4.27 rad
    for bad in (0.0, -1.0, 7.0, math.nan):
        with pytest.raises(ParameterError, match="arm.max_bending"):
            ACMSParams.from_dict({"arm": {"max_bending": bad}})


@pytest.mark.parametrize(
    "dt, max_step, method", [(1e6, 0.01, "rk4"), (0.01, 1e-9, "rk4"), (0.01, 1e-9, "dopri5"), (0.01, 5e-324, "rk4")]
)
def test_a_step_that_needs_too_many_internal_steps_is_refused_at_once(dt, max_step, method):
    plant = Plant(ACMSModel(P), integrator=IntegratorSettings(method, max_step))
    t0 = time.perf_counter()
    with pytest.raises(IntegrationError, match="max_substeps"):
        plant.step(dt, thrusts=[HOVER] * 8)
    assert time.perf_counter() - t0 < 1.0
    assert plant.time == 0.0 and not np.any(plant.xi)


def test_dopri5_stops_at_the_internal_step_limit():
    # a tight tolerance shrinks dopri5's steps below max_step: the try count is capped too
    plant = Plant(ACMSModel(P), integrator=IntegratorSettings("dopri5", 0.01, rtol=1e-14, atol=1e-16, max_substeps=3))
    with pytest.raises(IntegrationError, match="max_substeps"):
        plant.step(0.01, thrusts=[HOVER + 1.0] * 8, tensions=[5.0, 0, 0])
    assert plant.time == 0.0
