"""Frame conversions between this project (world ENU, body FLU) and MAVLink / PX4 (world
NED, body FRD). All conversions are rotations by 180 degrees, so each is its own inverse.

    world vectors      (north, east, down) = (y, x, -z)
    body vectors       FRD = (x, -y, -z)
    attitude           R_ned_frd = M_ned_enu R_enu_flu M_flu_frd
                       q_ned_frd = q_enu_to_ned * q_enu_flu * q_flu_to_frd^-1
    Euler angles       roll stays, pitch changes sign, yaw_ned = pi/2 - yaw_enu
"""

from __future__ import annotations

import math

import numpy as np

#: ENU -> NED as a rotation matrix (swap x, y; flip z) and quaternion [w, x, y, z].
M_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
Q_ENU_TO_NED = np.array([0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])
#: FLU -> FRD (180 degrees about x).
M_FRD_FLU = np.diag([1.0, -1.0, -1.0])
Q_FLU_TO_FRD = np.array([0.0, 1.0, 0.0, 0.0])


_NED_ORDER = [1, 0, 2]  # (north, east, down) = (y, x, -z)
_NED_SIGNS = np.array([1.0, 1.0, -1.0])
_FRD_SIGNS = np.array([1.0, -1.0, -1.0])  # FRD = (x, -y, -z)


def enu_to_ned(v) -> np.ndarray:
    """World vector(s) ENU -> NED (also NED -> ENU); works on (..., 3)."""
    return np.asarray(v, dtype=float)[..., _NED_ORDER] * _NED_SIGNS


ned_to_enu = enu_to_ned


def flu_to_frd(v) -> np.ndarray:
    """Body vector(s) FLU -> FRD (also FRD -> FLU); works on (..., 3)."""
    return np.asarray(v, dtype=float) * _FRD_SIGNS


def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product of quaternions [w, x, y, z]."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_conjugate(q) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_enu_flu_to_ned_frd(q) -> np.ndarray:
    """Attitude quaternion body FLU -> world ENU  to  body FRD -> world NED ([w, x, y, z], w >= 0)."""
    out = quat_multiply(quat_multiply(Q_ENU_TO_NED, np.asarray(q, dtype=float)), quat_conjugate(Q_FLU_TO_FRD))
    return out if out[0] >= 0 else -out


def quat_ned_frd_to_enu_flu(q) -> np.ndarray:
    """The inverse of :func:`quat_enu_flu_to_ned_frd`."""
    out = quat_multiply(quat_multiply(quat_conjugate(Q_ENU_TO_NED), np.asarray(q, dtype=float)), Q_FLU_TO_FRD)
    return out if out[0] >= 0 else -out


def euler_enu_flu_to_ned_frd(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """Z-Y-X Euler angles of the FLU body in ENU -> those of the FRD body in NED (rad)."""
    yaw_ned = math.pi / 2 - yaw
    return roll, -pitch, math.atan2(math.sin(yaw_ned), math.cos(yaw_ned))


def geodetic_from_enu(
    east: float,
    north: float,
    up: float,
    lat0_deg: float,
    lon0_deg: float,
    alt0_m: float,
    earth_radius: float = 6371000.0,
) -> tuple[float, float, float]:
    """Flat-earth latitude, longitude (deg) and altitude (m) around a home point."""
    lat = lat0_deg + math.degrees(north / earth_radius)
    lon = lon0_deg + math.degrees(east / (earth_radius * math.cos(math.radians(lat0_deg))))
    return lat, lon, alt0_m + up
