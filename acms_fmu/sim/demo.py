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

from ..model.actuation import Actuation
from ..model.dynamics import ACMSModel
from ..model.kinematics import angles_from_bending
from .output import (
    COMPILE_ESTIMATE_S,
    COMPLETED,
    Progress,
    Rows,
    RunEnd,
    compiling_notice,
    new_figure,
    package_version,
    run_status,
    save,
    write_csv,
    write_json,
)
from ..model.factory import make_model
from ..model.params import ACMSParams, ParameterError
from ..model.plant import Plant
from ..names import ATTITUDE_NAMES, COORDINATE_NAMES
from ..validation import check_number, check_seconds

COLUMNS = ("t", *COORDINATE_NAMES, "q1", "q2", "tip_x", "tip_y", "tip_z", "kinetic", "potential")


def check_options(duration: float, dt: float, tension: float, params: ACMSParams) -> None:
    """Refuse, naming the option, what ``acms simulate`` would refuse in a scenario."""
    check_seconds("--duration", duration)
    check_seconds("--step", dt)
    if dt > duration:
        raise ParameterError(f"--step {dt:g} is invalid: must not exceed --duration {duration:g} s")
    check_number("--tension", tension, 0.0, params.tendons.max_tension, "N (tendons.max_tension of the parameters)")


def run_open_loop(
    out_dir: Path,
    duration: float = 3.0,
    dt: float = 0.01,
    tension: float = 4.0,
    model: ACMSModel | None = None,
    progress: bool | None = None,
    started=None,
    params: ACMSParams | None = None,
) -> dict:
    """Simulate and write ``timeseries.csv``, ``metrics.json`` and ``openloop.png`` to out_dir.

    ``model``: the model to fly, else one built here of ``params`` (default: the defaults),
    after the notice that a first run compiles the kernels (building compiles too); progress
    False (``--quiet``): neither the notice nor the bar.
    Ctrl-C, SIGTERM (see :func:`acms_fmu.output.terminate_as_interrupt`) or a failed step end
    the run early; what was simulated is written and ``metrics["status"]`` says why."""
    out_dir = Path(out_dir)
    params = model.params if model is not None else params if params is not None else ACMSParams()
    check_options(duration, dt, tension, params)
    out_dir.mkdir(parents=True, exist_ok=True)

    def build_and_warm_up():  # everything the loop calls, compiled before the clock starts
        built = model if model is not None else make_model(params)
        plant = Plant(built)
        plant.warm_up()
        built.tip_position(plant.xi)
        built.energy(plant.xi, plant.xi_dot)
        return built, plant, Actuation(built.params)

    model, plant, act = compiling_notice(
        build_and_warm_up, enabled=progress is not False, about_s=COMPILE_ESTIMATE_S["plant"]
    )
    cant = math.radians(model.params.rotors.cant_deg)
    hover = model.total_mass * model.gravity / (act.n_rotors * math.cos(cant))
    thrusts = np.full(act.n_rotors, hover)
    steps = int(round(duration / dt))
    rows = Rows(len(COLUMNS), steps + 1)
    if started:
        started()
    bar = Progress(duration, "open loop", enabled=progress)
    wall = time.perf_counter()
    with RunEnd(bar) as end:
        for k in range(steps + 1):
            if end.stop:
                break
            xi, xi_dot = plant.xi, plant.xi_dot
            q1, q2, _, _ = angles_from_bending(xi[6], xi[7])
            t = k * dt  # exact sample times (summing dt drifts by round-off)
            rows.next_row()[:] = [t, *xi, q1, q2, *model.tip_position(xi), *model.energy(xi, xi_dot)]
            if k == steps:
                break
            tensions = [tension if t >= 0.5 else 0.0, 0.0, 0.0]
            plant.step(dt, act.generalized_forces(xi, thrusts, tensions))
            bar.update(plant.time)
    status, reason = end.status, end.reason
    wall = time.perf_counter() - wall
    rows = rows.array
    write_csv(out_dir / "timeseries.csv", COLUMNS, rows)
    reached = float(rows[-1, 0]) if len(rows) else 0.0
    metrics = {
        **run_status(status, reached, reason),
        "acms_version": package_version(),
        "duration_s": duration,
        "step_s": dt,
        "hover_thrust_n": hover,
        "tension_n": tension,
        "final_q1_rad": rows[-1, 9] if len(rows) else None,
        "final_pitch_rad": rows[-1, 5] if len(rows) else None,
        "final_position_m": rows[-1, 1:4].tolist() if len(rows) else None,
        "wall_time_s": wall,
        "realtime_factor": (duration if status == COMPLETED else reached) / wall if wall > 0 else None,
        "params": model.params.to_dict(),
    }
    write_json(out_dir / "metrics.json", metrics)
    (out_dir / "params.toml").write_text(
        f"# parameters of this run (acms {metrics['acms_version']})\n" + model.params.to_toml()
    )
    if len(rows):
        note = "" if status == COMPLETED else f" ({status} at t = {reached:g} s)"
        _plot(
            rows,
            out_dir / "openloop.png",
            f"Open loop: hover thrust, tendon 1 pulled at {tension:g} N from t = 0.5 s{note}",
        )
    return metrics


def _plot(rows: np.ndarray, path: Path, title: str) -> Path:
    t = rows[:, 0]
    fig = new_figure(figsize=(11, 7), layout="constrained")
    axes = fig.subplots(2, 2)
    for i, n in enumerate("xyz"):
        axes[0, 0].plot(t, rows[:, 1 + i], label=n)
    axes[0, 0].set(title="UAV position", xlabel="t [s]", ylabel="m")
    for i, n in enumerate(ATTITUDE_NAMES):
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
    fig.suptitle(title)
    return save(fig, path)
