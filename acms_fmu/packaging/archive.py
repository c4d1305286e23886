"""An FMU's zip archive, written reproducibly (the FMI 2.0 FMUs of :mod:`.build`, their FMI 3.0
twins of :mod:`.fmi3`): the same entries give the same bytes."""

from __future__ import annotations

import zipfile
from pathlib import Path

_FIXED_TIME = (1980, 1, 1, 0, 0, 0)


def write_archive(out: Path, entries: dict[str, bytes]) -> None:
    """An FMU's zip archive of {path: bytes}, reproducibly: entries sorted, fixed timestamps,
    binaries executable; written beside and moved into place."""
    tmp = out.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for fname in sorted(entries):
            info = zipfile.ZipInfo(fname, date_time=_FIXED_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o755 if fname.startswith("binaries/") else 0o644) << 16
            z.writestr(info, entries[fname])
    tmp.replace(out)
