"""A run that diverges says why in terms a controls researcher can act on (issue #24): a mass
matrix that is no longer positive definite is named by the model's limit the state reached."""

import math

import numpy as np
import pytest

import acms_fmu
from acms_fmu import ACMSModel, Plant
from acms_fmu.model.integrators import IntegrationError
from acms_fmu.model.stops import indefinite_mass_matrix

PI = math.pi


def test_a_plant_step_at_gimbal_lock_names_it():
    plant = Plant(ACMSModel(), np.array([0, 0, 1, 0, PI / 2, 0, 0.1, 0]))
    with pytest.raises(IntegrationError, match="gimbal lock") as refused:
        plant.step(0.01, np.zeros(8))
    assert "pitch 1.571 rad" in str(refused.value) and "t = 0.000000 s" in str(refused.value)


def test_a_flight_that_starts_on_its_side_ends_diverged_with_the_reason():
    """The compiled loop's failure is worded from the last recorded state."""
    flight = acms_fmu.run("helix", duration=0.1, initial__attitude=[0.0, PI / 2, 0.0], progress=False)
    assert flight.metrics["status"] == "diverged"
    assert "gimbal lock" in flight.metrics["reason"] and "positive definite" in flight.metrics["reason"]


def test_each_cause_is_named():
    assert "gimbal lock" in indefinite_mass_matrix(1.0, -PI / 2 + 0.1, 0.2, PI)
    past_stop = indefinite_mass_matrix(1.0, 0.1, PI + 0.5, PI)
    assert "past its end stop (arm.max_bending = 3.142 rad)" in past_stop
    other = indefinite_mass_matrix(1.0, 0.1, 0.2, PI)
    assert "integrator.max_step" in other and "gimbal" not in other and "end stop" not in other
