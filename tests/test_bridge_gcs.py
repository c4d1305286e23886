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

from acms_fmu.bridge.frames import euler_enu_flu_to_ned_frd
from acms_fmu.bridge.sensors import SensorParams
from acms_fmu.bridge.gcs import STREAM_RATES_HZ, GCSLink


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


# requested by QGroundControl on connect (src/Vehicle/StandardModes.cc); not in pymavlink's common
AVAILABLE_MODES = 435
XI0 = np.array([3.0, -2.0, 50.0, 0.1, -0.05, 0.3, 0.0, 0.0])  # falls freely: attitude stays


def mavsdk_telemetry(fmus, *subscriptions, **link_options):
    """A value of each of MAVSDK's telemetry subscriptions (names of TelemetryAsync's
    subscribe_* methods, read in turn) from a link on 127.0.0.1, each within 10 s: the
    first, or for a (name, condition) pair the first for which condition holds (else the
    last one read in those 10 s)."""
    mavsdk = pytest.importorskip("mavsdk.asyncio")
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    port = free_udp_port()

    async def read():
        drone = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
        await drone.add_any_connection(f"udpin://127.0.0.1:{port}")
        run = Running(GCSLink(fmus / "ACMSPlant.fmu", target=("127.0.0.1", port), **link_options))
        try:
            system = await drone.first_autopilot(timeout_s=10.0)
            assert system is not None, "MAVSDK did not discover the vehicle"
            tel = TelemetryAsync(system)
            return [await first_value(tel, *((s, None) if isinstance(s, str) else s)) for s in subscriptions]
        finally:
            run.close()

    async def first_value(tel, name, condition):
        stream, value = getattr(tel, f"subscribe_{name}")(), None
        end = time.monotonic() + 10.0
        while time.monotonic() < end:
            try:
                value = await asyncio.wait_for(stream.__anext__(), end - time.monotonic())
            except asyncio.TimeoutError:
                break
            if condition is None or condition(value):
                break
        assert value is not None, f"MAVSDK's {name} gave nothing in 10 s"
        return value

    return asyncio.run(read())


def test_mavsdk_reads_position_and_attitude(fmus):
    pos, att = mavsdk_telemetry(fmus, "position", "attitude_euler", ground=False, initial_xi=XI0)
    home = SensorParams()
    assert pos.latitude_deg == pytest.approx(home.home_lat_deg + math.degrees(-2.0 / 6371000.0), abs=2e-7)
    assert pos.longitude_deg == pytest.approx(
        home.home_lon_deg + math.degrees(3.0 / (6371000.0 * math.cos(math.radians(home.home_lat_deg)))), abs=2e-7
    )
    roll, pitch, yaw = (math.degrees(a) for a in euler_enu_flu_to_ned_frd(*XI0[3:6]))
    assert att.roll_deg == pytest.approx(roll, abs=1e-3)
    assert att.pitch_deg == pytest.approx(pitch, abs=1e-3)
    assert att.yaw_deg == pytest.approx(yaw, abs=1e-3)


