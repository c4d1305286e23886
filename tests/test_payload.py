"""A payload grasped and released at the arm tip at run time (issue #22): its weight and
inertia in the coupled dynamics, the scenario's [[events]], the hover thrust it costs."""

from __future__ import annotations

import numpy as np
import pytest

from acms_fmu.model.factory import make_model
from acms_fmu.model.params import ACMSParams, ParameterError
from acms_fmu.sim.scenario import build_scenario
from acms_fmu.sim.simulate import run_closed_loop

PAYLOAD = 0.05  # kg
HOVER = [0.0, 0.0, 2.0]


@pytest.mark.parametrize("modes", [1, 3])
def test_a_payload_weighs_m_g_at_the_tip_and_adds_its_inertia(modes):
    model = make_model(ACMSParams.from_dict({"arm": {"modes": modes}}))
    n = model.n_coordinates
    xi = np.r_[0.1, 0.2, 2.0, 0.05, -0.03, 0.4, np.full(n - 6, 0.1)]
    g, B = model.gravity_vector(xi), model.mass_matrix(xi)
    tip = model.tip_position(xi)
    model.grasp(PAYLOAD)
    dg, dB = model.gravity_vector(xi) - g, model.mass_matrix(xi) - B
    assert dg[2] == pytest.approx(PAYLOAD * model.gravity, rel=1e-12)  # its weight, m g
    assert model.total_mass == pytest.approx(make_model(model.params).total_mass + PAYLOAD, rel=1e-14)
    assert dB[0, 0] == pytest.approx(PAYLOAD, rel=1e-10) and dB[2, 2] == pytest.approx(PAYLOAD, rel=1e-10)
    # a point mass at the tip: dB = m J_tip^T J_tip, so xi_dot^T dB xi_dot / m = |v_tip|^2 for any rate
    rng = np.random.default_rng(0)
    xi_dot = rng.normal(0.0, 0.2, n)
    h = 1e-6
    v_tip = (model.tip_position(xi + h * xi_dot) - model.tip_position(xi - h * xi_dot)) / (2 * h)
    assert xi_dot @ dB @ xi_dot / PAYLOAD == pytest.approx(v_tip @ v_tip, rel=1e-6)
    assert np.allclose(model.tip_position(xi), tip)  # the payload does not move the tip
    model.grasp(0.0)
    assert np.array_equal(model.gravity_vector(xi), g) and np.array_equal(model.mass_matrix(xi), B)


def test_grasp_refused_by_name():
    model = make_model(ACMSParams())
    for bad in (-0.1, float("nan"), True):
        with pytest.raises(ParameterError, match="grasp"):
            model.grasp(bad)
    with pytest.raises(ParameterError, match="disk_count"):
        make_model(ACMSParams.from_dict({"arm": {"disk_count": 0}})).grasp(0.1)


def hover_thrust(events, python_loop=False):
    data = {
        "name": "payload",
        "duration": 24.0,
        "step": 0.01,
        "trajectory": {"kind": "hover", "position": HOVER},
        "initial": {"position": HOVER},
        "events": events,
    }
    rec, metrics = run_closed_loop(build_scenario(data), progress=False, python_loop=python_loop)
    assert metrics["status"] == "completed"
    tab = rec.table()
    thrust = sum(tab[c] for c in tab if c.startswith("thrust_") and c != "thrust_saturated")
    return tab["t"], thrust


def test_a_dropped_payload_changes_the_hover_thrust_by_m_g():
    """Carried from the start, released at 12 s: the settled thrust falls by m g (the rotors
    are tilted: the thrust sum's vertical share is read off the unladen hover)."""
    t, carried = hover_thrust([{"at": 0.0, "grasp": PAYLOAD}, {"at": 12.0, "grasp": 0.0}])
    _, bare = hover_thrust([])
    weight = make_model(ACMSParams()).total_mass * 9.80665
    vertical = weight / bare[-1]  # N of weight per N of thrust sum at hover
    before = carried[(t > 10.0) & (t < 12.0)].mean()
    after = carried[t > 22.0].mean()
    assert (before - after) * vertical == pytest.approx(PAYLOAD * 9.80665, rel=1e-9)  # measured 5e-15
    assert after == pytest.approx(bare[-1], rel=1e-12)
    _, stepped = hover_thrust([{"at": 0.0, "grasp": PAYLOAD}, {"at": 12.0, "grasp": 0.0}], python_loop=True)
    assert np.array_equal(stepped, carried)  # the Python loop applies the events as the compiled one


def test_events_refused_by_name():
    base = {"name": "e", "duration": 1.0, "step": 0.01}
    for events, message in (
        ([{"at": 2.0, "grasp": 0.1}], r"events\[1\].at"),
        ([{"at": 0.5, "grasp": -1}], r"events\[1\].grasp"),
        ([{"at": 0.5}], r"events\[1\]"),
        ({"at": 0.5}, "events"),
    ):
        with pytest.raises(ParameterError, match=message):
            build_scenario({**base, "events": events})
