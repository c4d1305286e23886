"""The ``acms`` command line."""
from __future__ import annotations

import argparse
import dataclasses
import errno
import math
import socket
import sys
from pathlib import Path

from .model.params import ACMSParams, ParameterError

EXAMPLES = """\
examples:
  acms simulate helix               the paper's helix, closed loop, outputs in out/helix
  acms simulate infinity --duration 20 --set controller.adaptation=false
  acms simulate helix --set uncertainty.uav_mass_scale=1.2 --out out/helix-heavy
  acms simulate helix --params my.toml  physical parameters from a file (also cosim, reproduce)
  acms scenario helix               the scenario as it would run, every key; --help lists the keys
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
    from .sim.demo import run_open_loop
    from .model.dynamics import ACMSModel

    model = ACMSModel(_load_params(args.params))
    out = Path(args.out)
    m = run_open_loop(out, duration=args.duration, tension=args.tension, model=model,
                      progress=None if not args.quiet else False,
                      started=_announce(args, f"open loop, {args.duration:g} s"))
    if m["final_q1_rad"] is not None and m["status"] == "completed":
        print(f"open-loop run of {m['duration_s']:g} s (real-time factor {m['realtime_factor']:.0f}): "
              f"arm bent to {m['final_q1_rad']:.3f} rad, UAV pitched to {m['final_pitch_rad']:.3f} rad")
    names = ["timeseries.csv", "metrics.json", "params.toml"] + (["openloop.png"] if m["final_q1_rad"] is not None else [])
    return _finish(m, [out / n for n in names], "demo", out)


def _finish(metrics: dict, paths, label: str, out: Path) -> int:
    """List what was written; a run that did not complete gets one line on stderr and a
    non-zero status (130 SIGINT, 143 SIGTERM, 3 diverged)."""
    for p in paths:
        print(f"  wrote {p}")
    status = metrics.get("status", "completed")
    if status == "completed":
        return 0
    reason = metrics.get("reason", "")
    print(f"acms: {label} {status} at t = {metrics['time_reached_s']:g} s of {metrics['duration_s']:g} s"
          f"{f' ({reason})' if reason else ''}; what was simulated is in {out}", file=sys.stderr)
    if status == "interrupted":
        return 143 if reason == "SIGTERM" else 130
    return 3


def _announce(args, what: str):
    """A callback printing, when stepping starts, what runs (not with --quiet)."""
    if args.quiet:
        return None
    return lambda: print(f"acms: running {what} (Ctrl-C stops and keeps the outputs)", file=sys.stderr, flush=True)


def _run_title(name: str, out: Path, sets: list[str], params: str | None) -> tuple[str, str]:
    """Figure title (the run: its output folder's name, else the scenario's) and subtitle
    (what was changed)."""
    title = out.name if out.name and out.name != name else name
    if title != name:
        title = f"{title} ({name})"
    changed = list(sets) + ([f"params {params}"] if params else [])
    return title, ", ".join(changed)


def _cmd_simulate(args) -> int:
    from .sim.scenario import load_scenario
    from .sim.simulate import simulate

    sets = list(args.set or [])
    if args.duration is not None:
        sets.append(f"duration={args.duration}")
    scenario = load_scenario(args.scenario, sets, args.params)
    out = Path(args.out or f"out/{scenario.name}")
    title, subtitle = _run_title(scenario.name, out, sets, args.params)
    metrics, paths = simulate(scenario, out, progress=None if not args.quiet else False, title=title,
                              subtitle=subtitle, started=_announce(args, f"{scenario.name}, {scenario.duration:g} s"))
    if metrics.get("status", "completed") == "completed":
        paths += _replays(args, out, params=scenario.plant)
    if "position_rms_m" in metrics:
        print(summary_line(metrics))
    return _finish(metrics, paths, scenario.name, out)


def summary_line(m: dict) -> str:
    pr = ", ".join(f"{v * 1e3:.3g}" for v in m["position_rms_m"])
    return (f"{m['scenario']}: position RMS [{pr}] mm, attitude RMS {max(m['attitude_rms_rad']):.2g} rad, "
            f"arm RMS [{', '.join(f'{v:.2g}' for v in m['arm_rms_rad'])}] rad, "
            f"thrust {m['thrust_range_n'][0]:.2f}..{m['thrust_range_n'][1]:.2f} N, "
            f"real-time factor {m['realtime_factor']:.0f}")


def _cmd_reproduce(args) -> int:
    from .sim.reproduce import reproduce

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ParameterError(f"--duration {args.duration!r} is invalid: must be a finite number > 0 (s)")
    table, results = reproduce(Path(args.out), duration=args.duration, progress=None if not args.quiet else False,
                               params=args.params, started=None if args.quiet else
                               lambda name: print(f"acms: running {name}", file=sys.stderr, flush=True))
    _replays(args, *sorted(p.parent for p in Path(args.out).glob("*/timeseries.csv")))
    print(table)
    print(f"  wrote {Path(args.out) / 'summary.md'} and one folder per run")
    ended = [(n, m) for n, m in results.items() if m.get("status", "completed") != "completed"]
    if not ended:
        return 0
    codes = [_finish(m, [], n, Path(args.out) / n) for n, m in ended[-1:]]
    return codes[0]


def _cmd_build_fmus(args) -> int:
    from .fmu.build import build_fmus

    for p in build_fmus(Path(args.out)):
        print(f"  wrote {p}")
    return 0


def _cmd_cosim(args) -> int:
    from .cosim.run import cosim

    sets = list(args.set or [])
    fmu_dir = Path(args.fmus)
    names = ("ACMSPlant", "ACMSController", "ACMSReference")
    if args.target.endswith(".ssp"):
        if not Path(args.target).is_file():
            raise FileNotFoundError(f"{args.target}: no such SSP file (acms build-fmus writes fmus/ACMS.ssp)")
    elif not all((fmu_dir / f"{n}.fmu").is_file() for n in names):
        if args.fmus != FMU_DIR:  # a directory given by hand: a typo must not build four FMUs there
            raise FileNotFoundError(f"--fmus {args.fmus}: no {', '.join(n + '.fmu' for n in names)} there "
                                    f"(build them: acms build-fmus --out {args.fmus})")
        print(f"FMUs missing in {fmu_dir}: building them", file=sys.stderr)
        _cmd_build_fmus(argparse.Namespace(out=str(fmu_dir)))
    stem = Path(args.target).stem
    out = Path(args.out or f"out/cosim-{stem}")
    title, subtitle = _run_title(stem, out, sets, args.params)
    metrics, paths = cosim(args.target, out, fmu_dir, sets, args.ordering, args.step, args.transient, args.duration,
                           progress=None if not args.quiet else False, params=args.params,
                           title=f"{title} (FMUs)", started=_announce(args, f"{args.target} through the FMUs"))
    if metrics.get("status", "completed") == "completed":
        paths += _replays(args, out)
    if "position_rms_m" in metrics:
        print(summary_line(metrics) + f" [{metrics['mode']}]")
    return _finish(metrics, paths, f"cosim {stem}", out)


FMU_DIR = "fmus"
PLANT_FMU = "fmus/ACMSPlant.fmu"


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
    """The plant FMU at path; only the default one is built (with the others) if missing,
    so a mistyped --fmu is an error rather than four FMUs built somewhere."""
    fmu = Path(path)
    if not fmu.is_file():
        if path != PLANT_FMU:
            raise FileNotFoundError(f"--fmu {path}: no such FMU (build the FMUs: acms build-fmus --out DIR, "
                                    f"or omit --fmu for {PLANT_FMU})")
        print(f"{fmu} missing: building the FMUs", file=sys.stderr)
        _cmd_build_fmus(argparse.Namespace(out=str(fmu.parent)))
    from .cosim.system import check_fmu
    check_fmu(fmu)
    return fmu


def _port_plus_instance(args, listening: bool = False) -> int:
    """--port + --instance, refused in one line unless a port 1..65535 (or 0 for a bridge
    that listens: the system picks a free port and the log names it)."""
    lowest = 0 if listening else 1
    if not lowest <= args.port <= 65535:
        raise ParameterError(f"--port {args.port} is invalid: must be a port number in {lowest}..65535"
                             + (" (0: any free port)" if listening else ""))
    if args.instance < 0:
        raise ParameterError(f"--instance {args.instance} is invalid: must be an integer >= 0")
    port = args.port + args.instance
    if port > 65535:
        raise ParameterError(f"--port {args.port} + --instance {args.instance} = {port} is invalid: "
                             "must be a port number in 1..65535")
    return port


def _bridge_options(args):
    """(mapping, sensors) from --tendon-channels and --home."""
    from acms_fmu.bridge.mapping import ActuatorMapping
    from .bridge.sensors import SensorParams

    p = ACMSParams()
    channels = tuple(int(c) for c in args.tendon_channels.split(","))
    if len(channels) != 3:
        raise ParameterError(f"--tendon-channels {args.tendon_channels!r}: three channel numbers, e.g. 8,9,10")
    mapping = ActuatorMapping(p.rotors.count, p.rotors.max_thrust, p.tendons.max_tension, channels)
    lat, lon, alt = (float(v) for v in args.home.split(","))
    return mapping, SensorParams(home_lat_deg=lat, home_lon_deg=lon, home_alt_m=alt)


def _serve_until_interrupted(serve, close, summary) -> None:
    """Run serve(stop_event) until it returns or Ctrl-C / SIGTERM, then close and print
    summary(). The signals only set the event, which the serve loops poll: an interruption
    raised wherever the main thread is could land inside an FMU's Python code (a reset
    re-instantiates the plant) and fail that call."""
    import signal
    import threading

    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda signum, frame: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        serve(stop)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        close()
        print(summary())


def _cmd_bridge_px4(args) -> int:
    import logging

    from acms_fmu.bridge.px4 import PX4Bridge

    from .bridge.sensors import SensorNoise

    mapping, sensors = _bridge_options(args)  # refuse bad options before any work
    port = _port_plus_instance(args, listening=True)
    if port:
        _check_port_free(args, port)
    sensors = dataclasses.replace(sensors, noise=SensorNoise().scaled(args.sensor_noise))
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    fmu = _plant_fmu(args.fmu)
    initial = None
    if args.scenario_start:
        from .sim.scenario import load_scenario
        initial = load_scenario(args.scenario_start).initial_xi
    b = PX4Bridge(fmu, port=args.port, instance=args.instance, host=args.host, mapping=mapping, sensors=sensors,
                  reset_on_reconnect=not args.continue_on_reconnect, ground=not args.no_ground, initial_xi=initial,
                  **({} if args.lockstep_timeout is None else {"lockstep_timeout_s": args.lockstep_timeout}))
    try:
        _serve_until_interrupted(b.serve, b.close, lambda: (
            f"steps {b.stats.steps} ({b.stats.held_steps} with held inputs), actuator messages "
            f"{b.stats.actuator_messages} ({b.stats.stale_actuator_messages} for steps already taken), "
            f"bad data {b.stats.bad_data}, unknown messages {b.stats.unknown_messages}, "
            f"refused steps {b.stats.refused_steps}, handler errors {b.stats.handler_errors}"))
    except OSError as exc:
        _listen_error(exc, args, port)
        raise
    return 0


def _listen_error(exc: OSError, args, port: int) -> None:
    """Raise the one-line form of a failed listen on --host:--port (+ --instance)."""
    if exc.errno == errno.EADDRINUSE:
        raise OSError(f"TCP port {port} on {args.host} is in use (another bridge or PX4 instance?): use "
                      f"--instance N for port {args.port} + N, or another --port") from None
    if exc.errno in (errno.EADDRNOTAVAIL, errno.EACCES, errno.EPERM):
        raise OSError(f"cannot listen on {args.host}:{port}: {exc.strerror}") from None


def _check_port_free(args, port: int) -> None:
    """Refuse a port already in use before the FMU loads (the bridge binds it later)."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        probe.bind((args.host, port))
    except socket.gaierror as exc:
        raise OSError(f"--host {args.host}: {exc.strerror}") from None
    except OSError as exc:
        _listen_error(exc, args, port)
        raise
    finally:
        probe.close()


