"""The FMUs through real importers: fmpy (validation, simulate_fmu, FMU2Slave), libcosim and ecospy."""

import math
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from acms_fmu import ACMSModel, IntegratorSettings, Plant
from acms_fmu.cosim.master import Master
from acms_fmu.cosim.run import run_cosim
from acms_fmu.cosim.system import scenario_system
from acms_fmu.packaging.build import build_fmus
from acms_fmu.sim.scenario import load_scenario
from acms_fmu.sim.simulate import run_closed_loop, state_history
from acms_fmu.cosim.ssp import read_ssp

NAMES = ("ACMSPlant", "ACMSController", "ACMSReference")
ROOT = Path(__file__).resolve().parents[1]
FMI2_ERROR = 3


class Slave:
    """One FMU instance driven through fmpy's FMU2Slave, with raw status codes and logs."""

    def __init__(self, path, name="x", params=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.dir = extract(str(path))
        self.fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self.dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        self.messages = []
        m = Master.__new__(Master)  # reuse the master's logger callbacks
        m.messages = self.messages
        self._cb = m._callbacks()
        self.fmu.instantiate(loggingOn=True, callbacks=self._cb)
        self.fmu.setupExperiment(startTime=0.0)
        for k, v in (params or {}).items():
            if isinstance(v, bool):
                self.fmu.setBoolean([self.vr[k]], [v])
            elif isinstance(v, int):
                self.fmu.setInteger([self.vr[k]], [v])
            else:
                self.fmu.setReal([self.vr[k]], [v])
        self.fmu.enterInitializationMode()
        # raw status: fmi2Error (3) when the parameters are refused (packaging/fmi2_shim.c)
        self.init_status = self.fmu.dll.fmi2ExitInitializationMode(self.fmu.component)
        self.t = 0.0

    def set(self, **values):
        for k, v in values.items():
            names = [f"{k}[{i + 1}]" for i in range(len(v))] if isinstance(v, (list, tuple, np.ndarray)) else [k]
            vals = list(v) if isinstance(v, (list, tuple, np.ndarray)) else [v]
            self.fmu.setReal([self.vr[n] for n in names], vals)

    def get(self, name, n=None):
        names = [f"{name}[{i + 1}]" for i in range(n)] if n else [name]
        return np.array(self.fmu.getReal([self.vr[x] for x in names]))

    def step(self, h=0.01) -> int:
        status = self.fmu.dll.fmi2DoStep(self.fmu.component, self.t, h, 1)
        if status == 0:
            self.t += h
        return status

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def test_fmus_validate_clean_and_carry_what_users_expect(fmus):
    from fmpy.validation import validate_fmu

    for name in NAMES:
        path = fmus / f"{name}.fmu"
        assert validate_fmu(str(path)) == []
        with zipfile.ZipFile(path) as z:
            files = set(z.namelist())
            root = ET.fromstring(z.read("modelDescription.xml"))
        assert {"model.png", "documentation/index.html", "modelDescription.xml"} <= files
        assert root.get("variableNamingConvention") == "structured"
        cs = root.find("CoSimulation")
        assert cs.get("canGetAndSetFMUstate") == "true" and cs.get("canSerializeFMUstate") == "true"
        assert root.find("DefaultExperiment") is not None
        units = {u.get("name") for u in root.iter("Unit")}
        for sv in root.iter("ScalarVariable"):
            assert sv.get("description"), sv.get("name")
            real = sv.find("Real")
            if real is not None:
                assert real.get("unit") in units, sv.get("name")  # every physical variable has a unit
            if sv.get("causality") in ("input", "parameter"):
                assert list(sv)[0].get("start") is not None, sv.get("name")


def test_build_is_reproducible(fmus, tmp_path):
    build_fmus(tmp_path)
    for name in NAMES + ("ACMS",):
        ext = ".ssp" if name == "ACMS" else ".fmu"
        for sub in (".", "fmi3"):  # the FMI 2.0 FMUs and their FMI 3.0 twins
            assert (tmp_path / sub / f"{name}{ext}").read_bytes() == (fmus / sub / f"{name}{ext}").read_bytes(), (
                f"{sub}/{name}"
            )


def test_simulate_fmu_with_input_table_matches_the_plant(fmus):
    from fmpy import simulate_fmu

    n = 8
    hover = ACMSModel().total_mass * 9.80665 / (n * math.cos(math.radians(25)))
    dtype = [("time", float)] + [(f"thrust[{i}]", float) for i in range(1, n + 1)] + [("tension[1]", float)]
    # a step of tendon 1 at 0.5 s: fmpy's input tables mark a discontinuity by a repeated time
    rows = [(tt, *([hover] * n), f) for tt, f in ((0.0, 0.0), (0.5, 0.0), (0.5, 3.0), (1.0, 3.0))]
    signals = np.array(rows, dtype=dtype)
    res = simulate_fmu(
        str(fmus / "ACMSPlant.fmu"),
        stop_time=1.0,
        output_interval=0.01,
        input=signals,
        output=["position[3]", "arm.q1", "xi[7]", "energy"],
    )
    assert abs(res["position[3]"][-1]) < 1e-3  # hover thrust holds the altitude
    assert res["arm.q1"][-1] > 0.1  # tendon 1 bends the arm from 0.5 s
    # the same inputs held on the in-process plant
    plant = Plant(ACMSModel(), integrator=IntegratorSettings())
    ux = [plant.xi[6]]
    for k in range(100):
        tension = 3.0 if k * 0.01 >= 0.5 - 1e-12 else 0.0
        plant.step(0.01, thrusts=[hover] * n, tensions=[tension, 0, 0])
        ux.append(plant.xi[6])
    np.testing.assert_allclose(res["xi[7]"], ux, atol=1e-12)


def test_example_script_runs(fmus, tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "simulate_plant.py"),
            str(fmus / "ACMSPlant.fmu"),
            "--out",
            str(tmp_path / "plant.png"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "final altitude" in r.stdout
    assert (tmp_path / "plant.png").read_bytes()[:4] == b"\x89PNG"


def test_closed_loop_of_fmus_equals_in_process(fmus):
    sc = load_scenario("helix", ["duration=8"])
    rec_fmu, m_fmu = run_cosim(scenario_system(sc, fmus), 0.01, 5.0)
    rec, m = run_closed_loop(sc, progress=False)
    assert np.max(np.abs(state_history(rec_fmu) - state_history(rec))) < 1e-6
    assert m_fmu["mode"] == "fmu-gauss-seidel"
    assert max(m_fmu["position_rms_m"]) < 0.05


def test_closed_loop_of_fmus_in_turbulence_flies_as_in_process(fmus):
    """Issue 21's flight: the shipped helix-turbulence (20 ms rotor lag, drag, 3 m/s Dryden
    turbulence on a 2 m/s wind) through the three FMUs (the master sets the plant's wind
    inputs each step), all 30 s: it flies, to the millimetres of the calm helix, and as in
    process (measured: equal to 1e-14)."""
    sc = load_scenario("helix-turbulence")
    rec_fmu, m_fmu = run_cosim(scenario_system(sc, fmus), 0.01, sc.transient)
    rec, m = run_closed_loop(sc, progress=False)
    assert m_fmu["status"] == m["status"] == "completed"
    assert np.max(np.abs(state_history(rec_fmu) - state_history(rec))) < 1e-6
    assert max(m_fmu["position_rms_m"]) < 0.01  # measured 2.9 mm
    calm, _ = run_closed_loop(load_scenario("helix", ["duration=4"]), progress=False)
    assert np.max(np.abs(state_history(rec)[:400] - state_history(calm)[:400])) > 1e-3  # the wind did push


def test_bridge_plant_flies_in_the_wind_it_is_given(fmus):
    """The bridge's plant (bridge --wind): the wind of each step reaches the plant FMU's
    inputs, as Plant.step(wind=) takes it."""
    from acms_fmu.model.wind import WindField, WindSettings
    from bridge.plant_host import FMUPlant, bridge_plant_parameters

    params = ACMSModel().params.replace(**{"uav.frontal_area": [0.04, 0.04, 0.12]})
    settings = WindSettings(mean=(4.0, 0.0, 0.0), turbulence_intensity=1.0)
    host = FMUPlant(fmus / "ACMSPlant.fmu", 0.01, bridge_plant_parameters(params, False), wind=settings)
    plant = Plant(ACMSModel(params))  # the bridge plant's internal step: the default, as here
    wind = WindField(settings, 0.01)
    thrusts = np.full(8, 4.0)
    for k in range(30):
        assert host.step(thrusts, np.zeros(3))
        plant.step(0.01, thrusts=thrusts, wind=wind.at(k))
    np.testing.assert_array_equal(host.xi_dot, plant.xi_dot)
    assert host.velocity[0] > 0.01  # blown downwind
    host.close()


def _importer_available(name: str) -> bool:
    probe = {"libcosim": "import libcosimpy.CosimExecution", "ecospy": "import ecospy; ecospy.EcosLib"}[name]
    return subprocess.run([sys.executable, "-c", probe], capture_output=True, timeout=60).returncode == 0


@pytest.mark.parametrize("importer", ["libcosim", "ecospy"])
def test_other_importers_run_the_ssp_like_the_fmpy_master(fmus, tmp_path, importer):
    """libcosim (OSP) and ecos are C++ engines: they read the SSP, apply its parameter
    bindings and step Jacobi-style; the fmpy master's Jacobi ordering must agree."""
    if importer == "ecospy" and not _importer_available("ecospy"):
        pytest.skip("ecospy needs the Debian package libtbb12")
    steps = 200
    out = tmp_path / "states.npy"
    r = subprocess.run(
        [
            sys.executable,
            str(Path(__file__).parent / "importers.py"),
            importer,
            str(fmus / "ACMS.ssp"),
            "--steps",
            str(steps),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    other = np.load(out)
    with tempfile.TemporaryDirectory() as d:
        system = read_ssp(fmus / "ACMS.ssp", Path(d))
        fm = state_history(run_cosim(system, 0.01, 0.0, ordering="jacobi", duration=steps * 0.01)[0])
    assert np.max(np.abs(other - fm[1 : steps + 1])) < 1e-6
    # the SSP's parameter bindings were applied: the arm starts at q1 = q2 = pi/18, not straight
    assert other[0, 6] == pytest.approx(math.pi / 18 * math.cos(math.pi / 18), abs=0.02)


def test_two_plant_instances_stay_independent(fmus):
    a = Slave(fmus / "ACMSPlant.fmu", "a", {"initial.xi[7]": 0.4})
    b = Slave(fmus / "ACMSPlant.fmu", "b", {"initial.xi[3]": 5.0})
    ref_a = Plant(ACMSModel(), np.array([0, 0, 0, 0, 0, 0, 0.4, 0]))
    ref_b = Plant(ACMSModel(), np.array([0, 0, 5.0, 0, 0, 0, 0, 0]))
    a.set(thrust=[5.0] * 8, tension=[1.0, 0, 0])
    b.set(thrust=[4.0] * 8)
    for _ in range(50):
        assert a.step() == 0 and b.step() == 0
        ref_a.step(0.01, thrusts=[5.0] * 8, tensions=[1.0, 0, 0])
        ref_b.step(0.01, thrusts=[4.0] * 8, tensions=[0, 0, 0])
    np.testing.assert_allclose(a.get("xi", 8), ref_a.xi, atol=1e-12)
    np.testing.assert_allclose(b.get("xi", 8), ref_b.xi, atol=1e-12)
    a.close()
    b.close()


def test_fmu_state_restores_the_run_exactly(fmus):
    s = Slave(fmus / "ACMSPlant.fmu", "s", {"initial.xi[7]": 0.3, "integrator.method": 1})
    s.set(thrust=[5.2] * 8, tension=[2.0, 0.5, 0])
    for _ in range(30):
        s.step()
    outputs = lambda sl: np.concatenate(
        [sl.get("xi", 8), sl.get("arm.tip_position", 3), sl.get("imu.specific_force", 3), sl.get("energy")]
    )
    at_save = outputs(s)
    state = s.fmu.getFMUstate()
    blob = s.fmu.serializeFMUstate(state)
    t_mid = s.t
    for _ in range(40):
        s.step()
    first = s.get("xi", 8), s.get("xi_dot", 8), s.get("energy")
    s.fmu.setFMUstate(state)
    np.testing.assert_array_equal(outputs(s), at_save)  # the outputs are those of the restored state
    s.t = t_mid
    for _ in range(40):
        s.step()
    np.testing.assert_array_equal(s.get("xi", 8), first[0])
    np.testing.assert_array_equal(s.get("xi_dot", 8), first[1])
    np.testing.assert_array_equal(s.get("energy"), first[2])
    # serialized into a fresh instance
    other = Slave(fmus / "ACMSPlant.fmu", "o")
    other.fmu.setFMUstate(other.fmu.deSerializeFMUstate(blob))
    np.testing.assert_array_equal(outputs(other), at_save)
    other.t = t_mid
    for _ in range(40):
        other.step()
    np.testing.assert_array_equal(other.get("xi", 8), first[0])
    s.close()
    other.close()


def test_plant_fmu_with_rotor_lag_drag_and_wind_is_the_plant_and_restores(fmus):
    """The plant FMU with a rotor lag, rotor inertia and drag, driven by its wind inputs, steps
    as the in-process Plant (bit for bit), and its FMU state carries the rotors' speeds."""
    world = {
        "rotors.time_constant": 0.02,
        "rotors.inertia": 1e-4,
        "uav.frontal_area[1]": 0.04,
        "uav.frontal_area[2]": 0.04,
        "uav.frontal_area[3]": 0.12,
        "arm.drag_coefficient": 1.2,
        "rotors.drag_coefficient": 1.2e-4,
    }
    s = Slave(fmus / "ACMSPlant.fmu", "w", world)
    params = ACMSModel().params.replace(
        **{
            "rotors.time_constant": 0.02,
            "rotors.inertia": 1e-4,
            "uav.frontal_area": [0.04, 0.04, 0.12],
            "arm.drag_coefficient": 1.2,
            "rotors.drag_coefficient": 1.2e-4,
        }
    )
    plant = Plant(ACMSModel(params))
    thrusts, wind = np.linspace(4.0, 6.0, 8), np.array([3.0, -1.0, 0.5])
    s.set(thrust=thrusts, wind=wind)
    for k in range(20):
        assert s.step() == 0
        plant.step(0.01, thrusts=thrusts * (1.2 if k >= 10 else 1.0), wind=wind)
        if k == 9:
            s.set(thrust=thrusts * 1.2)
    np.testing.assert_array_equal(s.get("xi", 8), plant.xi)
    np.testing.assert_array_equal(s.get("xi_dot", 8), plant.xi_dot)
    state, t_saved = s.fmu.getFMUstate(), s.t
    for _ in range(10):
        s.step()
    after = s.get("xi_dot", 8)
    s.fmu.setFMUstate(state)
    s.t = t_saved
    for _ in range(10):
        s.step()
    np.testing.assert_array_equal(s.get("xi_dot", 8), after)  # the rotors' speeds came back too
    s.close()


def test_controller_state_restores_adaptation(fmus):
    c = Slave(fmus / "ACMSController.fmu", "c")
    xi = np.array([0.1, -0.2, 0.3, 0.05, 0, 0, 0.2, 0.1])
    c.set(xi=xi, xi_d=np.zeros(8))
    for _ in range(20):
        assert c.step() == 0
    state, t_saved = c.fmu.getFMUstate(), c.t
    for _ in range(20):
        assert c.step() == 0
    after = c.get("delta", 8)
    c.fmu.setFMUstate(state)
    c.t = t_saved  # the state's time: the next step starts there
    for _ in range(20):
        assert c.step() == 0
    np.testing.assert_array_equal(c.get("delta", 8), after)
    assert np.any(after != 0)
    c.close()


@pytest.mark.parametrize(
    "bad",
    [
        {"thrust": [math.nan] + [5.0] * 7},
        {"thrust": [20.0] * 8},
        {"tension": [-1.0, 0, 0]},
        {"tip_force": [math.inf, 0, 0]},
        {"force": [0, 1e308, 0]},
        {"wind": [0, 0, math.nan]},
        {"wind": [400.0, 0, 0]},
    ],
)
def test_bad_plant_input_is_refused_and_state_kept(fmus, bad):
    s = Slave(fmus / "ACMSPlant.fmu", "bad")
    s.set(thrust=[5.0] * 8)
    assert s.step() == 0
    before = s.get("xi_dot", 8)
    s.set(**bad)
    assert s.step() == 2  # fmi2Discard
    np.testing.assert_array_equal(s.get("xi_dot", 8), before)
    name = next(iter(bad))
    assert any(name in m and "refused" in m for m in s.messages), s.messages
    s.set(thrust=[5.0] * 8, tension=[0, 0, 0], tip_force=[0, 0, 0], force=[0, 0, 0], wind=[0, 0, 0])
    assert s.step() == 0  # recovers
    s.close()


def test_bad_controller_input_is_refused(fmus):
    c = Slave(fmus / "ACMSController.fmu", "cbad")
    c.set(xi=[math.nan] + [0.0] * 7)
    assert c.step() == 2
    assert any("xi" in m and "non-finite" in m for m in c.messages)
    c.close()


@pytest.mark.parametrize(
    "fmu, params, name",
    [
        ("ACMSPlant", {"uav.mass": -1.0}, "uav.mass"),
        ("ACMSPlant", {"rotors.cant_deg": 95.0}, "rotors.cant_deg"),
        ("ACMSPlant", {"integrator.method": 7}, "integrator.method"),
        ("ACMSPlant", {"uav.inertia[3]": 0.2}, "uav.inertia"),  # Izz > Ixx + Iyy: not a rigid body
        ("ACMSController", {"nominal.arm.length": 0.0}, "arm.length"),
        ("ACMSController", {"nominal.uav.inertia[1]": 0.3}, "uav.inertia"),
        ("ACMSReference", {"kind": 9}, "kind"),
    ],
)
def test_invalid_parameters_are_refused_at_initialization(fmus, fmu, params, name):
    s = Slave(fmus / f"{fmu}.fmu", "p", params)
    assert s.init_status == FMI2_ERROR  # the FMI 2.0 layer (packaging/fmi2_shim.c): an error, not Fatal
    assert any("initialization refused" in m and name in m for m in s.messages), s.messages
    assert s.step() != 0  # and it never steps
    s.close()


def test_cosim_cli_runs_the_ssp(fmus, tmp_path, capsys):
    from acms_fmu.cli import main

    assert main(["cosim", str(fmus / "ACMS.ssp"), "--duration", "6", "--out", str(tmp_path), "--quiet"]) == 0
    assert "fmu-gauss-seidel" in capsys.readouterr().out
    assert (tmp_path / "metrics.json").is_file() and (tmp_path / "states.png").is_file()


def test_plant_fmu_ground_parameter(fmus):
    """With environment.ground on, the plant FMU rests on its gear and its IMU reads g."""
    s = Slave(fmus / "ACMSPlant.fmu", "g", {"environment.ground": True, "initial.xi[3]": 0.6})
    s.set(thrust=[0.0] * 8)
    for _ in range(200):
        assert s.step() == 0
    assert s.get("imu.specific_force", 3)[2] == pytest.approx(9.80665, abs=1e-3)  # FLU: up
    assert abs(s.get("velocity", 3)[2]) < 1e-4
    s.close()


def _instantiate_in_a_fresh_process(fmu: Path, cache: Path, initialize: bool = False) -> None:
    """fmpy instantiates ``fmu`` (and initializes it) in a new process with ACMS_FMU_CACHE=cache."""
    import os

    init = (
        "s.setupExperiment(startTime=0.0); s.enterInitializationMode(); s.exitInitializationMode(); s.terminate(); "
        if initialize
        else ""
    )
    probe = (
        "import sys; from fmpy import extract, read_model_description; from fmpy.fmi2 import FMU2Slave; "
        "p = sys.argv[1]; md = read_model_description(p); "
        "s = FMU2Slave(guid=md.guid, unzipDirectory=extract(p), "
        "modelIdentifier=md.coSimulation.modelIdentifier, instanceName='x'); "
        f"s.instantiate(); {init}s.freeInstance(); print('ok')"
    )
    r = subprocess.run(
        [sys.executable, "-c", probe, str(fmu)],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "ACMS_FMU_CACHE": str(cache)},
    )
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr


def test_staged_bundles_of_other_versions_are_pruned(fmus, tmp_path):
    # an FMU loaded by a host without acms_fmu stages its bundle under ACMS_FMU_CACHE and
    # removes other versions' bundles unused for 30 days; anything else there is left alone
    import os
    import time

    cache = tmp_path / "cache"
    old, recent, foreign = cache / "0123456789abcdef", cache / "fedcba9876543210", cache / "notes"
    for d in (old, recent, foreign):
        (d / "acms_fmu").mkdir(parents=True)
    long_ago = time.time() - 40 * 86400
    for d in (old, foreign):
        os.utime(d, (long_ago, long_ago))
    _instantiate_in_a_fresh_process(fmus / "ACMSReference.fmu", cache)
    assert not old.exists() and recent.exists() and foreign.exists()
    staged = [d for d in cache.iterdir() if d not in (recent, foreign)]
    assert len(staged) == 1 and (staged[0] / f"acms_fmu_{staged[0].name}" / "__init__.py").is_file()


def test_a_first_instantiation_loads_the_kernels_the_fmu_ships(fmus, tmp_path):
    # the build compiled the kernels (packaging/build.py, ship_compiled_code): with an empty
    # cache the plant's first instantiation and initialization stage them with the sources
    # and numba loads them: it writes no compiled file and no index entry of its own
    cache = tmp_path / "cache"
    _instantiate_in_a_fresh_process(fmus / "ACMSPlant.fmu", cache, initialize=True)
    with zipfile.ZipFile(fmus / "ACMSPlant.fmu") as z:
        shipped = {n.split("/", 1)[1]: z.read(n) for n in z.namelist() if "/__pycache__/" in n}
    (staged,) = [d for d in cache.iterdir() if d.is_dir()]
    found = {
        p.relative_to(staged).as_posix(): p.read_bytes()
        for p in staged.rglob("__pycache__/*")
        if p.suffix in (".nbi", ".nbc")
    }
    assert found and found == {k: v for k, v in shipped.items() if k.endswith((".nbi", ".nbc"))}


def test_watched_variables_follow_every_exchange(fmus):
    sc = load_scenario("helix", ["duration=1"])
    with Master(scenario_system(sc, fmus), 0.01) as m:
        view = m.watch("plant", ["xi[3]", "energy"])  # rides with plant -> controller
        own = m.port("plant", ["xi[3]", "energy"])
        for _ in range(5):
            m.exchange()
            np.testing.assert_array_equal(view, own.array())
            m.do_step()
        with pytest.raises(ValueError, match="already watched"):
            m.watch("plant", ["xi[1]"])


def test_the_runtime_files_hold_every_module_they_import_at_module_level():
    # a runtime module importing a package module the bundle lacks fails only inside the FMU
    # (ImportError at fmi2Instantiate), never in the tree: every relative import at module
    # level must name a runtime file (imports inside functions may reach build-time modules)
    import ast
    from acms_fmu.fmu import bootstrap
    from acms_fmu.packaging.build import PACKAGE_DIR

    runtime = set(bootstrap.RUNTIME_FILES)
    missing = {}
    for rel in runtime:
        tree = ast.parse((PACKAGE_DIR / rel).read_text())
        here = Path(rel).parent
        for node in tree.body:
            if not (isinstance(node, ast.ImportFrom) and node.level):
                continue
            base = here
            for _ in range(node.level - 1):
                base = base.parent
            stem = base / (node.module or "").replace(".", "/") if node.module else base
            names = [stem] if node.module else [base / a.name for a in node.names]
            for target in names:
                candidates = {f"{target}.py".lstrip("./"), f"{target}/__init__.py".lstrip("./")}
                on_disk = [c for c in candidates if (PACKAGE_DIR / c).is_file()]
                if on_disk and not set(on_disk) & runtime:
                    missing.setdefault(rel, []).append(on_disk[0])
    assert not missing, f"runtime files import modules the FMU bundle lacks: {missing}"


def test_the_bundle_holds_the_runtime_only_and_its_hash_covers_only_that(fmus, tmp_path):
    import shutil
    import zipfile
    from acms_fmu.fmu import bootstrap
    from acms_fmu.packaging.build import COMPILED_FILES, PACKAGE_DIR, source_hash

    digest = source_hash()
    package = bootstrap.bundle_package(digest)
    with zipfile.ZipFile(fmus / "ACMSPlant.fmu") as z:
        bundled = sorted(
            n.split(f"resources/{package}/", 1)[1]
            for n in z.namelist()
            if n.startswith(f"resources/{package}/") and "/__pycache__/" not in n
        )
        compiled = [n for n in z.namelist() if "/__pycache__/" in n]
    assert bundled == sorted(bootstrap.RUNTIME_FILES)
    assert compiled and all(n.endswith(COMPILED_FILES) for n in compiled)  # numba's cache only (build.py)
    assert not {
        "cli/__init__.py",
        "cosim/master.py",
        "cosim/run.py",
        "cosim/system.py",
        "cosim/ports.py",
        "sim/report.py",
        "packaging/build.py",
        "cosim/ssp.py",
    } & set(bundled)
    copy = tmp_path / "acms_fmu"
    shutil.copytree(PACKAGE_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    (copy / "cli" / "__init__.py").write_text("# not part of the runtime\n")
    assert bootstrap.runtime_hash(copy) == digest
    with open(copy / "model" / "params.py", "a") as f:
        f.write("# part of the runtime\n")
    assert bootstrap.runtime_hash(copy) != digest
