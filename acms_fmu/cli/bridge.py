"""The bridge's ``acms`` commands: ``bridge px4``, ``bridge gcs``, ``bridge airframe`` and
``autopilot``.

Registering them imports nothing heavy (no fmpy, no numba, no pymavlink): the links load
inside the handlers, when a command runs. The registration adds to subparsers of
``acms_fmu.cli.CommandParser`` (epilogs printed as written).
"""

from __future__ import annotations

import dataclasses
import errno
import math
import re
import socket
import sys
from pathlib import Path

from .cosim import FMU_DIR, build_fmus_into
from acms_fmu.model.params import ACMSParams, ParameterError
from acms_fmu.validation import check_number, check_seconds
from .sim import FORCE_HELP, QUIET_HELP, load_params, summary_line, transient_note, write_or_print

PLANT_FMU = f"{FMU_DIR}/ACMSPlant.fmu"
DEFAULT_HOME = "47.397742,8.545594,488.0"  # PX4's default SITL home (Zurich)
DEFAULT_TENDON_CHANNELS = "8,9,10"
HOME_HELP = "home LAT,LON,ALT (deg, deg, m MSL), also south or west: --home -33.86,151.21,40 (default: %(default)s)"
# argparse takes an argument that starts with "-" for an option unless it looks like one
# negative number; these also take a comma-separated list of numbers (--home -33.8,151.2,50)
NEGATIVE_NUMBERS = re.compile(r"^-\d*\.?\d+([eE][-+]?\d+)?(,[-+]?\d*\.?\d+([eE][-+]?\d+)?)*$")


def _plant_fmu(path: str) -> Path:
    """The plant FMU at path; only the default one is built (with the others) if missing,
    so a mistyped --fmu is an error rather than four FMUs built somewhere."""
    fmu = Path(path)
    if not fmu.is_file():
        if path != PLANT_FMU:
            raise FileNotFoundError(
                f"--fmu {path}: no such FMU (build the FMUs: acms build-fmus --out DIR, or omit --fmu for {PLANT_FMU})"
            )
        print(f"{fmu} missing: building the FMUs", file=sys.stderr)
        build_fmus_into(fmu.parent)
    from acms_fmu.cosim.system import check_fmu

    check_fmu(fmu)
    return fmu


def _instantiating(fmu: Path, make):
    """make() (a bridge, which instantiates the plant FMU), said first when the FMU's first
    use of its sources on this machine compiles the model's kernels (as acms cosim does)."""
    from acms_fmu.cosim.run import fmus_compile
    from acms_fmu.sim.output import COMPILE_ESTIMATE_S, compiling_notice

    return compiling_notice(make, about_s=COMPILE_ESTIMATE_S["plant"], cold=fmus_compile([fmu]))


def _port_plus_instance(args, listening: bool = False) -> int:
    """--port + --instance, refused in one line unless a port 1..65535 (or 0 for a bridge
    that listens: the system picks a free port and the log names it)."""
    lowest = 0 if listening else 1
    if not lowest <= args.port <= 65535:
        raise ParameterError(
            f"--port {args.port} is invalid: must be a port number in {lowest}..65535"
            + (" (0: any free port)" if listening else "")
        )
    if args.instance < 0:
        raise ParameterError(f"--instance {args.instance} is invalid: must be an integer >= 0")
    port = args.port + args.instance
    if port > 65535:
        raise ParameterError(
            f"--port {args.port} + --instance {args.instance} = {port} is invalid: must be a port number in 1..65535"
        )
    return port


def _plant_params(args) -> ACMSParams:
    """The plant's parameters: --params FILE (default: the defaults), then each
    --set plant.SECTION.NAME=VALUE (refused by name when unknown or invalid)."""
    from acms_fmu.sim.scenario import parse_assignment

    changes = {}
    for text in args.set or []:
        key, value = parse_assignment(text)
        section, dot, name = key.partition("plant.")[2].partition(".")
        if not key.startswith("plant.") or not dot:
            raise ParameterError(
                f"--set {key}: the bridge takes plant parameters, plant.SECTION.NAME=VALUE (e.g. plant.arm.modes=3)"
            )
        changes[f"{section}.{name}"] = value
    params = load_params(args.params)
    return params.replace(**changes) if changes else params