class Peer:
    """A raw MAVLink ground station on UDP (system 255, component 190, as QGroundControl)."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.remote = None
        self.datagrams = 0
        self.empty_datagrams = 0
        self.pending = []

    def messages(self, timeout):
        """Every message received until ``timeout`` s have passed (those of a datagram
        left over by the last call first)."""
        end = time.monotonic() + timeout
        while self.pending:
            yield self.pending.pop(0)
        while time.monotonic() < end:
            self.sock.settimeout(max(0.001, end - time.monotonic()))
            try:
                data, self.remote = self.sock.recvfrom(65536)
            except socket.timeout:
                return
            self.datagrams += 1
            self.empty_datagrams += not data
            # each datagram on its own, as the link parses ours: a frame this pymavlink cannot
            # decode (PROTOCOL_VERSION, dropped from its dialect) must not eat the next datagram
            parser = mavlink.MAVLink(None)
            parser.robust_parsing = True
            self.pending += parser.parse_buffer(data) or []
            while self.pending:
                yield self.pending.pop(0)

    def wait(self, kind, timeout=5.0, where=lambda m: True):
        return next((m for m in self.messages(timeout) if m.get_type() == kind and where(m)), None)

    def send(self, msg):
        self.sock.sendto(msg.pack(self.mav), self.remote)

    def command(self, command, *params, timeout=2.0):
        """COMMAND_LONG to the vehicle; its COMMAND_ACK (or None) and the seconds it took."""
        t0 = time.monotonic()
        self.send(self.mav.command_long_encode(1, 1, command, 0, *(list(params) + [0.0] * 7)[:7]))
        ack = self.wait("COMMAND_ACK", timeout, lambda m: m.command == command)
        return ack, time.monotonic() - t0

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
    assert first is not None and first.param_count == len(link.parameters)
    q1 = peer.wait("NAMED_VALUE_FLOAT")
    assert q1 is not None and q1.name in ("ARM_Q1", "ARM_Q2")
    tip = peer.wait("DEBUG_VECT")
    assert tip.name == "ARM_TIP" and tip.z == pytest.approx(-(link.plant.position[2] - 0.5), abs=0.05)


def test_setpoints_commands_and_timeout(linked):
    link, peer = linked
    ack, _ = peer.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and link.armed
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
    peer.send(
        peer.mav.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_ACTUATOR, 0, 0.2, float("nan"), 0.5, 0, 0, 0, 0)
    )
    ack = peer.wait("COMMAND_ACK")
    assert ack.command == mavlink.MAV_CMD_DO_SET_ACTUATOR and ack.result == mavlink.MAV_RESULT_ACCEPTED
    f_max = link.mapping.max_tension
    np.testing.assert_allclose(link.tensions, [(0.2 + 1) / 2 * f_max, 0.0, (0.5 + 1) / 2 * f_max])  # [-1, 1]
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


def test_no_empty_datagrams_and_the_advertised_rates(linked):
    """Issue 9 item 8: every datagram carries a message (MAVProxy's process_master sleeps
    0.1 s on an empty read, MAVProxy/mavproxy.py), and the streams come at their rates."""
    link, peer = linked
    window = 3.0
    counts = {}
    for m in peer.messages(window):
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    assert peer.datagrams > 0 and peer.empty_datagrams == 0
    for kind in ("HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"):
        assert counts[kind] == pytest.approx(STREAM_RATES_HZ[kind] * window, rel=0.2, abs=1), kind


def test_arming_gates_setpoints_and_shows_in_the_heartbeat(linked):
    link, peer = linked
    hb = peer.wait("HEARTBEAT")
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == mavlink.MAV_STATE_STANDBY
    # disarmed: rotor setpoints and tendon commands do nothing
    peer.send(peer.mav.hil_actuator_controls_encode(0, [0.9] * 8 + [0.0] * 8, 128, 0))
    ack, _ = peer.command(mavlink.MAV_CMD_DO_SET_ACTUATOR, 0.5, float("nan"), float("nan"))
    assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert link.stats.setpoints_disarmed == 1 and not np.any(link.thrusts) and not np.any(link.tensions)
    ack, _ = peer.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    hb = peer.wait("HEARTBEAT", 2.0)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == mavlink.MAV_STATE_ACTIVE
    status = peer.wait("SYS_STATUS", 2.0)
    assert status.onboard_control_sensors_enabled & mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    ack, _ = peer.command(mavlink.MAV_CMD_DO_SET_ACTUATOR, 0.5, float("nan"), float("nan"))
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and link.tensions[0] == pytest.approx(
        0.75 * link.mapping.max_tension
    )  # (0.5 + 1) / 2 F_max
    ack, _ = peer.command(mavlink.MAV_CMD_DO_SET_ACTUATOR, 0.9, 0, 0, 0, 0, 0, 1)  # actuator set 1: none
    assert ack.result == mavlink.MAV_RESULT_DENIED and link.tensions[0] == pytest.approx(
        0.75 * link.mapping.max_tension
    )
    # disarming zeroes every output
    ack, _ = peer.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and not link.armed and not np.any(link.tensions)
    hb = peer.wait("HEARTBEAT", 2.0)
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def test_unsupported_commands_are_answered_at_once(linked):
    link, peer = linked
    for command in (mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_PREFLIGHT_CALIBRATION):
        ack, dt = peer.command(command)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_UNSUPPORTED and dt < 0.1
    # COMMAND_INT goes through the same commands
    peer.send(peer.mav.command_int_encode(1, 1, 0, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 1, 0, 0, 0, 0, 0, 0))
    ack = peer.wait("COMMAND_ACK", 2.0)
    assert ack.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert link.armed
    # a message id the vehicle cannot produce is denied (as PX4's mavlink_receiver.cpp does)
    ack, _ = peer.command(mavlink.MAV_CMD_REQUEST_MESSAGE, AVAILABLE_MODES)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    ack, _ = peer.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HEARTBEAT)  # id 0
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and peer.wait("HEARTBEAT", 0.5) is not None


def test_set_message_interval_is_honoured(linked):
    link, peer = linked
    msg_id = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    ack, _ = peer.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 100_000)  # 10 Hz
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    list(peer.messages(0.3))  # let the old rate drain
    n = sum(m.get_type() == "LOCAL_POSITION_NED" for m in peer.messages(2.0))
    assert n == pytest.approx(20, abs=3)
    ack, _ = peer.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, msg_id)
    interval = peer.wait("MESSAGE_INTERVAL", 2.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and interval.interval_us == 100_000
    ack, _ = peer.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -1)  # off
    list(peer.messages(0.2))
    assert not any(m.get_type() == "LOCAL_POSITION_NED" for m in peer.messages(1.0))
    ack, _ = peer.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 0)  # back to the default
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and link.gates["LOCAL_POSITION_NED"].period_us == round(1e6 / 30)
    ack, _ = peer.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HIL_SENSOR, 1000)
    assert ack.result == mavlink.MAV_RESULT_DENIED


def test_parameters_read_by_index_and_name_and_written(linked):
    link, peer = linked
    names = [prm.name for prm in link.parameters]
    peer.send(peer.mav.param_request_read_encode(1, 1, b"", names.index("ACMS_T_MAX")))
    v = peer.wait("PARAM_VALUE", 2.0)
    assert v.param_id == "ACMS_T_MAX" and v.param_value == pytest.approx(link.mapping.max_thrust)
    peer.send(peer.mav.param_request_read_encode(1, 1, b"ACMS_F_MAX", -1))
    v = peer.wait("PARAM_VALUE", 2.0)
    assert v.param_index == names.index("ACMS_F_MAX") and v.param_value == pytest.approx(link.mapping.max_tension)
    # a writable parameter changes what the link does
    peer.send(peer.mav.param_set_encode(1, 1, b"ACMS_SP_TIMEOUT", 2.0, mavlink.MAV_PARAM_TYPE_REAL32))
    v = peer.wait("PARAM_VALUE", 2.0)
    assert v.param_id == "ACMS_SP_TIMEOUT" and v.param_value == 2.0 and link.setpoint_timeout_s == 2.0
    # read-only and out-of-range writes are answered with the unchanged value
    mass = link.params.total_mass
    peer.send(peer.mav.param_set_encode(1, 1, b"ACMS_MASS", 99.0, mavlink.MAV_PARAM_TYPE_REAL32))
    v = peer.wait("PARAM_VALUE", 2.0)
    assert v.param_id == "ACMS_MASS" and v.param_value == pytest.approx(mass, rel=1e-6)
    peer.send(peer.mav.param_set_encode(1, 1, b"ACMS_SPEED", -3.0, mavlink.MAV_PARAM_TYPE_REAL32))
    v = peer.wait("PARAM_VALUE", 2.0)
    assert v.param_id == "ACMS_SPEED" and v.param_value == 1.0 and link.speed == 1.0
    # ACMS_SPEED paces the simulation: twice wall-clock time
    peer.send(peer.mav.param_set_encode(1, 1, b"ACMS_SPEED", 2.0, mavlink.MAV_PARAM_TYPE_REAL32))
    assert peer.wait("PARAM_VALUE", 2.0).param_value == 2.0
    t0, wall0 = link.time_us, time.monotonic()
    time.sleep(1.0)
    rate = (link.time_us - t0) * 1e-6 / (time.monotonic() - wall0)
    assert rate == pytest.approx(2.0, rel=0.1)


def test_plans_are_empty_and_uploads_refused(linked):
    link, peer = linked
    for plan in (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY):
        peer.send(peer.mav.mission_request_list_encode(1, 1, plan))
        count = peer.wait("MISSION_COUNT", 2.0)
        assert count.count == 0 and count.mission_type == plan and count.target_system == 255
        peer.send(peer.mav.mission_count_encode(1, 1, 3, plan))
        ack = peer.wait("MISSION_ACK", 2.0)
        assert ack.type == mavlink.MAV_MISSION_NO_SPACE and ack.mission_type == plan
        peer.send(peer.mav.mission_count_encode(1, 1, 0, plan))  # an empty upload clears: accepted
        assert peer.wait("MISSION_ACK", 2.0).type == mavlink.MAV_MISSION_ACCEPTED
        peer.send(peer.mav.mission_clear_all_encode(1, 1, plan))
        assert peer.wait("MISSION_ACK", 2.0).type == mavlink.MAV_MISSION_ACCEPTED
        peer.send(peer.mav.mission_request_int_encode(1, 1, 0, plan))
        assert peer.wait("MISSION_ACK", 2.0).type == mavlink.MAV_MISSION_INVALID_SEQUENCE


def test_timesync_ftp_and_landed_state(linked):
    link, peer = linked
    peer.send(peer.mav.timesync_encode(0, 123456789))
    ts = peer.wait("TIMESYNC", 2.0)
    assert ts.ts1 == 123456789 and ts.tc1 > 0
    assert abs(ts.tc1 * 1e-9 - link.time_us * 1e-6) < 0.5  # the vehicle's clock, as in time_boot_ms
    # MAVLink FTP: a NAK, so a client falls back at once (MAVProxy's param and wp modules try FTP first)
    request = bytearray(251)
    request[0:2], request[2], request[3] = (7).to_bytes(2, "little"), 0, 4  # seq 7, OpenFileRO
    peer.send(peer.mav.file_transfer_protocol_encode(0, 1, 1, list(request)))
    nak = bytes(peer.wait("FILE_TRANSFER_PROTOCOL", 2.0).payload)
    assert int.from_bytes(nak[0:2], "little") == 8 and nak[3] == 129 and nak[5] == 4 and nak[12] == 7
    state = peer.wait("EXTENDED_SYS_STATE", 2.0)
    assert state.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND  # resting on its gear
    home = peer.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION) and peer.wait(
        "HOME_POSITION", 2.0
    )
    assert home is not None and home.latitude == round(SensorParams().home_lat_deg * 1e7)


def test_a_falling_vehicle_is_in_the_air(fmus):
    peer = Peer()
    run = Running(GCSLink(fmus / "ACMSPlant.fmu", target=("127.0.0.1", peer.port), ground=False, initial_xi=XI0))
    try:
        state = peer.wait("EXTENDED_SYS_STATE", 3.0)
        assert state.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
    finally:
        run.close()


def test_mavsdk_arms_reads_parameters_plans_and_pulls_a_tendon(fmus):
    """MAVSDK's own plugins (Info, Param, MissionRaw, Action) against the link."""
    mavsdk = pytest.importorskip("mavsdk.asyncio")
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.info import InfoAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.param import ParamAsync

    port = free_udp_port()

    async def session(link):
        drone = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
        await drone.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await drone.first_autopilot(timeout_s=10.0)
        assert system is not None
        version = await InfoAsync(system).get_version()  # AUTOPILOT_VERSION
        param = ParamAsync(system)
        mass = await param.get_param_float("ACMS_MASS")
        await param.set_param_float("ACMS_SP_TIMEOUT", 0.8)
        plans = MissionRawAsync(system)
        mission = await plans.download_mission()
        fence = await plans.download_geofence()
        action = ActionAsync(system)
        await action.arm()
        armed = link.armed
        await action.set_actuator(2, 0.4)  # output 2 of set 0: tendon 2
        tensions = link.tensions.copy()
        await action.disarm()
        return version, mass, mission, fence, armed, tensions

    link = GCSLink(fmus / "ACMSPlant.fmu", target=("127.0.0.1", port))
    run = Running(link)
    try:
        version, mass, mission, fence, armed, tensions = asyncio.run(asyncio.wait_for(session(link), 60))
    finally:
        run.close()
    assert version.flight_sw_major == 0 and version.flight_sw_minor == 1
    assert mass == pytest.approx(link.params.total_mass, rel=1e-6)
    assert link.setpoint_timeout_s == pytest.approx(0.8)
    assert list(mission) == [] and list(fence) == []
    assert armed and not link.armed
    np.testing.assert_allclose(tensions, [0.0, (0.4 + 1) / 2 * link.mapping.max_tension, 0.0])


