"""The ``acms`` command line."""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from .params import ACMSParams, ParameterError

EXAMPLES = """\
examples:
  acms simulate helix               the paper's helix, closed loop, outputs in out/helix
  acms simulate infinity --duration 20 --set controller.adaptation=false
  acms simulate helix --set uncertainty.uav_mass_scale=1.2 --out out/helix-heavy
  acms reproduce                    both flights, robustness and adaptation runs, summary table
  acms build-fmus                   fmus/ACMSPlant.fmu, ACMSController.fmu, ACMSReference.fmu, ACMS.ssp
  acms cosim helix                  the helix through the three FMUs (fmpy master), outputs in out/cosim-helix
  acms cosim fmus/ACMS.ssp --ordering jacobi
  acms view out/helix               3-D replay of a run: out/helix/replay.html (one file, opens offline)
  acms fmu-env                      environment a non-Python FMI tool needs to load the FMUs
  acms bridge px4                   PX4 simulator API on 127.0.0.1:4560 (lockstep), the plant FMU as vehicle
  acms demo                         open-loop run, outputs in out/demo
  acms demo --duration 10 --tension 6 --out /tmp/run
  acms params                       print the default parameters as TOML
  acms params --check my.toml       validate a parameter file
  acms demo --params my.toml        run with parameters from a file
"""


def _load_params(path: str | None) -> ACMSParams:
    return ACMSParams.from_toml(path) if path else ACMSParams()


def _cmd_demo(args) -> int:
    from .demo import run_open_loop
    from .dynamics import ACMSModel

    model = ACMSModel(_load_params(args.params))
    out = Path(args.out)
    m = run_open_loop(out, duration=args.duration, tension=args.tension, model=model)
    print(f"open-loop run of {m['duration_s']:g} s (real-time factor {m['realtime_factor']:.0f}): "
          f"arm bent to {m['final_q1_rad']:.3f} rad, UAV pitched to {m['final_pitch_rad']:.3f} rad")
    for name in ("timeseries.csv", "metrics.json", "openloop.png"):
        print(f"  wrote {out / name}")
    return 0


def _cmd_simulate(args) -> int:
    from .scenario import load_scenario
    from .simulate import simulate

    sets = list(args.set or [])
    if args.duration is not None:
        sets.append(f"duration={args.duration}")
    scenario = load_scenario(args.scenario, sets)
    out = Path(args.out or f"out/{scenario.name}")
    metrics, paths = simulate(scenario, out, progress=None if not args.quiet else False)
    paths += _replays(args, out, params=scenario.plant)
    print(summary_line(metrics))
    for p in paths:
        print(f"  wrote {p}")
    return 0


def summary_line(m: dict) -> str:
    pr = ", ".join(f"{v * 1e3:.3g}" for v in m["position_rms_m"])
    return (f"{m['scenario']}: position RMS [{pr}] mm, attitude RMS {max(m['attitude_rms_rad']):.2g} rad, "
            f"arm RMS [{', '.join(f'{v:.2g}' for v in m['arm_rms_rad'])}] rad, "
            f"thrust {m['thrust_range_n'][0]:.2f}..{m['thrust_range_n'][1]:.2f} N, "
            f"real-time factor {m['realtime_factor']:.0f}")


def _cmd_reproduce(args) -> int:
    from .reproduce import reproduce

    table = reproduce(Path(args.out), duration=args.duration, progress=None if not args.quiet else False)
    _replays(args, *sorted(p.parent for p in Path(args.out).glob("*/timeseries.csv")))
    print(table)
    print(f"  wrote {Path(args.out) / 'summary.md'} and one folder per run")
    return 0


def _cmd_build_fmus(args) -> int:
    from .cosim import build_fmus

    for p in build_fmus(Path(args.out)):
        print(f"  wrote {p}")
    return 0


