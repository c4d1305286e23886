"""Build the three FMUs and the SSP file, reproducibly from the package sources.

pythonfmu builds each FMU; this module then rewrites it:

- modelDescription.xml gets units (``unit=`` plus ``UnitDefinitions``), a GUID derived
  from the sources, and no build timestamp;
- ``model.png`` and ``documentation/index.html`` are added;
- the Linux binary gets libpython as a dependency, with the build's library directory
  as its search path (patchelf), so that a C host can load it;
- with a C compiler, the Linux binary becomes the FMI 2.0 layer of ``fmi2_shim.c``
  (:mod:`.shim`: the statuses FMI prescribes, arguments checked), pythonfmu's binary
  beside it as ``pythonfmu-export.so``; without one it stays pythonfmu's (logged);
- the archive is written with sorted entries and fixed timestamps, so the same sources
  give byte-identical FMUs.

Each FMU bundles the runtime part of ``acms_fmu`` (``bootstrap.RUNTIME_FILES``) as the
package ``acms_fmu_<digest>`` in its resources, with ``bootstrap.py`` (as
``acms_fmu_bootstrap_<digest>.py``) and ``python_env.json``, the build's Python. The
entry script runs the bootstrap (see its docstring: how the FMU finds a Python in any
host, stages the bundle so that numba's cache outlives the extraction, and refuses a
host that lacks numpy, scipy or numba) and imports the slave from the bundle.
"""

from __future__ import annotations

import html
import io
import logging
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from ..cosim.master import forget_import_paths
from ..fmu import bootstrap
from ..model.toml_format import cell_text
from ..names import UNIT_DEFINITIONS
from . import shim
from .archive import write_archive

FMU_NAMES = ("ACMSPlant", "ACMSController", "ACMSReference")
_CLASSES = {"ACMSPlant": "fmu.plant", "ACMSController": "fmu.controller", "ACMSReference": "fmu.reference"}
PACKAGE_DIR = Path(__file__).resolve().parents[1]

ENTRY = '''"""pythonfmu entry point of the {name} FMU (written by acms build-fmus; do not edit).

pythonfmu imports this module and then runs it once more for its classes: every line is
cheap the second time. Its name carries this build's key, because Python serves a module
already imported under the same name: another FMU named {name} loaded earlier in the
process (other sources, other options) would otherwise lend this one its classes."""
import importlib

_boot = importlib.import_module("acms_fmu_bootstrap_{digest}")
_package, _report = _boot.start(__file__, "{name}", "{digest}")
{name} = {slave}
{name}.startup_report = _report
{name}.entry_module = __name__
{name}.fmi_status_layer = {status_layer}  # fmi2_shim.c in front: a logged fmi2Error is the call's status
# pythonfmu 0.7 releases a borrowed reference to this module's dict once per instantiation
# (Py_DECREF after PyModule_GetDict in findClass); each slave instance takes one back
# (VectorSlave.__init__) and this cushion covers the moment before it does.
_PINS = [globals() for _ in range(8)]
'''


def source_hash() -> str:
    """16 hex digits over the files an FMU bundles: the same runtime, the same hash."""
    return bootstrap.runtime_hash(PACKAGE_DIR)


def build_fmu(
    name: str,
    dest: Path,
    digest: str | None = None,
    slave_class: str | None = None,
    resources: dict | None = None,
    slave=None,
    guid_key: str | None = None,
    fmu_state: bool = True,
) -> Path:
    """Build one FMU into dest; returns its path. A user's controller FMU
    (``packaging.plugin_build``) gives the expression of its slave class in the entry script,
    more files for the resources ({path in resources: source file}), a slave instance to
    document, the key its GUID derives from and whether it can get and set its state."""
    from pythonfmu.builder import FmuBuilder

    digest = digest or source_hash()
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="acms_fmu_build_") as tmp:
        tmp = Path(tmp)
        key = guid_key or digest
        layer = shim.compile_shim(fmu_guid(name, key))
        script = tmp / entry_module_name(name, key)
        slave_class = slave_class or f'importlib.import_module(_package + ".{_CLASSES[name]}").{name}'
        script.write_text(ENTRY.format(name=name, slave=slave_class, digest=digest, status_layer=layer is not None))
        package = tmp / bootstrap.bundle_package(digest)
        for rel in bootstrap.RUNTIME_FILES:
            target = package / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(PACKAGE_DIR / rel, target)
        boot = tmp / f"acms_fmu_bootstrap_{digest}.py"
        shutil.copyfile(PACKAGE_DIR / "fmu" / "bootstrap.py", boot)
        env = tmp / bootstrap.PYTHON_ENV_FILE
        env.write_text(bootstrap.format_record(bootstrap.record_build_python()))
        for rel, src in (resources or {}).items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, tmp / rel)
        extra = sorted({tmp / Path(rel).parts[0] for rel in resources or {}})
        slave = slave or _slave(name)
        doc = tmp / "documentation"
        doc.mkdir()
        (doc / "index.html").write_text(documentation_html(name, slave, digest))
        try:
            raw = FmuBuilder.build_FMU(
                script,
                dest=tmp / "raw",
                project_files=[package, boot, env, *extra],
                documentation_folder=doc,
                canGetAndSetFMUstate=fmu_state,
                canSerializeFMUstate=fmu_state,
            )
            out = dest / f"{name}.fmu"
            _repackage(Path(raw), out, slave, name, key, layer)
        finally:
            forget_import_paths(tmp, [script.stem])
    return out


