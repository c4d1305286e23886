"""MAVLink messages as the links build and send them: one endpoint per system and
component, sends packed with every field saturated (``wire.pack``) and counted by
message type, the integer units MAVLink fixes for positions and velocities, and the state
vectors the PX4 link sends and the external autopilot reads.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from .frames import enu_to_ned
from .wire import pack

# MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN param1: reboot the autopilot (here: reset the plant)
REBOOT_AUTOPILOT = 1
# the generalized state [xi, xi_dot] (ENU/FLU, as the model) in six DEBUG_VECT: position,
# attitude, arm (ux, uy, q1) of xi, then the same of xi_dot (with q2)
STATE_VECTOR_NAMES = ("XI_POS", "XI_ATT", "XI_ARM", "XD_POS", "XD_ATT", "XD_ARM")


def endpoint(system: int, component: int) -> mavlink.MAVLink:
    """A MAVLink 2 encoder and parser for this system and component; bytes it cannot parse
    come back as BAD_DATA messages instead of raising."""
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    mav.robust_parsing = True
    return mav


class Outbox:
    """What one endpoint sends: messages packed, saturated, into one frame for a transport
    (a socket's sendall, a sendto), and counted by type in ``sent`` once it took them."""

    def __init__(self, mav: mavlink.MAVLink, sent: dict | None = None):
        self.mav = mav
        self.sent = {} if sent is None else sent

    def send(self, transport: Callable[[bytes], object], msgs) -> None:
        """transport(frame); an OSError it raises propagates and nothing is counted."""
        transport(pack(self.mav, msgs))
        for m in msgs:
            self.sent[m.get_type()] = self.sent.get(m.get_type(), 0) + 1


def global_int(lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    """Latitude, longitude (degE7) and altitude (mm), as GPS and position messages carry
    them; rounded and saturated to their integer types when sent."""
    return lat_deg * 1e7, lon_deg * 1e7, alt_m * 1e3


def fix_global_int(fix: dict) -> tuple[float, float, float]:
    """:func:`global_int` of a GPS fix (``SensorSuite.gps``)."""
    return global_int(fix["lat_deg"], fix["lon_deg"], fix["alt_m"])


def velocity_ned_cm_s(velocity_enu) -> np.ndarray:
    """A world velocity ENU in m/s as MAVLink's NED in cm/s."""
    return enu_to_ned(velocity_enu) * 100.0


def state_vector_messages(mav: mavlink.MAVLink, time_us: int, xi, xi_dot, q1: float, q2: float) -> list:
    """[xi, xi_dot] with the arm's angles q1, q2 (rad) as the six DEBUG_VECT of
    :data:`STATE_VECTOR_NAMES`, float32, stamped time_us."""
    return [
        mav.debug_vect_encode(name.encode(), time_us, *v)
        for name, v in zip(
            STATE_VECTOR_NAMES,
            (xi[0:3], xi[3:6], (xi[6], xi[7], q1), xi_dot[0:3], xi_dot[3:6], (xi_dot[6], xi_dot[7], q2)),
        )
    ]


def state_from_vectors(vectors: dict) -> tuple[np.ndarray, np.ndarray]:
    """(xi, xi_dot) from the (x, y, z) of each of :data:`STATE_VECTOR_NAMES`."""
    v = [vectors[n] for n in STATE_VECTOR_NAMES]
    return np.array([*v[0], *v[1], v[2][0], v[2][1]]), np.array([*v[3], *v[4], v[5][0], v[5][1]])
