"""The plant's real-time factor with the tip in contact, beside the same plant without surfaces
(issue 22: >= 100 at 3 modes is the target), measured side by side in one run.

    python benchmarks/bench_contact.py            # 1 and 3 modes, best of 9 alternating rounds
    python benchmarks/bench_contact.py --quick    # fewer steps per round

Each case holds the vehicle (a base of 1e5 kg at 2 m, held by a world force equal to its weight, so the state stays
put over every round) with the arm bent toward a wall it presses with about 1 N (wall-push's force; the
tendon's statics of the one section, so the modal arm's force differs a little) and steps the plant by 0.01 s (the control step) with that
held input, the default integrator (rk4 for one section, capped at ``plant.CONTACT_MAX_STEP``
with surfaces; genalpha for modes, the contact in its Newton iterations at the arm's
sub-steps). "off" is the same plant and state with no surface. The two alternate, best round
each: this machine's load drifts within seconds. Real-time factors in wall time and, beside
them, in the process's CPU time (``time.process_time``: less moved by other processes).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from acms_fmu import ACMSParams, Plant, make_model
from acms_fmu.model.plant import CONTACT_MAX_STEP

STEP = 0.01  # s, the control step
#: the wall's face at x = WALL_X (solid beyond): the arm's tip at q1 = 1.5 reaches x = 0.31 m
BEND, WALL_X = 1.5, 0.305
PUSH = 1.0  # N, the tip's push on the wall (wall-push's setpoint)


def plant_case(modes: int, wall: bool):
    """(plant, held input) of the pressed (or free) arm on a clamped base, settled."""
    data = {"uav": {"mass": 1e5, "inertia": [1e5, 1e5, 1e5]}, "arm": {"modes": modes}, "tendons": {"max_tension": 1e6}}
    if modes > 1:
        data["arm"]["routing"] = "disks"
    if wall:
        data["contact"] = {
            "surfaces": [{"kind": "plane", "center": [WALL_X, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0]}],
            "slip_speed": 0.05,
        }
    model = make_model(ACMSParams.from_dict(data))
    n = model.n_coordinates
    xi = np.zeros(n)
    xi[2], xi[6] = 2.0, BEND
    plant = Plant(model, xi)
    act = plant.actuation
    weight = model.total_mass * model.gravity
    # the base held by a world force; tendon 1 holds the arm's statics at BEND and pushes PUSH
    # through the one section's tip Jacobian (dx_tip/dux, a central difference)
    section = make_model(ACMSParams())
    bent = np.r_[0.0, 0.0, 2.0, 0.0, 0.0, 0.0, BEND, 0.0]
    h = np.eye(8)[6] * 1e-6
    lever = (section.tip_position(bent + h)[0] - section.tip_position(bent - h)[0]) / 2e-6
    tension = (section.gravity_vector(bent)[6] + PUSH * lever) / model.params.tendons.offset
    inp = act.input_vector(force=(0.0, 0.0, weight), tensions=(tension, 0.0, 0.0))
    for _ in range(200):  # settle: the arm on the wall (or at rest in the air)
        plant.step_inputs(STEP, inp)
    return plant, inp


def bench(quick: bool) -> None:
    n = 100 if quick else 500
    print(
        f"plant real-time factor, {STEP:g} s steps, tip pressed on a wall vs no surface "
        f"(rk4's contact step cap {CONTACT_MAX_STEP:g} s; best of 9 alternating rounds of {n} steps; "
        "wall time, CPU time in brackets)"
    )
    print(f"  {'arm':<22} {'integrator':<10} {'contact force':>13} {'RTF contact':>16} {'RTF off':>14} {'ratio':>7}")
    for modes in (1, 3):
        cases = {wall: plant_case(modes, wall) for wall in (True, False)}
        best = {wall: math.inf for wall in cases}
        cpu = {wall: math.inf for wall in cases}
        for _ in range(9):
            for wall, (plant, inp) in cases.items():
                t0, c0 = time.perf_counter(), time.process_time()
                for _ in range(n):
                    plant.step_inputs(STEP, inp)
                best[wall] = min(best[wall], (time.perf_counter() - t0) / n)
                cpu[wall] = min(cpu[wall], (time.process_time() - c0) / n)
        plant = cases[True][0]
        m = plant.model.n_coordinates
        force = np.linalg.norm(plant.model.contact(plant.state[:m], plant.state[m : 2 * m])[1][:3])
        rtf = {wall: STEP / best[wall] for wall in best}
        rtf_cpu = {wall: STEP / cpu[wall] for wall in cpu}
        label = "one section" if modes == 1 else f"{modes} modes, disks"
        print(
            f"  {label:<22} {plant.integrator.method:<10} {force:>11.3f} N {rtf[True]:>9.0f} ({rtf_cpu[True]:>4.0f}) "
            f"{rtf[False]:>7.0f} ({rtf_cpu[False]:>4.0f}) {rtf[True] / rtf[False]:>7.2f}"
        )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps per round")
    bench(ap.parse_args(argv).quick)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
