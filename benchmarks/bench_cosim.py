"""Speed of the FMUs, measured side by side in one run.

    python benchmarks/bench_cosim.py [--fmus fmus] [--duration 30]

Prints the real-time factor of: the plant FMU alone stepped by fmpy at 0.01 s with held
inputs; the three-FMU closed loop (helix) under the fmpy master; the same closed loop in
process; the same loop of the FMI 3.0 FMUs (``<fmus>/fmi3``) when they are built. The runs go round by round and each figure is the best of --repeat rounds,
with the range of the runs beside it: on this shared 2-core machine the same run varies by
a factor of up to 1.7 from minute to minute. Then: where a step of the Gauss-Seidel loop
goes, per FMI call; the compiled thrust allocation when the rotors saturate; and the warm
instantiation time of each FMU (extract + instantiate + initialize, in a fresh process
whose numba cache is warm).
"""

from __future__ import annotations

import argparse
import ctypes
import subprocess
import sys
import time
from pathlib import Path

NAMES = ("ACMSPlant", "ACMSController", "ACMSReference")


def plant_alone(fmu: Path, seconds: float) -> float:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    d = extract(str(fmu))
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plant")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    thrust = [vr[f"thrust[{i}]"] for i in range(1, 9)]
    out = [vr[f"xi[{i}]"] for i in range(1, 9)]
    vin = (ctypes.c_uint * 8)(*thrust)
    vout = (ctypes.c_uint * 8)(*out)
    bin_, bout = (ctypes.c_double * 8)(*[4.9] * 8), (ctypes.c_double * 8)()
    n = int(seconds / 0.01)
    t0 = time.perf_counter()
    t = 0.0
    for _ in range(n):  # what a master does per step: set the inputs, step, read the outputs
        s.dll.fmi2SetReal(s.component, vin, 8, bin_)
        s.dll.fmi2DoStep(s.component, t, 0.01, 1)
        s.dll.fmi2GetReal(s.component, vout, 8, bout)
        t += 0.01
    wall = time.perf_counter() - t0
    s.terminate()
    s.freeInstance()
    return seconds / wall


def warm_instantiation(fmu: Path) -> float:
    code = (
        "import time, sys; t0 = time.perf_counter(); from fmpy import extract, read_model_description; "
        "from fmpy.fmi2 import FMU2Slave; p = sys.argv[1]; md = read_model_description(p); d = extract(p); "
        "s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier, "
        "instanceName='x'); s.instantiate(); s.setupExperiment(startTime=0.0); s.enterInitializationMode(); "
        "s.exitInitializationMode(); print(time.perf_counter() - t0)"
    )
    subprocess.run([sys.executable, "-c", code, str(fmu)], check=True, capture_output=True)  # warms the cache
    r = subprocess.run([sys.executable, "-c", code, str(fmu)], check=True, capture_output=True, text=True)
    return float(r.stdout.strip().splitlines()[-1])


def step_breakdown(system, step: float, steps: int, skip: int = 300) -> list[tuple[str, float]]:
    """Median time (us) of each FMI call of a Gauss-Seidel step, over the steps after the
    first ``skip`` (the helix's saturated start). A transfer's get includes what the
    source computes on demand (the controller's command)."""
    import numpy as np
    from acms_fmu.cosim.master import Master

    clock = time.perf_counter
    with Master(system, step) as m:
        links = m._link_list
        sets = [link for link in links if link.last]  # one set per destination
        names = (
            [f"get {link.src.name} -> {link.dst.name}" for link in links]
            + [f"set {link.dst.name}" for link in sets]
            + [f"doStep {n}" for n, *_ in m._steppers]
        )
        t = np.empty((steps, len(names)))
        for k in range(steps):
            row = t[k]
            j = len(links)
            for i, (get, gargs, sbuf, put, pargs, daddr, nbytes, _, _) in enumerate(m._transfers):
                t0 = clock()
                get(*gargs)
                t1 = clock()
                ctypes.memmove(daddr, sbuf, nbytes)
                row[i] = t1 - t0
                if put is not None:
                    put(*pargs)
                    row[j] = clock() - t1
                    j += 1
            for i, (name, do_step, component, outs) in enumerate(m._steppers):
                t0 = clock()
                if do_step(component, m.time, m.step, 1, *outs) != 0:
                    raise RuntimeError(f"{name}: doStep refused at t = {m.time}")
                row[j + i] = clock() - t0
            m.time += m.step
    return list(zip(names, 1e6 * np.median(t[skip:], axis=0)))