def _wind(args):
    """WindSettings of the --wind KEY=VALUE options, the keys of a scenario's [wind] table
    (mean=[3,0,0], gust.amplitude=[0,2,0], turbulence.intensity=1.5, ...; acms scenario --help);
    None without any."""
    from acms_fmu.sim.scenario import apply_settings, build_wind

    if not args.wind:
        return None
    table = apply_settings({}, [f"wind.{text}" for text in args.wind]).get("wind", {})
    return build_wind(table)


def _home(text: str) -> tuple[float, float, float]:
    """--home LAT,LON,ALT: latitude in (-90, 90), longitude in [-180, 180] (deg), a finite
    altitude (m MSL); refused in one line otherwise."""
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError:
        raise ParameterError(f"--home {text}: expected LAT,LON,ALT (deg, deg, m), e.g. -33.86,151.21,40") from None
    if not (-90 < lat < 90 and -180 <= lon <= 180 and math.isfinite(alt)):
        raise ParameterError(
            f"--home {text} is invalid: latitude in (-90, 90), longitude in [-180, 180] deg, a finite altitude in m"
        )
    return lat, lon, alt


def _bridge_options(args):
    """(params, mapping, sensors) from --params, --set, --tendon-channels and --home."""
    from ..bridge.mapping import ActuatorMapping
    from ..bridge.sensors import SensorParams

    lat, lon, alt = _home(args.home)
    params = _plant_params(args)
    try:
        channels = tuple(int(c) for c in args.tendon_channels.split(","))
    except ValueError:
        channels = ()
    if len(channels) != 3:
        raise ParameterError(f"--tendon-channels {args.tendon_channels!r}: three channel numbers, e.g. 8,9,10")
    mapping = ActuatorMapping.from_params(params, channels)
    return params, mapping, SensorParams(home_lat_deg=lat, home_lon_deg=lon, home_alt_m=alt)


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


def _log_to_stderr() -> None:
    import logging

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")


def _cmd_bridge_px4(args) -> int:
    from ..bridge.px4 import PX4Bridge
    from ..bridge.sensors import SensorNoise
    from ..bridge.vehicle import check_speed

    # refuse bad options before any work (the FMU takes seconds to load)
    if args.lockstep_timeout is not None:
        check_seconds("--lockstep-timeout", args.lockstep_timeout)
    check_number("--sensor-noise", args.sensor_noise, 0.0, math.inf, "(times the realistic levels)")
    check_speed("--speed", args.speed)
    params, mapping, sensors = _bridge_options(args)
    wind = _wind(args)
    port = _port_plus_instance(args, listening=True)
    if port:
        _check_port_free(args, port)
    sensors = dataclasses.replace(sensors, noise=SensorNoise().scaled(args.sensor_noise))
    _log_to_stderr()
    fmu = _plant_fmu(args.fmu)
    initial = None
    if args.scenario_start:
        from acms_fmu.sim.scenario import load_scenario

        initial = load_scenario(args.scenario_start).initial_xi
    b = _instantiating(
        fmu,
        lambda: PX4Bridge(
            fmu,
            port=args.port,
            instance=args.instance,
            host=args.host,
            params=params,
            mapping=mapping,
            sensors=sensors,
            reset_on_reconnect=not args.continue_on_reconnect,
            ground=not args.no_ground,
            initial_xi=initial,
            record=args.record,
            speed=args.speed,
            state_vectors=not args.no_state_vectors,
            wind=wind,
            **({} if args.lockstep_timeout is None else {"lockstep_timeout_s": args.lockstep_timeout}),
        ),
    )
    try:
        _serve_until_interrupted(
            b.serve,
            b.close,
            lambda: (
                f"steps {b.stats.steps} ({b.stats.held_steps} with held inputs), actuator messages "
                f"{b.stats.actuator_messages} ({b.stats.stale_actuator_messages} for steps already taken), "
                f"bad data {b.stats.bad_data}, unknown messages {b.stats.unknown_messages}, "
                f"refused steps {b.stats.refused_steps}, handler errors {b.stats.handler_errors}"
            ),
        )
    except OSError as exc:
        _listen_error(exc, args, port)
        raise
    return 0


