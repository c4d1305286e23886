"""Reference trajectories in the generalized coordinates (paper sec. 6), and their registry.

Each trajectory returns (xi_d, xi_d_dot, xi_d_ddot), all analytic. Arm references are
given as the paper's (q1, q2) and converted to the (ux, uy) chart with their derivatives.

A trajectory is declared once, here: a frozen dataclass registered with
:func:`register` under its scenario name (``trajectory.kind``) and its integer code
(the reference FMU's ``kind``), its fields declared with :func:`parameter` (default,
unit, description). Scenario loading, the reference FMU (one parameter
``<name>.<field>`` per field) and the master read the registry, so a new trajectory
touches this file only (the FMUs bundle it: rebuild them to use it there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..model.params import ParameterError, doc

Reference = tuple[np.ndarray, np.ndarray, np.ndarray]


@njit(cache=True)
def _pack(out, p, pd, pdd, q, qd, qdd):
    """Rows xi_d, xi_d_dot, xi_d_ddot into out (3, 8) from position and arm-angle pairs
    (tuples of floats): zero Euler angles (the fully actuated UAV holds its attitude), the
    arm in (ux, uy)."""
    # (q1, q2) -> (ux, uy) with derivatives, as kinematics.bending_from_angles
    c, s = math.cos(q[1]), math.sin(q[1])
    q1, q1d, q2d = q[0], qd[0], qd[1]
    r = qdd[0] - q1 * q2d**2
    n = 2.0 * q1d * q2d + q1 * qdd[1]
    out[:] = 0.0
    out[0, 0], out[0, 1], out[0, 2], out[0, 6], out[0, 7] = p[0], p[1], p[2], q1 * c, q1 * s
    out[1, 0], out[1, 1], out[1, 2] = pd[0], pd[1], pd[2]
    out[1, 6], out[1, 7] = q1d * c - q1 * q2d * s, q1d * s + q1 * q2d * c
    out[2, 0], out[2, 1], out[2, 2] = pdd[0], pdd[1], pdd[2]
    out[2, 6], out[2, 7] = r * c - n * s, r * s + n * c


def reference_table(p, pd, pdd, q=(0.0, 0.0), qd=(0.0, 0.0), qdd=(0.0, 0.0)) -> np.ndarray:
    """[xi_d; xi_d_dot; xi_d_ddot] (3, 8) from the position p, its rate pd and acceleration pdd
    (m, m/s, m/s2) and the arm's (q1, q2) with rates (rad, rad/s, rad/s2), zero Euler angles:
    for the ``table`` of a trajectory of one's own."""
    out = np.empty((3, 8))
    _pack(out, *(tuple(float(x) for x in v) for v in (p, pd, pdd, q, qd, qdd)))
    return out


# The built-in trajectories' formulas, compiled: the Python classes below and the compiled
# closed loop (acms_fmu.sim.closed_loop) evaluate the same code. prm holds a trajectory's
# fields flattened in declaration order (``_Trajectory.flat``).
HOVER, HELIX, INFINITY, WAYPOINTS = 0, 1, 2, 3  # registry codes (the reference FMU's ``kind``)
#: the most waypoints of a ``waypoints`` trajectory (its fields are arrays of this size)
MAX_WAYPOINTS = 12


