"""Closed-loop run records: the time-series columns, the metrics and the plots that
mirror the paper's Figures 4-12. Shared by the in-process runner and the FMU master."""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..model.kernels.attitude import wrap_angle as wrap  # angles to (-pi, pi], as the controller wraps them
from ..model.kinematics import STRAIGHT
from ..names import ATTITUDE_NAMES, COORDINATE_NAMES, higher_mode_names
from .figures import CONTACT_FIGURE, FIGURE_NAMES, EnvelopeTable, figure_names, save_table
from .output import Rows, write_csv, write_json, write_text

STATE = COORDINATE_NAMES  # x y z roll pitch yaw ux uy

#: every file a run writes into its output folder (replay.html: the viewer's, ACMS.ssp: a
#: cosim run with another controller FMU); an earlier run's are removed before a run writes
RUN_OUTPUTS = (
    "timeseries.csv",
    "metrics.json",
    "scenario.toml",
    *(f"{n}.png" for n in FIGURE_NAMES),
    f"{CONTACT_FIGURE}.png",
    "replay.html",
    "ACMS.ssp",
)


def clear_outputs(out_dir: Path) -> None:
    """Remove the files of :data:`RUN_OUTPUTS` an earlier run left in out_dir (and nothing
    else: the folder may be the user's, ``--out .``), so that a run that writes fewer files
    (it failed before recording a row) leaves no other run's files beside its own."""
    for name in RUN_OUTPUTS:
        (Path(out_dir) / name).unlink(missing_ok=True)


def higher_modes(modes: int) -> list[str]:
    """Columns of a modal plant's higher modes: ux1, uy1, ... then their rates ux1_dot, ...
    (mode 0 is ux, uy; none for the one-section arm)."""
    names = list(higher_mode_names(modes))
    return names + [f"{n}_dot" for n in names]


def columns(n_rotors: int, modes: int = 1) -> list[str]:
    """Header of ``timeseries.csv`` (SI units: m, rad, N, N m); a modal plant's higher modes
    (:func:`higher_modes`) at the end."""
    return (
        ["t"]
        + list(STATE)
        + [f"{n}_dot" for n in STATE]
        + ["q1", "q2"]
        + [f"{n}_ref" for n in STATE]
        + ["q1_ref", "q2_ref"]
        + [f"e_{n}" for n in STATE]
        + ["tip_x", "tip_y", "tip_z"]
        + [f"thrust_{i}" for i in range(1, n_rotors + 1)]
        + [f"tension_{i}" for i in range(1, 4)]
        + [f"delta_{n}" for n in STATE]
        + ["thrust_saturated", "tension_clipped"]
        + higher_modes(modes)
    )


#: the tip's contact columns (world force, N; penetration, m; slip speed, m/s: ``kernels.contact``),
#: derived from the recorded state when the plant has contact surfaces
CONTACT_COLUMNS = ("contact_fx", "contact_fy", "contact_fz", "contact_penetration", "contact_slip")
#: the wind held over each step (world ENU, m/s: ``model.wind.WindField``), recorded when a run has wind
WIND_COLUMNS = ("wind_x", "wind_y", "wind_z")


