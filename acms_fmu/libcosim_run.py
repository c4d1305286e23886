"""Run an SSP with libcosim (Open Simulation Platform) and save the plant's states.

    python -m acms_fmu.libcosim_run fmus/ACMS.ssp --steps 300 --out states.npy

Used by the tests to show that the FMUs and the SSP run in a second, independent FMI
importer. libcosim loads FMUs in its own process state, so it runs in a process of its
own. Each row holds the plant's [xi, xi_dot] after a step (t = (k + 1) dt).
"""
from __future__ import annotations

import argparse
import sys

import numpy as np


def run(ssp: str, steps: int, step: float) -> np.ndarray:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(ssp, step_size=int(round(step * 1e9)))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    plant = ex.slave_index_from_instance_name("plant")
    vr = {v.name.decode(): v.reference for v in ex.slave_variables(plant)}
    refs = [vr[f"xi[{i}]"] for i in range(1, 9)] + [vr[f"xi_dot[{i}]"] for i in range(1, 9)]
    rows = []
    for _ in range(steps):
        if not ex.step(1):
            raise RuntimeError(f"libcosim step {len(rows)} failed")
        rows.append(obs.last_real_values(plant, refs))
    return np.array(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("ssp")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--step", type=float, default=0.01)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    np.save(args.out, run(args.ssp, args.steps, args.step))
    return 0


if __name__ == "__main__":
    sys.exit(main())