def entry_module_name(name: str, key: str) -> str:
    """File name of an FMU's entry script (pythonfmu's slavemodule.txt names it): the model
    and its build key (GUID key), one module name per distinct FMU."""
    return f"{name}_{key}.py"


def link_libpython(binary: bytes) -> bytes:
    """The Linux FMU binary with libpython as a dependency (DT_NEEDED, the build's
    ``INSTSONAME``) and the build's library directory as its RUNPATH: pythonfmu's binary
    leaves the Python C API unresolved, which only a Python host provides. A machine
    without that directory finds libpython by the usual search (ld.so.cache)."""
    soname = (
        sysconfig.get_config_var("INSTSONAME") or f"libpython{sys.version_info.major}.{sys.version_info.minor}.so.1.0"
    )
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    with tempfile.TemporaryDirectory(prefix="acms_fmu_elf_") as tmp:
        so = Path(tmp) / "binary.so"
        so.write_bytes(binary)
        subprocess.run(
            [_patchelf(), "--add-needed", soname, "--set-rpath", libdir, str(so)],
            check=True,
            capture_output=True,
            text=True,
        )
        return so.read_bytes()


def _patchelf() -> str:
    """The patchelf program: the PyPI wheel's, beside this Python, or one on PATH."""
    beside = Path(sys.executable).parent / "patchelf"
    found = str(beside) if beside.exists() else shutil.which("patchelf")
    if not found:
        raise RuntimeError("patchelf not found: pip install patchelf (a dependency of acms-fmu on Linux)")
    return found


def _slave(name: str):
    import importlib

    cls = getattr(importlib.import_module(f"acms_fmu.{_CLASSES[name]}"), name)
    return cls(instance_name="build")


def fmu_guid(name: str, key: str) -> str:
    """The GUID of an FMU (modelDescription.xml, and written into its FMI layer): from its
    name and build key."""
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"acms-fmu/{name}/{key}")) + "}"


def _repackage(raw: Path, out: Path, slave, name: str, digest: str, layer: bytes | None = None) -> None:
    with zipfile.ZipFile(raw) as z:
        entries = {i.filename: z.read(i.filename) for i in z.infolist() if not i.is_dir()}
    entries["modelDescription.xml"] = _model_description(entries["modelDescription.xml"], slave, name, digest)
    linux = f"binaries/linux64/{name}.so"
    entries[linux] = link_libpython(entries[linux])
    if layer is not None:
        entries[f"binaries/linux64/{shim.PYTHONFMU_LIBRARY}"] = entries[linux]
        entries[linux] = layer
    entries["model.png"] = model_png(name)
    write_archive(out, entries)


