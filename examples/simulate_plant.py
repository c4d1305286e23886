"""Simulate the plant FMU alone with fmpy, the way fmpy users do: an input table.

    python examples/simulate_plant.py fmus/ACMSPlant.fmu --out plant.png

The UAV hovers on equal thrusts; at 1 s tendon 1 is pulled with 3 N, the arm bends
toward +X_q and, without a controller, the vehicle starts to pitch.
"""

import argparse
import math

import numpy as np
from fmpy import simulate_fmu
from matplotlib.figure import Figure


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("fmu", nargs="?", default="fmus/ACMSPlant.fmu")
    ap.add_argument("--out", default="plant.png", help="plot file")
    args = ap.parse_args()

    n, mass, g, cant = 8, 3.2 + 3 * 0.091 + 0.0257, 9.80665, math.radians(25)
    hover = mass * g / (n * math.cos(cant))
    names = [f"thrust[{i}]" for i in range(1, n + 1)] + ["tension[1]"]
    rows = [(0.0, *[hover] * n, 0.0), (1.0, *[hover] * n, 0.0), (1.0, *[hover] * n, 3.0), (3.0, *[hover] * n, 3.0)]
    signals = np.array(rows, dtype=[("time", float)] + [(nm, float) for nm in names])
    result = simulate_fmu(
        args.fmu,
        stop_time=3.0,
        output_interval=0.01,
        input=signals,
        output=["position[3]", "euler[2]", "arm.q1", "energy"],
    )
    fig = Figure(figsize=(8, 6), layout="constrained")
    for ax, name in zip(fig.subplots(4, 1, sharex=True), result.dtype.names[1:]):
        ax.plot(result["time"], result[name])
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
    fig.axes[-1].set_xlabel("t [s]")
    fig.savefig(args.out, dpi=100)
    print(
        f"final altitude {result['position[3]'][-1]:.4f} m, pitch {result['euler[2]'][-1]:.4f} rad, "
        f"arm bend {result['arm.q1'][-1]:.4f} rad; plot in {args.out}"
    )


if __name__ == "__main__":
    main()
