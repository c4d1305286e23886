"""Throughput of campaigns, measured side by side in one run.

    python benchmarks/bench_campaign.py [--flights 80] [--duration 30] [--repeat 3]

Prints:
- the single-core real-time factor of the helix in the compiled closed loop and in the
  Python loop (best of --repeat, with the range beside it: this shared 2-core machine
  varies by up to 1.7x from minute to minute);
- the per-task overhead of the Dask LocalCluster (an empty task's round trip, per task,
  with many in flight), beside the time of one run;
- runs per second and the aggregate real-time factor of a campaign of --flights helix
  flights (--duration s each) on 1 and on 2 workers, and the scaling ratio (target >= 1.8
  on 2 cores); with --flights 1000 the time of the 1000-flight target (<= 60 s).

Cluster start-up is left out (workers are started and warmed before the clock starts);
each campaign writes its table to a temporary directory.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def noop(x):
    return x


def loop_rtf(duration: float, repeat: int) -> tuple[list[float], list[float]]:
    from acms_fmu.sim.scenario import load_scenario
    from acms_fmu.sim.simulate import run_closed_loop

    scenario = load_scenario("helix", [f"duration={duration}", "uncertainty.uav_mass_scale=1.2"])
    run_closed_loop(scenario, progress=False)  # compiled code loaded
    compiled, python = [], []
    for _ in range(repeat):  # round by round, so that both see the same machine
        compiled.append(run_closed_loop(scenario, progress=False)[1]["realtime_factor"])
        python.append(run_closed_loop(scenario, progress=False, python_loop=True)[1]["realtime_factor"])
    return compiled, python


def spec_file(directory: Path, flights: int, duration: float) -> Path:
    path = directory / "bench.toml"
    path.write_text(f"""\
scenario = "helix"
seed = 1
samples = {flights // 2}
[set]
duration = {duration}
[factors]
"controller.adaptation" = {{ values = [true, false] }}
"uncertainty.uav_mass_scale" = {{ uniform = [0.5, 1.5] }}
"uncertainty.uav_inertia_scale" = {{ uniform = [0.5, 1.5] }}
"uncertainty.arm_mass_scale" = {{ uniform = [0.5, 1.5] }}
""")
    return path


def campaign(workers: int, spec_path: Path, out: Path) -> tuple[float, float, int, int]:
    """(wall s, per-task overhead s, runs, runs not completed) of the spec on a LocalCluster
    of `workers`."""
    from distributed import Client, LocalCluster

    from acms_fmu.studies.campaign import load_spec, run_campaign, warm_up_worker

    with (
        LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        client.run(warm_up_worker)
        n = 400
        t0 = time.perf_counter()
        client.gather([client.submit(noop, i, pure=False) for i in range(n)])
        overhead = (time.perf_counter() - t0) / n
        spec = load_spec(spec_path)
        t0 = time.perf_counter()
        result = run_campaign(
            spec,
            out,
            scheduler=cluster.scheduler_address,
            progress=False,
            dashboard=False,
            log=lambda *a: None,
            figures=False,
        )
        wall = time.perf_counter() - t0
    return wall, overhead, result["runs"], result["failed"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--flights", type=int, default=80, help="helix flights per campaign (default: %(default)s)")
    ap.add_argument("--duration", type=float, default=30.0, help="s per flight (default: %(default)s)")
    ap.add_argument("--repeat", type=int, default=3, help="rounds of the single-core comparison")
    args = ap.parse_args()

    compiled, python = loop_rtf(args.duration, args.repeat)
    print(f"helix {args.duration:g} s, one core, real-time factor (best of {args.repeat}, range):")
    print(f"  compiled closed loop  {max(compiled):7.0f}  ({min(compiled):.0f}-{max(compiled):.0f})")
    print(f"  Python loop           {max(python):7.0f}  ({min(python):.0f}-{max(python):.0f})")
    print(f"  ratio                 {max(compiled) / max(python):7.2f}")
    run_s = args.duration / max(compiled)
    with tempfile.TemporaryDirectory(prefix="acms_bench_campaign_") as tmp:
        spec = spec_file(Path(tmp), args.flights, args.duration)
        rates = {}
        for workers in (1, 2):
            wall, overhead, runs, failed = campaign(workers, spec, Path(tmp) / f"out{workers}")
            rates[workers] = runs / wall
            print(
                f"{workers} worker(s): {runs} flights in {wall:.1f} s: {runs / wall:.1f} runs/s, aggregate "
                f"real-time factor {runs * args.duration / wall:.0f}; per-task overhead "
                f"{1e3 * overhead:.2f} ms (one run: {1e3 * run_s:.0f} ms); {failed} diverged"
            )
        print(f"scaling 2 workers / 1 worker: {rates[2] / rates[1]:.2f} (target >= 1.8 on 2 cores)")
        print(f"1000 flights of {args.duration:g} s at the 2-worker rate: {1000 / rates[2]:.0f} s (target <= 60 s)")


if __name__ == "__main__":
    main()
