"""The variables of the three ACMS FMUs, in one table.

Every variable of ACMSPlant, ACMSController and ACMSReference is declared here once:
name, causality, variability, type, unit, description, start value, and for an Integer
enumeration its codes (code i means ``codes[i]``). The slaves register their variables
from it (``acms_fmu.fmu.base.VectorSlave.register``), the master and the SSP writer
take names, codes and units from it, and ``docs/fmu-variables.md`` is generated from it
(``packaging.build.variables_markdown``): that document is the variable interface of each FMU.

Physical parameters come from the fields of :class:`~acms_fmu.model.params.ACMSParams`
(unit and description in their metadata), trajectory parameters from the trajectory
registry (:mod:`acms_fmu.control.trajectories`). Array variables are FMI structured
names ``name[1]`` .. ``name[n]``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from ..control.allocation import TENDON_RULES
from ..control.asmc import DEFAULT_BANDWIDTH, DEFAULT_DELTA_MAX
from ..control.trajectories import TRAJECTORIES
from ..model.integrators import INTEGRATORS
from ..model.params import MAX_MODES, ROUTINGS, SURFACE_KINDS, ACMSParams, ParameterError, Surface
from ..model.plant import IntegratorSettings
from ..names import COORDINATE_NAMES as XI_NAMES, COORDINATE_UNITS as XI_UNITS, higher_mode_names

XI_DOT_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s", "rad/s", "rad/s")
XI_DDOT_UNITS = ("m/s2", "m/s2", "m/s2", "rad/s2", "rad/s2", "rad/s2", "rad/s2", "rad/s2")
U_UNITS = ("N", "N", "N", "N.m", "N.m", "N.m", "N.m", "N.m")

MODELS = ("ACMSPlant", "ACMSController", "ACMSReference")

#: The physical parameters that are strings, as Integer enumerations: code i means codes[i].
PARAMETER_CODES = {"arm.routing": ROUTINGS}
#: The arm's discretization: parameters of the plant, not of a controller's nominal model
#: (the paper's one constant-curvature section whatever the plant has).
ARM_SHAPE_PARAMETERS = ("arm.modes", "arm.routing")
#: The integrator.method of the plant FMU: the plant's integrators and "auto" (its start):
#: rk4 for the one-section arm, genalpha for the modal arm.
PLANT_METHODS = (*INTEGRATORS, "auto")
#: Coordinates of the higher curvature modes the plant FMU outputs (arm.modes_u): two per
#: mode beyond mode 0, for the most modes; zeros beyond arm.modes.
HIGHER_MODE_NAMES = higher_mode_names(MAX_MODES)
#: Backbone points the plant FMU outputs (arm.backbone), as fractions of the arm length.
BACKBONE_FRACTIONS = (0.25, 0.5, 0.75)

#: The plant FMU's output of each quantity of the kernels' output block (kernels.outputs.OUTPUT_BLOCK,
#: physical names) that is not named alike: the kernels know no FMU variable names.
OUTPUT_BLOCK_VARIABLES = {
    "q1": "arm.q1",
    "q2": "arm.q2",
    "tip_position": "arm.tip_position",
    "tip_velocity": "arm.tip_velocity",
    "specific_force": "imu.specific_force",
}


@dataclass(frozen=True)
class Variable:
    """One FMU variable, or an array of them (``size`` > 0: elements ``name[1..size]``)."""

    name: str
    causality: str  # "parameter" | "input" | "output"
    type: str = "Real"  # "Real" | "Integer" | "Boolean"
    start: Any = 0.0  # one value, or one per element
    unit: str | tuple[str, ...] = ""  # one for every element, or one per element ("" none)
    description: str | tuple[str, ...] = ""  # ditto
    size: int = 0  # 0: a scalar
    codes: tuple[str, ...] = ()  # an Integer enumeration: code i means codes[i]

    @property
    def variability(self) -> str | None:
        """FMI variability: parameters are fixed, inputs continuous, outputs as pythonfmu
        declares them (continuous for Real)."""
        return {"parameter": "fixed", "input": "continuous"}.get(self.causality)

    @property
    def names(self) -> list[str]:
        """The FMI names of the scalar variables (one for a scalar)."""
        return [self.name] if not self.size else [f"{self.name}[{i}]" for i in range(1, self.size + 1)]

    def _each(self, value) -> list:
        return list(value) if isinstance(value, (tuple, list)) else [value] * max(self.size, 1)

    @property
    def starts(self) -> list:
        return self._each(self.start)

    @property
    def units(self) -> list[str]:
        return self._each(self.unit)

    @property
    def descriptions(self) -> list[str]:
        if isinstance(self.description, tuple):
            return list(self.description)
        return [self.description] if not self.size else [f"{self.description} ({i})" for i in range(1, self.size + 1)]

    def code(self, label: str) -> int:
        """The code of an enumeration label."""
        if label not in self.codes:
            raise ParameterError(f"{self.name}: {label!r} is not one of {', '.join(self.codes)}")
        return self.codes.index(label)

    def label(self, code: int) -> str:
        """The label of an enumeration code; ParameterError naming the variable otherwise."""
        if not 0 <= code < len(self.codes):
            known = ", ".join(f"{i} ({c})" for i, c in enumerate(self.codes))
            raise ParameterError(f"{self.name} = {code} is invalid: must be {known}")
        return self.codes[code]


def _parameter(name, start, unit="", description="") -> Variable:
    """A fixed parameter; its type follows the start value: a bool is Boolean, an int
    Integer, a float or a list of numbers Real (a list: an array)."""
    if isinstance(start, (list, tuple)):
        return Variable(name, "parameter", "Real", tuple(float(x) for x in start), unit, description, len(start))
    if isinstance(start, bool):
        return Variable(name, "parameter", "Boolean", start, "", description)
    if isinstance(start, int):
        return Variable(name, "parameter", "Integer", start, "", description)
    return Variable(name, "parameter", "Real", float(start), unit, description)


def _coordinates(name, causality, units, what) -> Variable:
    """Eight variables, one per generalized coordinate: ``{what} x`` .. ``{what} uy``."""
    return Variable(name, causality, "Real", 0.0, units, tuple(f"{what} {n}" for n in XI_NAMES), 8)


def physical_parameters(params: ACMSParams, prefix: str = "", arm_shape: bool = True) -> list[Variable]:
    """One parameter per field of ``params`` (the structural ones left out: they are
    fixed when the FMU is built), named ``<prefix><section>.<field>``, with the unit and
    description of the field's metadata and the value of ``params`` as start; a string
    field is an Integer enumeration (``PARAMETER_CODES``). ``arm_shape=False`` leaves out
    ``ARM_SHAPE_PARAMETERS``: a controller's nominal model is the paper's one section."""
    out = []
    for section, values in params.to_dict().items():
        for f in dataclasses.fields(getattr(params, section)):
            key = f"{section}.{f.name}"
            if f.metadata["structural"] or (not arm_shape and key in ARM_SHAPE_PARAMETERS):
                continue
            name, description = prefix + key, f.metadata["description"]
            codes = PARAMETER_CODES.get(key)
            if codes is None:
                out.append(_parameter(name, values[f.name], f.metadata["unit"], description))
            else:
                known = ", ".join(f"{i} = {c}" for i, c in enumerate(codes))
                out.append(
                    Variable(
                        name,
                        "parameter",
                        "Integer",
                        codes.index(values[f.name]),
                        "",
                        f"{description}: {known}",
                        0,
                        codes,
                    )
                )
    return out


def trajectory_parameters() -> list[Variable]:
    """The reference FMU's ``kind`` (codes from the registry) and ``<kind>.<field>`` of
    every registered trajectory, with the field's default, unit and description."""
    ordered = sorted(TRAJECTORIES.values(), key=lambda c: c.code)
    if [c.code for c in ordered] != list(range(len(ordered))):
        raise ValueError(f"trajectory codes must be 0 .. n-1: {[c.code for c in ordered]}")
    labels = tuple(c.kind for c in ordered)
    kind = Variable(
        "kind",
        "parameter",
        "Integer",
        TRAJECTORIES["helix"].code,
        "",
        "trajectory: " + ", ".join(f"{i} = {k}" for i, k in enumerate(labels)),
        0,
        labels,
    )
    out = [kind]
    for cls in ordered:
        for f in dataclasses.fields(cls):
            out.append(_parameter(f"{cls.kind}.{f.name}", f.default, f.metadata["unit"], f.metadata["description"]))
    return out


