"""A long run records in bounded memory (issue "Hostile inputs, round two", item 1): the
peak RSS of ``acms simulate helix`` for 2000 s (200 001 rows, spooled) is that of a 200 s
run (20 001 rows, held in memory) within a margin (measured before the figures moved to a
child process: 282 and 292 MB; 10 h since: 194 MB); before the
spool every row was held (raw rows, their table and the CSV's copy: 740 MB at 2000 s,
1.16 GB at 3600 s). Measured by benchmarks/bench_memory.py."""

import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_memory.py"


def test_peak_rss_does_not_grow_with_duration():
    out = subprocess.run(
        [sys.executable, str(BENCH), "--durations", "200", "2000", "--json"],
        capture_output=True,
        text=True,
        timeout=900,
        check=True,
    ).stdout
    short, long = json.loads(out)["runs"]
    assert long["csv_mb"] > 9 * short["csv_mb"]  # the long run did write all its rows
    assert long["peak_rss_mb"] < short["peak_rss_mb"] + 50, (short, long)
