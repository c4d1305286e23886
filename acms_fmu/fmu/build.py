"""Build the three FMUs and the SSP file, reproducibly from the package sources.

pythonfmu builds each FMU; this module then rewrites it:

- modelDescription.xml gets units (``unit=`` plus ``UnitDefinitions``), a GUID derived
  from the sources, and no build timestamp;
- ``model.png`` and ``documentation/index.html`` are added;
- the archive is written with sorted entries and fixed timestamps, so the same sources
  give byte-identical FMUs.

Each FMU bundles the ``acms_fmu`` package (``resources/acms_fmu_bundle``). Its entry
script uses an ``acms_fmu`` already imported in the host process if there is one, and
otherwise stages the bundle once per source hash under ``$ACMS_FMU_CACHE`` (default
``~/.cache/acms-fmu``), so that numba's compiled-code cache survives fresh extractions of
the FMU; bundles of other source versions unused for 30 days are removed when an FMU
stages or uses its own. The host's Python must provide numpy, scipy and numba (pythonfmu FMUs never
bundle third-party packages).
"""
from __future__ import annotations

import hashlib
import html
import io
import math
import shutil
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

FMU_NAMES = ("ACMSPlant", "ACMSController", "ACMSReference")
_CLASSES = {"ACMSPlant": "acms_fmu.fmu.plant", "ACMSController": "acms_fmu.fmu.controller",
            "ACMSReference": "acms_fmu.fmu.reference"}
PACKAGE_DIR = Path(__file__).resolve().parents[1]
_FIXED_TIME = (1980, 1, 1, 0, 0, 0)

# unit -> (SI base unit exponents, factor)
UNIT_DEFINITIONS = {
    "1": ({}, 1.0), "kg": ({"kg": 1}, 1.0), "m": ({"m": 1}, 1.0), "s": ({"s": 1}, 1.0),
    "N": ({"kg": 1, "m": 1, "s": -2}, 1.0), "N.m": ({"kg": 1, "m": 2, "s": -2}, 1.0),
    "J": ({"kg": 1, "m": 2, "s": -2}, 1.0), "Pa": ({"kg": 1, "m": -1, "s": -2}, 1.0),
    "kg/m3": ({"kg": 1, "m": -3}, 1.0), "kg.m2": ({"kg": 1, "m": 2}, 1.0),
    "m/s": ({"m": 1, "s": -1}, 1.0), "m/s2": ({"m": 1, "s": -2}, 1.0),
    "rad": ({"rad": 1}, 1.0), "rad/s": ({"rad": 1, "s": -1}, 1.0), "rad/s2": ({"rad": 1, "s": -2}, 1.0),
    "deg": ({"rad": 1}, math.pi / 180.0), "N.m.s/rad": ({"kg": 1, "m": 2, "s": -1, "rad": -1}, 1.0),
    "N/m": ({"kg": 1, "s": -2}, 1.0), "N.s/m": ({"kg": 1, "s": -1}, 1.0),
}

ENTRY = '''"""pythonfmu entry point of the {name} FMU (written by acms build-fmus; do not edit)."""
import os
import shutil
import string
import sys
import time
from pathlib import Path

UNUSED_DAYS = 30  # staged bundles of other source versions unused this long are removed


def _prune(cache, current):
    """Remove other versions' bundles (a few MB each) not used for UNUSED_DAYS."""
    cutoff = time.time() - UNUSED_DAYS * 86400
    for d in cache.iterdir():
        stem = d.name.split(".")[0]  # a digest, or a digest.tmpPID left by an interrupted staging
        ours = len(stem) == 16 and set(stem) <= set(string.hexdigits) and d.is_dir()
        if ours and d.name != current and d.stat().st_mtime < cutoff:
            shutil.rmtree(d, ignore_errors=True)


def _acms_fmu():
    """The acms_fmu package: the host's if already imported, else this FMU's bundle,
    staged once per source hash so that numba's cache outlives the FMU's extraction."""
    if "acms_fmu" in sys.modules:
        return
    bundle = Path(__file__).resolve().parent / "acms_fmu_bundle"
    digest = (bundle / "SOURCE_HASH").read_text().strip()
    cache = Path(os.environ.get("ACMS_FMU_CACHE", Path.home() / ".cache" / "acms-fmu"))
    root = cache / digest
    try:
        if not (root / "acms_fmu" / "__init__.py").is_file():
            tmp = cache / f"{{digest}}.tmp{{os.getpid()}}"
            shutil.rmtree(tmp, ignore_errors=True)
            shutil.copytree(bundle / "acms_fmu", tmp / "acms_fmu")
            try:
                tmp.rename(root)
            except OSError:  # another process staged it first
                shutil.rmtree(tmp, ignore_errors=True)
    except OSError:
        root = bundle  # read-only home: import in place (numba then compiles per extraction)
    try:
        os.utime(root)  # marks it used
        _prune(cache, digest)
    except OSError:
        pass  # a shared, read-only cache: it is not ours to tidy
    sys.path.insert(0, str(root))


# pythonfmu 0.7 releases a borrowed reference to this module's dict once per instantiation
# (Py_DECREF after PyModule_GetDict in findClass); each slave instance takes one back
# (VectorSlave.__init__) and this cushion covers the moment before it does.
_PINS = [globals() for _ in range(8)]
_acms_fmu()
from {module} import {name}  # noqa: E402,F401
'''


def source_files() -> list[Path]:
    """The package files an FMU bundles (Python sources and scenario files)."""
    files = [p for p in PACKAGE_DIR.rglob("*") if p.is_file() and "__pycache__" not in p.parts
             and p.suffix in (".py", ".toml")]
    return sorted(files, key=lambda p: p.relative_to(PACKAGE_DIR).as_posix())