def _model_description(xml: bytes, slave, name: str, digest: str) -> bytes:
    root = ET.fromstring(xml)
    root.set("guid", fmu_guid(name, digest))
    root.attrib.pop("generationDateAndTime", None)
    root.set("generationTool", f"acms-fmu build-fmus (pythonfmu {root.get('generationTool', '').split()[-1]})")
    used = set(slave.units.values())
    units = ET.Element("UnitDefinitions")
    for u in sorted(used):
        exps, factor = UNIT_DEFINITIONS[u]
        unit = ET.SubElement(units, "Unit", name=u)
        base = ET.SubElement(unit, "BaseUnit", {k: str(v) for k, v in exps.items()})
        if factor != 1.0:
            base.set("factor", repr(factor))
    # schema order: CoSimulation, UnitDefinitions, TypeDefinitions, LogCategories, ...
    root.insert(list(root).index(root.find("CoSimulation")) + 1, units)
    for sv in root.iter("ScalarVariable"):
        real = sv.find("Real")
        unit = slave.units.get(sv.get("name"))
        if real is not None and unit:
            real.set("unit", unit)
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def documentation_html(name: str, slave, digest: str) -> str:
    rows = []
    for v in slave.vars.values():
        start = v.getter()
        rows.append(
            "<tr>"
            + "".join(
                f"<td>{html.escape(str(x))}</td>"
                for x in (
                    v.name,
                    v.causality.name if v.causality else "",
                    v.variability.name if v.variability else "",
                    slave.units.get(v.name, ""),
                    start,
                    v.description or "",
                )
            )
            + "</tr>"
        )
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="default-src 'none'; style-src 'unsafe-inline'">
<title>{html.escape(name)}</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:2px 6px;font-size:90%}}th{{background:#eee}}</style></head><body>
<h1>{html.escape(name)}</h1>
<p>{html.escape(type(slave).description)}</p>
<p>FMI 2.0 co-simulation FMU built by acms-fmu with pythonfmu (sources {digest}). Frames: world ENU, body FLU;
generalized coordinates xi = [x, y, z, roll, pitch, yaw, ux, uy] with the arm's bending vector
(ux, uy) = theta (cos phi, sin phi). Inputs are held over a communication step. Invalid
parameters are refused at initialization (logged by name, every step then fails); a step with a
non-finite or out-of-range input is refused (fmi2Discard) and leaves the state as it was. FMU state
can be saved, restored and serialized.</p>
<h2>Running it</h2>
<p>The FMU runs Python (CPython 3.11 with numpy, scipy and numba). Python hosts (fmpy,
libcosimpy, ecospy) reuse their interpreter. Other tools on Linux need nothing set on the
machine that built the FMU: the binary is linked to that Python's libpython and the FMU
finds its standard library and site-packages (recorded in
<code>resources/python_env.txt</code>). Elsewhere it needs a shared libpython3.11 and
those packages; a missing package makes fmi2Instantiate return NULL with a log line that
names it. The FMI log says which Python and which sources run the FMU. On Windows, put
the directory of a CPython 3.11 x64 (python3.dll) on PATH. <code>acms fmu-env</code>
prints an explicit environment (LD_PRELOAD, PYTHONHOME, PYTHONPATH) as a fallback.</p>
<h2>Variables</h2>
<table><tr><th>name</th><th>causality</th><th>variability</th><th>unit</th><th>start</th><th>description</th></tr>
{chr(10).join(rows)}
</table></body></html>
"""


def model_png(name: str) -> bytes:
    """A small icon: the octarotor with its arm, the controller block, or the helix."""
    from matplotlib.figure import Figure
    import numpy as np

    fig = Figure(figsize=(2, 2), dpi=100)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_axis_off()
    ax.set_xlim(-1.2, 1.2)
    ax.set_ylim(-1.2, 1.2)
    ax.set_aspect("equal")
    if name == "ACMSPlant":
        th = np.arange(1, 9) * np.pi / 4
        for a in th:
            ax.plot([0, 0.75 * np.cos(a)], [0.25, 0.25 + 0.3 * np.sin(a)], color="0.3", lw=2)
            ax.add_patch(
                __import__("matplotlib.patches", fromlist=["Ellipse"]).Ellipse(
                    (0.75 * np.cos(a), 0.25 + 0.3 * np.sin(a)), 0.45, 0.15, color="tab:blue", alpha=0.7
                )
            )
        s = np.linspace(0, 1, 50)
        ax.plot(0.5 * (1 - np.cos(1.6 * s)) / 1.6 * 1.4, 0.2 - 1.2 * np.sin(1.6 * s) / 1.6, color="tab:orange", lw=4)
    elif name == "ACMSController":
        ax.add_patch(
            __import__("matplotlib.patches", fromlist=["FancyBboxPatch"]).FancyBboxPatch(
                (-0.9, -0.5), 1.8, 1.0, boxstyle="round,pad=0.05", color="tab:green", alpha=0.8
            )
        )
        ax.text(0, 0.05, "ASMC", ha="center", va="center", fontsize=20, color="white", weight="bold")
        ax.text(0, -0.75, "u = B xr'' + C xr' + G ...", ha="center", fontsize=7)
    else:
        t = np.linspace(0, 4 * np.pi, 200)
        ax.plot(0.8 * np.cos(t), -0.9 + 0.15 * t + 0.25 * np.sin(t), color="tab:red", lw=3)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()


def build_all(dest: Path) -> list[Path]:
    digest = source_hash()
    paths = [build_fmu(n, dest, digest) for n in FMU_NAMES]
    ship_compiled_code(paths, digest)
    return paths


log = logging.getLogger(__name__)
#: A fresh process instantiates and initializes the built FMUs (argv): their kernels compile,
#: or load, in the build's own staging of the bundle (bootstrap.stage_bundle).
WARM_UP = """
import sys, tempfile
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
with tempfile.TemporaryDirectory(prefix="acms_fmu_warm_", ignore_cleanup_errors=True) as tmp:
    for i, path in enumerate(sys.argv[1:]):
        md = read_model_description(path)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path, unzipdir=f"{tmp}/{i}"),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="build")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.terminate()
        fmu.freeInstance()
