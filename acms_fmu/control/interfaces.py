"""What a controller and a reference trajectory must provide to fly the ACMS, and how a
user's own class is found by name ("package.module:Class").

Coordinates are the generalized coordinates xi = [x, y, z, roll, pitch, yaw, ux, uy]:
position in m (world ENU), Euler angles in rad, the arm's bending vector (ux, uy) =
q1 (cos q2, sin q2) in rad; xi_dot in m/s and rad/s, xi_ddot in m/s^2 and rad/s^2.

A **controller** is a class built from the controller's model of the vehicle,
``Controller(nominal: ACMSParams, **options)``, with one method called once per control
step (s), in order of time::

    update(xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt) -> result

``xi, xi_dot`` are the measured state at t_k, ``xi_d, xi_d_dot, xi_d_ddot`` the reference
at t_k; the commands are held over [t_k, t_k + dt]. ``result`` has ``thrusts`` (N, one per
rotor, 0 <= T <= rotors.max_thrust) and ``tensions`` (N, one per tendon, >= 0), and may
have ``delta`` (8 generalized forces, N and N m: an adaptation estimate, recorded as the
``delta_*`` columns), ``thrust_saturated`` and ``tension_clipped`` (booleans); missing
ones are recorded as zero. The built-in
:class:`~acms_fmu.control.asmc.AdaptiveSlidingModeController` is one
(``options``: gains, tendon_rule). A state the controller keeps (integrators, estimates)
lives in the instance; its FMU (``acms build-controller-fmu``) copies the instance with
:func:`copy.deepcopy` to redo a step, so it must be copyable. An optional ``warm_up()``
loads compiled code before a run's clock starts (otherwise one update of a copy does).

A **trajectory** is a callable ``trajectory(t) -> (xi_d, xi_d_dot, xi_d_ddot)`` of time
(s), each 8 numbers in the units above; a class is built as ``Trajectory(**options)``.
The built-in ones are in :mod:`acms_fmu.control.trajectories`.

Copy ``controller_template.py`` or ``trajectory_template.py`` (in this package) to start
one; ``acms simulate helix --controller mypkg.mod:MyController`` flies it.

A controller's code (its constructor, ``update``, ``warm_up`` and copy) runs under a
per-call time limit (:mod:`acms_fmu.control.watchdog`; the scenario key
``controller.time_limit``, 10 s by default): one that blocks or raises ends the run at the
last good step, with its outputs and the reason (the user's exception and traceback).
"""

from __future__ import annotations

import copy
import importlib
import inspect
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..model.params import ACMSParams, ParameterError
from .watchdog import UserCodeRaised, UserCodeTimedOut, Watchdog


@runtime_checkable
class ControlResult(Protocol):
    """What :meth:`Controller.update` returns (see the module docstring for the optional
    ``delta``, ``thrust_saturated`` and ``tension_clipped``)."""

    thrusts: np.ndarray  # N, (rotors.count,)
    tensions: np.ndarray  # N, (3,)


@runtime_checkable
class Controller(Protocol):
    """A controller of the ACMS: ``Controller(nominal: ACMSParams, **options)``."""

    def update(
        self,
        xi: np.ndarray,
        xi_dot: np.ndarray,
        xi_d: np.ndarray,
        xi_d_dot: np.ndarray,
        xi_d_ddot: np.ndarray,
        dt: float,
    ) -> ControlResult:
        """Commands for the state (xi in m, rad; xi_dot in m/s, rad/s) and the reference
        (xi_d, xi_d_dot, xi_d_ddot: m, rad and their first and second derivatives) at
        one control step; dt (s) is the step the commands are held for."""
        ...


