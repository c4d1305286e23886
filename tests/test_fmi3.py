"""The FMI 3.0 FMUs (``acms build-fmus`` writes them to ``fmus/fmi3``: packaging/fmi3.py and the
FMI 3.0 layer fmi3_shim.c in front of the FMI 2.0 one): fmpy validates them, the commands
are arrays, the controller and reference give the FMI 2.0 FMUs' values, the plant falls and
hovers as the in-process plant, the closed loop through them is the FMI 2.0 loop, and the C
API answers bad arguments with the statuses FMI 3.0 prescribes (tests/fmi3_fuzz.py, in a
subprocess so that a crash fails the test). fmusim runs them: tests/test_fmi_hosts.py."""

from __future__ import annotations

import ctypes
import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from acms_fmu import ACMSModel, ACMSParams, IntegratorSettings, Plant
from acms_fmu.cosim.master import Master
from acms_fmu.cosim.run import run_cosim
from acms_fmu.cosim.system import System, scenario_system
from acms_fmu.packaging import shim
from acms_fmu.sim.scenario import load_scenario
from acms_fmu.sim.simulate import state_history

NAMES = ("ACMSPlant", "ACMSController", "ACMSReference")
OK, DISCARD, ERROR = 0, 2, 3
THRUSTS = [f"thrust[{i}]" for i in range(1, 9)]
XI = [f"xi[{i}]" for i in range(1, 9)]


def _stacked(result, name: str, size: int) -> np.ndarray:
    """An FMI 2.0 result's elements name[1..size] as the FMI 3.0 result's array column."""
    return np.stack([result[f"{name}[{i}]"] for i in range(1, size + 1)], axis=1)


def test_fmpy_validates_them_and_the_commands_are_arrays(fmus3):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    for name in NAMES:
        assert validate_fmu(str(fmus3 / f"{name}.fmu")) == [], name
        with zipfile.ZipFile(fmus3 / f"{name}.fmu") as z:
            names = z.namelist()
        assert {f"binaries/x86_64-linux/{name}.so", f"binaries/x86_64-linux/{shim.PYTHONFMU_LIBRARY}"} <= set(names)
    for name, causality in (("ACMSController", "output"), ("ACMSPlant", "input")):
        md = read_model_description(str(fmus3 / f"{name}.fmu"))
        variables = {v.name: v for v in md.modelVariables}
        assert md.fmiVersion == "3.0"
        for array, size in (("thrust", 8), ("tension", 3)):
            v = variables[array]
            assert (v.type, v.causality, [int(d.start) for d in v.dimensions], v.unit) == (
                "Float64",
                causality,
                [size],
                "N",
            )
        assert variables["time"].causality == "independent"


def test_controller_and_reference_give_the_fmi2_fmus_values(fmus, fmus3):
    from fmpy import simulate_fmu

    for name in ("ACMSController", "ACMSReference"):
        r2 = simulate_fmu(str(fmus / f"{name}.fmu"), stop_time=0.1, output_interval=0.01)
        r3 = simulate_fmu(str(fmus3 / f"{name}.fmu"), stop_time=0.1, output_interval=0.01)
        arrays = [n for n in r3.dtype.names if n != "time"]
        assert {"xi_d"} <= set(arrays) if name == "ACMSReference" else {"thrust", "tension"} <= set(arrays)
        for n in arrays:
            got = np.asarray(r3[n])
            want = _stacked(r2, n, got.shape[1]) if got.ndim == 2 else r2[n]
            np.testing.assert_array_equal(got, want, err_msg=f"{name}: {n}")


def _plant_run(path: Path, thrust: float, steps: int, height: float) -> tuple[np.ndarray, np.ndarray]:
    """The FMI 3.0 plant alone under the master at a constant thrust, set half by half
    (ports of parts of an array: the other elements kept): (xi, the same read element by
    element through a port of parts of arrays) at the end."""
    system = System({"plant": path}, [], {"plant": {"initial.xi[3]": height}})
    with Master(system, 0.01) as m:
        m.port("plant", THRUSTS[:4]).set([thrust] * 4)
        m.port("plant", THRUSTS[4:]).set([thrust] * 4)
        for _ in range(steps):
            m.do_step()
        mixed = m.port("plant", ["xi[3]", "energy", "xi[1]"]).array()
        return m.port("plant", XI).array(), mixed


