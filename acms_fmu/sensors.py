"""Sensor models: what an autopilot's IMU, magnetometer, barometer and GPS read, as pure
functions of the plant's outputs, in MAVLink's frames (body FRD, world NED).

Each sensor has its own rate (:class:`RateGate`) and optional seeded white noise and a
constant bias. Values are SI except where MAVLink fixes otherwise (gauss, hPa, degC).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .frames import enu_to_ned, flu_to_frd, geodetic_from_enu, quat_enu_flu_to_ned_frd
from .params import ParameterError

# International Standard Atmosphere, troposphere (ICAO Doc 7488)
P0 = 101325.0  # Pa at sea level
T0 = 288.15  # K at sea level
LAPSE = 0.0065  # K/m
R_AIR = 287.05287  # J/(kg K)
G0 = 9.80665  # m/s^2
_EXP = G0 / (R_AIR * LAPSE)  # 5.2559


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
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@dataclass(frozen=True)
class SensorParams:
    """Sensor settings. Defaults: PX4 SITL's home (Zurich) and its earth field."""

    home_lat_deg: float = 47.397742  # PX4 SITL default home
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0  # m above mean sea level
    # earth magnetic field at home, NED, gauss (PX4 SITL / jMAVSim value for Zurich)
    mag_field_ned_gauss: tuple[float, float, float] = (0.21523, 0.00771, -0.42741)
    imu_rate_hz: float = 250.0  # the PX4 bridge's HIL_SENSOR and step rate (PX4's IMU_INTEG_RATE)
    mag_rate_hz: float = 100.0
    baro_rate_hz: float = 50.0
    gps_rate_hz: float = 10.0  # HIL_GPS
    accel_noise: float = 0.0  # m/s^2, white noise standard deviation per sample
    gyro_noise: float = 0.0  # rad/s
    mag_noise: float = 0.0  # gauss
    baro_noise: float = 0.0  # hPa
    gps_noise: float = 0.0  # m (horizontal and vertical)
    accel_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s^2, FRD
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rad/s, FRD
    seed: int = 0  # noise generator seed: the same seed gives the same readings

    def __post_init__(self):
        for name in ("imu_rate_hz", "mag_rate_hz", "baro_rate_hz", "gps_rate_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"sensors.{name} = {v!r} is invalid: must be a finite number > 0")
        for name in ("accel_noise", "gyro_noise", "mag_noise", "baro_noise", "gps_noise"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"sensors.{name} = {v!r} is invalid: must be a finite number >= 0")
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
    body rate; all ENU/FLU) in MAVLink frames, with each sensor's noise."""

    params: SensorParams = field(default_factory=SensorParams)

    def __post_init__(self):
        self.rng = np.random.default_rng(self.params.seed)

    def _noise(self, std: float, n: int = 3):
        return self.rng.normal(0.0, std, n) if std > 0 else np.zeros(n)

    def accelerometer(self, specific_force_flu) -> np.ndarray:
        """m/s^2, body FRD; a level vehicle at rest reads z = -g."""
        p = self.params
        return flu_to_frd(specific_force_flu) + np.asarray(p.accel_bias) + self._noise(p.accel_noise)

    def gyroscope(self, body_rate_flu) -> np.ndarray:
        """rad/s, body FRD."""
        p = self.params
        return flu_to_frd(body_rate_flu) + np.asarray(p.gyro_bias) + self._noise(p.gyro_noise)

    def magnetometer(self, quaternion_enu_flu) -> np.ndarray:
        """gauss, body FRD: the earth field rotated into the body."""
        R_ned_frd = quat_to_matrix(quat_enu_flu_to_ned_frd(quaternion_enu_flu))
        return R_ned_frd.T @ np.asarray(self.params.mag_field_ned_gauss) + self._noise(self.params.mag_noise)

    def barometer(self, position_enu) -> tuple[float, float, float]:
        """(absolute pressure hPa, pressure altitude m, temperature degC) at the vehicle."""
        alt = self.params.home_alt_m + float(position_enu[2])
        pressure, temperature = isa(alt)
        pressure += float(self._noise(self.params.baro_noise, 1)[0])
        return pressure, pressure_altitude(pressure), temperature

    def gps(self, position_enu, velocity_enu) -> dict:
        """Flat-earth fix around home: lat, lon (deg), alt (m MSL), velocity NED (m/s)."""
        p = self.params
        e, n, u = np.asarray(position_enu, dtype=float) + self._noise(p.gps_noise)
        lat, lon, alt = geodetic_from_enu(e, n, u, p.home_lat_deg, p.home_lon_deg, p.home_alt_m)
        vel_ned = enu_to_ned(velocity_enu)
        return {"lat_deg": lat, "lon_deg": lon, "alt_m": alt, "vel_ned": vel_ned,
                "ground_speed": float(math.hypot(vel_ned[0], vel_ned[1])),
                "course_deg": float(math.degrees(math.atan2(vel_ned[1], vel_ned[0])) % 360.0)}
