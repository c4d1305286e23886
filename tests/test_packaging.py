"""The package as a user installs it: ``pip install .`` (not editable) into a fresh virtual
environment, used from a directory outside the source tree.

The installed copy carries one changed comment in a runtime module, so that its FMUs'
bundled sources differ from this checkout's: an FMU built there and loaded in this
checkout's Python (which has its own acms_fmu imported) must run its own bundle.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from acms_fmu.packaging.build import source_hash

REPO = Path(__file__).resolve().parents[1]
MARK = "\n# built by tests/test_packaging.py: the installed sources differ from the checkout's\n"


def clean_env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    return env | extra


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(the fresh environment's bin directory, a working directory outside the tree, the cache)."""
    root = tmp_path_factory.mktemp("fresh")
    src = root / "src"
    shutil.copytree(
        REPO,
        src,
        ignore=shutil.ignore_patterns(
            ".git",
            ".venv*",
            "out",
            "fmus",
            "docs",
            "tests",
            "benchmarks",
            "build",
            "*.egg-info",
            "__pycache__",
            ".pytest_cache",
            ".hypothesis",
        ),
    )
    with open(src / "acms_fmu" / "model" / "params.py", "a") as f:
        f.write(MARK)
    venv = root / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    # --no-compile: byte-compiling scipy and numba's sources took half the install's time;
    # Python compiles what it imports anyway
    r = subprocess.run(
        [
            str(venv / "bin" / "python"),
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "--no-compile",
            str(src),
        ],
        capture_output=True,
        text=True,
        timeout=900,
        env=clean_env(),
    )
    assert r.returncode == 0, r.stdout + r.stderr
    shutil.rmtree(src)  # nothing can come from the sources any more
    work = root / "work"
    work.mkdir()
    return venv / "bin", work, root / "cache"


def source_packages() -> list[str]:
    """Every package of the checkout, by import name (bridge/ is acms_fmu.bridge, examples/
    acms_fmu.examples)."""
    names = ["acms_fmu.examples"]
    for init in sorted((REPO / "acms_fmu").rglob("__init__.py")) + sorted((REPO / "bridge").rglob("__init__.py")):
        rel = init.parent.relative_to(REPO).parts
        names.append(".".join(("acms_fmu",) + rel if rel[0] == "bridge" else rel))
    return sorted(names)


def test_the_wheel_holds_every_subpackage(installed):
    bin_dir, work, _ = installed
    probe = (
        "import importlib, json, sys, pathlib, acms_fmu; "
        "names = json.loads(sys.argv[1]); mods = [importlib.import_module(n) for n in names]; "
        "import acms_fmu.packaging.build, acms_fmu.fmu.bootstrap, acms_fmu.bridge.px4, acms_fmu.bridge.gcs; "
        "print(json.dumps([[m.__file__ for m in mods], sorted(p.name for p in "
        "pathlib.Path(acms_fmu.__file__).parent.joinpath('sim', 'scenarios').glob('*.toml'))]))"
    )
    packages = source_packages()
    assert {"acms_fmu.model", "acms_fmu.bridge", "acms_fmu.fmu"} <= set(packages)
    r = subprocess.run(
        [str(bin_dir / "python"), "-c", probe, json.dumps(packages)],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=120,
        env=clean_env(),
    )
    assert r.returncode == 0, r.stderr
    where, scenarios = json.loads(r.stdout)
    assert all("site-packages" in w and str(REPO) not in w for w in where), where
    assert scenarios == sorted(p.name for p in (REPO / "acms_fmu" / "sim" / "scenarios").glob("*.toml"))  # every one


