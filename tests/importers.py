"""Run an SSP with another FMI importer and save the plant's states.

    python tests/importers.py libcosim fmus/ACMS.ssp --steps 300 --out states.npy
    python tests/importers.py ecospy fmus/ACMS.ssp --steps 300 --out states.npy

libcosim (Open Simulation Platform, libcosimpy) and ecos (ecospy, needs the Debian package
libtbb12) are independent C++ co-simulation engines; the tests use them to show that
the FMUs and the SSP run outside our own master. Each runs in a process of its own (an
importer owns its process' FMU state). Each row holds the plant's [xi, xi_dot] after a
step (t = (k + 1) dt).
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np


def run_libcosim(ssp: str, steps: int, step: float) -> np.ndarray:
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


def run_ecospy(ssp: str, steps: int, step: float) -> np.ndarray:
    from ecospy import EcosSimulation

    import zipfile
    from xml.etree import ElementTree as ET

    from acms_fmu.cosim.ssp import NS

    with zipfile.ZipFile(ssp) as z:  # ecos applies parameter sets by name
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    pset = root.find(".//ssv:ParameterSet", NS)
    sim = EcosSimulation(step_size=step, ssp_path=ssp)
    sim.init(parameter_set=pset.get("name") if pset is not None else None)
    names = [f"plant::xi[{i}]" for i in range(1, 9)] + [f"plant::xi_dot[{i}]" for i in range(1, 9)]
    rows = []
    for _ in range(steps):
        sim.step()
        rows.append([sim.get_real(n) for n in names])
    sim.terminate()
    return np.array(rows)  # not sim.free(): see main()


IMPORTERS = {"libcosim": run_libcosim, "ecospy": run_ecospy}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("importer", choices=sorted(IMPORTERS))
    ap.add_argument("ssp")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--step", type=float, default=0.01)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    np.save(args.out, IMPORTERS[args.importer](args.ssp, args.steps, args.step))
    # The engines free their FMU instances, pythonfmu's Python objects among them, in C++
    # destructors that can run while the interpreter shuts down; with ecos that corrupted
    # the heap in about one run of five. The results are saved: leave without them.
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    sys.exit(main())
