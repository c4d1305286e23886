"""SSP 1.0 system structure of the closed loop: the three FMUs, their connections and
parameter values (inline ParameterBindings), read and written without extra packages.
Connector types and units come from the FMU variable table (:mod:`acms_fmu.fmu.variables`)."""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path
from xml.etree import ElementTree as ET

from ..fmu.variables import Variable, fmu_variables
from ..sim.output import replace_atomically
from .system import COMPONENTS, System, check_fmu

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
for _p, _u in NS.items():
    ET.register_namespace(_p, _u)


def _q(tag: str) -> str:
    p, t = tag.split(":")
    return f"{{{NS[p]}}}{t}"


def _value_element(v) -> ET.Element:
    if isinstance(v, bool):
        return ET.Element(_q("ssv:Boolean"), value="true" if v else "false")
    if isinstance(v, int):
        return ET.Element(_q("ssv:Integer"), value=str(v))
    return ET.Element(_q("ssv:Real"), value=repr(float(v)))


def _declared(system: System) -> dict[str, dict[str, Variable]]:
    """The variable table of each component that plays one of the three roles."""
    return {comp: fmu_variables(COMPONENTS[comp]) for comp in system.components if comp in COMPONENTS}


def _connector_type(tables: dict, comp: str, connector: str, value=None) -> tuple[str, str]:
    """(ssc type tag, unit) of a connector: from the variable table, else from the value."""
    base, _, index = connector.partition("[")
    var = tables.get(comp, {}).get(base)
    if var is not None:  # one unit for all elements, or one per element
        return f"ssc:{var.type}", var.unit if isinstance(var.unit, str) else var.unit[int(index[:-1]) - 1]
    tag = "ssc:Boolean" if isinstance(value, bool) else "ssc:Integer" if isinstance(value, int) else "ssc:Real"
    return tag, ""


