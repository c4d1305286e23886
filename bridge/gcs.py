"""Ground-station and external-controller link: the simulated vehicle as a MAVLink system
on UDP, seen by QGroundControl, MAVSDK or MAVProxy.

Out (system 1, component 1, MAV_AUTOPILOT_GENERIC, MAV_TYPE_OCTOROTOR): HEARTBEAT at 1 Hz
of wall-clock time whatever the simulation's speed (a ground station declares the link
lost after a few seconds without one; no peer can change or stop it, as PX4 refuses to),
and at the default rates of ``STREAM_RATES_HZ`` in simulated time, changeable by
MAV_CMD_SET_MESSAGE_INTERVAL within ``MAX_INTERVAL_US``: SYS_STATUS, EXTENDED_SYS_STATE,
HOME_POSITION (also at once when home changes), ATTITUDE, ATTITUDE_QUATERNION,
LOCAL_POSITION_NED, GLOBAL_POSITION_INT, GPS_RAW_INT, the arm as NAMED_VALUE_FLOAT
(ARM_Q1, ARM_Q2) and DEBUG_VECT (ARM_TIP, world NED). Every datagram carries at least one
message: a step with nothing due sends nothing.

Answered: the connect sequence of QGroundControl and MAVSDK (AUTOPILOT_VERSION,
PROTOCOL_VERSION, HOME_POSITION and every streamed message by MAV_CMD_REQUEST_MESSAGE;
the older request commands), the parameter protocol (``GCSLink.parameters``), the mission
protocol for mission, fence and rally (plans are always empty: the vehicle has no
mission executor, so an upload of items is refused with MAV_MISSION_NO_SPACE), TIMESYNC,
MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_HOME (to where the vehicle is), and MAVLink FTP with a NAK (no file server). Any other
command gets MAV_RESULT_UNSUPPORTED at once.

Setpoints act only while armed: HIL_ACTUATOR_CONTROLS and SET_ACTUATOR_CONTROL_TARGET for
the rotors (the PX4 link's mapping), MAV_CMD_DO_SET_ACTUATOR for the tendons (param1-3
in [-1, 1] as common.xml defines them, the PX4 link's F = F_max (u + 1) / 2, so -1 is
slack; NaN = unchanged). Disarming zeroes all of them. Rotor setpoints older
than ``setpoint_timeout_s`` fall back to zero thrust. The simulation is paced to
wall-clock time times ``speed`` (0 = as fast as possible, else in [``SPEED_MIN``,
``SPEED_MAX``]); no wait lasts longer than ``MAX_WAIT_S``, so a speed change, a request or
a heartbeat is never held up by a slow pace.

The socket is bound to ``bind`` (default 127.0.0.1) and the telemetry target must be
reachable from it (:func:`open_link_socket` refuses it otherwise, before the plant loads);
a send that fails while running is counted and logged once per kind of error.

Every datagram is parsed on its own and every field sent is saturated to its MAVLink type
(``bridge.wire``). A step the plant refuses holds the vehicle at its last state (HEARTBEAT
says MAV_STATE_EMERGENCY, SYS_STATUS no sensor healthy, one STATUSTEXT says why) until MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
with param1 = 1 resets the plant (disarmed, every setpoint off).
"""

from __future__ import annotations

import errno
import ipaddress
import logging
import math
import re
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from acms_fmu.model.params import ACMSParams

from .encoding import REBOOT_AUTOPILOT, fix_global_int, global_int, velocity_ned_cm_s
from .frames import enu_to_ned, euler_enu_flu_to_ned_frd, geodetic_from_enu
from .mapping import ARMED, ActuatorMapping
from .sensors import RateGate, SensorParams
from .vehicle import AS_FAST_AS_POSSIBLE, SPEED_MAX, SPEED_MIN, HostStats, VehicleHost, check_speed
from .wire import SEND_TIMEOUT_S, addressed_to, centidegrees, message_id, parse_datagram

log = logging.getLogger("acms.bridge.gcs")

SYSTEM_ID, COMPONENT_ID = 1, mavlink.MAV_COMP_ID_AUTOPILOT1

# default stream rates (Hz); 0 = sent only on request (MAV_CMD_REQUEST_MESSAGE) or after
# MAV_CMD_SET_MESSAGE_INTERVAL. HEARTBEAT runs on wall-clock time, the others on simulated time.
# HOME_POSITION streams as PX4 streams it: MAVSDK requests it once on connect
# (TelemetryImpl::enable, cpp/src/mavsdk/plugins/telemetry/telemetry_impl.cpp), so its
# telemetry.home() subscription yields only on a HOME_POSITION that comes after that.
STREAM_RATES_HZ = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "GLOBAL_POSITION_INT": 10.0,
    "GPS_RAW_INT": 5.0,
    "NAMED_VALUE_FLOAT": 10.0,
    "DEBUG_VECT": 10.0,
    "HOME_POSITION": 1.0,
    "AUTOPILOT_VERSION": 0.0,
    "PROTOCOL_VERSION": 0.0,
}
HEARTBEAT_PERIOD_S = 1.0 / STREAM_RATES_HZ["HEARTBEAT"]  # wall-clock time
# SET_MESSAGE_INTERVAL param2: -1 stops a stream, 0 restores its default; a positive interval
# at most this (us; a minute: slower than that is no stream) and at least one step (faster is
# sent once a step). Anything else (NaN, infinite, other negatives) is DENIED.
MAX_INTERVAL_US = 60e6
STOP_STREAM_US, DEFAULT_INTERVAL_US = -1.0, 0.0

