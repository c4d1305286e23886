"""The figures of a run (the paper's Figs. 4-12): drawn from a run's figure table
(``report.Recorder.figure_table``: every row, or a long run's min-max envelopes).

Only numpy and matplotlib: ``report.write_outputs`` draws them in a child process,
``python -m acms_fmu.sim.figures TABLE.npz OUT_DIR`` (``main``), so that a simulation's
process never holds matplotlib."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..model.angles import wrap_angle as wrap  # not the compiled one: no numba in this process
from ..names import ATTITUDE_NAMES
from .output import new_figure, save

#: the figures of a run (:func:`figures`), each written as NAME.png
FIGURE_NAMES = ("path3d", "states", "errors", "thrusts", "tensions")
#: a run with contact surfaces (its contact_* columns) also gets CONTACT_FIGURE.png
CONTACT_FIGURE = "contact"
#: a force task's fields as saved with a table (``control.force.ForceTask``)
TASK_FIELDS = ("normal", "times", "forces", "touch")


class EnvelopeTable(dict):
    """A long run's figure table (:meth:`~acms_fmu.sim.report.Recorder.figure_table`): each column holds, bin by
    bin, its minimum then its maximum ("t" the bin's first then last time), and
    ``samples``, the 3-D path's columns (``report.PATH_COLUMNS``) every k-th row of the run."""

    samples: dict[str, np.ndarray]


def save_table(tab: dict[str, np.ndarray], path: Path, task=None) -> None:
    """A figure table as .npz (an envelope's samples under ``samples/NAME``), and a force
    task's setpoint (``control.force.ForceTask``: normal, times, forces, touch) under
    ``task/...``, read back by :func:`load_table`."""
    arrays = {f"col/{n}": np.asarray(v) for n, v in tab.items()}
    if isinstance(tab, EnvelopeTable):
        arrays.update({f"samples/{n}": np.asarray(v) for n, v in tab.samples.items()})
    if task is not None:
        arrays.update({f"task/{k}": np.asarray(v, dtype=float) for k, v in zip(TASK_FIELDS, task)})
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def load_table(path: Path) -> tuple[dict[str, np.ndarray], tuple | None]:
    """(the figure table, the force task or None) that :func:`save_table` wrote."""
    with np.load(path, allow_pickle=False) as z:
        cols = {k[4:]: z[k] for k in z.files if k.startswith("col/")}
        samples = {k[8:]: z[k] for k in z.files if k.startswith("samples/")}
        task = tuple(z[f"task/{k}"] for k in TASK_FIELDS) if "task/normal" in z.files else None
    if task is not None:
        task = (task[0], task[1], task[2], float(task[3]))
    if not samples:
        return cols, task
    tab = EnvelopeTable(cols)
    tab.samples = samples
    return tab, task


def _suptitle(fig, title: str, what: str, subtitle: str) -> None:
    fig.suptitle(f"{title}: {what}" + (f"\n{subtitle}" if subtitle else ""), fontsize=11)


def _mark_transient(ax, transient: float) -> None:
    if transient > 0:
        ax.axvspan(0.0, transient, color="0.85", alpha=0.6, lw=0, zorder=0, label=f"transient (t < {transient:g} s)")


def figure_names(tab: dict[str, np.ndarray]) -> list[str]:
    """The figures :func:`plot_all` writes for this table: FIGURE_NAMES, and CONTACT_FIGURE
    when it has the contact columns."""
    return list(FIGURE_NAMES) + ([CONTACT_FIGURE] if "contact_fx" in tab else [])


def _drawn(name: str, draw, tab, title: str, transient: float, subtitle: str, limits: dict | None):
    limit = (limits or {}).get(name)
    return (
        draw(tab, title, transient, subtitle, limit=limit)
        if limit is not None
        else draw(tab, title, transient, subtitle)
    )


def plot_all(
    tab: dict[str, np.ndarray],
    out_dir: Path,
    title: str,
    transient: float = 0.0,
    subtitle: str = "",
    task=None,
    limits: dict | None = None,
) -> list[Path]:
    """The figures of :func:`figures` as out_dir/NAME.png, drawn and saved one at a time (a
    figure's canvas is freed before the next is drawn: bounded memory for the outputs); a
    table with contact columns also gets contact.png (with a force task's setpoint, when given)."""
    transient, subtitle = _shaded_transient(tab, transient), _envelope_note(tab, subtitle)
    paths = [
        save(_drawn(name, draw, tab, title, transient, subtitle, limits), Path(out_dir) / f"{name}.png")
        for name, draw in FIGURES.items()
    ]
    if CONTACT_FIGURE in figure_names(tab):
        paths.append(
            save(_contact_figure(tab, title, transient, subtitle, task), Path(out_dir) / f"{CONTACT_FIGURE}.png")
        )
    return paths


def figures(
    tab: dict[str, np.ndarray], title: str, transient: float = 0.0, subtitle: str = "", limits: dict | None = None
) -> dict:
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
        ax.set(
            xlim=(mid[0] - span[0] / 2, mid[0] + span[0] / 2),
            ylim=(mid[1] - span[1] / 2, mid[1] + span[1] / 2),
            zlim=(mid[2] - span[2] / 2, mid[2] + span[2] / 2),
        )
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
    names = [
        ("x", "m"),
        ("y", "m"),
        ("z", "m"),
        ("roll", "rad"),
        ("pitch", "rad"),
        ("yaw", "rad"),
        ("q1", "rad"),
        ("q2", "rad"),
    ]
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
    errs = [
        [(n, tab[f"e_{n}"]) for n in "xyz"],
        [(n, wrap(tab[f"e_{n}"])) for n in ATTITUDE_NAMES],
        [("q1", tab["q1"] - tab["q1_ref"]), ("q2", wrap(tab["q2"] - tab["q2_ref"]))],
    ]
    after = t >= transient - 1e-9
    if not np.any(after):
        after = np.ones_like(t, bool)
    fig = new_figure(figsize=(13, 7.5), layout="constrained")
    axes = fig.subplots(2, 3, sharex=True)
    for col, (series, (lab, unit)) in enumerate(
        zip(errs, [("position error", "m"), ("attitude error", "rad"), ("arm error", "rad")])
    ):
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


def _thrusts_figure(
    tab: dict[str, np.ndarray], title: str, transient: float, subtitle: str, limit: float | None = None
):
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


def _tensions_figure(
    tab: dict[str, np.ndarray], title: str, transient: float, subtitle: str, limit: float | None = None
):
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


def _contact_figure(tab: dict[str, np.ndarray], title: str, transient: float, subtitle: str, task=None):
    """The tip's contact: the normal force against the setpoint (a force task's, else the
    force's magnitude alone), the penetration and slip speed, and the tip's path seen along y."""
    t = tab["t"]
    fig = new_figure(figsize=(12, 7), layout="constrained")
    grid = fig.add_gridspec(2, 2)
    ax = fig.add_subplot(grid[0, 0])
    force = np.column_stack([tab["contact_fx"], tab["contact_fy"], tab["contact_fz"]])
    if task is not None:
        normal, times, forces, _ = task
        ax.plot(t, force @ normal, "b", lw=1.0, label="normal force n . f")
        ax.plot(t, np.interp(t, times, forces), "r--", lw=1.0, label="setpoint F_d")
    else:
        ax.plot(t, np.linalg.norm(force, axis=1), "b", lw=1.0, label="|f|")
    ax.set(xlabel="t [s]", ylabel="N", title="contact force")
    _mark_transient(ax, transient)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax = fig.add_subplot(grid[1, 0])
    ax.plot(t, 1e3 * tab["contact_penetration"], "g", lw=1.0, label="penetration [mm]")
    ax.plot(t, 1e3 * tab["contact_slip"], "m", lw=0.8, label="slip speed [mm/s]")
    ax.set(xlabel="t [s]", title="penetration and slip")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax = fig.add_subplot(grid[:, 1])
    path = tab.samples if isinstance(tab, EnvelopeTable) else tab
    ax.plot(path["tip_x"], path["tip_z"], "g", lw=1.0, label="arm tip")
    ax.plot(path["x"], path["z"], "b", lw=1.0, label="UAV")
    touching = path["contact_penetration"] > 0
    ax.plot(path["tip_x"][touching], path["tip_z"][touching], "r.", ms=2, label="tip in contact")
    ax.set(xlabel="x [m]", ylabel="z [m]", title="path seen along y")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    _suptitle(fig, title, "tip contact", subtitle)
    return fig


#: the figures of a run by name, in the order they are written


#: the figures of a run by name, in the order they are written
FIGURES = dict(zip(FIGURE_NAMES, (_path3d_figure, _states_figure, _errors_figure, _thrusts_figure, _tensions_figure)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description="Draw a run's figures from its figure table (report.write_outputs' child)."
    )
    ap.add_argument("table", type=Path, help=".npz written by save_table")
    ap.add_argument("out_dir", type=Path)
    ap.add_argument("--title", default="")
    ap.add_argument("--transient", type=float, default=0.0, help="s shaded at the start")
    ap.add_argument("--subtitle", default="")
    ap.add_argument(
        "--limit",
        action="append",
        default=[],
        metavar="FIGURE=N",
        help="an actuator limit drawn on a figure, e.g. thrusts=15 (repeatable)",
    )
    args = ap.parse_args(argv)
    limits = {k: float(v) for k, v in (item.split("=", 1) for item in args.limit)}
    tab, task = load_table(args.table)
    plot_all(tab, args.out_dir, args.title, args.transient, args.subtitle, task, limits)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