def system_structure(system: System) -> bytes:
    from ..names import UNIT_DEFINITIONS

    tables = _declared(system)
    used_units: set[str] = set()

    def connector(parent, comp: str, name: str, kind: str, value=None) -> None:
        c = ET.SubElement(parent, _q("ssd:Connector"), name=name, kind=kind)
        tag, unit = _connector_type(tables, comp, name, value)
        el = ET.SubElement(c, _q(tag))
        if unit and tag == "ssc:Real":
            el.set("unit", unit)
            used_units.add(unit)

    root = ET.Element(_q("ssd:SystemStructureDescription"), version="1.0", name=system.name)
    sysel = ET.SubElement(root, _q("ssd:System"), name=system.name)
    elements = ET.SubElement(sysel, _q("ssd:Elements"))
    kinds: dict[tuple[str, str], str] = {}
    for a, ca, b, cb in system.connections:
        kinds[(a, ca)] = "output"
        kinds[(b, cb)] = "input"
    for name, fmu in system.components.items():
        comp = ET.SubElement(
            elements,
            _q("ssd:Component"),
            name=name,
            type="application/x-fmu-sharedlibrary",
            source=f"resources/{Path(fmu).name}",
        )
        conns = ET.SubElement(comp, _q("ssd:Connectors"))
        params = system.parameters.get(name, {})
        for conn_name, value in params.items():
            connector(conns, name, conn_name, "parameter", value)
        for (el, conn_name), kind in kinds.items():
            if el == name:
                connector(conns, name, conn_name, kind)
        if params:
            binding = ET.SubElement(ET.SubElement(comp, _q("ssd:ParameterBindings")), _q("ssd:ParameterBinding"))
            values = ET.SubElement(binding, _q("ssd:ParameterValues"))
            # one name for every component's set: importers that apply sets by name
            # (ecos: init(parameter_set=...)) then apply all of them at once
            pset = ET.SubElement(values, _q("ssv:ParameterSet"), version="1.0", name=system.name)
            plist = ET.SubElement(pset, _q("ssv:Parameters"))
            for pname, value in params.items():
                p = ET.SubElement(plist, _q("ssv:Parameter"), name=pname)
                p.append(_value_element(value))
    conns = ET.SubElement(sysel, _q("ssd:Connections"))
    for a, ca, b, cb in system.connections:
        ET.SubElement(conns, _q("ssd:Connection"), startElement=a, startConnector=ca, endElement=b, endConnector=cb)
    if used_units:
        units = ET.SubElement(root, _q("ssd:Units"))
        for u in sorted(used_units):
            exponents, factor = UNIT_DEFINITIONS[u]
            base = ET.SubElement(
                ET.SubElement(units, _q("ssc:Unit"), name=u),
                _q("ssc:BaseUnit"),
                {k: str(v) for k, v in exponents.items()},
            )
            if factor != 1.0:
                base.set("factor", repr(factor))
    ET.SubElement(root, _q("ssd:DefaultExperiment"), startTime=repr(system.start_time), stopTime=repr(system.stop_time))
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def write_ssp(path: Path, system: System) -> Path:
    """SystemStructure.ssd plus ``resources/*.fmu``, with fixed timestamps (reproducible)."""
    path = Path(path)
    entries = {"SystemStructure.ssd": system_structure(system)}
    for fmu in system.components.values():
        entries[f"resources/{Path(fmu).name}"] = Path(fmu).read_bytes()

    def write(tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            for name in sorted(entries):
                info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_STORED if name.endswith(".fmu") else zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                z.writestr(info, entries[name])

    return replace_atomically(path, write)  # a reader never sees half an archive


class SSPError(ValueError):
    """An SSP file that cannot be read; the message names the file and what is wrong."""


def read_ssp(path: Path, extract_to: Path) -> System:
    """Unpack an SSP and read its system (inline parameter values only). Anything
    unreadable is an :class:`SSPError` naming the SSP file (never the unpacked copy)."""
    path, extract_to = Path(path), Path(extract_to)
    if not path.is_file():
        raise SSPError(f"{path}: no such SSP file")
    try:
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
            if "SystemStructure.ssd" not in names:
                raise SSPError(f"{path}: not an SSP (no SystemStructure.ssd in the archive)")
            for name in names:  # nothing may land outside the extraction directory
                if name.startswith("/") or ".." in Path(name).parts:
                    raise SSPError(f"{path}: refused entry {name!r} (outside the archive)")
            z.extractall(extract_to)
    except zipfile.BadZipFile as exc:
        raise SSPError(f"{path}: not an SSP (not a zip archive: corrupt or truncated? {exc})") from None
    except (EOFError, zlib.error) as exc:
        raise SSPError(f"{path}: corrupt SSP archive ({exc})") from None
    try:
        root = ET.parse(extract_to / "SystemStructure.ssd").getroot()
    except ET.ParseError as exc:
        raise SSPError(f"{path}: SystemStructure.ssd is not valid XML ({exc})") from None
    try:
        return _system(root, extract_to, path)
    except SSPError:
        raise
    except (AttributeError, IndexError, TypeError, ValueError) as exc:
        raise SSPError(
            f"{path}: SystemStructure.ssd is not an SSP 1.0 system of this tool ({type(exc).__name__}: {exc})"
        ) from None


def _system(root, extract_to: Path, path: Path) -> System:
    sysel = root.find("ssd:System", NS)
    if sysel is None or sysel.find("ssd:Elements", NS) is None:
        raise SSPError(f"{path}: SystemStructure.ssd has no ssd:System with ssd:Elements")
    components, parameters = {}, {}
    for comp in sysel.find("ssd:Elements", NS).findall("ssd:Component", NS):
        name = comp.get("name")
        source = comp.get("source")
        if not name or not source:
            raise SSPError(f"{path}: a component lacks its name or source attribute")
        fmu = extract_to / source
        if not fmu.is_file():
            raise SSPError(f"{path}: component {name!r} refers to {source!r}, which the SSP does not contain")
        components[name] = fmu
        values = {}
        for p in comp.iterfind(
            "ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/"
            "ssv:ParameterSet/ssv:Parameters/ssv:Parameter",
            NS,
        ):
            v = list(p)[0]
            tag = v.tag.split("}")[1]
            raw = v.get("value")
            if tag == "Boolean" and raw not in ("true", "false"):
                raise SSPError(f"{path}: {name}.{p.get('name')} = {raw!r} is invalid: a Boolean is true or false")
            try:
                values[p.get("name")] = (
                    raw == "true" if tag == "Boolean" else int(raw) if tag == "Integer" else float(raw)
                )
            except (TypeError, ValueError):
                raise SSPError(f"{path}: {name}.{p.get('name')} = {raw!r} is not a valid {tag}") from None
        parameters[name] = values
    conns = sysel.find("ssd:Connections", NS)
    connections = [
        (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        for c in (conns.findall("ssd:Connection", NS) if conns is not None else [])
    ]
    for c in connections:
        if c[0] not in components or c[2] not in components:
            raise SSPError(f"{path}: connection {c[0]}.{c[1]} -> {c[2]}.{c[3]} names a component the SSP lacks")
    exp = root.find("ssd:DefaultExperiment", NS)
    try:
        start = float(exp.get("startTime", 0.0)) if exp is not None else 0.0
        stop = float(exp.get("stopTime", 30.0)) if exp is not None else 30.0
    except ValueError as exc:
        raise SSPError(f"{path}: DefaultExperiment: {exc}") from None
    return System(components, connections, parameters, start, stop, root.get("name", "ACMS"))


def ssp_system(path: Path, extract_to: Path) -> System:
    """The system an SSP file describes, unpacked into ``extract_to``; each FMU checked."""
    system = read_ssp(Path(path), Path(extract_to))
    for comp, fmu in system.components.items():
        check_fmu(fmu, f"{path}: component {comp!r} ({Path(fmu).relative_to(extract_to)})")
    return system