"""
#: numba's cache files (index, compiled code) and compiled_cache's dependency markers
COMPILED_FILES = (".nbi", ".nbc", ".dependencies-sha256")


def ship_compiled_code(paths: list[Path], digest: str) -> int:
    """Put the machine code of the FMUs' kernels into them: the FMUs are instantiated once
    in a fresh process whose bundle staging is the build's own (``$ACMS_FMU_CACHE/build``,
    kept, so a rebuild of the same sources compiles nothing), and numba's cache of that
    staging goes into every FMU's bundle. On a machine with this CPU and numba a first
    instantiation then loads the kernels instead of compiling them (seconds, not tens of
    seconds); elsewhere numba compiles as before (its index is keyed on the CPU). Returns
    the number of files shipped (0, logged, when the warm-up fails)."""
    cache = bootstrap.cache_root() / "build"
    try:
        subprocess.run(
            [sys.executable, "-c", WARM_UP, *map(str, paths)],
            check=True,
            capture_output=True,
            text=True,
            timeout=1200,
            env={**os.environ, "ACMS_FMU_CACHE": str(cache)},
        )
    except (OSError, subprocess.SubprocessError) as exc:
        detail = getattr(exc, "stderr", "") or exc
        log.warning(
            "the FMUs' kernels were not compiled at build time (%s): a first instantiation compiles them",
            str(detail)[-2000:],
        )
        return 0
    package = bootstrap.bundle_package(digest)
    root = cache / digest / package
    compiled = {
        f"resources/{package}/{f.relative_to(root).as_posix()}": f.read_bytes()
        for f in sorted(root.rglob("__pycache__/*"))
        if f.name.endswith(COMPILED_FILES)
    }
    if not compiled:
        log.warning("no compiled kernels in %s (a read-only cache?): a first instantiation compiles them", root)
        return 0
    for path in paths:
        with zipfile.ZipFile(path) as z:
            entries = {i.filename: z.read(i.filename) for i in z.infolist() if not i.is_dir()}
        entries.update(compiled)
        write_archive(path, entries)
    return len(compiled)


def build_fmus(dest: Path) -> list[Path]:
    """The three FMUs and ACMS.ssp (the helix scenario's parameters) in dest, and their FMI 3.0
    twins with an ACMS.ssp of theirs in dest/fmi3 (with a C compiler: :mod:`.fmi3`)."""
    from .fmi3 import FMI3_DIR, build_fmi3_fmu
    from ..cosim.ssp import write_ssp
    from ..cosim.system import scenario_system
    from ..sim.scenario import load_scenario

    dest = Path(dest)
    paths = build_all(dest)
    scenario = load_scenario("helix")
    paths.append(write_ssp(dest / "ACMS.ssp", scenario_system(scenario, dest)))
    fmi3 = [build_fmi3_fmu(p, dest / FMI3_DIR) for p in paths[: len(FMU_NAMES)]]
    if all(fmi3):  # None: no C compiler, logged
        paths += fmi3
        paths.append(write_ssp(dest / FMI3_DIR / "ACMS.ssp", scenario_system(scenario, dest / FMI3_DIR)))
    return paths


def variables_markdown() -> str:
    """``docs/fmu-variables.md``: every FMU's variables as tables, from the variable table
    (:mod:`acms_fmu.fmu.variables`); ``tests/test_fmu_variables.py`` checks the committed copy."""
    from ..cosim.run import recorded_variables
    from ..cosim.system import closed_loop_connections
    from ..fmu.variables import MODELS, common_description, fmu_variables

    def arrays(names) -> str:  # thrust[1], thrust[2], xi[1] -> `thrust[1..2]`, `xi[1]`
        sizes: dict[str, int] = {}
        for n in names:
            base, _, index = n.partition("[")
            sizes[base] = max(sizes.get(base, 0), int(index[:-1]) if index else 0)
        return ", ".join(f"`{b}[1..{k}]`" if k else f"`{b}`" for b, k in sizes.items())

    connections = closed_loop_connections()
    controller = {
        "inputs": arrays(c[3] for c in connections if c[2] == "controller"),
        "outputs": arrays(c[1] for c in connections if c[0] == "controller"),
        "recorded": arrays(
            v
            for comp, v in recorded_variables(8).values()
            if comp == "controller" and not any(c[1] == v for c in connections)
        ),
    }
    lines = [
        "# FMU variables",
        "",
        "Generated from `acms_fmu/fmu/variables.py` (do not edit; regenerate with",
        '`python -c "from acms_fmu.packaging.build import write_variables_markdown as w; w()"`).',
        "These tables are the variable interface of each FMU. Arrays are FMI structured names",
        "`name[1]` .. `name[n]`; an Integer enumeration lists its codes in its description.",
        "The FMI 3.0 FMUs (`fmus/fmi3`, docs/fmi.md) declare each array as one array variable",
        "`name` of n elements (Real is Float64, Integer Int32), its value reference `name[1]`'s.",
        "Units are SI (`N.m` newton metre, `m/s2` metre per second squared, `1` a ratio); an",
        "array whose elements differ in unit lists one per element. Parameters are fixed: set",
        "them before `fmi2ExitInitializationMode`; invalid values are refused then, by name.",
        "",
        "The closed loop (`acms cosim`) connects outputs to the inputs of the same name:",
        f"reference and plant to the controller's {controller['inputs']};",
        f"the controller's {controller['outputs']} to the plant.",
        "",
        "## Controller interface",
        "",
        "A controller FMU that replaces ACMSController in the closed loop (the `controller_fmu`",
        "argument of `acms_fmu.cosim.system.scenario_system`) must declare",
        "",
        f"- the inputs {controller['inputs']} (the measured state and the reference, units",
        "  as in the ACMSController table),",
        f"- the outputs {controller['outputs']} (rotor thrusts in N, one per rotor, and tendon",
        "  tensions in N, within the plant's limits `rotors.max_thrust` and",
        "  `tendons.max_tension`; the plant refuses a step with a value outside them),",
        f"- the outputs {controller['recorded']} that a run records as well",
        "  (`timeseries.csv`; a controller without adaptation may output zeros),",
        "- every parameter of the ACMSController table the scenario sets (`nominal.*`, `gains.*`,",
        "  `tendon_rule`): the master refuses a component that lacks a parameter it is given.",
        "",
        "It may declare the input `contact.force[1..3]` (N, world: the measured force of the",
        "surfaces on the arm tip), which the master connects to the plant's output of that name;",
        'the FMU of a class with `measures = ("contact_force",)` (`acms build-controller-fmu`,',
        "e.g. `acms_fmu.control.force:ContactForceController`) declares it.",
        "",
        "Its outputs are read after its inputs are set at each communication point (a direct",
        "feedthrough is allowed: under the default Gauss-Seidel ordering the plant integrates",
        "the thrusts computed from its own state at the start of the step).",
    ]
    for model in MODELS:
        lines += [
            "",
            f"## {model}",
            "",
            "| name | causality | variability | type | unit | start | description |",
            "|---|---|---|---|---|---|---|",
        ]
        for v in fmu_variables(model).values():
            name = v.name if not v.size else f"{v.name}[1..{v.size}]"
            units = v.units if len(set(v.units)) > 1 else v.units[:1]
            starts = v.starts
            start = (
                cell_text(starts[0]) if len(set(starts)) == 1 else "[" + ", ".join(cell_text(x) for x in starts) + "]"
            )
            desc = v.description if isinstance(v.description, str) else common_description(v.descriptions)
            lines.append(
                f"| `{name}` | {v.causality} | {v.variability or 'continuous'} | {v.type} | "
                f"{', '.join(units)} | {start} | {desc} |"
            )
    return "\n".join(lines) + "\n"


def write_variables_markdown(path: Path | None = None) -> Path:
    """Write :func:`variables_markdown` to ``docs/fmu-variables.md`` of the source tree (or ``path``)."""
    path = Path(path) if path else PACKAGE_DIR.parent / "docs" / "fmu-variables.md"
    path.write_text(variables_markdown())
    return path
