"""Scenarios over a modal plant (issue #14): the plant's arm in curvature modes, the
controller's model one section (it measures the pose and mode 0).

One process compiles the modal loop once (about 40 s on a cold numba cache); the runs are
short. Measured here, the 3-mode helix (disks) at the paper's 0.01 s control step, the plant
integrated by genalpha (its default): with the modal plant's controller gains (the scenario's
default for it, ``asmc.MODAL_PLANT_GAINS``) it tracks to 6.6e-6 m and (mode 0) 3e-4 rad RMS
over t >= 5 s of 30 s, no tension clipped. With the one-section plant's gains it holds the
position but not the arm: 0.5-0.8 rad RMS, the tensions clipped most of the time, at 0.01 s
and even at 2 ms. (That controller appeared to track at 2 ms, 7e-4 rad, only while the plant
was integrated by ros2 or rk4 at the 2 ms step, whose damping of the fast modes hid it: rk4 at
0.2 ms sub-steps misses by 1.8 rad too; issue #23.) The compiled and the Python loop agree to
1e-7.
"""

import subprocess
import sys

import numpy as np
import pytest

from acms_fmu.control.controller_template import MyController
from acms_fmu.model.params import ParameterError
from acms_fmu.sim.report import STATE, columns
from acms_fmu.sim.scenario import load_scenario
from acms_fmu.sim.simulate import run_closed_loop

MODAL = ["plant.arm.modes=3", 'plant.arm.routing="disks"']
#: the 3-mode helix at the paper's 0.01 s step, the modal plant's gains
FLIGHT = ["duration=6"] + MODAL  # the metrics over t >= 5 s (the transient)
#: the one-section plant's controller gains (``asmc.ControllerGains``' defaults)
ONE_SECTION_GAINS = ["controller.arm_stiffness_at_reference=false", "controller.bandwidth=[4, 4, 4, 12, 12, 12, 6, 6]"]


@pytest.fixture(scope="module")
def modal_runs():
    """The same short modal helix in the compiled and in the Python loop."""
    scenario = load_scenario("helix", FLIGHT)
    compiled = run_closed_loop(scenario, progress=False)
    python = run_closed_loop(scenario, progress=False, python_loop=True)
    return scenario, compiled, python


def test_modal_scenario_settings():
    scenario = load_scenario("helix", MODAL)
    assert scenario.integrator.method == "genalpha"  # the default for a modal plant
    assert scenario.initial_xi.shape == (12,)
    assert np.array_equal(scenario.initial_xi[8:], np.zeros(4))  # the higher modes start straight
    nominal = scenario.nominal_params()
    assert (nominal.arm.modes, nominal.arm.routing) == (1, "continuous")  # the controller's model
    assert (scenario.plant.arm.modes, scenario.plant.arm.routing) == (3, "disks")
    assert load_scenario("helix").integrator.method == "rk4"  # the paper's plant: unchanged
    rk4 = load_scenario("helix", MODAL + ['integrator.method="rk4"'])
    assert rk4.integrator.method == "rk4"  # asked for: kept (the plant caps its sub-steps)


@pytest.mark.parametrize("modes", [0, 5, 2.5, "three"])
def test_modes_out_of_range_refused_by_name(modes):
    value = f'"{modes}"' if isinstance(modes, str) else modes
    with pytest.raises(ParameterError, match=r"plant\.arm\.modes"):
        load_scenario("helix", [f"plant.arm.modes={value}"])


def test_ros2_refused_for_a_one_section_plant_and_dopri5_for_a_modal_one():
    with pytest.raises(ParameterError, match=r"integrator\.method = 'ros2' is for the modal arm"):
        load_scenario("helix", ['integrator.method="ros2"'])
    with pytest.raises(ParameterError, match=r"integrator\.method = 'dopri5' is not available for the modal arm"):
        load_scenario("helix", MODAL + ['integrator.method="dopri5"'])


