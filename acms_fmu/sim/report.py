"""Closed-loop run records: the time-series columns, the metrics and the plots that
mirror the paper's Figures 4-12. Shared by the in-process runner and the FMU master."""
from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..model.kernels.attitude import wrap_angle as wrap  # angles to (-pi, pi], as the controller wraps them
from ..model.kinematics import STRAIGHT
from ..names import ATTITUDE_NAMES, COORDINATE_NAMES, higher_mode_names
from .output import Rows, new_figure, save, write_csv, write_json, write_text

STATE = COORDINATE_NAMES  # x y z roll pitch yaw ux uy

#: the figures of a run (:func:`figures`), each written as NAME.png
FIGURE_NAMES = ("path3d", "states", "errors", "thrusts", "tensions")
#: every file a run writes into its output folder (replay.html: the viewer's, ACMS.ssp: a
#: cosim run with another controller FMU); an earlier run's are removed before a run writes
RUN_OUTPUTS = ("timeseries.csv", "metrics.json", "scenario.toml", *(f"{n}.png" for n in FIGURE_NAMES),
               "replay.html", "ACMS.ssp")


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
    return (["t"] + list(STATE) + [f"{n}_dot" for n in STATE] + ["q1", "q2"]
            + [f"{n}_ref" for n in STATE] + ["q1_ref", "q2_ref"] + [f"e_{n}" for n in STATE]
            + ["tip_x", "tip_y", "tip_z"] + [f"thrust_{i}" for i in range(1, n_rotors + 1)]
            + [f"tension_{i}" for i in range(1, 4)] + [f"delta_{n}" for n in STATE]
            + ["thrust_saturated", "tension_clipped"] + higher_modes(modes))


#: the tip's contact columns (world force, N; penetration, m; slip speed, m/s: ``kernels.contact``),
#: derived from the recorded state when the plant has contact surfaces
CONTACT_COLUMNS = ("contact_fx", "contact_fy", "contact_fz", "contact_penetration", "contact_slip")


