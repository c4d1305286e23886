"""Random and hostile MAVLink to both bridges, a seeded sequence of bounded length (issue 11): random
bytes, truncated frames, and valid frames of every message the bridges handle with
hostile field values (NaN, inf, huge, negative, extreme integers, wrong target ids). Then
each bridge must still run, have raised in no handler, keep lockstep (PX4: one step per
actuator message) and report the plant's state correctly (after a reboot: at rest on the
ground at home, as the frame conversion puts it). On 127.0.0.1; every wait bounded."""

import math
import random
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from acms_fmu.bridge.frames import enu_to_ned, geodetic_from_enu, quat_enu_flu_to_ned_frd
from acms_fmu.model.params import ACMSParams
from acms_fmu.bridge.sensors import SensorParams
from acms_fmu.bridge.gcs import GCSLink
from acms_fmu.bridge.wire import INTEGER_RANGES
from px4_standin import N_SIM_OUTPUTS, PX4StandIn
from test_bridge_gcs import Peer, Running as RunningLink
from test_bridge_px4 import AIRFRAME, STEP_US, Running

SEED = 11
FUZZ_ITEMS = 3000  # hostile items per bridge: the same seeded sequence however loaded the machine is
FUZZ_MAX_S = 60.0  # a bound on sending them
FUZZ_PERIOD_S = 2e-4  # between items: the bridge keeps up (about 5000 items a second)
QUIET_S = 0.3  # no message for this long: the bridge has answered everything sent
MAX_FRAME = 280  # bytes: the longest MAVLink 2 frame (header, 255 payload, checksum, signature)
HOSTILE_FLOATS = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e-45, -1.0, 0.0, 1.0, 1e9, -1e9, 115.0, 5000.0)
TARGETS = (0, 1, 7, 255)  # broadcast, ours, and others'
# what either bridge handles or knowingly ignores (PX4 link: actuators, commands, heartbeat)
MESSAGES = (
    "HIL_ACTUATOR_CONTROLS",
    "SET_ACTUATOR_CONTROL_TARGET",
    "COMMAND_LONG",
    "COMMAND_INT",
    "PARAM_REQUEST_LIST",
    "PARAM_REQUEST_READ",
    "PARAM_SET",
    "MISSION_REQUEST_LIST",
    "MISSION_COUNT",
    "MISSION_ITEM",
    "MISSION_ITEM_INT",
    "MISSION_CLEAR_ALL",
    "MISSION_REQUEST",
    "MISSION_REQUEST_INT",
    "TIMESYNC",
    "FILE_TRANSFER_PROTOCOL",
    "HEARTBEAT",
    "SYSTEM_TIME",
    "MISSION_ACK",
    "REQUEST_DATA_STREAM",
)
COMMANDS = (
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
    mavlink.MAV_CMD_REQUEST_MESSAGE,
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
    mavlink.MAV_CMD_DO_SET_ACTUATOR,
    mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION,
    mavlink.MAV_CMD_GET_HOME_POSITION,
    0,
    65535,
)
P = ACMSParams()
HOME = SensorParams()
REST_UP_M = P.environment.ground_height + P.uav.gear_height  # the plant's initial height on the ground


def message_class(name):
    return mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")]


