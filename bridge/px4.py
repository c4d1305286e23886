"""PX4's simulator API over TCP, in lockstep, with the plant FMU as the vehicle.

PX4 (the client) connects to 127.0.0.1:4560 + instance. The bridge sends HIL_SENSOR every
4 ms of simulated time, HIL_GPS at 10 Hz and HIL_STATE_QUATERNION at the interval PX4 asks
for (MAV_CMD_SET_MESSAGE_INTERVAL), with realistic seeded sensor noise unless told
otherwise (PX4 rejects noiseless sensors as stale). ``time_usec`` is the simulation time
plus one step, never 0: PX4 sets its clock from it and sends no actuator output stamped 0
(SimulatorMavlink::send_controls). HIL_GPS's ``time_usec`` is UTC instead (the wall-clock
time the run started plus the simulation time): PX4 copies it into the GPS report's
``time_utc_usec`` (SimulatorMavlink::handle_message_hil_gps), the UTC time by which its
logger dates the flight log and MAVLink's SYSTEM_TIME tells ground stations.

Until the first HIL_ACTUATOR_CONTROLS arrives the bridge free-runs at wall-clock pace with
zero inputs. From then on it advances one step per actuator message that answers the
newest HIL_SENSOR: PX4 stamps HIL_ACTUATOR_CONTROLS with its clock, i.e. the time of the
last HIL_SENSOR it read, so a message stamped earlier (a duplicate, or one that arrives
after its step was taken) only updates the held inputs and never advances the clock twice.
If no answer comes within ``lockstep_timeout_s`` (one lost message would otherwise stall
PX4 and the bridge forever) it steps with the held inputs and counts a held step.
Gazebo-classic waits 10 ms while armed (``src/mavlink_interface.cpp`` since 00ac441; 1000 ms
before, PX4's own receive timeout in SimulatorMavlink::run), jMAVSim waits without bound
(one step per actuator message); the default 0.1 s keeps a slow autopilot cycle in lockstep
and costs a tenth of a second per lost message.

A dropped client is survived: the bridge waits for the next connection and resets the
plant (or continues, by flag). So is one that stops reading: a send that cannot complete
within ``SEND_TIMEOUT_S`` drops the connection. Malformed bytes and unknown messages are
ignored and counted, command parameters are checked (a message interval must name a
message id and be a number), and every field sent is saturated to its MAVLink type
(``bridge.wire``).

A step the plant cannot compute (it refuses it: a non-finite state, an integration failure,
the arm a radian past its end stop) holds the vehicle at its last state, and its sensors
stop: each step's HIL_SENSOR then carries the clock only (``fields_updated`` 0: no IMU,
magnetometer or barometer sample), and no HIL_GPS, ground truth or state vector is sent.
Repeating the last step's readings instead made PX4's estimator integrate a motion that no
longer happens (the issue "Real PX4 in the loop": 12 m of position error, 70 m/s of vertical
speed). The clock goes on because in lockstep HIL_SENSOR's time_usec is PX4's clock
(SimulatorMavlink::handle_message_hil_sensor sets CLOCK_MONOTONIC from it before it looks at
fields_updated): silence, or a closed connection, would stop PX4's time and with it the
sensor timeouts that must fire, while clock-only ticks let PX4 see its sensors time out and
fail safe as it would on a vehicle whose sensors died. The connection stays up, so that
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (param1 = 1) or a new connection resets the plant and the
sensors resume. The reboot is acknowledged (COMMAND_ACK) in the same send as the first
sensor set computed after it: every set before the ACK predates the reset, so a client
(``acms autopilot``) starts its flight at a state that does not depend on how long the
bridge free-ran before its first answer.
"""

from __future__ import annotations

import logging
import math
import select
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from acms_fmu.model.params import ACMSParams

from .encoding import REBOOT_AUTOPILOT, fix_global_int, global_int, state_vector_messages, velocity_ned_cm_s
from .frames import enu_to_ned, geodetic_from_enu
from .mapping import ActuatorMapping
from .record import StateRecorder
from .sensors import RateGate, SensorNoise, SensorParams, SensorSuite, quat_to_matrix
from .vehicle import HostStats, VehicleHost, check_speed
from .wire import SEND_BUFFER_BYTES, SEND_TIMEOUT_S, addressed_to, centidegrees, message_id

