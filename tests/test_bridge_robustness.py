"""Both bridges survive what a peer sends and what the vehicle does (issue 11, items 8 and
9): hostile command parameters, telemetry beyond its integer types, a step the plant
refuses, a client that never reads, a truncated datagram, Ctrl-C right after a disconnect.
Everything on 127.0.0.1, every wait bounded; where a crash would end the process, the
bridge runs in one of its own."""

import logging
import math
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from acms_fmu.bridge.gcs import GCSLink
from acms_fmu.model.params import ACMSParams
from acms_fmu.bridge.wire import FLOAT32_MAX, INTEGER_RANGES, parse_datagram, saturate
from px4_standin import N_SIM_OUTPUTS, PX4StandIn
from test_bridge_gcs import Peer, Running as RunningLink
from test_bridge_px4 import AIRFRAME, STEP_US, Running

REPO = Path(__file__).resolve().parents[1]
INT16_MIN, INT16_MAX = INTEGER_RANGES["int16_t"]
# tendon 1 at its maximum, the others slack, no thrust: with the arm's end stop off
# (UNSTOPPED) the pull from rest winds the arm 1 rad past arm.max_bending within 0.4 s
# and the plant refuses that step (its bending guard: acms_fmu/model/plant.py)
FULL_PULL = [0.0] * 8 + [1.0, -1.0, -1.0] + [0.0] * 5
UNSTOPPED = ACMSParams().replace(**{"arm.stop_stiffness": 0.0})
FULL_THROTTLE = [1.0] * 8 + [-1.0] * 3 + [0.0] * 5  # tendons slack
# at most this many steps of full throttle in free flight pass int16's 327 m/s in cm/s:
# about 21 m/s^2 up, 4 ms a step (about 3900 steps)
MAX_STEPS_TO_INT16_SPEED = 6000
GPS_PERIOD_STEPS = 30  # HIL_GPS at 10 Hz: at least one in 0.12 s


def test_saturate_fits_every_field_to_its_type():
    mav = mavlink.MAVLink(None)
    m = mavlink.MAVLink_global_position_int_message(
        math.nan, 1e30, -1e30, math.inf, -math.inf, 40000.7, -40000, math.nan, 1e9
    )
    saturate(m)
    assert (m.time_boot_ms, m.lat, m.lon, m.alt, m.relative_alt) == (0, 2**31 - 1, -(2**31), 2**31 - 1, -(2**31))
    assert (m.vx, m.vy, m.vz, m.hdg) == (INT16_MAX, INT16_MIN, 0, 2**16 - 1)
    m.pack(mav)  # struct accepts every field
    q = saturate(
        mavlink.MAVLink_attitude_quaternion_message(
            2**40, math.nan, 1e39, -1e39, 1.0, 0, 0, 0, [1e39, math.nan, 0.0, -math.inf]
        )
    )
    assert q.time_boot_ms == 2**32 - 1 and math.isnan(q.q1) and (q.q2, q.q3) == (FLOAT32_MAX, -FLOAT32_MAX)
    assert q.repr_offset_q[0] == FLOAT32_MAX and math.isnan(q.repr_offset_q[1]) and q.repr_offset_q[3] == -FLOAT32_MAX
    q.pack(mav)
    assert saturate(mavlink.MAVLink_system_time_message(2**64 + 5, 3)).time_unix_usec == 2**64 - 1  # exact ints


def test_each_datagram_is_parsed_on_its_own():
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = mav.param_request_list_encode(1, 1).pack(mav)
    cut = parse_datagram(frame[:-3])
    assert [m.get_type() for m in cut] == ["BAD_DATA"]
    assert [m.get_type() for m in parse_datagram(frame)] == ["PARAM_REQUEST_LIST"]


# --- the PX4 link ---------------------------------------------------------------------
@pytest.mark.parametrize(
    "param1, param2",
    [
        (math.nan, 5000),
        (115, math.nan),
        (math.inf, 5000),
        (115, math.inf),
        (115, 0.1),
        (115, -1e30),
        (1e30, 1.0),
        (-115, 5000),
    ],
)
def test_px4_survives_hostile_message_intervals(fmus, param1, param2):
    run = Running(fmus)
    try:
        px4 = PX4StandIn(run.bridge.port, AIRFRAME)
        px4.start_lockstep()
        px4.send(
            px4.mav.command_long_encode(0, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, param1, param2, 0, 0, 0, 0, 0)
        )
        times = [m.time_usec for m in px4.fly(20)]
        assert np.all(np.diff(times) == STEP_US) and run.thread.is_alive()
        assert run.bridge.stats.handler_errors == 0
        px4.close()
    finally:
        run.close()