#: The contact surfaces a plant FMU can hold (``contact.surfaces``, structural in the
#: parameters): slots ``contact.surface<i>.*``, i = 1..MAX_SURFACES, a slot of kind 0 unused.
MAX_SURFACES = 4
#: the slots' kind codes: 0 = none, then ``params.SURFACE_KINDS``
SURFACE_SLOT_KINDS = ("none", *SURFACE_KINDS)
#: a surface's fields as slot parameters (``params.Surface``'s, after its kind)
SURFACE_FIELDS = tuple(f.name for f in dataclasses.fields(Surface) if f.name != "kind")


def surface_variables(params: ACMSParams) -> list[Variable]:
    """The plant FMU's contact surfaces as parameters: per slot i its kind (an enumeration)
    and the fields of :class:`~acms_fmu.model.params.Surface` (unit and description from
    their metadata), the starts those of ``params.contact.surfaces`` (unused slots: kind 0
    and the defaults)."""
    surfaces = params.contact.surfaces
    if len(surfaces) > MAX_SURFACES:
        raise ParameterError(f"contact.surfaces: {len(surfaces)} surfaces, the plant FMU holds at most {MAX_SURFACES}")
    out = []
    fields = {f.name: f for f in dataclasses.fields(Surface)}
    known = ", ".join(f"{i} = {k}" for i, k in enumerate(SURFACE_SLOT_KINDS))
    for i in range(1, MAX_SURFACES + 1):
        used = surfaces[i - 1] if i <= len(surfaces) else None
        kind = SURFACE_SLOT_KINDS.index(used.kind) if used is not None else 0
        out.append(
            Variable(
                f"contact.surface{i}.kind",
                "parameter",
                "Integer",
                kind,
                "",
                f"contact surface {i}: {known}",
                0,
                SURFACE_SLOT_KINDS,
            )
        )
        for name in SURFACE_FIELDS:
            f = fields[name]
            value = getattr(used, name) if used is not None else f.default
            out.append(
                _parameter(
                    f"contact.surface{i}.{name}",
                    list(value) if isinstance(value, tuple) else value,
                    f.metadata["unit"],
                    f"contact surface {i}: {f.metadata['description']}",
                )
            )
    return out


