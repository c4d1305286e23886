"""The closed loop as a :class:`System` (components, connections, parameter values):
from a scenario (its FMU parameters) or from an SSP file; FMU files checked on the way."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from .ports import CosimError

if TYPE_CHECKING:
    from ..sim.scenario import Scenario

KIND = {"hover": 0, "helix": 1, "infinity": 2}

COMPONENTS = {"reference": "ACMSReference", "controller": "ACMSController", "plant": "ACMSPlant"}


@dataclass
class System:
    """Components (name -> FMU file), connections and parameter values of a closed loop."""

    components: dict[str, Path]
    connections: list[tuple[str, str, str, str]]  # (from element, from connector, to element, to connector)
    parameters: dict[str, dict[str, float | int | bool]] = field(default_factory=dict)
    start_time: float = 0.0
    stop_time: float = 30.0
    name: str = "ACMS"


def closed_loop_connections(n_rotors: int = 8) -> list[tuple[str, str, str, str]]:
    """reference -> controller <- plant, controller -> plant, element by element."""
    c = []
    for sig in ("xi_d", "xi_d_dot", "xi_d_ddot"):
        c += [("reference", f"{sig}[{i}]", "controller", f"{sig}[{i}]") for i in range(1, 9)]
    for sig in ("xi", "xi_dot"):
        c += [("plant", f"{sig}[{i}]", "controller", f"{sig}[{i}]") for i in range(1, 9)]
    c += [("controller", f"thrust[{i}]", "plant", f"thrust[{i}]") for i in range(1, n_rotors + 1)]
    c += [("controller", f"tension[{i}]", "plant", f"tension[{i}]") for i in range(1, 4)]
    return c


def scenario_parameters(scenario: Scenario) -> dict[str, dict]:
    """FMU parameter values {component: {variable: value}} for a scenario."""
    def physical(params, prefix=""):
        out = {}
        for section, values in params.to_dict().items():
            for name, v in values.items():
                key = f"{section}.{name}"
                if key in ("rotors.count", "rotors.spin_signs"):
                    continue
                if isinstance(v, list):
                    out.update({f"{prefix}{key}[{i + 1}]": float(x) for i, x in enumerate(v)})
                else:
                    out[prefix + key] = v if isinstance(v, (bool, int)) else float(v)
        return out

    s = scenario.integrator
    plant = physical(scenario.plant)
    plant.update({f"initial.xi[{i + 1}]": float(x) for i, x in enumerate(scenario.initial_xi)})
    plant.update({"integrator.method": 0 if s.method == "rk4" else 1, "integrator.max_step": s.max_step,
                  "integrator.rtol": s.rtol, "integrator.atol": s.atol})
    ctrl = physical(scenario.nominal_params(), "nominal.")
    g = scenario.gains
    if g.lam or g.kp or g.kv or g.k_pi:
        raise ValueError("the controller FMU takes gains as bandwidths: explicit lam/kp/kv/k_pi are in-process only")
    ctrl.update({f"gains.bandwidth[{i + 1}]": float(x) for i, x in enumerate(g.bandwidth)})
    ctrl.update({f"gains.delta_max[{i + 1}]": float(x) for i, x in enumerate(g.delta_max)})
    ctrl["gains.adaptation"] = bool(g.adaptation)
    ctrl["tendon_rule"] = 0 if scenario.tendon_rule == "force-sector" else 1
    traj = dict(scenario.trajectory)
    kind = traj.pop("kind")
    ref = {"kind": KIND[kind]}
    for k, v in traj.items():
        if isinstance(v, (list, tuple)):
            ref.update({f"{kind}.{k}[{i + 1}]": float(x) for i, x in enumerate(v)})
        else:
            ref[f"{kind}.{k}"] = float(v)
    return {"reference": ref, "controller": ctrl, "plant": plant}


def scenario_system(scenario: Scenario, fmu_dir: Path, controller_fmu: Path | None = None) -> System:
    """The closed loop of a scenario: the three FMUs of ``fmu_dir`` (each checked), their
    connections and the scenario's parameter values. ``controller_fmu`` replaces the
    controller by another FMU with the controller's variable interface
    (docs/fmu-variables.md); it receives the same parameters, so it must declare them."""
    fmu_dir = Path(fmu_dir)
    comps = {name: fmu_dir / f"{cls}.fmu" for name, cls in COMPONENTS.items()}
    if controller_fmu is not None:
        comps["controller"] = Path(controller_fmu)
    missing = [str(p) for p in comps.values() if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"FMUs not built: {', '.join(missing)} (run: acms build-fmus --out {fmu_dir})")
    for p in comps.values():
        check_fmu(p)
    return System(comps, closed_loop_connections(scenario.plant.rotors.count), scenario_parameters(scenario),
                  0.0, scenario.duration, scenario.name)


def ssp_system(path: Path, extract_to: Path) -> System:
    """The system an SSP file describes, unpacked into ``extract_to``; each FMU checked."""
    from .ssp import read_ssp

    system = read_ssp(Path(path), Path(extract_to))
    for comp, fmu in system.components.items():
        check_fmu(fmu, f"{path}: component {comp!r} ({Path(fmu).relative_to(extract_to)})")
    return system


def check_fmu(path: Path, label: str | None = None) -> None:
    """Refuse, in one line naming it, a file that is not a readable FMU (corrupt, truncated,
    not a zip, no modelDescription.xml, or a description fmpy cannot read)."""
    import zipfile

    from fmpy import read_model_description

    label = label or str(path)
    if not zipfile.is_zipfile(path):
        raise CosimError(f"{label}: not an FMU (not a zip archive: corrupt or truncated?)")
    try:
        with zipfile.ZipFile(path) as z:
            if "modelDescription.xml" not in z.namelist():
                raise CosimError(f"{label}: not an FMU (no modelDescription.xml)")
            bad = z.testzip()
        if bad is not None:
            raise CosimError(f"{label}: corrupt FMU ({bad} fails its checksum)")
        read_model_description(str(path))
    except CosimError:
        raise
    except Exception as exc:  # zlib errors, XML errors, fmpy's validation
        raise CosimError(f"{label}: unreadable FMU: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") \
            from None