def test_px4_stops_the_sensors_of_a_refused_step_and_resumes_them_on_reboot(fmus, caplog):
    """A step the plant cannot compute stops the sensors: every HIL_SENSOR after it carries
    PX4's clock only (fields_updated 0, lockstep going on), and no HIL_GPS, ground truth or
    state vector follows, so PX4 sees its sensors time out instead of integrating the last
    step's motion; the log says why, once. A reboot resets the plant and the sensors resume
    from a sane state (at rest, straight arm)."""
    run = Running(fmus, ground=False, params=UNSTOPPED)
    b = run.bridge
    try:
        px4 = PX4StandIn(b.port, AIRFRAME)
        px4.start_lockstep()
        with caplog.at_level(logging.ERROR, logger="acms.bridge"):
            for _ in range(250):  # 1 s
                sensor = px4.cycle(FULL_PULL)
                if b.plant.refusal is not None:
                    break
            assert b.plant.refusal is not None and "past its end stop" in b.plant.refusal
            assert sensor.fields_updated == 0  # the refused step's own HIL_SENSOR already
            px4.queue.clear()
            ticks = [px4.cycle(FULL_PULL) for _ in range(3 * GPS_PERIOD_STEPS)]  # 0.36 s: GPS was due 3 times
        assert [m.fields_updated for m in ticks] == [0] * len(ticks)
        assert np.all(np.diff([m.time_usec for m in ticks]) == STEP_US)  # PX4's clock goes on
        assert [m.get_type() for m in px4.queue] == []  # no HIL_GPS, HIL_STATE_QUATERNION, DEBUG_VECT
        stopped = [r for r in caplog.records if "sensors stopped" in r.getMessage()]
        assert len(stopped) == 1 and "past its end stop" in stopped[0].getMessage()
        px4.send(px4.mav.command_long_encode(0, 0, mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 1, 0, 0, 0, 0, 0, 0))
        px4.cycle([0.0] * N_SIM_OUTPUTS, armed=False)
        assert b.plant.refusal is None and b.plant.time <= 2 * STEP_US * 1e-6  # stepping again from the start
        resumed = [px4.cycle([0.0] * N_SIM_OUTPUTS, armed=False) for _ in range(GPS_PERIOD_STEPS)]
        assert all(m.fields_updated & 0x3F == 0x3F for m in resumed)  # accelerometer and gyroscope again
        assert px4.latest("HIL_GPS") is not None
        gyro = np.array([[m.xgyro, m.ygyro, m.zgyro] for m in resumed])
        assert np.abs(gyro).max() < 0.05  # noise only: the vehicle is at rest again
        assert np.all(b.plant.xi[6:8] == 0) and run.thread.is_alive()
        px4.close()
    finally:
        run.close()


def test_px4_saturates_a_climb_beyond_int16(fmus):
    run = Running(fmus, ground=False, state_vectors=False)
    try:
        px4 = PX4StandIn(run.bridge.port, AIRFRAME)
        px4.start_lockstep()
        for _ in range(MAX_STEPS_TO_INT16_SPEED):
            px4.cycle(FULL_THROTTLE)
            if run.bridge.plant.velocity[2] * 100 > INT16_MAX:  # cm/s up, beyond int16
                break
        assert run.bridge.plant.velocity[2] * 100 > INT16_MAX
        for _ in range(GPS_PERIOD_STEPS):
            px4.cycle(FULL_THROTTLE)
        assert px4.latest("HIL_GPS").vd == INT16_MIN  # climbing: down velocity saturated
        assert px4.latest("HIL_STATE_QUATERNION").vz == INT16_MIN
        assert run.thread.is_alive() and run.bridge.stats.handler_errors == 0
        px4.close()
    finally:
        run.close()


def test_px4_drops_a_client_that_never_reads(fmus):
    """The bridge free-runs into a client that reads nothing: after the send timeout it drops
    it and serves the next one (before, sendall blocked for ever and no stop could end it)."""
    run = Running(fmus)
    try:
        silent = socket.socket()
        silent.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # fills in seconds
        silent.connect(("127.0.0.1", run.bridge.port))
        deadline = time.monotonic() + 120
        while run.bridge.stats.connections < 1 or run.bridge.plant.time == 0.0:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        px4 = None
        while time.monotonic() < deadline:
            try:
                px4 = PX4StandIn(run.bridge.port, AIRFRAME, timeout=1.0)
                px4.start_lockstep()
                break
            except (AssertionError, OSError):
                px4 = None  # still sending to the silent client: try again
        assert px4 is not None, "the bridge never served the next client"
        assert run.bridge.stats.connections >= 2  # the silent one, then (after retries) this one
        times = [m.time_usec for m in px4.fly(10)]
        assert np.all(np.diff(times) == STEP_US)
        px4.close()
        silent.close()
    finally:
        run.close()