def surfaces_of(values: dict) -> list[dict]:
    """The surfaces (``contact.surfaces`` tables) of surface slot values {FMI name: value}
    (:func:`surface_variables`' names, arrays element by element; kind by code)."""
    out = []
    for i in range(1, MAX_SURFACES + 1):
        code = int(values[f"contact.surface{i}.kind"])
        if not 0 <= code < len(SURFACE_SLOT_KINDS):
            raise ParameterError(
                f"contact.surface{i}.kind = {code} is invalid: must be "
                + ", ".join(f"{j} ({k})" for j, k in enumerate(SURFACE_SLOT_KINDS))
            )
        if code == 0:
            continue
        table = {"kind": SURFACE_SLOT_KINDS[code]}
        for name in SURFACE_FIELDS:
            key = f"contact.surface{i}.{name}"
            table[name] = (
                [float(values[f"{key}[{j}]"]) for j in (1, 2, 3)] if f"{key}[1]" in values else float(values[key])
            )
        out.append(table)
    return out


#: the plant FMU's contact outputs (``kernels.contact.CONTACT_*``, in that order)
CONTACT_OUTPUTS = ("contact.force", "contact.penetration", "contact.slip")


def contact_variables() -> list[Variable]:
    """The plant FMU's contact outputs and, as a controller FMU's input of the same name, the
    measured contact force (``control.interfaces.MEASUREMENTS``)."""
    return [
        Variable("contact.force", "output", "Real", 0.0, "N", "force of the surfaces on the arm tip, world", 3),
        Variable("contact.penetration", "output", "Real", 0.0, "m", "the tip's deepest penetration of a surface"),
        Variable("contact.slip", "output", "Real", 0.0, "m/s", "the tip's tangential speed on that surface"),
    ]


