"""Reference trajectories in the generalized coordinates (paper sec. 6).

Each trajectory returns (xi_d, xi_d_dot, xi_d_ddot), all analytic. Arm references are
given as the paper's (q1, q2) and converted to the (ux, uy) chart with their derivatives.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.params import ParameterError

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


class _Trajectory:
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


@dataclass(frozen=True)
class Hover(_Trajectory):
    """Hold a position with a fixed arm shape."""

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m
    q1: float = 0.0  # rad, bending
    q2: float = 0.0  # rad, bending direction

    def table(self, t: float) -> np.ndarray:
        z = (0.0, 0.0, 0.0)
        return _pack(self.position, z, z, (self.q1, self.q2), (0.0, 0.0), (0.0, 0.0))


@dataclass(frozen=True)
class Helix(_Trajectory):
    """p_d = [r cos(2 pi t / T) - r, r sin(2 pi t / T), c t]; arm fixed (paper's first case)."""

    radius: float = 4.0  # m
    period: float = 15.0  # s
    climb_rate: float = 0.2  # m/s
    q1: float = math.pi / 2  # rad
    q2: float = math.pi / 4  # rad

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


@dataclass(frozen=True)
class Infinity(_Trajectory):
    """p_d = [a sin(t / 4), a sin(t / 2), h]; arm circling at q1, q2 = 2 pi t / T_arm (second case)."""

    amplitude: float = 2.5  # m
    height: float = 2.0  # m
    rate: float = 0.25  # rad/s of the x term; the y term runs at twice it
    q1: float = math.pi / 2  # rad
    arm_period: float = 17.0  # s per revolution of q2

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


TRAJECTORIES = {"hover": Hover, "helix": Helix, "infinity": Infinity}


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