def test_modal_helix_tracks_at_the_paper_step():
    """Issue #23's targets, the whole helix: arm RMS <= 0.01 rad after the transient, the
    tensions clipped <= 5 % of the time, position RMS <= 0.1 mm."""
    scenario = load_scenario("helix", MODAL)
    assert scenario.gains.arm_stiffness_at_reference and scenario.gains.bandwidth[6:] == (3.0, 3.0)
    _, metrics = run_closed_loop(scenario, progress=False)
    assert metrics["status"] == "completed"
    assert max(metrics["arm_rms_rad"]) <= 0.01  # measured 3e-4
    assert metrics["tension_clip_time_s"] <= 0.05 * scenario.duration  # measured 0
    assert max(metrics["position_rms_m"]) <= 1e-4  # measured 6.6e-6
    assert not load_scenario("helix").gains.arm_stiffness_at_reference  # the paper's controller: unchanged


@pytest.mark.parametrize("step", [0.01, 0.002])
def test_one_section_gains_hold_the_vehicle_but_not_the_modal_arm(step):
    """The finding of issue #23 (module docstring): the vehicle is held, the arm is not."""
    scenario = load_scenario("helix", ["duration=6", f"step={step}"] + MODAL + ONE_SECTION_GAINS)
    rec, metrics = run_closed_loop(scenario, progress=False)
    assert metrics["status"] == "completed"
    # m: measured 5e-6 (0.01 s) and 2.3e-4 (2 ms: the arm swinging at 0.8 rad RMS shakes the
    # vehicle; 5e-6 before genalpha halved its sub-steps on a diverging Newton iteration)
    assert max(metrics["position_rms_m"]) < 1e-3
    assert max(metrics["arm_rms_rad"]) > 0.1  # mode 0 against the reference (measured 0.5-0.8)
    assert metrics["tension_clip_time_s"] > 0.5  # of 6 s (measured 5.9)
    tab = rec.table()
    higher = np.abs(np.column_stack([tab[n] for n in ("ux1", "uy1", "ux2", "uy2")]))
    assert higher.max() > 0.1  # the plant's higher modes did move (the arm is not one section)


def test_compiled_loop_matches_python_loop_for_a_modal_plant(modal_runs):
    _, (rc, mc), (rp, mp) = modal_runs
    assert rc.raw_names == rp.raw_names and rc.raw.shape == rp.raw.shape
    assert mc["status"] == mp["status"] == "completed"
    assert np.max(np.abs(rc.raw - rp.raw)) < 1e-7


