"""A PX4 stand-in rebuilt from PX4's source, for the tests of the simulator API.

PX4 cannot be built here, so the tests play PX4's part with the rules below, each taken
from the PX4-Autopilot file named beside it (never from our own idea of PX4):

- the simulator link (``src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp``):
  TCP client with TCP_NODELAY; a HEARTBEAT (autopilot 12) first, then
  MAV_CMD_SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION at 5000 us; the clock is set from
  HIL_SENSOR.time_usec (id 0); HIL_ACTUATOR_CONTROLS carries time_usec = that clock,
  mode = 1 (custom) | 128 (armed), flags = 1 (lockstep), controls zero while disarmed, and
  is sent only once an actuator output has a non-zero timestamp;
- the outputs (control allocator, mixer module, pwm_out_sim): :func:`px4_controls`;
- the stale-sensor rule (``src/modules/sensors/data_validator/DataValidator.cpp``):
  :class:`DataValidator`, on the values PX4 holds (:func:`fifo` for the IMU);
- the magnetic field EKF2 expects (``src/lib/world_magnetic_model``): :func:`px4_wmm`.
"""

from __future__ import annotations

import math
import re
import socket
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

# --- PX4 SITL parameters an airframe may set, with the file that defines each --------
N_ROTORS_MAX = 8  # control_allocator/module.yaml: __max_num_mc_motors
N_SIM_OUTPUTS = 16  # pwm_out_sim/module_sim.yaml: num_channels 16; SimulatorMavlink.cpp reads PWM_MAIN_FUNC1..16
PX4_SITL_PARAMETERS = {
    "CA_AIRFRAME": "src/modules/control_allocator/module.yaml",
    "CA_ROTOR_COUNT": "src/modules/control_allocator/module.yaml",
    **{
        f"CA_ROTOR{i}_{k}": "src/modules/control_allocator/module.yaml"
        for i in range(N_ROTORS_MAX)
        for k in ("PX", "PY", "PZ", "AX", "AY", "AZ", "CT", "KM")
    },
    **{
        f"PWM_MAIN_FUNC{i}": "src/modules/simulation/pwm_out_sim/module_sim.yaml (param_prefix PWM_MAIN)"
        for i in range(1, N_SIM_OUTPUTS + 1)
    },
    "THR_MDL_FAC": "src/lib/mixer_module/motor_params.yaml",
    "MPC_THR_HOVER": "src/modules/mc_pos_control/multicopter_position_control_params.yaml",
    "MAV_TYPE": "src/modules/mavlink/mavlink_params.yaml",
}
MPC_THR_HOVER_RANGE = (0.1, 0.8)  # multicopter_position_control_params.yaml: min, max
MAV_TYPE_OCTOROTOR = 14  # mavlink_params.yaml: "14: Octorotor"
CA_AIRFRAME_MULTIROTOR = 0  # control_allocator/module.yaml; 10019_omnicopter tilts its axes with it
FUNCTION_MOTOR1, FUNCTION_ACTUATOR_SET1 = 101, 301  # src/lib/mixer_module/output_functions.yaml
PWM_MIN, PWM_MAX, PWM_DISARMED = 1000, 2000, 900  # module_sim.yaml standard_params defaults
MODE_CUSTOM, MODE_ARMED, FLAG_LOCKSTEP = 1, 128, 1  # SimulatorMavlink.cpp


def parse_airframe(text: str) -> dict[str, float]:
    """The ``param set-default NAME VALUE`` lines of an airframe file (comments allowed)."""
    return {m[1]: float(m[2]) for m in re.finditer(r"^param set-default (\w+) (\S+)", text, re.M)}


