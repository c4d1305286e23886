"""Scenario files: a flight (trajectory, initial state, duration) with plant, controller
and uncertainty settings, as TOML. The paper's two flights ship with the package
(``acms_fmu/scenarios/helix.toml``, ``infinity.toml``).

A scenario file looks like::

    name = "helix"
    duration = 30.0     # s
    step = 0.01         # s, control and communication step
    transient = 5.0     # s left out of the metrics
    plant = "my-params.toml"   # optional: physical parameters from a file (acms params)
    [trajectory]        # kind = hover | helix | infinity | waypoints, and its parameters;
                        # or class = "package.module:Class" and [trajectory.options]
    [initial]           # position (m), attitude (rad), q1, q2 (rad); at rest
    [plant]             # or: overrides of the physical parameters, by section
    [integrator]        # method = rk4 | dopri5 | ros2 | genalpha, max_step, rtol, atol, max_substeps,
                        # rho_inf, newton_tol (genalpha)
    [controller]        # bandwidth, lam, kp, kv, k_pi, delta_max, adaptation, tendon_rule,
                        # arm_stiffness_at_reference;
                        # or class = "package.module:Class" and [controller.options]
    [uncertainty]       # the controller's model relative to the plant:
                        # uav_mass_scale, uav_inertia_scale, arm_mass_scale
    [wind]              # mean (m/s, world); [wind.gust] amplitude, start, rise, hold;
                        # [wind.turbulence] intensity, height, airspeed, seed (Dryden)

Every key, its unit and default: :data:`KEYS` (``acms scenario --help``, docs/scenarios.md).
Any value can be changed from the command line with ``--set key=value`` (dotted keys,
TOML values): ``--set duration=10 --set uncertainty.uav_mass_scale=1.2
--set plant.arm.length=0.6 --set controller.adaptation=false``. Booleans are TOML's
``true`` and ``false`` exactly; numbers are never booleans.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..control.allocation import TENDON_RULES
from ..control.asmc import MODAL_PLANT_GAINS, AdaptiveSlidingModeController, ControllerGains
from ..control.interfaces import check_options, load_controller_class, load_trajectory, make_controller
from ..control.watchdog import DEFAULT_TIME_LIMIT_S, Watchdog
from ..model import toml_format
from ..model.toml_format import shown
from ..model.params import MAX_INITIAL_DISTANCE_M, ACMSParams, ParameterError
from ..model.integrators import check_method, default_method
from ..model.plant import IntegratorSettings
from ..model.wind import WindField, WindSettings
from ..control.trajectories import TRAJECTORIES, make_trajectory
from ..validation import is_finite_number, is_integer

SCENARIOS = ("helix", "infinity", "hover-gust", "helix-turbulence", "wall-push", "pick-and-place")
_TOP = {
    "name",
    "description",
    "duration",
    "step",
    "transient",
    "trajectory",
    "initial",
    "plant",
    "integrator",
    "controller",
    "uncertainty",
    "wind",
    "world",
    "events",
}
_TABLES = ("trajectory", "initial", "integrator", "controller", "uncertainty")
_UNCERTAINTY = {"uav_mass_scale", "uav_inertia_scale", "arm_mass_scale"}
_INITIAL = {"position", "attitude", "q1", "q2"}
#: the most control steps a run may take: 1e9 steps are 116 days at the paper's 0.01 s; more
#: overflowed the compiled loop's step counter (duration 1e300 s) or divided by zero (step 5e-324 s)
MAX_STEPS = 10**9
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


def _shown(v) -> str:
    """A default as the key table shows it: pi / k as such (pi/2), else TOML."""
    if isinstance(v, float) and v > 0:
        k = math.pi / v
        if math.isclose(k, round(k)) and 1 <= round(k) <= 8:
            return "pi" if round(k) == 1 else f"pi/{round(k)}"
    return shown(v)


def trajectory_keys() -> list[tuple[str, str, str, str]]:
    """The ``trajectory.*`` rows of :data:`KEYS`, from the trajectory registry."""
    rows = [("trajectory.kind", "", '"hover"', " | ".join(TRAJECTORIES))]
    for kind, cls in TRAJECTORIES.items():
        rows += [
            (f"trajectory.{f.name}", f.metadata["unit"], _shown(f.default), f"{kind}: {f.metadata['description']}")
            for f in dataclasses.fields(cls)
        ]
    return rows


_EIGHT = "8 numbers, one per coordinate x y z roll pitch yaw ux uy"
#: Every scenario key: (key, unit, default, meaning). docs/scenarios.md's table is this one.
KEYS: list[tuple[str, str, str, str]] = [
    ("name", "", '"scenario"', "names the run and its default output directory out/NAME; letters, digits, . _ -"),
    ("description", "", '""', "free text"),
    ("duration", "s", "10.0", "simulated time, > 0"),
    ("step", "s", "0.01", "control and communication step, > 0 and <= duration"),
    ("transient", "s", "0.0", "start of the run left out of the metrics, >= 0"),
    (
        "plant",
        "",
        "{} (the defaults of acms params)",
        "physical parameters: a parameter file (path relative to the scenario file) or a table "
        "[plant.SECTION] of overrides, e.g. plant.arm.length = 0.6 (m)",
    ),
    *trajectory_keys(),
    ("initial.position", "m", "[0, 0, 0]", "UAV position at t = 0 (at rest)"),
    ("initial.attitude", "rad", "[0, 0, 0]", "roll, pitch, yaw at t = 0"),
    ("initial.q1, initial.q2", "rad", "0, 0", "arm bending angle and direction at t = 0"),
    (
        "integrator.method",
        "",
        '"rk4"; "genalpha" for a modal plant',
        "rk4 | dopri5 | ros2 | genalpha; ros2 and genalpha only for a modal plant (plant.arm.modes > 1 or "
        'plant.arm.routing = "disks"), dopri5 only for a one-section plant',
    ),
    ("integrator.max_step", "s", "0.01", "longest internal step, > 0"),
    ("integrator.rtol, integrator.atol", "", "1e-8, 1e-10", "dopri5 tolerances, > 0"),
    (
        "integrator.rho_inf",
        "",
        "0.5",
        "genalpha: spectral radius at infinite frequency, in [0.05, 1] (1: no numerical dissipation)",
    ),
    (
        "integrator.newton_tol",
        "",
        "1e-6",
        "genalpha: Newton tolerance, relative to a sub-step's position increment, > 0",
    ),
    ("integrator.max_substeps", "", "100000", "internal steps one communication step may take (more: refused), >= 1"),
    (
        "controller.bandwidth",
        "rad/s",
        "[4, 4, 4, 12, 12, 12, 6, 6]; arm 3, 3 for a modal plant",
        f"closed-loop bandwidths, {_EIGHT}, > 0",
    ),
    ("controller.lam", "1/s", "[] (from bandwidth)", f"Lambda of eq. 37, {_EIGHT}, > 0, or []"),
    ("controller.kp", "N/m, N m/rad", "[] (from bandwidth)", f"{_EIGHT}, > 0, or []"),
    ("controller.kv", "N s/m, N m s/rad", "[] (from bandwidth)", f"{_EIGHT}, > 0, or []"),
    ("controller.k_pi", "", "[] (from bandwidth)", f"adaptation gain of eq. 40, {_EIGHT}, > 0, or []"),
    ("controller.delta_max", "N, N m", "[17, 17, 17, 2, 2, 2, 0.1, 0.1]", f"adaptation bounds, {_EIGHT}, > 0"),
    ("controller.adaptation", "", "true", "true | false (TOML booleans exactly)"),
    (
        "controller.arm_stiffness_at_reference",
        "",
        "false; true for a modal plant",
        "true: the arm's elastic term of eq. 39 at the reference and the arm's k_pi raised by its stiffness "
        "(docs/model.md); a modal plant's controller also gets the arm bandwidth 3 rad/s unless bandwidth is set",
    ),
    ("controller.tendon_rule", "", '"force-sector"', "force-sector | table2"),
    (
        "controller.class",
        "",
        '"" (the built-in ASMC)',
        'your controller, "package.module:Class" (acms_fmu.control.interfaces); the keys above then do not apply',
    ),
    ("controller.options", "", "{}", "keyword arguments of that class: Class(nominal, **options)"),
    (
        "controller.time_limit",
        "s",
        toml_format.toml_value(DEFAULT_TIME_LIMIT_S),
        "longest one call of that class's code may take (its constructor, update), in process and in its FMU "
        "(acms build-controller-fmu); a call that takes longer ends the run at the last good step, > 0",
    ),
    (
        "trajectory.class",
        "",
        '"" (trajectory.kind)',
        'your trajectory, "package.module:Class"; trajectory.kind and its keys then do not apply',
    ),
    ("trajectory.options", "", "{}", "keyword arguments of that class: Class(**options)"),
    ("uncertainty.uav_mass_scale", "", "1.0", "controller's UAV mass / the plant's, > 0"),
    ("uncertainty.uav_inertia_scale", "", "1.0", "controller's UAV inertia / the plant's, > 0"),
    ("uncertainty.arm_mass_scale", "", "1.0", "controller's arm mass / the plant's, > 0"),
    (
        "world.surfaces",
        "",
        "[] (none)",
        "[[world.surfaces]] tables the arm tip touches: kind = plane, box or "
        "cylinder, center (m, world), normal (plane), size (box edges along x y z, m), axis, radius, length "
        "(cylinder, m); the contact law is plant.contact.* (docs/model.md 5.8)",
    ),
    (
        "events",
        "",
        "[] (none)",
        "[[events]] at = t (s), grasp = m (kg): from the first step at or after t the "
        "arm tip carries a payload of m kg (0 releases it)",
    ),
    (
        "wind.mean",
        "m/s",
        "[0, 0, 0]",
        "constant wind velocity, world x y z (east, north, up), each within +-100; "
        "the air's forces need drag coefficients (plant.uav.frontal_area, plant.rotors.drag_coefficient, "
        "plant.arm.drag_coefficient)",
    ),
    ("wind.gust.amplitude", "m/s", "[0, 0, 0]", "1-cosine gust's peak (MIL-F-8785C), world x y z"),
    (
        "wind.gust.start, wind.gust.rise, wind.gust.hold",
        "s",
        "0, 1, 0",
        "when the gust starts, how long it rises (1 - cos) / 2 to its peak, and how long it holds before it falls as "
        "it rose; >= 0 (rise > 0)",
    ),
    (
        "wind.turbulence.intensity",
        "m/s",
        "0 (none)",
        "Dryden turbulence (MIL-HDBK-1797), rms of the horizontal "
        "components sigma_u = sigma_v (the vertical's from the height), 0..100",
    ),
    ("wind.turbulence.height", "m", "10", "height that sets the scale lengths and sigma_w, 3.05..304.8"),
    (
        "wind.turbulence.airspeed",
        "m/s",
        "0 (the mean wind's speed)",
        "speed that carries the turbulence past the "
        "vehicle (frozen turbulence); > 0 or a mean wind is needed with turbulence",
    ),
    ("wind.turbulence.seed", "", "0", "seed of the turbulence, an integer >= 0"),
]


def keys_text() -> str:
    """:data:`KEYS` as plain text (``acms scenario --help``)."""
    w = max(len(k) for k, *_ in KEYS)
    return "\n".join(f"  {k:<{w}}  {(u + '; ') if u else ''}default {d}: {m}" for k, u, d, m in KEYS)


@dataclass(frozen=True)
class Scenario:
    name: str
    duration: float
    step: float
    transient: float
    trajectory: dict
    initial_xi: np.ndarray
    plant: ACMSParams
    integrator: IntegratorSettings
    gains: ControllerGains
    tendon_rule: str
    uncertainty: dict = field(default_factory=dict)
    description: str = ""
    source: dict = field(default_factory=dict)  # the settings as loaded, for records
    initial: dict = field(default_factory=dict)  # position, attitude, q1, q2 as given
    controller_class: str = ""  # "package.module:Class" of a user's controller, "" for the ASMC
    controller_options: dict = field(default_factory=dict)  # its keyword arguments
    trajectory_class: str = ""  # "package.module:Class" of a user's trajectory, "" for trajectory.kind
    trajectory_options: dict = field(default_factory=dict)
    controller_time_limit: float = DEFAULT_TIME_LIMIT_S  # s, per call of a user's controller code
    wind: WindSettings = field(default_factory=WindSettings)
    #: run-time events, (step index k, payload mass kg) in time order: before the step from
    #: t_k the tip grasps that payload (0 releases it; ``ACMSModel.grasp``)
    events: tuple = ()

    def wind_field(self, dt: float) -> WindField:
        """The scenario's wind held over steps of dt (s) (``acms_fmu.model.wind``)."""
        return WindField(self.wind, dt)

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.step))

    def make_trajectory(self):
        if self.trajectory_class:
            return load_trajectory(self.trajectory_class, self.trajectory_options)
        t = dict(self.trajectory)
        return make_trajectory(t.pop("kind"), **t)

    def make_controller(self):
        """The built-in ASMC, or ``controller.class`` built from the nominal parameters and
        ``controller.options`` (its results checked, see interfaces.CheckedController)."""
        if not self.controller_class:
            return AdaptiveSlidingModeController(self.nominal_params(), self.gains, self.tendon_rule)
        cls = load_controller_class(self.controller_class, "controller.class")
        return make_controller(
            cls,
            self.nominal_params(),
            self.controller_options,
            "controller.class",
            Watchdog(self.controller_time_limit, "controller.time_limit"),
        )

    def force_task(self):
        """(normal, setpoint times s, forces N) of a contact-force controller's task
        (``control.force.force_task``), None for any other controller."""
        from ..control import force

        return force.force_task(self.controller_options) if self.controller_class == force.SPEC else None

    def nominal_params(self) -> ACMSParams:
        """The controller's model: the plant's parameters scaled by the uncertainty, with the
        paper's one-section arm whatever the plant's (``arm.modes`` 1, continuous tendons): a
        modal plant is of higher fidelity than the controller's model, as a real arm is."""
        u = {"uav_mass_scale": 1.0, "uav_inertia_scale": 1.0, "arm_mass_scale": 1.0, **self.uncertainty}
        p = self.plant
        return p.replace(
            **{
                "arm.modes": 1,
                "arm.routing": "continuous",
                "uav.mass": p.uav.mass * u["uav_mass_scale"],
                "uav.inertia": [i * u["uav_inertia_scale"] for i in p.uav.inertia],
                "arm.density": p.arm.density * u["arm_mass_scale"],
                "arm.disk_mass": p.arm.disk_mass * u["arm_mass_scale"],
            }
        )

    def resolved(self) -> dict:
        """Every setting as run, defaults included: loading this gives the same scenario."""
        if self.trajectory_class:
            trajectory = {"class": self.trajectory_class, "options": dict(self.trajectory_options)}
        else:
            traj = dict(self.make_trajectory().__dict__, kind=self.trajectory["kind"])
            trajectory = {"kind": traj.pop("kind"), **traj}
        if self.controller_class:
            controller = {"class": self.controller_class, "options": dict(self.controller_options)}
        else:
            controller = {**dataclasses.asdict(self.gains), "tendon_rule": self.tendon_rule}
        if self.controller_class or self.controller_time_limit != DEFAULT_TIME_LIMIT_S:
            controller["time_limit"] = self.controller_time_limit  # (the built-in runs no user code)
        return {
            "name": self.name,
            "description": self.description,
            "duration": self.duration,
            "step": self.step,
            "transient": self.transient,
            "trajectory": trajectory,
            "initial": dict(self.initial),
            "integrator": dataclasses.asdict(self.integrator),
            "controller": controller,
            "uncertainty": {"uav_mass_scale": 1.0, "uav_inertia_scale": 1.0, "arm_mass_scale": 1.0, **self.uncertainty},
            "plant": self.plant.to_dict(),
            **({} if self.wind == WindSettings() else {"wind": wind_table(self.wind)}),
            **({"events": [{"at": k * self.step, "grasp": m} for k, m in self.events]} if self.events else {}),
        }

    def to_toml(self) -> str:
        return toml_format.dumps(self.resolved())


