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

from ..model.params import ParameterError, doc

Reference = tuple[np.ndarray, np.ndarray, np.ndarray]


def _pack(p, pd, pdd, q, qd, qdd) -> np.ndarray:
    """Rows xi_d, xi_d_dot, xi_d_ddot (3, 8) from position and arm-angle triples (floats):
    zero Euler angles (the fully actuated UAV holds its attitude), the arm in (ux, uy)."""
    # (q1, q2) -> (ux, uy) with derivatives, as kinematics.bending_from_angles
    c, s = math.cos(q[1]), math.sin(q[1])
    q1, q1d, q2d = q[0], qd[0], qd[1]
    r = qdd[0] - q1 * q2d**2
    n = 2.0 * q1d * q2d + q1 * qdd[1]
    # one flat list: numpy builds it in half the time of the nested (3, 8) one
    return np.array([p[0], p[1], p[2], 0.0, 0.0, 0.0, q1 * c, q1 * s,
                     pd[0], pd[1], pd[2], 0.0, 0.0, 0.0, q1d * c - q1 * q2d * s, q1d * s + q1 * q2d * c,
                     pdd[0], pdd[1], pdd[2], 0.0, 0.0, 0.0, r * c - n * s, r * s + n * c]).reshape(3, 8)


#: name -> trajectory class, in the order of registration
TRAJECTORIES: dict[str, type] = {}


def parameter(default, unit: str, description: str):
    """A trajectory field: its default, unit and description (the reference FMU's parameter)."""
    return field(default=default, metadata=doc(unit, description))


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
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if not all(isinstance(x, (int, float)) and math.isfinite(x) for x in np.atleast_1d(v).tolist()):
                raise ParameterError(f"trajectory.{name} = {v!r} is invalid: must be finite")

    def table(self, t: float) -> np.ndarray:
        """[xi_d; xi_d_dot; xi_d_ddot] at t (s), shape (3, 8)."""
        raise NotImplementedError

    def __call__(self, t: float) -> Reference:
        """(xi_d, xi_d_dot, xi_d_ddot) at t (s)."""
        rows = self.table(t)
        return rows[0], rows[1], rows[2]


@register("hover", 0)
@dataclass(frozen=True)
class Hover(_Trajectory):
    """Hold a position with a fixed arm shape."""

    position: tuple[float, float, float] = parameter((0.0, 0.0, 0.0), "m", "position held")
    q1: float = parameter(0.0, "rad", "arm bending angle held")
    q2: float = parameter(0.0, "rad", "arm bending direction held")

    def table(self, t: float) -> np.ndarray:
        z = (0.0, 0.0, 0.0)
        return _pack(self.position, z, z, (self.q1, self.q2), (0.0, 0.0), (0.0, 0.0))


@register("helix", 1)
@dataclass(frozen=True)
class Helix(_Trajectory):
    """p_d = [r cos(2 pi t / T) - r, r sin(2 pi t / T), c t]; arm fixed (paper's first case)."""

    radius: float = parameter(4.0, "m", "radius r of p_d = [r cos(2 pi t/T) - r, r sin(2 pi t/T), c t]")
    period: float = parameter(15.0, "s", "time per turn T, > 0")
    climb_rate: float = parameter(0.2, "m/s", "climb rate c")
    q1: float = parameter(math.pi / 2, "rad", "arm bending angle held")
    q2: float = parameter(math.pi / 4, "rad", "arm bending direction held")

    def __post_init__(self):
        super().__post_init__()
        if not self.period > 0:
            raise ParameterError(f"trajectory.period = {self.period!r} is invalid: must be > 0")

    def table(self, t: float) -> np.ndarray:
        w = 2 * math.pi / self.period
        r = self.radius
        c, s = math.cos(w * t), math.sin(w * t)
        p = (r * c - r, r * s, self.climb_rate * t)
        pd = (-r * w * s, r * w * c, self.climb_rate)
        pdd = (-r * w * w * c, -r * w * w * s, 0.0)
        return _pack(p, pd, pdd, (self.q1, self.q2), (0.0, 0.0), (0.0, 0.0))


@register("infinity", 2)
@dataclass(frozen=True)
class Infinity(_Trajectory):
    """p_d = [a sin(t / 4), a sin(t / 2), h]; arm circling at q1, q2 = 2 pi t / T_arm (second case)."""

    amplitude: float = parameter(2.5, "m", "amplitude a of p_d = [a sin(w t), a sin(2 w t), h]")
    height: float = parameter(2.0, "m", "altitude h")
    rate: float = parameter(0.25, "rad/s", "rate w of the x term (y at twice it)")
    q1: float = parameter(math.pi / 2, "rad", "arm bending angle held")
    arm_period: float = parameter(17.0, "s", "time per revolution of q2 (q2 = 2 pi t / arm_period), > 0")

    def __post_init__(self):
        super().__post_init__()
        if not self.arm_period > 0:
            raise ParameterError(f"trajectory.arm_period = {self.arm_period!r} is invalid: must be > 0")

    def table(self, t: float) -> np.ndarray:
        a, w = self.amplitude, self.rate
        p = (a * math.sin(w * t), a * math.sin(2 * w * t), self.height)
        pd = (a * w * math.cos(w * t), 2 * a * w * math.cos(2 * w * t), 0.0)
        pdd = (-a * w * w * math.sin(w * t), -4 * a * w * w * math.sin(2 * w * t), 0.0)
        wq = 2 * math.pi / self.arm_period
        return _pack(p, pd, pdd, (self.q1, wq * t), (0.0, wq), (0.0, 0.0))


def make_trajectory(kind: str, **kwargs):
    """Build a trajectory by name; unknown names and fields are refused by name."""
    if kind not in TRAJECTORIES:
        raise ParameterError(f"trajectory.kind = {kind!r} is invalid: must be one of {tuple(TRAJECTORIES)}")
    cls = TRAJECTORIES[kind]
    fields = cls.__dataclass_fields__
    unknown = set(kwargs) - set(fields)
    if unknown:
        raise ParameterError(f"unknown trajectory parameter(s) for {kind}: {', '.join(sorted(unknown))}; "
                             f"known: {', '.join(fields)}")
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in kwargs.items()}
    return cls(**kwargs)