def _cmd_bridge_gcs(args) -> int:
    import logging

    from acms_fmu.bridge.gcs import GCSLink

    mapping, sensors = _bridge_options(args)  # refuse bad options before any work
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    host, _, port = args.udp.rpartition(":")
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ParameterError(f"--udp {args.udp} is invalid: expected HOST:PORT with a port in 1..65535, "
                             "e.g. 127.0.0.1:14550")
    port = int(port)
    fmu = _plant_fmu(args.fmu)
    link = GCSLink(fmu, target=(host or "127.0.0.1", int(port)), speed=args.speed, ground=not args.no_ground,
                   setpoint_timeout_s=args.setpoint_timeout, mapping=mapping, sensors=sensors)
    print(f"vehicle on UDP, telemetry to {host}:{port} from {link.sock.getsockname()[0]}:{link.sock.getsockname()[1]}")
    _serve_until_interrupted(lambda stop: link.run(stop, args.duration), link.close, lambda: (
        f"steps {link.stats.steps}, setpoints {link.stats.setpoints}, commands {link.stats.commands}, "
        f"bad data {link.stats.bad_data}, refused steps {link.stats.refused_steps}, "
        f"handler errors {link.stats.handler_errors}"))
    return 0


def _cmd_bridge_airframe(args) -> int:
    from acms_fmu.bridge.airframe import px4_airframe

    text = px4_airframe(_load_params(args.params))
    if args.out:
        Path(args.out).write_text(text)
        print(f"wrote {args.out}")
    else:
        sys.stdout.write(text)
    return 0


