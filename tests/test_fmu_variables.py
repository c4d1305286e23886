"""The FMU variable table: the FMUs declare what it says, the master and the SSP take
names and codes from it, its document is current, and a trajectory is declared once."""

import dataclasses
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from acms_fmu.control.trajectories import TRAJECTORIES, _Trajectory, parameter, reference_table, register
from acms_fmu.cosim.ssp import NS, system_structure
from acms_fmu.cosim.system import closed_loop_connections, scenario_parameters, System
from acms_fmu.packaging.build import variables_markdown
from acms_fmu.fmu.variables import MODELS, fmu_variables
from acms_fmu.model.params import ACMSParams, ParameterError
from acms_fmu.sim.scenario import load_scenario, trajectory_keys

ROOT = Path(__file__).resolve().parents[1]


def test_the_committed_variable_document_is_current():
    doc = ROOT / "docs" / "fmu-variables.md"
    assert doc.read_text() == variables_markdown(), (
        "docs/fmu-variables.md is out of date: python -c 'from acms_fmu.packaging.build import "
        "write_variables_markdown as w; w()'"
    )


def test_every_fmu_declares_exactly_its_table(fmus):
    from fmpy import read_model_description

    for model in MODELS:
        md = read_model_description(str(fmus / f"{model}.fmu"))
        declared = {v.name: v for v in md.modelVariables}
        table = {}
        for var in fmu_variables(model).values():
            for name, unit, start, desc in zip(var.names, var.units, var.starts, var.descriptions):
                table[name] = (var.causality, var.type, unit or None, start, desc)
        assert set(declared) == set(table), model
        for name, (causality, typ, unit, start, desc) in table.items():
            v = declared[name]
            assert (v.causality, v.type, v.description) == (causality, typ, desc), name
            if typ == "Real":
                assert v.unit == unit, name
            if causality == "parameter":
                got = {"Real": float, "Integer": int, "Boolean": lambda s: s in ("true", True)}[typ](v.start)
                assert got == pytest.approx(start, rel=1e-12), name  # the XML holds 15 digits


def test_every_physical_parameter_has_a_unit_and_a_description():
    for section in ACMSParams().to_dict():
        for f in dataclasses.fields(getattr(ACMSParams(), section)):
            assert f.metadata["description"], f"{section}.{f.name}"
            if f.type in ("float", "tuple[float, float, float]"):
                assert f.metadata["unit"], f"{section}.{f.name}"


def test_scenario_codes_come_from_the_table():
    sc = load_scenario("infinity", ["integrator.method=dopri5", "controller.tendon_rule=table2"])
    p = scenario_parameters(sc)
    assert p["plant"]["integrator.method"] == 1 and isinstance(p["plant"]["integrator.method"], int)
    assert p["controller"]["tendon_rule"] == 1
    assert p["reference"]["kind"] == TRAJECTORIES["infinity"].code == 2
    assert p["reference"]["infinity.arm_period"] == 17.0
    method = fmu_variables("ACMSPlant")["integrator.method"]
    assert method.label(1) == "dopri5"
    with pytest.raises(
        ParameterError,
        match=r"integrator.method = 5 is invalid: must be 0 \(rk4\), 1 \(dopri5\), "
        r"2 \(ros2\), 3 \(genalpha\), 4 \(auto\)",
    ):
        method.label(5)


def test_connections_join_outputs_to_inputs_of_the_same_name():
    c = closed_loop_connections(6)
    assert ("reference", "xi_d_ddot[8]", "controller", "xi_d_ddot[8]") in c
    assert ("plant", "xi_dot[1]", "controller", "xi_dot[1]") in c
    assert [x[1] for x in c if x[0] == "controller"] == [f"thrust[{i}]" for i in range(1, 7)] + [
        "tension[1]",
        "tension[2]",
        "tension[3]",
    ]
    assert len(c) == 40 + 6 + 3


def test_ssp_connectors_carry_the_table_types_and_units(tmp_path):
    sc = load_scenario("helix")
    comps = {
        n: tmp_path / f"{m}.fmu"
        for n, m in (("reference", "ACMSReference"), ("controller", "ACMSController"), ("plant", "ACMSPlant"))
    }
    root = ET.fromstring(system_structure(System(comps, closed_loop_connections(), scenario_parameters(sc))))
    conns = {
        (c.get("name"), comp.get("name")): c
        for comp in root.iter(f"{{{NS['ssd']}}}Component")
        for c in comp.iter(f"{{{NS['ssd']}}}Connector")
    }
    real = lambda key: conns[key].find("ssc:Real", NS)
    assert real(("xi[4]", "plant")).get("unit") == "rad" and real(("xi[1]", "controller")).get("unit") == "m"
    assert real(("thrust[1]", "plant")).get("unit") == "N"
    assert conns[("kind", "reference")].find("ssc:Integer", NS) is not None
    assert conns[("gains.adaptation", "controller")].find("ssc:Boolean", NS) is not None
    units = {u.get("name") for u in root.iter(f"{{{NS['ssc']}}}Unit")}
    assert {"m", "rad", "N", "kg", "deg"} <= units


