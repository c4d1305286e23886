"""The FMI 3.0 co-simulation FMU of a built FMI 2.0 FMU (``acms build-fmus`` writes them to
``<out>/fmi3/``): the same Python slaves and resources, an FMI 3.0 model description with
array variables, and the FMI 3.0 layer (``fmi3_shim.c``) as the binary, in front of the
FMI 2.0 layer and pythonfmu's library. docs/fmi.md argues the route.

The FMI 2.0 FMU's scalar variables ``name[1]`` .. ``name[n]`` (consecutive value references,
one type and causality) become one FMI 3.0 array variable ``name`` of n elements, whose
value reference is its first element's; a scalar keeps its value reference. The
independent variable ``time`` takes the value reference after the last. An array's unit
is its elements' when they share one; elements of different units (the generalized
coordinates: m and rad) leave the unit out and the description lists them.
"""

from __future__ import annotations

import logging
import re
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from ..fmu.variables import common_description, fmu_variables
from ..names import UNIT_DEFINITIONS
from . import shim
from .archive import write_archive

log = logging.getLogger(__name__)

#: FMI 3.0's platform tuple of the Linux binary (FMI 3.0, sec. 2.5.1.1)
PLATFORM = "x86_64-linux"
FMI3_DIR = "fmi3"  # beside the FMI 2.0 FMUs: <out>/fmi3/<model>.fmu
_TYPES = {"Real": ("Float64", "R"), "Integer": ("Int32", "I"), "Boolean": ("Boolean", "B")}
_ELEMENT = re.compile(r"^(.*)\[(\d+)\]$")


def instantiation_token(guid: str) -> str:
    """The FMI 3.0 FMU's instantiationToken, from its FMI 2.0 twin's GUID and distinct from
    it: neither FMU accepts the other's (they are different FMUs)."""
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"acms-fmu/fmi3/{guid}")) + "}"


def _variables(root: ET.Element) -> list[dict]:
    """The FMI 2.0 scalar variables grouped into FMI 3.0 variables (arrays of consecutive
    elements ``name[1..n]``), in value-reference order."""
    out: list[dict] = []
    for sv in root.iter("ScalarVariable"):
        (typed,) = [c for c in sv if c.tag in _TYPES]
        var = {
            "name": sv.get("name"),
            "vr": int(sv.get("valueReference")),
            "type": typed.tag,
            "causality": sv.get("causality", "local"),
            "variability": sv.get("variability"),
            "initial": sv.get("initial"),
            "description": sv.get("description", ""),
            "starts": [typed.get("start")],
            "units": [typed.get("unit", "")],
            "size": 0,
        }
        m = _ELEMENT.match(var["name"])
        last = out[-1] if out else None
        if (
            m
            and last
            and last["size"]
            and last["name"] == m.group(1)
            and int(m.group(2)) == last["size"] + 1
            and var["vr"] == last["vr"] + last["size"]
            and all(var[k] == last[k] for k in ("type", "causality", "variability", "initial"))
        ):
            last["size"] += 1
            last["starts"] += var["starts"]
            last["units"] += var["units"]
            continue
        if m and m.group(2) == "1":
            var.update(name=m.group(1), size=1)
        elif m:
            raise ValueError(f"{var['name']}: an array element out of order (FMI 2.0 value reference {var['vr']})")
        out.append(var)
    return out


def _start_text(type_: str, value: str | None) -> str | None:
    if value is None:
        return None
    if type_ == "Boolean":
        return "true" if value.strip().lower() in ("true", "1") else "false"
    if type_ == "Real":
        return repr(float(value))
    return str(int(value))


def model_description(xml2: bytes, token: str, descriptions: dict[str, str] | None = None) -> tuple[bytes, list[dict]]:
    """(the FMI 3.0 modelDescription.xml, its variables) from an FMI 2.0 one;
    ``descriptions``: an array's description by name (else its first element's)."""
    root2 = ET.fromstring(xml2)
    cs2 = root2.find("CoSimulation")
    variables = _variables(root2)
    time_vr = max(v["vr"] + max(v["size"], 1) for v in variables)
    attrs = {"fmiVersion": "3.0", "modelName": root2.get("modelName"), "instantiationToken": token}
    for k in ("description", "author", "version", "license", "generationTool"):
        if root2.get(k):
            attrs[k] = root2.get(k)
    attrs["variableNamingConvention"] = "structured"
    root = ET.Element("fmiModelDescription", attrs)
    ET.SubElement(
        root,
        "CoSimulation",
        {
            "modelIdentifier": cs2.get("modelIdentifier"),
            "needsExecutionTool": "true",
            "canHandleVariableCommunicationStepSize": "true",
            "canGetAndSetFMUState": cs2.get("canGetAndSetFMUstate", "false"),
            "canSerializeFMUState": cs2.get("canSerializeFMUstate", "false"),
            "hasEventMode": "false",
            "providesIntermediateUpdate": "false",
        },
    )
    units2 = root2.find("UnitDefinitions")
    units = ET.SubElement(root, "UnitDefinitions")
    known = set()
    for unit in units2 if units2 is not None else ():
        units.append(unit)
        known.add(unit.get("name"))
    if "s" not in known:  # the independent variable's
        exps, factor = UNIT_DEFINITIONS["s"]
        unit = ET.SubElement(units, "Unit", name="s")
        ET.SubElement(unit, "BaseUnit", {k: str(v) for k, v in exps.items()})
    categories = root2.find("LogCategories")
    if categories is not None:
        root.append(categories)
    experiment = root2.find("DefaultExperiment")
    if experiment is not None:
        root.append(experiment)
    model_variables = ET.SubElement(root, "ModelVariables")
    ET.SubElement(
        model_variables,
        "Float64",
        name="time",
        valueReference=str(time_vr),
        causality="independent",
        variability="continuous",
        unit="s",
        description="simulation time",
    )
    for v in variables:
        type3, _ = _TYPES[v["type"]]
        attrs = {"name": v["name"], "valueReference": str(v["vr"])}
        description = (descriptions or {}).get(v["name"]) if v["size"] else None
        description = description or v["description"]
        units_ = set(v["units"])
        if len(units_) > 1:
            description += " [units: " + ", ".join(v["units"]) + "]"
        if description:
            attrs["description"] = description
        attrs["causality"] = v["causality"]
        if v["variability"]:
            attrs["variability"] = v["variability"]
        elif v["type"] != "Real":
            attrs["variability"] = "discrete"
        if v["initial"]:
            attrs["initial"] = v["initial"]
        starts = [_start_text(v["type"], s) for s in v["starts"]]
        if all(s is not None for s in starts):
            attrs["start"] = " ".join(starts)
        if v["type"] == "Real" and len(units_) == 1 and v["units"][0]:
            attrs["unit"] = v["units"][0]
        el = ET.SubElement(model_variables, type3, attrs)
        if v["size"]:
            ET.SubElement(el, "Dimension", start=str(v["size"]))
    structure = ET.SubElement(root, "ModelStructure")
    for v in variables:
        if v["causality"] == "output":
            ET.SubElement(structure, "Output", valueReference=str(v["vr"]))
    ET.indent(root)
    xml = b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"
    return xml, variables + [{"name": "time", "vr": time_vr, "size": 0, "type": "time"}]


