"""Speed of the coupled model, measured side by side in one run.

    python benchmarks/bench_model.py            # or: make bench
    python benchmarks/bench_model.py --quick    # fewer repetitions
    python benchmarks/bench_model.py --mujoco   # only the MuJoCo elastic-cable table (MuJoCo 3.x)
    python benchmarks/bench_model.py --shipped  # only the shipped modal plant: genalpha beside ros2
    python benchmarks/bench_model.py --shipped --speed  # only its real-time factors (no references)

Prints microseconds per ``acceleration()`` call (compiled, and the same kernel run by the
Python interpreter for the ratio), microseconds per 0.01 s plant step with each
integrator, the real-time factor, and the warm start-up cost (import + construct + first
call in a fresh process). Then, for the arm in 1 to 4 curvature modes (``arm.modes``, tendons
through the disks), the plant model's static accuracy against the Kirchhoff rod reference of
tests/rod_reference.py (tip deflection under 5 mN with the disks, bending under 2 N on
tendon 1, the base level and held) and its real-time factor at 0.01 s with each integrator
and, beside them, the tip step's first peak and static deflection (5 mN from rest, base
clamped; the bare backbone and the disks undamped as the issue's reference, the disks with the
default damping) against the FE beam of tests/beam_reference.py
(``--modes-only``: that table alone). With PyElastica installed (``pip install -e '.[bench]'``) it also
simulates the same bare backbone as a Cosserat rod on a fixed base under gravity with a
small tip load, and prints both tip deflections and the speed ratio. With MuJoCo 3.x installed
(the same extra; ``--mujoco``: that table alone) it runs the tip step on the arm as MuJoCo's
elastic cable (20 and 40 links, bare and with the disks, at the largest stable time step) and
prints its peak, static deflection and real-time factor beside the beam and the modal plant.
The shipped modal plant (``--shipped``: that table alone; 3 modes, 0.01 s steps, a 1e9 kg base as
the references' clamp, ``tests/test_genalpha.py``) with its default generalized-alpha beside
ROS2, in one run: the tip steps' first peaks against the beam, the damped tendon step against
MuJoCo's (issue #23), the undamped energy drift over 10 s, and each one's real-time factor.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time

import numpy as np

from acms_fmu import ACMSModel, ACMSParams, Actuation, IntegratorSettings, Plant, make_model

XI = np.array([0.3, -0.2, 1.0, 0.1, -0.05, 0.4, 1.1, 0.6])
XI_DOT = np.array([0.5, 0.2, -0.1, 0.3, -0.2, 0.1, 0.8, -0.5])


def per_call(fn, n: int) -> float:
    """Best of 5 repetitions of n calls, in microseconds per call."""
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def bench_model(quick: bool) -> dict:
    model = ACMSModel()
    u = model.gravity_vector(XI)
    n = 2000 if quick else 20000
    acc_us = per_call(lambda: model.acceleration(XI, XI_DOT, u), n)
    out = {"acceleration_us": acc_us, "acceleration_interpreted_us": interpreted_acceleration_us()}
    for method in ("rk4", "dopri5"):
        plant = Plant(model, XI, XI_DOT, IntegratorSettings(method))
        step_us = per_call(lambda: plant.step(0.01, u), 500 if quick else 3000)
        out[f"step_{method}_us"] = step_us
        out[f"realtime_factor_{method}"] = 0.01 / (step_us * 1e-6)
    return out


#: the world of issue 21 on: the recommended rotor lag, every drag, 3 m/s turbulence in a 5 m/s wind
WORLD = {
    "rotors.time_constant": 0.02,
    "uav.frontal_area": [0.04, 0.04, 0.12],
    "arm.drag_coefficient": 1.2,
    "rotors.drag_coefficient": 1.2e-4,
    "rotors.inflow_coefficient": 2.3e-4,
}


def bench_world(quick: bool) -> dict:
    """us per 0.01 s plant step (rk4, hover thrusts, inputs packed each step) of today's ideal
    plant in still air and of the plant with WORLD's rotor lag and drag in Dryden turbulence
    (the wind of each step made beforehand, as a run's chunk is), side by side: the two
    alternate, best of 9 rounds each (this machine's load drifts within seconds)."""
    from acms_fmu.model.wind import WindField, WindSettings

    n = 300 if quick else 2000
    wind = WindField(WindSettings(mean=(5.0, 0.0, 0.0), turbulence_intensity=3.0), 0.01).steps(0, n)
    steppers = {}
    for name, params in (("ideal", ACMSParams()), ("world", ACMSParams().replace(**WORLD))):
        model = ACMSModel(params)
        plant = Plant(model, XI, XI_DOT)
        hover = np.full(8, model.total_mass * model.gravity / (8 * math.cos(math.radians(25.0))))
        plant.step_inputs(0.01, plant.actuation.input_vector(thrusts=hover))  # compiled, rotors started

        def steps(plant=plant, hover=hover, windy=name == "world"):
            pack, step = plant.actuation.input_vector, plant.step_inputs
            for k in range(n):
                step(0.01, pack(thrusts=hover, wind=wind[k] if windy else None))

        steppers[name] = steps
    best = {name: math.inf for name in steppers}
    for _ in range(9):
        for name, steps in steppers.items():
            t0 = time.perf_counter()
            steps()
            best[name] = min(best[name], (time.perf_counter() - t0) / n * 1e6)
    return best


def interpreted_acceleration_us() -> float:
    """The same kernels run by the Python interpreter (NUMBA_DISABLE_JIT=1), us per call."""
    code = (
        "import time, numpy as np; from acms_fmu import ACMSModel; m = ACMSModel(); "
        f"xi = np.array({XI.tolist()}); xi_dot = np.array({XI_DOT.tolist()}); u = m.gravity_vector(xi); "
        "m.acceleration(xi, xi_dot, u); t0 = time.perf_counter(); "
        "[m.acceleration(xi, xi_dot, u) for _ in range(20)]; "
        "print((time.perf_counter() - t0) / 20 * 1e6)"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    r = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env)
    return float(r.stdout.strip())


def warm_startup() -> float:
    """Seconds for import + ACMSModel() + first acceleration in a fresh process (cache warm)."""
    code = (
        "import time; t0 = time.perf_counter(); import numpy as np; from acms_fmu import ACMSModel; "
        "m = ACMSModel(); m.acceleration(np.zeros(8), np.zeros(8), np.zeros(8)); "
        "print(time.perf_counter() - t0)"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)  # fills the cache
    r = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return float(r.stdout.strip())


# --- comparison with a Cosserat rod (PyElastica) -----------------------------------------

TIP_FORCE = 0.005  # N, along +x: a small lateral tip load applied at t = 0
SIM_TIME = 0.2  # s: past the first peak of the undamped step response (period about 0.26 s)
COSSERAT_DT = 1.5e-7  # s: a 0.675 mm steel rod's shear-rotation mode (2/r sqrt(G/rho) ~ 9e6 rad/s) needs it


def bare_backbone() -> ACMSParams:
    """The default backbone without disks or damping, on a practically fixed base."""
    return ACMSParams().replace(
        **{"arm.disk_count": 0, "arm.bending_damping": 0.0, "uav.mass": 1e9, "uav.inertia": [1e9, 1e9, 1e9]}
    )


def coupled_peak_deflection(params: ACMSParams) -> tuple[float, float]:
    """Peak lateral tip deflection (m) of the step response, and the wall time (s)."""
    model = ACMSModel(params)
    act = Actuation(params)
    plant = Plant(model)
    hold = np.zeros(8)
    hold[2] = model.total_mass * model.gravity  # the base carries the weight
    peak = 0.0
    t0 = time.perf_counter()
    for _ in range(int(round(SIM_TIME / 0.01))):
        u = hold + act.external_forces(plant.xi, tip_force=(TIP_FORCE, 0.0, 0.0))
        plant.step(0.01, u)
        peak = max(peak, model.tip_position(plant.xi)[0] - plant.xi[0])
    return peak, time.perf_counter() - t0


def cosserat_peak_deflection(params: ACMSParams, n_elem: int = 20) -> tuple[float, float]:
    import elastica as ea

    arm = params.arm

    class Rod(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.CallBacks):
        pass

    class TipPeak(ea.CallBackBaseClass):
        def __init__(self, store, step_skip):
            super().__init__()
            self.store = store
            self.every = step_skip

        def make_callback(self, system, time, current_step):
            if current_step % self.every == 0:
                self.store.append(float(system.position_collection[0, -1]))

    sim = Rod()
    rod = ea.CosseratRod.straight_rod(
        n_elem,
        np.zeros(3),
        np.array([0.0, 0.0, -1.0]),
        np.array([1.0, 0.0, 0.0]),
        arm.length,
        arm.backbone_radius,
        arm.density,
        youngs_modulus=arm.youngs_modulus,
        shear_modulus=arm.youngs_modulus / (2 * 1.3),
    )  # Poisson ratio 0.3
    sim.append(rod)
    sim.constrain(rod).using(ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,))
    sim.add_forcing_to(rod).using(ea.GravityForces, acc_gravity=np.array([0.0, 0.0, -params.environment.gravity]))
    sim.add_forcing_to(rod).using(
        ea.EndpointForces, start_force=np.zeros(3), end_force=np.array([TIP_FORCE, 0.0, 0.0]), ramp_up_time=1e-4
    )
    tips: list[float] = []
    sim.collect_diagnostics(rod).using(TipPeak, store=tips, step_skip=int(1e-4 / COSSERAT_DT))
    sim.finalize()
    t0 = time.perf_counter()
    ea.integrate(ea.PositionVerlet(), sim, SIM_TIME, int(round(SIM_TIME / COSSERAT_DT)), progress_bar=False)
    return max(tips), time.perf_counter() - t0


# --- curvature modes: accuracy against the rod and speed, side by side ----------------------

MODE_TIP_FORCE = (5e-3, 0.0, 0.0)  # N along +X, the tip step
MODE_TENSIONS = (2.0, 0.0, 0.0)  # N on tendon 1


def static_arm(model, act, inp, guess: float):
    """The arm's coordinates at rest with the base level and held, G(xi)[arm] = Q(xi)[arm],
    from the first mode bent by ``guess`` rad."""
    from scipy.optimize import root

    def residual(q):
        xi = np.concatenate([np.zeros(6), q])
        return (model.gravity_vector(xi) - act.forces(xi, inp))[6:] / model.params.arm.bending_stiffness

    start = np.zeros(model.n_coordinates - 6)
    start[0] = guess
    sol = root(residual, start, tol=1e-13)
    if not sol.success:
        raise RuntimeError(sol.message)
    return np.concatenate([np.zeros(6), sol.x])


def mode_accuracy(params: ACMSParams) -> tuple[float, float]:
    """(tip deflection (m) under MODE_TIP_FORCE, bending angle (rad) under MODE_TENSIONS)."""
    model = make_model(params)
    act = Plant(model).actuation
    tip = model.tip_position(static_arm(model, act, act.input_vector(tip_force=MODE_TIP_FORCE), 0.0))[0]
    xi = static_arm(model, act, act.input_vector(tensions=MODE_TENSIONS), 0.3)
    return tip, model.bending_angle(xi) if model.modal else math.hypot(xi[6], xi[7])


def hovering_plant(params: ACMSParams, method: str):
    """(plant, hover thrusts, snapshot) of the plant by method after one 0.01 s step hovering
    with MODE_TENSIONS on the tendons."""
    model = make_model(params)
    plant = Plant(model, integrator=IntegratorSettings(method))
    hover = np.full(
        params.rotors.count,
        model.total_mass * model.gravity / (params.rotors.count * math.cos(math.radians(params.rotors.cant_deg))),
    )
    plant.step(0.01, thrusts=hover, tensions=MODE_TENSIONS)
    return plant, hover, plant.snapshot()


def mode_speed(params: ACMSParams, method: str, quick: bool) -> tuple[float, float]:
    """(real-time factor, internal step in s) of the plant at 0.01 s, hovering with 2 N on tendon 1."""
    plant, hover, snap = hovering_plant(params, method)

    def step():  # within the first second: uncontrolled, the vehicle later tips over
        if plant.time > 1.0:
            plant.restore(snap)
        plant.step(0.01, thrusts=hover, tensions=MODE_TENSIONS)

    us = per_call(step, 50 if quick else 300)
    plant.restore(snap)
    return 0.01 / (us * 1e-6), plant.max_step


STEP_ELEMENTS = 160  # beam elements of the tip-step reference (converged to 1e-5 at 40)


def tip_step_cases(params: ACMSParams) -> dict:
    """The tip-step cases of a row's arm: the bare backbone undamped (the issue's reference
    case), the 8 disks undamped, and the default arm with its Kelvin-Voigt damping. The
    routing is irrelevant to a tip load; the bare backbone has no disks to route through."""
    undamped = params.replace(**{"arm.bending_damping": 0.0})
    return {
        "bare undamped": undamped.replace(**{"arm.disk_count": 0, "arm.routing": "continuous"}),
        "disks undamped": undamped,
        "disks damped": params,
    }


def tip_step_reference(base: ACMSParams) -> dict:
    """case -> (first peak (m), static (m), fundamental period (s)) of the FE beam."""
    from beam_reference import HangingBeam
    from test_tip_step import TIP_STEP

    out = {}
    for case, params in tip_step_cases(base).items():
        r = HangingBeam.from_params(params, disks=params.arm.disk_count > 0).step_response(TIP_STEP, STEP_ELEMENTS)
        period = 1.0 / r.frequencies[0]
        out[case] = (r.peak(period)[0], r.static, period)
    return out


def tip_step_row(params: ACMSParams, reference: dict) -> str:
    """The modal arm's first peaks (and statics, bare and disks) beside the reference's ratios."""
    from test_tip_step import modal_static, modal_tip_step

    modes = params.arm.modes
    cells = []
    for case, p in tip_step_cases(params).items():
        peak_ref, static_ref, period = reference[case]
        peak = modal_tip_step(p, modes, period)[1].max()
        cells.append(f"{peak * 1e3:.3f} ({peak / peak_ref:.4f})")
    for case in ("bare undamped", "disks undamped"):
        static = modal_static(tip_step_cases(params)[case], modes)
        cells.append(f"{static * 1e3:.4f} ({static / reference[case][1]:.4f})")
    return "  ".join(cells)


def bench_modes(quick: bool) -> None:
    import pathlib

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
    from rod_reference import RodArm, solve_rod

    base = ACMSParams()
    g = (0.0, 0.0, -base.environment.gravity)
    rod = RodArm.from_params(base)
    ref_tip = solve_rod(rod, gravity=g, tip_force=MODE_TIP_FORCE).tip_displacement[0]
    ref_bend = solve_rod(rod, gravity=g, tensions=MODE_TENSIONS).bending_angle
    step_ref = tip_step_reference(base)
    print(
        f"arm in curvature modes (plant model: 16 pieces, bodies lumped at their ends), base level and held; "
        f"rod reference: tip {ref_tip * 1e3:.4f} mm under {MODE_TIP_FORCE[0] * 1e3:g} mN, "
        f"bending {ref_bend:.5f} rad under {MODE_TENSIONS[0]:g} N on tendon 1"
    )
    print(
        f"  tip step ({MODE_TIP_FORCE[0] * 1e3:g} mN from rest, base clamped, gravity; ModalArm, 32 pieces, Radau; "
        f"peak = first maximum) against a {STEP_ELEMENTS}-element beam about the hanging arm "
        "(tests/beam_reference.py):"
    )
    print(
        "    reference: peak mm bare undamped / disks undamped / disks damped; static mm bare / disks: "
        + "  ".join(f"{step_ref[c][0] * 1e3:.3f}" for c in step_ref)
        + "  "
        + "  ".join(f"{step_ref[c][1] * 1e3:.4f}" for c in ("bare undamped", "disks undamped"))
    )
    print(
        "  model                      tip mm (ratio)      bending rad (ratio) | real-time factor at 0.01 s "
        "(internal step)"
    )
    print("    tip step: peak mm (ratio) bare undamped, disks undamped, disks damped; static mm (ratio) bare, disks")
    rows = [("1 section, continuous (paper)", base, ("rk4",))]
    rows += [
        (
            f"{m} mode{'s' if m > 1 else ''}, disks",
            base.replace(**{"arm.modes": m, "arm.routing": "disks"}),
            ("genalpha", "ros2", "rk4"),
        )
        for m in (1, 2, 3, 4)
    ]
    for label, params, methods in rows:
        tip, bend = mode_accuracy(params)
        speeds = []
        for method in methods:
            rtf, h = mode_speed(params, method, quick)
            speeds.append(f"{method} {rtf:6.0f} ({h * 1e3:.2g} ms)")
        print(
            f"  {label:<28} {tip * 1e3:.4f} ({tip / ref_tip:.4f})   {bend:.5f} ({bend / ref_bend:.4f})  | "
            + ", ".join(speeds),
            flush=True,
        )
        print(f"    tip step: {tip_step_row(params, step_ref)}", flush=True)


def bench_shipped(quick: bool) -> None:
    """The shipped 3-mode plant at 0.01 s, genalpha (its default) beside ros2 (the former one)."""
    import pathlib

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
    from beam_reference import HangingBeam
    from test_genalpha import (
        ELEMENTS,
        MUJOCO_TENDON_PEAK,
        THREE,
        TIP_STEP,
        UNDAMPED,
        clamped_plant,
        hold,
        tip_step_peak,
    )

    disks = THREE.replace(**{"arm.routing": "disks"})
    methods = ("genalpha", "ros2")
    print(
        "shipped modal plant, 3 modes, 0.01 s steps, base of 1e9 kg held (tests/test_genalpha.py): "
        "error against the reference, and the plant's real-time factor (hovering, 2 N on tendon 1)"
    )
    print("  case                                 reference            " + "  ".join(f"{m:>10}" for m in methods))
    for label, params, has_disks in (
        ("bare tip step, first peak", UNDAMPED.replace(**{"arm.disk_count": 0}), False),
        ("disks tip step, first peak", UNDAMPED, True),
    ):
        beam = HangingBeam.from_params(params, disks=has_disks, damped=False).step_response(TIP_STEP, ELEMENTS)
        period = 1.0 / beam.frequencies[0]
        ref = beam.peak(period)[0]
        cells = [f"{tip_step_peak(params, period, method=m) / ref - 1:+10.2%}" for m in methods]
        print(f"  {label:<36} beam {ref * 1e3:.3f} mm      " + "  ".join(cells), flush=True)
    cells = []
    for m in methods:
        plant = clamped_plant(disks, method=m)
        peak = max(
            plant.model.bending_angle(plant.step(0.01, force=hold(plant), tensions=(1.0, 0.0, 0.0))[:12])
            for _ in range(35)
        )
        cells.append(f"{peak / MUJOCO_TENDON_PEAK - 1:+10.2%}")
    print(f"  {'damped 1 N tendon step, peak':<36} MuJoCo {MUJOCO_TENDON_PEAK} rad " + "  ".join(cells), flush=True)
    speeds = shipped_speeds(disks, quick)
    print(
        f"  {'real-time factor (internal step)':<36} {'':<20} "
        + "  ".join(f"{speeds[m][0]:6.0f} ({speeds[m][1] * 1e3:.2g} ms)" for m in methods),
        flush=True,
    )
    one = speeds["one section"][0]
    print(
        f"  one run, the plants alternating (best of {SHIPPED_ROUNDS} rounds each; a loaded machine shifts all "
        f"alike): the paper's one-section plant (rk4) {one:.0f}; genalpha / ros2 "
        f"{speeds['genalpha'][0] / speeds['ros2'][0]:.2f}, genalpha / one section {speeds['genalpha'][0] / one:.2f}, "
        f"ros2 / one section {speeds['ros2'][0] / one:.2f}",
        flush=True,
    )


#: rounds of the shipped plants' speed, each plant timed in turn in every round (bench_world's way)
SHIPPED_ROUNDS = 9


def shipped_speeds(modal: ACMSParams, quick: bool) -> dict:
    """name -> (real-time factor, internal step s, real-time factor in CPU time) at 0.01 s steps,
    hovering with 2 N on tendon 1 (``mode_speed``'s flight), of the modal plant by genalpha and
    by ros2 and of the paper's one-section plant (rk4, continuous routing), measured alternately
    in SHIPPED_ROUNDS rounds (the best of each): the machine's load drifts within seconds and
    shifts all of them; the process's CPU time (``time.process_time``) less."""
    n = 50 if quick else 200
    steppers = {}
    for name, params, method in (
        ("genalpha", modal, "genalpha"),
        ("ros2", modal, "ros2"),
        ("one section", ACMSParams(), "rk4"),
    ):
        plant, hover, snap = hovering_plant(params, method)

        def steps(plant=plant, hover=hover, snap=snap):
            plant.restore(snap)  # within the first second: uncontrolled, the vehicle later tips over
            for _ in range(n):
                plant.step(0.01, thrusts=hover, tensions=MODE_TENSIONS)

        steppers[name] = (steps, plant.max_step)
    best = {name: math.inf for name in steppers}
    cpu = {name: math.inf for name in steppers}
    for _ in range(SHIPPED_ROUNDS):
        for name, (steps, _) in steppers.items():
            t0, c0 = time.perf_counter(), time.process_time()
            steps()
            best[name] = min(best[name], (time.perf_counter() - t0) / n)
            cpu[name] = min(cpu[name], (time.process_time() - c0) / n)
    return {name: (0.01 / best[name], steppers[name][1], 0.01 / cpu[name]) for name in steppers}


def bench_shipped_speed(quick: bool) -> None:
    """The real-time factors alone of ``bench_shipped`` (no references computed)."""
    speeds = shipped_speeds(ACMSParams().replace(**{"arm.modes": 3, "arm.routing": "disks"}), quick)
    one = speeds["one section"][0]
    one_cpu = speeds["one section"][2]
    print(
        f"real-time factor at 0.01 s, hovering with 2 N on tendon 1, the plants alternating (best of "
        f"{SHIPPED_ROUNDS} rounds each; wall time, and CPU time)"
    )
    for name, (rtf, h, rtf_cpu) in speeds.items():
        print(
            f"  {name:<12} {rtf:7.0f} wall, {rtf_cpu:7.0f} CPU  (internal step {h * 1e3:.2g} ms; "
            f"{rtf / one:.2f} / {rtf_cpu / one_cpu:.2f} of the one section's)"
        )
    print(
        f"  genalpha / ros2 {speeds['genalpha'][0] / speeds['ros2'][0]:.2f} wall, "
        f"{speeds['genalpha'][2] / speeds['ros2'][2]:.2f} CPU",
        flush=True,
    )


def bench_cosserat() -> None:
    try:
        import elastica  # noqa: F401
    except ImportError:
        print("PyElastica not installed (pip install -e '.[bench]'): Cosserat comparison skipped")
        return
    params = bare_backbone()
    arm = params.arm
    static = TIP_FORCE * arm.length**3 / (3 * arm.youngs_modulus * arm.second_moment)
    ours, our_wall = coupled_peak_deflection(params)
    print(
        f"bare backbone, fixed base, gravity, undamped step of {TIP_FORCE * 1e3:g} mN at the tip, "
        f"{SIM_TIME:g} s simulated (Cosserat run takes a minute)",
        flush=True,
    )
    theirs, their_wall = cosserat_peak_deflection(params)
    print(
        f"  coupled model (constant curvature, RK4 0.01 s):  peak tip deflection {ours * 1e3:6.2f} mm   "
        f"wall {our_wall:8.3f} s"
    )
    print(
        f"  Cosserat rod (PyElastica, 20 elements, dt {COSSERAT_DT:.1e} s): peak {theirs * 1e3:6.2f} mm   "
        f"wall {their_wall:8.3f} s"
    )
    print(f"  (linear cantilever: static {static * 1e3:.2f} mm, undamped step peak {2 * static * 1e3:.2f} mm)")
    print(
        f"  speed ratio Cosserat / coupled: x{their_wall / our_wall:.0f} "
        f"(the paper claims x10 against its Cosserat predecessor)"
    )


# --- comparison with MuJoCo's elastic cable ----------------------------------------------

#: (links, clamp) of the cable runs: the first link welded at the base (the arm too stiff) and
#: straddling it (``mujoco_cable_arm``)
MUJOCO_RUNS = ((20, "weld"), (20, "half"), (40, "half"))
# s, tried from the largest down, the first stable one reported: the stiff, light links
# (12.5 .. 25 mm of a 1.35 mm steel wire) need a few microseconds
MUJOCO_STEPS = (1e-4, 5e-5, 2e-5, 1e-5, 5e-6, 2e-6, 1e-6)
MUJOCO_TIME = 1.0  # s simulated
MUJOCO_SAMPLE = 1e-3  # s between tip samples (the peak's sampling error is below 1e-4 at a 0.26 s period)
POISSON_RATIO = 0.3  # spring steel: the twist modulus G = E / (2 (1 + nu))


def mujoco_cable_arm(params: ACMSParams, links: int, dt: float, clamp: str = "half"):
    """(model, data, tip body id, tip offset (m) along the tip body's x) of the arm as a MuJoCo
    elastic cable (the ``mujoco.elasticity.cable`` plugin of MuJoCo 3.x): ``links`` cylinders
    of the backbone's radius and density hanging along -z from a base, bending modulus
    elastic_factor E, twist modulus G, gravity, contacts off; the disks (if any) as thin
    cylinders of their mass and radius at s_j = j l / n, in the link holding s_j. The cable's
    first link is welded to the base (initial="none": no joint); with clamp "weld" it starts
    at the arm's base, so that its first hinge is a whole link down the arm (the arm too stiff:
    -7 % at 20 links, issue #23); with "half" the cable starts half a link above the base
    (links of l / (links - 1/2)), so that the welded link straddles the clamp and the first
    hinge is half a link down, as a discretized rod's first node is."""
    import mujoco

    arm = params.arm
    if clamp not in ("half", "weld"):
        raise ValueError(f"clamp {clamp!r}: 'half' or 'weld'")
    above = 0.5 if clamp == "half" else 0.0  # links of cable above the clamp
    dl = arm.length / (links - above)
    # a base body turned +90 deg about y points the cable's x axis down; initial="none" gives the
    # first link no joint (clamped), the plugin's hinges sit at the interior vertices
    xml = f"""<mujoco>
  <option timestep="{dt}" gravity="0 0 {-params.environment.gravity}"><flag contact="disable"/></option>
  <extension><plugin plugin="mujoco.elasticity.cable"/></extension>
  <worldbody><body name="base" pos="0 0 {above * dl}" quat="{math.sqrt(0.5)} 0 {math.sqrt(0.5)} 0">
    <composite type="cable" prefix="c" count="{links + 1} 1 1" curve="s" size="{links * dl}" initial="none">
      <plugin plugin="mujoco.elasticity.cable">
        <config key="bend" value="{arm.elastic_factor * arm.youngs_modulus}"/>
        <config key="twist" value="{arm.youngs_modulus / (2 * (1 + POISSON_RATIO))}"/>
        <config key="vmax" value="0"/>
      </plugin>
      <geom type="cylinder" size="{arm.backbone_radius}" density="{arm.density}"/>
    </composite>
  </body></worldbody>
</mujoco>"""
    spec = mujoco.MjSpec.from_string(xml)
    names = ["cB_first"] + [f"cB_{k}" for k in range(1, links - 1)] + ["cB_last"]
    for j in range(1, arm.disk_count + 1):
        s = j * arm.length / arm.disk_count + above * dl  # along the cable
        k = min(int(s / dl + 1e-9), links - 1)  # the link starting at or before s_j (1e-9: rounding)
        spec.body(names[k]).add_geom(  # a thin disk: transverse inertia m r^2 / 4 as in the beam
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[arm.disk_radius, 1e-4, 0],
            pos=[s - k * dl, 0, 0],
            quat=[math.sqrt(0.5), 0, math.sqrt(0.5), 0],
            mass=arm.disk_mass,
        )
    model = spec.compile()
    return model, mujoco.MjData(model), model.body("cB_last").id, dl


def mujoco_tip_step(
    params: ACMSParams, links: int, dt: float, clamp: str = "half"
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """(times (s), tip x (m), wall time (s)) of the tip step (MODE_TIP_FORCE in world x from
    rest, t = 0 .. MUJOCO_TIME), or None when the run diverges. The force goes on the tip body
    via xfrc_applied, with the moment that puts it at the tip point (xfrc_applied acts at the
    body's centre of mass), refreshed at every sample."""
    import mujoco

    model, data, tip, offset = mujoco_cable_arm(params, links, dt, clamp)
    force = np.array(MODE_TIP_FORCE)
    per_sample = max(int(round(MUJOCO_SAMPLE / dt)), 1)
    samples = int(round(MUJOCO_TIME / (per_sample * dt)))
    times, tips = np.zeros(samples + 1), np.zeros(samples + 1)
    mujoco.mj_forward(model, data)
    t0 = time.perf_counter()
    for i in range(samples + 1):
        point = data.xpos[tip] + offset * data.xmat[tip].reshape(3, 3)[:, 0]  # the tip vertex
        times[i], tips[i] = data.time, point[0]
        if i == samples:
            break
        data.xfrc_applied[tip, :3] = force
        data.xfrc_applied[tip, 3:] = np.cross(point - data.xipos[tip], force)
        mujoco.mj_step(model, data, per_sample)
        # MuJoCo resets the state when an acceleration is bad and counts a warning
        diverged = data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0
        if diverged or not np.all(np.isfinite(data.qpos)) or abs(point[0]) > 0.1:  # 10 x the peak
            return None
    return times, tips, time.perf_counter() - t0


def bench_mujoco(quick: bool) -> None:
    import pathlib

    try:
        import mujoco
    except ImportError:
        print("MuJoCo not installed (pip install -e '.[bench]'): elastic-cable comparison skipped")
        return
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
    base = ACMSParams()
    reference = tip_step_reference(base)
    modal = base.replace(**{"arm.modes": 3, "arm.routing": "disks"})
    from test_genalpha import tip_step_peak
    from test_tip_step import modal_static, modal_tip_step

    plant_rtf, plant_h = mode_speed(modal, "genalpha", quick)
    cases = {"bare": tip_step_cases(base)["bare undamped"], "disks": tip_step_cases(modal)["disks undamped"]}
    mujoco.set_mju_user_warning(lambda _message: None)  # divergence is detected from data.warning
    print(
        f"MuJoCo {mujoco.__version__} elastic cable (plugin mujoco.elasticity.cable; no material damping, so "
        "against the beam's undamped case), its first link welded (clamp weld: at the base; half: straddling "
        "it, the first hinge half a link down), gravity, "
        f"{MODE_TIP_FORCE[0] * 1e3:g} mN world-x tip force from rest, {MUJOCO_TIME:g} s, Euler; "
        "peak = maximum within the beam's first period, static = mean over the last 2 periods"
    )
    print(
        "  case   model                  step s (larger diverges)  peak mm (ratio)   static mm (ratio)  "
        "real-time factor  plant RTF / this RTF (the plant: 3 modes, disks, hovering, measured in this run)"
    )
    for case, params in cases.items():
        peak_ref, static_ref, period = reference[f"{case} undamped"]
        print(
            f"  {case:<6} beam, {STEP_ELEMENTS} elements        {'':<24}  {peak_ref * 1e3:6.3f}            "
            f"{static_ref * 1e3:6.4f}"
        )
        peak, static = modal_tip_step(params, 3, period)[1].max(), modal_static(params, 3)
        print(
            f"  {case:<6} modal, 3 modes (ModalArm) {'':<24}  {peak * 1e3:6.3f} ({peak / peak_ref:.4f})   "
            f"{static * 1e3:6.4f} ({static / static_ref:.4f})",
            flush=True,
        )
        shipped = tip_step_peak(params.replace(**{"arm.modes": 3}), period)  # the plant at 0.01 s, 1e9 kg base
        print(
            f"  {case:<6} shipped plant, 3 modes     {'0.01 (genalpha)':<24}  {shipped * 1e3:6.3f} "
            f"({shipped / peak_ref:.4f})                      {plant_rtf:8.3g} (with disks, hovering, "
            f"{plant_h * 1e3:.2g} ms sub-steps)",
            flush=True,
        )
        for links, clamp in MUJOCO_RUNS:
            unstable = []
            for dt in MUJOCO_STEPS:
                run = mujoco_tip_step(params, links, dt, clamp)
                if run is not None:
                    break
                unstable.append(dt)
            if run is None:
                print(f"  {case:<6} MuJoCo cable, {links} links, {clamp}: diverges at every step tried", flush=True)
                continue
            t, x, wall = run
            peak = x[t <= period].max()
            static = x[t >= t[-1] - 2 * period].mean()
            rtf = MUJOCO_TIME / wall
            step = f"{dt:g} ({unstable[-1]:g} diverges)" if unstable else f"{dt:g}"
            print(
                f"  {case:<6} MuJoCo, {links} links, {clamp:<5}  {step:<24}  "
                f"{peak * 1e3:6.3f} ({peak / peak_ref:.4f})   {static * 1e3:6.4f} ({static / static_ref:.4f})   "
                f"{rtf:8.3g}          {plant_rtf / rtf:8.0f}",
                flush=True,
            )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--modes-only", action="store_true", help="only the curvature-mode table")
    ap.add_argument("--mujoco", action="store_true", help="only the MuJoCo elastic-cable comparison")
    ap.add_argument("--shipped", action="store_true", help="only the shipped modal plant, genalpha beside ros2")
    ap.add_argument("--speed", action="store_true", help="with --shipped: only the real-time factors")
    args = ap.parse_args(argv)
    if args.modes_only:
        bench_modes(args.quick)
        return 0
    if args.mujoco:
        bench_mujoco(args.quick)
        return 0
    if args.shipped and args.speed:
        bench_shipped_speed(args.quick)
        return 0
    if args.shipped:
        bench_shipped(args.quick)
        return 0

    r = bench_model(args.quick)
    print("coupled ACMS model (8 quadrature nodes, 8 disks), one process, best of 5")
    print(
        f"  acceleration():                 {r['acceleration_us']:9.2f} us/call   "
        f"(same code interpreted, NUMBA_DISABLE_JIT=1: "
        f"{r['acceleration_interpreted_us']:.0f} us, x{r['acceleration_interpreted_us'] / r['acceleration_us']:.0f})"
    )
    for method in ("rk4", "dopri5"):
        print(
            f"  0.01 s plant step, {method:<7}      {r[f'step_{method}_us']:9.2f} us/step  "
            f"real-time factor {r[f'realtime_factor_{method}']:8.0f}"
        )
    print("  paper's MATLAB code:                               real-time factor      0.5")
    w = bench_world(args.quick)
    print(
        f"  0.01 s plant step, rk4, packed:  ideal rotors, still air {w['ideal']:7.2f} us (real-time factor "
        f"{1e4 / w['ideal']:.0f}); rotor lag 20 ms, drag, 3 m/s Dryden {w['world']:7.2f} us "
        f"({1e4 / w['world']:.0f}): {w['ideal'] / w['world']:.0%} of the ideal's real-time factor"
    )
    print(f"  warm start-up (import + model + first call): {warm_startup():.2f} s")
    bench_modes(args.quick)
    bench_shipped(args.quick)
    bench_cosserat()
    bench_mujoco(args.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())
