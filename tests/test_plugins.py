"""Your own controller and trajectory: the interfaces, loading by name, the templates, the
PD example flying the helix in process (acms simulate --controller) and through its FMU
(acms build-controller-fmu, acms cosim --controller-fmu)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from acms_fmu.cli import main
from acms_fmu.control.interfaces import Controller, Trajectory, load_controller_class
from acms_fmu.model.params import ACMSParams, ParameterError
from acms_fmu.sim.output import read_csv
from acms_fmu.sim.scenario import build_scenario, load_scenario
from acms_fmu.sim.simulate import run_closed_loop
from test_fmu_c_host import host, run_in_c_host, run_in_fmpy  # noqa: F401 - host: the C host fixture

ROOT = Path(__file__).resolve().parents[1]
PD = "examples.pd_controller:PDController"
COUNTING = "plugin_controllers:CountingController"  # tests/ is on sys.path (conftest)
#: The helix shortened to 10 s: the metrics' window is 5..10 s, after the start from rest.
HELIX = ["duration=10"]
#: Bounds on the PD controller's tracking of the helix over the window. Measured
#: (acms simulate helix --controller examples.pd_controller:PDController, 30 s): position
#: max 0.090 mm, attitude max 9.3e-7 rad, arm max 1.6e-4 rad; the bounds are 10x those.
POSITION_MAX_M, ATTITUDE_MAX_RAD, ARM_MAX_RAD = 1e-3, 1e-5, 2e-3


@pytest.fixture
def in_repo(monkeypatch):
    """Run from the repository root, where examples.pd_controller is found."""
    monkeypatch.chdir(ROOT)


def test_builtin_controller_and_trajectories_conform():
    from acms_fmu.control.asmc import AdaptiveSlidingModeController
    from acms_fmu.control.trajectories import Helix

    assert isinstance(AdaptiveSlidingModeController(ACMSParams()), Controller)
    assert isinstance(Helix(), Trajectory)


def test_templates_run_through_the_loop():
    # the controller template cancels gravity and the arm's elasticity: from rest it holds
    s = build_scenario(
        {
            "duration": 1.0,
            "initial": {"q1": 0.4, "q2": 0.3},
            "controller": {"class": "acms_fmu.control.controller_template:MyController"},
        }
    )
    rec, m = run_closed_loop(s, progress=False)
    assert m["status"] == "completed" and rec.k == 101
    tab = rec.table()
    drift = max(
        np.max(np.abs(tab[n] - x0)) for n, x0 in zip(("x", "y", "z", "roll", "pitch", "yaw", "ux", "uy"), s.initial_xi)
    )
    assert drift < 1e-6
    assert not np.any(tab["delta_x"]) and not np.any(tab["thrust_saturated"])  # optional fields: zero
    # the trajectory template, flown by the built-in controller
    s = build_scenario(
        {
            "duration": 2.0,
            "trajectory": {
                "class": "acms_fmu.control.trajectory_template:MyTrajectory",
                "options": {"height": 1.0, "rise_time": 4.0, "q1": 0.0},
            },
        }
    )
    rec, m = run_closed_loop(s, progress=False)
    tab = rec.table()
    assert m["status"] == "completed"
    assert tab["z_ref"][-1] == pytest.approx(0.5 * (1 - math.cos(math.pi * 2.0 / 4.0)))
    assert np.max(np.abs(tab["e_z"])) < 5e-3


def test_loading_errors_name_the_option_or_key(in_repo):
    cases = [
        ("nosuch.module:X", "no module 'nosuch'"),
        ("examples.pd_controller:Nope", "has no 'Nope'"),
        ("examples.pd_controller", 'must be "package.module:Class"'),
        ("plugin_controllers:NotAController", "is not a controller"),
        ("examples.pd_controller:BANDWIDTH", "not a class"),
    ]
    for spec, what in cases:
        with pytest.raises(ParameterError, match="--controller") as exc:
            load_controller_class(spec)
        assert what in str(exc.value)
        with pytest.raises(ParameterError, match="controller.class"):
            load_scenario("helix", [f"controller.class={spec}"])
    with pytest.raises(ParameterError, match="controller.options .*bogus"):
        load_scenario("helix", [f"controller.class={PD}", "controller.options.bogus=1"])
    with pytest.raises(ParameterError, match="trajectory.options is given without trajectory.class"):
        load_scenario("helix", ["trajectory.options.height=1"])
    with pytest.raises(ParameterError, match="trajectory.class"):
        load_scenario("helix", ["trajectory.class=acms_fmu.control.trajectory_template:Nope"])


def test_cli_refuses_a_missing_controller_by_option(in_repo, capsys, tmp_path):
    assert main(["simulate", "helix", "--controller", "examples.nothing:X", "--out", str(tmp_path)]) == 2
    assert "--controller = 'examples.nothing:X'" in capsys.readouterr().err


def test_a_result_of_the_wrong_shape_ends_the_run_naming_the_key():
    s = build_scenario({"duration": 0.1, "controller": {"class": "plugin_controllers:WrongLength"}})
    _, m = run_closed_loop(s, progress=False)
    assert m["status"] == "diverged"
    assert "controller.class" in m["reason"] and "7 thrusts" in m["reason"]


def test_scenario_shows_the_class_and_round_trips(in_repo, tmp_path, capsys):
    assert (
        main(["scenario", "helix", "--set", f"controller.class={PD}", "--set", "controller.options.damping_ratio=0.9"])
        == 0
    )
    text = capsys.readouterr().out
    assert f'class = "{PD}"' in text and "damping_ratio = 0.9" in text
    assert "bandwidth" not in text  # the built-in controller's keys do not apply
    (tmp_path / "s.toml").write_text(text)
    s = load_scenario(str(tmp_path / "s.toml"))
    assert s.controller_class == PD and s.controller_options == {"damping_ratio": 0.9}


def _window_errors(m: dict) -> tuple[float, float, float]:
    return max(m["position_max_m"]), max(m["attitude_max_rad"]), max(m["arm_max_rad"])


@pytest.fixture(scope="module")
def pd_in_process(tmp_path_factory):
    """acms simulate helix --controller examples.pd_controller:PDController (10 s)."""
    out = tmp_path_factory.mktemp("pd")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(ROOT)
        assert (
            main(
                [
                    "simulate",
                    "helix",
                    "--duration",
                    "10",
                    "--controller",
                    PD,
                    "--out",
                    str(out),
                    "--quiet",
                    "--no-replay",
                ]
            )
            == 0
        )
    return out


def test_pd_flies_the_helix_in_process(pd_in_process):
    m = json.loads((pd_in_process / "metrics.json").read_text())
    assert m["status"] == "completed" and m["controller"] == PD
    pos, att, arm = _window_errors(m)
    assert pos < POSITION_MAX_M and att < ATTITUDE_MAX_RAD and arm < ARM_MAX_RAD
    tab = read_csv(pd_in_process / "timeseries.csv")
    assert all(not np.any(tab[f"delta_{n}"]) for n in ("x", "yaw", "uy"))  # the PD has no adaptation
    for name in ("path3d", "states", "errors", "thrusts", "tensions"):
        assert (pd_in_process / f"{name}.png").is_file()
    # it tracks: after the transient the UAV is on the helix, 4 m from the start at times
    assert np.ptp(tab["y"][tab["t"] >= 5.0]) > 3.0


@pytest.fixture(scope="module")
def pd_fmu(tmp_path_factory):
    path = tmp_path_factory.mktemp("pdfmu") / "pd.fmu"
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(ROOT)
        assert main(["build-controller-fmu", PD, "--out", str(path)]) == 0
    return path


def test_pd_flies_the_helix_through_its_fmu(fmus, pd_fmu, pd_in_process, tmp_path):
    out = tmp_path / "cosim"
    assert (
        main(
            [
                "cosim",
                "helix",
                "--fmus",
                str(fmus),
                "--duration",
                "10",
                "--controller-fmu",
                str(pd_fmu),
                "--out",
                str(out),
                "--quiet",
                "--no-replay",
            ]
        )
        == 0
    )
    import zipfile

    with zipfile.ZipFile(pd_fmu) as z:  # the user's module travels in the FMU
        assert (
            z.read("resources/controller_module/pd_controller.py") == (ROOT / "examples/pd_controller.py").read_bytes()
        )
        assert 'canGetAndSetFMUstate="false"' in z.read("modelDescription.xml").decode()
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "completed" and m["mode"] == "fmu-gauss-seidel" and m["controller"] == "pd.fmu"
    pos, att, arm = _window_errors(m)
    assert pos < POSITION_MAX_M and att < ATTITUDE_MAX_RAD and arm < ARM_MAX_RAD
    # The same controller code and plant kernels in the same order (Gauss-Seidel is the
    # in-process loop's ordering): the runs differ by round-off only (measured: 3e-12 m,
    # 1e-12 N over the 30 s helix); 1e-9 leaves room for other compilers' summation order.
    fmu_tab, py_tab = read_csv(out / "timeseries.csv"), read_csv(pd_in_process / "timeseries.csv")
    assert len(fmu_tab["t"]) == len(py_tab["t"]) == 1001
    for name in ("x", "y", "z", "roll", "pitch", "yaw", "ux", "uy", "thrust_1", "thrust_8", "tension_1", "tension_3"):
        assert np.max(np.abs(fmu_tab[name] - py_tab[name])) < 1e-9, name
    # the system as run, with the user's controller in it, as an SSP
    from acms_fmu.cosim.ssp import read_ssp

    system = read_ssp(out / "ACMS.ssp", tmp_path / "ssp")
    assert system.components["controller"].name == "pd.fmu"
    assert "gains.adaptation" not in system.parameters["controller"]  # ACMSController's, not the PD's
    assert system.parameters["controller"]["nominal.uav.mass"] == ACMSParams().uav.mass


def test_the_ssp_written_by_the_run_runs_again(fmus, pd_fmu, tmp_path):
    first = tmp_path / "first"
    assert (
        main(
            [
                "cosim",
                "helix",
                "--fmus",
                str(fmus),
                "--duration",
                "0.5",
                "--controller-fmu",
                str(pd_fmu),
                "--out",
                str(first),
                "--quiet",
                "--no-replay",
            ]
        )
        == 0
    )
    again = tmp_path / "again"
    assert (
        main(["cosim", str(first / "ACMS.ssp"), "--duration", "0.5", "--out", str(again), "--quiet", "--no-replay"])
        == 0
    )
    a, b = read_csv(first / "timeseries.csv"), read_csv(again / "timeseries.csv")
    assert np.array_equal(a["x"], b["x"]) and np.array_equal(a["thrust_1"], b["thrust_1"])


def test_a_controller_fmu_without_the_interface_is_refused_naming_the_variable(fmus, capsys, tmp_path):
    assert (
        main(
            [
                "cosim",
                "helix",
                "--fmus",
                str(fmus),
                "--controller-fmu",
                str(fmus / "ACMSReference.fmu"),
                "--out",
                str(tmp_path),
            ]
        )
        == 1
    )
    assert "no input variable 'xi[1]'" in capsys.readouterr().err
    assert (
        main(
            [
                "cosim",
                "helix",
                "--fmus",
                str(fmus),
                "--controller-fmu",
                str(fmus / "ACMSPlant.fmu"),
                "--out",
                str(tmp_path),
            ]
        )
        == 1
    )
    assert "xi[1] is a Real output, not a Real input" in capsys.readouterr().err
    assert (
        main(
            [
                "cosim",
                "helix",
                "--fmus",
                str(fmus),
                "--controller-fmu",
                str(tmp_path / "none.fmu"),
                "--out",
                str(tmp_path),
            ]
        )
        == 1
    )
    assert "none.fmu: no such FMU" in capsys.readouterr().err


def test_cosim_refuses_classes_that_run_in_process_only(fmus, in_repo, capsys, tmp_path):
    assert main(["cosim", "helix", "--fmus", str(fmus), "--set", f"controller.class={PD}", "--out", str(tmp_path)]) == 2
    assert "acms build-controller-fmu examples.pd_controller:PDController" in capsys.readouterr().err
    assert (
        main(
            [
                "cosim",
                "helix",
                "--fmus",
                str(fmus),
                "--set",
                "trajectory.class=acms_fmu.control.trajectory_template:MyTrajectory",
                "--out",
                str(tmp_path),
            ]
        )
        == 2
    )
    assert "trajectory.class" in capsys.readouterr().err


def test_the_fmu_updates_a_stateful_controller_once_per_step(fmus, tmp_path):
    """Outputs are a direct feedthrough and doStep keeps the step's update: the state
    advances once per communication step, as in process (delta[1] counts the updates)."""
    fmu = tmp_path / "counting.fmu"
    assert main(["build-controller-fmu", COUNTING, "--out", str(fmu)]) == 0
    out = tmp_path / "cosim"
    assert (
        main(
            [
                "cosim",
                "helix",
                "--fmus",
                str(fmus),
                "--duration",
                "1",
                "--controller-fmu",
                str(fmu),
                "--out",
                str(out),
                "--quiet",
                "--no-replay",
            ]
        )
        == 0
    )
    tab = read_csv(out / "timeseries.csv")
    s = load_scenario("helix", ["duration=1", f"controller.class={COUNTING}"])
    rec, _ = run_closed_loop(s, progress=False)
    py = rec.table()
    assert np.array_equal(tab["delta_x"], np.arange(1, 102)) and np.array_equal(py["delta_x"], tab["delta_x"])
    assert np.allclose(tab["delta_y"], 0.01 * np.arange(1, 102), rtol=0, atol=1e-12)


def test_options_built_into_a_controller_fmu_fly_as_in_process(fmus, pd_fmu, pd_in_process, tmp_path, in_repo, capsys):
    """--option damping_ratio=0.5: the FMU builds the class with it and flies as acms
    simulate with controller.options.damping_ratio = 0.5."""
    fmu = tmp_path / "pd-soft.fmu"
    assert main(["build-controller-fmu", PD, "--out", str(fmu), "--option", "damping_ratio=0.5"]) == 0
    out = tmp_path / "cosim"
    assert (
        main(
            [
                "cosim",
                "helix",
                "--fmus",
                str(fmus),
                "--duration",
                "1",
                "--controller-fmu",
                str(fmu),
                "--out",
                str(out),
                "--quiet",
                "--no-replay",
            ]
        )
        == 0
    )
    rec, _ = run_closed_loop(
        load_scenario("helix", ["duration=1", f"controller.class={PD}", "controller.options.damping_ratio=0.5"]),
        progress=False,
    )
    fmu_tab, py_tab, default = read_csv(out / "timeseries.csv"), rec.table(), read_csv(pd_in_process / "timeseries.csv")
    for name in ("x", "z", "pitch", "ux", "thrust_1", "tension_1"):
        assert np.max(np.abs(fmu_tab[name] - py_tab[name])) < 1e-9, name
    assert np.max(np.abs(fmu_tab["thrust_1"] - default["thrust_1"][:101])) > 1e-3  # the option changed the law
    # the default-options FMU of the same model identifier, in this same process after it:
    # it runs its own entry module and options (Python would serve the first one's by name)
    again = tmp_path / "again"
    assert (
        main(
            [
                "cosim",
                "helix",
                "--fmus",
                str(fmus),
                "--duration",
                "1",
                "--controller-fmu",
                str(pd_fmu),
                "--out",
                str(again),
                "--quiet",
                "--no-replay",
            ]
        )
        == 0
    )
    assert np.max(np.abs(read_csv(again / "timeseries.csv")["thrust_1"] - default["thrust_1"][:101])) < 1e-9
    capsys.readouterr()
    assert main(["build-controller-fmu", PD, "--out", str(tmp_path / "bad.fmu"), "--option", "bogus=1"]) == 2
    assert "--option" in capsys.readouterr().err and not (tmp_path / "bad.fmu").exists()
    assert main(["build-controller-fmu", PD, "--out", str(tmp_path / "bad.fmu"), "--option", "damping_ratio"]) == 2
    assert "--option 'damping_ratio': expected key=value" in capsys.readouterr().err


def test_our_controller_fmu_swapped_in_by_hand_flies_as_the_default(fmus, tmp_path):
    """--controller-fmu with ACMSController.fmu itself: its gains.* and nominal.* parameters
    are set as the scenario says (an FMU gets the parameters it declares), so the run is
    the default one, row for row."""
    import json
    import shutil

    mine = tmp_path / "Mine.fmu"  # the same FMU under another name: the run must say it flew that file
    shutil.copyfile(fmus / "ACMSController.fmu", mine)
    runs, flown = {}, {}
    for label, extra in (("default", []), ("swapped", ["--controller-fmu", str(mine)])):
        out = tmp_path / label
        assert (
            main(
                [
                    "cosim",
                    "helix",
                    "--fmus",
                    str(fmus),
                    "--duration",
                    "1",
                    "--set",
                    "uncertainty.uav_mass_scale=1.2",
                    "--out",
                    str(out),
                    "--quiet",
                    "--no-replay",
                    *extra,
                ]
            )
            == 0
        )
        runs[label] = read_csv(out / "timeseries.csv")
        flown[label] = json.loads((out / "metrics.json").read_text())["controller"]
    assert flown == {"default": "ACMSController.fmu", "swapped": "Mine.fmu"}
    assert (tmp_path / "swapped" / "ACMS.ssp").is_file() and not (tmp_path / "default" / "ACMS.ssp").exists()
    deltas = [f"delta_{n}" for n in ("x", "y", "z", "roll", "pitch", "yaw", "ux", "uy")]
    for name in ("x", "z", "thrust_1", "tension_2", *deltas):
        assert np.array_equal(runs["default"][name], runs["swapped"][name]), name
    assert max(np.max(np.abs(runs["default"][n])) for n in deltas) > 0  # the adaptation ran in both


def test_build_controller_fmu_refuses_a_class_that_fails(capsys, tmp_path):
    assert main(["build-controller-fmu", "plugin_controllers:WrongLength", "--out", str(tmp_path / "w.fmu")]) == 2
    assert "CONTROLLER: update() returned 7 thrusts" in capsys.readouterr().err
    assert main(["build-controller-fmu", "plugin_controllers:NotAController", "--out", str(tmp_path / "n.fmu")]) == 2
    assert "CONTROLLER = 'plugin_controllers:NotAController'" in capsys.readouterr().err
    # a NaN result built an FMU; an update that exits built nothing with status 0
    assert main(["build-controller-fmu", "plugin_controllers:ReturnsNaN", "--out", str(tmp_path / "nan.fmu")]) == 2
    assert "must be finite numbers" in capsys.readouterr().err
    assert main(["build-controller-fmu", "plugin_controllers:Exits", "--out", str(tmp_path / "exit.fmu")]) == 2
    assert "raised SystemExit" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_the_pd_fmu_runs_in_a_c_host_as_in_fmpy(host, pd_fmu, tmp_path):
    """No Python in the host process (tests/test_fmu_c_host.py's host): the FMU starts its
    own interpreter and runs the bundled module; its outputs are fmpy's."""
    import zipfile

    fmu_dir = tmp_path / "pd"
    with zipfile.ZipFile(pd_fmu) as z:
        z.extractall(fmu_dir)
    xi = [0.1, -0.2, 0.9, 0.05, -0.04, 0.3, 0.2, -0.1]
    sets = {f"xi[{i + 1}]": v for i, v in enumerate(xi)} | {"xi_d[3]": 1.0, "xi_dot[1]": 0.3, "xi_d_ddot[2]": 0.1}
    gets = [f"thrust[{i}]" for i in range(1, 9)] + [f"tension[{i}]" for i in (1, 2, 3)]
    r = run_in_c_host(host, fmu_dir, sets, gets, steps=25)
    assert r.returncode == 0, r.log
    want = run_in_fmpy(fmu_dir, sets, gets, steps=25)
    got, want = np.array([r.values[n] for n in gets]), np.array([want[n] for n in gets])
    assert np.any(np.abs(want) > 1e-3)  # the comparison is not between zeros
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_without_acms_fmu_installed_the_module_imports_the_fmus_runtime(host, pd_fmu, tmp_path):
    """The build's Python minus the installed acms_fmu: the bundled module's
    ``import acms_fmu...`` resolves to the runtime the FMU carries, and the outputs are
    those of the FMU with acms_fmu installed."""
    import zipfile

    from acms_fmu.fmu import bootstrap

    fmu_dir = tmp_path / "pd"
    with zipfile.ZipFile(pd_fmu) as z:
        z.extractall(fmu_dir)
    sets = {"xi[1]": 0.1, "xi[7]": 0.2, "xi_d[3]": 1.0}
    gets = [f"thrust[{i}]" for i in range(1, 9)] + [f"tension[{i}]" for i in (1, 2, 3)]
    with_package = run_in_c_host(host, fmu_dir, sets, gets, steps=5)
    env_file = fmu_dir / "resources" / bootstrap.PYTHON_ENV_FILE
    record = bootstrap.parse_record(env_file.read_text())
    # a site directory whose .pth lists the build's site-packages: their packages import,
    # but their own .pth files (the editable install's finder of acms_fmu) are not run
    bare = tmp_path / "site-packages"
    bare.mkdir()
    (bare / "build-site-packages.pth").write_text("".join(f"{site}\n" for site in record["site_packages"]))
    record["site_packages"] = [str(bare)]
    env_file.write_text(bootstrap.format_record(record))
    without = run_in_c_host(host, fmu_dir, sets, gets, steps=5)
    assert with_package.returncode == 0 and without.returncode == 0, without.log
    assert with_package.values == without.values and any(v > 1.0 for v in without.values.values())
    assert f"its acms_fmu: {ROOT / 'acms_fmu'})" in with_package.log
    digest = bootstrap.runtime_hash(ROOT / "acms_fmu")
    assert f"acms_fmu_{digest})" in without.log, without.log  # the FMU's own runtime, under that name