def test_commands_with_odd_parameters_are_answered_and_do_not_stop_the_link(linked):
    link, peer = linked
    odd = (float("nan"), float("inf"), -float("inf"), 1e-30, 1e30, -1.0, 0.5, 70000.0)
    commands = (
        mavlink.MAV_CMD_REQUEST_MESSAGE,
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
        mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
        mavlink.MAV_CMD_DO_SET_ACTUATOR,
    )
    for command in commands:
        for a in odd:
            for b in (float("nan"), 1e-9, 30.0):
                ack, _ = peer.command(command, a, b, a, b, a, b, a)
                assert ack is not None, (command, a, b)
    steps = link.stats.steps
    time.sleep(0.1)
    assert link.stats.steps > steps  # still simulating
    assert all(gate.period_us >= link.step_us for gate in link.gates.values())


# --- the link's bounds, its heartbeat, home and health ("Real PX4 in the loop", items 4, 5) ---


def test_acms_speed_is_bounded_and_a_slow_pace_never_freezes_the_link(linked):
    """A PARAM_SET of ACMS_SPEED outside 0 or [SPEED_MIN, SPEED_MAX] is answered with the
    old value (a tiny speed once overflowed select's timeout and killed the link); the
    slowest pace still answers at once, and a new pace applies at once (1e-4 then 1 froze
    the link for 40 s)."""
    link, peer = linked
    for bad in (4e-13, 1e-4, 0.005, 200.0, math.nan, math.inf, -1.0):
        peer.send(peer.mav.param_set_encode(1, 1, b"ACMS_SPEED", bad, mavlink.MAV_PARAM_TYPE_REAL32))
        v = peer.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "ACMS_SPEED")
        assert v is not None and v.param_value == 1.0 and link.speed == 1.0, bad
    from acms_fmu.bridge.gcs import SPEED_MAX, SPEED_MIN

    peer.send(peer.mav.param_set_encode(1, 1, b"ACMS_SPEED", SPEED_MIN, mavlink.MAV_PARAM_TYPE_REAL32))
    assert peer.wait("PARAM_VALUE", 2.0).param_value == pytest.approx(SPEED_MIN)
    time.sleep(0.5)  # the loop now waits 0.4 s of wall-clock time per step
    t0 = time.monotonic()
    peer.send(peer.mav.param_request_read_encode(1, 1, b"ACMS_MASS", -1))
    assert peer.wait("PARAM_VALUE", 2.0) is not None and time.monotonic() - t0 < 0.5  # answered at once
    peer.send(peer.mav.param_set_encode(1, 1, b"ACMS_SPEED", 1.0, mavlink.MAV_PARAM_TYPE_REAL32))
    assert peer.wait("PARAM_VALUE", 2.0).param_value == 1.0
    time.sleep(0.2)
    t0, wall0 = link.time_us, time.monotonic()
    time.sleep(1.0)
    assert (link.time_us - t0) * 1e-6 / (time.monotonic() - wall0) == pytest.approx(1.0, rel=0.2)
    assert any(p.name == "ACMS_SPEED" and p.low == SPEED_MIN and p.high == SPEED_MAX for p in link.parameters)


