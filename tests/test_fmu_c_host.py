"""The FMUs in a C host, loaded as FMI tools load them.

``tests/c_host/fmi2_host.c`` is compiled here (gcc, with the FMI 2.0 headers fmpy ships)
and run with ``env -i`` (only HOME and a plain PATH): no Python in the process, the
binary opened with dlopen(RTLD_NOW | RTLD_LOCAL). The plant must fall g t^2/2, hover
with hover thrust, return fmi2OK from every call and exit 0, ten times in a row; the
controller and reference must give fmpy's values; a Python without numba must make
fmi2Instantiate return NULL with a log line naming numba.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

from acms_fmu import ACMSParams
from acms_fmu.fmu import bootstrap

HOST_SOURCE = Path(__file__).parent / "c_host" / "fmi2_host.c"
CLEAN_ENV = {"HOME": os.environ.get("HOME", "/root"), "PATH": "/usr/bin:/bin"}
INSTANTIATION_NULL = 3  # the host's exit code when fmi2Instantiate returns NULL


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    import fmpy

    gcc = shutil.which("gcc") or shutil.which("cc")
    assert gcc, "a C compiler (gcc) is needed to build the test host"
    out = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(
        [gcc, "-O1", "-Wall", "-Werror", "-o", str(out), str(HOST_SOURCE), f"-I{headers}", "-ldl"],
        check=True,
        timeout=60,
    )
    return out


@pytest.fixture(scope="module")
def extracted(fmus, tmp_path_factory):
    """Each FMU unzipped once, as a tool does."""
    root = tmp_path_factory.mktemp("extracted")
    out = {}
    for name in ("ACMSPlant", "ACMSController", "ACMSReference"):
        with zipfile.ZipFile(fmus / f"{name}.fmu") as z:
            z.extractall(root / name)
        out[name] = root / name
    return out


class CHostRun:
    def __init__(self, returncode: int, values: dict[str, float], log: str):
        self.returncode, self.values, self.log = returncode, values, log


def run_in_c_host(
    host: Path,
    fmu_dir: Path,
    sets: dict[str, float],
    gets: list[str],
    steps: int,
    step: float = 0.01,
    env: dict | None = None,
) -> CHostRun:
    md = read_model_description(str(fmu_dir))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    binary = fmu_dir / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    args = [str(host), str(binary), (fmu_dir / "resources").as_uri(), md.guid, repr(step), str(steps)]
    for name, value in sets.items():
        args += ["set", str(vr[name]), repr(float(value))]
    for name in gets:
        args += ["get", str(vr[name])]
    r = subprocess.run(args, env=env or CLEAN_ENV, capture_output=True, text=True, timeout=180)
    by_vr = {int(a): float(b) for a, b in (line.split() for line in r.stdout.splitlines())}
    return CHostRun(r.returncode, {name: by_vr[vr[name]] for name in gets if vr[name] in by_vr}, r.stderr)


def run_in_fmpy(fmu_dir: Path, sets: dict[str, float], gets: list[str], steps: int, step: float = 0.01) -> dict:
    md = read_model_description(str(fmu_dir))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(
        guid=md.guid, unzipDirectory=str(fmu_dir), modelIdentifier=md.coSimulation.modelIdentifier, instanceName="fmpy"
    )
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        if sets:
            fmu.setReal([vr[n] for n in sets], list(sets.values()))
        fmu.exitInitializationMode()
        for k in range(steps):
            fmu.doStep(k * step, step)
        values = dict(zip(gets, fmu.getReal([vr[n] for n in gets])))
        fmu.terminate()
    finally:
        fmu.freeInstance()
    return values


def test_plant_falls_freely_in_a_c_host(host, extracted):
    # zero thrust from rest, arm straight: every body falls together, z = z0 - g t^2 / 2
    # (RK4 integrates a quadratic exactly)
    sets = {f"thrust[{i}]": 0.0 for i in range(1, 9)} | {"initial.xi[3]": 10.0}
    r = run_in_c_host(host, extracted["ACMSPlant"], sets, ["position[1]", "position[3]", "xi[7]"], steps=100)
    assert r.returncode == 0, r.log
    g = ACMSParams().environment.gravity
    assert r.values["position[3]"] == pytest.approx(10.0 - g * 1.0**2 / 2, abs=1e-12)
    assert abs(r.values["position[1]"]) < 1e-12 and abs(r.values["xi[7]"]) < 1e-12
    assert "Python 3" in r.log and "of the build" in r.log  # the log says which Python ran it
    # where the start-up's time went, in one line (fmu/base.py load_compiled)
    assert ": start-up " in r.log and "model build at fmi2Instantiate " in r.log
    assert "initialization with the model's kernels " in r.log


def test_plant_hovers_and_exits_cleanly_ten_times_in_a_row(host, extracted):
    # the thrust inputs start at hover thrust: the vehicle stays put; every call returns
    # fmi2OK (the host exits 2 otherwise) and the process exits 0 (pythonfmu's exit crash
    # aborted every run before the bootstrap's fix)
    for run in range(10):
        r = run_in_c_host(
            host,
            extracted["ACMSPlant"],
            {"initial.xi[3]": 2.0},
            ["position[3]", "velocity[3]", "euler[1]", "euler[2]"],
            steps=50,
        )
        assert r.returncode == 0, f"run {run}: exit {r.returncode}\n{r.log[-2000:]}"
        assert r.values["position[3]"] == pytest.approx(2.0, abs=1e-9)
        assert abs(r.values["velocity[3]"]) < 1e-9
        assert abs(r.values["euler[1]"]) < 1e-12 and abs(r.values["euler[2]"]) < 1e-12


def test_controller_and_reference_give_fmpys_values(host, extracted):
    # a tracking error on every axis, so that every output is non-trivial
    xi = [0.1, -0.2, 0.9, 0.05, -0.04, 0.3, 0.2, -0.1]
    sets = (
        {f"xi[{i + 1}]": v for i, v in enumerate(xi)}
        | {f"xi_d[{i}]": 0.0 for i in range(1, 9)}
        | {"xi_d[3]": 1.0, "xi_dot[1]": 0.3, "xi_d_ddot[2]": 0.1}
    )
    outputs = (
        [f"thrust[{i}]" for i in range(1, 9)]
        + [f"tension[{i}]" for i in (1, 2, 3)]
        + [f"u[{i}]" for i in range(1, 9)]
        + [f"delta[{i}]" for i in range(1, 9)]
    )
    for name, sets_, gets in (
        ("ACMSController", sets, outputs),
        (
            "ACMSReference",
            {},
            [f"xi_d[{i}]" for i in range(1, 9)]
            + [f"xi_d_dot[{i}]" for i in range(1, 9)]
            + [f"xi_d_ddot[{i}]" for i in range(1, 9)],
        ),
    ):
        r = run_in_c_host(host, extracted[name], sets_, gets, steps=25)
        assert r.returncode == 0, r.log
        expected = run_in_fmpy(extracted[name], sets_, gets, steps=25)
        got = np.array([r.values[n] for n in gets])
        want = np.array([expected[n] for n in gets])
        assert np.any(np.abs(want) > 1e-3), name  # the comparison is not between zeros
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12, err_msg=name)


def test_a_python_without_numba_refuses_the_instance_by_name(host, extracted, tmp_path):
    # the build's Python, but with a site-packages that has everything except numba
    src = extracted["ACMSPlant"]
    fmu = tmp_path / "ACMSPlant"
    shutil.copytree(src, fmu)
    env_file = fmu / "resources" / bootstrap.PYTHON_ENV_FILE
    record = bootstrap.parse_record(env_file.read_text())
    no_numba = tmp_path / "site-packages"
    no_numba.mkdir()
    for site in record["site_packages"]:
        for entry in Path(site).iterdir():
            if not entry.name.startswith(("numba", "llvmlite")) and not (no_numba / entry.name).exists():
                (no_numba / entry.name).symlink_to(entry)
    record["site_packages"] = [str(no_numba)]
    env_file.write_text(bootstrap.format_record(record))
    r = run_in_c_host(host, fmu, {}, ["position[3]"], steps=1)
    assert r.returncode == INSTANTIATION_NULL, r.log
    assert "needs numba" in r.log and "pip install numba" in r.log, r.log


def test_without_the_builds_python_the_host_machines_python_is_used_and_named(host, extracted, tmp_path):
    # an FMU from a machine whose Python is not here: the interpreter libpython finds
    # itself is used, the log names it, and missing packages are named rather than crashing
    fmu = tmp_path / "ACMSPlant"
    shutil.copytree(extracted["ACMSPlant"], fmu)
    env_file = fmu / "resources" / bootstrap.PYTHON_ENV_FILE
    record = bootstrap.parse_record(env_file.read_text())
    record |= {
        "stdlib": ["/nonexistent/lib/python3.11"],
        "site_packages": ["/nonexistent/site-packages"],
        "executable": "/nonexistent/bin/python3",
    }
    env_file.write_text(bootstrap.format_record(record))
    r = run_in_c_host(host, fmu, {}, ["position[3]"], steps=5)
    assert r.returncode in (0, INSTANTIATION_NULL), r.log
    assert "is not on this machine" in r.log, r.log
    if r.returncode == INSTANTIATION_NULL:
        assert "pip install" in r.log