def measurement_variables() -> dict[str, Variable]:
    """{update() keyword: the controller FMU's input} of the measurements a controller may
    take (``control.interfaces.MEASUREMENTS``), each named as the plant's output."""
    return {
        "contact_force": Variable(
            "contact.force", "input", "Real", 0.0, "N", "measured force of the surfaces on the arm tip, world", 3
        )
    }


def plant_variables(params: ACMSParams | None = None) -> list[Variable]:
    """ACMSPlant: physical parameters, initial state, integrator; inputs; outputs."""
    p = params or ACMSParams()
    n = p.rotors.count
    s = IntegratorSettings()
    hover = p.total_mass * p.environment.gravity / (n * math.cos(math.radians(p.rotors.cant_deg)))
    out = physical_parameters(p) + surface_variables(p)
    out += [
        Variable("initial.xi", "parameter", "Real", 0.0, XI_UNITS, tuple(f"initial {c}" for c in XI_NAMES), 8),
        Variable(
            "initial.xi_dot", "parameter", "Real", 0.0, XI_DOT_UNITS, tuple(f"initial rate of {c}" for c in XI_NAMES), 8
        ),
        Variable(
            "integrator.method",
            "parameter",
            "Integer",
            PLANT_METHODS.index("auto"),
            "",
            ", ".join(f"{i} = {m}" for i, m in enumerate(PLANT_METHODS))
            + " (rk4: fixed step, on the modes' stable sub-steps for the modal arm; dopri5: Dormand-Prince "
            "5(4), one section only; ros2: linearly implicit, the modal arm only; genalpha: "
            "generalized-alpha (rho_inf 0.5), the modal arm only; auto: rk4 for one section, genalpha for "
            "the modal arm)",
            0,
            PLANT_METHODS,
        ),
        _parameter("integrator.max_step", s.max_step, "s", "longest internal step (RK4 sub-step)"),
        _parameter("integrator.rtol", s.rtol, "1", "dopri5 relative tolerance"),
        _parameter("integrator.atol", s.atol, "1", "dopri5 absolute tolerance"),
        # inputs, held over a communication step
        Variable("thrust", "input", "Real", hover, "N", "rotor thrust (start: level hover)", n),
        Variable("tension", "input", "Real", 0.0, "N", "tendon tension", 3),
        Variable("force", "input", "Real", 0.0, "N", "external force on the UAV, world", 3),
        Variable("torque", "input", "Real", 0.0, "N.m", "external torque on the UAV, world", 3),
        Variable("tip_force", "input", "Real", 0.0, "N", "external force at the arm tip, world", 3),
        Variable("wind", "input", "Real", 0.0, "m/s", "wind velocity, world ENU (uniform over the vehicle)", 3),
        Variable(
            "payload",
            "input",
            "Real",
            0.0,
            "kg",
            "mass carried at the arm tip from this step on (a grasp; 0 releases it: ACMSModel.grasp)",
        ),
        # outputs
        Variable("position", "output", "Real", 0.0, "m", "UAV position, world ENU", 3),
        Variable("euler", "output", "Real", 0.0, "rad", "roll, pitch, yaw (R = Rz Ry Rx)", 3),
        Variable("quaternion", "output", "Real", 0.0, "1", "attitude quaternion w, x, y, z (body FLU to world ENU)", 4),
        Variable("velocity", "output", "Real", 0.0, "m/s", "UAV velocity, world", 3),
        Variable("body_rate", "output", "Real", 0.0, "rad/s", "UAV angular rate, body FLU (gyroscope)", 3),
        _coordinates("xi", "output", XI_UNITS, "generalized coordinate"),
        Variable(
            "xi_dot", "output", "Real", 0.0, XI_DOT_UNITS, tuple(f"generalized velocity {c}_dot" for c in XI_NAMES), 8
        ),
        Variable("arm.q1", "output", "Real", 0.0, "rad", "arm bending angle theta (modal arm: of mode 0)"),
        Variable(
            "arm.q2",
            "output",
            "Real",
            0.0,
            "rad",
            "arm bending direction phi from X_q (0 when straight; modal arm: of mode 0)",
        ),
        Variable("arm.tip_position", "output", "Real", 0.0, "m", "arm tip position, world", 3),
        Variable("arm.tip_velocity", "output", "Real", 0.0, "m/s", "arm tip velocity, world", 3),
        Variable(
            "imu.specific_force", "output", "Real", 0.0, "m/s2", "specific force at the UAV centre of mass, body FLU", 3
        ),
        Variable("energy", "output", "Real", 0.0, "J", "total energy (kinetic + gravity + bending)"),
        Variable("kinetic_energy", "output", "Real", 0.0, "J", "kinetic energy"),
        Variable("potential_energy", "output", "Real", 0.0, "J", "potential energy"),
        # the arm's shape beyond the block above (the modal arm's higher modes; any arm's backbone)
        Variable(
            "arm.modes_u",
            "output",
            "Real",
            0.0,
            "rad",
            tuple(f"higher curvature mode coordinate {c} (0 beyond arm.modes)" for c in HIGHER_MODE_NAMES),
            len(HIGHER_MODE_NAMES),
        ),
        Variable(
            "arm.modes_u_dot",
            "output",
            "Real",
            0.0,
            "rad/s",
            tuple(f"rate of {c}_dot (0 beyond arm.modes)" for c in HIGHER_MODE_NAMES),
            len(HIGHER_MODE_NAMES),
        ),
        Variable(
            "arm.tip_quaternion",
            "output",
            "Real",
            0.0,
            "1",
            tuple(f"arm tip orientation quaternion {c} (tip section frame n, b, t to world ENU)" for c in "wxyz"),
            4,
        ),
        Variable(
            "arm.backbone",
            "output",
            "Real",
            0.0,
            "m",
            tuple(f"backbone {c} at s = {f:g} l, world" for f in BACKBONE_FRACTIONS for c in "xyz"),
            3 * len(BACKBONE_FRACTIONS),
        ),
    ] + contact_variables()
    return out


