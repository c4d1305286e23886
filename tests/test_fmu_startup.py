"""The plant FMU's log says where its start-up's time went (acms_fmu/fmu/base.py
load_compiled): one line with the imports, the build at fmi2Instantiate and the
initialization, each timed inside the slave, and whether numba compiled or loaded."""

import re
import time

from acms_fmu.fmu import base
from acms_fmu.fmu.plant import ACMSPlant


def _started(name: str):
    t0 = time.perf_counter()
    slave = ACMSPlant(instance_name=name)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    elapsed = time.perf_counter() - t0
    lines = [m.msg for m in slave.log_queue if ": start-up " in m.msg]
    return slave, elapsed, lines


def test_the_start_up_line_accounts_for_the_instantiation_and_initialization():
    _, elapsed, lines = _started("first")
    assert len(lines) == 1, lines  # one line, not one per phase
    line = lines[0]
    phases = dict((name, float(s)) for name, s in re.findall(r"(?:: |, )([a-z][a-zA-Z0-9' ]+?) (\d+\.\d) s", line))
    assert "model build at fmi2Instantiate" in phases and "initialization with the model's kernels" in phases, line
    timed = sum(s for name, s in phases.items() if name != "imports")
    # the phases cover the constructor and fmi2ExitInitializationMode (not pythonfmu's own set-up):
    # they add up to the time the host waited, to the 0.1 s the line prints per phase
    assert timed <= elapsed + 0.1 and timed >= 0.8 * elapsed - 0.2, (line, elapsed)
    assert "numba compiled" in line or "loaded from numba's cache" in line
    _, _, again = _started("second")
    assert len(again) == 1 and "imports" not in again[0]  # once per process: the modules are imported


def test_functions_compiled_are_the_cache_files_written_since(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert base.numba_cache() == tmp_path
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "step.f-1.py311.1.nbc").write_bytes(b"")  # loaded, not written now
    wall = time.time() + 1e-3
    time.sleep(0.01)
    (tmp_path / "new.f-2.py311.1.nbc").write_bytes(b"")
    (tmp_path / "new.f-2.py311.nbi").write_bytes(b"")  # an index, not compiled code
    assert base.compiled_since(wall) == 1


def test_a_cosim_knows_before_instantiating_whether_the_fmus_compile(tmp_path, monkeypatch):
    # acms cosim (make demo) says it compiles before the FMUs' silent first instantiation:
    # an FMU's bundle compiles unless numba's cache of its staged sources holds compiled code
    import zipfile

    from acms_fmu.cosim.run import fmus_compile

    digest = "0123456789abcdef"  # sources other than this checkout's
    fmu = tmp_path / "ACMSPlant.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr(f"resources/acms_fmu_bootstrap_{digest}.py", "")
    foreign = tmp_path / "Other.fmu"
    with zipfile.ZipFile(foreign, "w") as z:
        z.writestr("modelDescription.xml", "")  # not built by acms: not counted
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("ACMS_FMU_CACHE", str(tmp_path / "cache"))
    assert fmus_compile([fmu, foreign])
    cache = tmp_path / "cache" / digest / f"acms_fmu_{digest}" / "model" / "kernels" / "__pycache__"
    cache.mkdir(parents=True)
    (cache / "step.rk4_advance-56.py311.1.nbc").write_bytes(b"")
    assert not fmus_compile([fmu, foreign])
    assert not fmus_compile([foreign])