@pytest.mark.parametrize("case", ["free fall", "hover"])
def test_the_plant_falls_and_hovers_as_the_in_process_plant(fmus3, case):
    p = ACMSParams()
    hover = ACMSModel().total_mass * p.environment.gravity / (8 * math.cos(math.radians(p.rotors.cant_deg)))
    thrust, steps, height = (0.0, 50, 10.0) if case == "free fall" else (hover, 50, 0.0)
    xi, mixed = _plant_run(fmus3 / "ACMSPlant.fmu", thrust, steps, height)
    plant = Plant(ACMSModel(), xi0=[0, 0, height, 0, 0, 0, 0, 0], integrator=IntegratorSettings())
    for _ in range(steps):
        plant.step(0.01, thrusts=[thrust] * 8, tensions=[0.0, 0.0, 0.0])
    np.testing.assert_allclose(xi, plant.xi[:8], rtol=0, atol=1e-12)
    assert (mixed[0], mixed[2]) == (xi[2], xi[0])  # the gathered elements are the array's
    t = 0.01 * steps
    if case == "free fall":  # z = h - g t^2 / 2 (RK4 integrates the quadratic exactly)
        assert xi[2] == pytest.approx(height - p.environment.gravity * t**2 / 2, abs=1e-11)
    else:
        assert abs(xi[2]) < 1e-9


def test_a_plant_state_restores_the_run_and_a_bad_input_is_refused(fmus3, tmp_path):
    # fmpy's FMU3Slave, as an FMI 3.0 host: a state taken at t restores the run exactly, also
    # serialized into a second instance (the time with it); a NaN thrust discards the step
    # and leaves the state as it was
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    path = fmus3 / "ACMSPlant.fmu"
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = extract(str(path), unzipdir=str(tmp_path / "plant"))
    hover = ACMSModel().total_mass * ACMSParams().environment.gravity / (8 * math.cos(math.radians(25)))

    def started(name):
        s = FMU3Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier="ACMSPlant", instanceName=name)
        s.instantiate()
        s.enterInitializationMode(startTime=0.0)
        s.exitInitializationMode()
        return s

    def run(s, t, steps, tension):
        s.setFloat64([vr["thrust"]], [hover] * 8)
        s.setFloat64([vr["tension"]], [tension, 0.0, 0.0])
        for k in range(steps):
            s.doStep(t + 0.01 * k, 0.01)
        return s.getFloat64([vr["xi"], vr["time"]], 9)

    a = started("a")
    run(a, 0.0, 20, 2.0)
    state = a.getFMUState()
    data = a.serializeFMUState(state)
    first = run(a, 0.2, 20, 1.0)
    a.setFMUState(state)
    assert a.getFloat64([vr["time"]]) == pytest.approx([0.2])
    assert run(a, 0.2, 20, 1.0) == first
    b = started("b")
    b.setFMUState(b.deserializeFMUState(data))
    assert run(b, 0.2, 20, 1.0) == first and first[-1] == pytest.approx(0.4)
    before = b.getFloat64([vr["xi"]], 8)
    b.setFloat64([vr["thrust"]], [math.nan] + [hover] * 7)
    flags, last = [ctypes.c_bool() for _ in range(3)], ctypes.c_double()
    status = b.dll.fmi3DoStep(b.component, 0.4, 0.01, True, *map(ctypes.byref, flags), ctypes.byref(last))
    assert status == DISCARD and last.value == pytest.approx(0.4)
    assert b.getFloat64([vr["xi"]], 8) == before
    for s in (a, b):
        s.terminate()
        s.freeInstance()


def test_the_closed_loop_through_them_is_the_fmi2_loop(fmus, fmus3):
    sc = load_scenario("helix", ["duration=1"])
    rec2, m2 = run_cosim(scenario_system(sc, fmus), 0.01, 0.5)
    rec3, m3 = run_cosim(scenario_system(sc, fmus3), 0.01, 0.5)
    assert m2["status"] == m3["status"] == "completed"
    np.testing.assert_array_equal(state_history(rec3), state_history(rec2))