def test_modal_csv_columns_and_true_tip(modal_runs, tmp_path):
    scenario, (rec, _), _ = modal_runs
    higher = ["ux1", "uy1", "ux2", "uy2", "ux1_dot", "uy1_dot", "ux2_dot", "uy2_dot"]
    assert rec.names == columns(8) + higher  # today's columns first, unchanged
    assert "ux1" not in columns(8)
    header = rec.write(tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[-8:] == higher
    # the tip column is the modal chain's tip (compiled), checked against the model's own
    # backbone (arm_modes, in Python) for the full modal state
    from acms_fmu.model.dynamics import ACMSModel
    from acms_fmu.model.factory import make_model

    model = make_model(scenario.plant)
    tab = rec.table()
    for k in (0, len(tab["t"]) // 2, len(tab["t"]) - 1):
        xi = np.array([tab[n][k] for n in STATE] + [tab[n][k] for n in higher[:4]])
        tip = np.array([tab[f"tip_{a}"][k] for a in "xyz"])
        assert np.max(np.abs(tip - model.tip_position(xi))) < 1e-9
        one_section = ACMSModel(scenario.nominal_params()).tip_position(xi[:8])
        if k:  # once the arm has a shape, the one-section tip of mode 0 is not the tip
            assert np.max(np.abs(tip - one_section)) > 1e-4


class ShapeRecordingController(MyController):
    """The template controller, noting the length of every state it is given and the
    arm.modes of its nominal model (class attributes: the run builds the instance)."""

    seen: set = set()
    nominal_modes: list = []

    def __init__(self, nominal, tendon_rule: str = "force-sector"):
        super().__init__(nominal, tendon_rule)
        ShapeRecordingController.nominal_modes.append(nominal.arm.modes)

    def update(self, xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt):
        ShapeRecordingController.seen.add((len(xi), len(xi_dot)))
        return super().update(xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt)


def test_controller_gets_the_pose_and_mode_0():
    scenario = load_scenario(
        "helix", ["duration=0.1", "controller.class=test_modes_sim:ShapeRecordingController"] + MODAL
    )
    _, metrics = run_closed_loop(scenario, progress=False)
    assert metrics["status"] == "completed"
    assert ShapeRecordingController.seen == {(8, 8)}
    assert ShapeRecordingController.nominal_modes == [1]


ONE_SECTION_RUN = """
import sys
from acms_fmu.sim.scenario import load_scenario
from acms_fmu.sim.simulate import run_closed_loop
for python_loop in (False, True):
    _, metrics = run_closed_loop(load_scenario("helix", ["duration=0.2"]), progress=False, python_loop=python_loop)
    assert metrics["status"] == "completed", metrics
modal = sorted(m for m in sys.modules if m.startswith("acms_fmu") and ("modal" in m or "arm_modes" in m))
print(modal)
"""


def test_one_section_run_imports_nothing_modal():
    out = subprocess.run([sys.executable, "-c", ONE_SECTION_RUN], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"


def test_reproduce_refuses_a_one_mode_plant_option():
    from acms_fmu.cli import main

    assert main(["reproduce", "--plant-modes", "1", "--out", "unused"]) != 0


def test_reproduce_summary_puts_the_modal_rows_beside_the_one_section_ones(modal_runs):
    from acms_fmu.studies.reproduce import modal_plant_settings, summary_table

    _, (_, modal), _ = modal_runs
    _, one = run_closed_loop(load_scenario("helix", ["duration=6"]), progress=False)
    table = summary_table({"helix-nominal": one, "helix-nominal-3modes": modal}, plant_modes=3)
    rows = [line.split(" | ")[0] for line in table.splitlines() if line.startswith("| helix")]
    assert rows == ["| helix-nominal", "| helix-nominal-3modes"]
    assert f"helix-nominal-3modes {modal['tension_clip_time_s']:.1f}" in table  # its tension-clip time, in the note
    assert "NAME-3modes" not in summary_table({"helix-nominal": one})  # the default table: no note
    assert load_scenario("helix", modal_plant_settings(3)).plant.arm.modes == 3


def test_modal_scenario_round_trips_and_a_campaign_keeps_its_series(modal_runs, tmp_path):
    import tomllib

    from acms_fmu.studies.campaign import Run, _write_series
    from acms_fmu.sim.scenario import build_scenario

    scenario, (rec, _), _ = modal_runs
    again = build_scenario(tomllib.loads(scenario.to_toml()))
    assert again.plant == scenario.plant and again.integrator == scenario.integrator
    assert np.array_equal(again.initial_xi, scenario.initial_xi)
    # a campaign's kept time series (runs/RUN_ID/timeseries.csv) of a modal run: its columns
    d = _write_series(tmp_path, Run(0, {}, scenario.resolved(), "modal", scenario), {}, rec.raw)
    header = (d / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header == rec.names


def test_the_bending_guard_refuses_the_same_modal_step_in_both_loops():
    """The compiled modal loop checks Plant.bending_limit (1 rad past arm.max_bending) as
    Plant.bending measures it (the backbone's total turning), and words the refusal as the
    Plant's IntegrationError. With the end stop off (stiffness 0) the helix, which bends the
    arm's mode 0 to 1.8 rad by 1.5 s, passes 0.2 + 1 rad."""
    scenario = load_scenario("helix", ["duration=2", "plant.arm.max_bending=0.2", "plant.arm.stop_stiffness=0"] + MODAL)
    rc, mc = run_closed_loop(scenario, progress=False)
    rp, mp = run_closed_loop(scenario, progress=False, python_loop=True)
    assert mc["status"] == mp["status"] == "diverged"
    assert mc["reason"] == mp["reason"] and "arm.max_bending = 0.2" in mc["reason"]
    assert rc.k == rp.k < scenario.steps + 1
