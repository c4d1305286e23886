"""The FMI 2.0 layer in front of pythonfmu (acms_fmu/packaging/fmi2_shim.c), driven through
its C API with bad arguments (tests/fmi2_fuzz.py, ctypes on the FMU's binary, in a
subprocess so that a crash fails the test instead of ending it): every case returns the
status FMI 2.0 prescribes (fmi2Error for a refused call, NULL for a refused
fmi2Instantiate, fmi2Discard for a step that cannot complete) and the process survives.
Without a C compiler the FMU is built as pythonfmu makes it, with a log line, and works."""

from __future__ import annotations

import json
import math
import logging
import subprocess
import sys
import zipfile
from pathlib import Path

from acms_fmu.packaging import shim

OK, DISCARD, ERROR = 0, 2, 3
NULL = 0  # fmi2Instantiate refused
EXPECTED = {
    "instantiate ok": 1,
    **{
        f"instantiate {case}": NULL
        for case in (
            "NULL callbacks",
            "NULL name",
            "non-UTF-8 name",
            "wrong GUID",
            "empty GUID",
            "Model Exchange",
            "NULL resources",
            "http resources",
            "missing resources",
            "non-UTF-8 resources",
        )
    },
    "exit initialization": OK,
    "doStep negative step": DISCARD,
    "doStep wrong time": DISCARD,
    "doStep": OK,
    **{
        case: ERROR
        for case in (
            "NULL instance doStep",
            "NULL instance getReal",
            "getReal NULL arrays",
            "setReal NULL arrays",
            "getInteger NULL arrays",
            "setBoolean NULL arrays",
            "getStatus NULL value",
            "setDebugLogging NULL categories",
            "setString non-UTF-8",
            "setString non-UTF-8 again",
            "setString NULL value",
            "setReal on an output",
            "getReal unknown value reference",
            "setReal fixed parameter after initialization",
            "doStep in the error state",
            "setFMUstate NULL",
            "setFMUstate NULL again",
            "getFMUstate NULL pointer",
            "setFMUstate freed",
            "setFMUstate garbage pointer",
            "serialize NULL state",
            "deserialize NULL bytes",
            "deserialize+set garbage bytes",
            "setFMUstate foreign instance",
            "deserialize+set foreign model",
            "state Integer 3e9",
            "state wrong values length",
            "state object array",
            "state inflating to 64 MB",
            "setTime (Model Exchange)",
            "exit initialization bad parameter",
            "doStep after bad parameter",
        )
    },
    "getReal empty": OK,
    "getReal after refusals": OK,
    "getFMUstate": OK,
    "setFMUstate own": OK,
    "freeFMUstate": OK,
    "deserialize+set own": OK,
    "second instance exit initialization": OK,
    "deserialize+set own after crafted": OK,
    "doStep after restore": OK,
    "terminate": OK,
    "terminate after bad parameter": OK,
}


def _unzipped(fmu: Path, dest: Path) -> Path:
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    return dest


def test_the_fmus_binary_is_the_layer(fmus):
    with zipfile.ZipFile(fmus / "ACMSReference.fmu") as z:
        names = z.namelist()
    assert f"binaries/linux64/{shim.PYTHONFMU_LIBRARY}" in names and "binaries/linux64/ACMSReference.so" in names


def test_fuzz_the_c_api(fmus, tmp_path):
    root = _unzipped(fmus / "ACMSReference.fmu", tmp_path / "ref")
    run = subprocess.run(
        [sys.executable, str(Path(__file__).with_name("fmi2_fuzz.py")), str(root)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-3000:]  # the process survived every case
    result = json.loads(run.stdout)
    assert result["status"] == EXPECTED
    messages = [m for _, m in result["log"]]
    # the refused initialization names the parameter, and is no "Fatal py exception"
    assert any("trajectory.period = -1.0 is invalid" in m for m in messages)
    assert not any("Fatal py exception" in m for m in messages)
    assert any("wrong GUID" in m for m in messages) and any("co-simulation only" in m for m in messages)
    assert any("more than the 1048576 of a state" in m for m in messages)


def test_the_layer_serves_the_values_and_python_still_refuses(fmus, tmp_path):
    """Stepping, the layer reads and writes the slave's values itself (fmu/base.py,
    hand_values): a NaN input still makes the read an fmi2Error with NaN commands and the
    reason, a set of an output or an unknown reference is still Python's fmi2Error, and a
    reset instance hands its new values again."""
    from acms_fmu.fmu.base import DIRECT_NOTICE

    root = _unzipped(fmus / "ACMSController.fmu", tmp_path / "ctl")
    run = subprocess.run(
        [sys.executable, str(Path(__file__).with_name("fmi2_fuzz.py")), "--direct", str(root)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads(run.stdout)
    out, messages = result["status"], [m for _, m in result["log"]]
    assert sum(DIRECT_NOTICE in m for m in messages) == 2  # handed at each initialization
    statuses = {k: v for k, v in out.items() if isinstance(v, int)}
    assert statuses == {
        "exit initialization": OK,
        "set inputs": OK,
        "get thrust": OK,
        "get thrust again": OK,
        "set a NaN input": OK,
        "get thrust of a NaN input": ERROR,
        "set inputs again": OK,
        "get thrust after the NaN": OK,
        "setReal on an output": ERROR,
        "setReal inputs and an output": ERROR,
        "getReal unknown value reference": ERROR,
        "doStep in the error state": ERROR,
        "reset": OK,
        "exit initialization after reset": OK,
        "set inputs after reset": OK,
        "get thrust after reset": OK,
        "doStep": OK,
        "terminate": OK,
        "set inputs after terminate": OK,
    }
    hover = out["thrust"]
    assert all(math.isfinite(x) and x > 0 for x in hover)
    assert out["thrust again"] == hover == out["thrust after the NaN"] == out["thrust after reset"]
    assert all(math.isnan(x) for x in out["thrust of a NaN input"])
    assert any("xi" in m and "non-finite" in m for m in messages)


def test_without_a_compiler_the_fmu_is_built_as_pythonfmu_makes_it(tmp_path, monkeypatch, caplog):
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    from acms_fmu.packaging.build import build_fmu

    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with caplog.at_level(logging.WARNING, logger=shim.__name__):
        fmu = build_fmu("ACMSReference", tmp_path)
    assert any("no C compiler" in r.getMessage() for r in caplog.records)
    with zipfile.ZipFile(fmu) as z:
        assert f"binaries/linux64/{shim.PYTHONFMU_LIBRARY}" not in z.namelist()
    root = _unzipped(fmu, tmp_path / "ref")
    md = read_model_description(str(root))
    slave = FMU2Slave(
        guid=md.guid, unzipDirectory=str(root), modelIdentifier=md.coSimulation.modelIdentifier, instanceName="fallback"
    )
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.doStep(0.0, 0.01)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    assert all(math.isfinite(x) for x in slave.getReal([vr["xi_d[1]"], vr["xi_d[3]"]]))
    slave.terminate()
    slave.freeInstance()