def _listen_error(exc: OSError, args, port: int) -> None:
    """Raise the one-line form of a failed listen on --host:--port (+ --instance)."""
    if exc.errno == errno.EADDRINUSE:
        raise OSError(
            f"TCP port {port} on {args.host} is in use (another bridge or PX4 instance?): use "
            f"--instance N for port {args.port} + N, or another --port"
        ) from None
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


def _udp_target(text: str) -> tuple[str, int]:
    """--udp HOST:PORT, refused in one line unless a port 1..65535 (HOST default 127.0.0.1)."""
    host, _, port = text.rpartition(":")
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ParameterError(
            f"--udp {text} is invalid: expected HOST:PORT with a port in 1..65535, e.g. 127.0.0.1:14550"
        )
    return host or "127.0.0.1", int(port)


def _cmd_bridge_gcs(args) -> int:
    from ..bridge.gcs import GCSLink, SETPOINT_TIMEOUT_MAX_S, SETPOINT_TIMEOUT_MIN_S, ipv4_endpoint, open_link_socket
    from ..bridge.vehicle import check_speed

    # refuse bad options before any work (the FMU takes seconds to load)
    check_speed("--speed", args.speed)
    check_number("--setpoint-timeout", args.setpoint_timeout, SETPOINT_TIMEOUT_MIN_S, SETPOINT_TIMEOUT_MAX_S, "s")
    check_seconds("--duration", args.duration)
    params, mapping, sensors = _bridge_options(args)
    wind = _wind(args)
    host, port = _udp_target(args.udp)
    try:
        target = ipv4_endpoint(f"--udp {args.udp}", host, port)
        bind = ipv4_endpoint(f"--bind {args.bind}", args.bind, 0)
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    try:
        open_link_socket(target, bind).close()  # the route from --bind to --udp exists
    except ValueError as exc:
        raise ParameterError(f"--udp {args.udp} --bind {args.bind}: {exc}") from None
    _log_to_stderr()
    fmu = _plant_fmu(args.fmu)
    link = _instantiating(
        fmu,
        lambda: GCSLink(
            fmu,
            target=target,
            bind=bind,
            speed=args.speed,
            ground=not args.no_ground,
            setpoint_timeout_s=args.setpoint_timeout,
            params=params,
            mapping=mapping,
            sensors=sensors,
            wind=wind,
        ),
    )
    print(
        f"vehicle on UDP, telemetry to {target[0]}:{target[1]} from "
        f"{link.sock.getsockname()[0]}:{link.sock.getsockname()[1]}"
    )
    _serve_until_interrupted(
        lambda stop: link.run(stop, args.duration),
        link.close,
        lambda: (
            f"steps {link.stats.steps}, setpoints {link.stats.setpoints}, commands {link.stats.commands}, "
            f"bad data {link.stats.bad_data}, refused steps {link.stats.refused_steps}, "
            f"handler errors {link.stats.handler_errors}, send errors {link.stats.send_errors}"
        ),
    )
    return 0


def _cmd_bridge_airframe(args) -> int:
    from ..bridge.airframe import px4_airframe

    return write_or_print(px4_airframe(load_params(args.params)), args.out)


def _cmd_autopilot(args) -> int:
    from .sim import finish, output_folder
    from acms_fmu.sim.report import write_outputs
    from acms_fmu.sim.scenario import load_scenario

    check_seconds("--duration", args.duration)  # refuse bad options before any work
    port = _port_plus_instance(args)
    scenario = load_scenario(args.scenario, list(args.set or []))
    out, notice = output_folder(args, f"out/autopilot-{scenario.name}")  # refused here, before the flight

    from ..bridge.autopilot import MAVLinkAutopilot

    ap = MAVLinkAutopilot(scenario, host=args.host, port=port)
    try:
        rec, metrics = ap.fly(args.duration, progress=None if not args.quiet else False)
    except (ConnectionRefusedError, socket.timeout, TimeoutError) as exc:
        raise OSError(
            f"no bridge at {args.host}:{port} ({exc.strerror or exc or 'timed out'}): start one first, "
            f"e.g. acms bridge px4 --no-ground --scenario-start {args.scenario} --lockstep-timeout 10"
            + (f" --instance {args.instance}" if args.instance else "")
        ) from None
    paths = write_outputs(out, rec, metrics, f"{scenario.name} (MAVLink autopilot)")
    if rec.k:
        print(
            summary_line(metrics) + " [mavlink-autopilot]" + transient_note(metrics["duration_s"], scenario.transient)
        )
    return finish(metrics, paths, "autopilot", out, notice)