# pacing: times wall-clock time, 0 = as fast as possible. At the slowest a 4 ms step takes
# 0.4 s and the 50 Hz attitude comes at 0.5 Hz; slower paces are refused (by the link, its
# ACMS_SPEED parameter and --speed) rather than stretched into a link that seems dead.
# the longest the loop waits in one go (s, wall-clock time): it then looks at the pace,
# the heartbeat and the stop request again
MAX_WAIT_S = 0.05
DATAGRAMS_PER_WAIT = 64  # handled at most between two looks at the clock (a flood cannot stall stepping)

# What the vehicle does, for AUTOPILOT_VERSION.capabilities: MAVLink 2, COMMAND_INT, the
# mission protocol with MISSION_ITEM_INT for mission, fence and rally, float parameters.
# Not FTP (answered with a NAK), not attitude or position targets, not terrain.
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
)

# SYS_STATUS: the sensors the plant's state stands for (gyro, accelerometer, magnetometer,
# barometer, GPS), the attitude and position estimate (AHRS), the motor outputs and the
# pre-arm check are present; all enabled but the motor outputs, enabled while armed; all
# healthy while the plant steps with a finite state, none while it is held after a refused
# step. MAVSDK reads these (TelemetryImpl::process_sys_status,
# cpp/src/mavsdk/plugins/telemetry/telemetry_impl.cpp): gyro, accelerometer, magnetometer
# calibration ok when present and healthy, global and local position ok when GPS is present
# and healthy, armable when MAV_SYS_STATUS_PREARM_CHECK is healthy. No geofence is present
# or enabled, and its health bit says "no breach": MAVProxy 1.8.74 says "fence breach" when
# that bit is clear, present or not (MAVProxy/modules/mavproxy_fence.py, handle_sys_status).
# No battery is modelled.
SENSORS_PRESENT = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)
NO_FENCE_BREACH = mavlink.MAV_SYS_STATUS_GEOFENCE
COG_UNKNOWN = 65535  # GPS_RAW_INT.cog: "If unknown, set to: UINT16_MAX" (common.xml)
UINT16_MAX = 65535  # also voltage_battery's "not known"
STATUSTEXT_BYTES = 50  # STATUSTEXT.text is char[50]

# landed state: on the ground plane when the gear is within this height of it and the
# vertical speed below this (the ground contact settles to millimetres at rest)
LANDED_HEIGHT_TOLERANCE_M = 0.05
LANDED_SPEED_TOLERANCE_MS = 0.1

# MAVLink FTP (https://mavlink.io/en/services/ftp.html): header fields and the NAK answer
FTP_HEADER = struct.Struct("<HBBBBBxI")  # seq, session, opcode, size, req_opcode, burst_complete, pad, offset
FTP_OPCODE_NAK = 129
FTP_ERROR_UNKNOWN_COMMAND = 7
FTP_PAYLOAD_BYTES = 251

TENDON_ACTUATOR_SET = 0  # DO_SET_ACTUATOR param7: the tendons are outputs 1-3 of set 0
ARM_FORCE_MAGIC = 21196  # COMPONENT_ARM_DISARM param2: arm/disarm regardless of checks
SET_HOME_HERE = 1  # MAV_CMD_DO_SET_HOME param1: home at the current location
# the rotor setpoint timeout (s): --setpoint-timeout and ACMS_SP_TIMEOUT
SETPOINT_TIMEOUT_MIN_S, SETPOINT_TIMEOUT_MAX_S = 0.01, 60.0


class ProtocolVersionMessage(mavlink.MAVLink_message):
    """PROTOCOL_VERSION (300), which QGroundControl requests on connect
    (src/Vehicle/InitialConnectStateMachine.cc) but common.xml deprecated (2025-11) and
    pymavlink no longer generates: version, min_version, max_version (100 x MAVLink
    major version), spec and library version hashes (8 bytes each, zero: unknown)."""

    id = 300
    msgname = "PROTOCOL_VERSION"
    crc_extra = 217  # from the field list, as mavgen computes it (tests recompute it)
    payload = struct.Struct("<HHH8s8s")

    def __init__(self, version_: int, min_version: int, max_version: int):
        super().__init__(self.id, self.msgname)
        self.version, self.min_version, self.max_version = version_, min_version, max_version

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        body = self.payload.pack(self.version, self.min_version, self.max_version, bytes(8), bytes(8))
        return self._pack(mav, self.crc_extra, body, force_mavlink1=force_mavlink1)


MESSAGE_NAMES = {
    ProtocolVersionMessage.id
    if name == ProtocolVersionMessage.msgname
    else getattr(mavlink, f"MAVLINK_MSG_ID_{name}"): name
    for name in STREAM_RATES_HZ
}  # id -> name


