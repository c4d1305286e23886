import math

import numpy as np
import pytest

import reference as ref
from acms_fmu.sim.report import arm_angles
from acms_fmu.control.trajectories import Helix, Hover, Infinity, make_trajectory
from acms_fmu.model.params import ParameterError


@pytest.mark.parametrize("traj", [Hover((1, 2, 3), 0.4, -1.0), Helix(), Infinity(), Infinity(q1=0.0)])
@pytest.mark.parametrize("t", [0.0, 1.3, 7.7, 29.0])
def test_derivatives_match_finite_differences(traj, t):
    xi, xi_dot, xi_ddot = traj(t)
    np.testing.assert_allclose(ref.fd4(lambda h: traj(t + h)[0], 1e-3), xi_dot, atol=1e-9)
    np.testing.assert_allclose(ref.fd4(lambda h: traj(t + h)[1], 1e-3), xi_ddot, atol=1e-9)


def test_paper_references():
    xi, _, _ = Helix()(3.75)  # a quarter turn
    np.testing.assert_allclose(xi[0:3], [-4, 4, 0.75], atol=1e-12)
    np.testing.assert_allclose(xi[3:6], 0)
    q1, q2 = arm_angles(xi[6:8])
    assert q1 == pytest.approx(math.pi / 2) and q2 == pytest.approx(math.pi / 4)
    xi, _, _ = Infinity()(2 * math.pi)
    np.testing.assert_allclose(xi[0:3], [2.5, 0, 2], atol=1e-12)
    q1, q2 = arm_angles(xi[6:8])
    assert q2 == pytest.approx(4 * math.pi**2 / 17)


def test_make_trajectory_refuses_unknowns():
    with pytest.raises(ParameterError, match="trajectory.kind"):
        make_trajectory("spiral")
    with pytest.raises(ParameterError, match="radiuss"):
        make_trajectory("helix", radiuss=3)
