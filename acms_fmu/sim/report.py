"""Closed-loop run records: the time-series columns, the metrics and the plots that
mirror the paper's Figures 4-12. Shared by the in-process runner and the FMU master."""
from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..model.dynamics import COORDINATE_NAMES
from ..model.kernels.attitude import wrap_angle as wrap  # angles to (-pi, pi], as the controller wraps them
from ..model.kinematics import STRAIGHT
from ..model.params import higher_mode_names
from .output import Rows, new_figure, save, write_csv, write_json

STATE = COORDINATE_NAMES  # x y z roll pitch yaw ux uy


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
    """Rows of one closed-loop run, one per communication step.

    A step stores only what the runner measured (:func:`raw_columns`, in that order) into an
    array that grows by chunks (:class:`~acms_fmu.output.Rows`; ``steps`` only sizes the
    first chunk, so a long or interrupted run holds only the rows it reached); the arm angles and the tracking errors are computed for all rows
    at once by :meth:`table`, off the stepping loop. ``modes`` > 1: a modal plant's run, its
    higher modes recorded too (:func:`higher_modes`).
    """

    def __init__(self, n_rotors: int, steps: int | None = None, modes: int = 1):
        self.names = columns(n_rotors, modes)
        self.raw_names = raw_columns(n_rotors, modes)
        self._rows = Rows(len(self.raw_names), None if steps is None else steps + 1)
        self._raw_index = {name: i for i, name in enumerate(self.raw_names)}
        self.layout = raw_layout(n_rotors)
        self.higher_modes = len(raw_columns(n_rotors))  # where they start in a raw row

    def add(self, t, xi, xi_dot, xi_d, tip, thrusts, tensions, delta, saturated, clipped):
        """One step; xi, xi_dot: the plant's (8, or 6 + 2 modes for a modal plant)."""
        row = self._rows.next_row()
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
        self._rows.extend(block)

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
        row = self._rows.next_row()
        row[0] = t
        for index, values in blocks:
            row[index] = values

    @property
    def k(self) -> int:
        """Rows recorded."""
        return self._rows.n

    @property
    def raw(self) -> np.ndarray:
        """The recorded rows, :func:`raw_columns` in order."""
        return self._rows.array

    def table(self) -> dict[str, np.ndarray]:
        raw = {n: self.raw[:, i] for i, n in enumerate(self.raw_names)}
        q1, q2 = arm_angles(np.column_stack([raw["ux"], raw["uy"]]))
        q1r, q2r = arm_angles(np.column_stack([raw["ux_ref"], raw["uy_ref"]]))
        tab = dict(raw, q1=q1, q2=q2, q1_ref=q1r, q2_ref=q2r)
        for n in STATE:  # e = xi - xi_d, Euler angles wrapped to (-pi, pi] as the controller does
            e = raw[n] - raw[f"{n}_ref"]
            tab[f"e_{n}"] = wrap(e) if n in ("roll", "pitch", "yaw") else e
        return {n: tab[n] for n in self.names}

    def write(self, path: Path) -> Path:
        tab = self.table()
        return write_csv(path, self.names, np.column_stack([tab[n] for n in self.names]))


def compute_metrics(tab: dict[str, np.ndarray], transient: float, step: float, t_max: float,
                    wall_time: float, duration: float) -> dict:
    """Tracking and actuation figures over the window t >= transient."""
    t = tab["t"]
    w = t >= transient - 1e-9
    if not np.any(w):  # a run shorter than the transient: the whole run is the window
        w[:] = True
        transient = float(t[0])
    pos_err = np.column_stack([tab[f"e_{n}"][w] for n in "xyz"])
    att_err = np.column_stack([wrap(tab[f"e_{n}"][w]) for n in ("roll", "pitch", "yaw")])
    arm_err = np.column_stack([tab["q1"][w] - tab["q1_ref"][w], wrap(tab["q2"][w] - tab["q2_ref"][w])])
    thrusts = np.column_stack([tab[n] for n in tab if n.startswith("thrust_") and n[7:].isdigit()])
    tensions = np.column_stack([tab[f"tension_{i}"] for i in range(1, 4)])
    rms = lambda a: np.sqrt(np.mean(a**2, axis=0))
    active = np.max(tensions[w], axis=0) > 1e-6 if np.any(w) else np.zeros(3, bool)
    return {
        "window_s": [float(transient), float(t[-1])],
        "position_rms_m": rms(pos_err).tolist(),
        "position_max_m": np.max(np.abs(pos_err), axis=0).tolist(),
        "attitude_rms_rad": rms(att_err).tolist(),
        "attitude_max_rad": np.max(np.abs(att_err), axis=0).tolist(),
        "arm_rms_rad": rms(arm_err).tolist(),
        "arm_max_rad": np.max(np.abs(arm_err), axis=0).tolist(),
        "thrust_range_n": [float(thrusts.min()), float(thrusts.max())],
        "thrust_range_window_n": [float(thrusts[w].min()), float(thrusts[w].max())],
        "thrust_limit_n": float(t_max),
        "tension_range_n": [float(tensions.min()), float(tensions.max())],
        "tension_range_window_n": [float(tensions[w].min()), float(tensions[w].max())],
        "tendons_active": [bool(a) for a in active],
        "thrust_saturation_time_s": float(np.sum(tab["thrust_saturated"][:-1]) * step),
        "tension_clip_time_s": float(np.sum(tab["tension_clipped"][:-1]) * step),
        "wall_time_s": float(wall_time),
        "realtime_factor": float(duration / wall_time) if wall_time > 0 else None,
    }


