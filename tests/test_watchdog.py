"""A user's controller code that blocks or raises, in process (acms simulate) and in its
FMU (acms build-controller-fmu, acms cosim --controller-fmu): the run ends by the time
limit or on SIGINT/SIGTERM, at the last good step, with its outputs and the user's
exception in the reason. Every run here is a real ``acms`` process, bounded in time."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from acms_fmu.cli import main
from acms_fmu.model.params import ParameterError
from acms_fmu.sim.output import read_csv
from acms_fmu.sim.scenario import load_scenario

TESTS = Path(__file__).resolve().parent
ACMS = [sys.executable, "-m", "acms_fmu.cli"]
#: a process's start (imports, loading the compiled kernels) and its outputs, besides the
#: limits under test (s): generous for a loaded machine
STARTUP_S = 90.0
GOOD_UPDATES = 3  # plugin_controllers.FailingAfter's default: the rows recorded before it fails
PLOTS = ("path3d", "states", "errors", "thrusts", "tensions")


def _acms(args, timeout):
    """Run acms in tests/ (where plugin_controllers is found); (completed process, seconds)."""
    t0 = time.monotonic()
    done = subprocess.run(ACMS + args, cwd=TESTS, capture_output=True, text=True, timeout=timeout)
    return done, time.monotonic() - t0


def _wait_for(proc, text, timeout):
    """Read proc's stderr until a line holds text; the lines read."""
    seen, end = [], time.monotonic() + timeout
    while time.monotonic() < end:
        if select.select([proc.stderr], [], [], 0.5)[0]:
            line = proc.stderr.readline()
            if not line:
                break
            seen.append(line)
            if text in line:
                return seen
    proc.kill()
    raise AssertionError(f"no {text!r} on stderr within {timeout} s: {''.join(seen)}")


#: a stopped run ends (its outputs written) well within its 600 s time limit: the bound
#: is a fifth of it, so that a loaded machine (the suite runs two test processes) passes
STOPPED_WITHIN_S = 120.0


