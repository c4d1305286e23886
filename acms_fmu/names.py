"""Names and units shared by every layer: the generalized coordinates and the FMI unit table.
Imports nothing from acms_fmu (any module may import this one, and it loads no numba).

The units are FMI's (``N.m`` newton metre, ``m/s2`` metre per second squared, ``1`` a ratio).
"""

import math

#: The one-section model's generalized coordinates xi (paper sec. 2): the UAV's position in the
#: world frame, its Euler angles (ZYX) and the arm's bending vector (ux, uy) = theta (cos phi, sin phi).
COORDINATE_NAMES = ("x", "y", "z", "roll", "pitch", "yaw", "ux", "uy")
COORDINATE_UNITS = ("m", "m", "m", "rad", "rad", "rad", "rad", "rad")
#: The Euler angles among them (wrapped to (-pi, pi] wherever an error is taken)
ATTITUDE_NAMES = COORDINATE_NAMES[3:6]


def higher_mode_names(modes: int) -> tuple[str, ...]:
    """Names of the curvature modes beyond mode 0 (which keeps the paper's ux, uy): ux1, uy1,
    ux2, uy2, ... for ``modes`` modes per bending direction (none for one)."""
    return tuple(f"{axis}{k}" for k in range(1, modes) for axis in ("ux", "uy"))


def coordinate_names(modes: int) -> tuple[str, ...]:
    """x .. yaw, then ux, uy (mode 0, today's names) and ux1, uy1, ... for the higher modes."""
    return (*COORDINATE_NAMES, *higher_mode_names(modes))


# unit -> (SI base unit exponents, factor)
UNIT_DEFINITIONS = {
    "1": ({}, 1.0),
    "kg": ({"kg": 1}, 1.0),
    "m": ({"m": 1}, 1.0),
    "s": ({"s": 1}, 1.0),
    "N": ({"kg": 1, "m": 1, "s": -2}, 1.0),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, 1.0),
    "J": ({"kg": 1, "m": 2, "s": -2}, 1.0),
    "Pa": ({"kg": 1, "m": -1, "s": -2}, 1.0),
    "kg/m3": ({"kg": 1, "m": -3}, 1.0),
    "kg.m2": ({"kg": 1, "m": 2}, 1.0),
    "m/s": ({"m": 1, "s": -1}, 1.0),
    "s/m": ({"m": -1, "s": 1}, 1.0),
    "m/s2": ({"m": 1, "s": -2}, 1.0),
    "rad": ({"rad": 1}, 1.0),
    "rad/s": ({"rad": 1, "s": -1}, 1.0),
    "rad/s2": ({"rad": 1, "s": -2}, 1.0),
    "deg": ({"rad": 1}, math.pi / 180.0),
    "N.m.s/rad": ({"kg": 1, "m": 2, "s": -1, "rad": -1}, 1.0),
    "N.m/rad": ({"kg": 1, "m": 2, "s": -2, "rad": -1}, 1.0),
    "N/m": ({"kg": 1, "s": -2}, 1.0),
    "N.s/m": ({"kg": 1, "s": -1}, 1.0),
    "m2": ({"m": 2}, 1.0),
    "kg/rad": ({"kg": 1, "rad": -1}, 1.0),
}