def test_message_intervals_are_bounded_and_the_heartbeat_cannot_be_changed(linked):
    """SET_MESSAGE_INTERVAL outside -1, 0 or (0, MAX_INTERVAL_US] is DENIED; any change of
    HEARTBEAT is FAILED, as PX4 answers it (MavlinkReceiver::set_message_interval,
    src/modules/mavlink/mavlink_receiver.cpp); the heartbeat goes on at 1 Hz."""
    link, peer = linked
    hb = mavlink.MAVLINK_MSG_ID_HEARTBEAT
    for interval in (-1, 0, 100_000, 1e7):
        ack, _ = peer.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, hb, interval)
        assert ack.result == mavlink.MAV_RESULT_FAILED, interval
    ack, _ = peer.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, hb)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and peer.wait("MESSAGE_INTERVAL", 2.0).interval_us == 1_000_000
    list(peer.messages(0.2))
    beats = sum(m.get_type() == "HEARTBEAT" for m in peer.messages(3.2))
    assert 2 <= beats <= 4
    position = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    period = link.gates["LOCAL_POSITION_NED"].period_us
    for interval in (-2, -0.5, 1e9, math.inf, -math.inf, math.nan, 1e30):
        ack, _ = peer.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, position, interval)
        assert ack.result == mavlink.MAV_RESULT_DENIED, interval
    assert link.gates["LOCAL_POSITION_NED"].period_us == period  # unchanged
    from acms_fmu.bridge.gcs import MAX_INTERVAL_US

    ack, _ = peer.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, position, MAX_INTERVAL_US)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED


