"""The ``acms`` commands of the FMUs and the co-simulation: ``build-fmus``, ``build-controller-fmu``,
``cosim`` and ``fmu-env``.

Registering a command imports nothing heavy: fmpy, pythonfmu and the master load inside
the handlers, when a command runs. The registrations add to subparsers of
``acms_fmu.cli.CommandParser`` (epilogs printed as written).
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..control.watchdog import DEFAULT_TIME_LIMIT_S
from .sim import (
    FORCE_HELP,
    NO_REPLAY_HELP,
    PARAMS_HELP,
    QUIET_HELP,
    announce,
    finish,
    output_folder,
    replays,
    run_title,
    summary_line,
    transient_note,
)

FMU_DIR = "fmus"  # where build-fmus writes and cosim looks by default
FMU_NAMES = ("ACMSPlant", "ACMSController", "ACMSReference")


def build_fmus_into(out: Path) -> None:
    """The three FMUs and ACMS.ssp in out (and their FMI 3.0 twins in out/fmi3), each file
    written listed."""
    from ..packaging.build import build_fmus
    from ..sim.output import COMPILE_ESTIMATE_S, compiling_notice

    # building instantiates each slave, which compiles the kernels on a cold cache: said first
    for p in compiling_notice(lambda: build_fmus(Path(out)), about_s=COMPILE_ESTIMATE_S["fmus"]):
        print(f"  wrote {p}")


def _cmd_build_fmus(args) -> int:
    build_fmus_into(Path(args.out))
    return 0


def _cmd_build_controller_fmu(args) -> int:
    from ..packaging.plugin_build import build_controller_fmu

    from ..sim.scenario import parse_assignment

    options = dict(parse_assignment(text, "--option") for text in args.option or [])
    path = build_controller_fmu(
        args.controller,
        Path(args.out),
        args.name,
        options=options,
        time_limit=args.time_limit,
        fmi_version=args.fmi_version,
    )
    print(f"  wrote {path}")
    return 0


def _cmd_cosim(args) -> int:
    from ..cosim.run import cosim

    sets = list(args.set or [])
    fmu_dir = Path(args.fmus)
    stem = Path(args.target).stem
    out, notice = output_folder(args, f"out/cosim-{stem}")  # refused here, before any FMU is built
    if args.target.endswith(".ssp"):
        if not Path(args.target).is_file():
            raise FileNotFoundError(f"{args.target}: no such SSP file (acms build-fmus writes fmus/ACMS.ssp)")
    elif not all((fmu_dir / f"{n}.fmu").is_file() for n in FMU_NAMES):
        if args.fmus != FMU_DIR:  # a directory given by hand: a typo must not build four FMUs there
            raise FileNotFoundError(
                f"--fmus {args.fmus}: no {', '.join(n + '.fmu' for n in FMU_NAMES)} there "
                f"(build them: acms build-fmus --out {args.fmus})"
            )
        print(f"FMUs missing in {fmu_dir}: building them", file=sys.stderr)
        build_fmus_into(fmu_dir)
    title, subtitle = run_title(stem, out, sets, args.params)
    metrics, paths = cosim(
        args.target,
        out,
        fmu_dir,
        sets,
        args.ordering,
        args.step,
        args.transient,
        args.duration,
        progress=None if not args.quiet else False,
        params=args.params,
        title=f"{title} (FMUs)",
        started=announce(args, f"{args.target} through the FMUs"),
        controller_fmu=Path(args.controller_fmu) if args.controller_fmu else None,
        finished=lambda m, written: finish(m, written, f"cosim {stem}", out, notice),
    )
    if metrics.get("status", "completed") == "completed":
        paths += replays(args, out)
    if "position_rms_m" in metrics:
        print(
            summary_line(metrics)
            + f" [{metrics['mode']}]"
            + transient_note(metrics["duration_s"], _transient(args, sets))
        )
    return finish(metrics, paths, f"cosim {stem}", out, notice)


def _transient(args, sets) -> float:
    """The transient a cosim run left out of its metrics: --transient, else the scenario's
    (an SSP's: cosim.run.SSP_TRANSIENT_S)."""
    from ..cosim.run import SSP_TRANSIENT_S
    from ..sim.scenario import load_scenario

    if args.transient is not None:
        return args.transient
    return SSP_TRANSIENT_S if args.target.endswith(".ssp") else load_scenario(args.target, sets, args.params).transient


def register_runs(sub) -> None:
    """``build-fmus``, ``cosim``."""
    p = sub.add_parser(
        "build-fmus",
        help="build the plant, controller and reference FMUs and ACMS.ssp (FMI 2.0; their FMI 3.0 twins in OUT/fmi3)",
        epilog="example:\n  acms build-fmus --out fmus\n  acms cosim helix --fmus fmus/fmi3     # the FMI 3.0 FMUs",
    )
    p.add_argument("--out", default=FMU_DIR, help="output directory (default: %(default)s)")
    p.set_defaults(func=_cmd_build_fmus)

    p = sub.add_parser(
        "build-controller-fmu",
        help="your controller class as a controller FMU (for cosim --controller-fmu)",
        description="Build an FMI 2.0 co-simulation FMU of a controller class (the interface of "
        "acms_fmu.control.interfaces): its module file is bundled, the FMU has the "
        "variables of the controller FMU interface (docs/controllers.md).",
        epilog="examples:\n  acms build-controller-fmu examples.pd_controller:PDController --out pd.fmu\n"
        "  acms build-controller-fmu examples.pd_controller:PDController --out pd-soft.fmu "
        "--option damping_ratio=0.7\n"
        "  acms cosim helix --controller-fmu pd.fmu",
    )
    p.add_argument(
        "controller",
        metavar="MODULE:CLASS",
        help="the class, e.g. examples.pd_controller:PDController (the working directory is searched first)",
    )
    p.add_argument("--out", required=True, help="FMU file to write, e.g. pd.fmu")
    p.add_argument("--name", help="model identifier (default: the class's name)")
    p.add_argument(
        "--option",
        action="append",
        metavar="KEY=VALUE",
        help="a keyword option of the class, as controller.options.KEY in a scenario (TOML value; "
        "repeatable); the FMU builds the class with them",
    )
    p.add_argument(
        "--time-limit",
        type=float,
        default=DEFAULT_TIME_LIMIT_S,
        metavar="S",
        help="longest the check of the class (its constructor, one update) may take, in s (default: "
        "%(default)s; in a run: the scenario's controller.time_limit)",
    )
    p.add_argument(
        "--fmi-version",
        choices=("2.0", "3.0"),
        default="2.0",
        help="FMI version of the FMU (default: %(default)s; 3.0 needs a C compiler and makes the vectors "
        "array variables, for cosim --fmus fmus/fmi3)",
    )
    p.set_defaults(func=_cmd_build_controller_fmu)

    p = sub.add_parser(
        "cosim",
        help="closed loop of the three FMUs under the fmpy master",
        epilog="examples:\n  acms cosim helix\n  acms cosim infinity --ordering jacobi --duration 20\n"
        "  acms cosim fmus/ACMS.ssp --out /tmp/ssp-run\n"
        "  acms build-controller-fmu examples.pd_controller:PDController --out pd.fmu\n"
        "  acms cosim helix --controller-fmu pd.fmu     # your controller FMU; writes "
        "out/cosim-helix/ACMS.ssp too\n"
        "  acms cosim fmus/ACMS.ssp --controller-fmu pd.fmu\n"
        "(the variables a controller FMU must have: docs/controllers.md)",
    )
    p.add_argument("target", help="helix, infinity, a scenario TOML file, or an SSP file")
    p.add_argument("--out", help="output directory (default: out/cosim-NAME)")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.add_argument(
        "--fmus",
        default=FMU_DIR,
        help="directory of the FMUs for a scenario (default: %(default)s, "
        "built if missing; any other directory must hold them)",
    )
    p.add_argument(
        "--ordering",
        choices=("gauss-seidel", "jacobi"),
        default="gauss-seidel",
        help="exchange order of one communication step (default: %(default)s)",
    )
    p.add_argument("--step", type=float, help="communication step in s (default: the scenario's, 0.01 for an SSP)")
    p.add_argument("--transient", type=float, help="seconds left out of the metrics (default: the scenario's, 5)")
    p.add_argument("--duration", type=float, help="simulated time in s (default: the scenario's or the SSP's)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="change a scenario setting (repeatable)")
    p.add_argument("--params", metavar="FILE", help=PARAMS_HELP)
    p.add_argument(
        "--controller-fmu",
        metavar="FMU",
        help="a controller FMU of your own in place of ACMSController (checked for the controller "
        "interface; acms build-controller-fmu makes one of a class)",
    )
    p.add_argument("--quiet", action="store_true", help=QUIET_HELP)
    p.add_argument("--no-replay", action="store_true", help=NO_REPLAY_HELP)
    p.set_defaults(func=_cmd_cosim)


def _cmd_fmu_env(args) -> int:
    from ..packaging.env import describe

    print(describe(shell=args.shell))
    return 0


def register_fmu_env(sub) -> None:
    """``fmu-env``."""
    p = sub.add_parser(
        "fmu-env",
        help="print the environment a non-Python FMI tool needs for these FMUs",
        epilog='example:\n  eval "$(acms fmu-env --shell)" && fmusim fmus/ACMSPlant.fmu',
    )
    p.add_argument("--shell", action="store_true", help="as export lines for a POSIX shell")
    p.set_defaults(func=_cmd_fmu_env)