@runtime_checkable
class Trajectory(Protocol):
    """A reference: ``Trajectory(**options)``, called with the time."""

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(xi_d, xi_d_dot, xi_d_ddot) at t (s): m and rad, m/s and rad/s, m/s^2 and rad/s^2."""
        ...


#: The measurements a controller may name in ``measures``: {keyword: the plant FMU's output}.
MEASUREMENTS = {"contact_force": "contact.force"}


def measurements(controller) -> tuple[str, ...]:
    """The measurements (keywords of update) a controller (class or instance) names, refused
    by name when unknown."""
    names = getattr(controller, "measures", ())
    if isinstance(names, str) or not all(isinstance(n, str) for n in names):
        raise ParameterError(
            f"{getattr(controller, '__name__', type(controller).__name__)}.measures = {names!r} is "
            f"invalid: must be a tuple of names among {', '.join(MEASUREMENTS)}"
        )
    bad = [n for n in names if n not in MEASUREMENTS]
    if bad:
        raise ParameterError(
            f"{getattr(controller, '__name__', type(controller).__name__)}.measures: unknown "
            f"measurement(s) {', '.join(bad)}; known: {', '.join(MEASUREMENTS)}"
        )
    return tuple(names)


#: Optional fields of a control result and the value recorded when one is missing.
OPTIONAL_RESULTS = {"delta": np.zeros(8), "thrust_saturated": False, "tension_clipped": False}


def load_class(spec: Any, option: str):
    """The class named by ``spec`` = "package.module:Class" (dotted attributes allowed after
    the colon). The working directory is searched first, as ``python -m`` does, so that
    ``examples.pd_controller:PDController`` works from the repository. Any failure is a
    ParameterError naming ``option`` (the command-line option or scenario key)."""
    if not isinstance(spec, str) or spec.count(":") != 1 or not all(spec.partition(":")[::2]):
        raise ParameterError(f'{option} = {spec!r} is invalid: must be "package.module:Class"')
    module_name, _, attr = spec.partition(":")
    cwd = str(Path.cwd())
    if cwd not in sys.path and "" not in sys.path:
        sys.path.insert(0, cwd)
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        raise ParameterError(
            f"{option} = {spec!r}: no module {exc.name!r} (searched the working directory and the installed packages)"
        ) from None
    except Exception as exc:  # noqa: BLE001 - the user's module failed while importing: say so, by name
        raise ParameterError(
            f"{option} = {spec!r}: importing {module_name} failed: {type(exc).__name__}: {exc}"
        ) from None
    obj = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ParameterError(f"{option} = {spec!r}: module {module_name} has no {attr!r}")
        obj = getattr(obj, part)
    if not inspect.isclass(obj):
        raise ParameterError(f"{option} = {spec!r}: {attr} is a {type(obj).__name__}, not a class")
    return obj


def load_controller_class(spec: Any, option: str = "--controller"):
    """A controller class by name; refused by ``option`` unless it has ``update``."""
    cls = load_class(spec, option)
    if not callable(getattr(cls, "update", None)):
        raise ParameterError(
            f"{option} = {spec!r}: {cls.__name__} is not a controller: it has no "
            "update(xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt) method (see acms_fmu.control.interfaces)"
        )
    return cls


def check_options(cls, options: dict, option: str, *leading) -> None:
    """Refuse, naming ``option``, keyword options the constructor of cls does not take
    (checked against its signature; nothing is built)."""
    try:
        inspect.signature(cls).bind(*leading, **options)
    except TypeError as exc:
        raise ParameterError(
            f"{option} = {options!r} is refused by {cls.__module__}.{cls.__qualname__}: {exc}"
        ) from None
    except ValueError:  # no signature to check (a builtin): the constructor will say
        pass


def make_controller(
    cls, nominal: ACMSParams, options: dict, option: str, watchdog: Watchdog | None = None
) -> "CheckedController":
    """``cls(nominal, **options)`` built, and later called, under ``watchdog`` (default: the
    default time limit), its results checked. A constructor that refuses the options is a
    ParameterError naming ``option``; one that raises otherwise or does not return in time
    is UserCodeRaised or UserCodeTimedOut naming the class."""
    watchdog = watchdog or Watchdog()
    built = f"{option}: {cls.__module__}.{cls.__qualname__}(nominal, **{options!r})"
    try:
        ctrl = watchdog.call(built, cls, nominal, **options)
    except UserCodeRaised as exc:
        if isinstance(exc.__cause__, TypeError):
            raise ParameterError(f"{built} failed: {exc.__cause__}") from None
        raise
    return CheckedController(ctrl, nominal.rotors.count, option, watchdog)


@dataclass(slots=True)
class Commands:
    """One step's commands of a user's controller, completed to what a run records."""

    thrusts: np.ndarray  # N (n,)
    tensions: np.ndarray  # N (3,)
    delta: np.ndarray  # N, N m (8,): zero for a controller without an adaptation estimate
    thrust_saturated: bool
    tension_clipped: bool


class CheckedController:
    """A user's controller whose every call runs under ``watchdog`` and whose every result
    is checked (thrusts and tensions: finite numbers, one per rotor and per tendon) and
    completed (``delta``, the flags: zero and False where the controller gives none).
    Refusals are ParameterErrors naming ``option``; the user's code raising or not
    returning in time is UserCodeRaised or UserCodeTimedOut (acms_fmu.control.watchdog).
    A copy (:func:`copy.deepcopy`) copies the user's controller and shares the watchdog."""

    def __init__(self, controller, n_rotors: int, option: str, watchdog: Watchdog):
        self.controller, self.n_rotors, self.option, self.watchdog = controller, n_rotors, option, watchdog
        self.name = f"{option}: {type(controller).__qualname__}"
        self.unusable: UserCodeTimedOut | None = None  # a warm-up that did not return: every update says so
        #: the measurements update() passes on (``measures``)
        self.measures = measurements(controller)

    def __deepcopy__(self, memo) -> "CheckedController":
        twin = copy.copy(self)
        twin.controller = self.watchdog.call(
            f"{self.name}: copying it (copy.deepcopy)", copy.deepcopy, self.controller, memo
        )
        return twin

    def warm_up(self) -> None:
        """Load compiled code before the clock starts: the controller's own ``warm_up()``,
        or else one update of a copy of it (the controller itself is left as it was). A
        warm-up that does not return in time makes the first update fail with that reason
        (the run then ends at its start, with its outputs)."""
        warm_up = getattr(self.controller, "warm_up", None)
        z = np.zeros(8)
        try:
            if callable(warm_up):
                self.watchdog.call(f"{self.name}.warm_up()", warm_up)
            else:
                self.watchdog.call(
                    f"{self.name}.update() of a copy, as a warm-up",
                    lambda: copy.deepcopy(self.controller).update(z, z, z, z, z, 0.0),
                )
        except UserCodeTimedOut as exc:
            self.unusable = exc
        except UserCodeRaised:
            if callable(warm_up):
                raise
            # only a warm-up of a copy: the run's first step reports a failing update

    def update(self, xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt: float, **measured) -> Commands:
        """The controller's update; ``measured``: the measurements it names in ``measures``
        (others are not passed on)."""
        if self.unusable is not None:
            raise self.unusable
        given = {k: measured[k] for k in self.measures if k in measured}
        result = self.watchdog.call(
            f"{self.name}.update()", self.controller.update, xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt, **given
        )
        try:
            thrusts = np.asarray(result.thrusts, dtype=float).reshape(-1)
            tensions = np.asarray(result.tensions, dtype=float).reshape(-1)
            get = lambda k: getattr(result, k, OPTIONAL_RESULTS[k])
            delta = np.asarray(get("delta"), dtype=float).reshape(8)
        except (AttributeError, TypeError, ValueError) as exc:
            raise ParameterError(
                f"{self.option}: update() must return an object with thrusts and tensions "
                f"(arrays, N) and optionally delta (8 numbers): {exc}"
            ) from None
        if thrusts.shape != (self.n_rotors,) or tensions.shape != (3,):
            raise ParameterError(
                f"{self.option}: update() returned {thrusts.size} thrusts and {tensions.size} "
                f"tensions; this vehicle has {self.n_rotors} rotors and 3 tendons"
            )
        return Commands(thrusts, tensions, delta, bool(get("thrust_saturated")), bool(get("tension_clipped")))


def load_trajectory(spec: Any, options: dict, option: str = "trajectory.class") -> Trajectory:
    """A trajectory instance from "package.module:Class" and its keyword options."""
    cls = load_class(spec, option)
    try:
        traj = cls(**options)
    except TypeError as exc:
        raise ParameterError(f"{option}: {cls.__module__}.{cls.__qualname__}(**{options!r}) failed: {exc}") from None
    if not callable(traj):
        raise ParameterError(f"{option} = {spec!r}: {cls.__name__} instances are not callable as trajectory(t)")
    return traj