def scenario_path(name_or_path: str) -> Path:
    """A packaged scenario by name, or a file."""
    if name_or_path in SCENARIOS:
        return Path(str(resources.files("acms_fmu.sim") / "scenarios" / f"{name_or_path}.toml"))
    path = Path(name_or_path)
    if not path.is_file():
        raise FileNotFoundError(f"no scenario {name_or_path!r}: give one of {', '.join(SCENARIOS)} or a TOML file")
    return path


def read_toml(path: Path, what: str = "") -> dict:
    """A TOML file; a syntax error, an unreadable or oversized file is a one-line error naming it."""
    return toml_format.load_file(path, what or "TOML")


def parse_assignment(text: str, option: str = "--set") -> tuple[str, Any]:
    """``key=value`` with a TOML value (strings may be bare: ``tendon_rule=table2``)."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ParameterError(f"{option} {text!r}: expected key=value")
    try:
        return key, tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        return key, value.strip()
    except RecursionError:  # tomllib recurses per nesting level
        raise ParameterError(f"{option} {key}: the value's arrays or tables are nested too deeply") from None


def apply_settings(data: dict, assignments: list[str]) -> dict:
    data = copy.deepcopy(data)
    for text in assignments:
        key, value = parse_assignment(text)
        parts = key.split(".")
        if parts[0] not in _TOP:
            raise ParameterError(f"--set {key}: unknown setting {parts[0]!r}; known: {', '.join(sorted(_TOP))}")
        node = data
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ParameterError(f"--set {key}: {p!r} is not a table")
        node[parts[-1]] = value
    return data


def _plant_file(value: str, base: Path | None) -> dict:
    path = Path(value).expanduser()
    if not path.is_absolute() and base is not None:
        path = base / path
    return read_toml(path, "parameter")


def load_scenario(
    name_or_path: str, assignments: list[str] | None = None, params: str | Path | None = None
) -> Scenario:
    """A scenario by name or file, then ``params`` (a parameter file replacing the plant
    settings, as ``plant = "FILE"`` does), then the ``--set`` assignments."""
    path = scenario_path(name_or_path)
    data = read_toml(path, "scenario")
    base = path.parent
    if isinstance(data.get("plant"), str):  # plant = "file.toml", relative to the scenario
        data["plant"] = _plant_file(data["plant"], base)
    if params is not None:
        data["plant"] = _plant_file(str(params), None)
    sets = list(assignments or [])
    for i, text in enumerate(sets):  # --set plant=FILE: the same, relative to the working directory
        key, value = parse_assignment(text)
        if key == "plant" and isinstance(value, str):
            data["plant"] = _plant_file(value, None)
            sets[i] = None
    return build_scenario(apply_settings(data, [s for s in sets if s is not None]))


def _number(name: str, v, positive: bool = True) -> float:
    if not (is_finite_number(v) and (v > 0 or (not positive and v >= 0))):
        raise ParameterError(f"{name} = {v!r} is invalid: must be a finite number {'> 0' if positive else '>= 0'}")
    return float(v)


def _real(name: str, v) -> float:
    """A finite number (not a boolean, not a string)."""
    if not is_finite_number(v):
        raise ParameterError(f"{name} = {shown(v)} is invalid: must be a finite number")
    return float(v)


def _reals(name: str, v, n: int | None, allow_empty: bool = False) -> tuple[float, ...]:
    count = f"{n} numbers" if n else "numbers"
    if not isinstance(v, (list, tuple)) or (n is not None and len(v) != n and not (allow_empty and len(v) == 0)):
        raise ParameterError(
            f"{name} = {shown(v)} is invalid: must be a list of {count}"
            + (" (or [] for the default)" if allow_empty else "")
        )
    return tuple(_real(f"{name}[{i + 1}]", x) for i, x in enumerate(v))


def _boolean(name: str, v) -> bool:
    if not isinstance(v, bool):
        raise ParameterError(f"{name} = {shown(v)} is invalid: must be true or false (TOML booleans, lower case)")
    return v


def _string(name: str, v) -> str:
    if not isinstance(v, str):
        raise ParameterError(f"{name} = {shown(v)} is invalid: must be a string")
    return v


def _table(data: dict, name: str) -> dict:
    v = data.get(name, {})
    if not isinstance(v, dict):
        raise ParameterError(f"{name} = {shown(v)} is invalid: must be a table ([{name}] with key = value lines)")
    return dict(v)


def build_scenario(data: dict) -> Scenario:
    unknown = set(data) - _TOP
    if unknown:
        raise ParameterError(
            f"unknown scenario setting(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(_TOP))}"
        )
    name = _string("name", data.get("name", "scenario"))
    if not _NAME.fullmatch(name):
        raise ParameterError(
            f"name = {name!r} is invalid: it names the output directory, so letters, digits, "
            "'.', '_' and '-' only, not starting with '.' or '-'"
        )
    description = _string("description", data.get("description", ""))
    duration = _number("duration", data.get("duration", 10.0))
    step = _number("step", data.get("step", 0.01))
    transient = _number("transient", data.get("transient", 0.0), positive=False)
    if step > duration:
        raise ParameterError(f"step = {step} is invalid: must not exceed duration = {duration}")
    if duration / step > MAX_STEPS:
        raise ParameterError(
            f"duration / step = {duration:g} / {step:g} s is {duration / step:.3g} steps, more than "
            f"{MAX_STEPS:.0e}: give a shorter duration or a longer step"
        )
    tables = {t: _table(data, t) for t in _TABLES}
    traj = tables["trajectory"] or {"kind": "hover"}
    traj_class, traj_options = _user_class(traj, "trajectory")
    if traj_class:
        load_trajectory(traj_class, traj_options)  # a missing module or class, or refused options: now
    traj.setdefault("kind", "hover")
    _string("trajectory.kind", traj["kind"])
    for k, v in traj.items():
        if k != "kind":
            # a list's length is the trajectory's to check (3 for a position, up to 12 waypoints)
            traj[k] = (
                list(_reals(f"trajectory.{k}", v, None))
                if isinstance(v, (list, tuple))
                else _real(f"trajectory.{k}", v)
            )
    make_trajectory(traj["kind"], **{k: v for k, v in traj.items() if k != "kind"})  # validates
    init = tables["initial"]
    bad = set(init) - _INITIAL
    if bad:
        raise ParameterError(
            f"unknown initial setting(s) {', '.join(sorted(bad))}; known: {', '.join(sorted(_INITIAL))}"
        )
    pos = _reals("initial.position", init.get("position", [0.0, 0.0, 0.0]), 3)
    if max(map(abs, pos)) > MAX_INITIAL_DISTANCE_M:
        raise ParameterError(
            f"initial.position = {shown(list(pos))} is invalid: each coordinate must be within "
            f"+-{MAX_INITIAL_DISTANCE_M:.0e} m (the world frame is a flat local tangent plane)"
        )
    att = _reals("initial.attitude", init.get("attitude", [0.0, 0.0, 0.0]), 3)
    q1, q2 = _real("initial.q1", init.get("q1", 0.0)), _real("initial.q2", init.get("q2", 0.0))
    plant_data = data.get("plant", {})
    if not isinstance(plant_data, dict):
        raise ParameterError(
            f"plant = {shown(plant_data)} is invalid: must be a parameter file name or a table "
            "[plant.SECTION] of parameters"
        )
    plant = ACMSParams.from_dict(with_world(plant_data, data.get("world", {})), prefix="plant.")
    # q1, q2 set mode 0 (the arm's mean curvature times its length: the tip angle of a planar
    # bend, as in the one-section model); a modal plant's higher modes start at zero
    xi0 = np.concatenate([pos, att, [q1 * math.cos(q2), q1 * math.sin(q2)], np.zeros(2 * plant.arm.modes - 2)])
    integ = tables["integrator"]
    known = sorted(f.name for f in dataclasses.fields(IntegratorSettings))
    bad = set(integ) - set(known)
    if bad:
        raise ParameterError(f"unknown integrator setting(s) {', '.join(sorted(bad))}; known: {', '.join(known)}")
    if "method" in integ:
        _string("integrator.method", integ["method"])
    for k in ("max_step", "rtol", "atol", "rho_inf", "newton_tol"):
        if k in integ:
            _real(f"integrator.{k}", integ[k])
    integrator = IntegratorSettings(**{"method": default_method(plant.arm.modal), **integ})
    check_method(integrator.method, plant.arm.modal)  # when the scenario loads, not when it runs
    ctrl = tables["controller"]
    ctrl_class, ctrl_options = _user_class(ctrl, "controller")
    time_limit = _number("controller.time_limit", ctrl.pop("time_limit", DEFAULT_TIME_LIMIT_S))
    if ctrl_class:
        cls = load_controller_class(ctrl_class, "controller.class")  # built at the run, from the nominal parameters
        check_options(cls, ctrl_options, "controller.options", None)
    rule = _string("controller.tendon_rule", ctrl.pop("tendon_rule", "force-sector"))
    if rule not in TENDON_RULES:
        raise ParameterError(f"controller.tendon_rule = {rule!r} is invalid: must be one of {TENDON_RULES}")
    known = set(ControllerGains.__dataclass_fields__)
    bad = set(ctrl) - known
    if bad:
        raise ParameterError(
            f"unknown controller setting(s) {', '.join(sorted(bad))}; known: "
            f"{', '.join(sorted(known | {'tendon_rule', 'time_limit'}))}"
        )
    for k, v in ctrl.items():
        ctrl[k] = (
            _boolean(f"controller.{k}", v)
            if k in ("adaptation", "arm_stiffness_at_reference")
            else _reals(f"controller.{k}", v, 8, allow_empty=k in ("lam", "kp", "kv", "k_pi"))
        )
    if plant.arm.modal:  # the modal plant's controller (asmc.MODAL_PLANT_GAINS), unless told otherwise
        ctrl = {**MODAL_PLANT_GAINS, **ctrl}
    gains = ControllerGains(**ctrl)
    unc = tables["uncertainty"]
    bad = set(unc) - _UNCERTAINTY
    if bad:
        raise ParameterError(
            f"unknown uncertainty setting(s) {', '.join(sorted(bad))}; known: {', '.join(sorted(_UNCERTAINTY))}"
        )
    for k, v in unc.items():
        unc[k] = _number(f"uncertainty.{k}", v)
    wind = build_wind(data.get("wind", {}))
    events = build_events(data.get("events", []), duration, step)
    if events and plant.arm.disk_count == 0 and not plant.arm.modal:
        raise ParameterError("events: a grasp needs a body at the tip (plant.arm.disk_count > 0)")
    return Scenario(
        name=name,
        duration=duration,
        step=step,
        transient=transient,
        trajectory=traj,
        initial_xi=xi0,
        plant=plant,
        integrator=integrator,
        gains=gains,
        tendon_rule=rule,
        uncertainty=unc,
        description=description,
        source=data,
        initial={"position": list(pos), "attitude": list(att), "q1": q1, "q2": q2},
        controller_class=ctrl_class,
        controller_options=ctrl_options,
        trajectory_class=traj_class,
        trajectory_options=traj_options,
        controller_time_limit=time_limit,
        wind=wind,
        events=events,
    )


def build_events(table, duration: float, step: float) -> tuple:
    """((step index, payload kg), ...) of a scenario's ``[[events]]`` (at = s, grasp = kg),
    refused by name; an event acts at the first step at or after its time."""
    if not isinstance(table, list) or not all(isinstance(e, dict) for e in table):
        raise ParameterError(f"events = {shown(table)} is invalid: must be [[events]] tables (at = s, grasp = kg)")
    out = []
    for i, event in enumerate(table, 1):
        name = f"events[{i}]"
        bad = set(event) - {"at", "grasp"}
        if bad or "at" not in event or "grasp" not in event:
            raise ParameterError(f"{name} = {shown(event)} is invalid: must have exactly at (s) and grasp (kg)")
        at = _number(f"{name}.at", event["at"], positive=False)
        if at > duration:
            raise ParameterError(f"{name}.at = {at} is invalid: must be within the duration ({duration} s)")
        mass = _number(f"{name}.grasp", event["grasp"], positive=False)
        out.append((int(math.ceil(at / step - 1e-9)), mass))
    return tuple(sorted(out, key=lambda e: e[0]))


def with_world(plant_data: dict, world) -> dict:
    """The plant's parameters with the scenario's [world] in them: ``[[world.surfaces]]``
    becomes ``plant.contact.surfaces`` (``params.Surface``; refused by name there)."""
    if not isinstance(world, dict):
        raise ParameterError(f"world = {shown(world)} is invalid: must be a table [world]")
    bad = set(world) - {"surfaces"}
    if bad:
        raise ParameterError(
            f"unknown world setting(s) {', '.join('world.' + b for b in sorted(bad))}; known: world.surfaces"
        )
    if "surfaces" not in world:
        return plant_data
    contact = plant_data.get("contact", {})
    if not isinstance(contact, dict) or "surfaces" in contact:
        raise ParameterError("world.surfaces and plant.contact.surfaces are the same list: give one of them")
    return {**plant_data, "contact": {**contact, "surfaces": world["surfaces"]}}


#: the [wind] table's keys: (key, WindSettings field) by sub-table
_WIND = {
    "": {"mean": "mean"},
    "gust": {"amplitude": "gust_amplitude", "start": "gust_start", "rise": "gust_rise", "hold": "gust_hold"},
    "turbulence": {
        "intensity": "turbulence_intensity",
        "height": "turbulence_height",
        "airspeed": "turbulence_airspeed",
        "seed": "seed",
    },
}


def build_wind(table) -> WindSettings:
    """WindSettings of a scenario's [wind] table (keys refused by name)."""
    if not isinstance(table, dict):
        raise ParameterError(f"wind = {shown(table)} is invalid: must be a table [wind]")
    kwargs = {}
    for sub, keys in _WIND.items():
        values = table if not sub else table.get(sub, {})
        prefix = f"wind.{sub}." if sub else "wind."
        if not isinstance(values, dict):
            raise ParameterError(
                f"{prefix.rstrip('.')} = {shown(values)} is invalid: must be a table [{prefix.rstrip('.')}]"
            )
        known = set(keys) | ({"gust", "turbulence"} if not sub else set())
        bad = set(values) - known
        if bad:
            raise ParameterError(
                f"unknown wind setting(s) {', '.join(prefix + b for b in sorted(bad))}; known: "
                f"{', '.join(prefix + k for k in sorted(known))}"
            )
        for key, name in keys.items():
            if key not in values:
                continue
            v = values[key]
            if name in ("mean", "gust_amplitude"):
                kwargs[name] = _reals(prefix + key, v, 3)
            elif name == "seed":
                if not (is_integer(v) and 0 <= v < 2**63):
                    raise ParameterError(f"{prefix}{key} = {shown(v)} is invalid: must be an integer >= 0")
                kwargs[name] = v
            else:
                kwargs[name] = _real(prefix + key, v)
    return WindSettings(**kwargs)


