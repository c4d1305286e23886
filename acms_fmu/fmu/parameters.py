"""ACMSParams as FMU parameters: every physical parameter becomes a variable named
``<prefix><section>.<name>`` (arrays as ``name[i]``) with its unit.

``rotors.count`` and ``rotors.spin_signs`` are structural (they fix the number of thrust
inputs) and stay as built; everything else is a fixed parameter.
"""
from __future__ import annotations

from ..model.params import ACMSParams

UNITS = {
    "uav.mass": "kg", "uav.inertia": "kg.m2",
    "rotors.radius": "m", "rotors.cant_deg": "deg", "rotors.torque_ratio": "m", "rotors.max_thrust": "N",
    "arm.length": "m", "arm.youngs_modulus": "Pa", "arm.backbone_radius": "m", "arm.density": "kg/m3",
    "arm.disk_mass": "kg", "arm.disk_radius": "m", "arm.bending_damping": "N.m.s/rad",
    "arm.elastic_factor": "1", "arm.base_offset": "m", "arm.max_bending": "rad",
    "tendons.offset": "m", "tendons.angles_deg": "deg", "tendons.max_tension": "N",
    "environment.gravity": "m/s2", "environment.ground_height": "m", "environment.ground_stiffness": "N/m",
    "environment.ground_damping": "N.s/m", "environment.ground_friction": "1", "environment.ground_slip_speed": "m/s",
    "uav.gear_height": "m", "uav.gear_radius": "m",
}
STRUCTURAL = {"rotors.count", "rotors.spin_signs"}
DESCRIPTIONS = {
    "uav.mass": "UAV mass without the arm", "uav.inertia": "UAV principal inertia",
    "rotors.radius": "rotor distance d from the centre", "rotors.cant_deg": "rotor cant angle",
    "rotors.torque_ratio": "rotor torque/thrust ratio k", "rotors.max_thrust": "maximum thrust per rotor",
    "arm.length": "arm length l", "arm.youngs_modulus": "backbone Young's modulus E",
    "arm.backbone_radius": "backbone radius", "arm.density": "backbone density",
    "arm.disk_count": "number of spacer disks", "arm.disk_mass": "mass of one disk",
    "arm.disk_radius": "disk radius", "arm.bending_damping": "bending damping mu_b",
    "arm.elastic_factor": "factor on E I theta^2 / (2 l) (4 = paper eq. 22)",
    "arm.base_offset": "arm base below the UAV centre of mass", "arm.quadrature_nodes": "Gauss-Legendre nodes",
    "arm.max_bending": "bending angle theta past which the plant refuses a step",
    "tendons.offset": "tendon distance r from the backbone", "tendons.angles_deg": "tendon angles from X_q",
    "tendons.max_tension": "maximum tendon tension", "environment.gravity": "gravitational acceleration",
    "environment.ground": "ground plane under the landing gear on (off for free flight)",
    "environment.ground_height": "height of the ground plane", "environment.ground_stiffness": "contact stiffness per foot",
    "environment.ground_damping": "contact damping per foot", "environment.ground_friction": "Coulomb friction coefficient",
    "environment.ground_slip_speed": "slip speed below which friction is regularized",
    "uav.gear_height": "landing-gear feet below the centre of mass", "uav.gear_radius": "feet distance from the z axis",
}


def register_parameters(slave, params: ACMSParams, prefix: str = "") -> dict:
    """Declare every parameter of ``params`` on the slave; returns {dotted: vr or [vrs]}."""
    refs = {}
    for section, values in params.to_dict().items():
        for name, value in values.items():
            key = f"{section}.{name}"
            if key in STRUCTURAL:
                continue
            full = prefix + key
            desc = DESCRIPTIONS.get(key, key)
            if isinstance(value, list):
                refs[key] = slave.reals(full, value, "parameter", "fixed", UNITS.get(key), desc)
            elif isinstance(value, bool):
                refs[key] = slave.boolean(full, value, "parameter", "fixed", desc)
            elif isinstance(value, int):
                refs[key] = slave.integer(full, value, "parameter", "fixed", desc)
            else:
                refs[key] = slave.real(full, value, "parameter", "fixed", UNITS.get(key), desc)
    return refs


def read_parameters(slave, refs: dict, built: ACMSParams) -> ACMSParams:
    """The parameters as currently set on the slave (validated: raises ParameterError by name)."""
    data = built.to_dict()
    for key, ref in refs.items():
        section, name = key.split(".")
        if isinstance(ref, slice):
            data[section][name] = slave.r[ref].tolist()
        elif isinstance(data[section][name], bool):
            data[section][name] = bool(slave.r[ref])
        elif isinstance(data[section][name], int):
            value = float(slave.r[ref])
            data[section][name] = int(value) if value.is_integer() else value  # non-integers refused by name
        else:
            data[section][name] = float(slave.r[ref])
    return ACMSParams.from_dict(data)

