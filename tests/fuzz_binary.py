"""What the C-API fuzz scripts (fmi2_fuzz.py, fmi3_fuzz.py) share: an unzipped FMU's model
description and its binary, opened with ctypes as a C host opens it, and the log its
callback collects."""

from __future__ import annotations

import ctypes as C
from pathlib import Path
from xml.etree import ElementTree as ET

#: (status, message) of every message the FMU logged, in order
LOG: list[tuple[int, str]] = []


def record(status: int, message: bytes | None) -> None:
    """The logger callbacks' one job: keep the message (any bytes: not all are UTF-8)."""
    LOG.append((status, (message or b"").decode("utf-8", "replace")))


class BinaryFMU:
    """An unzipped FMU: ``root``, its modelDescription.xml root element ``md``, model ``name``,
    ``token`` (FMI 3.0's instantiationToken, FMI 2.0's guid; bytes) and binary ``lib`` (a ctypes
    CDLL from binaries/<platform>/: linux64 or x86_64-linux)."""

    def __init__(self, root: Path, platform: str):
        self.root = root
        self.md = ET.parse(root / "modelDescription.xml").getroot()
        self.name = self.md.get("modelName")
        self.token = (self.md.get("instantiationToken") or self.md.get("guid")).encode()
        self.lib = C.CDLL(str(root / "binaries" / platform / f"{self.name}.so"))