class Fuzzer:
    """Hostile MAVLink from a seeded generator; counts what it made."""

    def __init__(self, seed: int):
        self.rng = random.Random(seed)
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.counts = {"random bytes": 0, "truncated": 0, "hostile fields": 0}
        self.kinds: set[str] = set()

    def value(self, kind: str, name: str):
        r = self.rng
        if kind in ("float", "double"):
            return r.choice(HOSTILE_FLOATS) if r.random() < 0.8 else r.uniform(-2.0, 2.0)
        if kind == "char":
            return bytes(r.randrange(256) for _ in range(r.randrange(17)))
        if name.startswith("target_"):
            return r.choice(TARGETS)
        if name == "command":
            return r.choice(COMMANDS)
        low, high = INTEGER_RANGES[kind]
        return r.choice((low, high, 0, 1, r.randint(low, high)))

    def frame(self) -> bytes:
        cls = message_class(self.rng.choice(MESSAGES))
        values = []
        for name, kind in zip(cls.fieldnames, cls.fieldtypes):
            n = cls.array_lengths[cls.ordered_fieldnames.index(name)]
            if n and kind != "char":
                values.append([self.value(kind, name) for _ in range(n)])
            else:
                values.append(self.value(kind, name))
        self.kinds.add(cls.msgname)
        return cls(*values).pack(self.mav)

    def item(self) -> bytes:
        r = self.rng.random()
        if r < 0.15:
            self.counts["random bytes"] += 1
            return bytes(self.rng.randrange(256) for _ in range(self.rng.randrange(1, MAX_FRAME)))
        if r < 0.3:
            self.counts["truncated"] += 1
            f = self.frame()
            return f[: self.rng.randrange(1, len(f))]
        self.counts["hostile fields"] += 1
        return self.frame()

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def drain(sock: socket.socket, stop: threading.Event) -> None:
    """Read and drop what the bridge sends (a client that stopped reading would be dropped)."""
    sock.settimeout(0.05)
    while not stop.is_set():
        try:
            if not sock.recv(65536):
                return
        except socket.timeout:
            continue
        except OSError:
            return


def assert_at_rest_at_home(state) -> None:
    """HIL_STATE_QUATERNION of the plant's initial state: level, yaw 0 ENU (90 deg NED), on
    its gear at home."""
    np.testing.assert_allclose(state.attitude_quaternion, quat_enu_flu_to_ned_frd([1.0, 0.0, 0.0, 0.0]), atol=1e-3)
    assert state.lat == pytest.approx(HOME.home_lat_deg * 1e7, abs=2)
    assert state.lon == pytest.approx(HOME.home_lon_deg * 1e7, abs=2)
    assert state.alt == pytest.approx((HOME.home_alt_m + REST_UP_M) * 1e3, abs=10)  # mm
    assert max(abs(state.vx), abs(state.vy), abs(state.vz)) <= 1  # cm/s


def test_px4_bridge_survives_fuzz_and_still_locksteps(fmus):
    run = Running(fmus)
    b = run.bridge
    fuzz = Fuzzer(SEED)
    try:
        px4 = PX4StandIn(b.port, AIRFRAME)
        px4.start_lockstep()
        stop = threading.Event()
        reader = threading.Thread(target=drain, args=(px4.sock, stop), daemon=True)
        reader.start()
        end = time.monotonic() + FUZZ_MAX_S
        while fuzz.total < FUZZ_ITEMS and time.monotonic() < end:
            px4.sock.sendall(fuzz.item())
            time.sleep(FUZZ_PERIOD_S)
        px4.sock.sendall(bytes(MAX_FRAME + 20))  # zeros complete any frame left open: the stream resyncs
        time.sleep(QUIET_S)
        stop.set()
        reader.join(5)
        assert run.thread.is_alive(), "the PX4 bridge stopped"
        assert b.stats.handler_errors == 0
        # back to PX4's own traffic on the same connection: reset the plant, ask for the state
        px4.send(px4.mav.command_long_encode(1, 0, mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 1, 0, 0, 0, 0, 0, 0))
        px4.send(
            px4.mav.command_long_encode(
                0,
                0,
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                0,
                mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
                STEP_US,
                0,
                0,
                0,
                0,
                0,
            )
        )
        while px4.next(timeout=QUIET_S) is not None:  # the clock: the newest HIL_SENSOR
            pass
        px4.cycle([0.0] * N_SIM_OUTPUTS, armed=False)
        px4.queue.clear()
        steps, sensors = b.stats.steps, []
        for _ in range(50):
            sensors.append(px4.cycle([0.0] * N_SIM_OUTPUTS, armed=False))
            state = px4.next("HIL_STATE_QUATERNION", timeout=1.0)
            assert state is not None and state.time_usec == sensors[-1].time_usec
            # the state sent is the plant's, through the frame conversion
            np.testing.assert_allclose(
                state.attitude_quaternion, quat_enu_flu_to_ned_frd(b.plant.quaternion), atol=1e-6
            )
            lat, lon, alt = geodetic_from_enu(*b.plant.position, HOME.home_lat_deg, HOME.home_lon_deg, HOME.home_alt_m)
            assert (state.lat, state.lon, state.alt) == (round(lat * 1e7), round(lon * 1e7), round(alt * 1e3))
            np.testing.assert_allclose([state.vx, state.vy, state.vz], enu_to_ned(b.plant.velocity) * 100, atol=0.5)
        assert_at_rest_at_home(state)
        assert np.all(np.diff([m.time_usec for m in sensors]) == STEP_US)  # one step per actuator message
        assert b.stats.steps == steps + 50
        assert b.plant.refusal is None and run.thread.is_alive()
        px4.close()
    finally:
        run.close()
    assert fuzz.total == FUZZ_ITEMS and fuzz.kinds >= {"HIL_ACTUATOR_CONTROLS", "COMMAND_LONG", "HEARTBEAT"}
    print(f"PX4 bridge: {fuzz.total} fuzz cases {fuzz.counts}, bad data {b.stats.bad_data}")