def test_ctrl_c_right_after_a_disconnect_exits_cleanly(fmus):
    """Ctrl-C while the bridge resets after PX4 left (it closed the plant twice: SIGSEGV).
    The lockstep timeout is longer than the stand-in's wait for the free-run to drain."""
    for delay_s in (0.0, 0.03):
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "acms_fmu.cli",
                "bridge",
                "px4",
                "--port",
                "0",
                "--fmu",
                str(fmus / "ACMSPlant.fmu"),
                "--lockstep-timeout",
                "1.0",
            ],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        try:
            port = None
            for line in proc.stdout:
                if "waiting for PX4 on" in line:
                    port = int(line.rsplit(":", 1)[1])
                    break
            assert port, "the bridge did not start"
            px4 = PX4StandIn(port, AIRFRAME)
            px4.start_lockstep()
            px4.fly(5)
            px4.close()
            time.sleep(delay_s)
            proc.send_signal(signal.SIGINT)
            out, _ = proc.communicate(timeout=60)
        finally:
            proc.kill()
        assert proc.returncode == 0, f"exit {proc.returncode} after {delay_s} s:\n{out[-2000:]}"
        assert "steps" in out  # the summary line


# --- the ground-station link ----------------------------------------------------------
def linked(fmus, **kwargs):
    peer = Peer()
    run = RunningLink(GCSLink(fmus / "ACMSPlant.fmu", target=("127.0.0.1", peer.port), **kwargs))
    assert peer.wait("HEARTBEAT") is not None
    return run, peer


def test_gcs_answers_the_datagram_after_a_truncated_one(fmus):
    run, peer = linked(fmus)
    try:
        other = Peer()  # any sender: the truncated frame comes from someone else
        other.remote = peer.remote
        frame = peer.mav.param_request_list_encode(1, 1).pack(peer.mav)
        other.raw(frame[:-5])
        peer.send(peer.mav.param_request_list_encode(1, 1))
        assert peer.wait("PARAM_VALUE", 2.0) is not None, "the valid request was swallowed"
        assert run.link.stats.bad_data >= 1
    finally:
        run.close()


def test_gcs_ignores_commands_addressed_to_others(fmus):
    run, peer = linked(fmus)
    try:
        peer.send(peer.mav.command_long_encode(7, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        assert peer.wait("COMMAND_ACK", 0.5) is None and not run.link.armed
    finally:
        run.close()


def test_gcs_holds_a_refused_step_and_resets_on_reboot(fmus):
    """docs/px4.md's tendon command (1, -1, -1) with the arm's end stop off: the step that
    winds it 1 rad past its limit is refused; the ground station is told (STATUSTEXT, an
    EMERGENCY heartbeat, no sensor healthy in SYS_STATUS) until a reboot resets it."""
    run, peer = linked(fmus, ground=False, speed=0.0, params=UNSTOPPED)
    link = run.link
    try:
        ack, _ = peer.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        ack, _ = peer.command(mavlink.MAV_CMD_DO_SET_ACTUATOR, 1.0, -1.0, -1.0, math.nan, math.nan, math.nan, 0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        deadline = time.monotonic() + 30
        text = None
        while text is None and time.monotonic() < deadline:
            peer.send(peer.mav.hil_actuator_controls_encode(0, FULL_PULL, 128, 0))
            text = peer.wait("STATUSTEXT", 0.05)
        assert text is not None and "refused" in text.text and text.severity == mavlink.MAV_SEVERITY_ERROR
        assert peer.wait("HEARTBEAT", 3.0, lambda m: m.system_status == mavlink.MAV_STATE_EMERGENCY)
        assert peer.wait(
            "SYS_STATUS", 3.0, lambda m: m.onboard_control_sensors_health & ~mavlink.MAV_SYS_STATUS_GEOFENCE == 0
        )
        assert run.thread.is_alive() and link.stats.refused_steps > 0
        # held, the vehicle reports no healthy sensor and fails its pre-arm check (not armable)
        status = peer.wait("SYS_STATUS", 3.0)
        assert status.onboard_control_sensors_health & ~mavlink.MAV_SYS_STATUS_GEOFENCE == 0
        ack, _ = peer.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and not link.armed
        ack, _ = peer.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)  # as the pre-arm check says
        assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED and not link.armed
        ack, _ = peer.command(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert peer.wait("HEARTBEAT", 3.0, lambda m: m.system_status == mavlink.MAV_STATE_STANDBY)
        assert link.plant.refusal is None and not link.armed
        status = peer.wait("SYS_STATUS", 3.0)
        assert status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK  # armable again
    finally:
        run.close()


def test_gcs_saturates_a_climb_beyond_int16(fmus):
    run, peer = linked(fmus, ground=False, speed=0.0, setpoint_timeout_s=60.0)
    link = run.link
    try:
        ack, _ = peer.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        peer.send(peer.mav.hil_actuator_controls_encode(0, FULL_THROTTLE, 128, 0))
        deadline = time.monotonic() + 60
        while link.plant.velocity[2] * 100 < 1.05 * INT16_MAX:
            assert time.monotonic() < deadline and run.thread.is_alive()
            time.sleep(0.05)
        gp = peer.wait("GLOBAL_POSITION_INT", 2.0, lambda m: m.vz == INT16_MIN)
        assert gp is not None, "no GLOBAL_POSITION_INT with the climb rate saturated"
        assert run.thread.is_alive() and link.stats.handler_errors == 0
    finally:
        run.close()