def write_outputs(out_dir: Path, recorder: Recorder, metrics: dict, title: str, transient: float | None = None,
                  scenario=None, subtitle: str = "") -> list[Path]:
    """timeseries.csv, metrics.json (with the package version), the resolved scenario.toml
    (when a scenario is given) and the figures; a run that recorded no row gets its CSV
    header and metrics only."""
    from .output import package_version

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics.setdefault("acms_version", package_version())
    paths = [recorder.write(out_dir / "timeseries.csv"), write_json(out_dir / "metrics.json", metrics)]
    if scenario is not None:
        path = out_dir / "scenario.toml"
        path.write_text(f"# {scenario.name} as run (acms {metrics['acms_version']}): every setting, after --set\n"
                        + scenario.to_toml())
        paths.append(path)
    if recorder.k:
        if metrics.get("status", "completed") != "completed":
            note = f"{metrics['status']} at t = {metrics['time_reached_s']:g} s"
            subtitle = f"{subtitle}; {note}" if subtitle else note
        window = metrics.get("window_s", [0.0])[0] if transient is None else transient
        paths += plot_all(recorder.table(), out_dir, title, transient=window, subtitle=subtitle)
    return paths


def _suptitle(fig, title: str, what: str, subtitle: str) -> None:
    fig.suptitle(f"{title}: {what}" + (f"\n{subtitle}" if subtitle else ""), fontsize=11)


def _mark_transient(ax, transient: float) -> None:
    if transient > 0:
        ax.axvspan(0.0, transient, color="0.85", alpha=0.6, lw=0, zorder=0,
                   label=f"transient (t < {transient:g} s)")


def plot_all(tab: dict[str, np.ndarray], out_dir: Path, title: str, transient: float = 0.0,
             subtitle: str = "") -> list[Path]:
    """The figures of :func:`figures` as out_dir/NAME.png."""
    return [save(fig, Path(out_dir) / f"{name}.png") for name, fig in figures(tab, title, transient, subtitle).items()]


def figures(tab: dict[str, np.ndarray], title: str, transient: float = 0.0, subtitle: str = "") -> dict:
    """{name: Figure} of a run: path3d, states, errors, thrusts, tensions (the paper's
    Figs. 4-12), titled ``title: what`` with ``subtitle`` below, the transient shaded."""
    t = tab["t"]
    out = {}
    # Fig. 4: 3-D path, axes to scale (1 m is as long on every axis)
    fig = new_figure(figsize=(7, 6), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    ax.plot(tab["x_ref"], tab["y_ref"], tab["z_ref"], "r--", lw=1.2, label="reference")
    ax.plot(tab["x"], tab["y"], tab["z"], "b", lw=1.2, label="UAV")
    ax.plot(tab["tip_x"], tab["tip_y"], tab["tip_z"], "g", lw=0.8, alpha=0.7, label="arm tip")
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
    out["path3d"] = fig
    # Fig. 5 / 9: states vs reference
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
    out["states"] = fig
    # Fig. 6 / 10: errors; top: linear, scaled to the errors after the transient (the
    # transient shaded); bottom: |error| on a log scale over the whole run
    errs = [[(n, tab[f"e_{n}"]) for n in "xyz"],
            [(n, wrap(tab[f"e_{n}"])) for n in ("roll", "pitch", "yaw")],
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
    out["errors"] = fig
    # Fig. 7 / 11: thrusts
    fig = new_figure(figsize=(10, 5), layout="constrained")
    ax = fig.add_subplot()
    for n in [c for c in tab if c.startswith("thrust_") and c[7:].isdigit()]:
        ax.plot(t, tab[n], lw=0.9, label=f"rotor {n[7:]}")
    ax.set(xlabel="t [s]", ylabel="N")
    _mark_transient(ax, transient)
    ax.grid(True, alpha=0.3)
    _suptitle(fig, title, "rotor thrusts", subtitle)
    ax.legend(ncol=4, fontsize=8)
    out["thrusts"] = fig
    # Fig. 8 / 12: tensions
    fig = new_figure(figsize=(10, 4), layout="constrained")
    ax = fig.add_subplot()
    for i in range(1, 4):
        ax.plot(t, tab[f"tension_{i}"], label=f"tendon {i}")
    ax.set(xlabel="t [s]", ylabel="N")
    _mark_transient(ax, transient)
    ax.grid(True, alpha=0.3)
    _suptitle(fig, title, "tendon tensions", subtitle)
    ax.legend(fontsize=8)
    out["tensions"] = fig
    return out
