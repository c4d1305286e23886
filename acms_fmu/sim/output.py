"""Run outputs: CSV time series, metrics JSON, PNG plots and a terminal progress bar."""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Sequence

import numpy as np


def replace_atomically(path: Path, write) -> Path:
    """``write(tmp)`` to a temporary name beside path, then renamed onto path (os.replace):
    a reader sees the old file or the whole new one, never half of it. The temporary name
    keeps path's suffix (matplotlib picks the format by it); it is removed if write fails."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


#: the files that mark a folder as holding a run (every run writes both, a failed one too)
RUN_MARKERS = ("metrics.json", "timeseries.csv")


def holds_a_run(folder: Path) -> bool:
    """Whether folder holds an earlier run's outputs (one of :data:`RUN_MARKERS`)."""
    return earlier_run(folder) is not None


def earlier_run(folder: Path) -> str | None:
    """The marker of an earlier run in folder (one of :data:`RUN_MARKERS`), or None."""
    return next((name for name in RUN_MARKERS if (Path(folder) / name).is_file()), None)


#: what a series of runs (``acms reproduce``) writes beside its runs' folders
SERIES_MARKERS = ("summary.json", "summary.md")


def earlier_series(folder: Path) -> str | None:
    """The marker of an earlier series of runs in folder (its summary, or a run in one of its
    sub-folders: ``NAME/metrics.json``), or None."""
    folder = Path(folder)
    found = next((name for name in SERIES_MARKERS if (folder / name).is_file()), None)
    if found is None and folder.is_dir():
        found = next((f"{d.name}/{m}" for d in sorted(folder.iterdir()) if d.is_dir() and (m := earlier_run(d))), None)
    return found


def run_folder(
    out: str | Path | None,
    default: str | Path,
    force: bool = False,
    names: tuple[str, str] = ("--out", "--force"),
    earlier=earlier_run,
) -> tuple[Path, str]:
    """The folder a run writes to, never over an earlier run without being told, and a notice
    to print ("" when there is nothing to say).

    - ``out`` None (no ``--out``): ``default`` (``out/NAME``), or the first of
      ``out/NAME-2``, ``out/NAME-3``, ... that holds no run when it does;
    - ``out`` given: that folder; one that holds an earlier run is refused
      (:class:`~acms_fmu.validation.ParameterError` naming ``--out`` and ``--force``, or the
      ``names`` given) unless ``force``, and then the earlier run's files are replaced (the
      user's others are kept).

    ``earlier`` finds an earlier run's marker in a folder (:func:`~acms_fmu.sim.output.earlier_run`; a series of
    runs: :func:`~acms_fmu.sim.output.earlier_series`)."""
    from ..validation import ParameterError

    if out is not None:
        folder = Path(out)
        marker = earlier(folder)
        if marker is not None and not force:
            raise ParameterError(
                f"{names[0]} {folder} holds an earlier run ({marker}): name another folder, "
                f"or give {names[1]} to replace it"
            )
        return folder, ""
    folder = Path(default)
    if earlier(folder) is None:
        return folder, ""
    n = 2
    while earlier(folder.with_name(f"{folder.name}-{n}")) is not None:
        n += 1
    fresh = folder.with_name(f"{folder.name}-{n}")
    return fresh, f"acms: {folder} holds an earlier run, kept; this run's outputs are in {fresh}"


def write_text(path: Path, text: str) -> Path:
    """text (UTF-8) into path, atomically (:func:`replace_atomically`)."""
    return replace_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def write_csv(path: Path, names: Sequence[str], rows) -> Path:
    """CSV with a header row; one row per sample, full double precision; written atomically.
    rows: an (n, len(names)) array, or an iterable of such blocks (a long run's chunks, the
    same text as one array of them all: savetxt formats row by row)."""
    blocks = rows if isinstance(rows, Iterator) else [rows]

    def write(tmp: Path) -> None:
        with open(tmp, "w") as f:
            f.write(",".join(names) + "\n")
            for block in blocks:
                block = np.asarray(block, dtype=float)
                if block.ndim != 2 or block.shape[1] != len(names):
                    raise ValueError(f"{block.shape} rows do not match {len(names)} column names")
                np.savetxt(f, block, delimiter=",", fmt="%.17g")

    return replace_atomically(path, write)