def source_hash() -> str:
    h = hashlib.sha256()
    for p in source_files():
        h.update(p.relative_to(PACKAGE_DIR).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def build_fmu(name: str, dest: Path, digest: str | None = None) -> Path:
    """Build one FMU into dest; returns its path."""
    from pythonfmu.builder import FmuBuilder

    digest = digest or source_hash()
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="acms_fmu_build_") as tmp:
        tmp = Path(tmp)
        script = tmp / f"{name}.py"
        script.write_text(ENTRY.format(name=name, module=_CLASSES[name]))
        bundle = tmp / "acms_fmu_bundle"
        for p in source_files():
            target = bundle / "acms_fmu" / p.relative_to(PACKAGE_DIR)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(p, target)
        (bundle / "SOURCE_HASH").write_text(digest + "\n")
        slave = _slave(name)
        doc = tmp / "documentation"
        doc.mkdir()
        (doc / "index.html").write_text(documentation_html(name, slave, digest))
        try:
            raw = FmuBuilder.build_FMU(script, dest=tmp / "raw", project_files=[bundle], documentation_folder=doc,
                                       canGetAndSetFMUstate=True, canSerializeFMUstate=True)
            out = dest / f"{name}.fmu"
            _repackage(Path(raw), out, slave, name, digest)
        finally:
            forget_import_paths(tmp, [name])
    return out


def forget_import_paths(root: Path, modules: list[str] = ()) -> None:
    """Drop sys.path entries under root (pythonfmu's builder and FMU instances add their
    folders and leave them), the named entry modules, and stale import caches: a later
    FMU instance must import its entry script from its own resources, not a deleted folder."""
    import importlib
    import sys

    root = str(Path(root).resolve())
    sys.path[:] = [p for p in sys.path if not str(Path(p).resolve()).startswith(root)]
    for key in [k for k in sys.path_importer_cache if k and str(Path(k).resolve()).startswith(root)]:
        del sys.path_importer_cache[key]
    for m in modules:
        sys.modules.pop(m, None)
    importlib.invalidate_caches()


def _slave(name: str):
    import importlib
    cls = getattr(importlib.import_module(_CLASSES[name]), name)
    return cls(instance_name="build")


def _repackage(raw: Path, out: Path, slave, name: str, digest: str) -> None:
    with zipfile.ZipFile(raw) as z:
        entries = {i.filename: z.read(i.filename) for i in z.infolist() if not i.is_dir()}
    entries["modelDescription.xml"] = _model_description(entries["modelDescription.xml"], slave, name, digest)
    entries["model.png"] = model_png(name)
    tmp = out.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for fname in sorted(entries):
            info = zipfile.ZipInfo(fname, date_time=_FIXED_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o755 if fname.startswith("binaries/") else 0o644) << 16
            z.writestr(info, entries[fname])
    tmp.replace(out)


def _model_description(xml: bytes, slave, name: str, digest: str) -> bytes:
    root = ET.fromstring(xml)
    root.set("guid", "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"acms-fmu/{name}/{digest}")) + "}")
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
        rows.append("<tr>" + "".join(f"<td>{html.escape(str(x))}</td>" for x in (
            v.name, v.causality.name if v.causality else "", v.variability.name if v.variability else "",
            slave.units.get(v.name, ""), start, v.description or "")) + "</tr>")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{name}</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:2px 6px;font-size:90%}}th{{background:#eee}}</style></head><body>
<h1>{name}</h1>
<p>{html.escape(type(slave).description)}</p>
<p>FMI 2.0 co-simulation FMU built by acms-fmu with pythonfmu (sources {digest}). Frames: world ENU, body FLU;
generalized coordinates xi = [x, y, z, roll, pitch, yaw, ux, uy] with the arm's bending vector
(ux, uy) = theta (cos phi, sin phi). Inputs are held over a communication step. Invalid
parameters are refused at initialization (logged by name, every step then fails); a step with a
non-finite or out-of-range input is refused (fmi2Discard) and leaves the state as it was. FMU state
can be saved, restored and serialized.</p>
<h2>Running it</h2>
<p>The FMU runs Python: the host process must find a CPython 3.11 with numpy, scipy and numba.
Python hosts (fmpy, libcosimpy, ecospy) reuse their interpreter. Other tools need, for example on
Linux: <code>LD_PRELOAD=/path/to/libpython3.11.so PYTHONHOME=/path/to/prefix
PYTHONPATH=/path/to/site-packages</code>; <code>acms fmu-env</code> prints these for an installation.</p>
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
            ax.add_patch(__import__("matplotlib.patches", fromlist=["Ellipse"]).Ellipse(
                (0.75 * np.cos(a), 0.25 + 0.3 * np.sin(a)), 0.45, 0.15, color="tab:blue", alpha=0.7))
        s = np.linspace(0, 1, 50)
        ax.plot(0.5 * (1 - np.cos(1.6 * s)) / 1.6 * 1.4, 0.2 - 1.2 * np.sin(1.6 * s) / 1.6, color="tab:orange", lw=4)
    elif name == "ACMSController":
        ax.add_patch(__import__("matplotlib.patches", fromlist=["FancyBboxPatch"]).FancyBboxPatch(
            (-0.9, -0.5), 1.8, 1.0, boxstyle="round,pad=0.05", color="tab:green", alpha=0.8))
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
    return [build_fmu(n, dest, digest) for n in FMU_NAMES]
