"""An explicit environment for a non-Python FMI tool that runs these (pythonfmu) FMUs.

The FMUs find the Python that built them by themselves (``fmu/bootstrap.py``). This is
the fallback for pointing a host at another installation: preload its libpython and
set PYTHONHOME and PYTHONPATH to an installation that has numpy, scipy and numba.
"""

from __future__ import annotations

import os
import shlex
import site
import sys
import sysconfig
from pathlib import Path


def environment() -> dict[str, str]:
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    ldlib = sysconfig.get_config_var("LDLIBRARY") or f"libpython{sys.version_info.major}.{sys.version_info.minor}.so"
    lib = Path(libdir) / ldlib
    paths = [p for p in site.getsitepackages() + [site.getusersitepackages()] if Path(p).is_dir()]
    return {
        "LD_PRELOAD": str(lib),
        "PYTHONHOME": sys.base_prefix,
        "PYTHONPATH": os.pathsep.join(paths),
    }


def describe(shell: bool = False) -> str:
    env = environment()
    if shell:
        return "\n".join(f"export {k}={shlex.quote(v)}" for k, v in env.items())
    lib = Path(env["LD_PRELOAD"])
    lines = [
        f"Python {sys.version.split()[0]} at {sys.executable}",
        f"  LD_PRELOAD={env['LD_PRELOAD']}"
        + (
            ""
            if lib.exists()
            else "   (not found: this Python has no shared libpython; build one with --enable-shared)"
        ),
        f"  PYTHONHOME={env['PYTHONHOME']}",
        f"  PYTHONPATH={env['PYTHONPATH']}",
        'Set these in the environment of the FMI tool (e.g. eval "$(acms fmu-env --shell)"),',
        "then load fmus/*.fmu. Python hosts (fmpy, libcosimpy, ecospy) need none of it.",
    ]
    return "\n".join(lines)
