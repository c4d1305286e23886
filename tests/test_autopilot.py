"""The paper's helix over MAVLink: our controller as an external autopilot of the bridge's
PX4 simulator API, the plant FMU flying. All on 127.0.0.1, bounded in time."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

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


# the bridge waits this long for each answer before a held step: long enough that a loaded
# machine never makes it step without the autopilot (a held step would make the result
# depend on timing; the autopilot counts them)
PATIENT_LOCKSTEP_S = 30.0


class ServedBridge:
    """A PX4 bridge serving on 127.0.0.1 (any free port) in a thread, for the scenario."""

    def __init__(self, fmus, sc, lockstep_timeout_s=PATIENT_LOCKSTEP_S):
        self.bridge = PX4Bridge(
            fmus / "ACMSPlant.fmu",
            port=0,
            ground=False,
            initial_xi=sc.initial_xi,
            lockstep_timeout_s=lockstep_timeout_s,
        )
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.bridge.serve, args=(self.stop,), daemon=True)
        self.thread.start()
        assert self.bridge.bound.wait(10)

    def close(self):
        self.stop.set()
        self.thread.join(5)
        self.bridge.close()


def fly_over_mavlink(fmus, sc):
    """The scenario flown by the autopilot against a PX4 bridge on 127.0.0.1: (recorder,
    metrics, the bridge's stats)."""
    served = ServedBridge(fmus, sc)
    try:
        rec, flown = MAVLinkAutopilot(sc, port=served.bridge.port).fly()
    finally:
        served.close()
    return rec, flown, served.bridge.stats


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
    # one per step and the start's (with the reset), in lockstep: no step without an answer
    assert stats.actuator_messages == int(round(9 / 0.004)) + 1 and stats.held_steps == 0
    assert m["status"] == "completed" and m["held_steps"] == 0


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


def test_two_runs_are_identical_whatever_the_load(fmus, tmp_path):
    """The bridge free-runs until the first actuator message, so the state an autopilot first
    answered depended on how fast it got there: five 10 s runs on a loaded machine gave
    position errors from 3 to 42 um. Now the autopilot resets the plant and starts at the
    bridge's acknowledgement: a run beside a CPU-burning process equals a quiet one, to the
    bit."""
    sc = load_scenario("helix", ["duration=1"])
    quiet, m_quiet, _ = fly_over_mavlink(fmus, sc)
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        loaded, m_loaded, _ = fly_over_mavlink(fmus, sc)
    finally:
        for b in burners:
            b.kill()
            b.wait(10)
    assert m_quiet["held_steps"] == m_loaded["held_steps"] == 0
    assert quiet.write(tmp_path / "quiet.csv").read_bytes() == loaded.write(tmp_path / "loaded.csv").read_bytes()
    assert m_quiet["position_rms_m"] == m_loaded["position_rms_m"]


def test_a_run_the_bridge_ends_keeps_what_it_flew(fmus):
    """The bridge going away mid-flight (it stops serving) ends the run with its rows and
    the reason, not an exception that loses them."""
    sc = load_scenario("helix", ["duration=30"])
    served = ServedBridge(fmus, sc)
    timer = threading.Timer(1.0, served.stop.set)
    try:
        timer.start()
        rec, m = MAVLinkAutopilot(sc, port=served.bridge.port).fly()
    finally:
        timer.cancel()
        served.close()
    assert m["status"] == "stopped" and "closed" in m["reason"]
    assert 0 < m["time_reached_s"] < 30 and rec.k == int(round(m["time_reached_s"] / 0.004)) + 1
    assert "position_rms_m" in m


@pytest.mark.parametrize(
    "sig, code, reason", [(signal.SIGINT, 130, "SIGINT (Ctrl-C)"), (signal.SIGTERM, 143, "SIGTERM")]
)
def test_an_interrupted_autopilot_writes_its_outputs(fmus, tmp_path, sig, code, reason):
    sc = load_scenario("helix")
    served = ServedBridge(fmus, sc)
    out = tmp_path / "run"
    try:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "acms_fmu.cli",
                "autopilot",
                "helix",
                "--quiet",
                "--port",
                str(served.bridge.port),
                "--out",
                str(out),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        deadline = time.monotonic() + 120
        while served.bridge.stats.actuator_messages < 100 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert served.bridge.stats.actuator_messages >= 100, "the autopilot did not fly"
        proc.send_signal(sig)
        try:
            text = proc.communicate(timeout=60)[0]
        except subprocess.TimeoutExpired:
            proc.kill()
            text = proc.communicate()[0]
    finally:
        served.close()
    assert proc.returncode == code, text
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and metrics["reason"] == reason
    rows = (out / "timeseries.csv").read_text().splitlines()
    assert len(rows) > 50 and metrics["time_reached_s"] > 0.1
