"""Compile the FMI 2.0 layer (``fmi2_shim.c``) that an FMU's binary is, in front of pythonfmu's.

pythonfmu 0.7's native library returns fmi2OK for calls its Python side refuses and
crashes on arguments it does not check; its sources are not in its distribution, so it
cannot be rebuilt. ``fmi2_shim.c`` is a layer of our own instead (see its header): the
FMU's ``binaries/linux64/<model>.so``, forwarding to pythonfmu's library bundled beside it
as ``pythonfmu-export.so``. It is compiled here with the system C compiler (``$CC``, else
gcc or cc), the FMU's GUID written in. Without a compiler the FMU is built as pythonfmu
makes it, with a log line saying so.
"""

from __future__ import annotations

import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from ..fmu import bootstrap

SOURCE = Path(__file__).with_name("fmi2_shim.c")
#: the FMI 3.0 layer: FMI 3.0 in front of the FMI 2.0 layer, which it compiles in (see its header)
SOURCE_FMI3 = Path(__file__).with_name("fmi3_shim.c")
#: pythonfmu's library inside the FMU, beside the layer (the name fmi2_shim.c opens, and the
#: FMU's bootstrap knows for its exit fix)
PYTHONFMU_LIBRARY = bootstrap.PYTHONFMU_LIBRARY
log = logging.getLogger(__name__)


def c_compiler() -> str | None:
    """The C compiler: ``$CC`` when set (None if it is not a program), else gcc or cc."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc)
    return shutil.which("gcc") or shutil.which("cc")


def compile_shim(guid: str) -> bytes | None:
    """The layer's shared library for an FMU of this GUID, or None (logged) without a
    working C compiler."""
    return _compile(
        SOURCE, guid, "the FMI 2.0 status layer (refused calls return fmi2OK, unchecked arguments reach pythonfmu)"
    )


def compile_fmi3_shim(token: str, variables_header: str) -> bytes | None:
    """The FMI 3.0 binary of an FMU of this instantiation token whose variables
    ``variables_header`` declares (``ACMS_FMI3_VARIABLES``, see fmi3_shim.c), or None
    (logged) without a working C compiler."""
    return _compile(SOURCE_FMI3, token, "FMI 3.0 (its binary is this layer)", variables_header)


def _compile(source: Path, guid: str, without: str, header: str | None = None) -> bytes | None:
    cc = c_compiler()
    if cc is None:
        log.warning("no C compiler (CC=%s, gcc, cc): FMUs are built without %s", os.environ.get("CC", ""), without)
        return None
    with tempfile.TemporaryDirectory(prefix="acms_fmu_shim_") as tmp:
        out = Path(tmp) / "shim.so"
        cmd = [cc, "-shared", "-fPIC", "-O2", "-fvisibility=hidden", f'-DACMS_FMU_GUID="{guid}"', "-o", str(out)]
        if header is not None:
            (Path(tmp) / "variables.h").write_text(header)
            cmd += ["-include", str(Path(tmp) / "variables.h"), f"-I{source.parent}"]
        cmd += [str(source), "-ldl"]
        try:
            subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=120)
        except (OSError, subprocess.SubprocessError) as exc:
            detail = getattr(exc, "stderr", "") or exc
            log.warning("the C compiler %s failed (%s): FMUs are built without %s", cc, detail, without)
            return None
        return out.read_bytes()
