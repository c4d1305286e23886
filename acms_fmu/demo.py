"""Open-loop demonstration: the hovering ACMS reacts to one tendon being pulled.

Rotor thrusts are held at the level-hover value (they balance the total weight), and
tendon 1 is pulled with a constant tension from t = 0.5 s. The arm bends toward +X_q,
its centre of mass moves forward, and the uncontrolled UAV pitches and drifts: the
coupling that the paper's model captures and a decoupled model misses.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from .actuation import Actuation
from .dynamics import ACMSModel
from .kinematics import angles_from_bending
from .output import Progress, new_figure, save, write_csv, write_json
from .plant import Plant

COLUMNS = ("t", "x", "y", "z", "roll", "pitch", "yaw", "ux", "uy", "q1", "q2",
           "tip_x", "tip_y", "tip_z", "kinetic", "potential")


def run_open_loop(out_dir: Path, duration: float = 3.0, dt: float = 0.01, tension: float = 4.0,
                  model: ACMSModel | None = None, progress: bool | None = None) -> dict:
    """Simulate and write ``timeseries.csv``, ``metrics.json`` and ``openloop.png`` to out_dir."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    model = model or ACMSModel()
    act = Actuation(model.params)
    cant = math.radians(model.params.rotors.cant_deg)
    hover = model.total_mass * model.gravity / (act.n_rotors * math.cos(cant))
    thrusts = np.full(act.n_rotors, hover)
    plant = Plant(model)
    steps = int(round(duration / dt))
    rows = np.empty((steps + 1, len(COLUMNS)))
    bar = Progress(duration, "open loop", enabled=progress)
    wall = time.perf_counter()
    for k in range(steps + 1):
        xi, xd = plant.xi, plant.xi_dot
        q1, q2, _, _ = angles_from_bending(xi[6], xi[7])
        t = k * dt  # exact sample times (summing dt drifts by round-off)
        rows[k] = [t, *xi, q1, q2, *model.tip_position(xi), *model.energy(xi, xd)]
        if k == steps:
            break
        tensions = [tension if t >= 0.5 else 0.0, 0.0, 0.0]
        plant.step(dt, act.generalized_forces(xi, thrusts, tensions))
        bar.update(plant.time)
    bar.close()
    wall = time.perf_counter() - wall
    write_csv(out_dir / "timeseries.csv", COLUMNS, rows)
    metrics = {
        "duration_s": duration, "step_s": dt, "hover_thrust_n": hover, "tension_n": tension,
        "final_q1_rad": rows[-1, 9], "final_pitch_rad": rows[-1, 5],
        "final_position_m": rows[-1, 1:4].tolist(), "wall_time_s": wall,
        "realtime_factor": duration / wall if wall > 0 else None,
    }
    write_json(out_dir / "metrics.json", metrics)
    _plot(rows, out_dir / "openloop.png")
    return metrics


def _plot(rows: np.ndarray, path: Path) -> Path:
    t = rows[:, 0]
    fig = new_figure(figsize=(11, 7), layout="constrained")
    axes = fig.subplots(2, 2)
    for i, n in enumerate("xyz"):
        axes[0, 0].plot(t, rows[:, 1 + i], label=n)
    axes[0, 0].set(title="UAV position", xlabel="t [s]", ylabel="m")
    for i, n in enumerate(("roll", "pitch", "yaw")):
        axes[0, 1].plot(t, np.degrees(rows[:, 4 + i]), label=n)
    axes[0, 1].set(title="UAV attitude", xlabel="t [s]", ylabel="deg")
    axes[1, 0].plot(t, np.degrees(rows[:, 9]), label="q1 (bending)")
    axes[1, 0].plot(t, np.degrees(rows[:, 10]), label="q2 (direction)")
    axes[1, 0].set(title="Arm", xlabel="t [s]", ylabel="deg")
    axes[1, 1].plot(rows[:, 11], rows[:, 13], label="tip (x-z)")
    axes[1, 1].plot(rows[:, 1], rows[:, 3], label="UAV (x-z)")
    axes[1, 1].set(title="Side view", xlabel="x [m]", ylabel="z [m]", aspect="equal")
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle("Open loop: hover thrust, tendon 1 pulled at t = 0.5 s")
    return save(fig, path)
