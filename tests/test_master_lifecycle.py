"""The co-simulation master's lifecycle as the bridges use it (issue 11, item 9): close is
idempotent and safe after a failed construction, a reset reuses the extracted FMU and
leaks nothing. Each case runs in a subprocess, since the failures it guards against are
segfaults and memory growth of the process."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
RESETS = 500
WARM_UP = 100  # resets before the baseline: allocator pools and import caches fill first
# RSS may grow by 10 kB a reset. Measured over 1000 resets: 1.2-3.7 MB, the FMU's Python
# slave objects that outlive fmi2FreeInstance (pythonfmu's, 1-4 kB a reset). Before: 580 MB
# (580 kB a reset), a reset extracted the FMU again and mapped another copy of its binary,
# and every Master stayed alive through its logger callback.
RSS_GROWTH_BOUND_KB = 10 * RESETS


def run_python(code: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], cwd=REPO, capture_output=True, text=True, timeout=timeout
    )


def test_close_twice_and_after_a_step_does_not_crash(fmus):
    r = run_python(f"""
        from acms_fmu.bridge.plant_host import FMUPlant
        p = FMUPlant({str(fmus / "ACMSPlant.fmu")!r}, 0.004)
        p.step([1.0] * 8, [0.0] * 3)
        p.close()
        p.close()
        p.master.close()
        print("survived")
    """)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "survived" in r.stdout


def test_failed_construction_frees_its_instances_and_extraction(fmus, tmp_path):
    r = run_python(f"""
        import tempfile
        tempfile.tempdir = {str(tmp_path)!r}
        from acms_fmu.cosim.master import Master
        from acms_fmu.cosim.system import System
        system = System({{"plant": {str(fmus / "ACMSPlant.fmu")!r}}}, [], {{"plant": {{"no.such": 1.0}}}},
                        0.0, 1.0, "t")
        try:
            Master(system, 0.01)
        except ValueError as exc:
            print("refused:", exc)
        print("survived")
    """)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "refused: plant has no parameter 'no.such'" in r.stdout and "survived" in r.stdout
    assert not list(tmp_path.glob("acms_cosim_*"))  # the half-made Master removed its extraction


def test_memory_is_flat_over_hundreds_of_resets(fmus):
    r = run_python(
        f"""
        from acms_fmu.bridge.plant_host import FMUPlant

        def rss_kb():
            with open("/proc/self/status") as f:
                return next(int(line.split()[1]) for line in f if line.startswith("VmRSS"))

        p = FMUPlant({str(fmus / "ACMSPlant.fmu")!r}, 0.004)
        for _ in range({WARM_UP}):
            p.reset()
        base = rss_kb()
        for _ in range({RESETS}):
            p.reset()
        p.step([1.0] * 8, [0.0] * 3)  # the last instances work
        print(rss_kb() - base)
    """,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    growth_kb = int(r.stdout.split()[-1])
    assert growth_kb < RSS_GROWTH_BOUND_KB, f"RSS grew by {growth_kb} kB over {RESETS} resets"


@pytest.mark.parametrize("calls", ["reset(); m.reset()", "close(); m.reset()"])
def test_reset_reuses_the_extraction(fmus, tmp_path, calls):
    """A reset instantiates from the directory extracted at construction; one after close
    (nothing left to instantiate from) is an error, not a crash."""
    r = run_python(f"""
        import tempfile
        tempfile.tempdir = {str(tmp_path)!r}
        from acms_fmu.cosim.master import Master
        from acms_fmu.cosim.system import System
        m = Master(System({{"plant": {str(fmus / "ACMSPlant.fmu")!r}}}, [], {{}}, 0.0, 1.0, "t"), 0.01)
        extracted = sorted(p.name for p in __import__("pathlib").Path(tempfile.tempdir).iterdir())
        try:
            m.{calls}
            m.do_step()
            print("stepped", m.time)
        except Exception as exc:
            print("error:", type(exc).__name__)
        print("dirs", extracted == sorted(p.name for p in __import__("pathlib").Path(tempfile.tempdir).iterdir()))
        m.close()
        print("survived")
    """)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "survived" in r.stdout
    if calls.startswith("reset"):
        assert "stepped 0.01" in r.stdout and "dirs True" in r.stdout
    else:
        assert "error:" in r.stdout
