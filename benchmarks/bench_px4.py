"""Lockstep real-time factor with the real PX4 SITL, and where the wall-clock time goes.

    python benchmarks/bench_px4.py                       # archive from ACMS_PX4_SITL
    python benchmarks/bench_px4.py --px4 ~/px4-sitl.tar.gz    # an archive of bin/px4 and etc/ (see docs/px4.md)
    python benchmarks/bench_px4.py --hover 20 --fmu fmus/ACMSPlant.fmu

For each pacing, one run (tests/px4_sitl.py: the archive unpacked, the airframe of `acms
bridge airframe`, `acms bridge px4` and PX4 on a free instance): boot, arm, take off over
MAVLink, then hover for --hover wall-clock seconds with no ground station listening, and
the real-time factor is PX4's simulated clock (vehicle_local_position's timestamp) over the
wall clock in that hover. Pacings: real time (the bridge's --speed 1, PX4_SIM_SPEED_FACTOR 1,
as Gazebo paces PX4) and as fast as both sides can go (--speed 0; PX4_SIM_SPEED_FACTOR 10 so
that PX4's loss timeouts allow for it). Printed side by side with the bridge's share of its
lockstep time (from its log at disconnect): stepping the plant FMU, its own messages, waiting
for PX4, pacing. Target: >= 5 as fast as possible, with nothing else running on the machine.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
import px4_sitl  # noqa: E402

PACINGS = (("real time", ["--speed", "1"], "1"), ("as fast as possible", ["--speed", "0"], "10"))
TAKEOFF_REACHED_M = 2.0  # m: the hover is measured once the truth is this high
SETTLE_S = 2.0  # s of PX4's time after reaching it
BRIDGE_SPLIT = re.compile(
    r"([0-9.]+) s in lockstep: ([0-9.]+) s stepping the plant, ([0-9.]+) s waiting for PX4, "
    r"([0-9.]+) s pacing"
)


def px4_clock_s(sitl: px4_sitl.Sitl) -> float:
    """PX4's simulated time (s) from its newest vehicle_local_position."""
    return int(sitl.listen("vehicle_local_position")["timestamp"].split()[0]) * 1e-6


def run(archive: Path, fmu: Path, bridge_args: list[str], speed_factor: str, hover_s: float) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-px4-") as workdir:
        sitl = px4_sitl.Sitl(
            archive, Path(workdir), fmu, bridge_args=bridge_args, px4_env={"PX4_SIM_SPEED_FACTOR": speed_factor}
        )
        try:
            sitl.px4.wait_for(r"Ready for takeoff", px4_sitl.START_TIMEOUT_S)
            gcs = sitl.gcs()
            try:
                gcs.wait(lambda link: link.local_position(), px4_sitl.WALL_TIMEOUT_S, "PX4's telemetry")
                px4_sitl.take_off(sitl, gcs, TAKEOFF_REACHED_M)
                px4_sitl.hold(gcs, SETTLE_S)
            finally:
                gcs.close()  # no ground station's parsing in the measurement
            wall0, sim0 = time.monotonic(), px4_clock_s(sitl)
            time.sleep(hover_s)
            wall1, sim1 = time.monotonic(), px4_clock_s(sitl)
        finally:
            sitl.stop()
        split = BRIDGE_SPLIT.search(sitl.bridge.log_path.read_text())
    total, step, wait, pace = (float(v) for v in split.groups())
    return {
        "rtf": (sim1 - sim0) / (wall1 - wall0),
        "plant": step / total,
        "wait": wait / total,
        "pace": pace / total,
        "bridge": (total - wait - pace) / total,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--px4",
        default=os.environ.get(px4_sitl.ARCHIVE_ENV),
        help=f"PX4 SITL archive (default: ${px4_sitl.ARCHIVE_ENV})",
    )
    ap.add_argument("--fmu", default=str(ROOT / "fmus" / "ACMSPlant.fmu"), help="plant FMU (default: %(default)s)")
    ap.add_argument(
        "--hover", type=float, default=10.0, help="wall-clock seconds of hover measured (default: %(default)s)"
    )
    args = ap.parse_args(argv)
    if not args.px4 or not Path(args.px4).is_file():
        ap.error(f"no PX4 SITL archive: {px4_sitl.HOW_TO_GET}, or pass --px4 ARCHIVE")
    if not Path(args.fmu).is_file():
        ap.error(f"--fmu {args.fmu}: no such FMU (make fmus)")
    print(
        f"{'pacing':<22}{'real-time factor':>18}{'plant step':>12}{'bridge msgs':>13}{'waiting PX4':>13}{'pacing':>9}"
    )
    for name, bridge_args, speed_factor in PACINGS:
        r = run(Path(args.px4), Path(args.fmu), bridge_args, speed_factor, args.hover)
        print(
            f"{name:<22}{r['rtf']:>18.2f}{r['plant']:>12.0%}{r['bridge'] - r['plant']:>13.0%}{r['wait']:>13.0%}"
            f"{r['pace']:>9.0%}",
            flush=True,
        )
    print("shares: of the bridge's wall-clock time in lockstep (boot, takeoff and hover)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
