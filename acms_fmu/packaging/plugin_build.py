"""``acms build-controller-fmu``: a user's controller class as a controller FMU.

The class's module file is bundled into the FMU's resources (``controller_module/``)
beside the package runtime every ACMS FMU carries; the class's keyword options
(``--option``) are written into the FMU's entry script; the FMU's slave is
:class:`~acms_fmu.fmu.plugin.PluginController` around the class. Only that one file is
bundled: what it imports (numpy, ``acms_fmu``, your own packages) must be importable
where the FMU runs; ``acms_fmu`` falls back to the FMU's bundled runtime.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..control.interfaces import load_controller_class, make_controller
from ..control.watchdog import DEFAULT_TIME_LIMIT_S, UserCodeError, Watchdog
from ..model.params import ACMSParams, ParameterError
from .build import build_fmu, source_hash

MODULE_DIR = "controller_module"  # in the FMU's resources
FMI_VERSIONS = ("2.0", "3.0")


def build_controller_fmu(
    spec: str,
    out: Path,
    name: str | None = None,
    option: str = "CONTROLLER",
    options: dict | None = None,
    time_limit: float = DEFAULT_TIME_LIMIT_S,
    fmi_version: str = "2.0",
) -> Path:
    """Build the controller FMU of class ``spec`` ("package.module:Class") as file ``out``;
    every instance builds the class as ``cls(nominal, **options)``. ``fmi_version`` "3.0":
    the FMI 3.0 FMU of it (:func:`~acms_fmu.packaging.fmi3.build_fmi3_fmu`, arrays for the
    vectors; it needs a C compiler).

    The class is built from the default parameters and its update run once on the level
    vehicle at rest, each within ``time_limit`` (s, the option ``--time-limit``), so that a
    class that fails, fails here (a ParameterError naming ``option``, or ``--option`` for
    options it refuses; a constructor or update that raises or does not return in time is
    named with the limit). ``name`` (default: the class's name) is the FMU's model
    identifier."""
    if fmi_version not in FMI_VERSIONS:
        raise ParameterError(f"--fmi-version {fmi_version!r} is invalid: must be one of {', '.join(FMI_VERSIONS)}")
    watchdog = Watchdog(time_limit, "--time-limit")
    cls = load_controller_class(spec, option)
    options = dict(options or {})
    options_json = json.dumps(options, sort_keys=True)
    if json.loads(options_json) != options:
        raise ParameterError(f"--option: {options!r} does not survive JSON (numbers, strings, booleans, lists)")
    z = np.zeros(8)
    try:
        probe = make_controller(cls, ACMSParams(), options, "--option" if options else option, watchdog).update(
            z, z, z, z, z, 0.01
        )
    except UserCodeError as exc:  # the class fails its check: refused like a wrong result (one line)
        raise ParameterError(str(exc)) from None
    if not (np.all(np.isfinite(probe.thrusts)) and np.all(np.isfinite(probe.tensions))):
        raise ParameterError(
            f"{option}: {cls.__module__}.{cls.__qualname__}.update() returned thrusts "
            f"{probe.thrusts.tolist()} and tensions {probe.tensions.tolist()} for the level vehicle "
            "at rest: they must be finite numbers (N)"
        )
    name = name or cls.__name__
    if not name.isidentifier():
        raise ParameterError(f"--name {name!r} is invalid: the model identifier must be a Python identifier")
    source = Path(inspect.getsourcefile(sys.modules[cls.__module__]))
    qualname = cls.__qualname__
    digest = source_hash()
    module_file = f"{MODULE_DIR}/{source.name}"
    guid_key = hashlib.sha256(f"{digest}\0{spec}\0{options_json}\0".encode() + source.read_bytes()).hexdigest()[:16]
    from ..fmu.plugin import controller_slave

    out = Path(out)
    slave = controller_slave(name, str(source.parent / "_"), source.name, qualname, spec, options)(
        instance_name="build"
    )
    with tempfile.TemporaryDirectory(prefix="acms_ctrl_fmu_") as tmp:
        # options inline, not a file: pythonfmu re-runs the entry script per instantiation with
        # the __file__ of its first import, whose folder a host may have deleted since
        expression = (
            f'importlib.import_module(_package + ".fmu.plugin").controller_slave('
            f'"{name}", __file__, "{module_file}", "{qualname}", "{spec}", '
            f'importlib.import_module("json").loads({options_json!r}))'
        )
        built = build_fmu(
            name,
            Path(tmp),
            digest,
            slave_class=expression,
            resources={module_file: source},
            slave=slave,
            guid_key=guid_key,
            fmu_state=False,
        )
        if fmi_version == "3.0":
            from .fmi3 import build_fmi3_fmu

            built = build_fmi3_fmu(built, Path(tmp) / "fmi3")
            if built is None:
                raise ParameterError(
                    "--fmi-version 3.0 needs a C compiler ($CC, gcc or cc) for the FMI 3.0 layer: "
                    "none works here (the log says why); --fmi-version 2.0 builds without one"
                )
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(built), out)
    return out