def wind_table(w: WindSettings) -> dict:
    """The [wind] table of WindSettings (what :func:`build_wind` reads back)."""
    table: dict = {}
    for sub, keys in _WIND.items():
        values = {
            key: (list(getattr(w, name)) if isinstance(getattr(w, name), tuple) else getattr(w, name))
            for key, name in keys.items()
        }
        if sub:
            table[sub] = values
        else:
            table.update(values)
    return table


def _user_class(table: dict, name: str) -> tuple[str, dict]:
    """Take ``class`` and ``options`` out of a [controller] or [trajectory] table."""
    spec = _string(f"{name}.class", table.pop("class", ""))
    options = table.pop("options", {})
    if not isinstance(options, dict):
        raise ParameterError(
            f"{name}.options = {shown(options)} is invalid: must be a table ([{name}.options] with key = value lines)"
        )
    if options and not spec:
        raise ParameterError(f"{name}.options is given without {name}.class: options are for your own class")
    for key, value in options.items():
        _plain_option(f"{name}.options.{key}", value)
    return spec, dict(options)


def _plain_option(name: str, v) -> None:
    """An option is a boolean, number or string, or a list or table of them: what metrics.json,
    the record and a controller FMU's parameters can carry (a TOML date failed half-way
    through writing a run's outputs)."""
    if isinstance(v, (list, tuple)):
        for i, x in enumerate(v):
            _plain_option(f"{name}[{i + 1}]", x)
    elif isinstance(v, dict):
        for k, x in v.items():
            _plain_option(f"{name}.{k}", x)
    elif not isinstance(v, (bool, int, float, str)):
        raise ParameterError(
            f"{name} = {shown(v)} is invalid: an option must be a boolean, a number or a string "
            "(or a list or table of them)"
        )
