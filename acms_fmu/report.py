"""Closed-loop run records: the time-series columns, the metrics and the plots that
mirror the paper's Figures 4-12. Shared by the in-process runner and the FMU master."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .dynamics import COORDINATE_NAMES
from .kinematics import STRAIGHT
from .output import new_figure, save, write_csv, write_json

STATE = COORDINATE_NAMES  # x y z roll pitch yaw ux uy


def columns(n_rotors: int) -> list[str]:
    """Header of ``timeseries.csv`` (SI units: m, rad, N, N m)."""
    return (["t"] + list(STATE) + [f"{n}_dot" for n in STATE] + ["q1", "q2"]
            + [f"{n}_ref" for n in STATE] + ["q1_ref", "q2_ref"] + [f"e_{n}" for n in STATE]
            + ["tip_x", "tip_y", "tip_z"] + [f"thrust_{i}" for i in range(1, n_rotors + 1)]
            + [f"tension_{i}" for i in range(1, 4)] + [f"delta_{n}" for n in STATE]
            + ["thrust_saturated", "tension_clipped"])


def arm_angles(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(q1, q2) of bending vectors u (..., 2); q2 = 0 on a straight arm."""
    q1 = np.hypot(u[..., 0], u[..., 1])
    q2 = np.where(q1 < STRAIGHT, 0.0, np.arctan2(u[..., 1], u[..., 0]))
    return q1, q2


def wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def raw_columns(n_rotors: int) -> list[str]:
    """What a runner records per step (the rest of :func:`columns` is derived at the end)."""
    return (["t"] + list(STATE) + [f"{n}_dot" for n in STATE] + ["tip_x", "tip_y", "tip_z"]
            + [f"{n}_ref" for n in STATE] + [f"thrust_{i}" for i in range(1, n_rotors + 1)]
            + [f"tension_{i}" for i in range(1, 4)] + [f"delta_{n}" for n in STATE]
            + ["thrust_saturated", "tension_clipped"])


class Recorder:
    """Rows of one closed-loop run, one per communication step.

    A step stores only what the runner measured (:func:`raw_columns`, in that order) into a
    preallocated array; the arm angles and the tracking errors are computed for all rows
    at once by :meth:`table`, off the stepping loop.
    """

    def __init__(self, n_rotors: int, steps: int):
        self.names = columns(n_rotors)
        self.raw_names = raw_columns(n_rotors)
        self.raw = np.full((steps + 1, len(self.raw_names)), np.nan)
        self.k = 0
        n = n_rotors
        #: slices of a raw row: time, plant (xi, xi_dot, tip), reference xi_d, controller
        #: (thrusts, tensions, delta, saturated, clipped)
        self.plant_block, self.reference_block = slice(1, 20), slice(20, 28)
        self.controller_block = slice(28, 28 + n + 13)

    def add(self, t, xi, xi_dot, xi_d, tip, thrusts, tensions, delta, saturated, clipped):
        row = self.raw[self.k]
        row[0] = t
        row[1:9], row[9:17], row[17:20], row[20:28] = xi, xi_dot, tip, xi_d
        n = len(thrusts)
        row[28:28 + n], row[28 + n:31 + n], row[31 + n:39 + n] = thrusts, tensions, delta
        row[39 + n], row[40 + n] = float(saturated), float(clipped)
        self.k += 1

    def add_blocks(self, t, plant, reference, controller):
        """One step from three blocks laid out as :attr:`plant_block`, :attr:`reference_block`
        and :attr:`controller_block` (the FMU master's transfer buffers)."""
        row = self.raw[self.k]
        row[0] = t
        row[self.plant_block], row[self.reference_block], row[self.controller_block] = plant, reference, controller
        self.k += 1

    def table(self) -> dict[str, np.ndarray]:
        raw = {n: self.raw[: self.k, i] for i, n in enumerate(self.raw_names)}
        q1, q2 = arm_angles(np.column_stack([raw["ux"], raw["uy"]]))
        q1r, q2r = arm_angles(np.column_stack([raw["ux_ref"], raw["uy_ref"]]))
        tab = dict(raw, q1=q1, q2=q2, q1_ref=q1r, q2_ref=q2r)
        for n in STATE:  # e = xi - xi_d, Euler angles wrapped to (-pi, pi] as the controller does
            e = raw[n] - raw[f"{n}_ref"]
            tab[f"e_{n}"] = -((-e + math.pi) % (2 * math.pi) - math.pi) if n in ("roll", "pitch", "yaw") else e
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


