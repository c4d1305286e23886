"""Keeping numba's on-disk cache honest across modules.

numba keys a cached function on its own source file only: a compiled function that calls
compiled functions of another module keeps their old machine code after that module
changes. A module whose compiled code calls into others calls :func:`flush_when_changed`
once at import: its cache is cleared when any of those modules' sources changed since it
was compiled (a marker file beside the cache holds their hash).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from numba.core.registry import CPUDispatcher


def compiled(module) -> list:
    """The compiled functions defined in ``module`` (not those it imports)."""
    return [
        v for v in vars(module).values() if isinstance(v, CPUDispatcher) and v.py_func.__module__ == module.__name__
    ]


def flush_when_changed(dispatchers, dependencies, name: str) -> None:
    """Clear the cache of ``dispatchers`` (compiled functions of one module) when the source
    of any module in ``dependencies`` changed since they were cached; ``name`` names the
    marker file."""
    stamp = hashlib.sha256(b"".join(Path(m.__file__).read_bytes() for m in dependencies)).hexdigest()
    try:
        cache_dir = Path(dispatchers[0]._cache._cache_path)
    except (AttributeError, IndexError):  # numba's internals moved: the cache is then only per source file
        return
    marker = cache_dir / f"{name}.dependencies-sha256"
    try:
        if marker.is_file() and marker.read_text() == stamp:
            return
        for fn in dispatchers:
            fn._cache.flush()
        cache_dir.mkdir(parents=True, exist_ok=True)
        marker.write_text(stamp)
    except OSError:  # a read-only installation: numba then does not cache either
        pass