def controller_variables(params: ACMSParams | None = None) -> list[Variable]:
    """ACMSController: nominal model, gains, tendon rule; measured and reference inputs;
    commands and adaptation outputs."""
    p = params or ACMSParams()
    axes = tuple(f"{c} axis" for c in XI_NAMES)
    return physical_parameters(p, "nominal.", arm_shape=False) + [
        Variable(
            "gains.bandwidth",
            "parameter",
            "Real",
            DEFAULT_BANDWIDTH,
            "rad/s",
            tuple(f"closed-loop bandwidth, {a}" for a in axes),
            8,
        ),
        Variable(
            "gains.delta_max",
            "parameter",
            "Real",
            DEFAULT_DELTA_MAX,
            U_UNITS,
            tuple(f"adaptation bound, {a}" for a in axes),
            8,
        ),
        Variable("gains.adaptation", "parameter", "Boolean", True, "", "adaptation law eq. 40 on"),
        Variable(
            "gains.arm_stiffness_at_reference",
            "parameter",
            "Boolean",
            False,
            "",
            "the arm's elastic term of eq. 39 at the reference, its k_pi raised by the stiffness (for a "
            "modal plant: docs/model.md)",
        ),
        Variable(
            "tendon_rule",
            "parameter",
            "Integer",
            0,
            "",
            ", ".join(f"{i} = {r}" for i, r in enumerate(TENDON_RULES)) + " (force-sector rule; the paper's Table 2)",
            0,
            TENDON_RULES,
        ),
        # inputs, back to back: [xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot]
        _coordinates("xi", "input", XI_UNITS, "measured"),
        _coordinates("xi_dot", "input", XI_DOT_UNITS, "measured rate of"),
        _coordinates("xi_d", "input", XI_UNITS, "reference"),
        _coordinates("xi_d_dot", "input", XI_DOT_UNITS, "reference rate of"),
        _coordinates("xi_d_ddot", "input", XI_DDOT_UNITS, "reference acceleration of"),
        # outputs: a direct feedthrough of the inputs
        Variable("thrust", "output", "Real", 0.0, "N", "rotor thrust command", p.rotors.count),
        Variable("tension", "output", "Real", 0.0, "N", "tendon tension command", 3),
        Variable("u", "output", "Real", 0.0, U_UNITS, tuple(f"generalized force asked, {a}" for a in axes), 8),
        Variable("delta", "output", "Real", 0.0, U_UNITS, tuple(f"adaptation estimate, {a}" for a in axes), 8),
        Variable("thrust_saturated", "output", "Real", 0.0, "1", "1 when the thrust allocation saturates"),
        Variable("tension_clipped", "output", "Real", 0.0, "1", "1 when a tension was clipped"),
    ]