def saturated_allocation_us(count: int = 2000) -> tuple[float, float]:
    """Median and maximum time (us) of one compiled thrust allocation on random wrenches
    the rotors cannot deliver (the bounded least-squares path)."""
    import numpy as np
    from acms_fmu.control.allocation_kernels import allocate_thrusts
    from acms_fmu.control.allocation import RotorAllocator
    from acms_fmu.model.params import ACMSParams

    r = RotorAllocator(ACMSParams())
    rng = np.random.default_rng(0)
    times = []
    while len(times) < count:
        w = rng.normal(size=6) * 20
        w[2] += 40
        t0 = time.perf_counter()
        _, feasible, _ = allocate_thrusts(w, r.constants)
        dt = time.perf_counter() - t0
        if not feasible:
            times.append(dt)
    times = 1e6 * np.array(times[10:])  # the first calls load the compiled code
    return float(np.median(times)), float(times.max())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fmus", default="fmus", help="directory of the built FMUs (default: %(default)s)")
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds per run (default: %(default)s)")
    ap.add_argument("--repeat", type=int, default=5, help="rounds, best kept (default: %(default)s)")
    args = ap.parse_args(argv)
    fmus = Path(args.fmus)
    if not all((fmus / f"{n}.fmu").is_file() for n in NAMES):
        print(f"FMUs missing in {fmus}: run make fmus")
        return 1

    from acms_fmu.cosim.run import run_cosim
    from acms_fmu.cosim.system import scenario_system
    from acms_fmu.sim.scenario import load_scenario
    from acms_fmu.sim.simulate import run_closed_loop

    scenario = load_scenario("helix", [f"duration={args.duration}"])
    system = scenario_system(scenario, fmus)
    fmi3 = fmus / "fmi3"  # the FMI 3.0 twins (acms build-fmus writes them with a C compiler)
    system3 = scenario_system(scenario, fmi3) if all((fmi3 / f"{n}.fmu").is_file() for n in NAMES) else None
    runs = {
        "plant": lambda: plant_alone(fmus / "ACMSPlant.fmu", args.duration),
        "gs": lambda: run_cosim(system, scenario.step, scenario.transient)[1]["realtime_factor"],
        "jacobi": lambda: run_cosim(system, scenario.step, scenario.transient, ordering="jacobi")[1]["realtime_factor"],
        "in-process": lambda: run_closed_loop(scenario, progress=False)[1]["realtime_factor"],
    }
    if system3 is not None:
        runs["gs3"] = lambda: run_cosim(system3, scenario.step, scenario.transient)[1]["realtime_factor"]
    # rounds of all four, so that a slow spell of the machine hits every figure alike
    seen: dict[str, list[float]] = {k: [] for k in runs}
    for r in range(args.repeat):
        for k, f in runs.items():
            seen[k].append(f())
        print(
            f"  round {r + 1}/{args.repeat}: " + ", ".join(f"{k} {v[-1]:.0f}" for k, v in seen.items()), file=sys.stderr
        )
    best = {k: max(v) for k, v in seen.items()}
    spread = lambda k: f"(runs {min(seen[k]):.0f}..{max(seen[k]):.0f})"
    print(f"real-time factors, {args.duration:g} s simulated at 0.01 s, one process, best of {args.repeat}")
    print(
        f"  plant FMU alone (fmpy FMU2Slave, held inputs)      {best['plant']:7.0f}   target >= 200  {spread('plant')}"
    )
    print(f"  closed loop of 3 FMUs, fmpy master, Gauss-Seidel   {best['gs']:7.0f}   target >= 100  {spread('gs')}")
    print(
        f"  closed loop of 3 FMUs, fmpy master, Jacobi         {best['jacobi']:7.0f}                  "
        f"{spread('jacobi')}"
    )
    if "gs3" in best:
        print(
            f"  the same, FMI 3.0 FMUs (fmus/fmi3), Gauss-Seidel   {best['gs3']:7.0f}                  {spread('gs3')}"
        )
    print(
        f"  the same closed loop in process (acms simulate)    {best['in-process']:7.0f}                  "
        f"{spread('in-process')}"
    )
    print(
        f"  FMU overhead on the closed loop: x{best['in-process'] / best['gs']:.2f} (Gauss-Seidel / in process "
        f"{best['gs'] / best['in-process']:.2f})"
    )
    parts = step_breakdown(system, scenario.step, int(round(args.duration / scenario.step)))
    print(f"per step of the Gauss-Seidel loop after the first 3 s, median us (sum {sum(v for _, v in parts):.0f})")
    for name, v in parts:
        print(f"  {name:<40} {v:6.1f}")
    med, worst = saturated_allocation_us()
    print(f"thrust allocation on wrenches the rotors cannot deliver: median {med:.1f} us, max {worst:.1f} us")
    print("warm instantiation in a fresh process (extract + instantiate + initialize), target < 2 s")
    for n in NAMES:
        print(f"  {n:<15} {warm_instantiation(fmus / f'{n}.fmu'):.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
