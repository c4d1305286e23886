"""ACMSParams as FMU parameters: every physical parameter becomes a variable named
``<prefix><section>.<name>`` (arrays as ``name[i]``), as the variable table declares it
(:func:`~acms_fmu.fmu.variables.physical_parameters`: unit and description from the
parameter's field metadata; the structural ``rotors.count`` and ``rotors.spin_signs``
stay as built; ``arm.routing`` is coded as an Integer).
"""

from __future__ import annotations

from ..model.params import ACMSParams
from .variables import physical_parameters


def register_parameters(slave, params: ACMSParams, prefix: str = "", arm_shape: bool = True) -> dict:
    """Declare every parameter of ``params`` on the slave (``arm_shape``: see
    :func:`~acms_fmu.fmu.variables.physical_parameters`); returns {dotted: (vr or slice, variable)}."""
    return {v.name[len(prefix) :]: (slave.register(v), v) for v in physical_parameters(params, prefix, arm_shape)}


def read_parameters(slave, refs: dict, built: ACMSParams) -> ACMSParams:
    """The parameters as currently set on the slave (validated: raises ParameterError by name)."""
    data = built.to_dict()
    for key, (ref, var) in refs.items():
        section, name = key.split(".")
        if var.codes:  # an enumeration of a string field
            data[section][name] = var.label(int(slave.r[ref]))
        elif isinstance(ref, slice):
            data[section][name] = slave.r[ref].tolist()
        elif isinstance(data[section][name], bool):
            data[section][name] = bool(slave.r[ref])
        elif isinstance(data[section][name], int):
            value = float(slave.r[ref])
            data[section][name] = int(value) if value.is_integer() else value  # non-integers refused by name
        else:
            data[section][name] = float(slave.r[ref])
    return ACMSParams.from_dict(data)