def write_outputs(out_dir: Path, recorder: Recorder, metrics: dict, title: str) -> list[Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tab = recorder.table()
    paths = [recorder.write(out_dir / "timeseries.csv"), write_json(out_dir / "metrics.json", metrics)]
    paths += plot_all(tab, out_dir, title)
    return paths


def plot_all(tab: dict[str, np.ndarray], out_dir: Path, title: str) -> list[Path]:
    t = tab["t"]
    out = []
    # Fig. 4: 3-D path
    fig = new_figure(figsize=(7, 6), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    ax.plot(tab["x_ref"], tab["y_ref"], tab["z_ref"], "r--", lw=1.2, label="reference")
    ax.plot(tab["x"], tab["y"], tab["z"], "b", lw=1.2, label="UAV")
    ax.plot(tab["tip_x"], tab["tip_y"], tab["tip_z"], "g", lw=0.8, alpha=0.7, label="arm tip")
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]", title=f"{title}: path")
    ax.legend(loc="upper left")
    out.append(save(fig, out_dir / "path3d.png"))
    # Fig. 5 / 9: states vs reference
    fig = new_figure(figsize=(12, 8), layout="constrained")
    axes = fig.subplots(4, 2, sharex=True)
    names = [("x", "m"), ("y", "m"), ("z", "m"), ("roll", "rad"), ("pitch", "rad"), ("yaw", "rad"),
             ("q1", "rad"), ("q2", "rad")]
    for ax, (n, unit) in zip(axes.T.flat, names):
        ref = tab[f"{n}_ref"] if n != "q2" else wrap(tab["q2_ref"])
        val = tab[n] if n != "q2" else wrap(tab["q2"])
        ax.plot(t, ref, "r", lw=1.5, label="reference")
        ax.plot(t, val, "b", lw=1.0, label="state")
        ax.set_ylabel(f"{n} [{unit}]")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"{title}: states (reference red)")
    out.append(save(fig, out_dir / "states.png"))
    # Fig. 6 / 10: errors
    fig = new_figure(figsize=(12, 6), layout="constrained")
    axes = fig.subplots(1, 3)
    for n in "xyz":
        axes[0].plot(t, tab[f"e_{n}"], label=n)
    for n in ("roll", "pitch", "yaw"):
        axes[1].plot(t, wrap(tab[f"e_{n}"]), label=n)
    axes[2].plot(t, tab["q1"] - tab["q1_ref"], label="q1")
    axes[2].plot(t, wrap(tab["q2"] - tab["q2_ref"]), label="q2")
    for ax, (lab, unit) in zip(axes, [("position error", "m"), ("attitude error", "rad"), ("arm error", "rad")]):
        ax.set(title=lab, xlabel="t [s]", ylabel=unit)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{title}: tracking errors")
    out.append(save(fig, out_dir / "errors.png"))
    # Fig. 7 / 11: thrusts
    fig = new_figure(figsize=(10, 5), layout="constrained")
    ax = fig.add_subplot()
    for n in [c for c in tab if c.startswith("thrust_") and c[7:].isdigit()]:
        ax.plot(t, tab[n], lw=0.9, label=f"rotor {n[7:]}")
    ax.set(title=f"{title}: rotor thrusts", xlabel="t [s]", ylabel="N")
    ax.grid(True, alpha=0.3)
    ax.legend(ncol=4, fontsize=8)
    out.append(save(fig, out_dir / "thrusts.png"))
    # Fig. 8 / 12: tensions
    fig = new_figure(figsize=(10, 4), layout="constrained")
    ax = fig.add_subplot()
    for i in range(1, 4):
        ax.plot(t, tab[f"tension_{i}"], label=f"tendon {i}")
    ax.set(title=f"{title}: tendon tensions", xlabel="t [s]", ylabel="N")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    out.append(save(fig, out_dir / "tensions.png"))
    return out
