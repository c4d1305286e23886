"""The ``acms`` commands of the in-process runs and studies, and the helpers every command that
runs a flight shares (the end-of-run report, the start notice, titles, the replay).

- runs: ``demo``, ``simulate``, ``reproduce``; ``campaign`` (its parser lives with the campaign)
- the replay: ``view``
- settings files: ``scenario``, ``params``

Registering a command imports nothing heavy: models, numba and the viewer load inside the
handlers, when a command runs. The registrations add to subparsers of
``acms_fmu.cli.CommandParser`` (epilogs printed as written, or computed on --help).
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..model.params import MAX_MODES, ACMSParams, ParameterError
from ..validation import check_seconds

PARAMS_HELP = (
    "physical parameters from a TOML file (acms params > FILE), replacing the scenario's [plant]; "
    "--set plant.* still applies"
)
QUIET_HELP = "no progress bar"
NO_REPLAY_HELP = "no replay.html (3-D replay, see acms view)"
FORCE_HELP = (
    "replace the earlier run in --out (without it such a folder is refused; with no --out a run "
    "that would land on an earlier one goes to out/NAME-2, -3, ...)"
)


# --- shared by the commands that run a flight ----------------------------------------
def output_folder(args, default: str) -> tuple[Path, str]:
    """The run's folder (:func:`acms_fmu.sim.output.run_folder`): ``--out``, else ``default``
    or a fresh one beside it; and the notice that says so, printed (:func:`finish`) once the
    run has written there."""
    from ..sim.output import run_folder

    return run_folder(args.out, default, args.force)


def load_params(path: str | None) -> ACMSParams:
    return ACMSParams.from_toml(path) if path else ACMSParams()


def finish(metrics: dict, paths, label: str, out: Path, notice: str = "") -> int:
    """List what was written (after the notice of :func:`output_folder`, if any); a run that
    did not complete gets one line on stderr and a non-zero status (130 SIGINT, 143 SIGTERM,
    3 diverged)."""
    if notice:
        print(notice)
    for p in paths:
        print(f"  wrote {p}")
    status = metrics.get("status", "completed")
    if status == "completed":
        return 0
    reason = metrics.get("reason", "")
    print(
        f"acms: {label} {status} at t = {metrics['time_reached_s']:g} s of {metrics['duration_s']:g} s"
        f"{f' ({reason})' if reason else ''}; what was simulated is in {out}",
        file=sys.stderr,
    )
    if metrics.get("traceback"):  # the user's code failed: its traceback (also in metrics.json)
        print(metrics["traceback"].rstrip(), file=sys.stderr)
    if status == "interrupted":
        return 143 if reason.startswith("SIGTERM") else 130
    return 3


def announce(args, what: str):
    """A callback printing, when stepping starts, what runs (not with --quiet)."""
    if args.quiet:
        return None
    return lambda: print(f"acms: running {what} (Ctrl-C stops and keeps the outputs)", file=sys.stderr, flush=True)


def run_title(name: str, out: Path, sets: list[str], params: str | None) -> tuple[str, str]:
    """Figure title (the run: its output folder's name, else the scenario's) and subtitle
    (what was changed)."""
    title = out.name if out.name and out.name != name else name
    if title != name:
        title = f"{title} ({name})"
    changed = list(sets) + ([f"params {params}"] if params else [])
    return title, ", ".join(changed)


def realtime_factor(value: float | None) -> str:
    """A real-time factor as read: whole numbers from 10 up, two digits below (a lockstep
    flight at 0.4 is not "0"), "unmeasured" when the run took no time."""
    if value is None:
        return "unmeasured"
    return f"{value:.0f}" if value >= 10 else f"{value:.2g}"


def summary_line(m: dict) -> str:
    pr = ", ".join(f"{v * 1e3:.3g}" for v in m["position_rms_m"])
    return (
        f"{m['scenario']}: position RMS [{pr}] mm, attitude RMS {max(m['attitude_rms_rad']):.2g} rad, "
        f"arm RMS [{', '.join(f'{v:.2g}' for v in m['arm_rms_rad'])}] rad, "
        f"thrust {m['thrust_range_n'][0]:.2f}..{m['thrust_range_n'][1]:.2f} N, "
        f"real-time factor {realtime_factor(m['realtime_factor'])}"
    )


def transient_note(duration: float, transient: float) -> str:
    """The summary's note when a run (``duration`` s) is not longer than its ``transient``:
    compute_metrics then measures every step, the transient included."""
    if transient < duration:
        return ""
    return (
        f"\n  (the run is not longer than its {transient:g} s transient: these metrics are over "
        "the whole run, the transient included; set transient or duration)"
    )


def replays(args, *run_dirs, params=None) -> list[Path]:
    """replay.html in each run directory unless --no-replay."""
    from ..viewer import write_replay

    return [] if args.no_replay else [write_replay(d, params) for d in run_dirs]


def write_or_print(text: str, path: str | None) -> int:
    """text into the file path (and a line saying so), or on standard output if None."""
    if path:
        Path(path).write_text(text)
        print(f"wrote {path}")
    else:
        sys.stdout.write(text)
    return 0


# --- runs -----------------------------------------------------------------------------
def _cmd_demo(args) -> int:
    from ..sim.demo import run_open_loop

    out, notice = output_folder(args, "out/demo")
    m = run_open_loop(
        out,
        duration=args.duration,
        tension=args.tension,
        params=load_params(args.params),
        progress=None if not args.quiet else False,
        started=announce(args, f"open loop, {args.duration:g} s"),
    )
    if m["final_q1_rad"] is not None and m["status"] == "completed":
        print(
            f"open-loop run of {m['duration_s']:g} s (real-time factor {m['realtime_factor']:.0f}): "
            f"arm bent to {m['final_q1_rad']:.3f} rad, UAV pitched to {m['final_pitch_rad']:.3f} rad"
        )
    names = ["timeseries.csv", "metrics.json", "params.toml"] + (
        ["openloop.png"] if m["final_q1_rad"] is not None else []
    )
    return finish(m, [out / n for n in names], "demo", out, notice)


def _cmd_simulate(args) -> int:
    from ..sim.runs import run
    from ..sim.scenario import load_scenario

    sets = list(args.set or [])
    if args.duration is not None:
        sets.append(f"duration={args.duration}")
    if args.controller:
        from ..control.interfaces import load_controller_class

        load_controller_class(args.controller, "--controller")  # refused here by the option's name
        sets.append(f"controller.class={args.controller}")
    scenario = load_scenario(args.scenario, sets, args.params)
    out, notice = output_folder(args, f"out/{scenario.name}")
    title, subtitle = run_title(scenario.name, out, sets, args.params)
    # the folder was checked above (output_folder): run() writes there
    flight = run(
        scenario,
        out=out,
        force=True,
        progress=None if not args.quiet else False,
        title=title,
        subtitle=subtitle,
        started=announce(args, f"{scenario.name}, {scenario.duration:g} s"),
    )
    metrics, paths = flight.metrics, list(flight.files)
    if metrics.get("status", "completed") == "completed":
        paths += replays(args, out, params=scenario.plant)
    if "position_rms_m" in metrics:
        print(summary_line(metrics) + transient_note(scenario.duration, scenario.transient))
    return finish(metrics, paths, scenario.name, out, notice)


def _cmd_reproduce(args) -> int:
    from ..studies.reproduce import reproduce

    check_seconds("--duration", args.duration)
    if args.plant_modes is not None and not 2 <= args.plant_modes <= MAX_MODES:
        raise ParameterError(f"--plant-modes {args.plant_modes} is invalid: must be an integer in 2..{MAX_MODES}")
    from ..sim.output import earlier_series, run_folder

    out, notice = run_folder(args.out, "out/reproduce", args.force, earlier=earlier_series)
    if notice:  # before the runs: they take minutes
        print(notice, file=sys.stderr)
    table, results = reproduce(
        out,
        duration=args.duration,
        progress=None if not args.quiet else False,
        params=args.params,
        plant_modes=args.plant_modes,
        started=None if args.quiet else lambda name: print(f"acms: running {name}", file=sys.stderr, flush=True),
    )
    replays(args, *sorted(p.parent for p in out.glob("*/timeseries.csv")))
    print(table)
    print(f"  wrote {out / 'summary.md'} and one folder per run")
    ended = [(n, m) for n, m in results.items() if m.get("status", "completed") != "completed"]
    if not ended:
        return 0
    codes = [finish(m, [], n, out / n) for n, m in ended[-1:]]
    return codes[0]


def register_runs(sub) -> None:
    """``demo``, ``simulate``, ``reproduce``."""
    p = sub.add_parser(
        "demo",
        help="open-loop simulation: hover thrust, one tendon pulled",
        epilog="example:\n  acms demo --duration 3 --tension 4 --out out/demo",
    )
    p.add_argument("--out", help="output directory (default: out/demo)")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.add_argument("--duration", type=float, default=3.0, help="simulated time in s (default: %(default)s)")
    p.add_argument("--tension", type=float, default=4.0, help="tension on tendon 1 in N (default: %(default)s)")
    p.add_argument("--params", help="TOML parameter file (defaults: acms params)")
    p.add_argument("--quiet", action="store_true", help=QUIET_HELP)
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser(
        "simulate",
        help="closed-loop flight of a scenario, in process",
        epilog="examples:\n  acms simulate helix\n  acms simulate infinity --out /tmp/inf "
        "--set controller.tendon_rule=table2\n  acms simulate my_scenario.toml "
        "--set plant.arm.length=0.6\n"
        "  acms simulate helix --controller examples.pd_controller:PDController\n"
        "  acms simulate helix --controller my_ctrl:MyController "
        "--set controller.options.gain=2.0\n"
        "  acms simulate helix --set trajectory.class=my_traj:MyTrajectory\n"
        "(your own controller or trajectory: acms_fmu/control/interfaces.py and the templates "
        "beside it; the working directory is searched for its module)",
    )
    p.add_argument("scenario", help="helix, infinity, or a scenario TOML file")
    p.add_argument("--out", help="output directory (default: out/NAME)")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.add_argument("--duration", type=float, help="override the scenario's duration (s)")
    p.add_argument(
        "--controller",
        metavar="MODULE:CLASS",
        help="your controller class instead of the built-in one (as --set controller.class=...; "
        "its options: --set controller.options.KEY=VALUE)",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="change a scenario setting, e.g. uncertainty.uav_mass_scale=1.2 (repeatable; keys: acms scenario --help)",
    )
    p.add_argument("--params", metavar="FILE", help=PARAMS_HELP)
    p.add_argument("--quiet", action="store_true", help=QUIET_HELP)
    p.add_argument("--no-replay", action="store_true", help=NO_REPLAY_HELP)
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser(
        "reproduce",
        help="the paper's section 6: both flights, robustness, adaptation off",
        epilog="examples:\n  acms reproduce --out docs/results --force\n"
        "  acms reproduce --plant-modes 3 --out out/reproduce-modes   (each run also with "
        "a 3-mode plant)",
    )
    p.add_argument(
        "--out",
        help="output directory (default: out/reproduce, or out/reproduce-2, -3, ... when an earlier series is there)",
    )
    p.add_argument(
        "--force", action="store_true", help="replace the earlier series in --out (without it such a folder is refused)"
    )
    p.add_argument("--duration", type=float, help="shorten every run to this many seconds")
    p.add_argument(
        "--plant-modes",
        type=int,
        metavar="N",
        help=f"fly every run a second time with the plant's arm in N curvature modes (2..{MAX_MODES}), "
        "tendons through the disks, the controller unchanged (one section); rows NAME-Nmodes",
    )
    p.add_argument("--params", metavar="FILE", help=PARAMS_HELP)
    p.add_argument("--quiet", action="store_true", help=QUIET_HELP)
    p.add_argument("--no-replay", action="store_true", help=NO_REPLAY_HELP)
    p.set_defaults(func=_cmd_reproduce)


# --- the replay -----------------------------------------------------------------------
def _cmd_view(args) -> int:
    from ..viewer import write_replay

    path = write_replay(
        Path(args.run_dir),
        load_params(args.params) if args.params else None,
        Path(args.out) if args.out else None,
        open_browser=args.open,
    )
    print(f"  wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


def register_view(sub) -> None:
    """``view``."""
    p = sub.add_parser(
        "view",
        help="3-D replay of a run as one self-contained HTML file",
        epilog="examples:\n  acms view out/helix                   # out/helix/replay.html\n"
        "  acms view out/helix --out /tmp/h.html --open\n"
        "  acms view /tmp/run --params my.toml   # a run with changed geometry\n"
        "  (in the page: drag to turn, wheel to zoom; file.html#t=12.5 opens at 12.5 s)",
    )
    p.add_argument("run_dir", help="run directory with timeseries.csv (and metrics.json)")
    p.add_argument("--out", help="HTML file to write (default: RUN_DIR/replay.html)")
    p.add_argument("--open", action="store_true", help="open it in the default web browser")
    p.add_argument("--params", help="TOML parameter file of the run (default: its scenario's, from metrics.json)")
    p.set_defaults(func=_cmd_view)


# --- settings files -------------------------------------------------------------------
def _cmd_scenario(args) -> int:
    from ..sim.scenario import load_scenario

    sys.stdout.write(load_scenario(args.scenario, list(args.set or []), args.params).to_toml())
    return 0


#: significant digits of the numbers ``acms params`` prints (a default computed as 3.2 + 3 * 0.091
#: reads 3.473, not 3.4730000000000003); a run's own params.toml keeps every value exact
PRINTED_DIGITS = 12
_FLOAT_TOKEN = r"-?(?:\d+\.\d*(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)"


def readable_float(text: str) -> str:
    """A TOML float (``text``) with at most :data:`PRINTED_DIGITS` significant digits, still a
    TOML float (``15.0`` stays ``15.0``, ``207000000000.0`` reads ``2.07e+11``)."""
    shown = format(float(text), f".{PRINTED_DIGITS}g")
    return shown if any(c in shown for c in ".en") else shown + ".0"


def params_with_units(params: ACMSParams) -> str:
    """The parameters as TOML (:meth:`ACMSParams.to_toml`), each value under a comment with its
    unit and meaning (the fields' metadata), numbers to :data:`PRINTED_DIGITS` significant
    digits: the file ``acms params > my.toml`` writes."""
    import dataclasses
    import re

    from .. import __version__

    notes = {
        f"{section.name}.{f.name}": f.metadata
        for section in dataclasses.fields(params)
        for f in dataclasses.fields(getattr(params, section.name))
    }
    lines, table = (
        [
            f"# acms {__version__} default parameters; numbers to {PRINTED_DIGITS} significant "
            "digits (a run's params.toml holds the exact values)"
        ],
        "",
    )
    for line in params.to_toml().splitlines():
        if line.startswith("["):
            table = line.strip("[]")
        elif " = " in line and f"{table}.{line.split(' = ', 1)[0]}" in notes:
            key, value = line.split(" = ", 1)
            meta = notes[f"{table}.{key}"]
            unit = f"{meta['unit']}: " if meta.get("unit") else ""
            lines.append(f"# {unit}{meta.get('description', '')}")
            if not value.startswith(('"', "'")):  # numbers and lists of numbers (not text)
                line = f"{key} = " + re.sub(_FLOAT_TOKEN, lambda m: readable_float(m.group()), value)
        lines.append(line)
    return "\n".join(lines) + "\n"


def _cmd_params(args) -> int:
    if args.check:
        p = ACMSParams.from_toml(args.check)
        print(f"{args.check}: valid (total mass {p.total_mass:.4f} kg)")
        return 0
    return write_or_print(params_with_units(ACMSParams()), args.write)


def examples_folder() -> Path:
    """Where the examples are: the installed ``acms_fmu.examples`` (a clone's ``examples/``
    through the editable install), else the source tree's ``examples/``."""
    from importlib import resources

    try:
        return Path(str(resources.files("acms_fmu.examples")))
    except ModuleNotFoundError:  # the source tree on sys.path, not installed
        return Path(__file__).resolve().parents[2] / "examples"


def example_files() -> dict[str, str]:
    """Each example's file name and its first line of description (a module's docstring, a
    spec's first comment, a notebook's title)."""
    import ast
    import itertools
    import json

    found = {}
    for path in sorted(examples_folder().iterdir()):
        if path.name.startswith(("_", ".")) or path.suffix not in (".py", ".toml", ".ipynb"):
            continue
        text = path.read_text()
        if path.suffix == ".py":
            line = (ast.get_docstring(ast.parse(text)) or "").splitlines()[:1]
        elif path.suffix == ".toml":
            lead = [ln.lstrip("# ") for ln in itertools.takewhile(lambda ln: ln.startswith("#"), text.splitlines())]
            line = [" ".join(lead)] if lead else []
        else:
            cells = [c for c in json.loads(text)["cells"] if c["cell_type"] == "markdown"]
            line = ["".join(cells[0]["source"]).splitlines()[0].lstrip("# ")] if cells else []
        found[path.name] = line[0] if line else ""
    return found


def _cmd_examples(args) -> int:
    import shutil

    files = example_files()
    if not args.copy:
        width = max(map(len, files))
        for name, what in files.items():
            print(f"  {name:<{width}}  {what}")
        print(f"(in {examples_folder()}; acms examples --copy DIR copies them there)")
        return 0
    dest = Path(args.copy)
    there = [name for name in files if (dest / name).exists()]
    if there and not args.force:
        raise ParameterError(
            f"--copy {dest}: {', '.join(there)} already there; name another folder, or give --force to replace them"
        )
    dest.mkdir(parents=True, exist_ok=True)
    for name in files:
        shutil.copyfile(examples_folder() / name, dest / name)
        print(f"  wrote {dest / name}")
    print(f"then, in {dest}: acms simulate helix --controller pd_controller:PDController")
    return 0


def _scenario_epilog() -> str:
    """The scenario keys (the scenario module loads the controller and so numba: called
    only when the help is printed)."""
    from ..sim.scenario import keys_text

    return (
        "scenario file keys (TOML; --set KEY=VALUE with the same dotted keys):\n"
        + keys_text()
        + "\n\nexamples:\n  acms scenario helix > my.toml\n"
        "  acms scenario helix --set controller.adaptation=false\n"
        "  acms simulate my.toml"
    )


def register_settings(sub) -> None:
    """``scenario`` (its epilog a function: the keys need the scenario module), ``examples``,
    ``params``."""
    p = sub.add_parser(
        "scenario",
        help="print a scenario as it would run (every key, after --set); the file format",
        description="Print a scenario with every setting resolved (defaults filled in, --set and "
        "--params applied), as TOML that acms simulate accepts.",
        epilog=_scenario_epilog,
    )
    p.add_argument("scenario", help="helix, infinity, or a scenario TOML file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="change a setting (repeatable)")
    p.add_argument("--params", metavar="FILE", help="physical parameters from a TOML file")
    p.set_defaults(func=_cmd_scenario)

    p = sub.add_parser(
        "examples",
        help="list the examples installed with the package, or copy them",
        epilog="examples:\n  acms examples\n  acms examples --copy my-examples\n"
        "  acms simulate helix --controller acms_fmu.examples.pd_controller:PDController",
    )
    p.add_argument("--copy", metavar="DIR", help="copy every example into DIR (created if missing)")
    p.add_argument("--force", action="store_true", help="with --copy: replace files of the same names in DIR")
    p.set_defaults(func=_cmd_examples)

    p = sub.add_parser(
        "params",
        help="print, write or check physical parameters (TOML)",
        epilog="examples:\n  acms params > my.toml\n  acms params --check my.toml",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--write", metavar="FILE", help="write the defaults to FILE")
    g.add_argument("--check", metavar="FILE", help="validate FILE and report")
    p.set_defaults(func=_cmd_params)


def register_campaign(sub) -> None:
    """``acms campaign`` (its parser lives with the campaign; it imports no numba or dask)."""
    from ..studies.campaign import add_parser

    add_parser(sub)
