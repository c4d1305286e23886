"""The plant FMU with the arm in curvature modes (issue #14): arm.modes and arm.routing are
ordinary parameters; the modal FMU steps as the in-process modal Plant, refuses a bad mode
count by name, round-trips its state; every plant FMU outputs the backbone's shape; the
closed loop flies a 3-mode plant through the FMUs."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from acms_fmu import ACMSModel, IntegratorSettings, Plant, make_model
from acms_fmu.fmu.variables import BACKBONE_FRACTIONS, fmu_variables
from acms_fmu.model.params import ACMSParams
from acms_fmu.sim.simulate import state_history
from test_fmu import FMI2_ERROR, Slave

ROOT = Path(__file__).resolve().parents[1]
MODAL = {"arm.modes": 3, "arm.routing": 1}  # 3 modes, tendons through the disks
HOVER = ACMSParams().total_mass * 9.80665 / (8 * math.cos(math.radians(25)))


def modal_plant(integrator="genalpha"):
    params = ACMSParams().replace(**{"arm.modes": 3, "arm.routing": "disks"})
    return Plant(make_model(params), integrator=IntegratorSettings(integrator))


def test_the_modal_fmu_steps_as_the_in_process_modal_plant(fmus):
    """genalpha by default ("auto"); hover thrust holds the altitude, a tendon bends the arm,
    the higher modes move, and every step equals the in-process Plant's."""
    s = Slave(fmus / "ACMSPlant.fmu", "m", dict(MODAL))
    assert s.init_status == 0, s.messages
    ref = modal_plant("genalpha")
    thrusts, tensions = [HOVER] * 8, [2.0, 0.0, 0.0]
    s.set(thrust=thrusts, tension=tensions)
    for _ in range(100):
        assert s.step() == 0
        ref.step(0.01, thrusts=thrusts, tensions=tensions)
        xi = ref.xi
        np.testing.assert_allclose(s.get("xi", 8), xi[:8], rtol=0, atol=1e-12)
        np.testing.assert_allclose(s.get("arm.modes_u", 6), np.r_[xi[8:], 0.0, 0.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.get("xi_dot", 8), ref.xi_dot[:8], rtol=0, atol=1e-12)
    model = ref.model
    assert abs(s.get("position", 3)[2]) < 2e-3  # hover: the arm's swing moves the UAV little
    assert s.get("arm.q1")[0] > 0.1  # tendon 1 bends the arm
    assert np.abs(s.get("arm.modes_u", 4)).max() > 1e-4  # and the higher modes take part
    np.testing.assert_allclose(
        s.get("arm.tip_position", 3), model.arm_points(xi, [model.params.arm.length])[0], rtol=0, atol=1e-12
    )
    length = model.params.arm.length
    np.testing.assert_allclose(
        s.get("arm.backbone", 9).reshape(3, 3),
        model.arm_points(xi, [f * length for f in BACKBONE_FRACTIONS]),
        rtol=0,
        atol=1e-12,
    )
    kinetic, potential = model.energy(ref.xi, ref.xi_dot)
    assert s.get("energy")[0] == pytest.approx(kinetic + potential, abs=1e-12)
    # the tip velocity: the tip position's time derivative
    tip0 = s.get("arm.tip_position", 3)
    v_tip = s.get("arm.tip_velocity", 3)
    h = 1e-4
    s.step(h)
    np.testing.assert_allclose(
        (s.get("arm.tip_position", 3) - tip0) / h, v_tip, atol=2e-3 * max(1, np.abs(v_tip).max())
    )
    s.close()


def test_the_modal_fmu_falls_without_thrust_and_reads_its_imu(fmus):
    s = Slave(fmus / "ACMSPlant.fmu", "f", {**MODAL, "integrator.method": 0})  # rk4 on the stable sub-steps
    assert s.init_status == 0, s.messages
    ref = modal_plant("rk4")
    s.set(thrust=[0.0] * 8)
    for _ in range(20):
        assert s.step() == 0
        ref.step(0.01, thrusts=[0.0] * 8)
    np.testing.assert_allclose(s.get("xi", 8), ref.xi[:8], rtol=0, atol=1e-12)
    assert s.get("velocity", 3)[2] == pytest.approx(-9.80665 * 0.2, rel=1e-6)  # free fall
    np.testing.assert_allclose(s.get("imu.specific_force", 3), 0.0, atol=1e-6)  # weightless
    s.close()


@pytest.mark.parametrize(
    "params, name",
    [
        ({"arm.modes": 7}, "arm.modes"),
        ({"arm.modes": 0}, "arm.modes"),
        ({"arm.routing": 2}, "arm.routing"),
        ({**MODAL, "integrator.method": 1}, "integrator.method"),
        ({"integrator.method": 2}, "integrator.method"),
    ],
)
def test_bad_mode_settings_are_refused_at_initialization_by_name(fmus, params, name):
    s = Slave(fmus / "ACMSPlant.fmu", "bad", params)
    assert s.init_status == FMI2_ERROR
    assert any("initialization refused" in m and name in m for m in s.messages), s.messages
    assert s.step() != 0
    s.close()


def test_the_shape_outputs_of_the_one_section_plant_are_its_model_geometry(fmus):
    s = Slave(
        fmus / "ACMSPlant.fmu",
        "shape",
        {"initial.xi[4]": 0.2, "initial.xi[6]": 0.5, "initial.xi[7]": 0.6, "initial.xi[8]": -0.3},
    )
    s.set(thrust=[HOVER] * 8, tension=[0.0, 1.0, 0.0])
    for _ in range(5):
        assert s.step() == 0
    model = ACMSModel()
    xi = s.get("xi", 8)
    length = model.params.arm.length
    points = model.arm_points(xi, [f * length for f in BACKBONE_FRACTIONS])
    np.testing.assert_allclose(s.get("arm.backbone", 9).reshape(3, 3), points, rtol=0, atol=1e-12)
    q = s.get("arm.tip_quaternion", 4)
    w, x, y, z = q
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    np.testing.assert_allclose(R, model.tip_frame(xi), rtol=0, atol=1e-12)
    assert q[0] >= 0 and np.linalg.norm(q) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_array_equal(s.get("arm.modes_u", 6), 0.0)  # one section: no higher modes
    s.close()


def test_a_modal_fmu_state_round_trips(fmus):
    s = Slave(fmus / "ACMSPlant.fmu", "st", dict(MODAL))
    s.set(thrust=[HOVER + 0.3] * 8, tension=[1.5, 0.0, 0.5])
    for _ in range(20):
        assert s.step() == 0

    def twenty_steps_from(slave, state, t) -> np.ndarray:
        """The outputs 20 steps after restoring state (None: from where slave is) at time t."""
        if state is not None:
            slave.fmu.setFMUstate(state)
        slave.t = t
        for _ in range(20):
            assert slave.step() == 0
        return np.concatenate(
            [
                slave.get("xi", 8),
                slave.get("arm.modes_u", 6),
                slave.get("arm.modes_u_dot", 6),
                slave.get("arm.backbone", 9),
                slave.get("energy"),
            ]
        )

    state = s.fmu.getFMUstate()
    blob = s.fmu.serializeFMUstate(state)
    t_save = s.t
    after = twenty_steps_from(s, None, t_save)
    np.testing.assert_array_equal(twenty_steps_from(s, state, t_save), after)
    np.testing.assert_array_equal(twenty_steps_from(s, s.fmu.deSerializeFMUstate(blob), t_save), after)
    s.close()
    # another instance, initialized one-section, takes the modal state and carries on alike
    other = Slave(fmus / "ACMSPlant.fmu", "other")
    np.testing.assert_array_equal(twenty_steps_from(other, other.fmu.deSerializeFMUstate(blob), t_save), after)
    other.close()


def test_the_one_section_plant_fmu_is_the_one_section_plant_bit_for_bit(fmus):
    """arm.modes = 1 (the default) and integrator.method auto: today's rk4 run of the held
    inputs the slave packs (kernels.forces.pack_inputs), exactly."""
    from acms_fmu.model.kernels.forces import pack_inputs

    s = Slave(fmus / "ACMSPlant.fmu", "one", {"initial.xi[7]": 0.2})
    ref = Plant(ACMSModel(), np.array([0, 0, 0, 0, 0, 0, 0.2, 0.0]), integrator=IntegratorSettings("rk4"))
    block = np.r_[[HOVER] * 8, 1.0, 0.0, 0.0, np.zeros(12)]  # thrusts, tensions, loads, wind
    s.set(thrust=block[:8], tension=block[8:11])
    act = ref.actuation
    inp = pack_inputs(
        block, act.D_ten, ref.model.params.rotors.max_thrust, ref.model.params.tendons.max_tension, ref.model.constants
    )[0]
    for _ in range(50):
        assert s.step() == 0
        ref.step_inputs(0.01, inp)
    np.testing.assert_array_equal(np.r_[s.get("xi", 8), s.get("xi_dot", 8)], ref.state)
    s.close()


def test_a_one_section_plant_fmu_imports_nothing_modal(fmus):
    """Issue #10's cold start: stepping a one-section plant FMU and reading every output
    (the shape's too) loads no modal module."""
    code = (
        "import sys; sys.path.insert(0, 'tests'); from test_fmu import Slave; "
        f"s = Slave({str(fmus / 'ACMSPlant.fmu')!r}, 'cold'); s.set(thrust=[5.0] * 8); s.step(); "
        "s.get('arm.backbone', 9); s.get('energy'); "
        "print(sorted(m for m in sys.modules if 'modal' in m or 'arm_modes' in m)); s.close()"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True, timeout=300, cwd=ROOT
    )
    assert out.stdout.strip().splitlines()[-1] == "[]"


def test_arm_shape_parameters_reach_the_plant_not_the_controller():
    from acms_fmu.cosim.system import scenario_parameters
    from acms_fmu.sim.scenario import load_scenario

    assert "nominal.arm.modes" not in fmu_variables("ACMSController")
    assert "nominal.arm.routing" not in fmu_variables("ACMSController")
    p = scenario_parameters(load_scenario("helix", ["plant.arm.modes=3", 'plant.arm.routing="disks"']))
    assert p["plant"]["arm.modes"] == 3 and p["plant"]["arm.routing"] == 1
    assert not any("modes" in k or "routing" in k for k in p["controller"])


def test_cosim_helix_with_a_three_mode_plant_tracks(fmus):
    """The closed loop of FMUs, the plant in 3 modes through the disks, the controller's
    nominal model one section reading xi[:8], with the modal plant's gains (the scenario's
    default, ``asmc.MODAL_PLANT_GAINS``, passed to the controller FMU): the same run as the
    in-process loop of that controller and the modal Plant (genalpha), the UAV tracks as with
    the one-section plant and the arm to issue #23's 0.01 rad (measured 3e-4 over t >= 5 s)."""
    from acms_fmu.control.asmc import AdaptiveSlidingModeController
    from acms_fmu.cosim.run import run_cosim
    from acms_fmu.cosim.system import scenario_system
    from acms_fmu.sim.scenario import load_scenario

    settings = ["duration=6", "plant.arm.modes=3", 'plant.arm.routing="disks"']
    sc = load_scenario("helix", settings)
    assert sc.gains.arm_stiffness_at_reference and sc.integrator.method == "genalpha"
    system = scenario_system(sc, fmus)
    assert system.parameters["plant"]["arm.modes"] == 3 and "nominal.arm.modes" not in system.parameters["controller"]
    rec, metrics = run_cosim(system, 0.01, sc.transient)
    fmu_run = state_history(rec)
    # in process: the one-section controller on the modal plant, stepped as the master does
    nominal = sc.nominal_params()
    assert (nominal.arm.modes, nominal.arm.routing) == (1, "continuous")  # the controller's model: one section
    ctrl = AdaptiveSlidingModeController(nominal, sc.gains, sc.tendon_rule)
    model = make_model(sc.plant)
    assert len(sc.initial_xi) == model.n_coordinates and not np.any(sc.initial_xi[8:])  # higher modes straight
    plant, traj = Plant(model, sc.initial_xi, None, sc.integrator), sc.make_trajectory()
    for k, row in enumerate(fmu_run):
        np.testing.assert_allclose(row, np.r_[plant.xi[:8], plant.xi_dot[:8]], rtol=0, atol=1e-9)
        last = plant.xi, plant.xi_dot  # the state of the last recorded row
        out = ctrl.update(plant.xi[:8], plant.xi_dot[:8], *traj(k * 0.01), 0.01)
        plant.step(0.01, thrusts=out.thrusts, tensions=out.tensions)
    # the run records the higher modes as acms simulate does (ux1, uy1, ... and their rates)
    tab = rec.table()
    np.testing.assert_allclose(tab["ux2"][-1], last[0][10], rtol=0, atol=1e-9)
    np.testing.assert_allclose(tab["uy1_dot"][-1], last[1][9], rtol=0, atol=1e-9)
    assert np.max(np.abs(tab["ux1"])) > 0 and "ux3" not in tab  # 3 modes: ux1, uy1, ux2, uy2
    one_section = run_cosim(scenario_system(load_scenario("helix", ["duration=6"]), fmus), 0.01, sc.transient)[1]
    assert max(metrics["position_rms_m"]) < 1e-4
    assert max(metrics["arm_rms_rad"]) <= 0.01 and metrics["tension_clip_time_s"] <= 0.05 * sc.duration
    np.testing.assert_allclose(metrics["position_rms_m"], one_section["position_rms_m"], rtol=0.1)


def test_a_px4_bridge_flies_a_modal_plant(fmus):
    """The bridge's parameters reach the plant FMU: 3 modes through the disks; a PX4 user's
    tendon pull bends the arm (mode 0, as the telemetry reads it) and the higher modes."""
    from test_bridge_px4 import HOVER as PX4_HOVER, Running

    params = ACMSParams().replace(**{"arm.modes": 3, "arm.routing": "disks"})
    r = Running(fmus, ground=False, params=params)
    try:
        assert r.bridge.plant.parameters["arm.modes"] == 3 and r.bridge.plant.parameters["arm.routing"] == 1
        px4 = r.px4()
        px4.start_lockstep()
        px4.fly(100, PX4_HOVER, actuator_set=(0.2, -1.0, -1.0, math.nan, math.nan, math.nan))
        ux, uy = r.bridge.plant.xi[6:8]
        assert ux > 1e-3 and abs(uy) < 0.1 * ux
        higher = r.bridge.plant.master.port("plant", [f"arm.modes_u[{i}]" for i in range(1, 7)]).array()
        assert np.abs(higher[:4]).max() > 1e-5 and np.all(higher[4:] == 0.0)
        px4.close()
    finally:
        r.close()


def test_bridge_cli_takes_plant_parameters():
    from acms_fmu.cli.bridge import _plant_params
    from acms_fmu.cli import build_parser
    from acms_fmu.model.params import ParameterError

    for link in ("px4", "gcs"):
        args = build_parser().parse_args(
            ["bridge", link, "--set", "plant.arm.modes=3", "--set", "plant.arm.routing=disks"]
        )
        p = _plant_params(args)
        assert (p.arm.modes, p.arm.routing) == (3, "disks")
    with pytest.raises(ParameterError, match="arm.modes"):
        _plant_params(build_parser().parse_args(["bridge", "px4", "--set", "plant.arm.modes=7"]))
    with pytest.raises(ParameterError, match="plant.SECTION.NAME"):
        _plant_params(build_parser().parse_args(["bridge", "px4", "--set", "arm.modes=3"]))
