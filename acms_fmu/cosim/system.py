"""The closed loop as a :class:`System` (components, connections, parameter values):
from a scenario (its FMU parameters) or from an SSP file; FMU files checked on the way."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ..fmu.variables import Variable, fmu_variables, measurement_variables, physical_parameters, surface_variables
from ..model.params import ACMSParams, ParameterError
from .ports import CosimError

if TYPE_CHECKING:
    from ..sim.scenario import Scenario

COMPONENTS = {"reference": "ACMSReference", "controller": "ACMSController", "plant": "ACMSPlant"}


@dataclass
class System:
    """Components (name -> FMU file), connections and parameter values of a closed loop."""

    components: dict[str, Path]
    connections: list[tuple[str, str, str, str]]  # (from element, from connector, to element, to connector)
    parameters: dict[str, dict[str, float | int | bool]] = field(default_factory=dict)
    start_time: float = 0.0
    stop_time: float = 30.0
    name: str = "ACMS"
    #: the wind (``acms_fmu.model.wind.WindSettings``) the master sets on the plant's wind
    #: inputs before each step (None: still air); not carried in an SSP
    wind: object = None


def closed_loop_connections(n_rotors: int = 8) -> list[tuple[str, str, str, str]]:
    """reference -> controller <- plant, controller -> plant, element by element: every
    controller input from the reference or plant output of its name, every plant input
    from the controller output of its name (the variable table's names)."""
    params = ACMSParams().replace(**{"rotors.count": n_rotors})
    tables = {comp: fmu_variables(model, params) for comp, model in COMPONENTS.items()}

    def feeds(src: str, dst: str) -> list[tuple[str, str, str, str]]:
        outputs = {v.name for v in tables[src].values() if v.causality == "output"}
        return [
            (src, n, dst, n)
            for v in tables[dst].values()
            if v.causality == "input" and v.name in outputs
            for n in v.names
        ]

    return feeds("reference", "controller") + feeds("plant", "controller") + feeds("controller", "plant")


def _values(var: Variable, value) -> dict[str, float | int | bool]:
    """{FMI name: value} of one table variable (an array element by element), typed as it is."""
    typed = {"Real": float, "Integer": int, "Boolean": bool}[var.type]
    if var.size:
        return {f"{var.name}[{i}]": typed(x) for i, x in enumerate(value, 1)}
    return {var.name: typed(value)}


def _starts(variables: list[Variable]) -> dict[str, float | int | bool]:
    return {k: x for v in variables for k, x in _values(v, v.start).items()}


def plant_parameter_values(params: ACMSParams) -> dict[str, float | int | bool]:
    """{FMI name: value} of the plant FMU's physical parameters for ``params`` (arm.modes
    and arm.routing among them, the routing by its code), its contact surfaces in the slots
    ``contact.surface<i>.*`` (``variables.surface_variables``)."""
    return _starts(physical_parameters(params) + surface_variables(params))


def scenario_parameters(scenario: Scenario, builtin_controller: bool = True) -> dict[str, dict]:
    """FMU parameter values {component: {variable: value}} for a scenario, named, typed and
    coded as the variable table declares them. The controller's gains are ACMSController's
    (bandwidths only); ``builtin_controller=False`` does not check them, for a controller
    FMU of one's own (which takes those it declares), and adds ``time_limit`` (s), the
    scenario's controller.time_limit, which the FMU of a user's class declares."""
    plant_vars, ctrl_vars, ref_vars = (fmu_variables(COMPONENTS[c]) for c in ("plant", "controller", "reference"))
    s = scenario.integrator
    plant = plant_parameter_values(scenario.plant)
    # the FMU's initial.xi is the pose and mode 0; a scenario starts the higher modes straight too
    plant.update(_values(plant_vars["initial.xi"], scenario.initial_xi[:8]))
    method = plant_vars["integrator.method"]
    plant.update(_values(method, method.code(s.method)))
    for k in ("max_step", "rtol", "atol"):
        plant.update(_values(plant_vars[f"integrator.{k}"], getattr(s, k)))
    ctrl = _starts(physical_parameters(scenario.nominal_params(), "nominal.", arm_shape=False))
    g = scenario.gains
    if builtin_controller and (g.lam or g.kp or g.kv or g.k_pi):
        raise ValueError("the controller FMU takes gains as bandwidths: explicit lam/kp/kv/k_pi are in-process only")
    for k in ("bandwidth", "delta_max", "adaptation", "arm_stiffness_at_reference"):
        ctrl.update(_values(ctrl_vars[f"gains.{k}"], getattr(g, k)))
    rule = ctrl_vars["tendon_rule"]
    ctrl.update(_values(rule, rule.code(scenario.tendon_rule)))
    if not builtin_controller:  # the FMU of a user's class runs its code under this limit (fmu.plugin)
        ctrl["time_limit"] = scenario.controller_time_limit
    kind = scenario.trajectory["kind"]
    traj = scenario.make_trajectory()  # its fields as the trajectory completed them (waypoints: to MAX_WAYPOINTS)
    ref = _values(ref_vars["kind"], ref_vars["kind"].code(kind))
    for k in scenario.trajectory:
        if k != "kind":
            ref.update(_values(ref_vars[f"{kind}.{k}"], getattr(traj, k)))
    return {"reference": ref, "controller": ctrl, "plant": plant}


def scenario_system(
    scenario: Scenario, fmu_dir: Path, controller_fmu: Path | None = None, check: bool = True
) -> System:
    """The closed loop of a scenario: the three FMUs of ``fmu_dir`` (each checked), their
    connections and the scenario's parameter values. ``controller_fmu`` (an FMU with the
    controller's variable interface, docs/fmu-variables.md) replaces ACMSController:
    :func:`use_controller_fmu`. ``check=False`` skips :func:`check_fmu` on files this
    process has checked and loaded before."""
    if scenario.trajectory_class:
        raise ParameterError(
            f"trajectory.class = {scenario.trajectory_class!r} runs in process only (acms simulate): "
            "the reference FMU flies trajectory.kind"
        )
    if scenario.controller_class and controller_fmu is None:
        from ..model import toml_format

        options = "".join(
            f" --option '{k}={toml_format.toml_value(v)}'" for k, v in scenario.controller_options.items()
        )
        raise ParameterError(
            f"controller.class = {scenario.controller_class!r} runs in process only (acms simulate); "
            f"through the FMUs: acms build-controller-fmu {scenario.controller_class}{options} "
            "--out c.fmu, then --controller-fmu c.fmu"
        )
    fmu_dir = Path(fmu_dir)
    comps = {
        name: fmu_dir / f"{cls}.fmu"
        for name, cls in COMPONENTS.items()
        if controller_fmu is None or name != "controller"
    }
    missing = [str(p) for p in comps.values() if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"FMUs not built: {', '.join(missing)} (run: acms build-fmus --out {fmu_dir})")
    for p in comps.values() if check else ():  # check=False: files checked already (a campaign worker)
        check_fmu(p)
    system = System(
        comps,
        closed_loop_connections(scenario.plant.rotors.count),
        scenario_parameters(scenario, builtin_controller=controller_fmu is None),
        0.0,
        scenario.duration,
        scenario.name,
        scenario.wind,
    )
    if controller_fmu is not None:
        use_controller_fmu(system, controller_fmu)
    return system


def use_controller_fmu(system: System, controller_fmu: Path) -> None:
    """Make ``controller_fmu`` the system's controller, checked for the controller interface
    (refused naming a missing variable); of the controller's parameter values it keeps
    those the FMU declares."""
    from .controller_fmu import check_controller_fmu, declared_parameters

    path = Path(controller_fmu)
    if not path.is_file():
        raise FileNotFoundError(f"--controller-fmu {path}: no such FMU")
    check_fmu(path, f"--controller-fmu {path}")
    variables = check_controller_fmu(path, rotor_count(system))
    system.components["controller"] = path
    # the measurements it takes (its inputs named as the plant's outputs: contact.force)
    taken = {(a, ca, b, cb) for a, ca, b, cb in system.connections}
    for var in measurement_variables().values():
        for name in var.names:
            link = ("plant", name, "controller", name)
            if name in variables and variables[name].causality == "input" and link not in taken:
                system.connections.append(link)
    system.parameters["controller"] = declared_parameters(system.parameters.get("controller", {}), variables)


def rotor_count(system: System) -> int:
    """The number of thrusts the controller sends the plant."""
    return sum(1 for c in system.connections if c[0] == "controller" and c[1].startswith("thrust["))


def check_fmu(path: Path, label: str | None = None) -> None:
    """Refuse, in one line naming it, a file that is not a readable FMU (corrupt, truncated,
    not a zip, no modelDescription.xml, or a description fmpy cannot read)."""
    import zipfile

    from fmpy import read_model_description

    label = label or str(path)
    if not zipfile.is_zipfile(path):
        raise CosimError(f"{label}: not an FMU (not a zip archive: corrupt or truncated?)")
    try:
        with zipfile.ZipFile(path) as z:
            if "modelDescription.xml" not in z.namelist():
                raise CosimError(f"{label}: not an FMU (no modelDescription.xml)")
            bad = z.testzip()
        if bad is not None:
            raise CosimError(f"{label}: corrupt FMU ({bad} fails its checksum)")
        read_model_description(str(path))
    except CosimError:
        raise
    except Exception as exc:  # zlib errors, XML errors, fmpy's validation
        raise CosimError(
            f"{label}: unreadable FMU: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
        ) from None