def _add_channels_and_home(q) -> None:
    """--params, --set, --tendon-channels and --home, which both links take."""
    q.add_argument("--params", help="plant parameter TOML file (default: the defaults)")
    q.add_argument(
        "--set",
        action="append",
        metavar="plant.KEY=VALUE",
        help="change a plant parameter after --params, e.g. plant.arm.modes=3 (repeatable)",
    )
    q.add_argument(
        "--tendon-channels",
        default=DEFAULT_TENDON_CHANNELS,
        help="actuator channels of tendons 1-3 (default: %(default)s)",
    )
    q.add_argument("--home", default=DEFAULT_HOME, help=HOME_HELP)
    q.add_argument(
        "--wind",
        action="append",
        metavar="KEY=VALUE",
        help="the wind, as a scenario's [wind] keys: mean=[3,0,0], gust.amplitude=[0,2,0], gust.start=5, "
        "turbulence.intensity=1.5 (m/s, s; repeatable; acms scenario --help); the air's forces need "
        "drag coefficients (--set plant.uav.frontal_area=[0.04,0.04,0.12], ...)",
    )
    q._negative_number_matcher = NEGATIVE_NUMBERS  # --home -33.8,151.2,50 is a value, not an option


def register(sub) -> None:
    """``bridge`` (with ``px4``, ``gcs``, ``airframe``) and ``autopilot``."""
    p = sub.add_parser(
        "bridge",
        help="MAVLink bridge: the plant FMU as a vehicle for PX4 (simulator API)",
        epilog="examples:\n  acms bridge px4                  # then start PX4 SITL (PX4_SIM_HOSTNAME=127.0.0.1)\n"
        "  acms bridge px4 --instance 1     # port 4561 for a second PX4 instance",
    )
    bsub = p.add_subparsers(dest="link", metavar="LINK", required=True)
    q = bsub.add_parser(
        "px4",
        help="PX4's simulator API: TCP server, lockstep",
        epilog="examples:\n  acms bridge px4 --port 4560 --fmu fmus/ACMSPlant.fmu\n"
        "  acms bridge px4 --set plant.arm.modes=3 --set plant.arm.routing=disks  # a modal arm",
    )
    q.add_argument("--host", default="127.0.0.1", help="address to listen on (default: %(default)s)")
    q.add_argument("--port", type=int, default=4560, help="TCP port, 1..65535 (default: %(default)s)")
    q.add_argument("--instance", type=int, default=0, help="PX4 instance, added to the port (default: %(default)s)")
    q.add_argument("--fmu", default=PLANT_FMU, help="plant FMU (default: %(default)s, built if missing)")
    q.add_argument(
        "--continue-on-reconnect",
        action="store_true",
        help="keep the vehicle's state when PX4 reconnects (default: reset)",
    )
    q.add_argument("--no-ground", action="store_true", help="free flight, no ground plane")
    _add_channels_and_home(q)
    q.add_argument(
        "--scenario-start",
        metavar="SCENARIO",
        help="start from a scenario's initial state (e.g. helix, with --no-ground)",
    )
    q.add_argument(
        "--sensor-noise",
        type=float,
        default=1.0,
        metavar="SCALE",
        help="sensor noise times the realistic levels (Gazebo-classic's); 0 = off, which PX4 rejects as "
        "stale sensors (default: %(default)s)",
    )
    q.add_argument(
        "--lockstep-timeout",
        type=float,
        metavar="S",
        help="seconds to wait for PX4's actuators before stepping with the held inputs, > 0 (default: 0.1)",
    )
    q.add_argument(
        "--speed",
        type=float,
        default=0.0,
        help="at most this many simulated seconds per wall-clock second in lockstep (1 = real time, "
        "as Gazebo paces PX4); 0 = as fast as PX4 answers (default: %(default)s)",
    )
    q.add_argument(
        "--no-state-vectors",
        action="store_true",
        help="send no [xi, xi_dot] DEBUG_VECTs (for acms autopilot; PX4 ignores them): six messages fewer per step",
    )
    q.add_argument(
        "--record",
        metavar="FILE",
        help="write the plant's truth (pose, tip, thrusts, tensions) to this CSV file, one row per step",
    )
    q.set_defaults(func=_cmd_bridge_px4)
    q = bsub.add_parser(
        "gcs",
        help="ground-station / external-controller link on UDP (QGroundControl, MAVSDK)",
        epilog="examples:\n  acms bridge gcs                       # QGroundControl on 14550\n"
        "  acms bridge gcs --udp 127.0.0.1:14540  # a MAVSDK app (udpin://127.0.0.1:14540)\n"
        "  acms bridge gcs --speed 0 --duration 60\n"
        "  acms bridge gcs --home -33.86,151.21,40   # home in Sydney (south, east)\n"
        "  acms bridge gcs --bind 0.0.0.0 --udp 192.168.1.20:14550  # a ground station on the LAN",
    )
    q.add_argument(
        "--udp", default="127.0.0.1:14550", help="where telemetry goes, HOST:PORT, IPv4 (default: %(default)s)"
    )
    q.add_argument(
        "--bind",
        default="127.0.0.1",
        metavar="ADDRESS",
        help="local IPv4 address of the link's socket; the --udp host must be reachable from it "
        "(0.0.0.0: any interface; default: %(default)s, this machine only)",
    )
    q.add_argument("--fmu", default=PLANT_FMU, help="plant FMU (default: %(default)s, built if missing)")
    q.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="times wall-clock time, 0.01..100, or 0 = as fast as possible (default: %(default)s)",
    )
    q.add_argument("--duration", type=float, help="stop after this many simulated seconds (> 0)")
    _add_channels_and_home(q)
    q.add_argument(
        "--setpoint-timeout",
        type=float,
        default=0.5,
        help="seconds after which a rotor setpoint falls back to zero thrust, 0.01..60 (default: %(default)s)",
    )
    q.add_argument("--no-ground", action="store_true", help="free flight, no ground plane")
    q.set_defaults(func=_cmd_bridge_gcs)
    q = bsub.add_parser(
        "airframe",
        help="PX4 SITL airframe file (geometry, thrust curve, hover, output functions)",
        epilog="example:\n  acms bridge airframe --out 22001_none_acms_octa  # for ROMFS/.../init.d-posix/airframes",
    )
    q.add_argument("--params", help="TOML parameter file (default: the defaults)")
    q.add_argument("--out", help="file to write (default: standard output)")
    q.set_defaults(func=_cmd_bridge_airframe)

    p = sub.add_parser(
        "autopilot",
        help="the scenario's controller as an external autopilot of the PX4 simulator API",
        epilog="example (two terminals):\n"
        "  acms bridge px4 --no-ground --scenario-start helix --lockstep-timeout 10\n"
        "  acms autopilot helix --duration 30\n"
        "  acms autopilot helix --set controller.class=examples.pd_controller:PDController  "
        "# your controller",
    )
    p.add_argument("scenario", help="helix, infinity, or a scenario TOML file (reference, gains, model)")
    p.add_argument("--host", default="127.0.0.1", help="bridge address (default: %(default)s)")
    p.add_argument("--port", type=int, default=4560, help="bridge TCP port, 1..65535 (default: %(default)s)")
    p.add_argument("--instance", type=int, default=0, help="added to the port (default: %(default)s)")
    p.add_argument("--duration", type=float, help="seconds to fly, > 0 (default: the scenario's)")
    p.add_argument("--out", help="output directory (default: out/autopilot-NAME; written also when the run ends early)")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="change a scenario setting (repeatable)")
    p.add_argument("--quiet", action="store_true", help=QUIET_HELP)
    p.set_defaults(func=_cmd_autopilot)
