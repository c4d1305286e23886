"""The ground-station link against real clients on 127.0.0.1: MAVSDK (telemetry) and a
pymavlink peer (setpoints, commands, parameters, garbage). Every wait is bounded."""
import asyncio
import math
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from acms_fmu.frames import euler_enu_flu_to_ned_frd
from acms_fmu.sensors import SensorParams
from bridge.gcs import GCSLink


def free_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Running:
    def __init__(self, link):
        self.link, self.stop = link, threading.Event()
        self.thread = threading.Thread(target=link.run, args=(self.stop,), daemon=True)
        self.thread.start()

    def close(self):
        self.stop.set()
        self.thread.join(5)
        self.link.close()


XI0 = np.array([3.0, -2.0, 50.0, 0.1, -0.05, 0.3, 0.0, 0.0])  # falls freely: attitude stays


def test_mavsdk_reads_position_and_attitude(fmus):
    mavsdk = pytest.importorskip("mavsdk.asyncio")
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    port = free_udp_port()

    async def read():
        drone = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
        await drone.add_any_connection(f"udpin://127.0.0.1:{port}")
        run = Running(GCSLink(fmus / "ACMSPlant.fmu", target=("127.0.0.1", port), ground=False, initial_xi=XI0))
        try:
            system = await drone.first_autopilot(timeout_s=10.0)
            assert system is not None, "MAVSDK did not discover the vehicle"
            tel = TelemetryAsync(system)
            pos = await asyncio.wait_for(tel.subscribe_position().__anext__(), 10)
            att = await asyncio.wait_for(tel.subscribe_attitude_euler().__anext__(), 10)
            return pos, att
        finally:
            run.close()

    pos, att = asyncio.run(read())
    home = SensorParams()
    assert pos.latitude_deg == pytest.approx(home.home_lat_deg + math.degrees(-2.0 / 6371000.0), abs=2e-7)
    assert pos.longitude_deg == pytest.approx(
        home.home_lon_deg + math.degrees(3.0 / (6371000.0 * math.cos(math.radians(home.home_lat_deg)))), abs=2e-7)
    roll, pitch, yaw = (math.degrees(a) for a in euler_enu_flu_to_ned_frd(*XI0[3:6]))
    assert att.roll_deg == pytest.approx(roll, abs=1e-3)
    assert att.pitch_deg == pytest.approx(pitch, abs=1e-3)
    assert att.yaw_deg == pytest.approx(yaw, abs=1e-3)


class Peer:
    """A raw MAVLink ground station on UDP."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.remote = None

    def wait(self, kind, timeout=5.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.sock.settimeout(max(0.01, end - time.monotonic()))
            try:
                data, self.remote = self.sock.recvfrom(65536)
            except socket.timeout:
                return None
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() == kind:
                    return m
        return None

    def send(self, msg):
        self.sock.sendto(msg.pack(self.mav), self.remote)

    def raw(self, data):
        self.sock.sendto(data, self.remote)


@pytest.fixture()
def linked(fmus):
    peer = Peer()
    run = Running(GCSLink(fmus / "ACMSPlant.fmu", target=("127.0.0.1", peer.port)))
    assert peer.wait("HEARTBEAT") is not None
    yield run.link, peer
    run.close()


def test_heartbeat_params_and_arm_telemetry(linked):
    link, peer = linked
    hb = peer.wait("HEARTBEAT")
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_GENERIC and hb.get_srcComponent() == 1
    peer.send(peer.mav.param_request_list_encode(1, 1))
    first = peer.wait("PARAM_VALUE")
    assert first is not None and first.param_count == 4
    q1 = peer.wait("NAMED_VALUE_FLOAT")
    assert q1 is not None and q1.name in ("ARM_Q1", "ARM_Q2")
    tip = peer.wait("DEBUG_VECT")
    assert tip.name == "ARM_TIP" and tip.z == pytest.approx(-(link.plant.position[2] - 0.5), abs=0.05)


def test_setpoints_commands_and_timeout(linked):
    link, peer = linked
    u = 0.9
    peer.send(peer.mav.hil_actuator_controls_encode(0, [u] * 8 + [0.0] * 8, 128, 0))
    deadline = time.monotonic() + 3
    while link.stats.setpoints == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert np.allclose(link.thrusts, link.mapping.max_thrust * u**2)
    # the setpoint is not refreshed: after the timeout the rotors fall back to zero
    deadline = time.monotonic() + 3
    while link.stats.timeouts == 0 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert link.stats.timeouts >= 1 and not np.any(link.thrusts)
    # tendons by MAV_CMD_DO_SET_ACTUATOR, acknowledged; NaN leaves a value unchanged
    peer.send(peer.mav.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_ACTUATOR, 0, 0.2, float("nan"), 0.5, 0, 0, 0, 0))
    ack = peer.wait("COMMAND_ACK")
    assert ack.command == mavlink.MAV_CMD_DO_SET_ACTUATOR and ack.result == mavlink.MAV_RESULT_ACCEPTED
    np.testing.assert_allclose(link.tensions, [0.2 * 50.0, 0.0, 0.5 * 50.0])
    # the legacy SET_ACTUATOR_CONTROL_TARGET drives the rotors too
    peer.send(peer.mav.set_actuator_control_target_encode(0, 0, 1, 1, [0.5] * 8))
    deadline = time.monotonic() + 3
    while not np.any(link.thrusts) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert np.allclose(link.thrusts, link.mapping.max_thrust * 0.25)


def test_garbage_floods_and_foreign_ids_do_not_stop_the_link(linked):
    link, peer = linked
    rng = np.random.default_rng(3)
    for _ in range(300):  # a flood of noise and truncated frames
        peer.raw(bytes(rng.integers(0, 256, int(rng.integers(1, 400)), dtype=np.uint8)))
    frame = peer.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(peer.mav)
    for k in range(1, len(frame)):
        peer.raw(frame[:k])
    stranger = mavlink.MAVLink(None, srcSystem=42, srcComponent=7)
    for _ in range(200):  # someone else's system id, unknown to us
        peer.raw(stranger.named_value_int_encode(0, b"x", 1).pack(stranger))
    steps = link.stats.steps
    assert peer.wait("ATTITUDE", timeout=5) is not None
    time.sleep(0.2)
    assert link.stats.steps > steps  # still simulating
    assert link.stats.bad_data > 0 and link.stats.unknown_messages >= 1