def arm_angles(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(q1, q2) of bending vectors u (..., 2); q2 = 0 on a straight arm."""
    q1 = np.hypot(u[..., 0], u[..., 1])
    q2 = np.where(q1 < STRAIGHT, 0.0, np.arctan2(u[..., 1], u[..., 0]))
    return q1, q2


def raw_columns(n_rotors: int, modes: int = 1) -> list[str]:
    """What a runner records per step (the rest of :func:`columns` is derived at the end); a
    modal plant's higher modes at the end, from ``len(raw_columns(n_rotors))`` on."""
    return (
        ["t"]
        + list(STATE)
        + [f"{n}_dot" for n in STATE]
        + ["tip_x", "tip_y", "tip_z"]
        + [f"{n}_ref" for n in STATE]
        + [f"thrust_{i}" for i in range(1, n_rotors + 1)]
        + [f"tension_{i}" for i in range(1, 4)]
        + [f"delta_{n}" for n in STATE]
        + ["thrust_saturated", "tension_clipped"]
        + higher_modes(modes)
    )


class RawLayout(NamedTuple):
    """Where each recorded quantity starts in a row of :func:`raw_columns` (its first column)."""

    t: int
    xi: int
    xi_dot: int
    tip: int
    xi_d: int
    thrust: int
    tension: int
    delta: int
    thrust_saturated: int
    tension_clipped: int


def raw_layout(n_rotors: int) -> RawLayout:
    """The offsets of :func:`raw_columns` by quantity (read off the names: one layout)."""
    names = raw_columns(n_rotors)
    first = (
        "t",
        "x",
        "x_dot",
        "tip_x",
        "x_ref",
        "thrust_1",
        "tension_1",
        "delta_x",
        "thrust_saturated",
        "tension_clipped",
    )
    return RawLayout(*(names.index(n) for n in first))


#: the columns of a long run's 3-D path, every k-th row (``EnvelopeTable.samples``)
PATH_COLUMNS = ("t", "x", "y", "z", "x_ref", "y_ref", "z_ref", "tip_x", "tip_y", "tip_z")


class Recorder:
    """Rows of one closed-loop run, one per communication step, in bounded memory.

    A step stores only what the runner measured (:func:`raw_columns`, in that order) into an
    array that grows by chunks (:class:`~acms_fmu.sim.output.Rows`; ``steps`` only sizes the
    first chunk, so a long or interrupted run holds only the rows it reached). At most
    ``memory_rows`` rows (default :attr:`MEMORY_ROWS`) are held in memory: when they are
    full they are appended, as raw float64, to an anonymous spool file (in ``spool_dir``,
    default the system's temporary folder; removed when the recorder goes), so a run of
    any duration records in the same memory. The arm angles and the tracking errors are
    computed off the stepping loop, chunk by chunk (:meth:`tables`); :meth:`write`,
    :func:`compute_metrics` and the figures (:meth:`figure_table`) read the rows that way.
    ``modes`` > 1: a modal plant's run, its higher modes recorded too (:func:`higher_modes`).
    """

    #: rows held in memory (8 rotors, one mode: 49 columns, 3.2 MB); the rest is spooled
    MEMORY_ROWS = 1 << 13
    #: bins of a long run's figures (:meth:`figure_table`): about two a pixel of a 1320 px
    #: wide figure
    FIGURE_BINS = 2_000
    #: rows at most drawn as they are; a longer run's figures are envelopes, its 3-D path
    #: every k-th row, drawn as dots
    FIGURE_SAMPLES = 20_000

    def __init__(
        self,
        n_rotors: int,
        steps: int | None = None,
        modes: int = 1,
        memory_rows: int | None = None,
        spool_dir: Path | None = None,
        contact=None,
        wind=None,
    ):
        #: the model's ``contact(xi, xi_dot)`` when the plant has surfaces: CONTACT_COLUMNS derived from the state
        self.contact = contact
        #: the run's ``WindField`` when it has wind: WIND_COLUMNS, the wind of each row's step (made again
        #: from its seed, not stored: a row's step is its time over the field's dt)
        self.wind = wind if wind is not None and not wind.settings.still else None
        self.names = (
            columns(n_rotors, modes)
            + (list(CONTACT_COLUMNS) if contact is not None else [])
            + (list(WIND_COLUMNS) if self.wind is not None else [])
        )
        self._coordinates = list(STATE) + list(higher_mode_names(modes))
        self.raw_names = raw_columns(n_rotors, modes)
        self.memory_rows = int(memory_rows or self.MEMORY_ROWS)
        self._rows = Rows(len(self.raw_names), None if steps is None else min(steps + 1, self.memory_rows))
        self._spool = None  # the rows before those in self._rows, raw float64 (a temporary file)
        self._spooled = 0
        self._spool_dir = spool_dir
        self._raw_index = {name: i for i, name in enumerate(self.raw_names)}
        self.layout = raw_layout(n_rotors)
        self.higher_modes = len(raw_columns(n_rotors))  # where they start in a raw row

    def _spill(self) -> None:
        """The rows in memory to the end of the spool file."""
        import tempfile

        if self._spool is None:
            self._spool = tempfile.TemporaryFile(prefix="acms_rows_", dir=self._spool_dir)
        self._spool.seek(0, 2)
        self._rows.array.tofile(self._spool)
        self._spooled += self._rows.n
        self._rows.clear()

    def _next_row(self) -> np.ndarray:
        if self._rows.n >= self.memory_rows:
            self._spill()
        return self._rows.next_row()

    def add(self, t, xi, xi_dot, xi_d, tip, thrusts, tensions, delta, saturated, clipped):
        """One step; xi, xi_dot: the plant's (8, or 6 + 2 modes for a modal plant)."""
        row = self._next_row()
        o = self.layout
        row[o.t] = t
        row[o.xi : o.xi + 8], row[o.xi_dot : o.xi_dot + 8], row[o.tip : o.tip + 3], row[o.xi_d : o.xi_d + 8] = (
            xi[:8],
            xi_dot[:8],
            tip,
            xi_d,
        )
        extra = len(xi) - 8
        row[self.higher_modes : self.higher_modes + extra] = xi[8:]
        row[self.higher_modes + extra : self.higher_modes + 2 * extra] = xi_dot[8:]
        row[o.thrust : o.tension], row[o.tension : o.delta], row[o.delta : o.thrust_saturated] = (
            thrusts,
            tensions,
            delta,
        )
        row[o.thrust_saturated], row[o.tension_clipped] = float(saturated), float(clipped)

    def add_rows(self, block: np.ndarray) -> None:
        """Rows already laid out as :func:`raw_columns` (the compiled loop's chunks)."""
        while len(block):
            if self._rows.n >= self.memory_rows:
                self._spill()
            room = self.memory_rows - self._rows.n
            self._rows.extend(block[:room])
            block = block[room:]

    def column_index(self, names: list[str]) -> slice | np.ndarray:
        """Positions of raw columns (:func:`raw_columns`) by name, for :meth:`add_columns`: a
        slice when they are consecutive (the usual case, and the faster assignment)."""
        unknown = [n for n in names if n not in self._raw_index]
        if unknown:
            raise KeyError(f"not recorded columns: {unknown}")
        index = [self._raw_index[n] for n in names]
        if index == list(range(index[0], index[0] + len(index))):
            return slice(index[0], index[0] + len(index))
        return np.array(index, dtype=np.intp)

    def add_columns(self, t, blocks) -> None:
        """One step from (column positions, values) pairs (the FMU master's transfer buffers,
        placed by name: :meth:`column_index`)."""
        row = self._next_row()
        row[0] = t
        for index, values in blocks:
            row[index] = values

    @property
    def k(self) -> int:
        """Rows recorded."""
        return self._spooled + self._rows.n

    @property
    def spooled(self) -> bool:
        """Whether rows went to the spool file (the run did not fit in memory)."""
        return self._spooled > 0

    @property
    def last(self) -> np.ndarray:
        """The last recorded row (:func:`raw_columns`; the recorder holds at least one)."""
        return self._rows.array[-1]

    def raw_blocks(self):
        """The recorded rows, :func:`raw_columns` in order, in blocks of at most
        ``memory_rows`` rows (the spooled ones read back one block at a time)."""
        width = len(self.raw_names)
        if self._spool is not None:
            self._spool.flush()
            for start in range(0, self._spooled, self.memory_rows):
                m = min(self.memory_rows, self._spooled - start)
                self._spool.seek(start * width * 8)
                yield np.fromfile(self._spool, dtype=np.float64, count=m * width).reshape(m, width)
        if self._rows.n or not self._spooled:
            yield self._rows.array

    @property
    def raw(self) -> np.ndarray:
        """All the recorded rows, :func:`raw_columns` in order (in memory: a long run's
        users read :meth:`raw_blocks` instead)."""
        if not self._spooled:
            return self._rows.array
        return np.concatenate(list(self.raw_blocks()))

    def tables(self):
        """:meth:`table` block by block (:meth:`raw_blocks`)."""
        return (self._table(raw) for raw in self.raw_blocks())

    def table(self) -> dict[str, np.ndarray]:
        """Every column of :func:`columns` over all the rows (in memory)."""
        return self._table(self.raw)

    def _table(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        raw = {n: rows[:, i] for i, n in enumerate(self.raw_names)}
        q1, q2 = arm_angles(np.column_stack([raw["ux"], raw["uy"]]))
        q1r, q2r = arm_angles(np.column_stack([raw["ux_ref"], raw["uy_ref"]]))
        tab = dict(raw, q1=q1, q2=q2, q1_ref=q1r, q2_ref=q2r)
        for n in STATE:  # e = xi - xi_d, Euler angles wrapped to (-pi, pi] as the controller does
            e = raw[n] - raw[f"{n}_ref"]
            tab[f"e_{n}"] = wrap(e) if n in ATTITUDE_NAMES else e
        if self.contact is not None:
            xi = np.column_stack([raw[n] for n in self._coordinates])
            xi_dot = np.column_stack([raw[f"{n}_dot"] for n in self._coordinates])
            state = np.array([self.contact(a, b)[1] for a, b in zip(xi, xi_dot)]).reshape(-1, len(CONTACT_COLUMNS))
            tab.update(zip(CONTACT_COLUMNS, state.T))
        if self.wind is not None and len(rows):
            k0 = int(round(raw["t"][0] / self.wind.dt))
            tab.update(zip(WIND_COLUMNS, self.wind.steps(k0, k0 + len(rows)).T))
        return {n: tab[n] for n in self.names}

    def figure_table(self) -> dict[str, np.ndarray]:
        """The table the figures are drawn from: every row of a run of at most
        :attr:`FIGURE_SAMPLES` rows; for a longer one, the envelope of each column over
        :attr:`FIGURE_BINS` bins of rows (its minimum at the bin's first time, its maximum at
        its last: :class:`~acms_fmu.sim.figures.EnvelopeTable`). Every k-th row of a long run would alias its
        oscillations into noise, and a noisy line of many points costs the rasteriser
        hundreds of MB; an envelope shows every excursion and takes bounded memory."""
        if self.k <= self.FIGURE_SAMPLES:
            return self.table()
        rows_per_bin = -(-self.k // self.FIGURE_BINS)
        stride = -(-self.k // self.FIGURE_SAMPLES)
        n_bins = -(-self.k // rows_per_bin)
        # the 3-D path's columns, and where the tip touched (the contact figure's path)
        path_columns = PATH_COLUMNS + (("contact_penetration",) if self.contact is not None else ())
        # arrays of the bins, filled block by block (NaN: nothing yet; fmin/fmax keep the other)
        low, high = {}, {}
        first, last = np.full(n_bins, np.nan), np.full(n_bins, np.nan)
        samples = []
        start = 0  # index of the block's first row in the run
        for raw in self.raw_blocks():
            tab = self._table(raw)
            bins = (start + np.arange(len(raw))) // rows_per_bin
            edges = np.r_[0, np.flatnonzero(np.diff(bins)) + 1]  # each bin's first row in the block
            at = bins[edges]  # the bins the block touches; the first may go on from the last block
            for n, col in tab.items():
                if n not in low:
                    low[n], high[n] = np.full(n_bins, np.nan), np.full(n_bins, np.nan)
                # fmin/fmax: NaN only where a whole bin is
                low[n][at] = np.fmin(low[n][at], np.fmin.reduceat(col, edges))
                high[n][at] = np.fmax(high[n][at], np.fmax.reduceat(col, edges))
            first[at] = np.where(np.isnan(first[at]), tab["t"][edges], first[at])
            last[at] = tab["t"][np.r_[edges[1:], len(raw)] - 1]
            every = slice((-start) % stride, None, stride)
            samples.append({n: tab[n][every].copy() for n in path_columns})  # copies: views would keep the block
            start += len(raw)
        envelope = EnvelopeTable({n: np.column_stack([low[n], high[n]]).ravel() for n in low})
        envelope["t"] = np.column_stack([first, last]).ravel()
        envelope.samples = {n: np.concatenate([b[n] for b in samples]) for n in path_columns}
        return envelope

    def write(self, path: Path) -> Path:
        """timeseries.csv (:func:`columns`), block by block (the same text as at once)."""
        return write_csv(path, self.names, (np.column_stack([tab[n] for n in self.names]) for tab in self.tables()))


def compute_metrics(tab, transient: float, step: float, t_max: float, wall_time: float, duration: float) -> dict:
    """Tracking and actuation figures over the window t >= transient. tab: a run's table
    (:meth:`Recorder.table`) or its :class:`Recorder`, read block by block
    (:meth:`Recorder.tables`): sums, maxima and ranges add up over the blocks, the same
    figures bit for bit for a run in one block (np.mean is np.sum / n) and to the last bits
    for more (the sums' order)."""
    tables = (lambda: iter([tab])) if isinstance(tab, dict) else tab.tables
    window = _Window(tables, transient)
    if not window.n:  # a run shorter than the transient: the whole run is the window
        transient = float(next(tables())["t"][0])
        window = _Window(tables, -np.inf)
    rms = lambda total: np.sqrt(total / window.n)
    return {
        "window_s": [float(transient), window.t_end],
        "position_rms_m": rms(window.square["position"]).tolist(),
        "position_max_m": window.peak["position"].tolist(),
        "attitude_rms_rad": rms(window.square["attitude"]).tolist(),
        "attitude_max_rad": window.peak["attitude"].tolist(),
        "arm_rms_rad": rms(window.square["arm"]).tolist(),
        "arm_max_rad": window.peak["arm"].tolist(),
        "thrust_range_n": [float(window.thrust[0]), float(window.thrust[1])],
        "thrust_range_window_n": [float(window.thrust_window[0]), float(window.thrust_window[1])],
        "thrust_limit_n": float(t_max),
        "tension_range_n": [float(window.tension[0]), float(window.tension[1])],
        "tension_range_window_n": [float(window.tension_window[0]), float(window.tension_window[1])],
        "tendons_active": [bool(a) for a in window.tension_peak > 1e-6],
        "thrust_saturation_time_s": float(window.saturated * step),
        "tension_clip_time_s": float(window.clipped * step),
        "wall_time_s": float(wall_time),
        "realtime_factor": float(duration / wall_time) if wall_time > 0 else None,
    }


def force_metrics(tab: dict[str, np.ndarray], task, transient: float) -> dict:
    """How a force task was held (``control.force.ForceTask``: normal, setpoint times and
    forces, touch force) over t >= transient where the setpoint F_d > 0: the RMS and largest
    error of the measured normal force n . f_c (N), and the time (s) with no contact
    (n . f_c <= 0) where F_d exceeds the touch force (contact lost; below it, at the end of a
    ramp to 0, a vanishing force is not a loss). ``tab`` needs the contact columns
    (:data:`CONTACT_COLUMNS`)."""
    normal, times, forces, touch = task
    t = tab["t"]
    lam = normal[0] * tab["contact_fx"] + normal[1] * tab["contact_fy"] + normal[2] * tab["contact_fz"]
    f_d = np.interp(t, times, forces)
    window = (t >= transient) & (f_d > 0.0)
    if not np.any(window):
        return {"force_rms_error_n": None, "force_max_error_n": None, "contact_lost_s": None}
    error = lam[window] - f_d[window]
    step = float(t[1] - t[0]) if len(t) > 1 else 0.0
    return {
        "force_rms_error_n": float(np.sqrt(np.mean(error**2))),
        "force_max_error_n": float(np.max(np.abs(error))),
        "contact_lost_s": float(np.count_nonzero((lam <= 0.0) & window & (f_d > touch)) * step),
    }


class _Window:
    """What :func:`compute_metrics` reports, summed up over the blocks of a run's table:
    ``n`` rows in the window t >= transient, per error kind (position, attitude, arm) the
    sum of squares and the largest magnitude there, the thrust and tension ranges (whole
    run and window), the largest tensions in the window, and the saturation and clipping
    step counts (the last row's not counted: it holds for no step)."""

    def __init__(self, tables, transient: float):
        self.n, self.saturated, self.clipped = 0, 0.0, 0.0
        self.square, self.peak = {}, {}
        self.thrust = self.thrust_window = self.tension = self.tension_window = (np.inf, -np.inf)
        self.tension_peak = np.full(3, -np.inf)
        for tab in tables():
            self._add(tab, transient)
        self.saturated -= self.last_flags[0]  # sums of 0/1 flags: exact
        self.clipped -= self.last_flags[1]

    def _add(self, tab: dict[str, np.ndarray], transient: float) -> None:
        t = tab["t"]
        w = t >= transient - 1e-9
        errors = {
            "position": np.column_stack([tab[f"e_{n}"][w] for n in "xyz"]),
            "attitude": np.column_stack([wrap(tab[f"e_{n}"][w]) for n in ATTITUDE_NAMES]),
            "arm": np.column_stack([tab["q1"][w] - tab["q1_ref"][w], wrap(tab["q2"][w] - tab["q2_ref"][w])]),
        }
        thrusts = np.column_stack([tab[n] for n in tab if n.startswith("thrust_") and n[7:].isdigit()])
        tensions = np.column_stack([tab[f"tension_{i}"] for i in range(1, 4)])
        span = lambda old, a: (np.minimum(old[0], a.min()), np.maximum(old[1], a.max()))
        self.thrust, self.tension = span(self.thrust, thrusts), span(self.tension, tensions)
        if np.any(w):
            for kind, e in errors.items():
                self.square[kind] = self.square.get(kind, 0.0) + np.sum(e**2, axis=0)
                self.peak[kind] = np.maximum(self.peak.get(kind, -np.inf), np.max(np.abs(e), axis=0))
            self.thrust_window, self.tension_window = (
                span(self.thrust_window, thrusts[w]),
                span(self.tension_window, tensions[w]),
            )
            self.tension_peak = np.maximum(self.tension_peak, np.max(tensions[w], axis=0))
            self.n += int(np.count_nonzero(w))
        self.saturated += float(np.sum(tab["thrust_saturated"]))
        self.clipped += float(np.sum(tab["tension_clipped"]))
        self.last_flags = (float(tab["thrust_saturated"][-1]), float(tab["tension_clipped"][-1]))
        self.t_end = float(t[-1])


def write_outputs(
    out_dir: Path,
    recorder: Recorder,
    metrics: dict,
    title: str,
    transient: float | None = None,
    scenario=None,
    subtitle: str = "",
) -> list[Path]:
    """See ``_write_outputs``; a scenario's force task (``Scenario.force_task``) adds the
    contact figure's setpoint."""
    task = scenario.force_task() if scenario is not None else None
    return _write_outputs(out_dir, recorder, metrics, title, transient, scenario, subtitle, task)


def _write_outputs(
    out_dir: Path, recorder: Recorder, metrics: dict, title: str, transient: float | None, scenario, subtitle: str, task
) -> list[Path]:
    """timeseries.csv, metrics.json (with the package version), the resolved scenario.toml
    (when a scenario is given) and the figures; a run that recorded no row gets its CSV
    header and metrics only. An earlier run's outputs in out_dir are removed first
    (:func:`clear_outputs`), and each file is written atomically."""
    from .output import package_version

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    clear_outputs(out_dir)
    metrics.setdefault("acms_version", package_version())
    paths = [recorder.write(out_dir / "timeseries.csv"), write_json(out_dir / "metrics.json", metrics)]
    if scenario is not None:
        paths.append(
            write_text(
                out_dir / "scenario.toml",
                f"# {scenario.name} as run (acms {metrics['acms_version']}): "
                f"every setting, after --set\n" + scenario.to_toml(),
            )
        )
    if recorder.k:
        if metrics.get("status", "completed") != "completed":
            note = f"{metrics['status']} at t = {metrics['time_reached_s']:g} s"
            subtitle = f"{subtitle}; {note}" if subtitle else note
        window = metrics.get("window_s", [0.0])[0] if transient is None else transient
        limits = {"thrusts": metrics.get("thrust_limit_n")}
        if scenario is not None:
            limits = {"thrusts": scenario.plant.rotors.max_thrust, "tensions": scenario.plant.tendons.max_tension}
        paths += draw_figures_apart(recorder.figure_table(), out_dir, title, window, subtitle, task, limits)
    return paths


def draw_figures_apart(
    tab: dict[str, np.ndarray],
    out_dir: Path,
    title: str,
    transient: float,
    subtitle: str,
    task=None,
    limits: dict | None = None,
) -> list[Path]:
    """:func:`~acms_fmu.sim.figures.plot_all` in a child process (``python -m acms_fmu.sim.figures``), so
    that matplotlib's import and its rasteriser's memory never join the simulation's: the
    process that simulated stays in its own memory, however long the run. The table goes
    to the child as a temporary .npz beside the outputs (with a force task's setpoint for the
    contact figure, and the actuators' ``limits``: ``figures.plot_all``); the child's error,
    if any, is raised here with its last line."""
    import subprocess
    import sys

    out_dir = Path(out_dir)
    table = out_dir / f".figure-table.{os.getpid()}.npz"
    try:
        save_table(tab, table, task)
        # --opt=value: a title or subtitle that starts with "-" is not taken for an option
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "acms_fmu.sim.figures",
                str(table),
                str(out_dir),
                f"--title={title}",
                f"--transient={float(transient)!r}",
                f"--subtitle={subtitle}",
                *(
                    a
                    for name, v in (limits or {}).items()
                    if v is not None
                    for a in ("--limit", f"{name}={float(v)!r}")
                ),
            ],
            capture_output=True,
            text=True,
        )
    finally:
        table.unlink(missing_ok=True)
    if done.returncode != 0:
        lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
        raise RuntimeError(f"drawing the figures failed: {lines[-1] if lines else f'exit {done.returncode}'}")
    return [out_dir / f"{name}.png" for name in figure_names(tab)]
