"""Accuracy per coordinate and cost of the modal arm (acms_fmu/model/arm_modes.py), 1..4 modes.

    python benchmarks/bench_arm_modes.py            # pieces 16 and 32
    python benchmarks/bench_arm_modes.py --quick    # fewer repetitions

For each number of modes and of pieces: the static tip deflection under 5 mN (8 disks and
bare backbone) and the 2 N tendon-1 bending (routed through the disks), as ratios to the
Kirchhoff rod reference of tests/rod_reference.py; and microseconds per evaluation of the
backbone kinematics with Jacobians at every gravity body (the compiled chain), of the
gravity vector, the routed tendon forces and the fixed-base acceleration (B, C, G summed in
one compiled pass, then solved: the arm's whole state derivative), through the Python API.
Today's CC model's gravity_vector (a whole dynamics_terms call) is timed in the same run.

For the design choice it also solves the same cases with the alternative basis, n piecewise
constant-curvature sections of equal length (coordinates: each section's bending vector
scaled as the CC chart's, u_j; stiffness k_el / n each), which has as many coordinates as
n Legendre modes.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from acms_fmu import ACMSModel, ACMSParams
from acms_fmu.model import arm_modes

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from rod_reference import RodArm, solve_rod  # noqa: E402

from bench_model import per_call  # noqa: E402  (this folder is on the path of a script run from it)

PARAMS = ACMSParams()
BARE = PARAMS.replace(**{"arm.disk_count": 0})  # the backbone without disks
GRAVITY = (0.0, 0.0, -PARAMS.environment.gravity)
TIP_STEP = (5e-3, 0.0, 0.0)
TENDON_PULL = (2.0, 0.0, 0.0)


def sections_arm(params: ACMSParams, sections: int, pieces: int) -> arm_modes.ModalArm:
    """The arm with piecewise constant curvature on ``sections`` equal sections instead of
    Legendre modes: the same chain, with the pieces' bending given by their section's u_j."""
    arm = arm_modes.ModalArm(params, sections, pieces=pieces)
    mid = 0.5 * (arm.bounds[1:] + arm.bounds[:-1])
    section = np.minimum((mid / arm.length * sections).astype(int), sections - 1)
    arm.coef = np.zeros((mid.size, sections))
    arm.coef[np.arange(mid.size), section] = arm.piece_lengths / arm.length
    arm.stiffness_matrix = np.eye(2 * sections) * arm.k_el / sections
    return arm


def static_ratios(arm, bare, reference):
    """(tip with disks, tip bare, tendon bending) over the rod reference's."""
    return (
        arm.tip_position(arm.static_equilibrium(GRAVITY, tip_force=TIP_STEP))[0] / reference[0],
        bare.tip_position(bare.static_equilibrium(GRAVITY, tip_force=TIP_STEP))[0] / reference[1],
        arm.bending_angle(arm.static_equilibrium(GRAVITY, tensions=TENDON_PULL)) / reference[2],
    )


def linear_dynamics(arm: arm_modes.ModalArm):
    """Natural frequencies (Hz, one per mode: x and y are alike) of the hanging arm and the
    largest |eigenvalue| (1/s) with its Kelvin-Voigt damping, linearised at the straight arm."""
    n = arm.n_coordinates
    q = np.zeros(n)
    B = arm.mass_matrix(q)
    eps = 1e-7
    K = np.array(
        [
            (arm.gravity_vector(q + eps * e, GRAVITY) - arm.gravity_vector(q - eps * e, GRAVITY)) / (2 * eps)
            for e in np.eye(n)
        ]
    ).T
    omega = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(B, K)).real))
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(B, K), -np.linalg.solve(B, arm.damping_matrix)]])
    return omega[::2] / (2 * math.pi), float(np.abs(np.linalg.eigvals(A)).max())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--pieces", type=int, nargs="+", default=[16, 32], help="piece counts (default 16 32)")
    args = parser.parse_args(argv)
    n = 300 if args.quick else 3000
    bare_rod, rod = RodArm.from_params(PARAMS, disks=False), RodArm.from_params(PARAMS)
    reference = (
        solve_rod(rod, gravity=GRAVITY, tip_force=TIP_STEP).tip_displacement[0],
        solve_rod(bare_rod, gravity=GRAVITY, tip_force=TIP_STEP).tip_displacement[0],
        solve_rod(rod, gravity=GRAVITY, tensions=TENDON_PULL).bending_angle,
    )
    cc = ACMSModel(PARAMS)
    xi = np.zeros(8)
    xi[6:8] = (0.3, 0.1)
    cc.gravity_vector(xi)
    cc_us = per_call(lambda: cc.gravity_vector(xi), n)
    print(
        f"rod reference: tip {reference[0] * 1e3:.4f} mm (disks), {reference[1] * 1e3:.4f} mm (bare), "
        f"tendon {reference[2]:.5f} rad"
    )
    print(f"CC model gravity_vector (whole dynamics_terms, 8x8): {cc_us:.1f} us")
    print("pieces modes coords | tip disks  tip bare   tendon  | chain us  gravity us  tendons us  acceleration us")
    for pieces in args.pieces:
        for modes in (1, 2, 3, 4):
            arm = arm_modes.ModalArm(PARAMS, modes, pieces=pieces)
            bare = arm_modes.ModalArm(BARE, modes, pieces=pieces)
            ratios = static_ratios(arm, bare, reference)
            q = np.full(2 * modes, 0.1)
            chain = per_call(
                lambda: arm_modes.arm_chain(q, q, arm.coef, arm.piece_lengths, arm._body_seg, arm._body_sigma, 0.0), n
            )
            gravity = per_call(lambda: arm.gravity_vector(q, GRAVITY), n)
            tendons = per_call(lambda: arm.tendon_forces(q, TENDON_PULL), n)
            qd = np.full(2 * modes, 0.5)
            acceleration = per_call(lambda: arm.acceleration(q, qd, GRAVITY), n)
            print(
                f"{pieces:6d} {modes:5d} {2 * modes:6d} | {ratios[0]:.5f}    {ratios[1]:.5f}    {ratios[2]:.5f} "
                f"| {chain:8.1f}  {gravity:10.1f}  {tendons:10.1f}  {acceleration:15.1f}"
            )
    print("linearised at the straight arm (8 disks, default pieces); RK4 is stable for |lambda| dt < 2.8")
    for modes in (1, 2, 3, 4):
        freqs, fastest = linear_dynamics(arm_modes.ModalArm(PARAMS, modes))
        print(
            f"  {modes} modes: frequencies {', '.join(f'{x:.2f}' for x in freqs)} Hz; damped |lambda|max "
            f"{fastest:.0f} 1/s, x 0.01 s = {fastest * 0.01:.2f}; undamped top x 0.01 s = "
            f"{2 * math.pi * freqs[-1] * 0.01:.2f}"
        )
    pieces = 48  # a multiple of 1..4 sections and of the 8 disks: sections end on pieces' ends
    print(f"alternative: piecewise constant sections ({pieces} pieces), as many coordinates as the modes")
    print("sections coords | tip disks  tip bare   tendon")
    for sections in (1, 2, 3, 4):
        ratios = static_ratios(sections_arm(PARAMS, sections, pieces), sections_arm(BARE, sections, pieces), reference)
        print(f"{sections:8d} {2 * sections:6d} | {ratios[0]:.5f}    {ratios[1]:.5f}    {ratios[2]:.5f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
