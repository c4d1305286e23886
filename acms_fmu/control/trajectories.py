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
HOVER, HELIX, INFINITY = 0, 1, 2  # registry codes (the reference FMU's ``kind``)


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
        _pack(out, (r * c - r, r * s, climb * t), (-r * w * s, r * w * c, climb), (-r * w * w * c, -r * w * w * s, 0.0),
              (prm[3], prm[4]), z2, z2)
    elif code == INFINITY:  # amplitude, height, rate, q1, arm_period
        a, h, w = prm[0], prm[1], prm[2]
        wq = 2 * math.pi / prm[4]
        _pack(out, (a * math.sin(w * t), a * math.sin(2 * w * t), h),
              (a * w * math.cos(w * t), 2 * a * w * math.cos(2 * w * t), 0.0),
              (-a * w * w * math.sin(w * t), -4 * a * w * w * math.sin(2 * w * t), 0.0),
              (prm[3], wq * t), (0.0, wq), z2)
    else:
        out[:] = math.nan


#: codes :func:`reference_rows` evaluates (a trajectory registered elsewhere has its own table)
COMPILED_CODES = (HOVER, HELIX, INFINITY)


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
            if np.ndim(v) != np.ndim(f.default):  # a list for a number, or a number for a list
                raise ParameterError(f"trajectory.{name} = {v!r} is invalid: must be "
                                     + ("a number" if np.ndim(f.default) == 0 else f"{len(f.default)} numbers"))
            if f.metadata.get("positive") and not v > 0:
                raise ParameterError(f"trajectory.{name} = {v!r} is invalid: must be > 0")

    @property
    def flat(self) -> np.ndarray:
        """The fields, flattened in declaration order (:func:`reference_rows`' prm)."""
        return np.array([float(x) for name in self.__dataclass_fields__
                         for x in np.atleast_1d(getattr(self, name)).tolist()])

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
    arm_period: float = parameter(17.0, "s", "time per revolution of q2 (q2 = 2 pi t / arm_period), > 0",
                                  positive=True)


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
