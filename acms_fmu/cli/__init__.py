"""The ``acms`` command line, the top layer: dispatch, and one module per command group.
May import every other package (nothing imports it).

The groups register their commands and hold their bodies (``sim``: the in-process runs,
studies, view and settings; ``cosim``: the FMUs and the co-simulation; ``bridge``: the MAVLink
links); this module assembles the parser from those registrations, runs the chosen command and
turns a user error into one line on stderr and a non-zero status. Any other exception is a bug:
one line on stderr naming it and a file with its traceback (``--debug`` prints the traceback
instead), status 70 (EX_SOFTWARE). Building the parser imports no numba, fmpy or pymavlink.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import traceback

from ..model.params import ParameterError
from . import bridge, cosim, sim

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
  acms campaign robustness.toml     many runs over grids and random samples on Dask; --help shows two specs
  acms examples --copy my-examples  the examples installed with the package (a controller, a notebook), to edit
  acms simulate helix --controller examples.pd_controller:PDController   your own controller class
  acms build-controller-fmu examples.pd_controller:PDController --out pd.fmu
  acms cosim helix --controller-fmu pd.fmu   your controller FMU in place of ACMSController
  acms view out/helix               3-D replay of a run: out/helix/replay.html (one file, opens offline)
  acms fmu-env                      environment a non-Python FMI tool needs to load the FMUs
  acms bridge px4                   PX4 simulator API on 127.0.0.1:4560 (lockstep), the plant FMU as vehicle
  acms demo                         open-loop run, outputs in out/demo
  acms demo --duration 10 --tension 6 --out /tmp/run
  acms params                       print the default parameters as TOML
  acms params --check my.toml       validate a parameter file
  acms demo --params my.toml        run with parameters from a file
  acms --debug simulate helix       a failure that is a bug prints its traceback
"""
#: the exit status of a failure that is a bug, not a user's error (sysexits.h EX_SOFTWARE)
EX_SOFTWARE = 70


class CommandParser(argparse.ArgumentParser):
    """The parser of a command (and of its subcommands). Its epilog, the examples, is
    printed as written, and may be a function, called when the help is formatted: a
    command whose help shows what only a heavy import knows (``acms scenario --help``: the
    scenario keys) registers without that import."""

    def __init__(self, *args, formatter_class=argparse.RawDescriptionHelpFormatter, **kwargs):
        super().__init__(*args, formatter_class=formatter_class, **kwargs)

    def format_help(self) -> str:
        if callable(self.epilog):
            self.epilog = self.epilog()
        return super().format_help()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="acms",
        description="Aerial continuum manipulation system: coupled model, simulation and tools.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--debug",
        action="store_true",
        help="print the traceback of a failure that is not a user's error (else it goes to a file)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=CommandParser)
    # each layer adds its own commands; acms --help lists them in this order
    for register in (
        sim.register_runs,
        cosim.register_runs,
        sim.register_campaign,
        sim.register_view,
        bridge.register,
        cosim.register_fmu_env,
        sim.register_settings,
    ):
        register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run a command; a user error is one line on stderr (no traceback) and a non-zero status."""
    import zipfile

    from ..sim.output import Terminated, terminate_as_interrupt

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
    except RuntimeError as exc:  # CosimError: an FMU refused a call (names it and the call); a user's code failed
        from ..control.watchdog import UserCodeError
        from ..cosim.ports import CosimError

        if not isinstance(exc, (CosimError, UserCodeError)):
            return _internal_error(exc, args.debug, argv)
        print(f"acms: {_one_line(exc)}", file=sys.stderr)
        if getattr(exc, "traceback", ""):
            print(exc.traceback.rstrip(), file=sys.stderr)
        return 1
    except Exception as exc:  # a bug: one line, and the traceback where it can be read
        return _internal_error(exc, args.debug, argv)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _internal_error(exc: BaseException, debug: bool, argv: list[str] | None) -> int:
    """A failure that is not a user's error: with --debug the traceback on stderr (raised),
    else one line naming the error and a log file that holds the traceback."""
    if debug:
        raise exc
    text = "".join(traceback.format_exception(exc))
    try:
        fd, path = tempfile.mkstemp(prefix=f"acms-error-{time.strftime('%Y%m%d-%H%M%S')}-", suffix=".log")
        with os.fdopen(fd, "w") as fh:
            fh.write(f"acms {' '.join(sys.argv[1:] if argv is None else argv)}\n{text}")
        where = f"the traceback is in {path}"
    except OSError:
        where = "the traceback could not be written to a file"
    print(
        f"acms: internal error: {type(exc).__name__}: {_one_line(exc)} ({where}; acms --debug ... prints it; "
        "please report it)",
        file=sys.stderr,
    )
    return EX_SOFTWARE


def _one_line(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    if isinstance(exc, OSError) and exc.filename and exc.strerror:
        text = f"{exc.filename}: {exc.strerror}"
    return " | ".join(line.strip() for line in text.splitlines() if line.strip())