def read_csv(path: Path, rows: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Columns of a CSV written by :func:`write_csv`, by name: every row, or only the data
    rows at the sorted indices ``rows`` (the others are skipped unparsed, so a long run's
    file is read in the memory of the rows kept)."""
    import itertools

    with open(path) as f:
        header = f.readline()
        lines = f if rows is None else _lines_at(f, np.asarray(rows, dtype=np.int64))
        data = np.genfromtxt(itertools.chain([header], lines), delimiter=",", names=True, ndmin=1)
    return {n: np.atleast_1d(data[n]) for n in data.dtype.names}


def _lines_at(lines, rows: np.ndarray):
    """The lines at the sorted indices rows."""
    wanted = iter(rows.tolist())
    next_row = next(wanted, None)
    for i, line in enumerate(lines):
        if next_row is None:
            return
        if i == next_row:
            yield line
            next_row = next(wanted, None)


def read_csv_column(path: Path, name: str) -> np.ndarray:
    """One column of a CSV written by :func:`write_csv` (a long run's time axis: parsed in
    C, one float a row in memory)."""
    with open(path) as f:
        names = f.readline().strip().split(",")
    if name not in names:
        raise ValueError(f"{path}: no column {name!r}")
    return np.atleast_1d(np.loadtxt(path, delimiter=",", skiprows=1, usecols=names.index(name), ndmin=1))


def write_json(path: Path, data: dict) -> Path:
    return write_text(path, json.dumps(data, indent=2, default=_jsonable) + "\n")


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(type(v).__name__)


class Progress:
    """A one-line progress bar on stderr when it is a terminal (or when forced)."""

    def __init__(self, total: float, label: str = "", enabled: bool | None = None, width: int = 30):
        self.total = total
        self.label = label
        self.width = width
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._start = time.perf_counter()
        self._last = -1.0

    def update(self, done: float) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.1 and done < self.total:
            return
        self._last = now
        frac = min(max(done / self.total, 0.0), 1.0) if self.total > 0 else 1.0
        bar = "#" * int(frac * self.width)
        elapsed = now - self._start
        rate = done / elapsed if elapsed > 0 else math.inf
        sys.stderr.write(
            f"\r{self.label} [{bar:<{self.width}}] {100 * frac:5.1f}%  "
            f"{done:.2f}/{self.total:.2f} s sim  x{rate:.0f} real time"
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            self.update(self.total)
            sys.stderr.write("\n")
            sys.stderr.flush()


def new_figure(**kwargs):
    """A matplotlib Figure that renders off-screen (no display, no pyplot state)."""
    from matplotlib.figure import Figure

    return Figure(**kwargs)


def save(fig, path: Path) -> Path:
    """PNG of fig; its title (the suptitle) is also the PNG's Title text chunk."""
    title = fig._suptitle.get_text() if fig._suptitle is not None else ""
    return replace_atomically(path, lambda tmp: fig.savefig(tmp, dpi=110, metadata={"Title": title} if title else None))


class Rows:
    """A 2-D float array that grows by chunks as rows are added (nothing is allocated for
    rows a run never reaches: 1e6 s at 0.01 s used to ask for 36.5 GiB up front)."""

    CHUNK = 4096  # rows of the first allocation; later chunks double, up to MAX_CHUNK rows
    MAX_CHUNK = 1 << 18

    def __init__(self, width: int, expected: int | None = None):
        first = self.CHUNK if expected is None else max(1, min(int(expected), self.CHUNK))
        self._a = np.full((first, width), np.nan)
        self.n = 0

    @property
    def capacity(self) -> int:
        return len(self._a)

    def _make_room(self, m: int) -> None:
        while self.n + m > len(self._a):
            grow = min(max(len(self._a), self.CHUNK), self.MAX_CHUNK)
            self._a = np.concatenate([self._a, np.full((grow, self._a.shape[1]), np.nan)])

    def next_row(self) -> np.ndarray:
        """The next row (a view to fill in); the array grows when it is full."""
        self._make_room(1)
        row = self._a[self.n]
        self.n += 1
        return row

    def extend(self, block: np.ndarray) -> None:
        """Append the rows of block (m, width)."""
        m = len(block)
        self._make_room(m)
        self._a[self.n : self.n + m] = block
        self.n += m

    @property
    def array(self) -> np.ndarray:
        """The rows added so far (a view)."""
        return self._a[: self.n]

    def clear(self) -> None:
        """Forget the rows (their allocation is kept for the next ones, refilled with NaN)."""
        self._a[: self.n] = np.nan
        self.n = 0


# --- how a run ended -------------------------------------------------------------------

#: metrics["status"] of a run: it reached its end, it was stopped (Ctrl-C, SIGTERM), or
#: the simulation failed (non-finite state, a step refused)
COMPLETED, INTERRUPTED, DIVERGED = "completed", "interrupted", "diverged"


class Terminated(KeyboardInterrupt):
    """SIGTERM, delivered as an interruption (handled where Ctrl-C is)."""


def terminate_as_interrupt():
    """From now on SIGTERM interrupts the main thread as Ctrl-C does (main thread only);
    returns the previous handler (for signal.signal to restore)."""
    import signal

    def handler(signum, frame):
        raise Terminated(f"signal {signal.Signals(signum).name}")

    return signal.signal(signal.SIGTERM, handler)


def interruption_name(exc: BaseException) -> str:
    return "SIGTERM" if isinstance(exc, Terminated) else "SIGINT (Ctrl-C)"


class RunEnd:
    """How the stepping loop in its ``with`` block ended: ``status`` and ``reason``.

    While the block runs (in the main thread), SIGINT and SIGTERM only set :attr:`signal`
    (a handler that raised could do so inside an FMU's Python code, which the FMU would
    report as fatal): the loop polls :attr:`stop` once a step and breaks, and the run is
    ``interrupted``. A KeyboardInterrupt raised anyway (another thread's signal setup, a
    watchdog that gave up a user's call on a stop: control.watchdog) is treated alike, and
    an exception of ``diverge`` (a failed step; by default also a user's controller code
    that raised or did not return in time) makes it ``diverged``; both are swallowed so
    that the caller writes what was simulated. ``reason`` is the exception's first line,
    ``traceback`` the user's traceback when the exception carries one (UserCodeError,
    CosimError). The progress bar, if given, is closed in every case.
    """

    def __init__(self, bar: "Progress | None" = None, diverge: tuple = ()):
        from ..control.watchdog import UserCodeError
        from ..model.integrators import IntegrationError

        self.bar = bar
        self.diverge = diverge or (IntegrationError, ArithmeticError, np.linalg.LinAlgError, ValueError, UserCodeError)
        self.status, self.reason, self.traceback = COMPLETED, "", ""
        self.signal: int | None = None
        self._previous: dict = {}

    @property
    def stop(self) -> bool:
        """A stop was requested (SIGINT, SIGTERM)."""
        return self.signal is not None

    def _handler(self, signum, frame) -> None:
        self.signal = signum

    def __enter__(self) -> "RunEnd":
        import signal

        try:
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handler)
        except ValueError:  # not the main thread: signals stay as they are
            pass
        return self

    def __exit__(self, typ, exc, tb) -> bool:
        import signal

        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        if self.bar is not None:
            self.bar.close()
        if typ is None:
            if self.signal is not None:
                self.status, self.reason = INTERRUPTED, signal_name(self.signal)
            return False
        if issubclass(typ, KeyboardInterrupt):
            self.status = INTERRUPTED
            self.reason = signal_name(self.signal) if self.signal is not None else interruption_name(exc)
            return True
        if issubclass(typ, self.diverge):
            self.status, self.reason = DIVERGED, (str(exc).splitlines() or [typ.__name__])[0]
            self.traceback = getattr(exc, "traceback", "") or ""
            return True
        return False


