"""A QGroundControl-like client (pymavlink) runs QGC's whole connect sequence against the
ground-station link on 127.0.0.1; every request must be answered within QGC's timeouts.

The sequence and the timeouts, as read in mavlink/qgroundcontrol:
- src/Vehicle/InitialConnectStateMachine.h/.cc: the states in order: AUTOPILOT_VERSION
  and PROTOCOL_VERSION by MAV_CMD_REQUEST_MESSAGE, standard modes (AVAILABLE_MODES),
  component information, parameters, mission, geofence, rally points.
- src/Vehicle/Vehicle.h: a command is retried 3 times (_mavCommandMaxRetryCount), each
  waiting 3000 ms for its COMMAND_ACK (_mavCommandAckTimeoutMSecs).
- src/Vehicle/RequestMessageCoordinator.cc: after an ACCEPTED ack, the requested message
  must arrive within 1000 ms or the request fails.
- src/MissionManager/GeoFenceManager.cc (and RallyPointManager): fence and rally are
  loaded only if AUTOPILOT_VERSION has MAV_PROTOCOL_CAPABILITY_MISSION_FENCE / _RALLY and
  PROTOCOL_VERSION says MAVLink 2 (maxProtoVersion >= 200).
- src/MissionManager/PlanManager.h: MISSION_COUNT etc. within 1500 ms
  (_ackTimeoutMilliseconds), 5 retries.
- src/FactSystem/ParameterManager.cc: the first PARAM_VALUE within 5000 ms of
  PARAM_REQUEST_LIST (_initialRequestTimeoutTimer), reads and writes within 3000 ms
  (_waitingParamTimeoutTimer).
And MAVSDK's src/mavsdk/core/timesync.cpp: a TIMESYNC round trip above 10 ms
(_MAX_RTT_SAMPLE_MS) is discarded.
Here each answer must come on the first try, well inside these limits.
"""

import importlib.util
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator import mavgen

from acms_fmu.bridge.gcs import GCSLink
from test_bridge_gcs import AVAILABLE_MODES, Peer, Running

COMMAND_ACK_TIMEOUT_S = 3.0  # Vehicle.h _mavCommandAckTimeoutMSecs
REQUESTED_MESSAGE_TIMEOUT_S = 1.0  # RequestMessageCoordinator.cc, after the ack
MISSION_ACK_TIMEOUT_S = 1.5  # PlanManager.h _ackTimeoutMilliseconds
PARAM_LIST_TIMEOUT_S = 5.0  # ParameterManager.cc _initialRequestTimeoutTimer
PARAM_READ_WRITE_TIMEOUT_S = 3.0  # ParameterManager.cc _waitingParamTimeoutTimer
TIMESYNC_MAX_RTT_S = 0.010  # MAVSDK timesync.cpp _MAX_RTT_SAMPLE_MS
TIMESYNC_TRIES = 3
COMPONENT_METADATA = 397  # QGC's ComponentInformationManager requests it; not in pymavlink's common

# PROTOCOL_VERSION as mavlink's common.xml defined it before its deprecation (2025-11);
# pymavlink no longer generates it, so the client decodes it with a dialect mavgen builds
# from this definition, independently of the bridge's own encoder
PROTOCOL_VERSION_XML = """<?xml version="1.0"?>
<mavlink><version>3</version><dialect>0</dialect><messages>
  <message id="300" name="PROTOCOL_VERSION">
    <field type="uint16_t" name="version">Currently active MAVLink version number * 100</field>
    <field type="uint16_t" name="min_version">Minimum MAVLink version supported</field>
    <field type="uint16_t" name="max_version">Maximum MAVLink version supported</field>
    <field type="uint8_t[8]" name="spec_version_hash">The first 8 bytes of the git hash</field>
    <field type="uint8_t[8]" name="library_version_hash">The first 8 bytes of the git hash</field>
  </message>
</messages></mavlink>
"""


