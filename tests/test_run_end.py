"""Interrupted and diverging runs keep their data (issue 11, item 10).

The signal tests start a real ``acms`` process, wait until it reports that stepping has
begun, send SIGINT or SIGTERM, and then look at what is on disk: the CSV holds every row
up to the time reached, metrics.json says ``interrupted`` with that time, the figures are
there, and the process ended with one line on stderr and 128 + the signal number.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from acms_fmu.cli import main
from acms_fmu.sim.output import Rows, read_csv
from acms_fmu.sim.report import Recorder

ACMS = [sys.executable, "-m", "acms_fmu.cli"]
FIGURES = ("path3d.png", "states.png", "errors.png", "thrusts.png", "tensions.png")


def _interrupt(args, sig, out: Path, after: float = 0.5, timeout: float = 240):
    """Run acms with args, send sig `after` seconds after it reports that stepping began."""
    proc = subprocess.Popen(
        ACMS + args + ["--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    deadline = time.monotonic() + timeout
    err = []
    try:
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line:
                break
            err.append(line)
            if line.startswith("acms: running"):
                break
        assert err and err[-1].startswith("acms: running"), "".join(err)
        time.sleep(after)
        proc.send_signal(sig)
        stdout, rest = proc.communicate(timeout=max(deadline - time.monotonic(), 10))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, stdout, "".join(err) + rest


def _check_partial(out: Path, stderr: str, rc: int, sig, step: float = 0.01, figures=FIGURES):
    assert rc == 128 + sig, stderr
    assert "Traceback" not in stderr
    last = stderr.strip().splitlines()[-1]
    assert " interrupted at t = " in last and ("SIGTERM" if sig == signal.SIGTERM else "SIGINT") in last, stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "interrupted" and m["reason"].startswith("SIGTERM" if sig == signal.SIGTERM else "SIGINT")
    reached = m["time_reached_s"]
    assert 0 < reached < m["duration_s"]
    t = read_csv(out / "timeseries.csv")["t"]
    assert t[-1] == pytest.approx(reached) and len(t) == round(reached / step) + 1  # every row up to then
    assert np.all(np.diff(t) > 0)
    for f in figures:
        assert (out / f).stat().st_size > 10000, f
    return m


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_simulate_interrupted_keeps_its_data(tmp_path, sig):
    rc, stdout, stderr = _interrupt(["simulate", "helix", "--duration", "100000"], sig, tmp_path / "run")
    m = _check_partial(tmp_path / "run", stderr, rc, sig)
    assert m["window_s"][1] == pytest.approx(m["time_reached_s"])  # the metrics cover what was simulated
    assert "wrote" in stdout and (tmp_path / "run" / "scenario.toml").is_file()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_cosim_interrupted_keeps_its_data(tmp_path, fmus, sig):
    rc, stdout, stderr = _interrupt(
        ["cosim", "helix", "--fmus", str(fmus), "--duration", "100000"], sig, tmp_path / "run"
    )
    m = _check_partial(tmp_path / "run", stderr, rc, sig)
    assert m["mode"] == "fmu-gauss-seidel"


def test_demo_interrupted_keeps_its_data(tmp_path):
    # no tension: the open loop hovers (pulled, the uncontrolled UAV flips and diverges after ~10 s)
    rc, _, stderr = _interrupt(["demo", "--duration", "100000", "--tension", "0"], signal.SIGTERM, tmp_path / "run")
    m = _check_partial(tmp_path / "run", stderr, rc, signal.SIGTERM, figures=("openloop.png",))
    assert m["final_q1_rad"] is not None


def test_reproduce_interrupted_keeps_the_runs_so_far(tmp_path):
    rc, _, stderr = _interrupt(["reproduce", "--duration", "100000"], signal.SIGINT, tmp_path / "rep")
    run = tmp_path / "rep" / "helix-nominal"
    _check_partial(run, stderr, rc, signal.SIGINT)
    summary = (tmp_path / "rep" / "summary.md").read_text()
    assert "| helix-nominal |" in summary and "Not completed: helix-nominal interrupted at t = " in summary
    assert not (tmp_path / "rep" / "helix-uncertain").exists()  # the series stops at an interruption


# RK4 at 0.1 s is unstable; with the arm's end stop the plant sub-steps within its rate
# (Plant: model.stable_rk4_step), so the stop is off here
DIVERGING = [
    "--set",
    "step=0.1",
    "--set",
    "integrator.max_step=0.1",
    "--set",
    "plant.arm.stop_stiffness=0",
    "--duration",
    "20",
]


def test_simulate_diverged_keeps_its_data(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "helix", "--out", str(out), "--quiet"] + DIVERGING) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "helix diverged at t = " in err[0] and str(out) in err[0]
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "diverged" and 0 < m["time_reached_s"] < 20 and m["reason"]
    t = read_csv(out / "timeseries.csv")["t"]
    assert t[-1] == m["time_reached_s"] and len(t) == round(m["time_reached_s"] / 0.1) + 1
    assert all((out / f).is_file() for f in FIGURES)
    from PIL import Image

    assert f"diverged at t = {m['time_reached_s']:g} s" in Image.open(out / "errors.png").text["Title"]


def test_reproduce_summary_names_a_diverged_run():
    from acms_fmu.studies.reproduce import summary_table

    table = summary_table({"helix-nominal": {"status": "diverged", "time_reached_s": 1.5, "reason": "boom"}})
    assert "Not completed: helix-nominal diverged at t = 1.5 s (boom)" in table


def test_records_grow_in_chunks():
    rec = Recorder(8, steps=10**8)  # 1e6 s at 0.01 s: was one 39 GB allocation up front
    assert rec._rows.capacity <= Rows.CHUNK
    n = 3 * Rows.CHUNK + 5
    for k in range(n):
        rec.add(
            k * 0.01,
            np.zeros(8),
            np.zeros(8),
            np.zeros(8),
            np.zeros(3),
            np.full(8, 3.0),
            np.zeros(3),
            np.zeros(8),
            False,
            False,
        )
    tab = rec.table()
    assert rec.k == n and len(tab["t"]) == n and tab["t"][-1] == pytest.approx((n - 1) * 0.01)
    assert np.all(tab["thrust_8"] == 3.0)
    assert rec._rows.capacity < 2 * n


def test_demo_diverged(tmp_path, capsys):
    # a 1e9-fold stiffer arm: its mode is far beyond what RK4 at 10 ms can follow
    p = tmp_path / "p.toml"
    p.write_text("[arm]\nelastic_factor = 1e9\n")
    assert main(["demo", "--out", str(tmp_path / "d"), "--duration", "2", "--params", str(p), "--quiet"]) == 3
    err = capsys.readouterr().err
    assert "demo diverged at t = " in err and len(err.strip().splitlines()) == 1
    m = json.loads((tmp_path / "d" / "metrics.json").read_text())
    assert m["status"] == "diverged" and m["time_reached_s"] < 2
