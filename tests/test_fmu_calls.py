"""Hostile and out-of-order FMI calls on the FMUs, each run in a subprocess (tests/fmu_calls.py)
so a crash shows as an exit code: the process must survive, every call must return the
status documented in acms_fmu/fmu/base.py, and every refusal must leave a log line.

The FMUs' binary is the FMI 2.0 layer (acms_fmu/packaging/fmi2_shim.c) in front of
pythonfmu: a refused get/set/state call returns fmi2Error with a log line naming it and
puts the instance in the error state (the next doStep returns fmi2Error, naming the
refused call); a step that cannot complete returns fmi2Discard; a refused initialization
returns fmi2Error with the parameter's message. (pythonfmu alone returns fmi2OK for the
refused calls and fmi2Fatal for the refused initialization: tests/test_fmi2_layer.py
builds such an FMU.)
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from acms_fmu import ACMSParams

HARNESS = Path(__file__).parent / "fmu_calls.py"
OK, DISCARD, ERROR = 0, 2, 3
H = 0.01  # s, communication step
SECONDS = 120  # bound on one subprocess (the FMUs load in about a second)


def run(fmus: Path, calls: list) -> tuple[list, list[str]]:
    """(per call [status, value], log messages); asserts the process exited cleanly."""
    p = subprocess.run(
        [sys.executable, str(HARNESS), str(fmus), json.dumps(calls)], capture_output=True, text=True, timeout=SECONDS
    )
    assert p.returncode == 0, f"host process died with {p.returncode}:\n{p.stderr[-3000:]}"
    out = json.loads(p.stdout.strip().splitlines()[-1])
    return out["results"], out["messages"]


def logged(messages: list[str], *words: str) -> bool:
    return any(all(w in m for w in words) for m in messages)


def test_the_reported_segfault_sequence_is_survived(fmus):
    """Hover plus tension[1] at the old 50 N maximum with the end stop off: the step that bends
    the arm 1 rad past its limit is refused, then energy is read twice and an input set (this
    segfaulted), then the host carries on."""
    hover = ACMSParams().total_mass * 9.80665 / (8 * math.cos(math.radians(25)))
    calls = [
        ["p", "new", "ACMSPlant", {"tendons.max_tension": 50.0, "arm.stop_stiffness": 0.0}],
        ["p", "setReal", [f"thrust[{i}]" for i in range(1, 9)] + ["tension[1]"], [hover] * 8 + [50.0]],
    ]
    calls += [["p", "doStep", k * H, H] for k in range(300)]
    calls += [
        ["p", "getReal", ["energy"]],
        ["p", "getReal", ["energy"]],
        ["p", "setReal", ["tension[1]"], [0.0]],
        ["p", "getReal", ["xi[7]", "xi[8]", "energy"]],
    ]
    results, messages = run(fmus, calls)
    steps = [r[0] for r in results[2:302]]
    assert DISCARD in steps and set(steps) <= {OK, DISCARD}
    assert logged(messages, "max_bending")  # refused at the arm's limit, not at a failing mass matrix
    assert all(r[0] == OK for r in results[302:])
    assert all(math.isfinite(v) for v in results[-1][1])


def test_freeing_right_after_instantiation(fmus):
    # nothing may be left in pythonfmu's log queue then: it flushes it after deleting the logger
    calls = [
        [f"{m}{k}", "new", m, {"setup": False, "init": False}]
        for k in range(5)
        for m in ("ACMSPlant", "ACMSController", "ACMSReference")
    ]
    run(fmus, calls)


def test_bad_value_references_and_types_are_refused_by_name(fmus):
    calls = [
        ["p", "new", "ACMSPlant"],
        ["p", "getFMUstate"],
        ["p", "getReal", [1000]],
        ["p", "getReal", [1000]],
        ["p", "getReal", [1000]],
        ["p", "getBoolean", [1000]],
        ["p", "getBoolean", [1000]],
        ["p", "getInteger", [1000]],
        ["p", "getReal", ["integrator.method"]],  # an Integer
        ["p", "getBoolean", ["xi[1]"]],  # a Real
        ["p", "setReal", ["xi[1]"], [1.0]],  # an output
        ["p", "setReal", [1000], [1.0]],
        ["p", "setInteger", ["uav.mass"], [3]],  # a Real
        ["p", "setBoolean", ["integrator.method"], [1]],
        ["p", "getReal", ["xi[1]", "energy"]],
        ["p", "doStep", 0.0, H],  # refused: the instance is in the error state
        ["p", "setFMUstate", "p", 0],
        ["p", "doStep", 0.0, H],
    ]  # a valid state ends it
    results, messages = run(fmus, calls)
    assert [r[0] for r in results[2:14]] == [ERROR] * 12 and results[14][0] == OK
    assert math.isnan(results[2][1][0])  # NaN, not the number of some other variable
    assert math.isfinite(results[14][1][1])  # good references still read
    assert results[15][0] == ERROR and results[16][0] == OK and results[17][0] == OK
    for words in (
        ("fmi2GetReal", "1000", "not a variable"),
        ("fmi2GetBoolean", "1000"),
        ("fmi2GetInteger", "1000"),
        ("fmi2GetReal", "integrator.method", "Integer, not Real"),
        ("fmi2GetBoolean", "xi[1]", "Real, not Boolean"),
        ("fmi2SetReal", "xi[1]", "not an input"),
        ("fmi2SetInteger", "uav.mass", "Real, not Integer"),
        ("error state", "fmi2SetBoolean"),
    ):
        assert logged(messages, *words), (words, messages)


def test_state_machine_and_fixed_parameters(fmus):
    calls = [
        ["p", "new", "ACMSPlant", {"init": False}],
        ["p", "doStep", 0.0, H],  # before initialization
        ["p", "enterInitializationMode"],
        ["p", "doStep", 0.0, H],  # in Initialization Mode
        ["p", "exitInitializationMode"],
        ["p", "exitInitializationMode"],
        ["p", "doStep", 0.0, H],  # the second exit was refused: error state
        ["q", "new", "ACMSPlant"],
        ["q", "doStep", 0.0, H],
        ["q", "doStep", 5.0, H],  # not the FMU's time (0.01 s)
        ["q", "doStep", H, H],
        ["q", "setReal", ["uav.mass"], [5.0]],  # a fixed parameter after initialization
        ["q", "getReal", ["uav.mass"]],
        ["q", "doStep", 2 * H, H],
        ["r", "new", "ACMSPlant"],
        ["r", "terminate"],
        ["r", "doStep", 0.0, H],
    ]
    results, messages = run(fmus, calls)
    st = [r[0] if r else None for r in results]
    assert st[1] == ERROR and st[2] == OK and st[3] == ERROR and st[4] == OK and st[5] == ERROR and st[6] == ERROR
    assert results[7] == [OK, OK] and st[8] == OK and st[9] == DISCARD and st[10] == OK
    assert st[11] == ERROR and results[12][1] == [pytest.approx(ACMSParams().uav.mass)] and st[13] == ERROR
    assert st[15] == OK and st[16] == ERROR
    for words in (
        ("not allowed in instantiated",),
        ("not allowed in initialization mode",),
        ("fmi2ExitInitializationMode", "not allowed in stepping"),
        ("currentCommunicationPoint 5.0", "0.01"),
        ("fixed parameters", "stepping"),
        ("not allowed in terminated",),
    ):
        assert logged(messages, *words), (words, messages)


@pytest.mark.parametrize(
    "model, params, name",
    [
        ("ACMSPlant", {"uav.mass": -1.0}, "uav.mass"),
        ("ACMSPlant", {"arm.max_bending": 7.0}, "arm.max_bending"),
        ("ACMSPlant", {"initial.xi[7]": 4.5}, "max_bending"),  # starts bent 1 rad past the end stop
        ("ACMSPlant", {"initial.xi_dot[1]": 1e300}, "initial.xi_dot"),  # ran, with an infinite energy
        ("ACMSPlant", {"initial.xi[2]": -1e308}, "initial.xi[1..3]"),
        ("ACMSController", {"nominal.arm.length": math.nan}, "arm.length"),
        ("ACMSReference", {"helix.radius": math.inf}, "radius"),
        ("ACMSReference", {"helix.period": 0.0}, "period"),
        ("ACMSReference", {"helix.period": math.nan}, "period"),
        ("ACMSReference", {"helix.period": 1e-300}, "not finite"),  # degenerate: w^2 overflows
        ("ACMSReference", {"kind": 2, "infinity.arm_period": -1.0}, "arm_period"),
        ("ACMSReference", {"kind": 0, "hover.position[2]": math.nan}, "position"),
    ],
)
def test_refused_initialization_returns_error_and_the_instance_stays_usable(fmus, model, params, name):
    calls = [["a", "new", model, params], ["a", "doStep", 0.0, H], ["a", "getReal", [0]], ["a", "terminate"]]
    results, messages = run(fmus, calls)
    assert results[0] == [OK, ERROR]
    reads_an_integer = model == "ACMSReference"  # its value reference 0 is the Integer kind: getReal refused
    assert results[1][0] == ERROR and results[2][0] == (ERROR if reads_an_integer else OK) and results[3][0] == OK
    assert logged(messages, "initialization refused", name), messages


def test_set_fmu_state_is_all_or_nothing(fmus):
    calls = [
        ["p", "new", "ACMSPlant"],
        ["c", "new", "ACMSController"],
        ["p", "setReal", ["thrust[1]", "tension[1]"], [5.0, 2.0]],
        ["p", "doStep", 0.0, H],
        ["p", "doStep", H, H],
        ["c", "getFMUstate"],
        ["p", "getFMUstate"],
    ]
    # foreign state, garbage bytes, a state with NaN values, NaN internals, invalid parameters
    calls += [
        ["p", "setFMUstate", "c", 0],
        ["p", "deserialize", "not an npz"],
        ["p", "setFMUstate", "p", 1],
        ["p", "tamper", 0, "values", "initial.xi[1]", math.nan],
        ["p", "setFMUstate", "p", 2],
        ["p", "tamper", 0, "a_y", 0, math.nan],
        ["p", "setFMUstate", "p", 3],
        ["p", "tamper", 0, "values", "uav.mass", -1.0],
        ["p", "setFMUstate", "p", 4],
        ["p", "getFMUstate"],
        ["p", "serialize", 0],
        ["p", "serialize", 5],
        ["p", "doStep", 2 * H, H],  # refused: error state
        ["p", "roundTrip", "p", 0],
        ["p", "setFMUstate", "p", 6],
        ["p", "doStep", 2 * H, H],
    ]
    results, messages = run(fmus, calls)
    refused = (7, 9, 11, 13, 15)  # the five setFMUstate calls
    assert [r[0] for r in results[2:19]] == [ERROR if i in refused else OK for i in range(2, 19)]
    assert results[17][1] == results[18][1]  # the state after five refusals is the one before, byte for byte
    assert results[19][0] == ERROR and [r[0] for r in results[20:23]] == [OK, OK, OK]
    for words in (
        ("fmi2SetFMUstate", "not a state of this instance"),
        ("fmi2SetFMUstate", "cannot be read"),
        ("fmi2SetFMUstate", "parameter initial.xi[1] = nan is not finite"),
        ("fmi2SetFMUstate", "internal array y"),
        ("fmi2SetFMUstate", "parameters are refused", "uav.mass"),
    ):
        assert logged(messages, *words), (words, messages)


def test_bounded_work_per_step(fmus):
    calls = [
        ["p", "new", "ACMSPlant"],
        ["p", "doStep", 0.0, 1e6],  # 1e8 sub-steps of 0.01 s
        ["q", "new", "ACMSPlant", {"integrator.max_step": 1e-9}],
        ["q", "doStep", 0.0, H],
        ["d", "new", "ACMSPlant", {"integrator.method": 1, "integrator.max_step": 1e-9}],
        ["d", "doStep", 0.0, H],
        ["e", "new", "ACMSPlant", {"integrator.max_step": 5e-324}],
        ["e", "doStep", 0.0, H],  # ratio overflows
        ["p", "doStep", 0.0, H],
    ]
    results, messages = run(fmus, calls)  # within SECONDS, not 40 minutes
    assert [results[i][0] for i in (1, 3, 5, 7)] == [DISCARD] * 4
    assert results[8][0] == OK  # the refused step left the plant able to take an ordinary one
    for words in (("1000000.0 s", "max_substeps"), ("1e-09", "max_substeps"), ("5e-324", "max_substeps")):
        assert logged(messages, *words), (words, messages)


def test_controller_never_serves_nan_or_stale_commands_silently(fmus):
    thrust = [f"thrust[{i}]" for i in range(1, 9)]
    calls = [
        ["c", "new", "ACMSController"],
        ["c", "setReal", ["xi[3]"], [-1.0]],
        ["c", "getReal", thrust],
        ["c", "setReal", ["xi[1]"], [math.nan]],
        ["c", "getReal", thrust],
        ["c", "doStep", 0.0, H],
        ["c", "setReal", ["xi[1]"], [0.0]],
        ["c", "doStep", 0.0, H],
        ["c", "getReal", thrust],
    ]
    results, messages = run(fmus, calls)
    assert all(math.isfinite(v) and v > 0 for v in results[2][1])
    assert all(math.isnan(v) for v in results[4][1])  # not the previous commands
    assert results[5][0] == DISCARD and results[7][0] == OK and all(math.isfinite(v) for v in results[8][1])
    assert logged(messages, "outputs are NaN", "xi") and logged(messages, "refused", "non-finite")