#: the code of the test's trajectory: the next after the shipped ones
RISE = len(TRAJECTORIES)


@pytest.fixture
def spiral():
    """A trajectory declared in this test only (removed from the registry after)."""

    @register("rise", RISE)
    @dataclasses.dataclass(frozen=True)
    class Rise(_Trajectory):
        """Climb at a constant rate from the origin, arm straight."""

        rate: float = parameter(0.5, "m/s", "climb rate")

        def table(self, t):
            z = (0.0, 0.0, 0.0)
            return reference_table((0.0, 0.0, self.rate * t), (0.0, 0.0, self.rate), z)

    yield Rise
    del TRAJECTORIES["rise"]


def test_a_trajectory_declared_once_runs_in_process_and_in_the_reference_slave(spiral):
    """Registering the class is all: scenarios accept it, the key table lists it, the
    master maps it to the reference FMU's code and parameters, and the reference slave
    (the FMU's class, run in this process) declares and plays it. Built FMUs bundle the
    sources they were built from, so an FMU needs a rebuild to know it."""
    from acms_fmu.fmu.reference import ACMSReference
    from acms_fmu.sim.simulate import run_closed_loop

    sc = load_scenario("helix", ['trajectory={kind = "rise", rate = 0.4}', "duration=1.0"])
    assert sc.make_trajectory() == spiral(rate=0.4)
    assert ("trajectory.rate", "m/s", "0.5", "rise: climb rate") in trajectory_keys()
    rec, metrics = run_closed_loop(sc, progress=False)
    tab = rec.table()
    assert metrics["status"] == "completed"
    np.testing.assert_allclose(tab["z_ref"], 0.4 * tab["t"], atol=1e-12)
    assert abs(tab["z"][-1] - 0.4) < 0.1  # the controller follows it

    ref = scenario_parameters(sc)["reference"]
    assert ref == {"kind": RISE, "rise.rate": 0.4}
    slave = ACMSReference(instance_name="rise")
    assert slave.vr["rise.rate"] in range(slave.n_values)
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.set_integer([slave.vr["kind"]], [ref["kind"]])
    slave.set_real([slave.vr["rise.rate"]], [ref["rise.rate"]])
    slave.exit_initialization_mode()
    assert slave.failed is None and slave.error is None
    assert slave.do_step(0.0, 2.0)
    assert slave.get_real([slave.vr["xi_d[3]"], slave.vr["xi_d_dot[3]"]]) == pytest.approx([0.8, 0.4])


def test_registering_a_taken_name_or_code_is_refused(spiral):
    with pytest.raises(ValueError, match="already registered"):
        register("rise", 9)(type("Other", (), {}))
    with pytest.raises(ValueError, match="already registered"):
        register("other", RISE)(type("Other", (), {}))


def test_a_replacement_controller_fmu_takes_the_controllers_place(fmus, tmp_path):
    """scenario_system's controller_fmu: another file with the controller's interface (here
    a copy of ACMSController under another name) runs in the loop and goes into the SSP."""
    import shutil
    from acms_fmu.cosim.run import run_cosim
    from acms_fmu.cosim.ssp import read_ssp, write_ssp
    from acms_fmu.cosim.system import scenario_system

    mine = tmp_path / "MyController.fmu"
    shutil.copyfile(fmus / "ACMSController.fmu", mine)
    sc = load_scenario("helix", ["duration=0.5"])
    system = scenario_system(sc, fmus, controller_fmu=mine)
    assert system.components["controller"] == mine and system.components["plant"] == fmus / "ACMSPlant.fmu"
    _, metrics = run_cosim(system, sc.step, 0.0)
    _, reference = run_cosim(scenario_system(sc, fmus), sc.step, 0.0)
    assert metrics["status"] == "completed" and metrics["controller"] == "MyController.fmu"
    assert metrics["position_rms_m"] == reference["position_rms_m"]
    back = read_ssp(write_ssp(tmp_path / "mine.ssp", system), tmp_path / "unpacked")
    assert back.components["controller"].name == "MyController.fmu"
    with pytest.raises(FileNotFoundError, match="Nothing.fmu"):
        scenario_system(sc, fmus, controller_fmu=tmp_path / "Nothing.fmu")