def software_version() -> int:
    """AUTOPILOT_VERSION.flight_sw_version: major, minor, patch of this package and the
    FIRMWARE_VERSION_TYPE byte (development)."""
    major, minor, patch = (int(v or 0) for v in re.match(r"(\d+)\.?(\d*)\.?(\d*)", version("acms-fmu")).groups())
    return (major << 24) | (minor << 16) | (patch << 8) | mavlink.FIRMWARE_VERSION_TYPE_DEV


@dataclass
class Parameter:
    """One vehicle parameter (REAL32). ``write`` None: read-only; a PARAM_SET of it, or of
    a value neither in [low, high] nor one of ``also`` (a special value), is answered with
    the unchanged value (as PX4 and QGroundControl expect of a refused set)."""

    name: str
    read: Callable[[], float]
    write: Callable[[float], None] | None = None
    low: float = -math.inf
    high: float = math.inf
    also: tuple[float, ...] = ()

    def accepts(self, value: float) -> bool:
        """value as PARAM_SET carries it: a float32, so a bound counts as its float32 (0.01 is
        sent as 0.0099999998)."""
        low, high = (float(np.float32(b)) for b in (self.low, self.high))
        return math.isfinite(value) and (low <= value <= high or value in self.also)

    @property
    def valid_range(self) -> str:
        return f"[{self.low:g}, {self.high:g}]" + "".join(f" or {v:g}" for v in self.also)


def ipv4_endpoint(label: str, host: str, port: int) -> tuple[str, int]:
    """(address, port) of an IPv4 address or a host name; an address that does not parse
    (300.1.1.1) or an IPv6 one is refused here (ValueError starting with label), never
    handed to a name lookup."""
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        if re.fullmatch(r"[0-9.]+", host) or ":" in host:
            raise ValueError(f"{label}: {host} is not an IPv4 address") from None
        try:
            return socket.gethostbyname(host), port
        except OSError as exc:
            raise ValueError(f"{label}: unknown host {host} ({exc.strerror or exc})") from None
    if address.version != 4:
        raise ValueError(f"{label}: {host} is IPv6, not supported: give an IPv4 address")
    return str(address), port