@njit(cache=True)
def _blend(tau):
    """The minimum-jerk blend s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 on [0, 1] and its first
    two derivatives (Flash & Hogan, J. Neurosci. 5, 1985): rest to rest, zero acceleration at both ends."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    t2 = tau * tau
    return (
        t2 * tau * (10.0 + tau * (-15.0 + 6.0 * tau)),
        30.0 * t2 * (1.0 - tau) ** 2,
        60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau),
    )


@njit(cache=True)
def _waypoints(prm, t, out):
    """The ``waypoints`` trajectory (prm: count, then times, x, y, z, q1, q2, MAX_WAYPOINTS
    each): held at the first before its time and at the last after its time, a minimum-jerk
    blend between consecutive ones."""
    m = MAX_WAYPOINTS
    count = int(prm[0])
    i = 0
    while i < count - 2 and t >= prm[1 + i + 1]:
        i += 1
    j = min(i + 1, count - 1)
    t0, t1 = prm[1 + i], prm[1 + j]
    s, sd, sdd = (0.0, 0.0, 0.0) if j == i else _blend((t - t0) / (t1 - t0))
    rate = 0.0 if j == i else 1.0 / (t1 - t0)
    v = np.empty((5, 3))  # x y z q1 q2: value, rate, acceleration
    for c in range(5):
        a, b = prm[1 + (c + 1) * m + i], prm[1 + (c + 1) * m + j]
        v[c, 0], v[c, 1], v[c, 2] = a + (b - a) * s, (b - a) * sd * rate, (b - a) * sdd * rate * rate
    _pack(
        out,
        (v[0, 0], v[1, 0], v[2, 0]),
        (v[0, 1], v[1, 1], v[2, 1]),
        (v[0, 2], v[1, 2], v[2, 2]),
        (v[3, 0], v[4, 0]),
        (v[3, 1], v[4, 1]),
        (v[3, 2], v[4, 2]),
    )


@njit(cache=True)
def reference_rows(code, prm, t, out):
    """[xi_d; xi_d_dot; xi_d_ddot] at t (s) into out (3, 8) for a built-in trajectory code."""
    z2 = (0.0, 0.0)
    z3 = (0.0, 0.0, 0.0)
    if code == HOVER:  # position (3), q1, q2
        _pack(out, (prm[0], prm[1], prm[2]), z3, z3, (prm[3], prm[4]), z2, z2)
    elif code == HELIX:  # radius, period, climb_rate, q1, q2
        r, w, climb = prm[0], 2 * math.pi / prm[1], prm[2]
        c, s = math.cos(w * t), math.sin(w * t)
        _pack(
            out,
            (r * c - r, r * s, climb * t),
            (-r * w * s, r * w * c, climb),
            (-r * w * w * c, -r * w * w * s, 0.0),
            (prm[3], prm[4]),
            z2,
            z2,
        )
    elif code == INFINITY:  # amplitude, height, rate, q1, arm_period
        a, h, w = prm[0], prm[1], prm[2]
        wq = 2 * math.pi / prm[4]
        _pack(
            out,
            (a * math.sin(w * t), a * math.sin(2 * w * t), h),
            (a * w * math.cos(w * t), 2 * a * w * math.cos(2 * w * t), 0.0),
            (-a * w * w * math.sin(w * t), -4 * a * w * w * math.sin(2 * w * t), 0.0),
            (prm[3], wq * t),
            (0.0, wq),
            z2,
        )
    elif code == WAYPOINTS:
        _waypoints(prm, t, out)
    else:
        out[:] = math.nan


#: codes :func:`reference_rows` evaluates (a trajectory registered elsewhere has its own table)
COMPILED_CODES = (HOVER, HELIX, INFINITY, WAYPOINTS)


#: name -> trajectory class, in the order of registration
TRAJECTORIES: dict[str, type] = {}


def parameter(default, unit: str, description: str, positive: bool = False):
    """A trajectory field: its default, unit and description (the reference FMU's
    parameter); ``positive``: values <= 0 are refused (a period, say)."""
    return field(default=default, metadata=doc(unit, description) | {"positive": positive})


def register(name: str, code: int):
    """Class decorator: a trajectory under its scenario name and its reference-FMU code
    (codes run 0, 1, 2, ... without gaps: the FMU's ``kind`` is an enumeration)."""

    def add(cls):
        taken = {c.code: n for n, c in TRAJECTORIES.items()}
        if name in TRAJECTORIES or code in taken:
            raise ValueError(f"trajectory {name!r} (code {code}): name or code already registered")
        cls.kind, cls.code = name, code
        TRAJECTORIES[name] = cls
        return cls

    return add


def by_code(code: int) -> type:
    """The trajectory class of a reference-FMU code; ParameterError naming ``kind`` otherwise."""
    for cls in TRAJECTORIES.values():
        if cls.code == code:
            return cls
    known = ", ".join(f"{c.code} ({n})" for n, c in TRAJECTORIES.items())
    raise ParameterError(f"kind = {code} is invalid: must be one of {known}")


class _Trajectory:
    kind: str  # set by register
    code: int

    def __post_init__(self):
        for name, f in self.__dataclass_fields__.items():
            v = getattr(self, name)
            if not all(isinstance(x, (int, float)) and math.isfinite(x) for x in np.atleast_1d(v).tolist()):
                raise ParameterError(f"trajectory.{name} = {v!r} is invalid: must be finite")
            if np.ndim(v) != np.ndim(f.default) or np.size(v) != np.size(f.default):  # a list for a number, ...
                raise ParameterError(
                    f"trajectory.{name} = {v!r} is invalid: must be "
                    + ("a number" if np.ndim(f.default) == 0 else f"{len(f.default)} numbers")
                )
            if f.metadata.get("positive") and not v > 0:
                raise ParameterError(f"trajectory.{name} = {v!r} is invalid: must be > 0")

    @property
    def flat(self) -> np.ndarray:
        """The fields, flattened in declaration order (:func:`reference_rows`' prm)."""
        return np.array(
            [float(x) for name in self.__dataclass_fields__ for x in np.atleast_1d(getattr(self, name)).tolist()]
        )

    def table(self, t: float) -> np.ndarray:
        """[xi_d; xi_d_dot; xi_d_ddot] at t (s), shape (3, 8) (a trajectory registered with
        a code :func:`reference_rows` does not know overrides this)."""
        try:
            prm = self._flat
        except AttributeError:
            prm = self.flat
            object.__setattr__(self, "_flat", prm)  # frozen: fields do not change
        out = np.empty((3, 8))
        reference_rows(self.code, prm, float(t), out)
        return out

    def __call__(self, t: float) -> Reference:
        """(xi_d, xi_d_dot, xi_d_ddot) at t (s)."""
        rows = self.table(t)
        return rows[0], rows[1], rows[2]


@register("hover", HOVER)
@dataclass(frozen=True)
class Hover(_Trajectory):
    """Hold a position with a fixed arm shape."""

    position: tuple[float, float, float] = parameter((0.0, 0.0, 0.0), "m", "position held")
    q1: float = parameter(0.0, "rad", "arm bending angle held")
    q2: float = parameter(0.0, "rad", "arm bending direction held")


@register("helix", HELIX)
@dataclass(frozen=True)
class Helix(_Trajectory):
    """p_d = [r cos(2 pi t / T) - r, r sin(2 pi t / T), c t]; arm fixed (paper's first case)."""

    radius: float = parameter(4.0, "m", "radius r of p_d = [r cos(2 pi t/T) - r, r sin(2 pi t/T), c t]")
    period: float = parameter(15.0, "s", "time per turn T, > 0", positive=True)
    climb_rate: float = parameter(0.2, "m/s", "climb rate c")
    q1: float = parameter(math.pi / 2, "rad", "arm bending angle held")
    q2: float = parameter(math.pi / 4, "rad", "arm bending direction held")


@register("infinity", INFINITY)
@dataclass(frozen=True)
class Infinity(_Trajectory):
    """p_d = [a sin(t / 4), a sin(t / 2), h]; arm circling at q1, q2 = 2 pi t / T_arm (second case)."""

    amplitude: float = parameter(2.5, "m", "amplitude a of p_d = [a sin(w t), a sin(2 w t), h]")
    height: float = parameter(2.0, "m", "altitude h")
    rate: float = parameter(0.25, "rad/s", "rate w of the x term (y at twice it)")
    q1: float = parameter(math.pi / 2, "rad", "arm bending angle held")
    arm_period: float = parameter(17.0, "s", "time per revolution of q2 (q2 = 2 pi t / arm_period), > 0", positive=True)


_NO_WAYPOINTS = (0.0,) * MAX_WAYPOINTS


@register("waypoints", WAYPOINTS)
@dataclass(frozen=True)
class Waypoints(_Trajectory):
    """Rest to rest through up to 12 waypoints (position, q1, q2 at given times): a minimum-jerk
    blend between consecutive ones, held before the first and after the last. Each field
    lists the waypoints in order; entries beyond ``count`` are not used (give fewer: the
    rest is filled with the last)."""

    count: int = parameter(1, "", "number of waypoints used (1..12)")
    times: tuple[float, ...] = parameter(_NO_WAYPOINTS, "s", "time of each waypoint, increasing")
    x: tuple[float, ...] = parameter(_NO_WAYPOINTS, "m", "x of each waypoint")
    y: tuple[float, ...] = parameter(_NO_WAYPOINTS, "m", "y of each waypoint")
    z: tuple[float, ...] = parameter(_NO_WAYPOINTS, "m", "z of each waypoint")
    q1: tuple[float, ...] = parameter(_NO_WAYPOINTS, "rad", "arm bending angle at each waypoint")
    q2: tuple[float, ...] = parameter(_NO_WAYPOINTS, "rad", "arm bending direction at each waypoint")

    def __post_init__(self):
        m = MAX_WAYPOINTS
        count = self.count
        if isinstance(count, bool) or not isinstance(count, (int, float)) or count != int(count) or not 1 <= count <= m:
            raise ParameterError(f"trajectory.count = {count!r} is invalid: must be an integer in 1..{m}")
        object.__setattr__(self, "count", int(count))
        for name in ("times", "x", "y", "z", "q1", "q2"):  # fewer: filled with the last
            v = getattr(self, name)
            if isinstance(v, (list, tuple)) and 1 <= len(v) < m:
                object.__setattr__(self, name, tuple(v) + (v[-1],) * (m - len(v)))
            elif not isinstance(v, (list, tuple)) or len(v) != m:
                raise ParameterError(f"trajectory.{name} = {v!r} is invalid: must be 1 to {m} numbers")
        super().__post_init__()
        times = self.times[: self.count]
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ParameterError(
                f"trajectory.times = {list(self.times)!r} is invalid: the first count = {self.count} must increase"
            )


def make_trajectory(kind: str, **kwargs):
    """Build a trajectory by name; unknown names and fields are refused by name."""
    if kind not in TRAJECTORIES:
        raise ParameterError(f"trajectory.kind = {kind!r} is invalid: must be one of {tuple(TRAJECTORIES)}")
    cls = TRAJECTORIES[kind]
    fields = cls.__dataclass_fields__
    unknown = set(kwargs) - set(fields)
    if unknown:
        raise ParameterError(
            f"unknown trajectory parameter(s) for {kind}: {', '.join(sorted(unknown))}; known: {', '.join(fields)}"
        )
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in kwargs.items()}
    return cls(**kwargs)