def test_acms_builds_the_fmus_and_flies_the_helix_outside_the_tree(installed):
    bin_dir, work, cache = installed
    env = clean_env(ACMS_FMU_CACHE=str(cache))
    # (build-fmus compiles the kernels it ships: numba's cold compile is the build's now)
    r = subprocess.run(
        [str(bin_dir / "acms"), "build-fmus", "--out", "fmus"],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert {p.name for p in (work / "fmus").iterdir()} >= {
        "ACMSPlant.fmu",
        "ACMSController.fmu",
        "ACMSReference.fmu",
        "ACMS.ssp",
    }
    # the FMI 2.0 layer's source came with the wheel and was compiled in (not the fallback)
    with zipfile.ZipFile(work / "fmus" / "ACMSPlant.fmu") as z:
        assert "binaries/linux64/pythonfmu-export.so" in z.namelist()
    assert "no C compiler" not in r.stderr and "C compiler" not in r.stderr
    # and so did the FMI 3.0 layer's: the FMI 3.0 twins are there
    assert {p.name for p in (work / "fmus" / "fmi3").iterdir()} >= {"ACMSPlant.fmu", "ACMS.ssp"}
    r = subprocess.run(
        [str(bin_dir / "acms"), "cosim", "helix", "--fmus", "fmus", "--duration", "1", "--out", "out"],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    metrics = json.loads((work / "out" / "metrics.json").read_text())
    assert metrics  # the run wrote its results
    # the replay page's template and vendored three.js came with the wheel (package data)
    assert "three.js authors" in (work / "out" / "replay.html").read_text().lower()


def test_an_fmu_built_there_runs_its_own_bundle_beside_this_checkouts_acms_fmu(installed):
    bin_dir, work, cache = installed
    fmu = work / "fmus" / "ACMSReference.fmu"
    if not fmu.exists():
        r = subprocess.run(
            [str(bin_dir / "acms"), "build-fmus", "--out", "fmus"],
            cwd=work,
            capture_output=True,
            text=True,
            timeout=600,
            env=clean_env(ACMS_FMU_CACHE=str(cache)),
        )
        assert r.returncode == 0, r.stderr
    # this checkout's Python, with this checkout's acms_fmu imported, hosts the FMU
    probe = f"""
import json, sys
import acms_fmu
from acms_fmu.cosim.master import Master
from acms_fmu.cosim.system import System
m = Master(System({{"ref": {str(fmu)!r}}}, [], {{}}, 0.0, 1.0, "probe"), 0.01)
for _ in range(10):
    m.do_step()
out = m.port("ref", ["xi_d[1]", "xi_d[3]"]).array().tolist()
m.close()
print(json.dumps({{"log": m.messages, "out": out, "host": acms_fmu.__file__,
                  "bundles": [k for k in sys.modules if k.startswith("acms_fmu_") and "." not in k and "bootstrap" not in k]}}))
"""
    r = subprocess.run(
        [sys.executable, "-c", probe],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
        env=clean_env(ACMS_FMU_CACHE=str(cache)),
    )
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout.splitlines()[-1])
    ours = source_hash()
    theirs = [b.removeprefix("acms_fmu_") for b in result["bundles"]]
    assert len(theirs) == 1 and theirs[0] != ours, result
    assert str(REPO) in result["host"]
    assert any(f"sources {theirs[0]}: this FMU's bundle" in line for line in result["log"]), result["log"]
    assert all(x == x for x in result["out"])  # finite reference outputs from the bundle's code


def test_an_installed_example_the_notebook_and_run_outside_the_tree(installed):
    """The must-show of issue #24, as a user of the wheel: the examples copied by acms examples,
    the copied PD controller flown from there, the notebook's cells run in order, and run()
    from Python giving the DataFrame of acms simulate's CSV. One process after the copy: the
    in-process kernels compile once in the fresh environment (most of this test's time)."""
    bin_dir, work, cache = installed
    env = clean_env(ACMS_FMU_CACHE=str(cache), MPLBACKEND="Agg")
    r = subprocess.run(
        [str(bin_dir / "acms"), "examples", "--copy", "ex"],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    probe = """
import json, os, pathlib
import pandas as pd
import acms_fmu
from acms_fmu.cli import main
os.chdir("ex")  # the copied controller, found in the working directory as the command says
assert main(["simulate", "helix", "--duration", "0.3", "--controller", "pd_controller:PDController",
             "--quiet", "--no-replay", "--out", "pd"]) == 0
os.chdir("..")
assert main(["simulate", "helix", "--duration", "0.3", "--quiet", "--no-replay", "--out", "cli"]) == 0
notebook = json.loads(pathlib.Path("ex/first_flight.ipynb").read_text())
namespace = {"__name__": "__main__"}
for cell in notebook["cells"]:
    if cell["cell_type"] == "code":
        exec("".join(cell["source"]), namespace)
flight = acms_fmu.run("helix", duration=0.3)
csv = pd.read_csv("cli/timeseries.csv", float_precision="round_trip")
pd.testing.assert_frame_equal(flight.series, csv, check_exact=True, check_dtype=False)
print(json.dumps({"where": acms_fmu.__file__, "notebook": namespace["pd"].completed, "rows": len(flight.series),
                  "pd": json.loads(pathlib.Path("ex/pd/metrics.json").read_text())["controller"]}))
"""
    r = subprocess.run(
        [str(bin_dir / "python"), "-c", probe], cwd=work, capture_output=True, text=True, timeout=900, env=env
    )
    assert r.returncode == 0, r.stdout + r.stderr
    result = json.loads(r.stdout.splitlines()[-1])
    assert "site-packages" in result["where"] and result["notebook"] and result["rows"] == 31
    assert result["pd"] == "pd_controller:PDController"
