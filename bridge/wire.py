"""MAVLink on the wire for both links: every field sent fits its type, every datagram is
parsed on its own, every command parameter that names a message is checked.

Field types are those of pymavlink's generated dialect (``fieldtypes`` of each message
class, from common.xml). A value outside its type would make ``struct`` raise and take
the link down (an int16 velocity in cm/s above 327 m/s, an acceleration in mG above 32 g
in a flip), so values are saturated instead: integers are rounded and clipped to their
range (NaN, which no integer can hold, becomes 0), finite floats beyond float32 are
clipped to its largest value, NaN is kept (MAVLink's "unknown").
"""

from __future__ import annotations

import functools
import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

INTEGER_RANGES = {
    f"{sign}int{bits}_t": ((0, 2**bits - 1) if sign else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1))
    for sign in ("", "u")
    for bits in (8, 16, 32, 64)
}
FLOAT32_MAX = float(np.finfo(np.float32).max)
MAX_MESSAGE_ID = 2**24 - 1  # MAVLink 2's message id has 24 bits
CENTIDEGREES = 36000  # headings and courses in cdeg: 0 .. 35999
# A peer that has not taken what was sent within this time has stopped reading (PX4 reads
# every cycle, 4 ms; its own receive timeout is 1 s, SimulatorMavlink::run): drop it
# rather than block the simulation for ever.
SEND_TIMEOUT_S = 1.0
# Kernel send buffer of a PX4 connection (Linux doubles it). A lockstep step sends well under
# 1 kB, so this holds many steps; without it TCP autotuning lets hundreds of kB (tens of
# seconds of sensor data) queue for a peer that stopped reading before SEND_TIMEOUT_S can
# notice, all of it stale by the time it is read.
SEND_BUFFER_BYTES = 16384


@functools.lru_cache(maxsize=None)
def _limits(cls) -> tuple:
    """(field, low, high, integer) of each numeric field of a message class; char and
    double fields need none (strings; a Python float is a double)."""
    out = []
    for name, kind in zip(getattr(cls, "fieldnames", ()), getattr(cls, "fieldtypes", ())):
        if kind in INTEGER_RANGES:
            out.append((name, *INTEGER_RANGES[kind], True))
        elif kind == "float":
            out.append((name, -FLOAT32_MAX, FLOAT32_MAX, False))
    return tuple(out)


def _fit(x, low, high, integer):
    if integer:
        if isinstance(x, (int, np.integer)):  # exact, also beyond 2**53 (uint64 times)
            return min(max(int(x), low), high)
        x = float(x)
        return 0 if math.isnan(x) else int(round(min(max(x, low), high)))
    return min(max(float(x), low), high)  # NaN passes min and max unchanged


def saturate(msg):
    """The message with every numeric field (and array element) within its MAVLink type.
    Fields already within it are left as they are (this runs for every message sent)."""
    for name, low, high, integer in _limits(type(msg)):
        v = getattr(msg, name)
        if isinstance(v, (list, tuple, np.ndarray)):
            setattr(msg, name, [_fit(x, low, high, integer) for x in v])
        elif integer:
            if type(v) is not int or not low <= v <= high:
                setattr(msg, name, _fit(v, low, high, True))
        elif not low <= v <= high and v == v:  # beyond float32 (NaN compares False both ways)
            setattr(msg, name, _fit(v, low, high, False))
    return msg


def pack(mav, msgs) -> bytes:
    """The messages, saturated, as one byte string; each takes the next sequence number, as
    pymavlink's MAVLink.send numbers them (receivers count gaps in seq as lost packets)."""
    frames = []
    for m in msgs:
        frames.append(saturate(m).pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return b"".join(frames)


def centidegrees(deg: float) -> float:
    """An angle in degrees as a heading or course in cdeg, 0 .. 35999 (NaN stays NaN)."""
    return float(np.rint(deg * 100.0) % CENTIDEGREES)


def parse_datagram(data: bytes) -> list:
    """The messages of one datagram, parsed on its own: a truncated frame ends with its
    datagram (as BAD_DATA) instead of swallowing the start of the next one."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    msgs = parser.parse_buffer(data) or []
    if parser.buf_len():  # a frame that the datagram ends before: dropped with it
        msgs.append(mavlink.MAVLink_bad_data(data[len(data) - parser.buf_len() :], "truncated frame"))
    return msgs


def message_id(value: float) -> int | None:
    """The message id a command parameter (a float) holds, None if it holds none."""
    valid = math.isfinite(value) and value == int(value) and 0 <= value <= MAX_MESSAGE_ID
    return int(value) if valid else None


def addressed_to(msg, system: int, component: int) -> bool:
    """True unless the message names another system or component as its target (0, or no
    target field: every one)."""
    return getattr(msg, "target_system", 0) in (0, system) and getattr(msg, "target_component", 0) in (0, component)