@pytest.fixture(scope="module")
def protocol_version_dialect(tmp_path_factory):
    d = tmp_path_factory.mktemp("dialect")
    (d / "protocol_version.xml").write_text(PROTOCOL_VERSION_XML)
    opts = mavgen.Opts(str(d / "protocol_version"), wire_protocol="2.0", language="Python3", validate=False)
    assert mavgen.mavgen(opts, [str(d / "protocol_version.xml")])
    spec = importlib.util.spec_from_file_location("protocol_version", d / "protocol_version.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class QGCLike(Peer):
    """The requests QGroundControl makes, each timed."""

    def __init__(self, extra_dialect):
        super().__init__()
        self.extra = extra_dialect.MAVLink(None)
        self.extra.robust_parsing = True
        self.latency = {}  # what -> seconds from request to answer

    def messages(self, timeout):
        for m in super().messages(timeout):
            if m.get_type().startswith("UNKNOWN_"):
                # a message common no longer defines: the extra dialect decodes its frame
                yield from self.extra.parse_buffer(bytes(m.get_msgbuf())) or []
            else:
                yield m

    def request_message(self, msg_id, kind, param2=0.0):
        """MAV_CMD_REQUEST_MESSAGE: (ack, message) with both latencies recorded."""
        t0 = time.monotonic()
        self.send(self.mav.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, param2, 0, 0, 0, 0, 0))
        ack = message = None
        t_ack = None
        for m in self.messages(COMMAND_ACK_TIMEOUT_S + REQUESTED_MESSAGE_TIMEOUT_S):
            if m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
                ack, t_ack = m, time.monotonic()
                if m.result != mavlink.MAV_RESULT_ACCEPTED:
                    break
            elif kind is not None and m.get_type() == kind:
                message = m
            if ack is not None and (message is not None or kind is None):
                break
        assert ack is not None, f"REQUEST_MESSAGE {msg_id} never acknowledged"
        self.latency[f"REQUEST_MESSAGE {kind or msg_id} ack"] = t_ack - t0
        assert t_ack - t0 < COMMAND_ACK_TIMEOUT_S
        if message is not None:
            self.latency[f"REQUEST_MESSAGE {kind} message"] = time.monotonic() - t0
            assert time.monotonic() - t_ack < REQUESTED_MESSAGE_TIMEOUT_S
        return ack, message

    def timed(self, what, send, kind, limit, where=lambda m: True):
        t0 = time.monotonic()
        self.send(send)
        m = self.wait(kind, limit, where)
        assert m is not None, f"{what}: no {kind} within {limit} s"
        self.latency[what] = time.monotonic() - t0
        return m