def test_heartbeat_is_on_wall_clock_time_whatever_the_speed(fmus):
    """QGroundControl declares the link lost after 3.5 s without a heartbeat: at 0.2 times
    wall-clock time a heartbeat on simulated time came every 5 s; as fast as possible, many
    times a second."""
    peer = Peer()
    run = Running(GCSLink(fmus / "ACMSPlant.fmu", target=("127.0.0.1", peer.port), speed=0.2))
    try:
        assert peer.wait("HEARTBEAT", 5.0) is not None
        times = [time.monotonic() for m in peer.messages(4.5) if m.get_type() == "HEARTBEAT"]
        assert 3 <= len(times) <= 6 and max(np.diff(times)) < 1.5
        peer.send(peer.mav.param_set_encode(1, 1, b"ACMS_SPEED", 0.0, mavlink.MAV_PARAM_TYPE_REAL32))
        assert peer.wait("PARAM_VALUE", 2.0).param_value == 0.0
        list(peer.messages(0.5))
        beats = sum(m.get_type() == "HEARTBEAT" for m in peer.messages(3.0))
        assert 2 <= beats <= 4
    finally:
        run.close()


def test_mavsdk_gets_home_and_a_healthy_armable_vehicle(fmus):
    """MAVSDK requests HOME_POSITION once on connect; telemetry.home() yields only on one
    streamed after that (PX4 streams it). Its health (TelemetryImpl::process_sys_status,
    cpp/src/mavsdk/plugins/telemetry/telemetry_impl.cpp): gyro, accelerometer and
    magnetometer ok when present and healthy in SYS_STATUS, global and local position when
    GPS is, armable when MAV_SYS_STATUS_PREARM_CHECK is healthy."""
    home, health, all_ok = mavsdk_telemetry(fmus, "home", ("health", lambda h: h.is_armable), ("health_all_ok", bool))
    s = SensorParams()
    assert home.latitude_deg == pytest.approx(s.home_lat_deg, abs=1e-7)
    assert home.absolute_altitude_m == pytest.approx(s.home_alt_m, abs=1e-3)
    assert health.is_armable and health.is_gyrometer_calibration_ok and health.is_accelerometer_calibration_ok
    assert health.is_magnetometer_calibration_ok and health.is_global_position_ok and health.is_local_position_ok
    assert all_ok


