"""TOML files and text: the one reader of the project's files (parameters, scenarios,
campaign specs) and the one writer (parameters, scenarios and campaign records), and the one
spelling of a value in a message (:func:`shown`) and in a table cell (:func:`cell_text`).

Reading: a file is read only if it is a regular file below :data:`MAX_FILE_BYTES` (a
parameter file named ``/dev/zero`` read to the end of memory, a named pipe blocked); a
syntax error, a non-UTF-8 file or a missing one is a one-line ``ParameterError`` naming it.

It writes what ``tomllib`` reads back as the same data (TOML 1.0): tables of scalars, lists
and sub-tables. Strings are basic strings with every character TOML forbids unescaped
(``"``, ``\\``, the control characters U+0000-U+001F and U+007F) escaped; keys are bare where
TOML allows (``A-Za-z0-9_-``), quoted otherwise; floats keep their exact value (``repr``,
with ``inf`` and ``nan`` as TOML spells them). A value TOML cannot hold is refused with a
``TypeError`` or ``ValueError`` naming its key: an integer outside 64 bits, a string with a
lone surrogate (not encodable as UTF-8), ``None`` or any other type.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import re
import stat
import tomllib
from pathlib import Path
from typing import Any

#: the largest TOML file read: a scenario or parameter file is a few kB; a campaign spec
#: with long value lists stays far below a megabyte
MAX_FILE_BYTES = 1 << 20

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_SHORT_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}
_INT64 = (-(2**63), 2**63 - 1)


def toml_string(text: str, where: str = "value") -> str:
    """``text`` as a TOML basic string."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise ValueError(
            f"{where}: the string {text!r} cannot be written to TOML (it is not valid Unicode text)"
        ) from None
    out = []
    for ch in text:
        if ch in _SHORT_ESCAPES:
            out.append(_SHORT_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_key(key: Any, where: str = "key") -> str:
    """A key: bare if TOML allows it, else quoted."""
    if not isinstance(key, str):
        raise TypeError(f"{where}: a TOML key must be text, not {type(key).__name__} {key!r}")
    return key if _BARE_KEY.fullmatch(key) else toml_string(key, where)


def toml_value(v: Any, where: str = "value") -> str:
    """One value (scalar, list, or inline table) as TOML."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        if not _INT64[0] <= v <= _INT64[1]:
            raise ValueError(f"{where}: the integer {v} is outside TOML's 64-bit range")
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return repr(v)  # 'inf', '-inf' and the shortest round trip are all TOML floats
    if isinstance(v, str):
        return toml_string(v, where)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x, f"{where}[{i}]") for i, x in enumerate(v)) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{toml_key(k, where)} = {toml_value(x, f'{where}.{k}')}" for k, x in v.items()) + "}"
    if isinstance(v, (_dt.datetime, _dt.date, _dt.time)):
        return v.isoformat()
    raise TypeError(f"{where}: cannot write {type(v).__name__} {v!r} to TOML")


def dumps(data: dict) -> str:
    """TOML of nested tables: each table's scalars and lists first, then its sub-tables."""
    lines: list[str] = []

    def emit(path: list[str], table: dict) -> None:
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict)}
        subs = {k: v for k, v in table.items() if isinstance(v, dict)}
        name = ".".join(path)
        if path and (scalars or not subs):
            lines.append(f"\n[{name}]")
        for k, v in scalars.items():
            lines.append(f"{toml_key(k, name or 'key')} = {toml_value(v, f'{name}.{k}' if name else str(k))}")
        for k, v in subs.items():
            emit([*path, toml_key(k, name or "table")], v)

    emit([], data)
    return "\n".join(lines).lstrip("\n") + "\n"


def shown(v: Any) -> str:
    """A value as TOML for a message, or its repr where TOML cannot hold it."""
    try:
        return toml_value(v)
    except (TypeError, ValueError):
        return repr(v)


def cell_text(v: Any) -> str:
    """A value as a cell of a CSV file or a Markdown table: booleans, floats and lists as TOML
    spells them, strings bare, None empty, anything else as ``str``."""
    if v is None:
        return ""
    if isinstance(v, (bool, float, list, tuple)):
        return toml_value(list(v) if isinstance(v, tuple) else v)
    return str(v)


def load_file(path: str | Path, what: str = "TOML") -> dict:
    """A TOML file as a dict; ``what`` names the kind of file in errors ("scenario", ...)."""
    from ..validation import ParameterError

    path = Path(path)
    try:
        # opened without blocking (a named pipe would wait for a writer) and checked as opened
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except (FileNotFoundError, NotADirectoryError):
        raise ParameterError(f"{path}: no such {what} file") from None
    except IsADirectoryError:
        raise ParameterError(f"{path}: is a directory, not a {what} file") from None
    except OSError as exc:
        raise ParameterError(f"{path}: cannot read the {what} file ({exc.strerror})") from None
    with open(fd, "rb") as fh:
        info = os.fstat(fh.fileno())
        if stat.S_ISDIR(info.st_mode):
            raise ParameterError(f"{path}: is a directory, not a {what} file")
        if not stat.S_ISREG(info.st_mode):
            raise ParameterError(f"{path}: not a regular file (a device, pipe or socket): a {what} file must be one")
        data = fh.read(MAX_FILE_BYTES + 1)
    if len(data) > MAX_FILE_BYTES:
        raise ParameterError(f"{path}: larger than {MAX_FILE_BYTES // 1024} kB: not a {what} file")
    try:
        return tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise ParameterError(f"{path}: not a {what} file (not UTF-8 text)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: TOML syntax error: {exc}") from None
    except RecursionError:  # tomllib recurses per nesting level
        raise ParameterError(f"{path}: arrays or tables nested too deeply to be a {what} file") from None
