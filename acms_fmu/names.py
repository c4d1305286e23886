"""Names and units shared by every layer: no imports from acms_fmu (any module may import this one).

The units are FMI's (``N.m`` newton metre, ``m/s2`` metre per second squared, ``1`` a ratio).
"""
import math

# unit -> (SI base unit exponents, factor)
UNIT_DEFINITIONS = {
    "1": ({}, 1.0), "kg": ({"kg": 1}, 1.0), "m": ({"m": 1}, 1.0), "s": ({"s": 1}, 1.0),
    "N": ({"kg": 1, "m": 1, "s": -2}, 1.0), "N.m": ({"kg": 1, "m": 2, "s": -2}, 1.0),
    "J": ({"kg": 1, "m": 2, "s": -2}, 1.0), "Pa": ({"kg": 1, "m": -1, "s": -2}, 1.0),
    "kg/m3": ({"kg": 1, "m": -3}, 1.0), "kg.m2": ({"kg": 1, "m": 2}, 1.0),
    "m/s": ({"m": 1, "s": -1}, 1.0), "m/s2": ({"m": 1, "s": -2}, 1.0),
    "rad": ({"rad": 1}, 1.0), "rad/s": ({"rad": 1, "s": -1}, 1.0), "rad/s2": ({"rad": 1, "s": -2}, 1.0),
    "deg": ({"rad": 1}, math.pi / 180.0), "N.m.s/rad": ({"kg": 1, "m": 2, "s": -1, "rad": -1}, 1.0),
    "N.m/rad": ({"kg": 1, "m": 2, "s": -2, "rad": -1}, 1.0),
    "N/m": ({"kg": 1, "s": -2}, 1.0), "N.s/m": ({"kg": 1, "s": -1}, 1.0),
}