def test_gcs_link_survives_fuzz_and_reports_the_plant(fmus):
    peer = Peer()
    run = RunningLink(GCSLink(fmus / "ACMSPlant.fmu", target=("127.0.0.1", peer.port)))
    link = run.link
    fuzz = Fuzzer(SEED + 1)
    try:
        assert peer.wait("HEARTBEAT") is not None
        senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]  # any sender
        end = time.monotonic() + FUZZ_MAX_S
        while fuzz.total < FUZZ_ITEMS and time.monotonic() < end:
            fuzz.rng.choice(senders).sendto(fuzz.item(), peer.remote)
            time.sleep(FUZZ_PERIOD_S)
        for s in senders:
            s.close()
        assert run.thread.is_alive(), "the ground-station link stopped"
        assert link.stats.handler_errors == 0
        # recover from whatever the fuzz set: real time, default streams, the plant reset
        # the link may still be draining the fuzz from its socket, whose full buffer drops
        # datagrams: retry as QGroundControl does (ParameterManager: 3 s, then again)
        for _ in range(5):
            peer.send(peer.mav.param_set_encode(1, 1, b"ACMS_SPEED", 1.0, mavlink.MAV_PARAM_TYPE_REAL32))
            speed = peer.wait("PARAM_VALUE", 1.0, lambda m: m.param_id == "ACMS_SPEED" and m.param_value == 1.0)
            if speed is not None:
                break
        assert speed is not None, "PARAM_SET unanswered after the fuzz"
        # (not HEARTBEAT: no SET_MESSAGE_INTERVAL changes it)
        for msg_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE):
            ack, _ = peer.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 0)  # 0: the default rate
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        ack, _ = peer.command(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        for _ in peer.messages(QUIET_S):  # telemetry from before the reset
            pass
        assert peer.wait("HEARTBEAT", 3.0, lambda m: m.base_mode == 0 and m.system_status == mavlink.MAV_STATE_STANDBY)
        pos = peer.wait("LOCAL_POSITION_NED", 2.0)
        att = peer.wait("ATTITUDE", 2.0)
        assert pos is not None and att is not None
        # at rest on the ground at home after the reset; NED: down = -up
        np.testing.assert_allclose([pos.x, pos.y, pos.z], enu_to_ned(link.plant.position), atol=1e-3)
        np.testing.assert_allclose([pos.x, pos.y, pos.z], [0.0, 0.0, -REST_UP_M], atol=1e-2)
        np.testing.assert_allclose([att.roll, att.pitch, att.yaw], [0.0, 0.0, math.pi / 2], atol=1e-3)
        peer.send(peer.mav.param_request_list_encode(1, 1))
        names = {m.param_id for m in peer.messages(1.0) if m.get_type() == "PARAM_VALUE"}
        assert names >= {prm.name for prm in link.parameters}
        assert run.thread.is_alive() and link.stats.handler_errors == 0 and link.plant.refusal is None
    finally:
        run.close()
    assert fuzz.total == FUZZ_ITEMS and fuzz.kinds >= set(GCSLink.HANDLERS) | GCSLink.IGNORED
    print(f"GCS link: {fuzz.total} fuzz cases {fuzz.counts}, bad data {link.stats.bad_data}")
