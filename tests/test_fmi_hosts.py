"""The FMUs in two third-party C FMI hosts: the FMU Compliance Checker and fmusim.

Both load an FMU as any non-Python tool does (unzip, dlopen of the binary, FMI 2.0 calls
from C) and run here with an empty environment (only HOME and a plain PATH), so nothing of
this project's Python reaches them but what the FMU brings. Their paths come from
``ACMS_FMU_CHECK`` (the Modelica Association's FMU Compliance Checker, ``fmuCheck.linux64``,
built from github.com/modelica-tools/FMUComplianceChecker) and ``ACMS_FMUSIM`` (``fmusim`` of
the Modelica Reference-FMUs, built from github.com/modelica/Reference-FMUs; it needs the
Debian packages libsundials-cvode6, libxml2 and libminizip1); a test skips, saying so, when
its program is not given.

Facts about the hosts that the tests rely on: FCC writes one row per step from t = 0 and
re-applies every column of its input file before each step (so its input file holds
inputs only; it has no start-value option); fmusim takes ``--start-value NAME VALUE`` and
writes a row per output interval, both ending at the stop time. fmusim also runs the FMI 3.0
FMUs (``fmus/fmi3``; FCC reads FMI 1.0 and 2.0 only): an array is one CSV cell of its
elements separated by spaces, in its input and output files and in ``--start-value``.
"""

from __future__ import annotations

import csv
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu

from acms_fmu import ACMSParams

CLEAN_ENV = {"HOME": os.environ.get("HOME", "/root"), "PATH": "/usr/bin:/bin"}
STEP, STOP = 0.01, 1.0
FALL_HEIGHT = 10.0  # m, fmusim's start height (FCC starts at the default 0)
THRUSTS = [f"thrust[{i}]" for i in range(1, 9)]


def _program(variable: str, name: str) -> Path:
    path = os.environ.get(variable)
    if not path:
        pytest.skip(
            f"{variable} is not set: point it at {name} to run the FMUs in it (see docs/fmus.md for how to build it)"
        )
    if not os.access(path, os.X_OK):
        pytest.fail(f"{variable}={path} is not an executable program")
    return Path(path)


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], np.array(rows[1:], dtype=float)
    return {name: body[:, i] for i, name in enumerate(header)}


