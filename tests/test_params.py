import math

import pytest

from acms_fmu import ACMSModel, ACMSParams, ParameterError
from acms_fmu.model.params import ArmParams, RotorParams, TendonParams, UAVParams


def test_defaults_are_model_md():
    p = ACMSParams()
    assert p.uav.mass == pytest.approx(3.2 + 0.273)
    assert p.rotors.count == 8 and p.rotors.cant_deg == 25.0 and p.rotors.radius == 0.35
    assert p.rotors.gamma == (-1, 1, -1, 1, -1, 1, -1, 1)
    assert p.arm.length == 0.5 and p.arm.disk_count == 8 and p.arm.quadrature_nodes == 8
    assert 0.02 < p.arm.mass < 0.03  # "total arm about 24 g"
    assert p.arm.bending_stiffness == pytest.approx(207e9 * math.pi * 0.675e-3**4 / 4 / 0.5)
    assert p.environment.gravity == 9.80665


@pytest.mark.parametrize("build, name", [
    (lambda: UAVParams(mass=-1.0), "uav.mass"),
    (lambda: UAVParams(mass=float("nan")), "uav.mass"),
    (lambda: UAVParams(inertia=(0.1, 0.0, 0.1)), "uav.inertia"),
    (lambda: RotorParams(count=3), "rotors.count"),
    (lambda: RotorParams(cant_deg=90.0), "rotors.cant_deg"),
    (lambda: RotorParams(cant_deg=-1.0), "rotors.cant_deg"),
    (lambda: RotorParams(max_thrust=0.0), "rotors.max_thrust"),
    (lambda: RotorParams(spin_signs=(1, -1)), "rotors.spin_signs"),
    (lambda: ArmParams(length=0.0), "arm.length"),
    (lambda: ArmParams(youngs_modulus=-2.0), "arm.youngs_modulus"),
    (lambda: ArmParams(quadrature_nodes=0), "arm.quadrature_nodes"),
    (lambda: ArmParams(disk_count=2.5), "arm.disk_count"),
    (lambda: ArmParams(density=0.0, disk_mass=0.0), "arm.density"),
    (lambda: TendonParams(offset=0.0), "tendons.offset"),
    (lambda: TendonParams(angles_deg=(0.0, 10.0, 20.0)), "tendons.angles_deg"),
])
def test_invalid_values_name_the_parameter(build, name):
    with pytest.raises(ParameterError, match=name.replace(".", r"\.")):
        build()


def test_toml_round_trip(tmp_path):
    p = ACMSParams().replace(**{"arm.length": 0.6, "rotors.count": 6, "uav.inertia": [0.1, 0.1, 0.2]})
    path = tmp_path / "p.toml"
    p.to_toml(path)
    assert ACMSParams.from_toml(path) == p


def test_partial_file_overrides_only_what_it_names(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[arm]\nlength = 1\n[environment]\ngravity = 0\n")
    p = ACMSParams.from_toml(path)
    assert p.arm.length == 1.0 and isinstance(p.arm.length, float)
    assert p.environment.gravity == 0.0
    assert p.uav == ACMSParams().uav
    assert ACMSModel(p).gravity == 0.0


def test_unknown_names_are_refused(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[arm]\nlenght = 1.0\n")
    with pytest.raises(ParameterError, match=r"arm\.lenght"):
        ACMSParams.from_toml(path)
    with pytest.raises(ParameterError, match="section 'wing'"):
        ACMSParams.from_dict({"wing": {}})
    with pytest.raises(ParameterError, match="arm.nope"):
        ACMSParams().replace(**{"arm.nope": 1})


def test_invalid_value_in_file_names_it(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[rotors]\ncant_deg = 95.0\n")
    with pytest.raises(ParameterError, match=r"rotors\.cant_deg = 95\.0 .*\[0, 90\)"):
        ACMSParams.from_toml(path)