log = logging.getLogger("acms.bridge.px4")

IMU_FIELDS = 0x3F  # acc 0-2, gyro 3-5
MAG_FIELDS = 0x1C0  # 6-8
BARO_FIELDS = (1 << 9) | (1 << 11) | (1 << 12)  # abs_pressure, pressure_alt, temperature
COG_UNKNOWN = 65535  # HIL_GPS.cog: PX4 reads it as NaN (SimulatorMavlink::handle_message_hil_gps)
SYSTEM_ID, COMPONENT_ID = 1, 51  # the simulator's own MAVLink address
DEFAULT_LOCKSTEP_TIMEOUT_S = 0.1  # see the module docstring for the sources' choices
WARNING_INTERVAL_S = 1.0  # at most one held-step warning per second of wall-clock time


@dataclass
class BridgeStats(HostStats):
    connections: int = 0
    actuator_messages: int = 0
    held_steps: int = 0  # steps taken with the held inputs after lockstep_timeout_s
    stale_actuator_messages: int = 0  # for a step already taken: inputs updated, no step
    # wall-clock seconds in lockstep (lockstep_s): in the plant's steps (with the record), waiting
    # for PX4's answers, and sleeping to keep to the speed; the rest is building and sending messages
    lockstep_s: float = 0.0
    step_s: float = 0.0
    wait_s: float = 0.0
    pace_s: float = 0.0


