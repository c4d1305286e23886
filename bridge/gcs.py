"""Ground-station and external-controller link: the simulated vehicle as a MAVLink system
on UDP, seen by QGroundControl, MAVSDK or MAVProxy.

Out (system 1, component 1, MAV_AUTOPILOT_GENERIC): HEARTBEAT 1 Hz, SYS_STATUS 1 Hz,
ATTITUDE and ATTITUDE_QUATERNION 50 Hz, LOCAL_POSITION_NED 30 Hz, GLOBAL_POSITION_INT
10 Hz, GPS_RAW_INT 5 Hz, and the arm as NAMED_VALUE_FLOAT (ARM_Q1, ARM_Q2) and DEBUG_VECT
(ARM_TIP, world NED) at 10 Hz; PARAM_REQUEST_LIST is answered with the vehicle's key
parameters. In: HIL_ACTUATOR_CONTROLS and SET_ACTUATOR_CONTROL_TARGET for the rotors
(the same mapping as the PX4 link: T = T_max u^2), MAV_CMD_DO_SET_ACTUATOR for the tendons
(param1-3 in [0, 1] of F_max, NaN = unchanged; acknowledged with COMMAND_ACK). Rotor
setpoints older than ``setpoint_timeout_s`` fall back to zero thrust. The simulation is
paced to wall-clock time times ``speed`` (0 = as fast as possible).
"""
from __future__ import annotations

import logging
import math
import select
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from acms_fmu.frames import enu_to_ned, euler_enu_flu_to_ned_frd, flu_to_frd, quat_enu_flu_to_ned_frd
from acms_fmu.params import ACMSParams
from acms_fmu.sensors import RateGate, SensorParams, SensorSuite

from .mapping import ARMED, ActuatorMapping
from .plant_host import FMUPlant, bridge_plant_parameters

log = logging.getLogger("acms.bridge.gcs")

RATES_HZ = {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "ATTITUDE": 50.0, "ATTITUDE_QUATERNION": 50.0,
            "LOCAL_POSITION_NED": 30.0, "GLOBAL_POSITION_INT": 10.0, "GPS_RAW_INT": 5.0, "ARM": 10.0}


@dataclass
class GCSStats:
    steps: int = 0
    setpoints: int = 0
    commands: int = 0
    bad_data: int = 0
    unknown_messages: int = 0
    timeouts: int = 0
    sent: dict = field(default_factory=dict)