def effectiveness(p: dict) -> np.ndarray:
    """ActuatorEffectivenessRotors::computeEffectivenessMatrix: rows moment (3), thrust (3)."""
    defaults = {"PX": 0.0, "PY": 0.0, "PZ": 0.0, "AX": 0.0, "AY": 0.0, "AZ": -1.0, "CT": 6.5, "KM": 0.05}  # module.yaml
    cols = []
    for i in range(int(p["CA_ROTOR_COUNT"])):
        r = {k: p.get(f"CA_ROTOR{i}_{k}", d) for k, d in defaults.items()}
        axis = np.array([r["AX"], r["AY"], r["AZ"]])
        axis /= np.linalg.norm(axis)
        pos, ct, km = np.array([r["PX"], r["PY"], r["PZ"]]), r["CT"], r["KM"]
        cols.append(np.concatenate([ct * np.cross(pos, axis) - ct * km * axis, ct * axis]))
    return np.array(cols).T


def allocation(B: np.ndarray) -> np.ndarray:
    """ControlAllocationPseudoInverse: geninv, then updateControlAllocationMatrixScale and
    normalizeControlAllocationMatrix (roll/pitch by one scale, yaw by its max, thrust by the
    mean norm of the nonzero 3-D thrust rows; entries below 1e-3 zeroed)."""
    mix = np.linalg.pinv(B)
    n = mix.shape[0]
    rp = math.sqrt(max(mix[:, 0] @ mix[:, 0], mix[:, 1] @ mix[:, 1]) / (n / 2.0))
    yaw = mix[:, 2].max()
    norms = np.linalg.norm(mix[:, 3:6], axis=1)
    thrust = norms[norms > 1e-7].mean()
    mix = mix / np.array([rp, rp, yaw, thrust, thrust, thrust])
    mix[np.abs(mix) < 1e-3] = 0.0
    return mix


def thrust_model(c: np.ndarray, factor: float) -> np.ndarray:
    """FunctionMotors::updateValues: invert rel_thrust = f x^2 + (1 - f) x for c > 0."""
    if factor <= 1e-7:
        return c
    a, b = factor, 1.0 - factor
    return np.where(c > 1e-7, -b / (2 * a) + np.sqrt(b * b / (4 * a * a) + c / a), c)


def sim_output(value: float, motor: bool) -> float:
    """Mixer output to PWM (integer, [PWM_MIN, PWM_MAX]) and pwm_out_sim's scaling back
    (PWMSim::updateOutputs): motors to [0, 1], other functions to [-1, 1], disarmed 0."""
    if not math.isfinite(value):
        return 0.0  # NaN outputs the disarmed value, which pwm_out_sim sends as 0
    x = 2.0 * value - 1.0 if motor else value  # motors: [0, 1] remapped to [-1, 1]
    pwm = round(PWM_MIN + (min(max(x, -1.0), 1.0) + 1.0) / 2.0 * (PWM_MAX - PWM_MIN))
    if pwm == PWM_DISARMED:
        return 0.0
    if motor:
        return (pwm - PWM_MIN) / (PWM_MAX - PWM_MIN)
    return (pwm - (PWM_MAX + PWM_MIN) / 2.0) / ((PWM_MAX - PWM_MIN) / 2.0)


def px4_controls(
    p: dict, thrust_z: float, torque=(0.0, 0.0, 0.0), actuator_set=(math.nan,) * 6, armed: bool = True
) -> list[float]:
    """The 16 HIL_ACTUATOR_CONTROLS values PX4 SITL sends for a normalized collective thrust
    command (vehicle_thrust_setpoint z = -thrust_z), a torque command and the values of the
    last MAV_CMD_DO_SET_ACTUATOR (param1-6, NaN = never set)."""
    B = effectiveness(p)
    u = allocation(B) @ np.array([*torque, 0.0, 0.0, -thrust_z])
    u = thrust_model(np.clip(u, 0.0, 1.0), p.get("THR_MDL_FAC", 0.0))
    out = [0.0] * N_SIM_OUTPUTS
    if not armed:
        return out
    for ch in range(N_SIM_OUTPUTS):
        f = int(p.get(f"PWM_MAIN_FUNC{ch + 1}", 0))
        if FUNCTION_MOTOR1 <= f < FUNCTION_MOTOR1 + len(u):
            out[ch] = sim_output(float(u[f - FUNCTION_MOTOR1]), motor=True)
        elif FUNCTION_ACTUATOR_SET1 <= f < FUNCTION_ACTUATOR_SET1 + 6:
            out[ch] = sim_output(actuator_set[f - FUNCTION_ACTUATOR_SET1], motor=False)
    return out


