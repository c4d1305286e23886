"""A controller FMU of your own in the closed loop: the interface it must have, checked at load.

The interface (the variable names of ACMSController, so either FMU can take the other's
place; ``acms_fmu.fmu.plugin`` defines it, docs/controllers.md lists it):

- inputs, Real: ``xi[1..8]`` (m, rad), ``xi_dot[1..8]`` (m/s, rad/s), ``xi_d[1..8]``,
  ``xi_d_dot[1..8]``, ``xi_d_ddot[1..8]`` (m/s2, rad/s2), in the order
  x y z roll pitch yaw ux uy;
- outputs, Real: ``thrust[1..n]`` (N, n = the plant's rotors.count), ``tension[1..3]`` (N),
  computed from the inputs of the same communication point (direct feedthrough);
- optional outputs, Real: ``delta[1..8]`` (N, N.m), ``thrust_saturated``, ``tension_clipped``
  (1 or 0), recorded when present and as 0 otherwise;
- optional parameters: any of the scenario's controller parameters (``nominal.<section>.<name>``:
  the controller's model of the vehicle; ``gains.*``, ``tendon_rule``: ACMSController's;
  ``time_limit``, s: the scenario's controller.time_limit, which the FMU of a user's class
  declares), each set to the scenario's value where the FMU declares it.
"""

from __future__ import annotations

from pathlib import Path

from ..fmu.variables import CONTROLLER_INPUTS, CONTROLLER_OPTIONAL_OUTPUTS, CONTROLLER_OUTPUTS, controller_variables


REAL_TYPES = ("Real", "Float64")  # FMI 2.0's and FMI 3.0's


class ControllerFMUError(ValueError):
    """An FMU that lacks the controller interface; the message names the variable."""


def check_controller_fmu(path: Path, n_rotors: int, label: str = "--controller-fmu") -> dict:
    """Refuse, naming the first missing or mistyped variable, an FMU without the controller
    interface for n_rotors rotors; returns its variables."""
    from fmpy import read_model_description

    from .ports import element_variables

    md = read_model_description(str(path))
    if md.coSimulation is None:
        raise ControllerFMUError(f"{label} {path}: not a co-simulation FMU (no CoSimulation element)")
    # by the interface's names: of an FMI 3.0 FMU, xi[3] is the third element of its array xi
    variables = {name: v for name, (v, _, _) in element_variables(md).items()}
    table = interface_variables(n_rotors)
    for causality, signals in (("input", CONTROLLER_INPUTS), ("output", CONTROLLER_OUTPUTS)):
        for name in (n for signal in signals for n in table[signal].names):
            v = variables.get(name)
            if v is None:
                needed = ", ".join(_signal(table[x]) for x in signals)
                raise ControllerFMUError(
                    f"{label} {path}: no {causality} variable {name!r} (a controller FMU needs "
                    f"{needed}; see docs/fmu-variables.md, Controller interface)"
                )
            if v.causality != causality or v.type not in REAL_TYPES:
                raise ControllerFMUError(f"{label} {path}: {name} is a {v.type} {v.causality}, not a Real {causality}")
    for name in (n for signal in CONTROLLER_OPTIONAL_OUTPUTS for n in table[signal].names):
        v = variables.get(name)
        if v is not None and (v.causality != "output" or v.type not in REAL_TYPES):
            raise ControllerFMUError(f"{label} {path}: {name} is a {v.type} {v.causality}, not a Real output")
    return variables


def interface_variables(n_rotors: int) -> dict:
    """ACMSController's variables (the interface's names, units, sizes) for n_rotors rotors."""
    from ..model.params import ACMSParams

    return {v.name: v for v in controller_variables(ACMSParams().replace(**{"rotors.count": n_rotors}))}


def _signal(v) -> str:
    return f"{v.name}[1..{v.size}]" if v.size else v.name


def declared_parameters(values: dict, variables: dict) -> dict:
    """The parameter values the FMU of ``variables`` declares (the rest are not its own)."""
    return {k: v for k, v in values.items() if k in variables and variables[k].causality == "parameter"}