def _cmd_cosim(args) -> int:
    from .cosim import cosim

    sets = list(args.set or [])
    fmu_dir = Path(args.fmus)
    if not args.target.endswith(".ssp") and not all((fmu_dir / f"{n}.fmu").is_file()
                                                     for n in ("ACMSPlant", "ACMSController", "ACMSReference")):
        print(f"FMUs missing in {fmu_dir}: building them")
        _cmd_build_fmus(argparse.Namespace(out=str(fmu_dir)))
    stem = Path(args.target).stem
    out = Path(args.out or f"out/cosim-{stem}")
    metrics, paths = cosim(args.target, out, fmu_dir, sets, args.ordering, args.step, args.transient, args.duration,
                           progress=None if not args.quiet else False)
    paths += _replays(args, out)
    print(summary_line(metrics) + f" [{metrics['mode']}]")
    for p in paths:
        print(f"  wrote {p}")
    return 0


def _replays(args, *run_dirs, params=None) -> list[Path]:
    """replay.html in each run directory unless --no-replay."""
    from .viewer import write_replay

    return [] if args.no_replay else [write_replay(d, params) for d in run_dirs]


def _cmd_view(args) -> int:
    from .viewer import write_replay

    path = write_replay(Path(args.run_dir), _load_params(args.params) if args.params else None,
                        Path(args.out) if args.out else None, open_browser=args.open)
    print(f"  wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


def _plant_fmu(path: str) -> Path:
    """The plant FMU at path, built (with the others) if it is missing."""
    fmu = Path(path)
    if not fmu.is_file():
        print(f"{fmu} missing: building the FMUs")
        _cmd_build_fmus(argparse.Namespace(out=str(fmu.parent)))
    return fmu


def _bridge_options(args):
    """(mapping, sensors) from --tendon-channels and --home."""
    from bridge.mapping import ActuatorMapping
    from .sensors import SensorParams

    p = ACMSParams()
    channels = tuple(int(c) for c in args.tendon_channels.split(","))
    if len(channels) != 3:
        raise ParameterError(f"--tendon-channels {args.tendon_channels!r}: three channel numbers, e.g. 8,9,10")
    mapping = ActuatorMapping(p.rotors.count, p.rotors.max_thrust, p.tendons.max_tension, channels)
    lat, lon, alt = (float(v) for v in args.home.split(","))
    return mapping, SensorParams(home_lat_deg=lat, home_lon_deg=lon, home_alt_m=alt)


def _serve_until_interrupted(serve, close, summary) -> None:
    """Run serve(stop_event) until it returns or Ctrl-C, then close and print summary()."""
    import threading

    stop = threading.Event()
    try:
        serve(stop)
    except KeyboardInterrupt:
        stop.set()
    finally:
        close()
        print(summary())


def _cmd_bridge_px4(args) -> int:
    import logging

    from bridge.px4 import PX4Bridge

    from .sensors import SensorNoise

    mapping, sensors = _bridge_options(args)  # refuse bad options before any work
    sensors = dataclasses.replace(sensors, noise=SensorNoise().scaled(args.sensor_noise))
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    fmu = _plant_fmu(args.fmu)
    initial = None
    if args.scenario_start:
        from .scenario import load_scenario
        initial = load_scenario(args.scenario_start).initial_xi
    b = PX4Bridge(fmu, port=args.port, instance=args.instance, host=args.host, mapping=mapping, sensors=sensors,
                  reset_on_reconnect=not args.continue_on_reconnect, ground=not args.no_ground, initial_xi=initial,
                  **({} if args.lockstep_timeout is None else {"lockstep_timeout_s": args.lockstep_timeout}))
    _serve_until_interrupted(b.serve, b.close, lambda: (
        f"steps {b.stats.steps} ({b.stats.held_steps} with held inputs), actuator messages "
        f"{b.stats.actuator_messages} ({b.stats.stale_actuator_messages} for steps already taken), "
        f"bad data {b.stats.bad_data}, unknown messages {b.stats.unknown_messages}"))
    return 0


def _cmd_bridge_gcs(args) -> int:
    import logging

    from bridge.gcs import GCSLink

    mapping, sensors = _bridge_options(args)  # refuse bad options before any work
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    host, _, port = args.udp.rpartition(":")
    fmu = _plant_fmu(args.fmu)
    link = GCSLink(fmu, target=(host or "127.0.0.1", int(port)), speed=args.speed, ground=not args.no_ground,
                   setpoint_timeout_s=args.setpoint_timeout, mapping=mapping, sensors=sensors)
    print(f"vehicle on UDP, telemetry to {host}:{port} from {link.sock.getsockname()[0]}:{link.sock.getsockname()[1]}")
    _serve_until_interrupted(lambda stop: link.run(stop, args.duration), link.close, lambda: (
        f"steps {link.stats.steps}, setpoints {link.stats.setpoints}, commands {link.stats.commands}, "
        f"bad data {link.stats.bad_data}"))
    return 0


def _cmd_bridge_airframe(args) -> int:
    from bridge.airframe import px4_airframe

    text = px4_airframe(_load_params(args.params))
    if args.out:
        Path(args.out).write_text(text)
        print(f"wrote {args.out}")
    else:
        sys.stdout.write(text)
    return 0


def _cmd_autopilot(args) -> int:
    from bridge.autopilot import MAVLinkAutopilot
    from .report import write_outputs
    from .scenario import load_scenario

    scenario = load_scenario(args.scenario, list(args.set or []))
    ap = MAVLinkAutopilot(scenario, host=args.host, port=args.port + args.instance)
    rec, metrics = ap.fly(args.duration, progress=None if not args.quiet else False)
    out = Path(args.out or f"out/autopilot-{scenario.name}")
    paths = write_outputs(out, rec, metrics, f"{scenario.name} (MAVLink autopilot)")
    print(summary_line(metrics) + " [mavlink-autopilot]")
    for p in paths:
        print(f"  wrote {p}")
    return 0


def _cmd_fmu_env(args) -> int:
    from .fmu_env import describe

    print(describe(shell=args.shell))
    return 0


def _cmd_params(args) -> int:
    if args.check:
        p = ACMSParams.from_toml(args.check)
        print(f"{args.check}: valid (total mass {p.total_mass:.4f} kg)")
        return 0
    text = ACMSParams().to_toml()
    if args.write:
        Path(args.write).write_text(text)
        print(f"wrote {args.write}")
    else:
        sys.stdout.write(text)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="acms", description="Aerial continuum manipulation system: coupled model, simulation and tools.",
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("demo", help="open-loop simulation: hover thrust, one tendon pulled",
                       epilog="example:\n  acms demo --duration 3 --tension 4 --out out/demo",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="out/demo", help="output directory (default: %(default)s)")
    p.add_argument("--duration", type=float, default=3.0, help="simulated time in s (default: %(default)s)")
    p.add_argument("--tension", type=float, default=4.0, help="tension on tendon 1 in N (default: %(default)s)")
    p.add_argument("--params", help="TOML parameter file (defaults: acms params)")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("simulate", help="closed-loop flight of a scenario, in process",
                       epilog="examples:\n  acms simulate helix\n  acms simulate infinity --out /tmp/inf "
                              "--set controller.tendon_rule=table2\n  acms simulate my_scenario.toml "
                              "--set plant.arm.length=0.6",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="helix, infinity, or a scenario TOML file")
    p.add_argument("--out", help="output directory (default: out/NAME)")
    p.add_argument("--duration", type=float, help="override the scenario's duration (s)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="change a scenario setting, e.g. uncertainty.uav_mass_scale=1.2 (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-replay", action="store_true", help="no replay.html (3-D replay, see acms view)")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("reproduce", help="the paper's section 6: both flights, robustness, adaptation off",
                       epilog="example:\n  acms reproduce --out docs/results",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="out/reproduce", help="output directory (default: %(default)s)")
    p.add_argument("--duration", type=float, help="shorten every run to this many seconds")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-replay", action="store_true", help="no replay.html (3-D replay, see acms view)")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("build-fmus", help="build the plant, controller and reference FMUs and ACMS.ssp",
                       epilog="example:\n  acms build-fmus --out fmus", formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="fmus", help="output directory (default: %(default)s)")
    p.set_defaults(func=_cmd_build_fmus)

    p = sub.add_parser("cosim", help="closed loop of the three FMUs under the fmpy master",
                       epilog="examples:\n  acms cosim helix\n  acms cosim infinity --ordering jacobi --duration 20\n"
                              "  acms cosim fmus/ACMS.ssp --out /tmp/ssp-run",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("target", help="helix, infinity, a scenario TOML file, or an SSP file")
    p.add_argument("--out", help="output directory (default: out/cosim-NAME)")
    p.add_argument("--fmus", default="fmus", help="directory of the FMUs for a scenario (default: %(default)s; "
                                                   "built if missing)")
    p.add_argument("--ordering", choices=("gauss-seidel", "jacobi"), default="gauss-seidel",
                   help="exchange order of one communication step (default: %(default)s)")
    p.add_argument("--step", type=float, help="communication step in s (default: the scenario's, 0.01 for an SSP)")
    p.add_argument("--transient", type=float, help="seconds left out of the metrics (default: the scenario's, 5)")
    p.add_argument("--duration", type=float, help="simulated time in s (default: the scenario's or the SSP's)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="change a scenario setting (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-replay", action="store_true", help="no replay.html (3-D replay, see acms view)")
    p.set_defaults(func=_cmd_cosim)

    p = sub.add_parser("view", help="3-D replay of a run as one self-contained HTML file",
                       epilog="examples:\n  acms view out/helix                   # out/helix/replay.html\n"
                              "  acms view out/helix --out /tmp/h.html --open\n"
                              "  acms view /tmp/run --params my.toml   # a run with changed geometry\n"
                              "  (in the page: drag to turn, wheel to zoom; file.html#t=12.5 opens at 12.5 s)",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", help="run directory with timeseries.csv (and metrics.json)")
    p.add_argument("--out", help="HTML file to write (default: RUN_DIR/replay.html)")
    p.add_argument("--open", action="store_true", help="open it in the default web browser")
    p.add_argument("--params", help="TOML parameter file of the run (default: its scenario's, from metrics.json)")
    p.set_defaults(func=_cmd_view)

    p = sub.add_parser("bridge", help="MAVLink bridge: the plant FMU as a vehicle for PX4 (simulator API)",
                       epilog="examples:\n  acms bridge px4                  # then start PX4 SITL (PX4_SIM_HOSTNAME=127.0.0.1)\n"
                              "  acms bridge px4 --instance 1     # port 4561 for a second PX4 instance",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    bsub = p.add_subparsers(dest="link", metavar="LINK", required=True)
    q = bsub.add_parser("px4", help="PX4's simulator API: TCP server, lockstep",
                        epilog="example:\n  acms bridge px4 --port 4560 --fmu fmus/ACMSPlant.fmu",
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    q.add_argument("--host", default="127.0.0.1", help="address to listen on (default: %(default)s)")
    q.add_argument("--port", type=int, default=4560, help="TCP port (default: %(default)s)")
    q.add_argument("--instance", type=int, default=0, help="PX4 instance, added to the port (default: %(default)s)")
    q.add_argument("--fmu", default="fmus/ACMSPlant.fmu", help="plant FMU (default: %(default)s; built if missing)")
    q.add_argument("--continue-on-reconnect", action="store_true",
                   help="keep the vehicle's state when PX4 reconnects (default: reset)")
    q.add_argument("--no-ground", action="store_true", help="free flight, no ground plane")
    q.add_argument("--tendon-channels", default="8,9,10", help="actuator channels of tendons 1-3 (default: %(default)s)")
    q.add_argument("--home", default="47.397742,8.545594,488.0", help="home LAT,LON,ALT (deg, deg, m MSL; default: %(default)s)")
    q.add_argument("--scenario-start", metavar="SCENARIO",
                   help="start from a scenario's initial state (e.g. helix, with --no-ground)")
    q.add_argument("--sensor-noise", type=float, default=1.0, metavar="SCALE",
                   help="sensor noise times the realistic levels (Gazebo-classic's); 0 = off, which PX4 rejects as "
                        "stale sensors (default: %(default)s)")
    q.add_argument("--lockstep-timeout", type=float, metavar="S",
                   help="seconds to wait for PX4's actuators before stepping with the held inputs (default: 0.1)")
    q.set_defaults(func=_cmd_bridge_px4)
    q = bsub.add_parser("gcs", help="ground-station / external-controller link on UDP (QGroundControl, MAVSDK)",
                        epilog="examples:\n  acms bridge gcs                       # QGroundControl on 14550\n"
                               "  acms bridge gcs --udp 127.0.0.1:14540  # a MAVSDK app (udpin://127.0.0.1:14540)\n"
                               "  acms bridge gcs --speed 0 --duration 60",
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    q.add_argument("--udp", default="127.0.0.1:14550", help="where telemetry goes, HOST:PORT (default: %(default)s)")
    q.add_argument("--fmu", default="fmus/ACMSPlant.fmu", help="plant FMU (default: %(default)s; built if missing)")
    q.add_argument("--speed", type=float, default=1.0, help="times wall-clock time; 0 = as fast as possible")
    q.add_argument("--duration", type=float, help="stop after this many simulated seconds")
    q.add_argument("--tendon-channels", default="8,9,10", help="actuator channels of tendons 1-3 (default: %(default)s)")
    q.add_argument("--home", default="47.397742,8.545594,488.0", help="home LAT,LON,ALT (deg, deg, m MSL; default: %(default)s)")
    q.add_argument("--setpoint-timeout", type=float, default=0.5,
                   help="seconds after which a rotor setpoint falls back to zero thrust (default: %(default)s)")
    q.add_argument("--no-ground", action="store_true", help="free flight, no ground plane")
    q.set_defaults(func=_cmd_bridge_gcs)
    q = bsub.add_parser("airframe", help="PX4 SITL airframe file (geometry, thrust curve, hover, output functions)",
                        epilog="example:\n  acms bridge airframe --out 22001_none_acms_octa  # for ROMFS/.../init.d-posix/airframes",
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    q.add_argument("--params", help="TOML parameter file (default: the defaults)")
    q.add_argument("--out", help="file to write (default: standard output)")
    q.set_defaults(func=_cmd_bridge_airframe)

    p = sub.add_parser("autopilot", help="our controller as an external autopilot of the PX4 simulator API",
                       epilog="example (two terminals):\n  acms bridge px4 --no-ground --scenario-start helix\n"
                              "  acms autopilot helix --duration 30",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="helix, infinity, or a scenario TOML file (reference, gains, model)")
    p.add_argument("--host", default="127.0.0.1", help="bridge address (default: %(default)s)")
    p.add_argument("--port", type=int, default=4560, help="bridge TCP port (default: %(default)s)")
    p.add_argument("--instance", type=int, default=0, help="added to the port (default: %(default)s)")
    p.add_argument("--duration", type=float, help="seconds to fly (default: the scenario's)")
    p.add_argument("--out", help="output directory (default: out/autopilot-NAME)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="change a scenario setting (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_autopilot)

    p = sub.add_parser("fmu-env", help="print the environment a non-Python FMI tool needs for these FMUs",
                       epilog="example:\n  eval \"$(acms fmu-env --shell)\" && fmusim fmus/ACMSPlant.fmu",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--shell", action="store_true", help="as export lines for a POSIX shell")
    p.set_defaults(func=_cmd_fmu_env)

    p = sub.add_parser("params", help="print, write or check physical parameters (TOML)",
                       epilog="examples:\n  acms params > my.toml\n  acms params --check my.toml",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--write", metavar="FILE", help="write the defaults to FILE")
    g.add_argument("--check", metavar="FILE", help="validate FILE and report")
    p.set_defaults(func=_cmd_params)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ParameterError as exc:
        print(f"acms: invalid parameter: {exc}", file=sys.stderr)
        return 2
    except (OSError, ValueError) as exc:
        print(f"acms: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