def signal_name(signum: int) -> str:
    """A stop signal as a run's reason: SIGTERM, or SIGINT (Ctrl-C)."""
    import signal

    return "SIGTERM" if signum == signal.SIGTERM else "SIGINT (Ctrl-C)"


def run_status(status: str, time_reached: float, reason: str = "", traceback: str = "") -> dict:
    """The metrics' record of how a run ended (``traceback``: the user's code's, if it failed)."""
    return {
        "status": status,
        "time_reached_s": float(time_reached),
        **({"reason": reason} if reason else {}),
        **({"traceback": traceback} if traceback else {}),
    }


def package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("acms-fmu")
    except PackageNotFoundError:  # a source tree that is not installed
        from .. import __version__

        return __version__


# --- first run: numba compiles the kernels ------------------------------------------------


def kernels_cached() -> bool:
    """Whether numba's on-disk cache holds compiled kernels (the first run compiles them):
    ``__pycache__`` beside the sources, or under ``NUMBA_CACHE_DIR`` when that is set."""
    import os

    from ..model import kernels

    custom = os.environ.get("NUMBA_CACHE_DIR")
    if custom:
        return any(Path(custom).rglob("step.*.nbc"))  # compiled code (an index .nbi may be a flush's)
    cache = Path(kernels.__file__).parent / "__pycache__"
    return any(cache.glob("step.*.nbc"))


