"""Force control of the tip in contact (issue 22): the hybrid force/position controller holds a
normal force on a wall (wall-push, shortened), the waypoints reference, the measurement interface."""

from __future__ import annotations

import math

import numpy as np
import pytest

from acms_fmu.control.force import SPEC, ContactForceController, force_task
from acms_fmu.control.interfaces import CheckedController, measurements
from acms_fmu.control.trajectories import make_trajectory
from acms_fmu.control.watchdog import Watchdog
from acms_fmu.model.params import ACMSParams, ParameterError
from acms_fmu.sim.scenario import load_scenario
from acms_fmu.sim.simulate import run_closed_loop

#: wall-push up to 11 s: the setpoint reaches 1 N at 8 s, the metrics' window is 9-11 s
SHORT = ["duration=11"]


@pytest.fixture(scope="module")
def wall_push():
    scenario = load_scenario("wall-push", SHORT)
    rec, metrics = run_closed_loop(scenario, progress=False)
    return scenario, rec.table(), metrics


def test_wall_push_holds_one_newton_within_a_tenth_rms(wall_push):
    """The issue's bound: +-0.1 N RMS after the transient (measured 1.2e-3 N RMS, 1.0e-2 N at most,
    over the full 25 s scenario: 1.1e-3 / 1.0e-2)."""
    scenario, tab, m = wall_push
    assert m["status"] == "completed"
    assert m["force_rms_error_n"] < 0.1
    assert m["force_max_error_n"] < 0.1
    assert m["contact_lost_s"] == 0.0
    t = tab["t"]
    lam = -tab["contact_fx"]  # n = -x
    hold = t >= 9.0
    assert np.all(lam[hold] > 0.9)
    # the vehicle hovers while it pushes: within a millimetre of its reference (measured 0.14 mm)
    assert np.max(np.abs(tab["e_x"][hold])) < 1e-3 and np.max(np.abs(tab["e_z"][hold])) < 1e-3
    # and the tip is on the wall's face (x = 0.45 m) to within its Hertz penetration (0.3 mm at 1 N)
    assert np.all(np.abs(tab["tip_x"][hold] - 0.45) < 1e-3)


def test_the_controller_measures_the_contact_force_and_only_that():
    """The measurement interface: measures names the keywords update() gets; unknown ones are refused."""
    assert measurements(ContactForceController) == ("contact_force",)

    class Bad:
        measures = ("wind_speed",)

        def update(self, *args):
            raise AssertionError

    with pytest.raises(ParameterError, match="wind_speed"):
        measurements(Bad)
    ctrl = CheckedController(
        ContactForceController(ACMSParams(), setpoint=[[0.0, 1.0]]), 8, "controller.class", Watchdog()
    )
    z = np.zeros(8)
    xi = np.r_[0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 1.5, 0.0]
    ctrl.update(xi, z, xi, z, z, 0.01, contact_force=np.zeros(3), other=1.0)  # others are not passed on
    assert not ctrl.controller.in_contact
    ctrl.update(xi, z, xi, z, z, 0.01, contact_force=np.array([-1.0, 0.0, 0.0]))
    assert ctrl.controller.in_contact and ctrl.controller.last == (1.0, 1.0, 1.0)
    # the push acts through the exact tip Jacobian: J_tip^T (-1 N n) = J_tip^T (1 N, 0, 0) on the
    # arm, dx_tip/dux at q1 = 1.5 (a central difference of the tip's position here)
    free, pushing = (ContactForceController(ACMSParams(), setpoint=[[0.0, 1.0]]) for _ in range(2))
    u_free = free.update(xi, z, xi, z, z, 0.0, contact_force=np.zeros(3)).u_command
    u_push = pushing.update(xi, z, xi, z, z, 0.0, contact_force=np.array([-1.0, 0.0, 0.0])).u_command
    h = 1e-6
    dx = (
        pushing.asmc.model.tip_position(xi + h * np.eye(8)[6])[0]
        - pushing.asmc.model.tip_position(xi - h * np.eye(8)[6])[0]
    ) / (2 * h)
    assert u_push[6] - u_free[6] == pytest.approx(dx, rel=1e-8)
    assert u_push[0] - u_free[0] == pytest.approx(1.0, rel=1e-12)  # the wall's reaction on the vehicle, fed forward