def arm_angles(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(q1, q2) of bending vectors u (..., 2); q2 = 0 on a straight arm."""
    q1 = np.hypot(u[..., 0], u[..., 1])
    q2 = np.where(q1 < STRAIGHT, 0.0, np.arctan2(u[..., 1], u[..., 0]))
    return q1, q2


def raw_columns(n_rotors: int, modes: int = 1) -> list[str]:
    """What a runner records per step (the rest of :func:`columns` is derived at the end); a
    modal plant's higher modes at the end, from ``len(raw_columns(n_rotors))`` on."""
    return (["t"] + list(STATE) + [f"{n}_dot" for n in STATE] + ["tip_x", "tip_y", "tip_z"]
            + [f"{n}_ref" for n in STATE] + [f"thrust_{i}" for i in range(1, n_rotors + 1)]
            + [f"tension_{i}" for i in range(1, 4)] + [f"delta_{n}" for n in STATE]
            + ["thrust_saturated", "tension_clipped"] + higher_modes(modes))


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
    first = ("t", "x", "x_dot", "tip_x", "x_ref", "thrust_1", "tension_1", "delta_x", "thrust_saturated",
             "tension_clipped")
    return RawLayout(*(names.index(n) for n in first))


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

    def __init__(self, n_rotors: int, steps: int | None = None, modes: int = 1, memory_rows: int | None = None,
                 spool_dir: Path | None = None, contact=None):
        #: the model's ``contact(xi, xi_dot)`` when the plant has surfaces: CONTACT_COLUMNS derived from the state
        self.contact = contact
        self.names = columns(n_rotors, modes) + (list(CONTACT_COLUMNS) if contact is not None else [])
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
        row[o.xi:o.xi + 8], row[o.xi_dot:o.xi_dot + 8], row[o.tip:o.tip + 3], row[o.xi_d:o.xi_d + 8] = \
            xi[:8], xi_dot[:8], tip, xi_d
        extra = len(xi) - 8
        row[self.higher_modes:self.higher_modes + extra] = xi[8:]
        row[self.higher_modes + extra:self.higher_modes + 2 * extra] = xi_dot[8:]
        row[o.thrust:o.tension], row[o.tension:o.delta], row[o.delta:o.thrust_saturated] = thrusts, tensions, delta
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
        return {n: tab[n] for n in self.names}

    def figure_table(self) -> dict[str, np.ndarray]:
        """The table the figures are drawn from: every row of a run of at most
        :attr:`FIGURE_SAMPLES` rows; for a longer one, the envelope of each column over
        :attr:`FIGURE_BINS` bins of rows (its minimum at the bin's first time, its maximum at
        its last: :class:`EnvelopeTable`). Every k-th row of a long run would alias its
        oscillations into noise, and a noisy line of many points costs the rasteriser
        hundreds of MB; an envelope shows every excursion and takes bounded memory."""
        if self.k <= self.FIGURE_SAMPLES:
            return self.table()
        rows_per_bin = -(-self.k // self.FIGURE_BINS)
        stride = -(-self.k // self.FIGURE_SAMPLES)
        low, high, first, last, samples = {}, {}, [], [], []
        start = 0  # index of the block's first row in the run
        for raw in self.raw_blocks():
            tab = self._table(raw)
            index = start + np.arange(len(raw))
            cuts = np.flatnonzero(np.diff(index // rows_per_bin)) + 1
            edges = np.r_[0, cuts]
            joins = bool(first) and index[0] % rows_per_bin != 0  # the block goes on with the last bin
            for n, col in tab.items():
                lo, hi = np.fmin.reduceat(col, edges), np.fmax.reduceat(col, edges)  # fmin/fmax: NaN only if all are
                if joins:
                    low[n][-1], high[n][-1] = np.fmin(low[n][-1], lo[0]), np.fmax(high[n][-1], hi[0])
                    lo, hi = lo[1:], hi[1:]
                low.setdefault(n, []).extend(lo)
                high.setdefault(n, []).extend(hi)
            ends = np.r_[cuts, len(raw)] - 1
            if joins:
                last[-1] = tab["t"][ends[0]]
                edges, ends = edges[1:], ends[1:]
            first.extend(tab["t"][edges])
            last.extend(tab["t"][ends])
            samples.append(raw[(-start) % stride::stride].copy())  # a copy: a view would keep the block
            start += len(raw)
        envelope = EnvelopeTable({n: np.column_stack([low[n], high[n]]).ravel() for n in low})
        envelope["t"] = np.column_stack([first, last]).ravel()
        envelope.samples = self._table(np.concatenate(samples))
        return envelope

    def write(self, path: Path) -> Path:
        """timeseries.csv (:func:`columns`), block by block (the same text as at once)."""
        return write_csv(path, self.names, (np.column_stack([tab[n] for n in self.names]) for tab in self.tables()))


class EnvelopeTable(dict):
    """A long run's figure table (:meth:`Recorder.figure_table`): each column holds, bin by
    bin, its minimum then its maximum ("t" the bin's first then last time), and
    ``samples``, every k-th row of the run (the 3-D path)."""

    samples: dict[str, np.ndarray]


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
        errors = {"position": np.column_stack([tab[f"e_{n}"][w] for n in "xyz"]),
                  "attitude": np.column_stack([wrap(tab[f"e_{n}"][w]) for n in ATTITUDE_NAMES]),
                  "arm": np.column_stack([tab["q1"][w] - tab["q1_ref"][w], wrap(tab["q2"][w] - tab["q2_ref"][w])])}
        thrusts = np.column_stack([tab[n] for n in tab if n.startswith("thrust_") and n[7:].isdigit()])
        tensions = np.column_stack([tab[f"tension_{i}"] for i in range(1, 4)])
        span = lambda old, a: (np.minimum(old[0], a.min()), np.maximum(old[1], a.max()))
        self.thrust, self.tension = span(self.thrust, thrusts), span(self.tension, tensions)
        if np.any(w):
            for kind, e in errors.items():
                self.square[kind] = self.square.get(kind, 0.0) + np.sum(e**2, axis=0)
                self.peak[kind] = np.maximum(self.peak.get(kind, -np.inf), np.max(np.abs(e), axis=0))
            self.thrust_window, self.tension_window = span(self.thrust_window, thrusts[w]), span(self.tension_window,
                                                                                                 tensions[w])
            self.tension_peak = np.maximum(self.tension_peak, np.max(tensions[w], axis=0))
            self.n += int(np.count_nonzero(w))
        self.saturated += float(np.sum(tab["thrust_saturated"]))
        self.clipped += float(np.sum(tab["tension_clipped"]))
        self.last_flags = (float(tab["thrust_saturated"][-1]), float(tab["tension_clipped"][-1]))
        self.t_end = float(t[-1])


def write_outputs(out_dir: Path, recorder: Recorder, metrics: dict, title: str, transient: float | None = None,
                  scenario=None, subtitle: str = "") -> list[Path]:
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
        paths.append(write_text(out_dir / "scenario.toml", f"# {scenario.name} as run (acms {metrics['acms_version']}): "
                                f"every setting, after --set\n" + scenario.to_toml()))
    if recorder.k:
        if metrics.get("status", "completed") != "completed":
            note = f"{metrics['status']} at t = {metrics['time_reached_s']:g} s"
            subtitle = f"{subtitle}; {note}" if subtitle else note
        window = metrics.get("window_s", [0.0])[0] if transient is None else transient
        limits = {"thrusts": metrics.get("thrust_limit_n")}
        if scenario is not None:
            limits = {"thrusts": scenario.plant.rotors.max_thrust, "tensions": scenario.plant.tendons.max_tension}
        paths += plot_all(recorder.figure_table(), out_dir, title, transient=window, subtitle=subtitle, limits=limits)
    return paths


def _suptitle(fig, title: str, what: str, subtitle: str) -> None:
    fig.suptitle(f"{title}: {what}" + (f"\n{subtitle}" if subtitle else ""), fontsize=11)


def _mark_transient(ax, transient: float) -> None:
    if transient > 0:
        ax.axvspan(0.0, transient, color="0.85", alpha=0.6, lw=0, zorder=0,
                   label=f"transient (t < {transient:g} s)")


def _drawn(name: str, draw, tab, title: str, transient: float, subtitle: str, limits: dict | None):
    limit = (limits or {}).get(name)
    return draw(tab, title, transient, subtitle, limit=limit) if limit is not None else draw(tab, title, transient, subtitle)


def plot_all(tab: dict[str, np.ndarray], out_dir: Path, title: str, transient: float = 0.0,
             subtitle: str = "", limits: dict | None = None) -> list[Path]:
    """The figures of :func:`figures` as out_dir/NAME.png, drawn and saved one at a time (a
    figure's canvas is freed before the next is drawn: bounded memory for the outputs)."""
    transient, subtitle = _shaded_transient(tab, transient), _envelope_note(tab, subtitle)
    return [save(_drawn(name, draw, tab, title, transient, subtitle, limits), Path(out_dir) / f"{name}.png")
            for name, draw in FIGURES.items()]


def figures(tab: dict[str, np.ndarray], title: str, transient: float = 0.0, subtitle: str = "",
            limits: dict | None = None) -> dict:
    """{name: Figure} of a run: path3d, states, errors, thrusts, tensions (the paper's
    Figs. 4-12), titled ``title: what`` with ``subtitle`` below, the transient shaded;
    ``limits`` {"thrusts": N, "tensions": N} draws the actuators' limits (``rotors.max_thrust``,
    ``tendons.max_tension``) on their figures."""
    transient, subtitle = _shaded_transient(tab, transient), _envelope_note(tab, subtitle)
    return {name: _drawn(name, draw, tab, title, transient, subtitle, limits) for name, draw in FIGURES.items()}


def _envelope_note(tab: dict[str, np.ndarray], subtitle: str) -> str:
    """The subtitle, saying so when the figures show a long run's envelopes."""
    if not isinstance(tab, EnvelopeTable):
        return subtitle
    note = f"curves: min-max envelopes over {len(tab['t']) // 2} bins, path: {len(tab.samples['t'])} samples"
    return f"{subtitle}; {note}" if subtitle else note


def _shaded_transient(tab: dict[str, np.ndarray], transient: float) -> float:
    """A transient longer than the run shades the run, not 1e308 s of axis."""
    t = tab["t"]
    return min(transient, float(t[-1])) if len(t) else transient


def _path3d_figure(tab: dict[str, np.ndarray], title: str, transient: float, subtitle: str):
    """Fig. 4: 3-D path, axes to scale (1 m is as long on every axis)."""
    fig = new_figure(figsize=(7, 6), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    dots = isinstance(tab, EnvelopeTable)  # a long run: every k-th row, as dots (lines between them would be noise)
    if dots:
        tab = tab.samples
    style = {"ls": "none", "marker": ".", "ms": 1.0} if dots else {}
    ax.plot(tab["x_ref"], tab["y_ref"], tab["z_ref"], "r" if dots else "r--", lw=1.2, label="reference", **style)
    ax.plot(tab["x"], tab["y"], tab["z"], "b", lw=1.2, label="UAV", **style)
    ax.plot(tab["tip_x"], tab["tip_y"], tab["tip_z"], "g", lw=0.8, alpha=0.7, label="arm tip", **style)
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
    pts = np.column_stack([np.r_[tab[f"{a}_ref"], tab[a], tab[f"tip_{a}"]] for a in "xyz"])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts):
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        span = np.maximum(hi - lo, 0.05 * max(float(np.max(hi - lo)), 1e-3))
        mid = (lo + hi) / 2
        ax.set(xlim=(mid[0] - span[0] / 2, mid[0] + span[0] / 2), ylim=(mid[1] - span[1] / 2, mid[1] + span[1] / 2),
               zlim=(mid[2] - span[2] / 2, mid[2] + span[2] / 2))
        ax.set_box_aspect(tuple(span))
        for axis, n in zip("xyz", span):  # short axes get fewer ticks (no overlapping labels)
            ax.locator_params(axis=axis, nbins=max(2, int(round(6 * n / span.max()))))
    ax.legend(loc="upper left")
    _suptitle(fig, title, "path (axes to scale)", subtitle)
    return fig


def _states_figure(tab: dict[str, np.ndarray], title: str, transient: float, subtitle: str):
    """Fig. 5 / 9: states vs reference."""
    t = tab["t"]
    fig = new_figure(figsize=(12, 8), layout="constrained")
    axes = fig.subplots(4, 2, sharex=True)
    names = [("x", "m"), ("y", "m"), ("z", "m"), ("roll", "rad"), ("pitch", "rad"), ("yaw", "rad"),
             ("q1", "rad"), ("q2", "rad")]
    for ax, (n, unit) in zip(axes.T.flat, names):
        ref = tab[f"{n}_ref"] if n != "q2" else np.unwrap(tab["q2_ref"])
        val = tab[n] if n != "q2" else np.unwrap(tab["q2"])  # direction of bending, unwrapped
        ax.plot(t, ref, "r", lw=1.5, label="reference")
        ax.plot(t, val, "b", lw=1.0, label="state")
        ax.set_ylabel(f"{n} [{unit}]")
        ax.grid(True, alpha=0.3)
        _mark_transient(ax, transient)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    _suptitle(fig, title, "states (reference red, q2 unwrapped)", subtitle)
    return fig


def _errors_figure(tab: dict[str, np.ndarray], title: str, transient: float, subtitle: str):
    """Fig. 6 / 10: errors; top: linear, scaled to the errors after the transient (the
    transient shaded); bottom: |error| on a log scale over the whole run"""
    t = tab["t"]
    errs = [[(n, tab[f"e_{n}"]) for n in "xyz"],
            [(n, wrap(tab[f"e_{n}"])) for n in ATTITUDE_NAMES],
            [("q1", tab["q1"] - tab["q1_ref"]), ("q2", wrap(tab["q2"] - tab["q2_ref"]))]]
    after = t >= transient - 1e-9
    if not np.any(after):
        after = np.ones_like(t, bool)
    fig = new_figure(figsize=(13, 7.5), layout="constrained")
    axes = fig.subplots(2, 3, sharex=True)
    for col, (series, (lab, unit)) in enumerate(zip(errs, [("position error", "m"), ("attitude error", "rad"),
                                                           ("arm error", "rad")])):
        top, bottom = axes[0, col], axes[1, col]
        peak = 0.0
        for n, e in series:
            top.plot(t, e, lw=1.0, label=n)
            bottom.semilogy(t, np.maximum(np.abs(e), 1e-12), lw=0.9, label=n)
            w = e[after][np.isfinite(e[after])]
            peak = max(peak, float(np.max(np.abs(w))) if len(w) else 0.0)
        if peak > 0:
            top.set_ylim(-1.15 * peak, 1.15 * peak)
        top.set_title(f"{lab} (scaled to t >= {t[after][0]:g} s)", pad=12)  # pad: room for the 1e-5 offset
        top.set_ylabel(unit)
        bottom.set(title=f"|{lab}|, log scale", xlabel="t [s]", ylabel=unit)
        for ax in (top, bottom):
            _mark_transient(ax, transient)
            ax.grid(True, alpha=0.3)
        top.legend(fontsize=8, loc="upper right")
    _suptitle(fig, title, "tracking errors", subtitle)
    return fig


def _mark_limit(ax, limit: float | None, what: str) -> None:
    """The actuators' limit as a dashed line (they saturate there), and zero (they only pull or push one way)."""
    if limit is not None:
        ax.axhline(limit, color="0.25", ls="--", lw=0.9, label=f"{what} {limit:g} N")
        ax.axhline(0.0, color="0.25", ls=":", lw=0.8)


def _thrusts_figure(tab: dict[str, np.ndarray], title: str, transient: float, subtitle: str,
                    limit: float | None = None):
    """Fig. 7 / 11: thrusts, and the rotors' limit (``rotors.max_thrust``) when given."""
    t = tab["t"]
    fig = new_figure(figsize=(10, 5), layout="constrained")
    ax = fig.add_subplot()
    for n in [c for c in tab if c.startswith("thrust_") and c[7:].isdigit()]:
        ax.plot(t, tab[n], lw=0.9, label=f"rotor {n[7:]}")
    _mark_limit(ax, limit, "max_thrust")
    ax.set(xlabel="t [s]", ylabel="N")
    _mark_transient(ax, transient)
    ax.grid(True, alpha=0.3)
    _suptitle(fig, title, "rotor thrusts", subtitle)
    ax.legend(ncol=4, fontsize=8)
    return fig


def _tensions_figure(tab: dict[str, np.ndarray], title: str, transient: float, subtitle: str,
                     limit: float | None = None):
    """Fig. 8 / 12: tensions, and the tendons' limit (``tendons.max_tension``) when given."""
    t = tab["t"]
    fig = new_figure(figsize=(10, 4), layout="constrained")
    ax = fig.add_subplot()
    for i in range(1, 4):
        ax.plot(t, tab[f"tension_{i}"], label=f"tendon {i}")
    _mark_limit(ax, limit, "max_tension")
    ax.set(xlabel="t [s]", ylabel="N")
    _mark_transient(ax, transient)
    ax.grid(True, alpha=0.3)
    _suptitle(fig, title, "tendon tensions", subtitle)
    ax.legend(fontsize=8)
    return fig


#: the figures of a run by name, in the order they are written
FIGURES = {"path3d": _path3d_figure, "states": _states_figure, "errors": _errors_figure, "thrusts": _thrusts_figure,
           "tensions": _tensions_figure}
