"""Peak memory of ``acms simulate helix`` against the simulated duration (the recorder
spools rows to disk beyond Recorder.MEMORY_ROWS: acms_fmu/sim/report.py).

    python benchmarks/bench_memory.py                       # 60 s, 3600 s, 36000 s (a few minutes)
    python benchmarks/bench_memory.py --durations 200 2000  # what tests/test_recorder_memory.py runs
    python benchmarks/bench_memory.py --json                # one JSON object on stdout

Each run is a child process (``python -m acms_fmu.cli simulate helix --duration D
--no-replay --quiet``, outputs in a temporary folder); its peak RSS is its own
(os.wait4's ru_maxrss), with its wall time and the size of its timeseries.csv.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run_peak_rss(duration: float, out: Path) -> dict:
    """One child run of duration s into out: peak RSS (MB), wall time (s), CSV size (MB)."""
    cmd = [
        sys.executable,
        "-m",
        "acms_fmu.cli",
        "simulate",
        "helix",
        "--duration",
        f"{duration:g}",
        "--no-replay",
        "--quiet",
        "--out",
        str(out),
    ]
    t0 = time.perf_counter()
    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)
    err = child.stderr.read().decode()
    child.stderr.close()
    if child.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: exit {child.returncode}\n{err}")
    return {
        "duration_s": duration,
        "peak_rss_mb": usage.ru_maxrss / 1024,  # Linux: kB
        "wall_s": time.perf_counter() - t0,
        "csv_mb": (out / "timeseries.csv").stat().st_size / 1e6,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[60.0, 3600.0, 36000.0], help="simulated s")
    ap.add_argument("--json", action="store_true", help="print the results as one JSON object")
    args = ap.parse_args(argv)
    results = []
    with tempfile.TemporaryDirectory(prefix="acms_bench_memory_") as tmp:
        for d in args.durations:
            out = Path(tmp) / f"helix-{d:g}"
            results.append(run_peak_rss(d, out))
            if not args.json:
                r = results[-1]
                print(
                    f"helix {d:>8g} s: peak RSS {r['peak_rss_mb']:6.0f} MB, wall {r['wall_s']:6.1f} s, "
                    f"timeseries.csv {r['csv_mb']:7.0f} MB",
                    flush=True,
                )
            for p in out.iterdir():  # the 10 h CSV is 5 GB: not kept while the next runs
                p.unlink()
    if args.json:
        print(json.dumps({"runs": results}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