def test_force_controller_options_are_refused_by_name():
    for options, name in (
        ({"normal": [0.0, 0.0, 0.0]}, "normal"),
        ({"setpoint": [[1.0, 1.0], [0.5, 1.0]]}, "setpoint"),
        ({"setpoint": [[0.0, -1.0]]}, "setpoint"),
        ({"touch_force": 0.0}, "touch_force"),
        ({"gains": {"bandwidth": [1.0]}}, "bandwidth"),
        ({"gains": {"nope": 1}}, "gains"),
    ):
        with pytest.raises(ParameterError, match=name):
            ContactForceController(ACMSParams(), **options)
    task = force_task({"normal": [-2.0, 0.0, 0.0], "setpoint": [[0.0, 0.0], [1.0, 2.0]]})
    assert task.normal.tolist() == [-1.0, 0.0, 0.0] and task.forces.tolist() == [0.0, 2.0] and task.touch_force == 0.1
    assert load_scenario("wall-push").controller_class == SPEC


def test_waypoints_blend_rest_to_rest_with_consistent_derivatives():
    traj = make_trajectory(
        "waypoints",
        count=3,
        times=(1.0, 3.0, 4.0),
        x=(0.0, 1.0, 1.0),
        z=(2.0, 2.0, 1.0),
        q1=(0.5, 1.0, 1.0),
        q2=(0.0, 0.5, 0.5),
    )
    for t, x, z in ((0.0, 0.0, 2.0), (1.0, 0.0, 2.0), (2.0, 0.5, 2.0), (3.0, 1.0, 2.0), (9.0, 1.0, 1.0)):
        xi_d, xi_d_dot, xi_d_ddot = traj(t)
        assert (xi_d[0], xi_d[2]) == pytest.approx((x, z), abs=1e-15)
    for t in (1.0, 3.0, 4.0):  # rest at the waypoints
        assert np.abs(traj(t)[1]).max() < 1e-15 and np.abs(traj(t)[2]).max() < 1e-12
    h = 1e-6  # central differences: error h^2 x the third derivative (< 1e-9 here)
    for t in (1.3, 2.5, 3.7):
        assert np.abs((traj(t + h)[0] - traj(t - h)[0]) / (2 * h) - traj(t)[1]).max() < 1e-8
        assert np.abs((traj(t + h)[1] - traj(t - h)[1]) / (2 * h) - traj(t)[2]).max() < 1e-7
    q1 = math.hypot(*traj(2.0)[0][6:8])
    assert q1 == pytest.approx(0.75, abs=1e-15)  # (q1, q2) blended, then in the (ux, uy) chart
    for kwargs, name in (
        ({"count": 13}, "count"),
        ({"count": 2, "times": (1.0, 1.0)}, "times"),
        ({"x": tuple(range(13))}, "x"),
    ):
        with pytest.raises(ParameterError, match=name):
            make_trajectory("waypoints", **kwargs)


def test_pick_and_place_carries_the_payload_one_metre():
    """pick-and-place (the built-in ASMC, compiled loop): the tip rests on the bench at the pick
    and at the place, carries the 50 g between them, and the bench never pushes more than 2 N
    (measured 1.11 N, just after the grasp: the bench carries the payload until the lift)."""
    scenario = load_scenario("pick-and-place")
    assert [(k * scenario.step, m) for k, m in scenario.events] == [(5.0, 0.05), (18.0, 0.0)]
    rec, m = run_closed_loop(scenario, progress=False)
    tab = rec.table()
    assert m["status"] == "completed"
    t = tab["t"]
    force = np.linalg.norm(np.column_stack([tab["contact_fx"], tab["contact_fy"], tab["contact_fz"]]), axis=1)
    for at, x in ((5.0, 0.0), (18.0, 1.0)):  # grasp and release with the tip on the bench top (z = 0.8 m)
        i = np.searchsorted(t, at - 1e-9)
        assert force[i] > 0.0 and tab["tip_z"][i] == pytest.approx(0.8, abs=1e-3)
        assert tab["tip_x"][i] == pytest.approx(x, abs=5e-3)
    carrying = (t > 8.0) & (t < 13.0)  # up and across: no contact, the arm swinging 5.3 mm at most
    assert np.all(force[carrying] == 0.0)
    assert np.max(np.abs(tab["tip_x"][carrying] - tab["x"][carrying])) < 1e-2
    assert 0.5 < np.max(force) < 2.0


def test_the_wall_push_campaign_spec_expands_to_200_runs():
    """examples/campaign_wall_push.toml (docs/results.md's table): 8 distances x 5 stiffnesses x 5 setpoints."""
    from pathlib import Path

    from acms_fmu.studies.campaign import expand, load_spec

    runs = expand(load_spec(Path(__file__).resolve().parents[1] / "examples" / "campaign_wall_push.toml"))
    assert len(runs) == 200
    holds = {r.scenario.make_trajectory().x[2] for r in runs}
    assert len(holds) == 8 and len({r.scenario.plant.contact.modulus for r in runs}) == 5
    assert sorted({float(r.scenario.force_task().forces.max()) for r in runs}) == [0.25, 0.5, 1.0, 1.5, 2.0]