def open_link_socket(target: tuple[str, int], bind: tuple[str, int]) -> socket.socket:
    """The link's UDP socket bound to ``bind``, once the route from it to ``target`` is known
    to exist: a connect on a probe socket checks the route without sending anything (a socket
    bound to 127.0.0.1 cannot reach another host; a broadcast address is refused). Raises
    ValueError naming the addresses otherwise."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        try:
            sock.bind(bind)
        except OSError as exc:
            raise ValueError(f"cannot bind to {bind[0]}:{bind[1]}: {exc.strerror or exc}") from None
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            probe.bind((bind[0], 0))
            probe.connect(target)
        except OSError as exc:
            raise ValueError(
                f"telemetry target {target[0]}:{target[1]} is not reachable from the bind address "
                f"{bind[0]}: {exc.strerror or exc}"
            ) from None
        finally:
            probe.close()
    except BaseException:
        sock.close()
        raise
    return sock


@dataclass
class GCSStats(HostStats):
    setpoints: int = 0
    setpoints_disarmed: int = 0  # setpoints ignored because the vehicle was disarmed
    commands: int = 0
    timeouts: int = 0  # rotor setpoints that fell back to zero thrust
    datagrams: int = 0
    send_errors: int = 0  # datagrams the system refused to send (each kind logged once)


class GCSLink(VehicleHost):
    log = log  # the module's logger, for what the host logs

    def __init__(
        self,
        fmu: Path,
        target: tuple[str, int] = ("127.0.0.1", 14550),
        bind: tuple[str, int] = ("127.0.0.1", 0),
        params: ACMSParams | None = None,
        sensors: SensorParams | None = None,
        mapping: ActuatorMapping | None = None,
        step_s: float = 0.004,
        speed: float = 1.0,
        setpoint_timeout_s: float = 0.5,
        ground: bool = True,
        initial_xi=None,
        wind=None,
    ):
        """target: where telemetry goes; bind: the socket's address (port 0: any);
        step_s: simulation step (s); speed: times wall-clock time, 0 = as fast as possible,
        else in [SPEED_MIN, SPEED_MAX]; setpoint_timeout_s: rotor setpoints older than this
        (s) fall back to zero thrust. Bad values and an unreachable target are refused
        (ValueError) before the plant FMU loads."""
        check_speed("speed", float(speed))
        if not (
            math.isfinite(setpoint_timeout_s) and SETPOINT_TIMEOUT_MIN_S <= setpoint_timeout_s <= SETPOINT_TIMEOUT_MAX_S
        ):
            raise ValueError(
                f"setpoint timeout {setpoint_timeout_s!r} s is invalid: must be in "
                f"[{SETPOINT_TIMEOUT_MIN_S:g}, {SETPOINT_TIMEOUT_MAX_S:g}] s"
            )
        self.sock = open_link_socket(target, bind)
        self.sock.settimeout(SEND_TIMEOUT_S)  # for sends: every receive waits in select first
        try:
            super().__init__(
                fmu,
                float(step_s),
                GCSStats(),
                SYSTEM_ID,
                COMPONENT_ID,
                params,
                sensors,
                mapping,
                ground,
                initial_xi,
                wind,
            )
        except BaseException:
            self.sock.close()
            raise
        p = self.params
        self.target = target
        self.speed = float(speed)
        self.setpoint_timeout_s = setpoint_timeout_s
        self.ground = ground
        self.gates = {name: RateGate(hz) for name, hz in STREAM_RATES_HZ.items() if hz > 0 and name != "HEARTBEAT"}
        self._next_heartbeat = time.monotonic()  # wall-clock time the next HEARTBEAT is due
        self._send_errors_logged: set = set()  # errno of each kind of send failure logged
        self._home_at_origin()
        self.armed = False
        self._refusal_reported = False  # the STATUSTEXT of a refused step, once a refusal
        self.last_setpoint = -math.inf  # simulation time of the last rotor setpoint
        self._wall0 = time.monotonic()  # wall-clock time of simulation time 0 (pacing)
        self._busy_s = 0.0  # wall time spent stepping and sending since the last SYS_STATUS
        self._busy_since = time.monotonic()
        self.parameters = [
            # the plant FMU's physical parameters are fixed when it is instantiated
            Parameter("ACMS_MASS", lambda: p.total_mass),  # kg, UAV and arm
            Parameter("ACMS_ARM_LEN", lambda: p.arm.length),  # m
            Parameter("ACMS_T_MAX", lambda: self.mapping.max_thrust),  # N per rotor at control 1
            Parameter("ACMS_F_MAX", lambda: self.mapping.max_tension),  # N per tendon at control 1
            # s: rotor setpoints older than this fall back to zero thrust
            Parameter(
                "ACMS_SP_TIMEOUT",
                lambda: self.setpoint_timeout_s,
                self._set_setpoint_timeout,
                SETPOINT_TIMEOUT_MIN_S,
                SETPOINT_TIMEOUT_MAX_S,
            ),
            # times wall-clock time, 0 = as fast as possible
            Parameter("ACMS_SPEED", lambda: self.speed, self._set_speed, SPEED_MIN, SPEED_MAX, (AS_FAST_AS_POSSIBLE,)),
        ]
        self.builders = {
            "HEARTBEAT": self._heartbeat,
            "SYS_STATUS": self._sys_status,
            "EXTENDED_SYS_STATE": self._extended_sys_state,
            "ATTITUDE": self._attitude,
            "ATTITUDE_QUATERNION": self._attitude_quaternion,
            "LOCAL_POSITION_NED": self._local_position,
            "GLOBAL_POSITION_INT": self._global_position,
            "GPS_RAW_INT": self._gps_raw,
            "NAMED_VALUE_FLOAT": self._arm_angles,
            "DEBUG_VECT": self._arm_tip,
            "HOME_POSITION": self._home_position,
            "AUTOPILOT_VERSION": self._autopilot_version,
            "PROTOCOL_VERSION": self._protocol_version,
        }

    # --- parameters -------------------------------------------------------------------
    def _set_setpoint_timeout(self, value: float) -> None:
        self.setpoint_timeout_s = value

    def _set_speed(self, value: float) -> None:
        self.speed = value
        if value > 0:  # keep the current simulation time at the current wall-clock time
            self._wall0 = time.monotonic() - self.time_us * 1e-6 / value

    def _param_value(self, index: int):
        prm = self.parameters[index]
        return self.mav.param_value_encode(
            prm.name.encode(), float(prm.read()), mavlink.MAV_PARAM_TYPE_REAL32, len(self.parameters), index
        )

    def _param_index(self, name) -> int | None:
        name = name.decode(errors="replace") if isinstance(name, bytes) else name
        return next((i for i, prm in enumerate(self.parameters) if prm.name == name.rstrip("\0")), None)

    def _on_param_set(self, msg) -> list:
        i = self._param_index(msg.param_id)
        if i is None:
            log.warning("PARAM_SET of unknown parameter %r ignored", msg.param_id)
            return []
        prm, value = self.parameters[i], float(msg.param_value)
        if prm.write is None or not prm.accepts(value):
            log.warning(
                "PARAM_SET %s = %g refused (%s)",
                prm.name,
                value,
                "read-only" if prm.write is None else f"outside {prm.valid_range}",
            )
        else:
            prm.write(value)
        return [self._param_value(i)]

    # --- messages in ------------------------------------------------------------------
    def handle(self, msg, sender) -> None:
        if self.is_bad_data(msg):
            return
        kind = msg.get_type()
        if not addressed_to(msg, SYSTEM_ID, COMPONENT_ID):
            return
        handler = self.HANDLERS.get(kind)
        if handler is None:
            if kind not in self.IGNORED:
                self.stats.unknown_messages += 1
            return
        self._send(self.guarded(kind, lambda: handler(self, msg), []), sender)

    def _rotor_setpoint(self, controls, mode: int) -> None:
        self.last_setpoint = self.time_us * 1e-6
        self.stats.setpoints += 1
        if not self.armed:
            self.stats.setpoints_disarmed += 1
            return
        self.apply_controls(controls, mode, tendons=False)  # the tendons: MAV_CMD_DO_SET_ACTUATOR

    def _on_hil_actuator_controls(self, msg) -> list:
        self._rotor_setpoint(list(msg.controls), msg.mode)
        return []

    def _on_set_actuator_control_target(self, msg) -> list:
        if msg.group_mlx == 0:  # group 0: the flight-control outputs, our rotors
            self._rotor_setpoint(list(msg.controls) + [0.0] * 8, ARMED)
        return []

    def _on_command(self, msg) -> list:
        """COMMAND_LONG and COMMAND_INT (whose param5, param6 are x, y): COMMAND_ACK first,
        then what was requested."""
        self.stats.commands += 1
        if msg.get_type() == "COMMAND_INT":
            params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
        else:
            params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        result, extra = self._command(msg.command, params)
        ack = self.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        return [ack] + extra

    def _command(self, command: int, p: list) -> tuple[int, list]:
        m = mavlink
        if command == m.MAV_CMD_COMPONENT_ARM_DISARM:
            arm, forced = p[0] == 1.0, p[1] == ARM_FORCE_MAGIC
            if arm and not forced and self.plant.refusal is not None:
                # the pre-arm check SYS_STATUS reports fails: refused as PX4's Commander refuses
                # an arming its checks deny (TEMPORARILY_REJECTED, src/modules/commander/Commander.cpp)
                return m.MAV_RESULT_TEMPORARILY_REJECTED, []
            self._arm(arm, forced)
            return m.MAV_RESULT_ACCEPTED, []
        if command == m.MAV_CMD_DO_SET_ACTUATOR:
            if p[6] != TENDON_ACTUATOR_SET:
                return m.MAV_RESULT_DENIED, []  # no such actuator set
            if not self.armed:
                return m.MAV_RESULT_TEMPORARILY_REJECTED, []  # setpoints act only while armed
            self.apply_tendon_controls(p[:3])  # as on the PX4 link
            return m.MAV_RESULT_ACCEPTED, []
        if command == m.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(p[0], p[1])
        if command == m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self._request_message(m.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0)
        if command == m.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            return self._request_message(ProtocolVersionMessage.id, 0)
        if command == m.MAV_CMD_GET_HOME_POSITION:
            return self._request_message(m.MAVLINK_MSG_ID_HOME_POSITION, 0)
        if command == m.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_message_interval(p[0], p[1]), []
        if command == m.MAV_CMD_GET_MESSAGE_INTERVAL:
            return self._request_message(m.MAVLINK_MSG_ID_MESSAGE_INTERVAL, p[0])
        if command == m.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and p[0] == REBOOT_AUTOPILOT:
            self._reboot()
            return m.MAV_RESULT_ACCEPTED, self._home_position()  # home is --home again
        if command == m.MAV_CMD_DO_SET_HOME:
            if p[0] != SET_HOME_HERE:
                return m.MAV_RESULT_DENIED, []  # a given location: not supported, only here
            self._set_home_here()
            return m.MAV_RESULT_ACCEPTED, self._home_position()
        return m.MAV_RESULT_UNSUPPORTED, []

    def _reboot(self) -> None:
        """The plant from its initial state, disarmed, home at --home (the link's clock goes on)."""
        log.info("reboot requested: the plant restarts from its initial state")
        self._arm(False, False)
        self.plant.reset()
        self._refusal_reported = False
        self._home_at_origin()

    def _home_at_origin(self) -> None:
        """Home at --home, the local frame's origin (home_ned: local NED, m; home_geodetic:
        lat, lon in deg, alt in m MSL), until MAV_CMD_DO_SET_HOME moves it."""
        s = self.sensor_params
        self.home_ned = np.zeros(3)
        self.home_geodetic = (s.home_lat_deg, s.home_lon_deg, s.home_alt_m)

    def _set_home_here(self) -> None:
        s, position = self.sensor_params, self.plant.position
        self.home_ned = enu_to_ned(position)
        self.home_geodetic = geodetic_from_enu(*position, s.home_lat_deg, s.home_lon_deg, s.home_alt_m)
        log.info("home set to the vehicle's position: %.7f deg, %.7f deg, %.2f m", *self.home_geodetic)

    def _arm(self, arm: bool, forced: bool) -> None:
        if arm != self.armed:
            log.info("%s%s", "armed" if arm else "disarmed", " (forced)" if forced else "")
        self.armed = arm
        if not arm:  # every output off, and no old setpoint comes back on re-arming
            self.actuators_off()

    def _request_message(self, msg_id: float, param2: float) -> tuple[int, list]:
        """ACCEPTED and the message, or DENIED for one this vehicle cannot produce (as PX4's
        MavlinkReceiver::handle_request_message_command answers). MESSAGE_INTERVAL: of the
        message param2 names, -1 if it is not sent."""
        if msg_id == mavlink.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            about = message_id(param2)
            if about is None or about > UINT16_MAX:  # MESSAGE_INTERVAL.message_id is a uint16
                return mavlink.MAV_RESULT_DENIED, []
            name = MESSAGE_NAMES.get(about)
            gate = self.gates.get(name)
            interval = -1 if gate is None else gate.period_us
            if name == "HEARTBEAT":
                interval = round(HEARTBEAT_PERIOD_S * 1e6)
            return mavlink.MAV_RESULT_ACCEPTED, [self.mav.message_interval_encode(about, interval)]
        name = MESSAGE_NAMES.get(message_id(msg_id))
        if name is None:
            return mavlink.MAV_RESULT_DENIED, []
        return mavlink.MAV_RESULT_ACCEPTED, self.builders[name]()

    def _set_message_interval(self, msg_id: float, interval_us: float) -> int:
        """param2: interval in us, -1 = stop, 0 = the default rate, else at most
        MAX_INTERVAL_US (faster than one step is sent once per step); any other value is
        DENIED. Any change of HEARTBEAT is FAILED, as PX4 answers it (MavlinkReceiver::
        set_message_interval returns PX4_ERROR for MAVLINK_MSG_ID_HEARTBEAT, and the command
        is answered VEHICLE_CMD_RESULT_FAILED, src/modules/mavlink/mavlink_receiver.cpp)."""
        name = MESSAGE_NAMES.get(message_id(msg_id))
        if name == "HEARTBEAT":
            return mavlink.MAV_RESULT_FAILED
        valid = interval_us in (STOP_STREAM_US, DEFAULT_INTERVAL_US) or 0 < interval_us <= MAX_INTERVAL_US
        if name is None or not valid:
            return mavlink.MAV_RESULT_DENIED
        if interval_us == DEFAULT_INTERVAL_US:
            hz = STREAM_RATES_HZ[name]
        elif interval_us == STOP_STREAM_US:
            hz = 0.0
        else:
            hz = min(1e6 / interval_us, 1e6 / self.step_us)
        if hz > 0:
            self.gates[name] = RateGate(hz)
        else:
            self.gates.pop(name, None)
        return mavlink.MAV_RESULT_ACCEPTED

    def _on_param_request_list(self, msg) -> list:
        return [self._param_value(i) for i in range(len(self.parameters))]

    def _on_param_request_read(self, msg) -> list:
        # param_index -1: by name (MAVLink parameter protocol)
        i = self._param_index(msg.param_id) if msg.param_index < 0 else msg.param_index
        if i is None or not 0 <= i < len(self.parameters):
            log.warning("PARAM_REQUEST_READ of unknown parameter %r / index %d", msg.param_id, msg.param_index)
            return []
        return [self._param_value(i)]

    def _mission_ack(self, msg, result: int):
        return self.mav.mission_ack_encode(
            msg.get_srcSystem(),
            msg.get_srcComponent(),
            result,
            getattr(msg, "mission_type", mavlink.MAV_MISSION_TYPE_MISSION),
        )

    def _on_mission_request_list(self, msg) -> list:
        # every plan (mission, fence, rally) is empty
        return [self.mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type)]

    def _on_mission_upload(self, msg) -> list:
        """MISSION_COUNT starts an upload; an empty one clears the plan (accepted), items are
        refused: the vehicle stores none (no mission executor)."""
        empty = msg.get_type() == "MISSION_COUNT" and msg.count == 0
        return [self._mission_ack(msg, mavlink.MAV_MISSION_ACCEPTED if empty else mavlink.MAV_MISSION_NO_SPACE)]

    def _on_mission_clear_all(self, msg) -> list:
        return [self._mission_ack(msg, mavlink.MAV_MISSION_ACCEPTED)]

    def _on_mission_request(self, msg) -> list:
        return [self._mission_ack(msg, mavlink.MAV_MISSION_INVALID_SEQUENCE)]  # no item exists

    def _on_timesync(self, msg) -> list:
        if msg.tc1 != 0:
            return []  # a reply to someone else's request
        # tc1: the vehicle's clock (simulation time, as in time_boot_ms) in ns; never 0,
        # which would mark the answer as a request
        return [self.mav.timesync_encode(max(self.time_us * 1000, 1), msg.ts1)]

    def _on_file_transfer(self, msg) -> list:
        seq, session, opcode, *_ = FTP_HEADER.unpack(bytes(msg.payload[: FTP_HEADER.size]))
        body = FTP_HEADER.pack((seq + 1) & 0xFFFF, session, FTP_OPCODE_NAK, 1, opcode, 0, 0)
        body += bytes([FTP_ERROR_UNKNOWN_COMMAND])
        return [
            self.mav.file_transfer_protocol_encode(
                0, msg.get_srcSystem(), msg.get_srcComponent(), list(body.ljust(FTP_PAYLOAD_BYTES, b"\0"))
            )
        ]

    HANDLERS = {
        "HIL_ACTUATOR_CONTROLS": _on_hil_actuator_controls,
        "SET_ACTUATOR_CONTROL_TARGET": _on_set_actuator_control_target,
        "COMMAND_LONG": _on_command,
        "COMMAND_INT": _on_command,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
        "MISSION_REQUEST_LIST": _on_mission_request_list,
        "MISSION_COUNT": _on_mission_upload,
        "MISSION_ITEM": _on_mission_upload,
        "MISSION_ITEM_INT": _on_mission_upload,
        "MISSION_CLEAR_ALL": _on_mission_clear_all,
        "MISSION_REQUEST": _on_mission_request,
        "MISSION_REQUEST_INT": _on_mission_request,
        "TIMESYNC": _on_timesync,
        "FILE_TRANSFER_PROTOCOL": _on_file_transfer,
    }
    # known and needing no answer: the ground station's own heartbeat and clock, the end of
    # a mission download, the deprecated stream request (rates: MAV_CMD_SET_MESSAGE_INTERVAL)
    IGNORED = frozenset({"HEARTBEAT", "SYSTEM_TIME", "MISSION_ACK", "REQUEST_DATA_STREAM"})

    def _receive(self, timeout: float) -> None:
        """Handle the datagrams that arrive within timeout (s, at most MAX_WAIT_S): wait for
        the first, then take those already there (at most DATAGRAMS_PER_WAIT)."""
        wait = min(max(timeout, 0.0), MAX_WAIT_S)
        for _ in range(DATAGRAMS_PER_WAIT):
            r, _, _ = select.select([self.sock], [], [], wait)
            if not r:
                return
            try:
                data, sender = self.sock.recvfrom(65536)
            except OSError:  # an ICMP error of an earlier send, reported on this socket
                return
            for m in parse_datagram(data):
                self.handle(m, sender)
            wait = 0.0

    # --- messages out -----------------------------------------------------------------
    def _send(self, msgs, to: tuple[str, int] | None = None) -> None:
        """One datagram with these messages, to ``to`` or the telemetry target; nothing
        when there are none (an empty datagram makes MAVProxy sleep 0.1 s)."""
        if not msgs:
            return
        to = to or self.target
        try:
            self.outbox.send(lambda frame: self.sock.sendto(frame, to), msgs)
        except OSError as exc:
            # telemetry is fire-and-forget (nobody listening yet is ordinary), but a failure
            # is never silent: each kind is logged once and every one counted
            self.stats.send_errors += 1
            kind = exc.errno or type(exc).__name__
            if kind not in self._send_errors_logged:
                self._send_errors_logged.add(kind)
                hint = " (nobody listening there yet?)" if exc.errno == errno.ECONNREFUSED else ""
                log.warning(
                    "send to %s:%d failed: %s%s; further failures of this kind are counted, not logged",
                    to[0],
                    to[1],
                    exc.strerror or exc,
                    hint,
                )
            return
        self.stats.datagrams += 1

    def telemetry(self) -> list:
        out = []
        if self.plant.refusal is not None and not self._refusal_reported:
            self._refusal_reported = True
            text = f"plant refused a step at t={self.plant.time:.3f} s: held; reboot resets"
            out.append(self.mav.statustext_encode(mavlink.MAV_SEVERITY_ERROR, text.encode()[:STATUSTEXT_BYTES]))
        for name, gate in list(self.gates.items()):
            if gate.due(self.time_us):
                out += self.builders[name]()
        return out

    @property
    def _ms(self) -> int:
        return self.time_us // 1000

    def _heartbeat(self) -> list:
        base = ARMED if self.armed else 0
        state = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        if self.plant.refusal is not None:
            state = mavlink.MAV_STATE_EMERGENCY  # the vehicle is held: it no longer flies
        return [self.mav.heartbeat_encode(mavlink.MAV_TYPE_OCTOROTOR, mavlink.MAV_AUTOPILOT_GENERIC, base, 0, state)]

    def _sys_status(self) -> list:
        now = time.monotonic()
        load = int(min(1000, round(1000 * self._busy_s / max(now - self._busy_since, 1e-9))))  # per mille
        self._busy_s, self._busy_since = 0.0, now
        enabled = SENSORS_PRESENT if self.armed else SENSORS_PRESENT & ~mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        # a held plant (a refused step; its outputs were not finite or it failed) reports
        # nothing true any more: every sensor unhealthy, the pre-arm check failing
        health = (SENSORS_PRESENT if self.plant.refusal is None else 0) | NO_FENCE_BREACH
        return [
            self.mav.sys_status_encode(SENSORS_PRESENT, enabled, health, load, UINT16_MAX, -1, -1, 0, 0, 0, 0, 0, 0)
        ]

    def landed(self) -> bool:
        """On the ground plane: the gear within a tolerance of it, at rest vertically."""
        if not self.ground:
            return False
        p, pl = self.params, self.plant
        rest_z = p.environment.ground_height + p.uav.gear_height
        return bool(
            pl.position[2] - rest_z < LANDED_HEIGHT_TOLERANCE_M and abs(pl.velocity[2]) < LANDED_SPEED_TOLERANCE_MS
        )

    def _extended_sys_state(self) -> list:
        landed = mavlink.MAV_LANDED_STATE_ON_GROUND if self.landed() else mavlink.MAV_LANDED_STATE_IN_AIR
        return [self.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)]

    def _attitude(self) -> list:
        roll, pitch, yaw = euler_enu_flu_to_ned_frd(*self.plant.xi[3:6])
        return [self.mav.attitude_encode(self._ms, roll, pitch, yaw, *self.body_rate_frd)]

    def _attitude_quaternion(self) -> list:
        return [
            self.mav.attitude_quaternion_encode(
                self._ms, *self.quaternion_ned_frd, *self.body_rate_frd, [1.0, 0.0, 0.0, 0.0]
            )
        ]

    def _local_position(self) -> list:
        return [self.mav.local_position_ned_encode(self._ms, *enu_to_ned(self.plant.position), *self.velocity_ned)]

    def _global_position(self) -> list:
        pl = self.plant
        fix = self.gps_fix()
        yaw = euler_enu_flu_to_ned_frd(*pl.xi[3:6])[2]
        # degE7, mm, cm/s (int16: saturated beyond 327 m/s), cdeg
        return [
            self.mav.global_position_int_encode(
                self._ms,
                *fix_global_int(fix),
                pl.position[2] * 1e3,
                *velocity_ned_cm_s(pl.velocity),
                centidegrees(math.degrees(yaw)),
            )
        ]

    def _gps_raw(self) -> list:
        fix = self.gps_fix()
        cog = centidegrees(fix["course_deg"]) if fix["course_known"] else COG_UNKNOWN  # at rest: no course
        return [
            self.mav.gps_raw_int_encode(
                self.time_us,
                mavlink.GPS_FIX_TYPE_3D_FIX,
                *fix_global_int(fix),
                30,
                40,
                fix["ground_speed"] * 100,
                cog,
                12,
            )
        ]

    def _arm_angles(self) -> list:
        return [
            self.mav.named_value_float_encode(self._ms, b"ARM_Q1", float(self.plant.q1)),
            self.mav.named_value_float_encode(self._ms, b"ARM_Q2", float(self.plant.q2)),
        ]

    def _arm_tip(self) -> list:
        return [self.mav.debug_vect_encode(b"ARM_TIP", self.time_us, *enu_to_ned(self.plant.tip))]

    def _home_position(self) -> list:
        """Home: at ``--home``, the origin of the local frame (LOCAL_POSITION_NED and
        GLOBAL_POSITION_INT.relative_alt are relative to that origin), until
        MAV_CMD_DO_SET_HOME puts it where the vehicle is (x, y, z: local NED, m)."""
        return [
            self.mav.home_position_encode(
                *global_int(*self.home_geodetic), *self.home_ned, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self.time_us
            )
        ]

    def _autopilot_version(self) -> list:
        return [
            self.mav.autopilot_version_encode(
                CAPABILITIES, software_version(), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0
            )
        ]

    def _protocol_version(self) -> list:
        return [ProtocolVersionMessage(200, 200, 200)]  # it speaks MAVLink 2 only

    # --- the loop ---------------------------------------------------------------------
    def advance(self) -> None:
        t = self.time_us * 1e-6
        if t - self.last_setpoint > self.setpoint_timeout_s and np.any(self.thrusts):
            self.thrusts = np.zeros_like(self.thrusts)  # stale setpoint: fall back to zero thrust
            self.stats.timeouts += 1
            log.warning("rotor setpoint older than %.2f s at t = %.3f s: zero thrust", self.setpoint_timeout_s, t)
        super().advance()

    def _heartbeat_if_due(self) -> None:
        """HEARTBEAT once a second of wall-clock time, whatever the pace."""
        now = time.monotonic()
        if now >= self._next_heartbeat:
            self._send(self._heartbeat())
            self._next_heartbeat = max(self._next_heartbeat + HEARTBEAT_PERIOD_S, now)

    def _until_next_step(self) -> float:
        """Wall-clock seconds until the next step is due at the current pace (re-read each
        time: a PARAM_SET of ACMS_SPEED applies at once)."""
        if self.speed == AS_FAST_AS_POSSIBLE:
            return 0.0
        return self._wall0 + self.time_us * 1e-6 / self.speed - time.monotonic()

    def run(self, stop: threading.Event, duration: float | None = None) -> None:
        """Step, send and answer until ``stop`` is set or ``duration`` (simulated s) is reached."""
        self._wall0 = time.monotonic() - (self.time_us * 1e-6 / self.speed if self.speed > 0 else 0.0)
        self._heartbeat_if_due()
        self._send(self.telemetry())
        while not stop.is_set() and (duration is None or self.time_us * 1e-6 < duration):
            self._heartbeat_if_due()
            wait = self._until_next_step()
            if wait > 0:  # in slices, so that the heartbeat, a new pace and a stop are seen
                self._receive(min(wait, self._next_heartbeat - time.monotonic()))
                continue
            self._receive(0.0)
            busy0 = time.monotonic()
            self.advance()
            self._send(self.telemetry())
            self._busy_s += time.monotonic() - busy0

    def close(self) -> None:
        self.sock.close()
        super().close()
