"""Inputs are read as written or refused in one line (issue 11, items 11-13)."""

import shutil
import socket
import zipfile
from pathlib import Path

import pytest

from acms_fmu import ACMSParams, ParameterError
from acms_fmu.cli import main
from acms_fmu.sim.scenario import KEYS, build_scenario, load_scenario


def _one_line_error(capsys, argv, code=None, *needles):
    """main(argv) fails with one stderr line holding every needle and no traceback."""
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc != 0 and (code is None or rc == code), (rc, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


# --- item 11: booleans are booleans, numbers are numbers ----------------------------------


@pytest.mark.parametrize("value", ["False", "True", "no", "yes", "off", "0", "1", '"false"', '"true"'])
def test_adaptation_takes_only_toml_booleans(value):
    with pytest.raises(ParameterError, match=r"controller\.adaptation = .* must be true or false"):
        load_scenario("helix", [f"controller.adaptation={value}"])


def test_adaptation_false_switches_it_off():
    assert load_scenario("helix", ["controller.adaptation=false"]).gains.adaptation is False
    assert load_scenario("helix", ["controller.adaptation=true"]).gains.adaptation is True


@pytest.mark.parametrize(
    "section, name, value",
    [
        ("uav", "mass", "true"),
        ("arm", "length", "false"),
        ("rotors", "count", "true"),
        ("uav", "mass", '"3.5"'),
        ("uav", "inertia", "[0.1, true, 0.1]"),
        ("environment", "ground", '"false"'),
        ("environment", "ground", "1"),
        ("arm", "disk_count", "8.0"),
    ],
)
def test_parameter_files_refuse_wrong_types(tmp_path, section, name, value):
    p = tmp_path / "p.toml"
    p.write_text(f"[{section}]\n{name} = {value}\n")
    with pytest.raises(ParameterError, match=rf"{section}\.{name} = .* is invalid"):
        ACMSParams.from_toml(p)


def test_numbers_still_accept_integers(tmp_path):
    p = tmp_path / "p.toml"
    p.write_text("[uav]\nmass = 4\n[environment]\nground = true\n")
    params = ACMSParams.from_toml(p)
    assert params.uav.mass == 4.0 and isinstance(params.uav.mass, float) and params.environment.ground is True


@pytest.mark.parametrize(
    "setting, name",
    [
        ("plant.uav.mass=true", "plant.uav.mass"),
        ("duration=true", "duration"),
        ("initial.q1=true", "initial.q1"),
        ("integrator.max_step=true", "integrator.max_step"),
        ("trajectory.radius=true", "trajectory.radius"),
        ("uncertainty.uav_mass_scale=true", "uncertainty.uav_mass_scale"),
        ("initial.position=[0, true, 0]", "initial.position[2]"),
    ],
)
def test_scenario_numbers_refuse_booleans(setting, name):
    with pytest.raises(ParameterError, match=name.replace(".", r"\.").replace("[", r"\[")):
        load_scenario("helix", [setting])


# --- item 12: one line naming what is wrong ------------------------------------------------


@pytest.mark.parametrize(
    "setting, needle",
    [
        ("trajectory=5", "trajectory = 5 is invalid: must be a table"),
        ("controller=1", "controller = 1 is invalid: must be a table"),
        ("plant=3", "plant = 3 is invalid"),
        ("controller.bandwidth=5", "controller.bandwidth = 5 is invalid: must be a list of 8 numbers"),
        ("controller.delta_max=[1, 2]", "controller.delta_max"),
        ("name=../../escape", "name = '../../escape' is invalid"),
        ("name=/tmp/abs", "name = '/tmp/abs' is invalid"),
    ],
)
def test_scenario_type_errors_are_one_line(capsys, tmp_path, setting, needle):
    _one_line_error(capsys, ["simulate", "helix", "--set", setting, "--out", str(tmp_path / "o")], 2, needle)
    assert not (tmp_path / "o").exists()


def test_scenario_name_cannot_leave_the_output_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text('name = "../outside"\nduration = 0.05\n')
    _one_line_error(capsys, ["simulate", "s.toml"], 2, "name = '../outside' is invalid")
    assert not (tmp_path / "outside").exists()


def test_toml_syntax_errors_name_the_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("duration = \n")
    _one_line_error(capsys, ["simulate", str(bad)], 2, str(bad), "TOML syntax error")
    _one_line_error(capsys, ["params", "--check", str(bad)], 2, str(bad), "TOML syntax error")
    _one_line_error(capsys, ["simulate", "helix", "--params", str(bad)], 2, str(bad))
    _one_line_error(capsys, ["simulate", "helix", "--params", str(tmp_path / "none.toml")], 2, "none.toml")


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["cosim", "helix", "--step", "0"], "--step 0.0 is invalid"),
        (["cosim", "helix", "--step", "nan"], "--step nan is invalid"),
        (["cosim", "helix", "--duration", "-1"], "--duration -1.0 is invalid"),
        (["cosim", "helix", "--transient", "-1"], "--transient -1.0 is invalid"),
        (["cosim", "helix", "--step", "5", "--duration", "1"], "--step 5 is invalid: must not exceed"),
        (["demo", "--duration", "0"], "--duration 0.0 is invalid"),
        (["demo", "--duration", "inf"], "--duration inf is invalid"),
        (
            ["demo", "--tension", "60"],
            f"--tension 60.0 is invalid: must be a finite number in [0, {ACMSParams().tendons.max_tension:g}] N",
        ),
        (["demo", "--tension", "-1"], "--tension -1.0 is invalid"),
        (["reproduce", "--duration", "0"], "--duration 0.0 is invalid"),
    ],
)
def test_cosim_and_demo_validate_like_simulate(capsys, tmp_path, fmus, argv, needle):
    argv = argv + (["--fmus", str(fmus)] if argv[0] == "cosim" else []) + ["--out", str(tmp_path / "o")]
    _one_line_error(capsys, argv, 2, needle)
    assert not (tmp_path / "o").exists()