# --- what PX4 makes of HIL_SENSOR, and DataValidator -----------------------------------
ONE_G = 9.80665  # CONSTANTS_ONE_G
# SimulatorMavlink::update_sensors: accelerometer and gyroscope 0 go through an int16 FIFO
ACCEL_FIFO_SCALE = ONE_G / 2048.0  # m/s^2 per count
GYRO_FIFO_SCALE = math.radians(2000.0 / 32768.0)  # rad/s per count


def fifo(values, scale: float) -> np.ndarray:
    """The value PX4 holds after the int16 FIFO (C's float to integer conversion truncates)."""
    return np.trunc(np.asarray(values, dtype=np.float32) / np.float32(scale)) * scale


VALUE_EQUAL_COUNT_DEFAULT = 100  # DataValidator.hpp (accelerometer, gyroscope, barometer)
MAG_EQUAL_COUNT = 1000  # vehicle_magnetometer/VehicleMagnetometer.cpp: set_equal_value_threshold(1000)
EQUAL_EPSILON = 1e-6  # DataValidator.cpp: fabsf(_value[i] - val[i]) < 0.000001f


class DataValidator:
    """DataValidator::put's equal-value counter: one count for all three axes, incremented
    by each axis equal to its previous value and reset by each that changed; the sensor is
    stale once the count exceeds the threshold. Values are float32, as PX4 holds them; a
    1-D sensor (the barometer) puts its value with two zero axes."""

    def __init__(self, threshold: int = VALUE_EQUAL_COUNT_DEFAULT):
        self.threshold, self.count, self.value, self.max_count = threshold, 0, None, 0

    def put(self, values) -> None:
        v = np.zeros(3, dtype=np.float32)
        v[: len(values)] = values
        if self.value is not None:
            for i in range(3):
                self.count = self.count + 1 if abs(float(self.value[i]) - float(v[i])) < EQUAL_EPSILON else 0
                self.max_count = max(self.max_count, self.count)
        self.value = v

    @property
    def stale(self) -> bool:
        return self.max_count > self.threshold


# --- PX4's World Magnetic Model tables -------------------------------------------------
# src/lib/world_magnetic_model/geo_magnetic_tables.hpp at 0754cabb833aec6f0c09ae3c9dbba17bc9ede010
# (WMM-2020 at 2023.5698, 10 deg grid): the four corners (SW, SE, NW, NE) of two homes'
# cells; declination and inclination in 1e-4 rad, strength in 1e-4 gauss.
WMM_TABLE_CELLS = {
    (40, 0): {
        "declination": (217, 579, 156, 659),
        "inclination": (9581, 9745, 11387, 11493),
        "strength": (4512, 4593, 4860, 4911),
    },
    (-40, 150): {
        "declination": (2645, 3304, 1914, 2429),
        "inclination": (-12203, -11916, -10611, -10330),
        "strength": (6031, 5849, 5511, 5331),
    },
}
WMM_TABLE_RESOLUTION = 10.0  # deg: SAMPLING_RES


def px4_wmm(lat: float, lon: float) -> tuple[float, float, float]:
    """(declination deg, inclination deg, strength gauss) as geo_mag_declination.cpp's
    get_table_data interpolates them (bilinear in the 10 deg cell)."""
    lat0 = math.floor(lat / WMM_TABLE_RESOLUTION) * WMM_TABLE_RESOLUTION
    lon0 = math.floor(lon / WMM_TABLE_RESOLUTION) * WMM_TABLE_RESOLUTION
    cell = WMM_TABLE_CELLS[(int(lat0), int(lon0))]
    fy, fx = (lat - lat0) / WMM_TABLE_RESOLUTION, (lon - lon0) / WMM_TABLE_RESOLUTION

    def interp(corners):
        sw, se, nw, ne = corners
        low, high = sw + fx * (se - sw), nw + fx * (ne - nw)
        return (low + fy * (high - low)) * 1e-4

    return (
        math.degrees(interp(cell["declination"])),
        math.degrees(interp(cell["inclination"])),
        interp(cell["strength"]),
    )


