"""The paper's helix over MAVLink: our controller as an external autopilot of the bridge's
PX4 simulator API, the plant FMU flying. All on 127.0.0.1, bounded in time."""
import threading

import numpy as np
import pytest

from acms_fmu.cosim.run import run_cosim
from acms_fmu.cosim.system import scenario_system
from acms_fmu.sim.scenario import load_scenario
from acms_fmu.bridge.autopilot import MAVLinkAutopilot
from acms_fmu.bridge.px4 import PX4Bridge

# the state crosses MAVLink as float32 (DEBUG_VECT): at 8 m that resolves 0.5 um, so errors
# of a few hundredths of a micrometre (the co-simulation's z) are compared above this floor
TRANSPORT_FLOOR_M = 1e-6
TRANSPORT_FLOOR_RAD = 1e-6


def fly_over_mavlink(fmus, sc):
    """The scenario flown by the autopilot against a PX4 bridge on 127.0.0.1: (recorder,
    metrics, the bridge's stats)."""
    b = PX4Bridge(fmus / "ACMSPlant.fmu", port=0, ground=False, initial_xi=sc.initial_xi)
    stop = threading.Event()
    th = threading.Thread(target=b.serve, args=(stop,), daemon=True)
    th.start()
    assert b.bound.wait(10)
    try:
        rec, flown = MAVLinkAutopilot(sc, port=b.port).fly()
    finally:
        stop.set()
        th.join(5)
        b.close()
    return rec, flown, b.stats


@pytest.fixture(scope="module")
def flights(fmus):
    sc = load_scenario("helix", ["duration=9"])
    _, flown, stats = fly_over_mavlink(fmus, sc)
    _, cosim = run_cosim(scenario_system(sc, fmus), sc.step, sc.transient)
    return flown, cosim, stats


def test_helix_over_mavlink_meets_the_bounds(flights):
    m, _, stats = flights
    assert max(m["position_rms_m"]) <= 0.05 and max(m["position_max_m"]) <= 0.1
    assert max(m["attitude_rms_rad"]) <= 0.01 and max(m["arm_rms_rad"]) <= 0.05
    assert m["tendons_active"] == [True, True, False]
    assert stats.actuator_messages == int(round(9 / 0.004))  # one per step, lockstep


def test_tracking_within_twice_the_fmu_cosimulation(flights):
    m, c, _ = flights
    for i in range(3):
        assert m["position_rms_m"][i] <= 2 * c["position_rms_m"][i] + TRANSPORT_FLOOR_M
    for i in range(2):
        assert m["arm_rms_rad"][i] <= 2 * c["arm_rms_rad"][i] + TRANSPORT_FLOOR_RAD
    assert max(m["attitude_rms_rad"]) <= 2 * max(c["attitude_rms_rad"]) + TRANSPORT_FLOOR_RAD


def test_the_autopilot_flies_the_scenarios_controller_class(fmus):
    """controller.class reaches the autopilot as it reaches acms simulate: the counting
    controller's delta shows one update per lockstep step, each of the bridge's step."""
    sc = load_scenario("helix", ["duration=0.4", "controller.class=plugin_controllers:CountingController"])
    tab = fly_over_mavlink(fmus, sc)[0].table()
    steps = np.arange(1, len(tab["t"]) + 1)
    assert len(steps) == int(round(0.4 / 0.004)) + 1
    np.testing.assert_array_equal(tab["delta_x"], steps)  # updates so far
    np.testing.assert_allclose(tab["delta_y"], 0.004 * steps, rtol=1e-12)  # the time they covered