def test_sys_status_and_gps_course_as_the_clients_read_them(linked):
    link, peer = linked
    status = peer.wait("SYS_STATUS", 2.0)
    expected = (
        mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
        | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
        | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | mavlink.MAV_SYS_STATUS_SENSOR_GPS
        | mavlink.MAV_SYS_STATUS_AHRS
        | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        | mavlink.MAV_SYS_STATUS_PREARM_CHECK
    )
    fence = mavlink.MAV_SYS_STATUS_GEOFENCE
    assert status.onboard_control_sensors_present == expected  # no geofence claimed
    assert status.onboard_control_sensors_enabled == expected & ~mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    # healthy, and the fence "not breached" (MAVProxy's mavproxy_fence.py reads a clear bit as a breach)
    assert status.onboard_control_sensors_health == expected | fence
    # at rest on the ground the course over ground is unknown (common.xml: UINT16_MAX)
    assert peer.wait("GPS_RAW_INT", 2.0).cog == 65535


def test_home_position_streams_and_comes_at_once_when_home_changes(linked):
    link, peer = linked
    homes = [m for m in peer.messages(2.2) if m.get_type() == "HOME_POSITION"]
    assert 1 <= len(homes) <= 3 and homes[0].x == 0.0
    ack, _ = peer.command(mavlink.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, -33.8, 151.2, 50)  # a given place: no
    assert ack.result == mavlink.MAV_RESULT_DENIED
    ack, _ = peer.command(mavlink.MAV_CMD_DO_SET_HOME, 1)
    home = peer.wait("HOME_POSITION", 0.5)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and home is not None
    assert home.z == pytest.approx(-link.plant.position[2], abs=0.01)  # where the vehicle is, NED
    ack, _ = peer.command(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
    home = peer.wait("HOME_POSITION", 0.5)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and home is not None and home.z == 0.0


def test_send_failures_are_counted_and_logged_once(linked, caplog):
    """A datagram the system refuses to send (here a broadcast address without
    SO_BROADCAST: refused on this machine, nothing sent) is not swallowed silently."""
    link, peer = linked
    with caplog.at_level("WARNING", logger="acms.bridge.gcs"):
        link.target = ("255.255.255.255", peer.port)
        time.sleep(1.0)
        link.target = ("127.0.0.1", peer.port)
    failures = [r for r in caplog.records if "send to 255.255.255.255" in r.getMessage()]
    assert len(failures) == 1 and link.stats.send_errors > 10, (failures, link.stats.send_errors)
    assert peer.wait("HEARTBEAT", 2.0) is not None  # and the link goes on


def test_an_unreachable_or_invalid_target_is_refused_before_the_plant_loads(tmp_path):
    """open_link_socket checks the route from the bind address (connect on a probe: nothing
    is sent); the FMU path does not even exist, so any later check would fail differently."""
    from acms_fmu.bridge.gcs import open_link_socket

    missing = tmp_path / "none.fmu"
    with pytest.raises(ValueError, match="not reachable from the bind address 127.0.0.1"):
        GCSLink(missing, target=("255.255.255.255", 14550))
    with pytest.raises(ValueError, match="speed"):
        GCSLink(missing, speed=1e-4)
    with pytest.raises(ValueError, match="setpoint timeout"):
        GCSLink(missing, setpoint_timeout_s=math.nan)
    open_link_socket(("127.0.0.1", 14550), ("127.0.0.1", 0)).close()
