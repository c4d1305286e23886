"""``acms cosim``: a scenario or SSP run through the master, recorded and reported."""

from __future__ import annotations

import contextlib
import math
import shutil
import sys
import tempfile
import time

import numpy as np
from pathlib import Path

from ..model.params import MAX_MODES, ACMSParams, ParameterError
from ..model.wind import WindField
from ..sim.output import COMPILE_ESTIMATE_S, COMPLETED, Progress, RunEnd, compiling_notice, run_status
from ..fmu.variables import fmu_variables
from ..sim.report import STATE, Recorder, compute_metrics, force_metrics, higher_modes, write_outputs
from ..control.watchdog import DEFAULT_TIME_LIMIT_S
from .deadline import DEADLINE_MARGIN_S, NO_GUARD, CallGuard
from .master import ORDERINGS, Master
from ..validation import check_seconds, is_integer
from .ports import CosimError
from .ssp import ssp_system
from .system import COMPONENTS, System, rotor_count, scenario_system, use_controller_fmu


def recorded_variables(n_rotors: int, modes: int = 1) -> dict[str, tuple[str, str]]:
    """What a run records: {recorder column (:func:`~acms_fmu.sim.report.raw_columns`, but
    the time): (component, FMU variable)}, names from the variable table; a modal plant's
    higher modes (``modes`` > 1) from its arm.modes_u and arm.modes_u_dot."""
    params = ACMSParams().replace(**{"rotors.count": n_rotors})
    plant, ref, ctrl = (fmu_variables(COMPONENTS[c], params) for c in ("plant", "reference", "controller"))
    out = {}
    for comp, var, columns in (
        ("plant", plant["xi"], STATE),
        ("plant", plant["xi_dot"], [f"{n}_dot" for n in STATE]),
        ("plant", plant["arm.tip_position"], ("tip_x", "tip_y", "tip_z")),
        ("reference", ref["xi_d"], [f"{n}_ref" for n in STATE]),
        ("controller", ctrl["thrust"], [f"thrust_{i}" for i in range(1, n_rotors + 1)]),
        ("controller", ctrl["tension"], ("tension_1", "tension_2", "tension_3")),
        ("controller", ctrl["delta"], [f"delta_{n}" for n in STATE]),
        ("controller", ctrl["thrust_saturated"], ("thrust_saturated",)),
        ("controller", ctrl["tension_clipped"], ("tension_clipped",)),
    ):
        out.update({col: (comp, name) for col, name in zip(columns, var.names, strict=True)})
    higher = higher_modes(modes)  # ux1, uy1, ..., then their rates
    half = len(higher) // 2
    out.update({col: ("plant", name) for col, name in zip(higher[:half], plant["arm.modes_u"].names)})
    out.update({col: ("plant", name) for col, name in zip(higher[half:], plant["arm.modes_u_dot"].names)})
    return out


#: s left out of an SSP run's metrics unless --transient says otherwise (a scenario has its own)
SSP_TRANSIENT_S = 5.0


def fmus_compile(fmus) -> bool:
    """Whether one of the FMU files ``fmus`` compiles the model's kernels when instantiated: the first
    use of its bundled sources (``resources/acms_fmu_bootstrap_DIGEST.py``) on this machine,
    no compiled code in the staged bundle's cache (``fmu.bootstrap.stage_bundle``), or in
    this process's own cache where the FMU runs these identical sources. An FMU not built by
    acms (no bootstrap) is not counted."""
    import os
    import re
    import zipfile

    from .. import fmu
    from ..fmu.bootstrap import bundle_package, runtime_hash
    from ..sim.output import kernels_cached

    for path in fmus:
        try:
            with zipfile.ZipFile(path) as z:
                found = [
                    m.group(1)
                    for n in z.namelist()
                    if (m := re.fullmatch(r"resources/acms_fmu_bootstrap_([0-9a-f]+)\.py", n))
                ]
        except (OSError, zipfile.BadZipFile):
            continue  # the master's own check says what is wrong with it
        if not found:
            continue
        digest = found[0]
        if runtime_hash(Path(fmu.__file__).parents[1]) == digest:  # it runs the host's acms_fmu
            if not kernels_cached():
                return True
            continue
        package = bundle_package(digest)
        custom = os.environ.get("NUMBA_CACHE_DIR")
        if custom:
            cached = any(package in str(c) for c in Path(custom).rglob("step.*.nbc"))
        else:
            cache = Path(os.environ.get("ACMS_FMU_CACHE", Path.home() / ".cache" / "acms-fmu"))
            cached = any((cache / digest / package / "model" / "kernels" / "__pycache__").glob("step.*.nbc"))
        if not cached:
            return True
    return False