def _stopped_by(sig, args, after_s=2.0, timeout=300.0):
    """Start acms with args, send sig ``after_s`` after stepping began; (return code,
    stderr, seconds from the signal to the end)."""
    proc = subprocess.Popen(ACMS + args, cwd=TESTS, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(proc, "acms: running", STARTUP_S)
        time.sleep(after_s)
        proc.send_signal(sig)
        t0 = time.monotonic()
        _, err = proc.communicate(timeout=timeout)
        return proc.returncode, err, time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _outputs(out, rows):
    """metrics.json of a run that wrote its CSV (``rows`` rows) and its figures."""
    assert len(read_csv(out / "timeseries.csv")["t"]) == rows
    for name in PLOTS:
        assert (out / f"{name}.png").is_file(), name
    return json.loads((out / "metrics.json").read_text())


# --- the scenario key ---------------------------------------------------------------------


@pytest.mark.parametrize("value", ["0", "-1", "inf", "nan", "true", '"ten"'])
def test_the_time_limit_is_refused_by_its_key(value):
    with pytest.raises(ParameterError, match="controller.time_limit"):
        load_scenario("helix", [f"controller.time_limit={value}"])


def test_a_normal_run_says_nothing_new():
    """The built-in controller runs no user code: its scenario shows no time_limit."""
    assert "time_limit" not in load_scenario("helix").to_toml()
    s = load_scenario("helix", ["controller.class=plugin_controllers:CountingController", "controller.time_limit=2.5"])
    assert s.controller_time_limit == 2.5 and "time_limit = 2.5" in s.to_toml()


# --- the watchdog itself -----------------------------------------------------------------------


def test_numbas_compile_time_is_not_counted():
    """A first call that compiles (a controller on this package's kernels, on a fresh
    machine) is not a blocked one; sleeping as long is."""
    import numba

    from acms_fmu.control.watchdog import UserCodeTimedOut, Watchdog

    @numba.njit(cache=False)
    def fresh(x):  # compiled at its first call: longer than the limit
        return np.sum(np.sin(np.arange(x)) ** 2)

    watchdog = Watchdog(0.05, "limit")
    assert watchdog.call("fresh", fresh, 10) == pytest.approx(np.sum(np.sin(np.arange(10)) ** 2))
    with pytest.raises(UserCodeTimedOut, match="sleep did not return within limit = 0.05 s"):
        watchdog.call("sleep", time.sleep, 1.0)
    assert watchdog.call("after", lambda: 1) == 1  # a new worker for the next call


def test_an_idle_worker_ends_with_its_watchdog():
    """A campaign builds a controller per run: no thread is left per run."""
    import gc
    import threading

    from acms_fmu.control.watchdog import Watchdog

    before = threading.active_count()
    for _ in range(20):
        Watchdog(1.0).call("abs", abs, -1)
    gc.collect()
    end = time.monotonic() + 10.0
    while threading.active_count() > before and time.monotonic() < end:
        time.sleep(0.05)
    assert threading.active_count() <= before


# --- in process: acms simulate --------------------------------------------------------------


def test_a_blocking_update_in_process_ends_by_the_time_limit(tmp_path):
    out = tmp_path / "run"
    done, seconds = _acms(
        [
            "simulate",
            "helix",
            "--duration",
            "1",
            "--controller",
            "plugin_controllers:Stalling",
            "--set",
            "controller.time_limit=1",
            "--out",
            str(out),
            "--quiet",
            "--no-replay",
        ],
        timeout=STARTUP_S + 30,
    )
    assert done.returncode == 3, done.stderr
    m = _outputs(out, GOOD_UPDATES)
    assert m["status"] == "diverged" and m["time_reached_s"] == pytest.approx(0.02)
    assert m["reason"] == "controller.class: Stalling.update() did not return within controller.time_limit = 1 s"
    assert m["reason"] in done.stderr
    # where it was stuck: the user's frames
    assert m["traceback"].startswith("Where it was when given up") and "time.sleep(3600)" in m["traceback"]
    assert "_serve" not in m["traceback"]


def test_a_raising_update_in_process_reports_the_users_exception(tmp_path):
    out = tmp_path / "run"
    done, _ = _acms(
        [
            "simulate",
            "helix",
            "--duration",
            "1",
            "--controller",
            "plugin_controllers:Raising",
            "--out",
            str(out),
            "--quiet",
            "--no-replay",
        ],
        timeout=STARTUP_S + 30,
    )
    assert done.returncode == 3, done.stderr
    m = _outputs(out, GOOD_UPDATES)
    assert m["reason"] == "controller.class: Raising.update() raised ZeroDivisionError: float division by zero"
    assert "return 1.0 / 0.0" in m["traceback"] and "return 1.0 / 0.0" in done.stderr  # the user's line


@pytest.mark.parametrize("sig, code, name", [(signal.SIGTERM, 143, "SIGTERM"), (signal.SIGINT, 130, "SIGINT")])
def test_a_signal_stops_a_blocking_update_in_process(tmp_path, sig, code, name):
    out = tmp_path / "run"
    returncode, err, seconds = _stopped_by(
        sig,
        [
            "simulate",
            "helix",
            "--duration",
            "1",
            "--controller",
            "plugin_controllers:Stalling",
            "--set",
            "controller.time_limit=600",
            "--out",
            str(out),
            "--no-replay",
        ],
    )
    assert returncode == code, err
    m = _outputs(out, GOOD_UPDATES)
    assert m["status"] == "interrupted" and m["reason"].startswith(name)
    # the outputs' time (a few s; tens on a loaded machine): the 600 s limit is not waited for
    assert seconds < STOPPED_WITHIN_S


# --- in its FMU: acms build-controller-fmu, acms cosim --controller-fmu ----------------------


@pytest.fixture(scope="module")
def failing_fmus(tmp_path_factory):
    """The FMUs of plugin_controllers.Stalling and .Raising (the build's check passes:
    their first updates are good)."""
    d = tmp_path_factory.mktemp("failing")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(TESTS)
        for name in ("Stalling", "Raising"):
            assert main(["build-controller-fmu", f"plugin_controllers:{name}", "--out", str(d / f"{name}.fmu")]) == 0
    return d


def _cosim(fmus, controller_fmu, out, *sets):
    args = [
        "cosim",
        "helix",
        "--fmus",
        str(fmus),
        "--duration",
        "1",
        "--controller-fmu",
        str(controller_fmu),
        "--out",
        str(out),
        "--no-replay",
    ]
    for s in sets:
        args += ["--set", s]
    return args


def test_a_raising_update_in_its_fmu_reaches_the_reason(fmus, failing_fmus, tmp_path):
    out = tmp_path / "run"
    done, _ = _acms(_cosim(fmus, failing_fmus / "Raising.fmu", out) + ["--quiet"], timeout=STARTUP_S + 30)
    assert done.returncode == 3, done.stderr
    # the controller FMU runs the update when its outputs are read: the read at t = 0.03 s is
    # refused with fmi2Error (FMI 2.0), and the rows are those before it
    m = _outputs(out, GOOD_UPDATES)
    assert m["status"] == "diverged" and m["time_reached_s"] == pytest.approx(0.02)
    assert m["reason"].startswith("controller: fmi2GetReal failed at t = 0.03 s: ")
    assert m["reason"].endswith("Raising.update() raised ZeroDivisionError: float division by zero")
    assert "return 1.0 / 0.0" in m["traceback"] and "return 1.0 / 0.0" in done.stderr


def test_a_blocking_update_in_its_fmu_ends_by_the_time_limit(fmus, failing_fmus, tmp_path):
    out = tmp_path / "run"
    done, seconds = _acms(
        _cosim(fmus, failing_fmus / "Stalling.fmu", out, "controller.time_limit=1") + ["--quiet"],
        timeout=STARTUP_S + 30,
    )
    assert done.returncode == 3, done.stderr
    m = _outputs(out, GOOD_UPDATES)  # the read at t = 0.03 s, which runs the update, is refused
    assert m["status"] == "diverged" and m["time_reached_s"] == pytest.approx(0.02)
    assert m["reason"].endswith("Stalling.update() did not return within time_limit (controller.time_limit) = 1 s")
    assert "time.sleep(3600)" in m["traceback"]  # where it was stuck, from the FMU's log
    assert (out / "ACMS.ssp").is_file()


def test_a_signal_stops_a_blocking_update_in_its_fmu(fmus, failing_fmus, tmp_path):
    """The FMU waits out its limit (600 s) in the master's thread: the master's guard
    writes the outputs GRACE_S after SIGTERM and ends the process."""
    from acms_fmu.cosim.deadline import GRACE_S

    out = tmp_path / "run"
    returncode, err, seconds = _stopped_by(
        signal.SIGTERM, _cosim(fmus, failing_fmus / "Stalling.fmu", out, "controller.time_limit=600")
    )
    assert returncode == 143, err
    m = _outputs(out, GOOD_UPDATES)  # the exchange at 0.03 s, which read the controller's outputs, did not return
    assert m["status"] == "interrupted" and m["time_reached_s"] == pytest.approx(0.02)
    assert m["reason"] == "SIGTERM; the exchange of values from t = 0.03 s had not returned 2 s after it"
    assert GRACE_S <= seconds < GRACE_S + STOPPED_WITHIN_S
    assert (out / "ACMS.ssp").is_file()


def test_a_blocking_constructor_fails_the_build_by_the_time_limit(tmp_path):
    fmu = tmp_path / "c.fmu"
    done, seconds = _acms(
        ["build-controller-fmu", "plugin_controllers:StallingConstructor", "--out", str(fmu), "--time-limit", "1"],
        timeout=STARTUP_S + 30,
    )
    assert done.returncode == 2, done.stderr
    assert (
        "CONTROLLER: plugin_controllers.StallingConstructor(nominal, **{}) did not return within --time-limit = 1 s"
    ) in done.stderr
    assert not fmu.exists()


# --- the master's guard on its own ----------------------------------------------------------

GUARDED = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from acms_fmu.cosim.deadline import CallGuard

    def rescue(status, reason):
        Path(sys.argv[1]).write_text(f"{status}: {reason}")
        return 7

    with CallGuard(float(sys.argv[2]), rescue) as guard:
        guard.calling("a call", 1.5)
        time.sleep(float(sys.argv[3]))  # the call
        guard.returned()
    print("returned")
""")


@pytest.mark.parametrize("call_s, code", [(60.0, 7), (0.1, 0)], ids=["hangs", "returns"])
def test_the_guard_gives_up_a_call_past_its_deadline(tmp_path, call_s, code):
    note = tmp_path / "rescued"
    done = subprocess.run(
        [sys.executable, "-c", GUARDED, str(note), "0.5", str(call_s)],
        capture_output=True,
        text=True,
        timeout=30,
        env={**os.environ, "PYTHONPATH": str(TESTS.parent)},
    )
    assert done.returncode == code, done.stderr
    if code:
        assert note.read_text() == "diverged: a call from t = 1.5 s did not return within 0.5 s"
        assert "returned" not in done.stdout
    else:
        assert not note.exists() and "returned" in done.stdout
