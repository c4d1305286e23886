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


def _stopped_by(sig, args, after_s=2.0, timeout=30.0):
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
    s = load_scenario("helix", ["controller.class=plugin_controllers:CountingController",
                                "controller.time_limit=2.5"])
    assert s.controller_time_limit == 2.5 and "time_limit = 2.5" in s.to_toml()


# --- in process: acms simulate --------------------------------------------------------------

def test_a_blocking_update_in_process_ends_by_the_time_limit(tmp_path):
    out = tmp_path / "run"
    done, seconds = _acms(["simulate", "helix", "--duration", "1", "--controller", "plugin_controllers:Stalling",
                           "--set", "controller.time_limit=1", "--out", str(out), "--quiet", "--no-replay"],
                          timeout=STARTUP_S + 30)
    assert done.returncode == 3, done.stderr
    m = _outputs(out, GOOD_UPDATES)
    assert m["status"] == "diverged" and m["time_reached_s"] == pytest.approx(0.02)
    assert m["reason"] == "controller.class: Stalling.update() did not return within controller.time_limit = 1 s"
    assert m["reason"] in done.stderr


def test_a_raising_update_in_process_reports_the_users_exception(tmp_path):
    out = tmp_path / "run"
    done, _ = _acms(["simulate", "helix", "--duration", "1", "--controller", "plugin_controllers:Raising",
                     "--out", str(out), "--quiet", "--no-replay"], timeout=STARTUP_S + 30)
    assert done.returncode == 3, done.stderr
    m = _outputs(out, GOOD_UPDATES)
    assert m["reason"] == "controller.class: Raising.update() raised ZeroDivisionError: float division by zero"
    assert "return 1.0 / 0.0" in m["traceback"] and "return 1.0 / 0.0" in done.stderr  # the user's line


@pytest.mark.parametrize("sig, code, name", [(signal.SIGTERM, 143, "SIGTERM"), (signal.SIGINT, 130, "SIGINT")])
def test_a_signal_stops_a_blocking_update_in_process(tmp_path, sig, code, name):
    out = tmp_path / "run"
    returncode, err, seconds = _stopped_by(sig, ["simulate", "helix", "--duration", "1", "--controller",
                                                 "plugin_controllers:Stalling", "--set", "controller.time_limit=600",
                                                 "--out", str(out), "--no-replay"])
    assert returncode == code, err
    m = _outputs(out, GOOD_UPDATES)
    assert m["status"] == "interrupted" and m["reason"].startswith(name)
    assert seconds < 20.0  # the outputs' time; the 600 s limit is not waited for
