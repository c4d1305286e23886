"""wall-push through the FMUs (issue 22): the plant FMU with the scenario's wall, the FMU of the
built-in ContactForceController (acms build-controller-fmu), the reference FMU's waypoints,
the measured contact force connected plant -> controller; equal to the in-process run."""

from __future__ import annotations

import numpy as np
import pytest

from acms_fmu.control.force import SPEC
from acms_fmu.cosim.run import run_cosim
from acms_fmu.cosim.system import scenario_system
from acms_fmu.packaging.plugin_build import build_controller_fmu
from acms_fmu.sim.scenario import load_scenario
from acms_fmu.sim.simulate import run_closed_loop

#: up to 11 s: the setpoint reaches 1 N at 8 s, the force metrics' window is 9-11 s
SHORT = ["duration=11"]


@pytest.fixture(scope="module")
def runs(fmus, tmp_path_factory):
    scenario = load_scenario("wall-push", SHORT)
    controller = build_controller_fmu(
        SPEC, tmp_path_factory.mktemp("force") / "force.fmu", options=scenario.controller_options
    )
    system = scenario_system(scenario, fmus, controller)
    fmu_rec, fmu_metrics = run_cosim(system, scenario.step, scenario.transient, progress=False, scenario=scenario)
    rec, metrics = run_closed_loop(scenario, progress=False)
    return system, (fmu_rec.table(), fmu_metrics), (rec.table(), metrics)


def test_the_measured_contact_force_is_connected(runs):
    system = runs[0]
    assert [c for c in system.connections if c[1].startswith("contact.")] == [
        ("plant", f"contact.force[{i}]", "controller", f"contact.force[{i}]") for i in (1, 2, 3)
    ]
    assert system.parameters["plant"]["contact.surface1.kind"] == 1  # the wall, a plane
    assert system.parameters["plant"]["contact.surface1.center[1]"] == 0.45
    assert system.parameters["plant"]["contact.surface2.kind"] == 0  # unused slot


def test_wall_push_through_the_fmus_equals_the_in_process_run(runs):
    """The same controller code and plant kernels in the same order (Gauss-Seidel is the
    in-process loop's ordering): round-off apart (measured 6e-13 N, 1.3e-14 rad); the force
    within 0.1 N RMS of 1 N after the transient in both (measured 9.5e-4 N)."""
    _, (fmu_tab, fmu_metrics), (tab, metrics) = runs
    assert fmu_metrics["status"] == metrics["status"] == "completed"
    assert len(fmu_tab["t"]) == len(tab["t"]) == 1101
    for name in (
        "x",
        "y",
        "z",
        "roll",
        "pitch",
        "yaw",
        "ux",
        "uy",
        "x_dot",
        "ux_dot",
        "thrust_1",
        "thrust_8",
        "tension_1",
        "tension_2",
        "contact_fx",
        "contact_fy",
        "contact_fz",
        "contact_penetration",
    ):
        assert np.max(np.abs(fmu_tab[name] - tab[name])) < 1e-9, name
    for m in (fmu_metrics, metrics):
        assert m["force_rms_error_n"] < 0.1 and m["contact_lost_s"] == 0.0
    assert fmu_metrics["force_rms_error_n"] == pytest.approx(metrics["force_rms_error_n"], abs=1e-9)


def test_pick_and_place_through_the_fmus_grasps_as_in_process(fmus):
    """The scenario's grasps reach the plant FMU as its payload input (from the step of each on):
    the run equals the in-process one (measured 1.3e-11 N, 8e-14 m; the 50 g ignored would move
    the contact force by about 0.5 N)."""
    scenario = load_scenario("pick-and-place", ["duration=19"])  # the grasp at 5 s and the release at 18 s
    rec, metrics = run_cosim(
        scenario_system(scenario, fmus), scenario.step, scenario.transient, progress=False, scenario=scenario
    )
    fmu_tab = rec.table()
    tab = run_closed_loop(scenario, progress=False)[0].table()
    assert metrics["status"] == "completed"
    for name in ("x", "z", "ux", "uy", "thrust_1", "tension_1", "contact_fz"):
        assert np.max(np.abs(fmu_tab[name] - tab[name])) < 1e-9, name
