"""The closed loop in one process: reference -> controller -> plant, every step.

Ordering (the same as the FMU master's Gauss-Seidel default): at t_k the reference is
evaluated, the controller reads the plant's state at t_k and commands thrusts and
tensions, and the plant integrates to t_k+1 with them held.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from ..model.dynamics import ACMSModel
from ..model.factory import make_model
from ..model.integrators import IntegrationError
from . import closed_loop
from .output import COMPILE_ESTIMATE_S, COMPLETED, Progress, RunEnd, compiling_notice, run_status
from ..model.plant import Plant
from ..model.stops import indefinite_mass_matrix
from .report import Recorder, compute_metrics, force_metrics, write_outputs
from .scenario import Scenario


def run_closed_loop(
    scenario: Scenario, progress: bool | None = None, started=None, python_loop: bool = False, controller=None
) -> tuple[Recorder, dict]:
    """Simulate the scenario; returns the recorded rows and the metrics. ``started()``, if
    given, is called when the compiled code is loaded and stepping begins. ``controller``, if
    given, replaces the scenario's (an instance already built, checked as
    :class:`~acms_fmu.control.interfaces.CheckedController` does: :func:`acms_fmu.sim.runs.run`).

    The built-in controller and trajectories step in the compiled loop
    (:mod:`acms_fmu.sim.closed_loop`), anything else (or everything, with ``python_loop``:
    comparisons and benchmarks) in the Python loop below.
    Ctrl-C (or SIGTERM, see :func:`acms_fmu.sim.output.terminate_as_interrupt`) and a failed
    step end the run early: the rows up to then are kept and ``metrics["status"]`` says
    ``"interrupted"`` or ``"diverged"`` with the time reached (``"completed"`` otherwise).
    A user's controller runs under its watchdog (``controller.time_limit``): an update that
    raises or does not return in time ends the run as diverged, the reason naming it and
    ``metrics["traceback"]`` holding the user's traceback; a stop while it runs is honoured
    within :data:`acms_fmu.control.watchdog.POLL_S`.
    """
    dt, steps = scenario.step, scenario.steps
    compiled = closed_loop.supports(scenario) and not python_loop and controller is None

    def build_and_warm_up():  # compiled code loads before the clock starts (building the model compiles too)
        model = make_model(scenario.plant)
        plant = Plant(model, scenario.initial_xi, integrator=scenario.integrator)
        # the ASMC, or controller.class (interfaces.CheckedController), or the caller's
        ctrl = scenario.make_controller() if controller is None else controller
        rec = Recorder(
            model.params.rotors.count,
            steps,
            modes=(model.n_coordinates - 6) // 2,
            contact=model.contact if model.params.contact.surfaces else None,
            wind=scenario.wind_field(scenario.step),
        )
        if compiled:
            try:
                closed_loop.CompiledLoop(scenario, plant, ctrl).advance(np.empty((1, len(rec.raw_names))), 1)
            except np.linalg.LinAlgError:  # compiled by then; the run's own first step ends it, with the reason
                pass
        else:
            plant.warm_up()
            ctrl.warm_up()
        return model, plant, ctrl, rec

    model, plant, ctrl, rec = compiling_notice(
        build_and_warm_up,
        enabled=progress is not False,
        about_s=COMPILE_ESTIMATE_S["compiled loop" if compiled else "python loop"],
    )
    if started:
        started()
    bar = Progress(scenario.duration, scenario.name, enabled=progress)
    wall = time.perf_counter()
    with RunEnd(bar) as end:
        if compiled:
            _compiled_loop(closed_loop.CompiledLoop(scenario, plant, ctrl), rec, bar, end, model, scenario.events)
        else:
            _python_loop(scenario, model, plant, ctrl, rec, bar, end)
    status, reason = end.status, end.reason
    wall = time.perf_counter() - wall
    reached = float(rec.last[0]) if rec.k else 0.0
    metrics = {
        "scenario": scenario.name,
        "mode": "in-process",
        **run_status(status, reached, reason, end.traceback),
        "duration_s": scenario.duration,
        "controller": scenario.controller_class or "built-in ASMC",
    }
    if rec.k:
        metrics.update(
            compute_metrics(
                rec,
                scenario.transient,
                dt,
                model.params.rotors.max_thrust,
                wall,
                scenario.duration if status == COMPLETED else reached,
            )
        )
        task = scenario.force_task()
        if task is not None and rec.contact is not None:  # how the contact force was held
            metrics.update(force_metrics(rec.table(), task, scenario.transient))
    return rec, metrics


def _compiled_loop(
    loop: closed_loop.CompiledLoop, rec: Recorder, bar: Progress, end: RunEnd, model=None, events=()
) -> None:
    """Chunks of the compiled loop into rec until the end, a stop request or a failed step;
    the scenario's events (``Scenario.events``) applied to the model between chunks."""
    rows = np.empty((min(closed_loop.CHUNK_STEPS, loop.steps + 1), len(rec.raw_names)))
    events = list(events)
    while not loop.done and not end.stop:
        while events and events[0][0] <= loop.k:
            model.grasp(events.pop(0)[1])
        before = int(loop.count[0])
        indefinite = None
        try:
            code = loop.advance(rows, min(len(rows), events[0][0] - loop.k) if events else len(rows))
        except np.linalg.LinAlgError as exc:  # B(xi) not positive definite
            indefinite = exc
        finally:  # also when the integrator raised: keep the rows it recorded
            rec.add_rows(rows[: int(loop.count[0]) - before])
        if indefinite is not None:  # named by the limit the last state reached
            raise IntegrationError(_indefinite(rec, model)) from indefinite
        if code != closed_loop.RUNNING:
            raise IntegrationError(loop.failure(code))
        bar.update(loop.time())