def run_cosim(
    system: System,
    step: float,
    transient: float,
    ordering: str = "gauss-seidel",
    progress: bool | None = None,
    duration: float | None = None,
    started=None,
    master: Master | None = None,
    rescue=None,
    scenario=None,
) -> tuple[Recorder, dict]:
    """Run the closed loop of FMUs; returns the recorded rows and metrics (as ``acms simulate``).

    ``master``: a Master of the same FMUs to reuse (campaigns: no extraction per run); it is
    reset with this system's parameters and left open. A controller FMU without the
    optional outputs (delta, thrust_saturated, tension_clipped) has them recorded as 0.

    ``rescue(rec, metrics) -> int`` (a command's, which may end the process): with it the
    FMU calls run under a :class:`~acms_fmu.cosim.deadline.CallGuard`, and a call that has
    not returned :data:`~acms_fmu.cosim.deadline.GRACE_S` after SIGINT or SIGTERM, or
    within the controller's time limit plus
    :data:`~acms_fmu.cosim.deadline.DEADLINE_MARGIN_S`, is given up: ``rescue`` gets the
    rows so far and their metrics (from another thread), and the process ends with the
    status it returns.

    ``scenario`` (the run's, when it has one): with contact surfaces the recorder derives the
    contact columns from the recorded state (as ``acms simulate`` does), and a force task
    (``Scenario.force_task``) adds its force metrics.

    Each row holds the values the exchange at t_k transferred: under Jacobi the thrusts
    and tensions are those the plant integrates over [t_k, t_k+1], computed from the
    controller's inputs of t_k-1.
    """
    stop = system.start_time + (duration if duration is not None else system.stop_time - system.start_time)
    steps = int(round((stop - system.start_time) / step))
    n_rotors = rotor_count(system)
    modes = system.parameters.get("plant", {}).get("arm.modes", 1)
    if not (is_integer(modes) and 1 <= modes <= MAX_MODES):
        raise ParameterError(f"plant arm.modes = {modes!r} is invalid: must be an integer in 1..{MAX_MODES}")
    recorded = recorded_variables(n_rotors, modes)
    contact, task = None, None
    if scenario is not None and scenario.plant.contact.surfaces:
        from ..model.factory import make_model

        contact, task = make_model(scenario.plant).contact, scenario.force_task()
    rec = Recorder(n_rotors, steps, modes, contact=contact, wind=WindField(system.wind, step))
    if set(recorded) != set(rec.raw_names[1:]):
        raise RuntimeError(
            f"recorded variables do not match the recorder's columns: {sorted(set(recorded) ^ set(rec.raw_names[1:]))}"
        )
    if master is not None and (
        master.system is not system
        or master.time != system.start_time
        or (master.step, master.ordering) != (float(step), ordering)
    ):
        master.system, master.step, master.ordering = system, float(step), ordering
        master.reset()  # (a master just built for this system starts as reset would make it)
    given = master is not None
    if not given:  # the FMUs' first use of their sources on this machine compiles: said before, as in process
        master = compiling_notice(
            lambda: Master(system, step, ordering),
            enabled=progress is not False,
            about_s=COMPILE_ESTIMATE_S["fmus"],
            cold=fmus_compile(system.components.values()),
        )
    with contextlib.nullcontext(master) if given else master as m:
        blocks = []
        for comp in COMPONENTS:
            columns = [c for c, (owner, name) in recorded.items() if owner == comp and name in m.vr[comp]]
            blocks.append((rec.column_index(columns), m.watch(comp, [recorded[c][1] for c in columns])))
            absent = [c for c, (owner, name) in recorded.items() if owner == comp and name not in m.vr[comp]]
            if absent:  # optional outputs a controller FMU of one's own does not have
                blocks.append((rec.column_index(absent), np.zeros(len(absent))))
        for line in m.messages:  # a cold start: the FMUs compiled their kernels (once)
            if ": start-up " in line and "numba compiled " in line:
                print(f"acms: {line}", file=sys.stderr)
        wind = WindField(system.wind, step)
        wind_port = None if wind.settings.still else m.port("plant", [f"wind[{i}]" for i in (1, 2, 3)])
        # the scenario's grasps: the plant's payload input from the step of each on (as in process)
        events = list(scenario.events) if scenario is not None else []
        payload_port = m.port("plant", ["payload"]) if events else None
        if started:
            started()
        bar = Progress(stop - system.start_time, f"cosim {system.name}", enabled=progress)
        wall = time.perf_counter()
        ended = lambda status, reason, traceback="": _metrics(
            system, ordering, rec, status, reason, traceback, transient, step, stop, time.perf_counter() - wall, task
        )
        if rescue is None:
            guard = contextlib.nullcontext(NO_GUARD)
        else:

            def given_up(status, reason):
                m.remove_extraction()  # (the process ends without closing the master)
                return rescue(rec, ended(status, reason))

            limit = system.parameters.get("controller", {}).get("time_limit", DEFAULT_TIME_LIMIT_S)
            guard = CallGuard(limit + DEADLINE_MARGIN_S, given_up)
        with RunEnd(bar, diverge=(CosimError,)) as end, guard as calls:  # an FMU refused a step: diverged
            for k in range(steps + 1):
                if end.stop:
                    break
                calls.calling("the exchange of values", m.time)
                try:
                    m.exchange()
                finally:
                    calls.returned()
                rec.add_columns(system.start_time + k * step, blocks)
                if k == steps:
                    break
                if wind_port is not None:  # the wind held over this step (the scenario's)
                    wind_port.set(list(wind.at(k)))
                if payload_port is not None and events and events[0][0] <= k:
                    while events and events[0][0] <= k:
                        mass = events.pop(0)[1]
                    payload_port.set([mass])
                calls.calling("a doStep", m.time)
                try:
                    m.do_step()
                finally:
                    calls.returned()
                bar.update(m.time - system.start_time)
        return rec, ended(end.status, end.reason, end.traceback)