def test_an_fmi3_controller_fmu_takes_the_fmi2_controllers_place(fmus, fmus3):
    # --controller-fmu: checked for the controller interface by element names, and mixed
    # with the FMI 2.0 plant and reference the loop is the FMI 2.0 loop
    sc = load_scenario("helix", ["duration=0.5"])
    rec2, _ = run_cosim(scenario_system(sc, fmus), 0.01, 0.2)
    mixed = scenario_system(sc, fmus, controller_fmu=fmus3 / "ACMSController.fmu")
    rec, metrics = run_cosim(mixed, 0.01, 0.2)
    assert metrics["status"] == "completed"
    np.testing.assert_array_equal(state_history(rec), state_history(rec2))


def test_the_ssp_of_the_fmi3_fmus_runs_the_same_loop(fmus3, tmp_path):
    from acms_fmu.cosim.ssp import read_ssp

    system = read_ssp(fmus3 / "ACMS.ssp", tmp_path)
    for path in system.components.values():
        with zipfile.ZipFile(path) as z:
            assert b'fmiVersion="3.0"' in z.read("modelDescription.xml"), path
    system.stop_time = 0.2
    rec, metrics = run_cosim(system, 0.01, 0.1)
    assert metrics["status"] == "completed"


EXPECTED = {
    "instantiate ok": 1,
    "instantiate without a log callback": 1,
    **{
        f"instantiate {case}": 0
        for case in (
            "NULL name",
            "wrong token",
            "NULL resources",
            "relative resources",
            "missing resources",
            "non-UTF-8 resources",
            "event mode",
            "intermediate variables",
            "Model Exchange",
        )
    },
    **{
        case: OK
        for case in (
            "exit initialization",
            "get time",
            "get array",
            "get array and time",
            "get Int32",
            "get String none",
            "get Float64 none",
            "set Boolean none",
            "doStep",
            "getFMUState",
            "serialize",
            "setFMUState own",
            "doStep after setFMUState",
            "deserialize+set own",
            "freeFMUState",
            "deserialize+set own after crafted",
            "terminate",
            "terminate after bad parameter",
        )
    },
    "doStep wrong time": DISCARD,
    **{
        case: ERROR
        for case in (
            "get array short nValues",
            "get array long nValues",
            "get array and time short nValues",
            "get unknown value reference",
            "get Int32 variable as Float64",
            "get NULL arrays",
            "get Float32 of a variable",
            "NULL instance get",
            "doStep NULL out-arguments",
            "NULL instance doStep",
            "enterEventMode",
            "enterStepMode",
            "setTime (Model Exchange)",
            "setFMUState NULL",
            "setFMUState garbage pointer",
            "serialize into 4 bytes",
            "deserialize 4 bytes",
            "deserialize NaN time",
            "deserialize+set garbage after the time",
            "set the independent variable",
            "set an output",
            "set array short",
            "set fixed parameter after initialization",
            "doStep in the error state",
            "exit initialization bad parameter",
            "doStep after bad parameter",
        )
    },
}


def test_fuzz_the_fmi3_c_api(fmus3, tmp_path):
    with zipfile.ZipFile(fmus3 / "ACMSReference.fmu") as z:
        z.extractall(tmp_path / "ref")
    run = subprocess.run(
        [sys.executable, str(Path(__file__).with_name("fmi3_fuzz.py")), str(tmp_path / "ref")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-3000:]  # the process survived every case
    result = json.loads(run.stdout)
    assert result["status"] == EXPECTED
    # the independent variable: startTime, then each step's end, kept with a state; a
    # discarded step reports the FMU's time as lastSuccessfulTime
    assert result["values"] == {
        "time at start": [0.0],
        "array and time agree": True,
        "lastSuccessfulTime": 0.01,
        "time after a step": [0.01],
        "lastSuccessfulTime of a discarded step": 0.01,
        "serialized time": 0.01,
        "time after setFMUState": [0.01],
        "time after deserialize": [0.01],
    }
    messages = [m for _, m in result["log"]]
    assert any("trajectory.period = -1.0 is invalid" in m for m in messages)
    assert any("wrong instantiationToken" in m for m in messages) and any("co-simulation only" in m for m in messages)
    assert any("nValues is 7, the 1 value references hold 8 values" in m for m in messages)
