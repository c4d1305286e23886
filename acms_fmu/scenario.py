"""Scenario files: a flight (trajectory, initial state, duration) with plant, controller
and uncertainty settings, as TOML. The paper's two flights ship with the package
(``acms_fmu/scenarios/helix.toml``, ``infinity.toml``).

A scenario file looks like::

    name = "helix"
    duration = 30.0     # s
    step = 0.01         # s, control and communication step
    transient = 5.0     # s left out of the metrics
    [trajectory]        # kind = hover | helix | infinity, and its parameters
    [initial]           # position (m), attitude (rad), q1, q2 (rad); at rest
    [plant]             # overrides of the physical parameters, by section
    [integrator]        # method = rk4 | dopri5, max_step, rtol, atol
    [controller]        # bandwidth, lam, kp, kv, k_pi, delta_max, adaptation, tendon_rule
    [uncertainty]       # the controller's model relative to the plant:
                        # uav_mass_scale, uav_inertia_scale, arm_mass_scale

Any value can be changed from the command line with ``--set key=value`` (dotted keys,
TOML values): ``--set duration=10 --set uncertainty.uav_mass_scale=1.2
--set plant.arm.length=0.6 --set controller.adaptation=false``.
"""
from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .allocation import TENDON_RULES
from .control import ControllerGains
from .params import ACMSParams, ParameterError
from .plant import IntegratorSettings
from .trajectories import make_trajectory

SCENARIOS = ("helix", "infinity")
_TOP = {"name", "description", "duration", "step", "transient", "trajectory", "initial", "plant", "integrator",
        "controller", "uncertainty"}
_UNCERTAINTY = {"uav_mass_scale", "uav_inertia_scale", "arm_mass_scale"}
_INITIAL = {"position", "attitude", "q1", "q2"}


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

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.step))

    def make_trajectory(self):
        t = dict(self.trajectory)
        return make_trajectory(t.pop("kind"), **t)

    def nominal_params(self) -> ACMSParams:
        """The controller's model: the plant's parameters scaled by the uncertainty."""
        u = {"uav_mass_scale": 1.0, "uav_inertia_scale": 1.0, "arm_mass_scale": 1.0, **self.uncertainty}
        p = self.plant
        return p.replace(**{
            "uav.mass": p.uav.mass * u["uav_mass_scale"],
            "uav.inertia": [i * u["uav_inertia_scale"] for i in p.uav.inertia],
            "arm.density": p.arm.density * u["arm_mass_scale"],
            "arm.disk_mass": p.arm.disk_mass * u["arm_mass_scale"],
        })


def scenario_path(name_or_path: str) -> Path:
    """A packaged scenario by name, or a file."""
    if name_or_path in SCENARIOS:
        return Path(str(resources.files("acms_fmu") / "scenarios" / f"{name_or_path}.toml"))
    path = Path(name_or_path)
    if not path.is_file():
        raise FileNotFoundError(f"no scenario {name_or_path!r}: give one of {', '.join(SCENARIOS)} or a TOML file")
    return path


def parse_assignment(text: str) -> tuple[str, Any]:
    """``key=value`` with a TOML value (strings may be bare)."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ParameterError(f"--set {text!r}: expected key=value")
    try:
        return key, tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        return key, value.strip()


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


def load_scenario(name_or_path: str, assignments: list[str] | None = None) -> Scenario:
    path = scenario_path(name_or_path)
    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    return build_scenario(apply_settings(data, assignments or []))


def _number(name: str, v, positive: bool = True) -> float:
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and (v > 0 or not positive)
    if not ok or (not positive and v < 0):
        raise ParameterError(f"{name} = {v!r} is invalid: must be a finite number {'> 0' if positive else '>= 0'}")
    return float(v)


def build_scenario(data: dict) -> Scenario:
    unknown = set(data) - _TOP
    if unknown:
        raise ParameterError(f"unknown scenario setting(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(_TOP))}")
    duration = _number("duration", data.get("duration", 10.0))
    step = _number("step", data.get("step", 0.01))
    transient = _number("transient", data.get("transient", 0.0), positive=False)
    if step > duration:
        raise ParameterError(f"step = {step} is invalid: must not exceed duration = {duration}")
    traj = dict(data.get("trajectory", {"kind": "hover"}))
    traj.setdefault("kind", "hover")
    make_trajectory(traj["kind"], **{k: v for k, v in traj.items() if k != "kind"})  # validates
    init = data.get("initial", {})
    bad = set(init) - _INITIAL
    if bad:
        raise ParameterError(f"unknown initial setting(s) {', '.join(sorted(bad))}; known: {', '.join(sorted(_INITIAL))}")
    pos = np.asarray(init.get("position", [0.0, 0.0, 0.0]), float)
    att = np.asarray(init.get("attitude", [0.0, 0.0, 0.0]), float)
    q1, q2 = float(init.get("q1", 0.0)), float(init.get("q2", 0.0))
    if pos.shape != (3,) or att.shape != (3,) or not np.all(np.isfinite(np.r_[pos, att, q1, q2])):
        raise ParameterError("initial.position and initial.attitude must be 3 finite numbers each")
    xi0 = np.concatenate([pos, att, [q1 * math.cos(q2), q1 * math.sin(q2)]])
    plant = ACMSParams.from_dict(data.get("plant", {}))
    integ = dict(data.get("integrator", {}))
    bad = set(integ) - {"method", "max_step", "rtol", "atol"}
    if bad:
        raise ParameterError(f"unknown integrator setting(s) {', '.join(sorted(bad))}")
    integrator = IntegratorSettings(**integ)
    ctrl = dict(data.get("controller", {}))
    rule = ctrl.pop("tendon_rule", "force-sector")
    if rule not in TENDON_RULES:
        raise ParameterError(f"controller.tendon_rule = {rule!r} is invalid: must be one of {TENDON_RULES}")
    known = set(ControllerGains.__dataclass_fields__)
    bad = set(ctrl) - known
    if bad:
        raise ParameterError(f"unknown controller setting(s) {', '.join(sorted(bad))}; known: "
                             f"{', '.join(sorted(known | {'tendon_rule'}))}")
    gains = ControllerGains(**{k: tuple(v) if isinstance(v, list) else v for k, v in ctrl.items()})
    unc = dict(data.get("uncertainty", {}))
    bad = set(unc) - _UNCERTAINTY
    if bad:
        raise ParameterError(f"unknown uncertainty setting(s) {', '.join(sorted(bad))}; known: {', '.join(sorted(_UNCERTAINTY))}")
    for k, v in unc.items():
        _number(f"uncertainty.{k}", v)
    return Scenario(name=str(data.get("name", "scenario")), duration=duration, step=step, transient=transient,
                    trajectory=traj, initial_xi=xi0, plant=plant, integrator=integrator, gains=gains,
                    tendon_rule=rule, uncertainty=unc, description=str(data.get("description", "")),
                    source=data)