# --- the link -------------------------------------------------------------------------
class PX4StandIn:
    """PX4's simulator_mavlink on the other end of the bridge's TCP port."""

    def __init__(self, port: int, airframe: dict | None = None, timeout: float = 5.0):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)  # MAV_SYS_ID, MAV_COMP_ID defaults
        self.mav.robust_parsing = True
        self.airframe = airframe
        self.queue: list = []
        self.clock_us = 0  # PX4's clock: the last HIL_SENSOR time
        self.send(self.mav.heartbeat_encode(0, 12, 0, 0, 0))
        self.send(
            self.mav.command_long_encode(
                0,
                0,
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                0,
                mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
                5000,
                0,
                0,
                0,
                0,
                0,
            )
        )

    def send(self, msg) -> None:
        self.sock.sendall(msg.pack(self.mav))

    def next(self, kind: str = "HIL_SENSOR", timeout: float = 5.0):
        """The next message of a kind (None after timeout); a HIL_SENSOR sets the clock."""
        end = time.monotonic() + timeout
        while True:
            for i, m in enumerate(self.queue):
                if m.get_type() == kind:
                    m = self.queue.pop(i)
                    if kind == "HIL_SENSOR" and m.id == 0:
                        self.clock_us = m.time_usec
                    return m
            left = end - time.monotonic()
            if left <= 0:
                return None
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(65536)
            except socket.timeout:
                return None
            if not data:
                return None
            self.queue += self.mav.parse_buffer(data) or []

    def latest(self, kind: str):
        """The newest message of a kind received so far (None if none); older ones are dropped."""
        found = [m for m in self.queue if m.get_type() == kind]
        self.queue = [m for m in self.queue if m.get_type() != kind]
        return found[-1] if found else None

    def actuators(self, controls, armed: bool = True):
        """HIL_ACTUATOR_CONTROLS as SimulatorMavlink::actuator_controls_from_outputs fills it."""
        values = list(controls) if armed else [0.0] * N_SIM_OUTPUTS
        return self.mav.hil_actuator_controls_encode(
            self.clock_us, values, MODE_CUSTOM | (MODE_ARMED if armed else 0), FLAG_LOCKSTEP
        )

    def start_lockstep(self) -> None:
        """Answer the free-running bridge once (PX4 answers only after its clock is set and
        an output was published) and drain what it sent before lockstep began."""
        assert self.next() is not None, "no HIL_SENSOR from the bridge"
        assert self.clock_us > 0, "PX4 publishes no actuator output at time 0 (SimulatorMavlink::send_controls)"
        self.send(self.actuators([0.0] * N_SIM_OUTPUTS, armed=False))
        while self.next(timeout=0.15) is not None:
            pass
        self.queue = [m for m in self.queue if m.get_type() != "HIL_SENSOR"]

    def cycle(self, controls, armed: bool = True, timeout: float = 5.0):
        """One PX4 cycle: actuators out for the current clock, the next HIL_SENSOR in."""
        self.send(self.actuators(controls, armed))
        m = self.next(timeout=timeout)
        assert m is not None, "no HIL_SENSOR in lockstep"
        return m

    def fly(self, n: int, thrust_z: float = 0.0, armed: bool = True, actuator_set=(math.nan,) * 6) -> list:
        """n cycles with PX4's outputs for a collective thrust command (the airframe's chain)."""
        controls = px4_controls(self.airframe, thrust_z, actuator_set=actuator_set, armed=armed)
        return [self.cycle(controls, armed) for _ in range(n)]

    def close(self) -> None:
        self.sock.close()