def _cmd_autopilot(args) -> int:
    from acms_fmu.bridge.autopilot import MAVLinkAutopilot
    from .sim.report import write_outputs
    from .sim.scenario import load_scenario

    scenario = load_scenario(args.scenario, list(args.set or []))
    port = _port_plus_instance(args)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ParameterError(f"--duration {args.duration!r} is invalid: must be a finite number > 0 (s)")
    ap = MAVLinkAutopilot(scenario, host=args.host, port=port)
    try:
        rec, metrics = ap.fly(args.duration, progress=None if not args.quiet else False)
    except (ConnectionRefusedError, socket.timeout, TimeoutError) as exc:
        raise OSError(f"no bridge at {args.host}:{port} ({exc.strerror or exc or 'timed out'}): start one first, "
                      f"e.g. acms bridge px4 --no-ground --scenario-start {args.scenario}"
                      + (f" --instance {args.instance}" if args.instance else "")) from None
    out = Path(args.out or f"out/autopilot-{scenario.name}")
    paths = write_outputs(out, rec, metrics, f"{scenario.name} (MAVLink autopilot)")
    print(summary_line(metrics) + " [mavlink-autopilot]")
    for p in paths:
        print(f"  wrote {p}")
    return 0


def _cmd_fmu_env(args) -> int:
    from .fmu.env import describe

    print(describe(shell=args.shell))
    return 0


