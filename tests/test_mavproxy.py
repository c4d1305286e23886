"""MAVProxy, headless, against `acms bridge gcs` on 127.0.0.1 (issue 9).

MAVProxy runs from its own environment, .venv-mavproxy, which `make test` creates
(tests/mavproxy-requirements.txt). What MAVProxy 1.8.74 does, read in its source:
- MAVProxy/mavproxy.py, process_master: one recv per datagram, and a 0.1 s sleep on an
  empty one; master_callback writes each message handled to mav.tlog with the wall-clock
  time (usec) at which it handled it: the tlog shows what MAVProxy saw and when.
- MAVProxy/modules/mavproxy_param.py: fetches the list (trying MAVLink FTP first, then
  PARAM_REQUEST_LIST), prints "Received N parameters", saves mav.parm; `param fetch NAME`
  sends PARAM_REQUEST_READ by name and prints "NAME = value".
- MAVProxy/modules/lib/mission_item_protocol.py: `wp list` sends MISSION_REQUEST_LIST and
  prints "Requesting N waypoints" on MISSION_COUNT.
- MAVProxy/modules/mavproxy_misc.py: `repeat add PERIOD CMD` runs a command periodically
  (the only way to type commands into --non-interactive MAVProxy after it connected).
"""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from acms_fmu.bridge.gcs import STREAM_RATES_HZ
from test_bridge_gcs import free_udp_port

MAVPROXY = Path(__file__).resolve().parents[1] / ".venv-mavproxy" / "bin" / "mavproxy.py"
WINDOW_S = 10.0
SETTLE_S = 3.0  # the window starts this long after the first heartbeat
TAIL_S = 1.0  # MAVProxy runs on this long after the window
CONNECT_TIMEOUT_S = 60.0  # both programs start and MAVProxy logs a first heartbeat (a loaded machine is slow)
MAX_LAG_SPREAD_S = 0.5


def stop(process, timeout=10.0) -> str:
    """Ctrl-C, as a user stops either program, then its output; killed if it hangs."""
    process.send_signal(signal.SIGINT)
    try:
        return process.communicate(timeout=timeout)[0]
    except subprocess.TimeoutExpired:
        process.kill()
        return process.communicate()[0]


@pytest.fixture(scope="module")
def mavproxy_run(fmus, tmp_path_factory):
    if not MAVPROXY.is_file():
        message = f"{MAVPROXY} missing: `make test` installs it (tests/mavproxy-requirements.txt)"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    state = tmp_path_factory.mktemp("mavproxy")
    port = free_udp_port()
    bridge = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "acms_fmu.cli",
            "bridge",
            "gcs",
            "--udp",
            f"127.0.0.1:{port}",
            "--fmu",
            str(fmus / "ACMSPlant.fmu"),
            "--duration",
            str(CONNECT_TIMEOUT_S + SETTLE_S + WINDOW_S + 10),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    commands = "repeat add 2 wp list;repeat add 2 param fetch ACMS_MASS"
    proxy = subprocess.Popen(
        [
            str(MAVPROXY),
            f"--master=udpin:127.0.0.1:{port}",
            "--non-interactive",
            f"--state-basedir={state}",
            f"--cmd={commands}",
        ],
        cwd=state,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        # the window is timed from MAVProxy's first heartbeat, however long the start took
        deadline = time.monotonic() + CONNECT_TIMEOUT_S
        while (
            not first_heartbeat(state / "mav.tlog")
            and time.monotonic() < deadline
            and proxy.poll() is None
            and bridge.poll() is None
        ):
            time.sleep(0.2)
        time.sleep(SETTLE_S + WINDOW_S + TAIL_S)
    finally:
        out, bridge_out = stop(proxy), stop(bridge)
    return state, out, bridge_out


def first_heartbeat(path) -> bool:
    """Whether the (growing) tlog already holds a heartbeat of vehicle 1."""
    # (mavutil takes a path that does not exist for a serial port)
    return path.is_file() and any(m.get_type() == "HEARTBEAT" for _, m in tlog_messages(path))


def tlog_messages(path):
    """(MAVProxy's wall-clock time in s, message) for each message of vehicle 1 in a tlog."""
    log = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    while (m := log.recv_match()) is not None:
        if m.get_srcSystem() == 1 and m.get_type() != "BAD_DATA":
            out.append((m._timestamp, m))
    return out


def test_mavproxy_sees_heartbeat_and_attitude_in_real_time(mavproxy_run):
    state, out, bridge_out = mavproxy_run
    messages = tlog_messages(state / "mav.tlog")
    heartbeats = [t for t, m in messages if m.get_type() == "HEARTBEAT"]
    assert heartbeats, f"MAVProxy saw no heartbeat:\n{out}\n{bridge_out}"
    start = heartbeats[0] + SETTLE_S
    end = start + WINDOW_S
    assert messages[-1][0] >= end, "the run is shorter than the window"
    in_window = [(t, m) for t, m in messages if start <= t < end]
    n_heartbeat = sum(m.get_type() == "HEARTBEAT" for _, m in in_window)
    attitude = [(t, m.time_boot_ms * 1e-3) for t, m in in_window if m.get_type() == "ATTITUDE"]
    print(f"MAVProxy in {WINDOW_S:g} s: {n_heartbeat} HEARTBEAT, {len(attitude)} ATTITUDE")
    assert abs(n_heartbeat - STREAM_RATES_HZ["HEARTBEAT"] * WINDOW_S) <= 1
    assert len(attitude) == pytest.approx(STREAM_RATES_HZ["ATTITUDE"] * WINDOW_S, rel=0.1)
    # in real time: the vehicle's clock, as MAVProxy handled its messages, keeps pace with
    # MAVProxy's wall clock (a MAVProxy that falls behind sees the vehicle's time lag more
    # and more: 15 s after 26 s with empty datagrams); the bound leaves room for a loaded
    # machine
    lags = [t - boot for t, boot in attitude]
    print(f"ATTITUDE lag spread over the window: {1e3 * (max(lags) - min(lags)):.1f} ms")
    assert max(lags) - min(lags) < MAX_LAG_SPREAD_S


def test_mavproxy_lists_and_reads_parameters_and_missions(mavproxy_run):
    state, out, _ = mavproxy_run
    names = ["ACMS_MASS", "ACMS_ARM_LEN", "ACMS_T_MAX", "ACMS_F_MAX", "ACMS_SP_TIMEOUT", "ACMS_SPEED"]
    assert f"Received {len(names)} parameters" in out, out
    saved = dict(line.split()[:2] for line in (state / "mav.parm").read_text().splitlines() if line.strip())
    assert sorted(saved) == sorted(names)
    assert float(saved["ACMS_ARM_LEN"]) == pytest.approx(0.5)
    read = re.search(r"^ACMS_MASS = ([0-9.]+)$", out, re.MULTILINE)  # PARAM_REQUEST_READ by name, answered
    assert read and float(read.group(1)) == pytest.approx(float(saved["ACMS_MASS"]), rel=1e-6)
    assert "Requesting 0 waypoints" in out  # `wp list`: MISSION_COUNT 0, an empty mission


def test_mavproxy_sees_no_fence_breach(mavproxy_run):
    """MAVProxy 1.8.74's fence module says "fence breach" on the first SYS_STATUS whose
    geofence health bit is clear, whether a fence is present or not
    (MAVProxy/modules/mavproxy_fence.py, handle_sys_status: self.healthy starts True). The
    vehicle has no fence: not present, not enabled, healthy."""
    _, out, _ = mavproxy_run
    assert "Received" in out and "fence breach" not in out, out
