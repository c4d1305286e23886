"""numba caches a compiled function by its own source file only; a module whose compiled
code calls another module's is flushed by acms_fmu.model.compiled_cache when that module
changes (the compiled closed loop and the modal kernels rely on it)."""

import os
import subprocess
import sys
import textwrap

import pytest

DEP = "from numba import njit\n\n@njit(cache=True)\ndef f():\n    return {value}\n"
USER = textwrap.dedent("""
    import dep
    from numba import njit

    @njit(cache=True)
    def g():
        return dep.f()

    if {flush}:
        from acms_fmu.model.compiled_cache import flush_when_changed
        flush_when_changed([g], [dep], "user")
    print(g())
""")


def _run(tmp_path) -> int:
    r = subprocess.run(
        [sys.executable, "user.py"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(tmp_path)},
    )
    assert r.returncode == 0, r.stderr
    return int(r.stdout.split()[-1])


@pytest.mark.parametrize("flush", [True, False])
def test_a_changed_dependency_reaches_the_cached_caller(tmp_path, flush):
    (tmp_path / "user.py").write_text(USER.format(flush=flush))
    (tmp_path / "dep.py").write_text(DEP.format(value=1))
    assert _run(tmp_path) == 1
    (tmp_path / "dep.py").write_text(DEP.format(value=22))  # another size: numba's stamp of dep.py changes
    # numba alone serves the caller's stale machine code (the reason for the flush)
    assert _run(tmp_path) == (22 if flush else 1)
