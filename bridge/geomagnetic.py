"""The earth's magnetic field at a place: the World Magnetic Model (NOAA's ``wmm-calculator``).

PX4's EKF2 compares the magnetometer with the World Magnetic Model at the vehicle's GPS
position (PX4 ``src/lib/world_magnetic_model``: declination, inclination and strength from
its WMM tables); a simulated magnetometer must therefore read that field, rotated into the
body, wherever the vehicle is homed. PX4 builds the NED field as
``Dcm(Euler(0, -inclination, declination)) * [strength, 0, 0]``
(``src/modules/simulation/sensor_mag_sim/SensorMagSim.cpp``): north = F cos I cos D,
east = F cos I sin D, down = F sin I, so the down component is positive in the northern
hemisphere.
"""

from __future__ import annotations

import datetime
import math
from dataclasses import dataclass

NANOTESLA_PER_GAUSS = 1e5


@dataclass(frozen=True)
class EarthField:
    """The field at one place and date."""

    declination_deg: float  # east of true north
    inclination_deg: float  # below the horizontal (positive: field points down)
    strength_gauss: float

    @property
    def ned_gauss(self) -> tuple[float, float, float]:
        """(north, east, down) in gauss."""
        d, i = math.radians(self.declination_deg), math.radians(self.inclination_deg)
        f = self.strength_gauss
        return f * math.cos(i) * math.cos(d), f * math.cos(i) * math.sin(d), f * math.sin(i)


def decimal_year(day: datetime.date) -> float:
    """The date as a decimal year (the model's time argument)."""
    start = datetime.date(day.year, 1, 1)
    length = (datetime.date(day.year + 1, 1, 1) - start).days
    return day.year + (day - start).days / length


def earth_field(lat_deg: float, lon_deg: float, alt_m: float, year: float | None = None) -> EarthField:
    """The World Magnetic Model's field at a latitude, longitude (deg) and altitude (m above
    mean sea level) at a decimal year (None: today, UTC). The model covers 2025-2030."""
    from wmm import wmm_calc  # imported here: loading the model takes a quarter of a second

    if year is None:
        year = decimal_year(datetime.datetime.now(datetime.timezone.utc).date())
    model = wmm_calc()
    model.setup_env(lat_deg, lon_deg, alt_m, unit="m", msl=True)
    model.setup_time(dyear=year)
    return EarthField(
        float(model.get_Bdec()[0]), float(model.get_Binc()[0]), float(model.get_Bf()[0]) / NANOTESLA_PER_GAUSS
    )
