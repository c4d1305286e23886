"""First and warm instantiation of each FMU, as a new machine sees them.

    python benchmarks/bench_startup.py [--fmus fmus]     # or: make bench

Each FMU is instantiated and initialized (where the compiled kernels load) in a fresh
Python process that has not imported acms_fmu, first with an empty bundle cache
(``ACMS_FMU_CACHE``: numba compiles the kernels, as on a fresh machine), then again
with that cache (warm). Targets: first <= 15 s, warm <= 1 s (2 cores).
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PROBE = """
import sys, time
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="bench")
t0 = time.perf_counter()
fmu.instantiate()
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
print(time.perf_counter() - t0)
fmu.terminate()
fmu.freeInstance()
"""


def instantiation_seconds(fmu: Path, cache: Path) -> tuple[float, float]:
    """(wall-clock seconds of instantiation + initialization, CPU seconds of the whole
    process): on this shared machine the CPU time varies less than the wall time."""
    env = {"ACMS_FMU_CACHE": str(cache), "PATH": "/usr/bin:/bin"}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run([sys.executable, "-c", PROBE, str(fmu)], capture_output=True, text=True, timeout=600, env=env)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"{fmu.name}: {r.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return float(r.stdout.split()[-1]), cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fmus", type=Path, default=Path("fmus"), help="folder with the built FMUs (default: fmus)")
    args = ap.parse_args()
    print("FMU instantiation + initialization in a fresh process, s (first: empty cache, numba compiles)")
    for name in ("ACMSPlant", "ACMSController", "ACMSReference"):
        with tempfile.TemporaryDirectory(prefix="acms_bench_cache_") as cache:
            t = time.perf_counter()
            first, first_cpu = instantiation_seconds(args.fmus / f"{name}.fmu", Path(cache))
            warm = min(instantiation_seconds(args.fmus / f"{name}.fmu", Path(cache))[0] for _ in range(3))
            wall = time.perf_counter() - t
        print(
            f"  {name:15s} first {first:6.1f} (process CPU {first_cpu:5.1f})  target <= 15    "
            f"warm {warm:5.2f}  target <= 1   ({wall:.0f} s in all)"
        )


if __name__ == "__main__":
    main()