def plugin_controller_variables() -> list[Variable]:
    """What the FMU of a user's controller class (acms build-controller-fmu) declares
    besides the controller interface and ``nominal.*``: the time limit of its user code."""
    from ..control.watchdog import DEFAULT_TIME_LIMIT_S

    return [
        Variable(
            "time_limit",
            "parameter",
            "Real",
            DEFAULT_TIME_LIMIT_S,
            "s",
            "longest one call of the class's code may take (the scenario's controller.time_limit); "
            "a call that takes longer refuses the step, naming the limit",
        )
    ]


#: The controller interface: what an FMU must declare to take ACMSController's place in the
#: closed loop (names, units and sizes as in :func:`controller_variables`); the optional
#: outputs are recorded when present (as 0 otherwise).
CONTROLLER_INPUTS = ("xi", "xi_dot", "xi_d", "xi_d_dot", "xi_d_ddot")
CONTROLLER_OUTPUTS = ("thrust", "tension")
CONTROLLER_OPTIONAL_OUTPUTS = ("delta", "thrust_saturated", "tension_clipped")


def reference_variables() -> list[Variable]:
    """ACMSReference: the trajectory kind and every registered trajectory's parameters;
    xi_d and its two derivatives as outputs."""
    return trajectory_parameters() + [
        _coordinates("xi_d", "output", XI_UNITS, "reference"),
        _coordinates("xi_d_dot", "output", XI_DOT_UNITS, "reference rate of"),
        _coordinates("xi_d_ddot", "output", XI_DDOT_UNITS, "reference acceleration of"),
    ]


def fmu_variables(model: str, params: ACMSParams | None = None) -> dict[str, Variable]:
    """{name: variable} of one FMU (ACMSPlant, ACMSController, ACMSReference), in table
    order; ``params`` (default: the defaults, as the FMUs are built) give the starts of
    the physical parameters and the number of thrusts."""
    if model == "ACMSPlant":
        table = plant_variables(params)
    elif model == "ACMSController":
        table = controller_variables(params)
    elif model == "ACMSReference":
        table = reference_variables()
    else:
        raise ValueError(f"no FMU {model!r}: one of {', '.join(MODELS)}")
    return {v.name: v for v in table}


def common_description(descriptions: list[str]) -> str:
    """One description of an array's elements: ``generalized coordinate x`` .. ``uy`` as
    ``generalized coordinate (x .. uy)`` (the variable table's per-element descriptions)."""
    heads = {d.rsplit(" ", 1)[0] for d in descriptions}
    if len(heads) == 1 and [d.rsplit(" ", 1)[1] for d in descriptions] == list(XI_NAMES):
        return f"{heads.pop()} (x, y, z, roll, pitch, yaw, ux, uy)"
    if all(d.startswith("generalized velocity") for d in descriptions):
        return "generalized velocity (x_dot .. uy_dot)"
    heads = {d.rsplit(", ", 1)[0] for d in descriptions}
    if len(heads) == 1:
        return f"{heads.pop()}, per axis (x .. uy)"
    return "; ".join(descriptions)
