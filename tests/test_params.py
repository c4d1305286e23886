import math

import numpy as np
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


@pytest.mark.parametrize(
    "build, name",
    [
        (lambda: UAVParams(mass=-1.0), "uav.mass"),
        (lambda: UAVParams(mass=float("nan")), "uav.mass"),
        (lambda: UAVParams(inertia=(0.1, 0.0, 0.1)), "uav.inertia"),
        (lambda: UAVParams(inertia=(0.06, 0.065, 0.13)), "uav.inertia"),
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
    ],
)
def test_invalid_values_name_the_parameter(build, name):
    with pytest.raises(ParameterError, match=name.replace(".", r"\.")):
        build()


def _octarotor_inertia() -> np.ndarray:
    """Principal inertia (kg m^2) of the parts docs/model.md lists for the default UAV,
    summed here independently (point rotors, thin arm tubes, a box battery, a flat hub)."""
    d, r0 = 0.35, 0.08  # m: rotors.radius, where the arm tubes leave the hub
    rotors = 0.88 * d**2 * np.array([0.5, 0.5, 1.0])  # 8 x 0.11 kg in a ring
    tubes = 0.24 * (d**3 - r0**3) / (3 * (d - r0)) * np.array([0.5, 0.5, 1.0])  # 8 x 30 g
    a, b, c, h = 0.16, 0.07, 0.05, 0.04  # m: battery box (long along x), 40 mm above
    battery = 0.75 * (np.array([b * b + c * c, a * a + c * c, a * a + b * b]) / 12 + np.array([h * h, h * h, 0]))
    servos = 0.273 * (0.75 * h / 0.273) ** 2 * np.array([1.0, 1.0, 0.0])  # below: balance the battery
    R, t = 0.10, 0.04  # m: hub cylinder, the rest of the 3.2 kg
    hub = 1.33 * np.array([R * R / 4 + t * t / 12, R * R / 4 + t * t / 12, R * R / 2])
    return rotors + tubes + battery + servos + hub


def test_default_inertia_is_the_octarotor_estimate_and_physical():
    i = np.array(ACMSParams().uav.inertia)
    assert 0.88 + 0.24 + 0.75 + 1.33 + 0.273 == pytest.approx(ACMSParams().uav.mass)  # the parts' masses
    assert i == pytest.approx(_octarotor_inertia(), rel=0.02)  # the default, rounded to 2 digits
    assert i[2] < i[0] + i[1] and i[0] < i[1] + i[2] and i[1] < i[0] + i[2]
    assert i[2] > 0.9 * (i[0] + i[1])  # nearly flat, as a multirotor is


@pytest.mark.parametrize(
    "inertia, axis, rest",
    [
        ((0.06, 0.065, 0.13), "Izz", "Ixx + Iyy = 0.125"),  # RotorS neo11, the old default
        ((0.2, 0.05, 0.1), "Ixx", "Iyy + Izz = 0.15"),
        ((0.05, 0.2, 0.1), "Iyy", "Ixx + Izz = 0.15"),
        ((0.1, 0.2, 0.3 * (1 + 1e-9)), "Izz", "Ixx + Iyy = 0.3"),  # past the round-off tolerance
    ],
)
def test_non_physical_inertia_is_refused_by_the_triangle_rule(inertia, axis, rest):
    with pytest.raises(ParameterError, match=r"uav\.inertia = .*triangle inequality") as err:
        UAVParams(inertia=inertia)
    assert f"{axis} = " in str(err.value) and rest in str(err.value)


def test_flat_body_inertia_is_accepted_to_round_off():
    # point masses in the plane z = 0: Izz = Ixx + Iyy exactly, up to round-off
    m, x, y = np.array([0.3, 0.7, 0.2]), np.array([0.31, -0.17, 0.05]), np.array([0.02, 0.11, -0.4])
    ixx, iyy = float(np.sum(m * y**2)), float(np.sum(m * x**2))
    izz = float(np.sum(m * (x**2 + y**2)))
    assert UAVParams(inertia=(ixx, iyy, izz)).inertia[2] == izz
    assert UAVParams(inertia=(0.1, 0.2, 0.3 * (1 + 1e-13))).inertia[2] > 0.1 + 0.2


def test_non_physical_inertia_is_refused_wherever_it_enters(tmp_path, capsys):
    """Parameter files, scenario --set, campaign factors and the CLI all build UAVParams."""
    from acms_fmu.cli import main
    from acms_fmu.studies.campaign import expand, load_spec
    from acms_fmu.sim.scenario import load_scenario

    bad = "[0.06, 0.065, 0.13]"
    params = tmp_path / "p.toml"
    params.write_text(f"[uav]\ninertia = {bad}\n")
    with pytest.raises(ParameterError, match=r"^uav\.inertia = .*triangle inequality"):
        ACMSParams.from_toml(params)
    with pytest.raises(ParameterError, match=r"plant\.uav\.inertia = .*triangle inequality"):
        load_scenario("helix", [f"plant.uav.inertia={bad}"])
    spec = tmp_path / "c.toml"
    spec.write_text(
        f'scenario = "helix"\nsamples = 4\nseed = 1\n[factors]\n'
        f'"plant.uav.inertia" = {{ choice = [[0.069, 0.07, 0.13], {bad}] }}\n'
    )
    with pytest.raises(ParameterError, match=r"plant\.uav\.inertia = .*triangle inequality"):
        expand(load_spec(spec))  # the spec is refused before any run starts
    assert main(["campaign", str(spec), "--out", str(tmp_path / "out")]) == 2
    assert "Izz = 0.13 > Ixx + Iyy = 0.125" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    assert main(["simulate", "helix", "--set", f"plant.uav.inertia={bad}", "--out", str(tmp_path / "s")]) == 2
    assert "plant.uav.inertia" in capsys.readouterr().err and not (tmp_path / "s").exists()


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
