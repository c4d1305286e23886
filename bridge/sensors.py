"""Sensor models: what an autopilot's IMU, magnetometer, barometer and GPS read, as pure
functions of the plant's outputs, in MAVLink's frames (body FRD, world NED).

Each sensor has its own rate (:class:`RateGate`), seeded white noise (:class:`SensorNoise`,
realistic levels from PX4's simulators) and a constant bias; the magnetometer reads the
World Magnetic Model's field at home. Values are SI except where MAVLink fixes otherwise
(gauss, hPa, degC).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .frames import enu_to_ned, flu_to_frd, geodetic_from_enu, quat_enu_flu_to_ned_frd
from .geomagnetic import earth_field
from acms_fmu.model.params import ParameterError

# International Standard Atmosphere, troposphere (ICAO Doc 7488)
P0 = 101325.0  # Pa at sea level
T0 = 288.15  # K at sea level
LAPSE = 0.0065  # K/m
R_AIR = 287.05287  # J/(kg K)
G0 = 9.80665  # m/s^2
_EXP = G0 / (R_AIR * LAPSE)  # 5.2559

# HIL_GPS carries eph, epv in cm and velocities in cm/s
GPS_POSITION_RESOLUTION = 0.01  # m
GPS_VELOCITY_RESOLUTION = 0.01  # m/s
NORMAL_BLOCK = 3000  # standard normals drawn at a time (a few hundred steps' noise)


def isa(altitude_m: float) -> tuple[float, float]:
    """(pressure in hPa, temperature in degC) at a geopotential altitude in the troposphere."""
    t = T0 - LAPSE * altitude_m
    return P0 * (t / T0) ** _EXP / 100.0, t - 273.15


def pressure_altitude(pressure_hpa: float) -> float:
    """Altitude (m) at which the ISA pressure is pressure_hpa (the inverse of :func:`isa`)."""
    return T0 / LAPSE * (1.0 - (pressure_hpa * 100.0 / P0) ** (1.0 / _EXP))


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion [w, x, y, z]."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True)
class SensorNoise:
    """White noise of each sensor. Defaults: the sensor plugins of PX4's Gazebo-classic
    simulator (PX4/PX4-SITL_gazebo-classic) and PX4's own GPS simulator. A sensor sampled
    at f Hz gets a standard deviation of density * sqrt(f) per sample, the discrete form
    gazebo_imu_plugin.cpp uses (sigma_d = density / sqrt(dt))."""

    accel_density: float = 0.00637  # m/s^2/sqrt(Hz): include/gazebo_imu_plugin.h (0.65 mg-rms)
    gyro_density: float = 0.0008726646  # rad/s/sqrt(Hz): include/gazebo_imu_plugin.h (0.05 deg/s)
    mag_density: float = 0.0004  # gauss/sqrt(Hz): include/gazebo_magnetometer_plugin.h
    baro_hpa: float = 0.01  # hPa per sample: src/gazebo_barometer_plugin.cpp ("1 Pa RMS noise")
    # per fix, PX4 src/modules/simulation/sensor_gps_sim/SensorGpsSim.cpp (white-noise version)
    gps_horizontal_m: float = 0.2
    gps_vertical_m: float = 0.5
    gps_velocity_ms: tuple[float, float, float] = (0.06, 0.077, 0.158)  # north, east, down

    def __post_init__(self):
        for name, v in (
            ("accel_density", self.accel_density),
            ("gyro_density", self.gyro_density),
            ("mag_density", self.mag_density),
            ("baro_hpa", self.baro_hpa),
            ("gps_horizontal_m", self.gps_horizontal_m),
            ("gps_vertical_m", self.gps_vertical_m),
            *((f"gps_velocity_ms[{i}]", x) for i, x in enumerate(self.gps_velocity_ms)),
        ):
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"sensors.noise.{name} = {v!r} is invalid: must be a finite number >= 0")

    def scaled(self, factor: float) -> "SensorNoise":
        """Every level times factor (0: no noise)."""
        if not (math.isfinite(factor) and factor >= 0):
            raise ParameterError(f"sensor noise scale {factor!r} is invalid: must be a finite number >= 0")
        return SensorNoise(
            self.accel_density * factor,
            self.gyro_density * factor,
            self.mag_density * factor,
            self.baro_hpa * factor,
            self.gps_horizontal_m * factor,
            self.gps_vertical_m * factor,
            tuple(v * factor for v in self.gps_velocity_ms),
        )

    @property
    def is_off(self) -> bool:
        return self == NO_NOISE


#: no noise at all: exact readings (PX4 rejects them, see :class:`SensorSuite`)
NO_NOISE = SensorNoise().scaled(0.0)


@dataclass(frozen=True)
class SensorParams:
    """Sensor settings. Defaults: PX4 SITL's home (Zurich), no noise (the PX4 bridge turns
    the realistic :class:`SensorNoise` on), the earth field of the World Magnetic Model."""

    home_lat_deg: float = 47.397742  # PX4 SITL default home
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0  # m above mean sea level
    # earth magnetic field at home, NED, gauss; None: the World Magnetic Model's at home
    mag_field_ned_gauss: tuple[float, float, float] | None = None
    magnetic_model_year: float | None = None  # decimal year of the field; None: today
    imu_rate_hz: float = 250.0  # the PX4 bridge's HIL_SENSOR and step rate (PX4's IMU_INTEG_RATE)
    mag_rate_hz: float = 100.0
    baro_rate_hz: float = 50.0
    gps_rate_hz: float = 10.0  # HIL_GPS
    noise: SensorNoise = NO_NOISE
    accel_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s^2, FRD
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rad/s, FRD
    seed: int = 0  # noise generator seed: the same seed gives the same readings

    def __post_init__(self):
        for name in ("imu_rate_hz", "mag_rate_hz", "baro_rate_hz", "gps_rate_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"sensors.{name} = {v!r} is invalid: must be a finite number > 0")
        if not -90.0 < self.home_lat_deg < 90.0:
            raise ParameterError(f"sensors.home_lat_deg = {self.home_lat_deg!r} is invalid: must be in (-90, 90)")


class RateGate:
    """Tells when a sensor at ``rate_hz`` is due on a simulation clock in microseconds."""

    def __init__(self, rate_hz: float):
        self.period_us = int(round(1e6 / rate_hz))
        self.next_us = 0

    def due(self, t_us: int) -> bool:
        if t_us >= self.next_us:
            self.next_us = (t_us // self.period_us + 1) * self.period_us
            return True
        return False


@dataclass
class SensorSuite:
    """Readings from the plant outputs (position, velocity, quaternion, specific force,
    body rate; all ENU/FLU) in MAVLink frames, with each sensor's noise.

    Noise matters to PX4: its DataValidator flags a sensor axis as stale after more than
    100 identical consecutive samples (1000 for the magnetometer) and fails the preflight
    checks (src/modules/sensors/data_validator/DataValidator.cpp), so exact readings of a
    vehicle at rest are rejected.
    """

    params: SensorParams = field(default_factory=SensorParams)

    def __post_init__(self):
        p, n = self.params, self.params.noise
        self.rng = np.random.default_rng(p.seed)
        self._normals, self._cursor = np.empty(0), 0
        self.accel_std = n.accel_density * math.sqrt(p.imu_rate_hz)
        self.gyro_std = n.gyro_density * math.sqrt(p.imu_rate_hz)
        self.accel_bias, self.gyro_bias = np.asarray(p.accel_bias, dtype=float), np.asarray(p.gyro_bias, dtype=float)
        self.mag_std = n.mag_density * math.sqrt(p.mag_rate_hz)
        self.gps_position_std = np.array([n.gps_horizontal_m, n.gps_horizontal_m, n.gps_vertical_m])  # E, N, U
        self.gps_velocity_std = np.asarray(n.gps_velocity_ms, dtype=float)  # N, E, D
        # below three standard deviations of the velocity noise (or the 1 cm/s resolution of
        # HIL_GPS) a course over ground is noise, not a direction
        self.course_min_speed = max(3.0 * float(np.hypot(*self.gps_velocity_std[:2])), GPS_VELOCITY_RESOLUTION)
        if p.mag_field_ned_gauss is not None:
            self.mag_field_ned = np.asarray(p.mag_field_ned_gauss, dtype=float)
        else:
            self.earth_field = earth_field(p.home_lat_deg, p.home_lon_deg, p.home_alt_m, p.magnetic_model_year)
            self.mag_field_ned = np.asarray(self.earth_field.ned_gauss)

    def _noise(self, std, n: int = 3):
        """n samples of zero-mean white noise of standard deviation std (scalar or (n,))."""
        if (std == 0.0) if isinstance(std, (int, float)) else not std.any():  # no np.any: this runs 3 times a step
            return np.zeros(n)
        if self._cursor + n > self._normals.size:  # drawn in blocks: one generator call per block
            self._normals, self._cursor = self.rng.standard_normal(NORMAL_BLOCK), 0
        self._cursor += n
        return self._normals[self._cursor - n : self._cursor] * std

    def accelerometer(self, specific_force_flu) -> np.ndarray:
        """m/s^2, body FRD; a level vehicle at rest reads z = -g."""
        return flu_to_frd(specific_force_flu) + self.accel_bias + self._noise(self.accel_std)

    def gyroscope(self, body_rate_flu) -> np.ndarray:
        """rad/s, body FRD."""
        return flu_to_frd(body_rate_flu) + self.gyro_bias + self._noise(self.gyro_std)

    def magnetometer(self, quaternion_enu_flu) -> np.ndarray:
        """gauss, body FRD: the earth field rotated into the body."""
        R_ned_frd = quat_to_matrix(quat_enu_flu_to_ned_frd(quaternion_enu_flu))
        return R_ned_frd.T @ self.mag_field_ned + self._noise(self.mag_std)

    def barometer(self, position_enu) -> tuple[float, float, float]:
        """(absolute pressure hPa, pressure altitude m, temperature degC) at the vehicle."""
        alt = self.params.home_alt_m + float(position_enu[2])
        pressure, temperature = isa(alt)
        pressure += float(self._noise(self.params.noise.baro_hpa, 1)[0])
        return pressure, pressure_altitude(pressure), temperature

    def gps(self, position_enu, velocity_enu) -> dict:
        """Flat-earth fix around home: lat, lon (deg), alt (m MSL), velocity NED (m/s), its
        standard deviations eph, epv (m) and whether the course over ground is known."""
        p = self.params
        e, n, u = np.asarray(position_enu, dtype=float) + self._noise(self.gps_position_std)
        lat, lon, alt = geodetic_from_enu(e, n, u, p.home_lat_deg, p.home_lon_deg, p.home_alt_m)
        vel_ned = enu_to_ned(velocity_enu) + self._noise(self.gps_velocity_std)
        speed = float(math.hypot(vel_ned[0], vel_ned[1]))
        return {
            "lat_deg": lat,
            "lon_deg": lon,
            "alt_m": alt,
            "vel_ned": vel_ned,
            "ground_speed": speed,
            "course_deg": float(math.degrees(math.atan2(vel_ned[1], vel_ned[0])) % 360.0),
            "course_known": speed >= self.course_min_speed,
            "eph_m": max(float(self.gps_position_std[0]), GPS_POSITION_RESOLUTION),
            "epv_m": max(float(self.gps_position_std[2]), GPS_POSITION_RESOLUTION),
        }
