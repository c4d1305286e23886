"""The compiled closed loop (acms_fmu.sim.closed_loop) against the Python loop it replaces
for the built-in controller: same rows, to round-off.

Measured on the scenarios below: state histories agree to 1.6e-13 (m, rad, m/s, rad/s)
and every recorded column (thrusts and tensions in N included) to 1.7e-12; the bounds
asserted leave a thousandfold margin for other CPUs and libm versions.
"""

import numpy as np
import pytest

from acms_fmu.sim.closed_loop import CHUNK_STEPS
from acms_fmu.sim.report import STATE
from acms_fmu.sim.scenario import load_scenario
from acms_fmu.sim.simulate import run_closed_loop, state_history

STATE_TOL = 1e-10
ROW_TOL = 1e-9

CASES = [
    ("helix", ["duration=8", "uncertainty.uav_mass_scale=1.3", "uncertainty.arm_mass_scale=0.6"]),
    ("infinity", ["duration=4", 'integrator.method="dopri5"', "uncertainty.uav_inertia_scale=1.4"]),
    ("helix", ["duration=2", "plant.environment.ground=true", "controller.adaptation=false"]),  # diverges
    # the world of issue 21: rotor lag, drag, a gust and turbulence held over each step in both loops
    (
        "helix",
        [
            "duration=3",
            "plant.rotors.time_constant=0.02",
            "plant.uav.frontal_area=[0.04, 0.04, 0.12]",
            "plant.arm.drag_coefficient=1.2",
            "plant.rotors.drag_coefficient=1.2e-4",
            "wind.mean=[3, 0, 0]",
            "wind.gust.amplitude=[0, 2, 0]",
            "wind.gust.start=1",
            "wind.turbulence.intensity=1.5",
        ],
    ),
]


@pytest.mark.parametrize("name,sets", CASES)
def test_compiled_loop_matches_python_loop(name, sets):
    scenario = load_scenario(name, sets)
    rc, mc = run_closed_loop(scenario, progress=False)
    rp, mp = run_closed_loop(scenario, progress=False, python_loop=True)
    assert rc.raw.shape == rp.raw.shape
    assert (mc["status"], mc["time_reached_s"], mc.get("reason")) == (
        mp["status"],
        mp["time_reached_s"],
        mp.get("reason"),
    )
    assert np.max(np.abs(state_history(rc) - state_history(rp))) < STATE_TOL
    assert np.max(np.abs(rc.raw - rp.raw)) < ROW_TOL
    assert np.array_equal(rc.raw[:, -2:], rp.raw[:, -2:])  # saturation and clipping flags exactly


def test_diverging_gain_diverges_in_both_loops_at_the_same_step():
    # the end stop off, so that the flailing arm passes the bending guard (1 rad past 2 rad)
    scenario = load_scenario(
        "helix",
        [
            "duration=1.0",
            "controller.bandwidth=[4,4,4,1000,1000,1000,6,6]",
            "plant.arm.stop_stiffness=0",
            "plant.arm.max_bending=2",
        ],
    )
    rc, mc = run_closed_loop(scenario, progress=False)
    rp, mp = run_closed_loop(scenario, progress=False, python_loop=True)
    assert mc["status"] == mp["status"] == "diverged"
    assert mc["reason"] == mp["reason"] and "max_bending" in mc["reason"]
    assert rc.k == rp.k < scenario.steps + 1


def test_chunks_do_not_change_the_result(monkeypatch):
    """A run longer than a chunk steps in several calls carrying the state: bit for bit the
    same rows as in one call."""
    scenario = load_scenario("helix", ["duration=3"])
    one, _ = run_closed_loop(scenario, progress=False)
    assert scenario.steps + 1 <= CHUNK_STEPS
    monkeypatch.setattr("acms_fmu.sim.closed_loop.CHUNK_STEPS", 37)
    many, _ = run_closed_loop(scenario, progress=False)
    assert np.array_equal(one.raw, many.raw)


HOVER = """\
name = "hover"
duration = 2.0
[trajectory]
kind = "hover"
position = [1.0, -2.0, 3.0]
q1 = 0.7
q2 = -1.1
"""


@pytest.mark.parametrize(
    "name,sets",
    [
        ("hover", []),
        ("helix", ["trajectory.radius=2.5", "trajectory.climb_rate=-0.3"]),
        ("infinity", ["trajectory.arm_period=9.0", "trajectory.rate=0.4"]),
    ],
)
def test_compiled_references_are_the_trajectories(tmp_path, name, sets):
    """The references the compiled loop records are the trajectory's (its parameters reach
    the compiled formulas in the right order), and the hover flown in both loops."""
    if name == "hover":
        (tmp_path / "hover.toml").write_text(HOVER)
        name = str(tmp_path / "hover.toml")
    scenario = load_scenario(name, sets + ["duration=2.0"])
    traj = scenario.make_trajectory()
    rec, _ = run_closed_loop(scenario, progress=False)
    tab = rec.table()
    for k in range(0, len(tab["t"]), 7):
        xi_d = traj(float(tab["t"][k]))[0]
        assert np.array_equal([tab[f"{n}_ref"][k] for n in STATE], xi_d), k
    if traj.code == 0:
        rc, _ = run_closed_loop(scenario, progress=False)
        rp, _ = run_closed_loop(scenario, progress=False, python_loop=True)
        assert np.max(np.abs(rc.raw - rp.raw)) < ROW_TOL