def _cmd_scenario(args) -> int:
    from .sim.scenario import load_scenario

    sys.stdout.write(load_scenario(args.scenario, list(args.set or []), args.params).to_toml())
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
    p.add_argument("--quiet", action="store_true", help="no progress bar")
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
                   help="change a scenario setting, e.g. uncertainty.uav_mass_scale=1.2 (repeatable; keys: "
                        "acms scenario --help)")
    p.add_argument("--params", metavar="FILE", help="physical parameters from a TOML file (acms params > FILE), "
                                                    "replacing the scenario's [plant]; --set plant.* still applies")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-replay", action="store_true", help="no replay.html (3-D replay, see acms view)")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("reproduce", help="the paper's section 6: both flights, robustness, adaptation off",
                       epilog="example:\n  acms reproduce --out docs/results",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="out/reproduce", help="output directory (default: %(default)s)")
    p.add_argument("--duration", type=float, help="shorten every run to this many seconds")
    p.add_argument("--params", metavar="FILE", help="physical parameters from a TOML file (acms params > FILE), "
                                                    "replacing the scenario's [plant]; --set plant.* still applies")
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
    p.add_argument("--fmus", default=FMU_DIR, help="directory of the FMUs for a scenario (default: %(default)s, "
                                                    "built if missing; any other directory must hold them)")
    p.add_argument("--ordering", choices=("gauss-seidel", "jacobi"), default="gauss-seidel",
                   help="exchange order of one communication step (default: %(default)s)")
    p.add_argument("--step", type=float, help="communication step in s (default: the scenario's, 0.01 for an SSP)")
    p.add_argument("--transient", type=float, help="seconds left out of the metrics (default: the scenario's, 5)")
    p.add_argument("--duration", type=float, help="simulated time in s (default: the scenario's or the SSP's)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="change a scenario setting (repeatable)")
    p.add_argument("--params", metavar="FILE", help="physical parameters from a TOML file (acms params > FILE), "
                                                    "replacing the scenario's [plant]; --set plant.* still applies")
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
    q.add_argument("--port", type=int, default=4560, help="TCP port, 1..65535 (default: %(default)s)")
    q.add_argument("--instance", type=int, default=0,
                   help="PX4 instance, added to the port (default: %(default)s)")
    q.add_argument("--fmu", default=PLANT_FMU, help="plant FMU (default: %(default)s, built if missing)")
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
    q.add_argument("--fmu", default=PLANT_FMU, help="plant FMU (default: %(default)s, built if missing)")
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
    p.add_argument("--port", type=int, default=4560, help="bridge TCP port, 1..65535 (default: %(default)s)")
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

    from .sim.scenario import keys_text
    p = sub.add_parser("scenario", help="print a scenario as it would run (every key, after --set); the file format",
                       description="Print a scenario with every setting resolved (defaults filled in, --set and "
                                   "--params applied), as TOML that acms simulate accepts.",
                       epilog="scenario file keys (TOML; --set KEY=VALUE with the same dotted keys):\n" + keys_text()
                              + "\n\nexamples:\n  acms scenario helix > my.toml\n"
                              "  acms scenario helix --set controller.adaptation=false\n"
                              "  acms simulate my.toml",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="helix, infinity, or a scenario TOML file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="change a setting (repeatable)")
    p.add_argument("--params", metavar="FILE", help="physical parameters from a TOML file")
    p.set_defaults(func=_cmd_scenario)

    p = sub.add_parser("params", help="print, write or check physical parameters (TOML)",
                       epilog="examples:\n  acms params > my.toml\n  acms params --check my.toml",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--write", metavar="FILE", help="write the defaults to FILE")
    g.add_argument("--check", metavar="FILE", help="validate FILE and report")
    p.set_defaults(func=_cmd_params)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run a command; a user error is one line on stderr (no traceback) and a non-zero status."""
    import zipfile

    from .sim.output import Terminated, terminate_as_interrupt

    import signal

    args = build_parser().parse_args(argv)
    try:
        previous = terminate_as_interrupt()  # SIGTERM stops a run as Ctrl-C does: partial outputs are written
    except ValueError:  # not the main thread (a test calling main from a thread)
        previous = None
    try:
        return args.func(args)
    except ParameterError as exc:
        print(f"acms: invalid parameter: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print(f"acms: interrupted ({'SIGTERM' if isinstance(exc, Terminated) else 'Ctrl-C'})", file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        print(f"acms: {_one_line(exc)}", file=sys.stderr)
        return 1
    except RuntimeError as exc:  # CosimError: an FMU refused a call (names it and the call)
        from .cosim.ports import CosimError
        if not isinstance(exc, CosimError):
            raise
        print(f"acms: {_one_line(exc)}", file=sys.stderr)
        return 1
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _one_line(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    if isinstance(exc, OSError) and exc.filename and exc.strerror:
        text = f"{exc.filename}: {exc.strerror}"
    return " | ".join(line.strip() for line in text.splitlines() if line.strip())


if __name__ == "__main__":
    sys.exit(main())