class GCSLink:
    def __init__(self, fmu: Path, target: tuple[str, int] = ("127.0.0.1", 14550), bind: tuple[str, int] = ("127.0.0.1", 0),
                 params: ACMSParams | None = None, sensors: SensorParams | None = None,
                 mapping: ActuatorMapping | None = None, step_s: float = 0.004, speed: float = 1.0,
                 setpoint_timeout_s: float = 0.5, ground: bool = True, initial_xi=None):
        self.params = params or ACMSParams()
        p = self.params
        self.mapping = mapping or ActuatorMapping(p.rotors.count, p.rotors.max_thrust, p.tendons.max_tension)
        self.sensor_params = sensors or SensorParams()
        self.target, self.speed, self.step_s = target, float(speed), float(step_s)
        self.setpoint_timeout_s = setpoint_timeout_s
        fmu_params = bridge_plant_parameters(p, ground, initial_xi)
        self.plant = FMUPlant(Path(fmu), self.step_s, fmu_params, p.rotors.count)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(bind)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        self.stats = GCSStats()
        self.gates = {k: RateGate(v) for k, v in RATES_HZ.items()}
        self.sensors = SensorSuite(self.sensor_params)
        self.thrusts = np.zeros(p.rotors.count)
        self.tensions = np.zeros(3)
        self.armed = False
        self.last_setpoint = -math.inf  # simulation time of the last rotor setpoint
        self.time_us = 0
        self.param_table = [("ACMS_MASS", p.total_mass), ("ACMS_ARM_LEN", p.arm.length),
                            ("ACMS_T_MAX", p.rotors.max_thrust), ("ACMS_F_MAX", p.tendons.max_tension)]

    # --- messages in ------------------------------------------------------------------
    def handle(self, msg, sender) -> None:
        kind = msg.get_type()
        t = self.time_us * 1e-6
        if kind == "BAD_DATA":
            self.stats.bad_data += 1
        elif kind == "HIL_ACTUATOR_CONTROLS":
            self.thrusts, _ = self.mapping.apply(list(msg.controls), msg.mode)
            self.armed = bool(msg.mode & ARMED)
            self.last_setpoint = t
            self.stats.setpoints += 1
        elif kind == "SET_ACTUATOR_CONTROL_TARGET" and msg.group_mlx == 0:
            self.thrusts, _ = self.mapping.apply(list(msg.controls) + [0.0] * 8, ARMED)
            self.armed = True
            self.last_setpoint = t
            self.stats.setpoints += 1
        elif kind == "COMMAND_LONG":
            self.stats.commands += 1
            result = mavlink.MAV_RESULT_UNSUPPORTED
            if msg.command == mavlink.MAV_CMD_DO_SET_ACTUATOR:
                for i, v in enumerate((msg.param1, msg.param2, msg.param3)):
                    if math.isfinite(v):
                        self.tensions[i] = self.mapping.max_tension * min(max(v, 0.0), 1.0)
                result = mavlink.MAV_RESULT_ACCEPTED
            self._send([self.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(),
                                                    msg.get_srcComponent())])
        elif kind == "PARAM_REQUEST_LIST":
            n = len(self.param_table)
            self._send([self.mav.param_value_encode(name.encode(), float(v), mavlink.MAV_PARAM_TYPE_REAL32, n, i)
                        for i, (name, v) in enumerate(self.param_table)])
        elif kind not in ("HEARTBEAT", "PARAM_REQUEST_READ", "REQUEST_DATA_STREAM", "SYSTEM_TIME", "TIMESYNC"):
            self.stats.unknown_messages += 1

    def _poll(self, timeout: float) -> None:
        end = time.monotonic() + max(timeout, 0.0)
        while True:
            r, _, _ = select.select([self.sock], [], [], max(0.0, end - time.monotonic()))
            if not r:
                return
            try:
                data, sender = self.sock.recvfrom(65536)
            except OSError:
                return
            for m in self.mav.parse_buffer(data) or []:
                self.handle(m, sender)
            if time.monotonic() >= end:
                return

    # --- messages out -----------------------------------------------------------------
    def _send(self, msgs) -> None:
        try:
            self.sock.sendto(b"".join(m.pack(self.mav) for m in msgs), self.target)
        except OSError:
            return  # nobody listening yet: telemetry is fire-and-forget
        for m in msgs:
            self.stats.sent[m.get_type()] = self.stats.sent.get(m.get_type(), 0) + 1

    def telemetry(self) -> list:
        t, pl = self.time_us, self.plant
        ms = t // 1000
        out = []
        g = self.gates
        if g["HEARTBEAT"].due(t):
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (ARMED if self.armed else 0)
            out.append(self.mav.heartbeat_encode(mavlink.MAV_TYPE_OCTOROTOR, mavlink.MAV_AUTOPILOT_GENERIC, base, 0,
                                                 mavlink.MAV_STATE_ACTIVE))
        if g["SYS_STATUS"].due(t):
            out.append(self.mav.sys_status_encode(0, 0, 0, 0, 16000, -1, -1, 0, 0, 0, 0, 0, 0))
        roll, pitch, yaw = euler_enu_flu_to_ned_frd(*pl.xi[3:6])
        rates = flu_to_frd(pl.body_rate)
        if g["ATTITUDE"].due(t):
            out.append(self.mav.attitude_encode(ms, roll, pitch, yaw, *rates))
        if g["ATTITUDE_QUATERNION"].due(t):
            q = quat_enu_flu_to_ned_frd(pl.quaternion)
            out.append(self.mav.attitude_quaternion_encode(ms, *q, *rates, [1.0, 0.0, 0.0, 0.0]))
        pos, vel = enu_to_ned(pl.position), enu_to_ned(pl.velocity)
        if g["LOCAL_POSITION_NED"].due(t):
            out.append(self.mav.local_position_ned_encode(ms, *pos, *vel))
        fix = None
        if g["GLOBAL_POSITION_INT"].due(t):
            fix = self.sensors.gps(pl.position, pl.velocity)
            heading = int(round(math.degrees(yaw) % 360.0 * 100))
            out.append(self.mav.global_position_int_encode(
                ms, int(round(fix["lat_deg"] * 1e7)), int(round(fix["lon_deg"] * 1e7)), int(round(fix["alt_m"] * 1e3)),
                int(round(pl.position[2] * 1e3)), *(int(round(v * 100)) for v in vel), heading))
        if g["GPS_RAW_INT"].due(t):
            fix = fix or self.sensors.gps(pl.position, pl.velocity)
            out.append(self.mav.gps_raw_int_encode(
                t, 3, int(round(fix["lat_deg"] * 1e7)), int(round(fix["lon_deg"] * 1e7)), int(round(fix["alt_m"] * 1e3)),
                30, 40, int(round(fix["ground_speed"] * 100)), int(round(fix["course_deg"] * 100)) % 36000, 12))
        if g["ARM"].due(t):
            tip = enu_to_ned(pl.tip)
            out += [self.mav.named_value_float_encode(ms, b"ARM_Q1", float(pl.q1)),
                    self.mav.named_value_float_encode(ms, b"ARM_Q2", float(pl.q2)),
                    self.mav.debug_vect_encode(b"ARM_TIP", t, *tip)]
        return out

    # --- the loop ---------------------------------------------------------------------
    def advance(self) -> None:
        t = self.time_us * 1e-6
        if t - self.last_setpoint > self.setpoint_timeout_s and np.any(self.thrusts):
            self.thrusts = np.zeros_like(self.thrusts)  # stale setpoint: fall back to zero thrust
            self.stats.timeouts += 1
            log.warning("rotor setpoint older than %.2f s at t = %.3f s: zero thrust", self.setpoint_timeout_s, t)
        self.plant.step(self.thrusts, self.tensions)
        self.time_us += int(round(self.step_s * 1e6))
        self.stats.steps += 1

    def run(self, stop: threading.Event, duration: float | None = None) -> None:
        wall0 = time.monotonic()
        self._send(self.telemetry())
        while not stop.is_set() and (duration is None or self.time_us * 1e-6 < duration):
            if self.speed > 0:
                due = wall0 + self.time_us * 1e-6 / self.speed
                self._poll(due - time.monotonic())
            else:
                self._poll(0.0)
            self.advance()
            self._send(self.telemetry())

    def close(self) -> None:
        self.sock.close()
        self.plant.close()
