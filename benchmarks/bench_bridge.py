"""Lockstep speed of the PX4 bridge with the plant FMU stepping, on 127.0.0.1.

    python benchmarks/bench_bridge.py [--fmu fmus/ACMSPlant.fmu] [--steps 1000] [--repeat 5]

A PX4 stand-in sends one HIL_ACTUATOR_CONTROLS per HIL_SENSOR, stamped with that sensor's
time as PX4 does; the bridge steps the plant FMU by 4 ms per message with its default,
realistic sensor noise on. Prints round trips per second (target >= 1000, four times PX4's
250 Hz), best of --repeat rounds of --steps round trips (the machine's other load shows in
the range printed beside it), and the latency of a round trip (median, 99th percentile).
"""

from __future__ import annotations

import argparse
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from acms_fmu.bridge.px4 import PX4Bridge, hover_control  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fmu", default="fmus/ACMSPlant.fmu")
    ap.add_argument("--steps", type=int, default=1000, help="round trips per round (default: %(default)s)")
    ap.add_argument("--repeat", type=int, default=5, help="rounds, best kept (default: %(default)s)")
    args = ap.parse_args(argv)
    b = PX4Bridge(Path(args.fmu), port=0)
    stop = threading.Event()
    th = threading.Thread(target=b.serve, args=(stop,), daemon=True)
    th.start()
    b.bound.wait(10)
    sock = socket.create_connection(("127.0.0.1", b.port), timeout=5)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.robust_parsing = True
    queue: list = []

    def next_sensor():
        # PX4 reads what it needs and drops the rest (GPS, state vectors): so do we, or the
        # queue grows by seven messages a step and rescanning it dominates
        while True:
            while queue:
                m = queue.pop(0)
                if m.get_type() == "HIL_SENSOR":
                    return m
            queue.extend(mav.parse_buffer(sock.recv(65536)) or [])

    assert not b.sensor_params.noise.is_off
    first = next_sensor()
    controls = [hover_control(b.params, b.mapping)] * 8 + [0.0] * 8

    def actuators(t_us: int) -> bytes:
        return mav.hil_actuator_controls_encode(t_us, controls, 128 | 1, 1).pack(mav)

    sock.sendall(actuators(first.time_usec))  # enter lockstep, drain the free-run
    time.sleep(0.2)
    sock.settimeout(0.05)
    try:
        while True:
            queue.extend(mav.parse_buffer(sock.recv(65536)) or [])
    except socket.timeout:
        pass
    sock.settimeout(5)
    t_us = [m for m in queue if m.get_type() == "HIL_SENSOR"][-1].time_usec  # the newest: lockstep waits on it
    queue.clear()
    held = b.stats.held_steps  # the drain above outlasts the lockstep timeout
    lat = np.empty((args.repeat, args.steps))
    walls = []
    for r in range(args.repeat):
        t0 = time.perf_counter()
        for k in range(args.steps):
            s = time.perf_counter()
            sock.sendall(actuators(t_us))
            t_us = next_sensor().time_usec
            lat[r, k] = time.perf_counter() - s
        walls.append(time.perf_counter() - t0)
    wall = min(walls)
    stop.set()
    sock.close()
    th.join(5)
    b.close()
    print(
        f"PX4 lockstep over TCP with the plant FMU stepping 4 ms per message, sensor noise on, "
        f"{args.repeat} rounds of {args.steps} round trips ({b.stats.held_steps - held} held steps)"
    )
    print(
        f"  round trips per second  {args.steps / wall:8.0f}   target >= 1000 (PX4 runs 250); best round, "
        f"rounds {args.steps / max(walls):.0f}-{args.steps / wall:.0f}"
    )
    print(f"  latency median          {np.median(lat) * 1e6:8.0f} us")
    print(f"  latency 99th percentile {np.percentile(lat, 99) * 1e6:8.0f} us")
    print(f"  simulated {args.steps * 0.004:.1f} s in {wall:.2f} s: real-time factor {args.steps * 0.004 / wall:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