def _indefinite(rec: Recorder, model) -> str:
    """:func:`acms_fmu.model.stops.indefinite_mass_matrix` of the last recorded state."""
    row = dict(zip(rec.raw_names, rec.last)) if rec.k else {"t": 0.0, "pitch": 0.0, "ux": 0.0, "uy": 0.0}
    return indefinite_mass_matrix(
        float(row["t"]), float(row["pitch"]), math.hypot(row["ux"], row["uy"]), model.params.arm.max_bending
    )


def _python_loop(
    scenario: Scenario, model: ACMSModel, plant: Plant, ctrl, rec: Recorder, bar: Progress, end: RunEnd
) -> None:
    """The closed loop stepped from Python (controllers and trajectories not compiled). The
    controller's model has one section: it measures xi[:8], xi_dot[:8] of a modal plant (the
    pose and mode 0, see ``Scenario.nominal_params``)."""
    traj = scenario.make_trajectory()
    dt, steps = scenario.step, scenario.steps
    wind = scenario.wind_field(dt)
    windy = not wind.settings.still
    watchdog = getattr(ctrl, "watchdog", None)  # a user's controller: a stop ends a call it is waiting for
    if watchdog is not None:
        watchdog.stop = lambda: end.stop
    events = list(scenario.events)
    # the contact force at t_k for a controller that measures it (interfaces.MEASUREMENTS)
    touching = "contact_force" in getattr(ctrl, "measures", ()) and bool(model.params.contact.surfaces)
    no_contact = np.zeros(3)
    for k in range(steps + 1):
        if end.stop:
            break
        while events and events[0][0] <= k:
            model.grasp(events.pop(0)[1])
        t = k * dt
        xi_d, xi_d_dot, xi_d_ddot = traj(t)
        xi, xi_dot = plant.xi, plant.xi_dot
        measured = {}
        if "contact_force" in getattr(ctrl, "measures", ()):
            measured["contact_force"] = contact_force(model, xi, xi_dot) if touching else no_contact
        out = ctrl.update(xi[:8], xi_dot[:8], xi_d, xi_d_dot, xi_d_ddot, dt, **measured)
        rec.add(
            t,
            xi,
            xi_dot,
            xi_d,
            model.tip_position(xi),
            out.thrusts,
            out.tensions,
            out.delta,
            out.thrust_saturated,
            out.tension_clipped,
        )
        if k == steps:
            break
        plant.step(dt, thrusts=out.thrusts, tensions=out.tensions, wind=wind.at(k) if windy else None)
        bar.update(t + dt)


def contact_force(model: ACMSModel, xi, xi_dot) -> np.ndarray:
    """The world's surfaces' force on the arm tip (world, N) at the state (``ACMSModel.contact``):
    what the plant FMU outputs as ``contact.force``."""
    from ..model.kernels.contact import CONTACT_FORCE

    return model.contact(xi, xi_dot)[1][CONTACT_FORCE : CONTACT_FORCE + 3].copy()


def simulate(
    scenario: Scenario,
    out_dir: Path,
    progress: bool | None = None,
    title: str | None = None,
    subtitle: str = "",
    started=None,
) -> tuple[dict, list[Path]]:
    """Run the scenario and write its outputs to out_dir (also when interrupted or diverged);
    figures are titled ``title`` (default: the scenario's name) with ``subtitle`` below."""
    rec, metrics = run_closed_loop(scenario, progress, started)
    paths = write_outputs(
        Path(out_dir),
        rec,
        metrics,
        title or scenario.name,
        transient=scenario.transient,
        scenario=scenario,
        subtitle=subtitle,
    )
    return metrics, paths


def state_history(rec: Recorder) -> np.ndarray:
    """[xi, xi_dot] per recorded step (for comparisons between runners)."""
    tab = rec.table()
    from .report import STATE

    return np.column_stack([tab[n] for n in STATE] + [tab[f"{n}_dot"] for n in STATE])