class PX4Bridge(VehicleHost):
    """One simulated vehicle for one PX4 instance."""

    log = log  # the module's logger, for what the host logs

    def __init__(
        self,
        fmu: Path,
        port: int = 4560,
        instance: int = 0,
        host: str = "127.0.0.1",
        params: ACMSParams | None = None,
        sensors: SensorParams | None = None,
        mapping: ActuatorMapping | None = None,
        reset_on_reconnect: bool = True,
        lockstep_timeout_s: float = DEFAULT_LOCKSTEP_TIMEOUT_S,
        ground: bool = True,
        initial_xi=None,
        state_vectors: bool = True,
        record: Path | None = None,
        speed: float = 0.0,
        wind=None,
    ):
        """sensors: None gives the realistic noise (:class:`SensorNoise`) at PX4's default home;
        lockstep_timeout_s: seconds to wait for PX4's actuators before a held step (> 0);
        record: a CSV file for the plant's truth, one row per step (:mod:`bridge.record`);
        speed: simulated time per wall-clock time in lockstep, at most (as Gazebo's real-time
        factor); 0 = as fast as PX4 answers."""
        check_speed("speed", speed)
        if not (math.isfinite(lockstep_timeout_s) and lockstep_timeout_s > 0):
            raise ValueError(f"lockstep timeout {lockstep_timeout_s!r} s is invalid: must be a finite number > 0")
        sensors = sensors or SensorParams(noise=SensorNoise())
        if sensors.noise.is_off:
            log.warning(
                "sensor noise is off: PX4's DataValidator flags readings that repeat more than 100 times "
                "as stale and its preflight checks will refuse to arm"
            )
        # one HIL_SENSOR per IMU sample (250 Hz: PX4's 4 ms) is one simulation step
        step_us = int(round(1e6 / sensors.imu_rate_hz))
        super().__init__(
            fmu,
            step_us * 1e-6,
            BridgeStats(),
            SYSTEM_ID,
            COMPONENT_ID,
            params,
            sensors,
            mapping,
            ground,
            initial_xi,
            wind,
        )
        self.fmu, self.host, self.port = Path(fmu), host, port + instance
        self.reset_on_reconnect, self.lockstep_timeout_s = reset_on_reconnect, lockstep_timeout_s
        self.state_vectors, self.speed = state_vectors, speed
        self.recorder = StateRecorder(record, self.mapping.n_rotors) if record is not None else None
        self.listener: socket.socket | None = None
        self.bound = threading.Event()
        self._last_warning = -math.inf
        self.replies: list = []  # answers to commands, sent ahead of the next sensor set
        self._sensors_stopped = False  # the stop of the sensors after a refusal is logged
        self._new_run()

    # --- the simulation ---------------------------------------------------------------
    def _new_run(self) -> None:
        self.time_us = self.step_us  # the time of the newest HIL_SENSOR: simulation time + one step
        self.utc_start_us = int(time.time() * 1e6)  # HIL_GPS's time is UTC: this plus time_us
        self.lockstep = False
        self._lockstep_since = 0.0  # perf_counter() when the lockstep began
        self._pace_origin: tuple[float, int] | None = None  # (wall clock s, time_us) when lockstep began
        self.actuators_off()
        self.sensors = SensorSuite(self.sensor_params)
        self.gates = {
            "mag": RateGate(self.sensor_params.mag_rate_hz),
            "baro": RateGate(self.sensor_params.baro_rate_hz),
            "gps": RateGate(self.sensor_params.gps_rate_hz),
        }
        self.state_gate: RateGate | None = None

    def sensor_messages(self) -> list:
        """This step's messages: the sensors, or only the clock while the plant is held
        (module docstring)."""
        if self.plant.refusal is not None:
            return [self.clock_tick()]
        self._sensors_stopped = False
        pl, s, t = self.plant, self.sensors, self.time_us
        acc = s.accelerometer(pl.specific_force)
        gyro = s.gyroscope(pl.body_rate)
        fields = IMU_FIELDS
        mag = np.zeros(3)
        if self.gates["mag"].due(t):
            mag = s.magnetometer(pl.quaternion)
            fields |= MAG_FIELDS
        pressure, palt, temp = 0.0, 0.0, 0.0
        if self.gates["baro"].due(t):
            pressure, palt, temp = s.barometer(pl.position)
            fields |= BARO_FIELDS
        msgs = [self.mav.hil_sensor_encode(t, *acc, *gyro, *mag, pressure, 0.0, palt, temp, fields, 0)]
        if self.gates["gps"].due(t):
            fix = self.gps_fix()
            cog = centidegrees(fix["course_deg"]) if fix["course_known"] else COG_UNKNOWN
            # degE7, mm, cm, cm/s: rounded and saturated to their integer types when sent
            msgs.append(
                self.mav.hil_gps_encode(
                    self.utc_start_us + t,
                    3,
                    *fix_global_int(fix),
                    fix["eph_m"] * 100,
                    fix["epv_m"] * 100,
                    fix["ground_speed"] * 100,
                    *(fix["vel_ned"] * 100),
                    cog,
                    12,
                    0,
                    0,
                )
            )
        if self.state_gate is not None and self.state_gate.due(t):
            msgs.append(self.state_message())
        if self.state_vectors:  # [xi, xi_dot] for an external autopilot that flies the arm (PX4 ignores them)
            pl = self.plant
            msgs += state_vector_messages(self.mav, t, pl.xi, pl.xi_dot, pl.q1, pl.q2)
        return msgs

    def clock_tick(self):
        """HIL_SENSOR with no field updated: PX4's clock advances, no sensor sample arrives.
        The first one after a refusal logs that the sensors stopped, and why."""
        if not self._sensors_stopped:
            self._sensors_stopped = True
            log.error(
                "sensors stopped at t = %.3f s (HIL_SENSOR carries the clock only, no HIL_GPS): the plant "
                "refused its step (%s); a reboot (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN) or a new connection resets "
                "it",
                self.time_us * 1e-6,
                self.plant.refusal,
            )
        return self.mav.hil_sensor_encode(self.time_us, *([0.0] * 13), 0, 0)

    def state_message(self):
        """Ground truth. PX4 reads xacc..zacc / 1000 as the local position's acceleration, NED
        in m/s^2 (SimulatorMavlink::handle_message_hil_state_quaternion), as Gazebo-classic
        sends it (accel_true_ned * 1000): the kinematic acceleration R f + g, not the IMU's."""
        pl, p = self.plant, self.sensor_params
        geodetic = geodetic_from_enu(*pl.position, p.home_lat_deg, p.home_lon_deg, p.home_alt_m)
        gravity_enu = np.array([0.0, 0.0, -self.params.environment.gravity])
        acc_ned = enu_to_ned(quat_to_matrix(pl.quaternion) @ pl.specific_force + gravity_enu)
        # degE7, mm, cm/s, mm/s^2 (int16: saturated beyond 32.767 m/s^2, when sent)
        return self.mav.hil_state_quaternion_encode(
            self.time_us,
            list(self.quaternion_ned_frd),
            *self.body_rate_frd,
            *global_int(*geodetic),
            *velocity_ned_cm_s(pl.velocity),
            0,
            0,
            *(acc_ned * 1000.0),
        )

    # --- messages in ------------------------------------------------------------------
    def handle(self, msg) -> bool:
        """Returns True when the message is an actuator message for the newest HIL_SENSOR (a
        lockstep tick). One stamped earlier updates the held inputs and is counted as stale;
        an unstamped one (time_usec 0, never a time of ours) counts as current. A message
        whose handling fails is logged and counted, never the end of the link."""
        return self.guarded(msg.get_type(), lambda: self._handle(msg), False)

    def _handle(self, msg) -> bool:
        kind = msg.get_type()
        if self.is_bad_data(msg):
            return False
        if kind == "HIL_ACTUATOR_CONTROLS":
            self.stats.actuator_messages += 1
            self.apply_controls(list(msg.controls), msg.mode)
            if not self.lockstep:
                self._lockstep_since = time.perf_counter()
            self.lockstep = True
            if 0 < msg.time_usec < self.time_us:
                self.stats.stale_actuator_messages += 1
                return False
            return True
        elif kind == "COMMAND_LONG":
            if addressed_to(msg, SYSTEM_ID, COMPONENT_ID):
                self._command(msg)
        elif kind != "HEARTBEAT":
            self.stats.unknown_messages += 1
        return False

    def _command(self, msg) -> None:
        if msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            if message_id(msg.param1) == mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
                self._set_state_interval(msg.param2)
        elif msg.command == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and msg.param1 == REBOOT_AUTOPILOT:
            log.info("reboot requested: the plant restarts from its initial state (the clock goes on)")
            self.plant.reset()
            self.replies.append(
                self.mav.command_ack_encode(
                    msg.command, mavlink.MAV_RESULT_ACCEPTED, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
                )
            )

    def _set_state_interval(self, interval_us: float) -> None:
        """HIL_STATE_QUATERNION every interval_us (at most once a step); 0, negative or
        infinite: not sent; NaN: ignored."""
        if math.isnan(interval_us):
            log.warning("SET_MESSAGE_INTERVAL with a NaN interval ignored")
        elif 0 < interval_us < math.inf:
            self.state_gate = RateGate(min(1e6 / interval_us, self.sensor_params.imu_rate_hz))
        else:
            self.state_gate = None

    # --- the connection ---------------------------------------------------------------
    def serve(self, stop: threading.Event, max_connections: int | None = None) -> None:
        """Accept PX4 connections one after the other until ``stop`` is set."""
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind((self.host, self.port))
        self.port = self.listener.getsockname()[1]
        self.listener.listen(1)
        self.bound.set()
        log.info("waiting for PX4 on %s:%d", self.host, self.port)
        served = 0
        try:
            while not stop.is_set() and (max_connections is None or served < max_connections):
                r, _, _ = select.select([self.listener], [], [], 0.1)
                if not r:
                    continue
                conn, addr = self.listener.accept()
                conn.settimeout(SEND_TIMEOUT_S)  # for sends: every receive waits in select first
                conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
                served += 1
                self.stats.connections += 1
                log.info("PX4 connected from %s:%d", *addr)
                try:
                    self._run_connection(conn, stop)
                finally:
                    conn.close()
                st = self.stats
                if self.lockstep:
                    st.lockstep_s += time.perf_counter() - self._lockstep_since
                log.info(
                    "PX4 disconnected after %d steps; %.2f s in lockstep: %.2f s stepping the plant, %.2f s "
                    "waiting for PX4, %.2f s pacing",
                    st.steps,
                    st.lockstep_s,
                    st.step_s,
                    st.wait_s,
                    st.pace_s,
                )
                if self.reset_on_reconnect:
                    self.plant.reset()
                    self._new_run()
                else:
                    self.lockstep = False  # free-run again until the next actuator message
                    self._pace_origin = None
        finally:
            self.listener.close()

    def _send(self, conn, msgs) -> bool:
        msgs, self.replies = self.replies + msgs, []
        try:
            self.outbox.send(conn.sendall, msgs)
        except socket.timeout:
            log.warning("PX4 has read nothing for %.1f s: connection dropped", SEND_TIMEOUT_S)
            return False
        except OSError:
            return False
        return True

    def _receive(self, conn, timeout: float):
        """Messages that arrived within timeout; None if the peer is gone."""
        r, _, _ = select.select([conn], [], [], timeout)
        if not r:
            return []
        try:
            data = conn.recv(65536)
        except OSError:
            return None
        if not data:
            return None
        return self.mav.parse_buffer(data) or []

    def _run_connection(self, conn: socket.socket, stop: threading.Event) -> None:
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.replies = []  # none for an earlier connection
        if not self._send(conn, self.sensor_messages()):
            return
        next_wall = time.monotonic()
        waiting_since = time.monotonic()
        while not stop.is_set():
            if not self.lockstep:
                # free-run at wall-clock pace until PX4's first actuator message
                next_wall += self.step_us * 1e-6
                msgs = self._receive(conn, max(0.0, next_wall - time.monotonic()))
                if msgs is None:
                    return
                for m in msgs:
                    self.handle(m)  # the first actuator message switches to lockstep
                self.advance()
                if not self._send(conn, self.sensor_messages()):
                    return
                waiting_since = time.monotonic()
                continue
            received = time.perf_counter()
            msgs = self._receive(conn, max(0.0, waiting_since + self.lockstep_timeout_s - time.monotonic()))
            self.stats.wait_s += time.perf_counter() - received
            if msgs is None:
                return
            for m in msgs:
                if self.handle(m):  # one step per actuator message for the newest HIL_SENSOR
                    self.advance()
                    self._pace()
                    if not self._send(conn, self.sensor_messages()):
                        return
                    waiting_since = time.monotonic()
            if time.monotonic() - waiting_since >= self.lockstep_timeout_s:
                self._held_step()
                if not self._send(conn, self.sensor_messages()):
                    return
                waiting_since = time.monotonic()

    def advance(self) -> None:
        started = time.perf_counter()
        super().advance()
        if self.recorder is not None:
            self.recorder.write(self.time_us * 1e-6, self.plant, self.thrusts, self.tensions)
        if self.lockstep:
            self.stats.step_s += time.perf_counter() - started

    def _pace(self) -> None:
        """Sleep until the wall clock has caught up with the simulated time over speed."""
        if self.speed <= 0:
            return
        now = time.monotonic()
        if self._pace_origin is None:
            self._pace_origin = (now, self.time_us)
        due = self._pace_origin[0] + (self.time_us - self._pace_origin[1]) * 1e-6 / self.speed
        if due > now:
            time.sleep(due - now)
            self.stats.pace_s += due - now

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
        super().close()

    def _held_step(self) -> None:
        """A step with the held inputs when PX4's answer is late or lost."""
        self.stats.held_steps += 1
        now = time.monotonic()
        if now - self._last_warning >= WARNING_INTERVAL_S:
            self._last_warning = now
            log.warning(
                "no HIL_ACTUATOR_CONTROLS for t = %.3f s within %.3f s: stepped with the held inputs "
                "(%d held steps so far)",
                self.time_us * 1e-6,
                self.lockstep_timeout_s,
                self.stats.held_steps,
            )
        self.advance()


def hover_control(params: ACMSParams, mapping: ActuatorMapping) -> float:
    """The normalized control that holds the vehicle's weight."""
    hover = (
        params.total_mass
        * params.environment.gravity
        / (params.rotors.count * math.cos(math.radians(params.rotors.cant_deg)))
    )
    return mapping.control_for_thrust(hover)