def variables_header(variables: list[dict]) -> str:
    """The C header of ``ACMS_FMI3_VARIABLES`` and ``ACMS_FMI3_TIME_VR`` (fmi3_shim.c)."""
    rows = []
    for v in sorted(variables, key=lambda v: v["vr"]):
        kind = "T" if v["type"] == "time" else _TYPES[v["type"]][1]
        rows.append(f"    {{{v['vr']}u, {max(v['size'], 1)}u, '{kind}'}}, /* {v['name']} */")
    (time_vr,) = [v["vr"] for v in variables if v["type"] == "time"]
    return (
        "/* written by acms build-fmus (acms_fmu/packaging/fmi3.py) */\n"
        f"#define ACMS_FMI3_TIME_VR {time_vr}u\n#define ACMS_FMI3_VARIABLES {{ \\\n" + " \\\n".join(rows) + " \\\n}\n"
    )


def _array_descriptions(model: str) -> dict[str, str]:
    """An array's description from the variable table (one text for all its elements)."""
    out = {}
    for v in fmu_variables(model).values():
        if v.size:
            out[v.name] = v.description if isinstance(v.description, str) else common_description(v.descriptions)
    return out


def _fmi3_words(text: str) -> str:
    """The FMI 2.0 FMU's documentation page for its FMI 3.0 twin."""
    for old, new in (
        (
            "FMI 2.0 co-simulation FMU built by acms-fmu with pythonfmu",
            "FMI 3.0 co-simulation FMU built by acms-fmu (pythonfmu behind an FMI 3.0 layer; arrays "
            "are FMI 3.0 array variables)",
        ),
        ("fmi2Discard", "fmi3Discard"),
        ("fmi2Instantiate", "fmi3InstantiateCoSimulation"),
    ):
        text = text.replace(old, new)
    return text


def build_fmi3_fmu(fmu2: Path, dest: Path) -> Path | None:
    """The FMI 3.0 FMU of the FMI 2.0 FMU ``fmu2`` (built with the FMI 2.0 layer) in
    ``dest``; None (logged) when that FMU has no layer or there is no C compiler."""
    fmu2, dest = Path(fmu2), Path(dest)
    with zipfile.ZipFile(fmu2) as z:
        entries = {i.filename: z.read(i.filename) for i in z.infolist() if not i.is_dir()}
    root2 = ET.fromstring(entries["modelDescription.xml"])
    name = root2.find("CoSimulation").get("modelIdentifier")
    library = f"binaries/linux64/{shim.PYTHONFMU_LIBRARY}"
    if library not in entries:
        log.warning("%s has no FMI 2.0 layer (built without a C compiler): no FMI 3.0 FMU of it", fmu2)
        return None
    token = instantiation_token(root2.get("guid"))
    descriptions = _array_descriptions(name) if name in ("ACMSPlant", "ACMSController", "ACMSReference") else {}
    xml, variables = model_description(entries["modelDescription.xml"], token, descriptions)
    layer = shim.compile_fmi3_shim(token, variables_header(variables))
    if layer is None:
        return None
    out_entries = {k: v for k, v in entries.items() if not k.startswith("binaries/") and k != "model.png"}
    out_entries["modelDescription.xml"] = xml
    doc = "documentation/index.html"
    if doc in out_entries:  # the FMI 2.0 FMU's page, in FMI 3.0's words
        out_entries[doc] = _fmi3_words(out_entries[doc].decode()).encode()
    out_entries[f"binaries/{PLATFORM}/{name}.so"] = layer
    out_entries[f"binaries/{PLATFORM}/{shim.PYTHONFMU_LIBRARY}"] = entries[library]
    if "model.png" in entries:
        out_entries["terminalsAndIcons/icon.png"] = entries["model.png"]
    dest.mkdir(parents=True, exist_ok=True)
    out = dest / fmu2.name
    write_archive(out, out_entries)
    return out