#: s between the dots that show a cold start's compilation is going on
COMPILING_TICK_S = 10.0
#: s a cold start compiles, what the notice announces: the CPU time (user + sys, /usr/bin/time -v,
#: NUMBA_CACHE_DIR an empty folder) of ``acms demo --duration 0.5`` (24 s: the plant) and
#: ``acms simulate helix --duration 1`` (63 s: the compiled closed loop) on the 2-core machine,
#: rounded up; a busy machine takes longer in wall time (138 s for the second at load 5)
COMPILE_ESTIMATE_S = {
    "plant": 30.0,
    "python loop": 40.0,
    "compiled loop": 70.0,
    # the plant's and the controller's FMU, first instantiations (docs/fmus.md: 14 + 17 s)
    "fmus": 30.0,
}


def compiling_notice(
    warm_up,
    stream=None,
    tick: float = COMPILING_TICK_S,
    enabled: bool = True,
    about_s: float = COMPILE_ESTIMATE_S["compiled loop"],
    cold: bool | None = None,
):
    """Run warm_up() and return what it returns; on a cold cache say first that the model's
    kernels are being compiled and about how long that takes (``about_s``,
    :data:`~acms_fmu.sim.output.COMPILE_ESTIMATE_S`), put a dot every ``tick`` seconds while they are, and say how
    long it took (once: later runs load the cache). ``warm_up`` should build the model too:
    building it compiles kernels, and the notice must come before. ``enabled`` False (a
    quiet run) says nothing. ``cold``: whether warm_up compiles (default: not
    :func:`~acms_fmu.sim.output.kernels_cached`; FMUs: their own caches)."""
    import threading

    stream = sys.stderr if stream is None else stream
    if not enabled or not (not kernels_cached() if cold is None else cold):
        return warm_up()
    stream.write(
        f"acms: compiling the model's kernels for this machine, about {about_s:.0f} s, once (cached for later runs) ..."
    )
    stream.flush()
    t0 = time.perf_counter()
    done = threading.Event()

    def dots():
        while not done.wait(tick):
            stream.write(".")
            stream.flush()

    ticker = threading.Thread(target=dots, daemon=True)
    ticker.start()
    try:
        return warm_up()
    finally:
        done.set()
        ticker.join()
        stream.write(f" {time.perf_counter() - t0:.0f} s\n")
        stream.flush()
