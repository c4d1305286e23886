"""What a non-Python FMI tool needs in its environment to run these (pythonfmu) FMUs.

The FMUs' binaries do not link libpython: inside a Python host they reuse the running
interpreter; a plain C host must preload libpython and point PYTHONHOME and PYTHONPATH
at an installation that has numpy, scipy and numba.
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
    lines = [f"Python {sys.version.split()[0]} at {sys.executable}",
             f"  LD_PRELOAD={env['LD_PRELOAD']}" + ("" if lib.exists() else "   (not found: this Python has no shared "
                                                                          "libpython; build one with --enable-shared)"),
             f"  PYTHONHOME={env['PYTHONHOME']}", f"  PYTHONPATH={env['PYTHONPATH']}",
             "Set these in the environment of the FMI tool (e.g. eval \"$(acms fmu-env --shell)\"),",
             "then load fmus/*.fmu. Python hosts (fmpy, libcosimpy, ecospy) need none of it."]
    return "\n".join(lines)