def test_mistyped_fmu_paths_are_errors_not_builds(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _one_line_error(
        capsys,
        ["bridge", "px4", "--fmu", "fmu/ACMSPlant.fmu", "--port", "1"],
        1,
        "--fmu fmu/ACMSPlant.fmu: no such FMU",
    )
    _one_line_error(capsys, ["bridge", "gcs", "--fmu", "fmus/ACMSPlnt.fmu"], 1, "--fmu fmus/ACMSPlnt.fmu")
    _one_line_error(capsys, ["cosim", "helix", "--fmus", "fmsu"], 1, "--fmus fmsu: no ACMSPlant.fmu")
    assert list(tmp_path.iterdir()) == []  # nothing built anywhere


def test_ports_are_checked(capsys, fmus):
    plant = str(fmus / "ACMSPlant.fmu")
    _one_line_error(capsys, ["bridge", "px4", "--port", "70000", "--fmu", plant], 2, "--port 70000", "0..65535")
    _one_line_error(
        capsys, ["bridge", "px4", "--port", "65535", "--instance", "1", "--fmu", plant], 2, "65536", "1..65535"
    )
    _one_line_error(capsys, ["bridge", "gcs", "--udp", "127.0.0.1:99999", "--fmu", plant], 2, "--udp 127.0.0.1:99999")
    _one_line_error(capsys, ["autopilot", "helix", "--port", "0"], 2, "--port 0")
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        _one_line_error(
            capsys,
            ["bridge", "px4", "--port", str(port), "--fmu", plant],
            1,
            f"TCP port {port}",
            "in use",
            "--instance",
        )


def test_autopilot_without_a_bridge(capsys):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    _one_line_error(
        capsys,
        ["autopilot", "helix", "--port", str(port), "--quiet"],
        1,
        f"no bridge at 127.0.0.1:{port}",
        "acms bridge px4",
    )


def _ssd(fmus: Path) -> bytes:
    return zipfile.ZipFile(fmus / "ACMS.ssp").read("SystemStructure.ssd")


def test_broken_ssp_and_fmu_files_are_named(capsys, tmp_path, fmus):
    data = (fmus / "ACMS.ssp").read_bytes()
    truncated = tmp_path / "truncated.ssp"
    truncated.write_bytes(data[: len(data) // 2])
    _one_line_error(capsys, ["cosim", str(truncated)], 1, str(truncated), "corrupt or truncated")
    bad_xml = tmp_path / "badxml.ssp"
    with zipfile.ZipFile(bad_xml, "w") as z:
        z.writestr("SystemStructure.ssd", "<ssd:SystemStructureDescription")
    _one_line_error(capsys, ["cosim", str(bad_xml)], 1, str(bad_xml), "not valid XML")
    no_fmu = tmp_path / "nofmu.ssp"
    with zipfile.ZipFile(no_fmu, "w") as z:
        z.writestr("SystemStructure.ssd", _ssd(fmus))
    line = _one_line_error(capsys, ["cosim", str(no_fmu)], 1, str(no_fmu), "resources/ACMS", "does not contain")
    assert "acms_ssp_" not in line  # the SSP, not its unpacked copy
    corrupt_member = tmp_path / "corruptfmu.ssp"
    with zipfile.ZipFile(fmus / "ACMS.ssp") as src, zipfile.ZipFile(corrupt_member, "w") as z:
        for name in src.namelist():
            blob = src.read(name)
            z.writestr(name, blob[:1000] if name.endswith("ACMSPlant.fmu") else blob)
    line = _one_line_error(
        capsys,
        ["cosim", str(corrupt_member)],
        1,
        str(corrupt_member),
        "'plant'",
        "resources/ACMSPlant.fmu",
        "not an FMU",
    )
    assert "acms_ssp_" not in line
    broken = tmp_path / "fmus"
    shutil.copytree(fmus, broken)
    blob = (broken / "ACMSPlant.fmu").read_bytes()
    (broken / "ACMSPlant.fmu").write_bytes(blob[:-4000])
    _one_line_error(capsys, ["cosim", "helix", "--fmus", str(broken)], 1, str(broken / "ACMSPlant.fmu"))
    _one_line_error(
        capsys,
        ["bridge", "px4", "--fmu", str(broken / "ACMSPlant.fmu"), "--port", "1"],
        1,
        "ACMSPlant.fmu",
        "not an FMU",
    )


# --- item 13: parameter files everywhere ----------------------------------------------------


def _params_file(tmp_path) -> Path:
    p = tmp_path / "long-arm.toml"
    p.write_text("[arm]\nlength = 0.6\n[uav]\nmass = 3.6\n")
    return p


def test_scenario_plant_file_is_relative_to_the_scenario(tmp_path):
    _params_file(tmp_path)
    (tmp_path / "s.toml").write_text('name = "s"\nplant = "long-arm.toml"\n')
    s = load_scenario(str(tmp_path / "s.toml"))
    assert s.plant.arm.length == 0.6 and s.plant.uav.mass == 3.6
    s = load_scenario(str(tmp_path / "s.toml"), ["plant.arm.length=0.7"])  # --set still applies on top
    assert s.plant.arm.length == 0.7 and s.plant.uav.mass == 3.6
    (tmp_path / "t.toml").write_text('plant = "missing.toml"\n')
    with pytest.raises(ParameterError, match="missing.toml: no such parameter file"):
        load_scenario(str(tmp_path / "t.toml"))


def _resolved(out: Path) -> dict:
    import tomllib

    return tomllib.loads((out / "scenario.toml").read_text())


def test_simulate_params_file(tmp_path, capsys):
    out = tmp_path / "o"
    assert (
        main(
            [
                "simulate",
                "helix",
                "--duration",
                "0.05",
                "--params",
                str(_params_file(tmp_path)),
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    plant = _resolved(out)["plant"]
    assert plant["arm"]["length"] == 0.6 and plant["uav"]["mass"] == 3.6


def test_cosim_params_file(tmp_path, fmus, capsys):
    out = tmp_path / "o"
    assert (
        main(
            [
                "cosim",
                "helix",
                "--fmus",
                str(fmus),
                "--duration",
                "0.05",
                "--params",
                str(_params_file(tmp_path)),
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    assert _resolved(out)["plant"]["arm"]["length"] == 0.6
    # the FMUs ran with it: the tip, bent 10 degrees, hangs about 0.6 m below the UAV (0.5 m by default)
    from acms_fmu.sim.output import read_csv

    tab = read_csv(out / "timeseries.csv")
    assert 0.58 < tab["z"][0] - tab["tip_z"][0] < 0.6


# reproduce --params: tests/test_outputs.py::test_reproduce_titles_name_each_run


def test_every_scenario_key_is_documented():
    readme = (Path(__file__).parent.parent / "docs" / "scenario-keys.md").read_text()
    from acms_fmu.cli import build_parser

    helptext = build_parser()._subparsers._group_actions[0].choices["scenario"].format_help()
    for key, unit, default, meaning in KEYS:
        assert f"`{key}`" in readme, key
        assert key in helptext, key
    # and every key a scenario accepts is among them
    documented = {k.strip() for key, *_ in KEYS for k in key.split(",")}
    resolved = load_scenario("helix").resolved()
    for table, values in resolved.items():
        if table == "plant":
            continue
        names = [table] if not isinstance(values, dict) else [f"{table}.{k}" for k in values]
        for name in names:
            assert name in documented, name


def test_scenario_command_prints_what_would_run(capsys):
    assert main(["scenario", "helix", "--set", "controller.adaptation=false", "--set", "duration=7"]) == 0
    text = capsys.readouterr().out
    import tomllib

    data = tomllib.loads(text)
    assert data["duration"] == 7.0 and data["controller"]["adaptation"] is False
    assert (
        build_scenario(data).resolved()
        == load_scenario("helix", ["controller.adaptation=false", "duration=7"]).resolved()
    )


# --- hostile inputs, round two: a small input must not cost unbounded memory or time -------


@pytest.mark.parametrize(
    "setting, needle",
    [
        ("plant.rotors.count=100000", "rotors.count = 100000 is invalid: must be an integer in 4..12"),
        ("plant.arm.disk_count=2147483648", "arm.disk_count = 2147483648 is invalid: must be an integer in 0..100"),
        (
            "plant.arm.quadrature_nodes=100000000",
            "arm.quadrature_nodes = 100000000 is invalid: must be an integer in 1..64",
        ),
    ],
)
def test_counts_that_size_memory_are_bounded_by_name(setting, needle):
    # each ran out of memory (MemoryError traceback) or never ended
    with pytest.raises(ParameterError, match=needle.replace(".", r"\.")):
        load_scenario("helix", [setting])


def test_a_parameter_file_that_is_a_device_a_pipe_or_huge_is_refused(tmp_path, capsys):
    import os
    import threading

    pipe = tmp_path / "pipe.toml"
    os.mkfifo(pipe)
    huge = tmp_path / "huge.toml"
    huge.write_text("# padding\n" * 200_000)  # 2 MB of comments: valid TOML, but no parameter file
    for path, needle in (
        ("/dev/zero", "not a regular file"),
        (str(pipe), "not a regular file"),
        (str(huge), "larger than 1024 kB"),
    ):
        done = threading.Event()
        result = {}

        def read(path=path):
            try:
                ACMSParams.from_toml(path)
            except ParameterError as exc:
                result["error"] = str(exc)
            done.set()

        threading.Thread(target=read, daemon=True).start()
        assert done.wait(10), f"{path}: the read did not end (it blocked or read without bound)"
        assert needle in result.get("error", ""), (path, result)
        _one_line_error(capsys, ["simulate", "helix", "--params", path, "--out", str(tmp_path / "out")], 2, needle)
        _one_line_error(capsys, ["simulate", path, "--out", str(tmp_path / "out")], None, path)


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--duration", "1e300"], "more than 1e+09"),  # numba: "Int value is too large"
        (["--set", "step=5e-324"], "more than 1e+09"),  # OverflowError: float infinity to integer
        (["--set", "initial.position=[1e308, 0, 0]"], "initial.position"),  # matplotlib OverflowError
        (
            [
                "--set",
                "controller.class=plugin_controllers:CountingController",
                "--set",
                "controller.options.when=1979-05-27",
            ],
            "controller.options.when = 1979-05-27",
        ),  # TypeError mid-write
        (["--set", "trajectory.center=" + "[" * 1000 + "]" * 1000], "nested too deeply"),  # RecursionError
    ],
)
def test_values_that_raised_tracebacks_are_one_line_refusals(capsys, tmp_path, argv, needle):
    _one_line_error(capsys, ["simulate", "helix", "--quiet", "--out", str(tmp_path / "run"), *argv], 2, needle)
    assert not (tmp_path / "run").exists()  # refused before anything was written


def test_a_scenario_file_nested_too_deeply_is_one_line(capsys, tmp_path):
    path = tmp_path / "deep.toml"
    path.write_text("duration = " + "[" * 1000 + "]" * 1000 + "\n")
    _one_line_error(capsys, ["simulate", str(path), "--out", str(tmp_path / "run")], 2, "nested too deeply")
