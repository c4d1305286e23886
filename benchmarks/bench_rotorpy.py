"""rotorpy as the anchor of the world model (issue 21): rotorpy's own ``Multirotor`` with its
Hummingbird parameters and this project's plant configured as that vehicle, the same rotor
speed commands (a 4 % step, then a different sinusoid per rotor) and the same constant wind
(3, -2, 0.5) m/s, stepped side by side at 0.01 s (tests/rotorpy_anchor.py: the mapping of
parameters and frames, and what differs from rotorpy's shipped vehicle).

    pip install rotorpy            # the bench extra: pip install -e '.[bench]'
    python benchmarks/bench_rotorpy.py               # 3 s
    python benchmarks/bench_rotorpy.py --duration 1

Prints the largest differences over the flight of each plant integrator from rotorpy, with
rotorpy integrating as it ships (scipy solve_ivp RK45, rtol 1e-3, atol 1e-6) and with tight
tolerances (rtol 1e-10, atol 1e-12): relative for rotor speeds, collective thrust, body drag
and the total body force; absolute for position, velocity and attitude. Both tight, what is
left is the model's difference (and the 1e-9 kg arm this plant carries); the rest is the
integrators', shown by rotorpy's own default against its tight self.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import rotorpy_anchor as anchor  # noqa: E402

from acms_fmu.model.plant import IntegratorSettings  # noqa: E402

ROTORPY = {
    "rotorpy RK45 (its default: rtol 1e-3, atol 1e-6)": None,
    "rotorpy RK45 rtol 1e-10, atol 1e-12": {"method": "RK45", "rtol": 1e-10, "atol": 1e-12},
}
PLANT = {
    "plant rk4, 0.01 s (the default sub-step)": IntegratorSettings("rk4", max_step=0.01),
    "plant rk4, 1 ms": IntegratorSettings("rk4", max_step=1e-3),
    "plant dopri5 rtol 1e-10, atol 1e-12": IntegratorSettings("dopri5", rtol=1e-10, atol=1e-12),
}
COLUMNS = (
    ("speeds", "rotor w", "rel"),
    ("thrust", "thrust", "rel"),
    ("drag", "body drag", "rel"),
    ("force", "body force", "rel"),
    ("position", "position m", "abs"),
    ("velocity", "velocity m/s", "abs"),
    ("attitude", "attitude rad", "abs"),
)


def row(label: str, d: dict) -> str:
    return f"{label:<44}" + "".join(f"{d[key]:>13.2e}" for key, _, _ in COLUMNS)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=3.0, help="s of flight (default 3)")
    ap.add_argument("--step", type=float, default=0.01, help="s, the communication step (default 0.01)")
    args = ap.parse_args(argv)
    if not anchor.rotorpy_available():
        print("rotorpy is not installed: pip install rotorpy (or pip install -e '.[bench]')")
        return 1
    import rotorpy  # noqa: F401
    from importlib.metadata import version

    print(
        f"rotorpy {version('rotorpy')}, Hummingbird, wind {tuple(float(w) for w in anchor.WIND)} m/s, {args.duration:g} s "
        f"in steps of {args.step:g} s"
    )
    flights, seconds = {}, {}
    for label, kwargs in ROTORPY.items():
        t0 = time.perf_counter()
        flights[label] = anchor.fly_rotorpy(args.duration, args.step, kwargs)
        seconds[label] = time.perf_counter() - t0
    anchor.fly_plant(0.02, args.step, IntegratorSettings())  # load the compiled kernels first
    for label, settings in PLANT.items():
        t0 = time.perf_counter()
        flights[label] = anchor.fly_plant(args.duration, args.step, settings)
        seconds[label] = time.perf_counter() - t0
    ref = flights[list(ROTORPY)[1]]
    final = ref["x"][-1]
    print(
        f"the flight (rotorpy tight): ends at ({final[0]:.3f}, {final[1]:.3f}, {final[2]:.3f}) m, "
        f"body drag {abs(ref['drag']).max():.3g} N at most, thrust {ref['thrust'].min():.3f}..{ref['thrust'].max():.3f} N"
    )
    print(f"{'largest difference from':<44}" + "".join(f"{name:>13}" for _, name, _ in COLUMNS))
    for rp_label in ROTORPY:
        print(f"-- against {rp_label}")
        for label in PLANT:
            print(row(label, anchor.differences(flights[label], flights[rp_label])))
    print("-- rotorpy's own integrator error")
    print(row("rotorpy default against rotorpy tight", anchor.differences(flights[list(ROTORPY)[0]], ref)))
    print("wall time (s, loaded machine): " + ", ".join(f"{k.split(' (')[0]} {v:.2f}" for k, v in seconds.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