def _metrics(
    system: System,
    ordering: str,
    rec: Recorder,
    status: str,
    reason: str,
    traceback: str,
    transient: float,
    step: float,
    stop: float,
    wall: float,
    task=None,
) -> dict:
    """A run's metrics.json: how it ended and, if it recorded rows, the tracking metrics."""
    # the plant's limit: as the system sets it, else the FMU's default (the parameters' own)
    t_max = float(system.parameters.get("plant", {}).get("rotors.max_thrust", ACMSParams().rotors.max_thrust))
    reached = float(rec.last[0]) - system.start_time if rec.k else 0.0
    metrics = {
        "scenario": system.name,
        "mode": f"fmu-{ordering}",
        **run_status(status, reached, reason, traceback),
        "duration_s": stop - system.start_time,
        "controller": Path(system.components["controller"]).name,
    }
    if rec.k:
        metrics.update(
            compute_metrics(
                rec, transient, step, t_max, wall, stop - system.start_time if status == COMPLETED else reached
            )
        )
        if task is not None:  # how the contact force was held (as acms simulate reports it)
            metrics.update(force_metrics(rec.table(), task, transient))
    return metrics


def cosim(
    target: str,
    out_dir: Path,
    fmu_dir: Path = Path("fmus"),
    assignments: list[str] | None = None,
    ordering: str = "gauss-seidel",
    step: float | None = None,
    transient: float | None = None,
    duration: float | None = None,
    progress: bool | None = None,
    params: str | Path | None = None,
    title: str | None = None,
    started=None,
    controller_fmu: Path | None = None,
    finished=None,
) -> tuple[dict, list[Path]]:
    """``acms cosim``: a scenario name or file (FMUs from fmu_dir), or an SSP file. An
    interrupted or diverged run writes what it reached (``metrics["status"]``).

    ``finished(metrics, paths) -> int`` (the command's report, returning its exit status):
    with it, an FMU call that does not return after a stop signal or past its deadline is
    given up (:mod:`acms_fmu.cosim.deadline`): the outputs are written, ``finished``
    reports them, and the process ends with its status without returning here.

    ``controller_fmu`` replaces the controller FMU (of the scenario's system or of the
    SSP's); the system as run is then written to out_dir/ACMS.ssp (a copy for SSP tools)."""
    from ..sim.scenario import load_scenario

    tmp = None
    scenario = None
    check_seconds("--step", step)
    check_seconds("--duration", duration)
    check_seconds("--transient", transient, positive=False)
    if ordering not in ORDERINGS:
        raise ParameterError(f"--ordering {ordering!r} is invalid: must be one of {', '.join(ORDERINGS)}")
    try:
        if str(target).endswith(".ssp"):
            if assignments or params:
                raise ParameterError("--set and --params apply to scenarios; an SSP carries its own parameter values")
            tmp = tempfile.mkdtemp(prefix="acms_ssp_")
            system = ssp_system(Path(target), Path(tmp))
            if controller_fmu is not None:
                use_controller_fmu(system, controller_fmu)
            step = 0.01 if step is None else step
            transient = SSP_TRANSIENT_S if transient is None else transient
        else:
            scenario = load_scenario(target, assignments, params)
            system = scenario_system(scenario, fmu_dir, controller_fmu)
            step = scenario.step if step is None else step
            transient = scenario.transient if transient is None else transient
        length = duration if duration is not None else system.stop_time - system.start_time
        if not (math.isfinite(length) and length > 0):
            raise ParameterError(f"{target}: stopTime - startTime = {length!r} is invalid: must be > 0 (s)")
        if step > length:
            raise ParameterError(f"--step {step:g} is invalid: must not exceed the duration {length:g} s")

        def written(rec: Recorder, metrics: dict) -> list[Path]:
            paths = write_outputs(
                Path(out_dir), rec, metrics, title or f"{system.name} (FMUs)", transient=transient, scenario=scenario
            )
            if controller_fmu is not None:
                from .ssp import write_ssp

                paths.append(write_ssp(Path(out_dir) / "ACMS.ssp", system))
            return paths

        def rescue(rec: Recorder, metrics: dict) -> int:  # a call given up: the process ends after this
            paths = written(rec, metrics)
            if tmp:
                shutil.rmtree(tmp, ignore_errors=True)
            return finished(metrics, paths)

        rec, metrics = run_cosim(
            system,
            step,
            transient,
            ordering,
            progress,
            duration,
            started,
            rescue=rescue if finished is not None else None,
            scenario=scenario,
        )
        return metrics, written(rec, metrics)
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)