def _zero_thrust_inputs(path: Path) -> Path:
    """An input file that holds every rotor at zero thrust for the whole run."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", *THRUSTS])
        for t in (0.0, STOP):
            w.writerow([t, *([0.0] * len(THRUSTS))])
    return path


def run_fcc(
    fmu: Path, work: Path, inputs: Path | None = None, stop: float = STOP, read=lambda path: _read_csv(path)
) -> tuple[dict[str, np.ndarray], str]:
    program = _program("ACMS_FMU_CHECK", "the FMU Compliance Checker (fmuCheck.linux64)")
    out, log = work / f"{fmu.stem}.fcc.csv", work / f"{fmu.stem}.fcc.log"
    args = [str(program), "-h", repr(STEP), "-s", repr(stop), "-l", "4", "-o", str(out), "-e", str(log)]
    if inputs:
        args += ["-i", str(inputs)]
    r = subprocess.run([*args, str(fmu)], env=CLEAN_ENV, cwd=work, capture_output=True, text=True, timeout=300)
    text = log.read_text() if log.exists() else ""
    assert r.returncode == 0, f"fmuCheck exit {r.returncode}\n{r.stdout[-2000:]}\n{text[-2000:]}"
    # FCC's summary: the FMU's non-OK log lines and its own findings
    assert "0 warning(s) and error(s)" in text and "0 Error(s)" in text, text[-2000:]
    return read(out), text


def run_fmusim(
    fmu: Path,
    work: Path,
    inputs: Path | None = None,
    start: dict[str, float | str] | None = None,
    read=_read_csv,
    stop: float = STOP,
) -> dict[str, np.ndarray]:
    program = _program("ACMS_FMUSIM", "fmusim of the Modelica Reference-FMUs")
    out = work / f"{fmu.stem}.fmusim.csv"
    args = [
        str(program),
        "--interface-type",
        "cs",
        "--stop-time",
        repr(stop),
        "--output-interval",
        repr(STEP),
        "--log-level",
        "warning",
        "--output-file",
        str(out),
    ]
    for name, value in (start or {}).items():
        args += ["--start-value", name, value if isinstance(value, str) else repr(value)]
    if inputs:
        args += ["--input-file", str(inputs)]
    r = subprocess.run([*args, str(fmu)], env=CLEAN_ENV, cwd=work, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"fmusim exit {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    return read(out)


def _read_csv3(path: Path) -> dict[str, np.ndarray]:
    """fmusim's CSV of an FMI 3.0 FMU: an array's cell holds its elements, space-separated
    (a column of rows of elements; a scalar's a column of numbers)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    out = {}
    for i, name in enumerate(rows[0]):
        cells = np.array([[float(x) for x in r[i].split()] for r in rows[1:]])
        out[name] = cells[:, 0] if cells.shape[1] == 1 else cells
    return out


def _fmpy(fmu: Path, start: dict[str, float] | None = None) -> dict[str, np.ndarray]:
    res = simulate_fmu(str(fmu), stop_time=STOP, output_interval=STEP, start_values=start or {})
    return {name: res[name] for name in res.dtype.names}


def test_the_plant_falls_freely_in_the_compliance_checker(fmus, tmp_path):
    # zero thrust from rest, arm straight: every body falls together, z = -g t^2 / 2 (RK4
    # integrates the quadratic exactly); the first row is t = 0
    out, _ = run_fcc(fmus / "ACMSPlant.fmu", tmp_path, _zero_thrust_inputs(tmp_path / "in.csv"))
    g = ACMSParams().environment.gravity
    t = out["time"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(STOP)
    np.testing.assert_allclose(out["position[3]"], -g * t**2 / 2, rtol=0, atol=1e-11)
    assert np.max(np.abs(out["position[1]"])) < 1e-12 and np.max(np.abs(out["xi[7]"])) < 1e-12


def test_the_plant_falls_freely_in_fmusim(fmus, tmp_path):
    out = run_fmusim(
        fmus / "ACMSPlant.fmu", tmp_path, _zero_thrust_inputs(tmp_path / "in.csv"), start={"initial.xi[3]": FALL_HEIGHT}
    )
    g = ACMSParams().environment.gravity
    t = out["time"]
    assert t[-1] == pytest.approx(STOP)
    np.testing.assert_allclose(out["position[3]"], FALL_HEIGHT - g * t**2 / 2, rtol=0, atol=1e-11)
    assert np.max(np.abs(out["position[1]"])) < 1e-12


@pytest.mark.parametrize("name", ["ACMSController", "ACMSReference"])
def test_controller_and_reference_give_fmpys_values_in_both_hosts(fmus, tmp_path, name):
    # the controller with its default inputs (a tracking error from the reference's start)
    # and the reference's helix: both hosts step them as fmpy does, to the last digit the
    # CSVs carry (FCC writes 17 significant digits, fmusim the shortest round trip)
    fmu = fmus / f"{name}.fmu"
    want = _fmpy(fmu)
    outputs = [n for n in want if n != "time" and np.any(np.abs(want[n]) > 1e-3)]
    assert outputs, "the comparison is not between zeros"
    for host, got in (("fmuCheck", run_fcc(fmu, tmp_path)[0]), ("fmusim", run_fmusim(fmu, tmp_path))):
        for n in outputs:
            np.testing.assert_allclose(got[n][-1], want[n][-1], rtol=1e-12, atol=1e-12, err_msg=f"{host}: {n}")


def test_the_fmi3_plant_falls_freely_in_fmusim(fmus3, tmp_path):
    inputs = tmp_path / "in3.csv"  # every rotor at zero thrust for the whole run
    zeros = " ".join(["0"] * len(THRUSTS))
    inputs.write_text('"time","thrust"\n' + "".join(f'{t},"{zeros}"\n' for t in (0.0, STOP)))
    start = " ".join(["0", "0", repr(FALL_HEIGHT)] + ["0"] * 5)
    out = run_fmusim(fmus3 / "ACMSPlant.fmu", tmp_path, inputs, start={"initial.xi": start}, read=_read_csv3)
    g = ACMSParams().environment.gravity
    t = out["time"]
    assert t[-1] == pytest.approx(STOP)
    np.testing.assert_allclose(out["position"][:, 2], FALL_HEIGHT - g * t**2 / 2, rtol=0, atol=1e-11)
    assert np.max(np.abs(out["position"][:, 0])) < 1e-12


@pytest.mark.parametrize("name", ["ACMSController", "ACMSReference"])
def test_the_fmi3_controller_and_reference_give_fmpys_fmi2_values_in_fmusim(fmus, fmus3, tmp_path, name):
    want = _fmpy(fmus / f"{name}.fmu")
    got = run_fmusim(fmus3 / f"{name}.fmu", tmp_path, read=_read_csv3)
    compared = 0
    for n, column in got.items():
        if n == "time":
            continue
        last = np.atleast_1d(column[-1])
        expected = [want[n][-1]] if last.size == 1 else [want[f"{n}[{i}]"][-1] for i in range(1, last.size + 1)]
        np.testing.assert_allclose(last, expected, rtol=1e-12, atol=1e-12, err_msg=n)
        compared += int(np.any(np.abs(expected) > 1e-3))
    assert compared, "the comparison is not between zeros"


#: Runs in a row of each FMU in each host, and their simulated time (s): five steps, since a
#: run's cost is the host's start and the FMU's instantiation (about 1 s of CPU each with the
#: kernels the FMU ships, packaging/build.py), not its steps. Ten of the plant (the FMU with
#: the most state to lose between runs), three of the others: all 90 runs took 208 s of the
#: CI's 15 minutes; ACMS_HOST_REPEATS=10 runs every FMU ten times.
SHORT_STOP = 0.05


def repeats(name: str) -> int:
    """How many runs in a row of the FMU ``name`` (see above)."""
    return int(os.environ.get("ACMS_HOST_REPEATS", 10 if name == "ACMSPlant" else 3))


@pytest.mark.parametrize(
    "host, version, name",
    [
        (host, version, name)
        for host, version in (("fmuCheck", "2.0"), ("fmusim", "2.0"), ("fmusim", "3.0"))
        for name in ("ACMSPlant", "ACMSController", "ACMSReference")
    ],
)
def test_ten_runs_in_a_row_exit_0_with_the_same_bytes(fmus, tmp_path, host, version, name):
    # every FMU, FMI 2.0 and 3.0, in an empty environment (CLEAN_ENV), repeats(name) times: rc 0
    # (asserted by run_fcc / run_fmusim, FCC's summary clean too) and the same output file
    fmu = (fmus / name if version == "2.0" else fmus / "fmi3" / name).with_suffix(".fmu")
    assert fmu.is_file(), f"{fmu} was not built (no C compiler?)"
    raw = lambda path: path.read_bytes()
    outputs = []
    for k in range(repeats(name)):
        work = tmp_path / str(k)
        work.mkdir()
        if host == "fmuCheck":
            outputs.append(run_fcc(fmu, work, stop=SHORT_STOP, read=raw)[0])
        else:
            outputs.append(run_fmusim(fmu, work, stop=SHORT_STOP, read=raw))
    assert outputs[0].count(b"\n") >= 5  # a header and the steps
    assert all(out == outputs[0] for out in outputs), [k for k, out in enumerate(outputs) if out != outputs[0]]


def test_a_users_controller_built_as_fmi3_runs_in_fmusim_as_its_fmi2_build_in_fmpy(tmp_path):
    # acms build-controller-fmu --fmi-version 3.0: the FMI 3.0 layer in front of the same
    # slave; fmusim (empty environment) steps it as fmpy steps the FMI 2.0 build
    from acms_fmu.packaging.plugin_build import build_controller_fmu

    spec = "examples.pd_controller:PDController"
    fmu2 = build_controller_fmu(spec, tmp_path / "pd2" / "PD.fmu", "PD")
    fmu3 = build_controller_fmu(spec, tmp_path / "pd3" / "PD.fmu", "PD", fmi_version="3.0")
    want = simulate_fmu(str(fmu2), stop_time=SHORT_STOP, output_interval=STEP)
    got = run_fmusim(fmu3, tmp_path, read=_read_csv3, stop=SHORT_STOP)
    thrust, want_thrust = got["thrust"][-1], [want[f"thrust[{i}]"][-1] for i in range(1, 9)]
    assert np.all(np.abs(want_thrust) > 1e-3), "the comparison is not between zeros"
    np.testing.assert_allclose(thrust, want_thrust, rtol=1e-12, atol=1e-12)