def test_qgroundcontrol_connect_sequence(fmus, protocol_version_dialect):
    qgc = QGCLike(protocol_version_dialect)
    run = Running(GCSLink(fmus / "ACMSPlant.fmu", target=("127.0.0.1", qgc.port)))
    try:
        hb = qgc.wait("HEARTBEAT", 3.0)
        assert hb is not None and hb.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1

        # 1. AUTOPILOT_VERSION, by REQUEST_MESSAGE and by the old capabilities command
        ack, version = qgc.request_message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION")
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and version is not None
        caps = version.capabilities
        for bit in ("MAVLINK2", "MISSION_FENCE", "MISSION_RALLY", "MISSION_INT", "COMMAND_INT"):
            assert caps & getattr(mavlink, f"MAV_PROTOCOL_CAPABILITY_{bit}"), bit
        for bit in ("FTP", "SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED", "TERRAIN"):  # not done: not claimed
            assert not caps & getattr(mavlink, f"MAV_PROTOCOL_CAPABILITY_{bit}"), bit
        assert version.flight_sw_version != 0  # QGC reads the firmware version from it
        ack, _ = qgc.command(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert qgc.wait("AUTOPILOT_VERSION", REQUESTED_MESSAGE_TIMEOUT_S).capabilities == caps

        # 2. PROTOCOL_VERSION: MAVLink 2, so QGC keeps MAVLink 2 and loads fence and rally
        ack, proto = qgc.request_message(300, "PROTOCOL_VERSION")
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and proto is not None
        assert proto.max_version >= 200 and proto.version == 200

        # 3., 4. standard modes and component metadata: not provided, and said so at once
        for msg_id in (AVAILABLE_MODES, COMPONENT_METADATA):
            ack, _ = qgc.request_message(msg_id, None)
            assert ack.result == mavlink.MAV_RESULT_DENIED

        # 5. parameters: the whole list, then a re-read by index and by name, then a write
        t0 = time.monotonic()
        qgc.send(qgc.mav.param_request_list_encode(1, mavlink.MAV_COMP_ID_ALL))
        values = {}
        count = None
        for m in qgc.messages(PARAM_LIST_TIMEOUT_S):
            if m.get_type() == "PARAM_VALUE":
                if not values:
                    qgc.latency["PARAM_REQUEST_LIST first PARAM_VALUE"] = time.monotonic() - t0
                values[m.param_index] = (m.param_id, m.param_value)
                count = m.param_count
                if len(values) == count:
                    break
        qgc.latency["PARAM_REQUEST_LIST all"] = time.monotonic() - t0
        assert count and sorted(values) == list(range(count))
        name, value = values[count - 1]
        m = qgc.timed(
            "PARAM_REQUEST_READ by index",
            qgc.mav.param_request_read_encode(1, 1, b"", count - 1),
            "PARAM_VALUE",
            PARAM_READ_WRITE_TIMEOUT_S,
        )
        assert (m.param_id, m.param_value) == (name, value)
        m = qgc.timed(
            "PARAM_REQUEST_READ by name",
            qgc.mav.param_request_read_encode(1, 1, name.encode(), -1),
            "PARAM_VALUE",
            PARAM_READ_WRITE_TIMEOUT_S,
        )
        assert m.param_index == count - 1
        m = qgc.timed(
            "PARAM_SET",
            qgc.mav.param_set_encode(1, 1, b"ACMS_SP_TIMEOUT", 1.5, mavlink.MAV_PARAM_TYPE_REAL32),
            "PARAM_VALUE",
            PARAM_READ_WRITE_TIMEOUT_S,
            lambda m: m.param_id == "ACMS_SP_TIMEOUT",
        )
        assert m.param_value == 1.5 and run.link.setpoint_timeout_s == 1.5

        # 6.-8. mission, geofence, rally points: empty plans; QGC acknowledges the count
        for plan in (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY):
            m = qgc.timed(
                f"MISSION_REQUEST_LIST type {plan}",
                qgc.mav.mission_request_list_encode(1, 1, plan),
                "MISSION_COUNT",
                MISSION_ACK_TIMEOUT_S,
            )
            assert m.count == 0 and m.mission_type == plan
            qgc.send(qgc.mav.mission_ack_encode(1, 1, mavlink.MAV_MISSION_ACCEPTED, plan))
            # an upload (QGC's "Upload" button) gets a proper refusal
            m = qgc.timed(
                f"MISSION_COUNT upload type {plan}",
                qgc.mav.mission_count_encode(1, 1, 2, plan),
                "MISSION_ACK",
                MISSION_ACK_TIMEOUT_S,
            )
            assert m.type == mavlink.MAV_MISSION_NO_SPACE and m.mission_type == plan

        # after the connect: home, time, status, the fly view's buttons
        ack, home = qgc.request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION")
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and home.latitude != 0
        # MAVSDK keeps the round trips under 10 ms; one of a few must be (a busy machine may delay one)
        rtts = []
        for ts1 in range(1, TIMESYNC_TRIES + 1):
            qgc.timed("TIMESYNC", qgc.mav.timesync_encode(0, ts1), "TIMESYNC", 1.0, lambda m, ts1=ts1: m.ts1 == ts1)
            rtts.append(qgc.latency["TIMESYNC"])
        qgc.latency["TIMESYNC"] = min(rtts)
        assert min(rtts) < TIMESYNC_MAX_RTT_S
        assert qgc.wait("EXTENDED_SYS_STATE", 2.0).landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        status = qgc.wait("SYS_STATUS", 2.0)
        assert status.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_SENSOR_GPS
        assert status.voltage_battery == 65535  # no battery modelled: "not sent"
        ack, qgc.latency["SET_MESSAGE_INTERVAL ack"] = qgc.command(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 200_000
        )
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and run.link.gates["ATTITUDE"].period_us == 200_000
        ack, qgc.latency["ARM ack"] = qgc.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert qgc.wait("HEARTBEAT", 2.0).base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        ack, qgc.latency["DO_SET_MODE ack"] = qgc.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4)
        assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
        ack, qgc.latency["DISARM ack"] = qgc.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    finally:
        run.close()
    width = max(map(len, qgc.latency))
    print("\n" + "\n".join(f"  {what:<{width}}  {1e3 * s:7.2f} ms" for what, s in qgc.latency.items()))


def test_protocol_version_encoder_matches_the_mavlink_definition(protocol_version_dialect):
    """The bridge's hand-written PROTOCOL_VERSION frame decodes with mavgen's dialect."""
    from acms_fmu.bridge.gcs import ProtocolVersionMessage

    generated = protocol_version_dialect.MAVLink_protocol_version_message
    assert ProtocolVersionMessage.crc_extra == generated.crc_extra
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = ProtocolVersionMessage(200, 100, 200).pack(mav)
    m = protocol_version_dialect.MAVLink(None).parse_char(frame)
    assert (m.version, m.min_version, m.max_version) == (200, 100, 200)
