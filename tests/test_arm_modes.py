"""The arm in modal coordinates (acms_fmu/model/arm_modes.py) against its own definitions,
today's constant-curvature (CC) section, and the Kirchhoff rod reference (tests/rod_reference.py).

Findings (default arm, 32 pieces; rod reference: 4.858 mm with disks, 5.867 mm bare, 0.3853 rad):

    modes   tip, 8 disks   tip, bare    tendon 1 at 2 N (disks routing)
    1       3.897 mm       4.474 mm     0.3809 rad  (continuous: 0.3748 = today's CC)
    2       4.8552         5.8644       0.38521
    3       4.8553         5.8645       0.38521
    4       4.8561         5.8645       0.38525

Two modes (a linear curvature) already remove the CC section's 20-24 % stiffness; what is
left (-0.05 %) is mostly the pieces' second-order error (-0.02 % at 128 pieces).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import eigh

from acms_fmu import ACMSModel, ACMSParams
from acms_fmu.model.actuation import tendon_matrix
from acms_fmu.model.arm_modes import ModalArm
from acms_fmu.model.kinematics import arm_section, section_rotation
from rod_reference import RodArm, solve_rod
from test_rod_reference import cc_static_arm, cc_tip_deflection

PARAMS = ACMSParams()
BARE = PARAMS.replace(**{"arm.disk_count": 0})  # the backbone without disks
GRAVITY = (0.0, 0.0, -PARAMS.environment.gravity)  # level base, F_q
TIP_STEP = (5e-3, 0.0, 0.0)  # N along +X_q, the tip force
TENDON_PULL = (2.0, 0.0, 0.0)  # N on tendon 1
MODES = (1, 2, 3, 4)
L = PARAMS.arm.length


def sample_q(modes: int, scale: float, seed: int) -> np.ndarray:
    return scale * np.random.default_rng(seed).normal(size=2 * modes)


def finite_difference_frames(arm: ModalArm, q, s, eps=1e-6):
    """dp/dq and the angular velocity of R per dq (from dR R^T), by central differences."""
    jp = np.empty((len(s), 3, q.size))
    jo = np.empty_like(jp)
    rot = arm.frames(q, s)[1]
    for c in range(q.size):
        dq = np.zeros(q.size)
        dq[c] = eps
        pp, rp, _, _ = arm.frames(q + dq, s)
        pm, rm, _, _ = arm.frames(q - dq, s)
        jp[:, :, c] = (pp - pm) / (2 * eps)
        w = np.einsum("nij,nkj->nik", (rp - rm) / (2 * eps), rot)
        jo[:, :, c] = np.stack([w[:, 2, 1], w[:, 0, 2], w[:, 1, 0]], axis=1)
    return jp, jo


# --- kinematics ------------------------------------------------------------------------


@pytest.mark.parametrize("modes", MODES)
@pytest.mark.parametrize("scale", [0.0, 1e-9, 0.3, 1.5])
def test_jacobians_match_finite_differences(modes, scale):
    arm = ModalArm(PARAMS, modes)
    q = sample_q(modes, scale, seed=modes)
    s = np.array([0.0, 0.013, L / 3, 0.25, 0.4999, L])  # inside pieces, on piece ends, the tip
    pos, rot, jp, jo = arm.frames(q, s)
    fd_p, fd_o = finite_difference_frames(arm, q, s)
    assert np.abs(jp - fd_p).max() < 1e-8 * L
    assert np.abs(jo - fd_o).max() < 1e-8
    assert np.abs(np.einsum("nji,njk->nik", rot, rot) - np.eye(3)).max() < 1e-13
    assert np.allclose(pos[0], [0.0, 0.0, 0.0]) and np.allclose(rot[0], np.diag([1.0, -1.0, -1.0]))
    # inextensible: the backbone's length is l whatever the bending
    fine = arm.frames(q, np.linspace(0.0, L, 2001))[0]
    assert np.linalg.norm(np.diff(fine, axis=0), axis=1).sum() == pytest.approx(L, rel=1e-6)


def test_straight_arm_is_an_ordinary_state():
    for modes in MODES:
        arm = ModalArm(PARAMS, modes)
        pos, rot, jp, jo = arm.frames(np.zeros(2 * modes), [0.1, L])
        assert np.allclose(pos, [[0.0, 0.0, -0.1], [0.0, 0.0, -L]], atol=1e-15)
        assert np.isfinite(jp).all() and np.isfinite(jo).all()
        # at the straight arm mode k moves the tip sideways by l int_0^1 (1 - sigma) P_k(2 sigma - 1):
        # l / 2, -l / 6, then 0 (a linear lever is orthogonal to P_k, k > 1)
        assert np.allclose(jp[1, 0, 0::2], L * np.array([0.5, -1 / 6, 0.0, 0.0])[:modes], atol=1e-3 * L)
        assert np.allclose(jp[1, 1, 1::2], jp[1, 0, 0::2]) and np.abs(jp[1, 0, 1::2]).max() == 0.0
        assert arm.bending_angle(np.zeros(2 * modes)) == 0.0


@pytest.mark.parametrize("u", [(0.0, 0.0), (1e-9, -2e-9), (0.8, -0.3), (2.0, 2.0)])
def test_one_mode_is_todays_cc_section(u):
    arm = ModalArm(PARAMS, 1)
    s = np.array([0.0, 0.07, 0.21, L])
    pos, rot, jp, jo = arm.frames(np.array(u), s)
    for k, si in enumerate(s):
        p, t, jp_cc, jo_cc = arm_section(u[0], u[1], si / L, L, 0.0)
        assert np.abs(pos[k] - p).max() < 1e-15 * 1e3
        assert np.abs(rot[k] - section_rotation(u[0], u[1], si / L)).max() < 1e-13
        assert np.abs(jp[k] - jp_cc).max() < 1e-13 and np.abs(jo[k] - jo_cc).max() < 1e-13
    assert arm.bending_angle(np.array(u)) == pytest.approx(math.hypot(*u), abs=1e-12)


def test_one_mode_matches_the_cc_models_gravity_and_mass_matrix():
    model = ACMSModel(PARAMS)
    arm = ModalArm(PARAMS, 1)
    for u in ((0.0, 0.0), (0.8, -0.3), (-2.0, 1.0)):
        xi = np.zeros(8)
        xi[6:8] = u
        G = model.gravity_vector(xi)[6:8]  # elastic plus weight (level UAV)
        assert np.abs(arm.gravity_vector(np.array(u), GRAVITY) - G).max() < 1e-9 * np.abs(G).max() + 1e-15
        B = model.mass_matrix(xi)[6:8, 6:8]  # the arm block: the fixed-base mass matrix
        assert np.abs(arm.mass_matrix(np.array(u)) - B).max() < 1e-7 * np.abs(B).max()


def test_curvature_field_and_its_piece_means():
    arm = ModalArm(PARAMS, 3)
    q = np.array([0.3, -0.1, 0.2, 0.05, -0.4, 0.1])
    s = np.linspace(0.0, L, 7)
    x = 2 * s / L - 1
    expected = np.outer(np.ones_like(x), q[0:2]) + np.outer(x, q[2:4]) + np.outer(0.5 * (3 * x**2 - 1), q[4:6])
    assert np.allclose(arm.curvature(q, s), expected, atol=1e-15)
    # a planar bend: the tip angle is the exact integral of the curvature (the piece means)
    planar = np.array([0.3, 0.0, 0.2, 0.0, -0.4, 0.0])
    t = arm.frames(planar, [L])[1][0][:, 2]
    assert math.atan2(t[0], -t[2]) == pytest.approx(0.3, abs=1e-13)  # int P_k = 0 for k > 0


# --- energy and forces --------------------------------------------------------------------


@pytest.mark.parametrize("modes", MODES)
def test_stiffness_is_diagonal_and_is_the_bending_energy(modes):
    arm = ModalArm(PARAMS, modes)
    q = sample_q(modes, 0.5, seed=10 + modes)
    x, w = np.polynomial.legendre.leggauss(20)
    s = 0.5 * L * (x + 1)
    u = arm.curvature(q, s) / L  # 1/m
    ei = PARAMS.arm.youngs_modulus * PARAMS.arm.second_moment
    energy = 0.5 * ei * 0.5 * L * (w @ (u * u).sum(axis=1))
    assert arm.elastic_energy(q) == pytest.approx(energy, rel=1e-12)


@pytest.mark.parametrize("modes", MODES)
def test_gravity_vector_is_the_gradient_of_the_potential(modes):
    arm = ModalArm(PARAMS, modes)
    q = sample_q(modes, 0.6, seed=20 + modes)
    g = np.array([1.0, -2.0, -9.0])  # tilted base: a general gravity vector in F_q
    eps = 1e-6
    fd = np.array(
        [
            (arm.potential_energy(q + eps * e, g) - arm.potential_energy(q - eps * e, g)) / (2 * eps)
            for e in np.eye(q.size)
        ]
    )
    assert np.abs(arm.gravity_vector(q, g) - fd).max() < 1e-8 * np.abs(fd).max()


@pytest.mark.parametrize("modes", MODES)
def test_tendon_forces_are_minus_the_length_gradient(modes):
    arm = ModalArm(PARAMS, modes)
    q = sample_q(modes, 0.4, seed=30 + modes)
    lengths, grad = arm.tendon_lengths(q, "disks")
    eps = 1e-6
    fd = np.array(
        [(arm.tendon_lengths(q + eps * e)[0] - arm.tendon_lengths(q - eps * e)[0]) / (2 * eps) for e in np.eye(q.size)]
    ).T
    assert np.abs(grad - fd).max() < 1e-9
    assert np.allclose(arm.tendon_lengths(np.zeros(2 * modes))[0], L)  # straight: the holes line up
    tensions = np.array([2.0, 0.5, 1.0])
    assert np.allclose(arm.tendon_forces(q, tensions), -grad.T @ tensions)
    # tip force: virtual work of the tip's displacement
    f = np.array([0.1, -0.2, 0.3])
    fd_tip = np.array(
        [(arm.tip_position(q + eps * e) - arm.tip_position(q - eps * e)) @ f / (2 * eps) for e in np.eye(q.size)]
    )
    assert np.abs(arm.tip_force(q, f) - fd_tip).max() < 1e-10


@pytest.mark.parametrize("modes", MODES)
def test_continuous_tendon_drives_the_first_mode_only_as_d_ten(modes):
    arm = ModalArm(PARAMS, modes)
    q = sample_q(modes, 0.4, seed=40 + modes)
    tensions = np.array([2.0, 0.5, 1.0])
    expected = np.zeros(2 * modes)
    expected[0:2] = tendon_matrix(PARAMS.tendons) @ tensions
    assert np.abs(arm.tendon_forces(q, tensions, routing="continuous") - expected).max() < 1e-15
    # through the disks the lengths approach the continuous ones as the bending vanishes
    small = 1e-4 * q / np.abs(q).max()
    disks, _ = arm.tendon_lengths(small, "disks")
    continuous, _ = arm.tendon_lengths(small, "continuous")
    assert np.abs(disks - continuous).max() < 1e-3 * np.abs(continuous - L).max()


# --- statics against the rod reference ------------------------------------------------------


def reference_values():
    bare, disks = RodArm.from_params(PARAMS, disks=False), RodArm.from_params(PARAMS)
    return (
        solve_rod(disks, gravity=GRAVITY, tip_force=TIP_STEP).tip_displacement[0],
        solve_rod(bare, gravity=GRAVITY, tip_force=TIP_STEP).tip_displacement[0],
        solve_rod(disks, gravity=GRAVITY, tensions=TENDON_PULL).bending_angle,
    )


def modal_values(modes: int):
    """(tip deflection with disks, bare, tendon bending through the disks, continuous) (m, rad)."""
    arm, bare = ModalArm(PARAMS, modes), ModalArm(BARE, modes)
    return (
        arm.tip_position(arm.static_equilibrium(GRAVITY, tip_force=TIP_STEP))[0],
        bare.tip_position(bare.static_equilibrium(GRAVITY, tip_force=TIP_STEP))[0],
        arm.bending_angle(arm.static_equilibrium(GRAVITY, tensions=TENDON_PULL)),
        arm.bending_angle(arm.static_equilibrium(GRAVITY, tensions=TENDON_PULL, routing="continuous")),
    )


@pytest.fixture(scope="module")
def accuracy_table():
    reference = reference_values()
    table = {modes: modal_values(modes) for modes in MODES}
    print("\nmodes  tip 8 disks (ratio)    tip bare (ratio)       tendon, disks (ratio)   continuous")
    for modes, v in table.items():
        print(
            f"{modes:5d}  {v[0] * 1e3:.4f} mm ({v[0] / reference[0]:.4f})  "
            f"{v[1] * 1e3:.4f} mm ({v[1] / reference[1]:.4f})  {v[2]:.5f} rad ({v[2] / reference[2]:.4f})  "
            f"{v[3]:.5f} rad"
        )
    print(f"  rod  {reference[0] * 1e3:.4f} mm           {reference[1] * 1e3:.4f} mm           {reference[2]:.5f} rad")
    return reference, table


def test_one_mode_reproduces_todays_cc_statics(accuracy_table):
    _, table = accuracy_table
    tip_disks, tip_bare, _, continuous = table[1]
    assert tip_disks == pytest.approx(cc_tip_deflection(PARAMS), rel=1e-9)
    assert tip_bare == pytest.approx(cc_tip_deflection(BARE), rel=1e-9)
    assert (tip_disks, tip_bare) == pytest.approx((3.90e-3, 4.47e-3), rel=3e-3)
    xi = cc_static_arm(PARAMS, lambda xi: tendon_matrix(PARAMS.tendons) @ np.asarray(TENDON_PULL), [0.3, 0.0])
    assert continuous == pytest.approx(math.hypot(xi[6], xi[7]), rel=1e-9)
    assert continuous == pytest.approx(0.3748, rel=1e-3)


def test_three_modes_meet_the_reference(accuracy_table):
    reference, table = accuracy_table
    tip_disks, tip_bare, tendon, _ = table[3]
    assert tip_disks == pytest.approx(reference[0], rel=0.02)
    assert tip_bare == pytest.approx(reference[1], rel=0.02)
    assert tendon == pytest.approx(reference[2], rel=0.01)
    # what the default pieces achieve (the bounds above are the issue's)
    assert abs(tip_disks / reference[0] - 1) < 2e-3 and abs(tendon / reference[2] - 1) < 1e-3


def test_modes_converge_monotonically_toward_the_reference(accuracy_table):
    reference, table = accuracy_table
    for case in range(3):
        errors = [abs(table[m][case] / reference[case] - 1.0) for m in MODES]
        assert all(a > b for a, b in zip(errors, errors[1:])), (case, errors)
        values = [table[m][case] for m in MODES]
        assert all(v < reference[case] for v in values)  # Ritz: too stiff, less and less so


def test_pieces_converge_at_second_order():
    """The piecewise-constant curvature's error in the bare tip deflection (4 modes)."""
    bare = RodArm.from_params(PARAMS, disks=False)
    reference = solve_rod(bare, gravity=GRAVITY, tip_force=TIP_STEP).tip_displacement[0]

    def tip(pieces):
        arm = ModalArm(BARE, 4, pieces=pieces)
        return arm.tip_position(arm.static_equilibrium(GRAVITY, tip_force=TIP_STEP))[0]

    coarse, medium, fine = tip(8), tip(16), tip(32)
    assert 3.0 < (medium - coarse) / (fine - medium) < 5.0  # 4 per halving of the piece
    assert abs(fine / reference - 1) < 1e-3


# --- inertia -------------------------------------------------------------------------------


@pytest.mark.parametrize("modes", MODES)
def test_mass_matrix_is_the_kinetic_energy_of_the_bodies(modes):
    arm = ModalArm(PARAMS, modes)
    q = sample_q(modes, 0.7, seed=50 + modes)
    B = arm.mass_matrix(q)
    assert np.allclose(B, B.T, rtol=0, atol=1e-16) and np.linalg.eigvalsh(B).min() > 0
    # the point masses' kinetic energy by finite differences of their positions
    qd = sample_q(modes, 1.0, seed=60 + modes)
    eps = 1e-6
    pos_p, pos_m = arm.bodies(q + eps * qd)[0], arm.bodies(q - eps * qd)[0]
    translational = 0.5 * arm.body_mass @ (((pos_p - pos_m) / (2 * eps)) ** 2).sum(axis=1)
    rot, jo = arm.bodies(q)[1], arm.bodies(q)[3]
    omega = jo @ qd
    axial = np.einsum("bi,bi->b", rot[:, :, 2], omega)
    rotational = 0.5 * arm.body_inertia @ ((omega**2).sum(axis=1) + axial**2)
    assert 0.5 * qd @ B @ qd == pytest.approx(translational + rotational, rel=1e-8)


def test_natural_frequencies_converge_to_euler_bernoulli():
    """Clamped bare backbone, no gravity: omega_1 = 1.875^2 sqrt(E I / (rho A l^4)) (3.84 Hz)
    and omega_2 = 4.694^2 sqrt(...) (24.1 Hz). Rayleigh-Ritz: from above, monotonically."""
    arm_p = PARAMS.arm
    beam = math.sqrt(arm_p.youngs_modulus * arm_p.second_moment / (arm_p.density * arm_p.area * L**4))
    exact = np.array([1.875104**2, 4.694091**2]) * beam
    ratios = []
    for modes in MODES:
        arm = ModalArm(BARE, modes)
        omega = np.sqrt(eigh(arm.stiffness_matrix, arm.mass_matrix(np.zeros(2 * modes)), eigvals_only=True))
        ratios.append(omega[::2][:2] / exact[: min(modes, 2)])  # each frequency twice: x and y
    first = [r[0] for r in ratios]
    assert first[0] == pytest.approx(1.272, abs=2e-3)  # one CC section: 27 % too stiff
    assert all(a > b > 1.0 for a, b in zip(first, first[1:]))
    assert first[2] < 1.002  # 3 modes
    assert 1.0 < ratios[2][1] < 1.02  # the second bending frequency at 3 modes


def test_bad_input_is_refused_by_name():
    with pytest.raises(ValueError, match="modes"):
        ModalArm(PARAMS, 0)
    with pytest.raises(ValueError, match="pieces"):
        ModalArm(PARAMS, 2, pieces=0)
    arm = ModalArm(PARAMS, 2)
    with pytest.raises(ValueError, match="q must hold 4"):
        arm.frames(np.zeros(2), [0.1])
    with pytest.raises(ValueError, match="s must be"):
        arm.frames(np.zeros(4), [L + 0.1])
    with pytest.raises(ValueError, match="routing"):
        arm.tendon_lengths(np.zeros(4), "pulley")
    with pytest.raises(ValueError, match="disks"):
        ModalArm(BARE, 2).tendon_lengths(np.zeros(4), "disks")
    with pytest.raises(ValueError, match="tensions"):
        arm.tendon_forces(np.zeros(4), (1.0, 2.0))


@pytest.mark.parametrize("modes", MODES)
@pytest.mark.parametrize("scale", [0.0, 0.8])
def test_jacobian_rates_and_coriolis_are_consistent(modes, scale):
    """J_dot by finite differences; C q_dot = the Christoffel form of B; B_dot - 2 C skew."""
    arm = ModalArm(PARAMS, modes)
    q = sample_q(modes, scale, seed=70 + modes)
    qd = sample_q(modes, 1.0, seed=80 + modes)
    s = np.array([0.05, L / 3, L])
    eps = 1e-6
    jpd, jod = arm.jacobian_rates(q, qd, s)
    plus, minus = arm.frames(q + eps * qd, s), arm.frames(q - eps * qd, s)
    assert np.abs(jpd - (plus[2] - minus[2]) / (2 * eps)).max() < 1e-7 * L
    assert np.abs(jod - (plus[3] - minus[3]) / (2 * eps)).max() < 1e-7
    C = arm.coriolis_matrix(q, qd)
    dB = np.array(
        [(arm.mass_matrix(q + eps * e) - arm.mass_matrix(q - eps * e)) / (2 * eps) for e in np.eye(q.size)]
    )  # dB[k] = dB / dq_k
    christoffel = np.einsum("kij,j,k->i", dB, qd, qd) - 0.5 * np.einsum("ijk,j,k->i", dB, qd, qd)
    scale_c = np.abs(christoffel).max() + np.abs(np.einsum("kij,k->ij", dB, qd)).max() * np.abs(qd).max()
    assert np.abs(C @ qd - christoffel).max() <= 1e-7 * scale_c  # both vanish at the straight arm (B is even)
    B_dot = np.einsum("kij,k->ij", dB, qd)
    N = B_dot - 2 * C
    assert np.abs(N + N.T).max() < 1e-7 * np.abs(B_dot).max() + 1e-18


def test_one_mode_coriolis_matches_the_cc_model():
    model = ACMSModel(PARAMS)
    arm = ModalArm(PARAMS, 1)
    u, ud = np.array([0.8, -0.3]), np.array([1.5, 0.7])
    xi, xi_dot = np.zeros(8), np.zeros(8)
    xi[6:8], xi_dot[6:8] = u, ud
    C = model.coriolis_matrix(xi, xi_dot)[6:8, 6:8]  # the base at rest: the arm block
    assert np.abs(arm.coriolis_matrix(u, ud) - C).max() < 1e-7 * np.abs(C).max()


@pytest.mark.parametrize("modes", (1, 2, 3))
def test_free_vibration_conserves_energy_at_fourth_order(modes):
    """The clamped arm released from a bent shape under gravity, undamped: kinetic plus
    potential energy is conserved; RK4's drift falls about 16 times per halved step."""
    arm = ModalArm(PARAMS, modes)
    arm.damping_matrix = np.zeros_like(arm.damping_matrix)

    def energy(y):
        q, qd = y[: 2 * modes], y[2 * modes :]
        return 0.5 * qd @ arm.mass_matrix(q) @ qd + arm.potential_energy(q, GRAVITY)

    def drift(dt, duration=0.06):
        y = np.concatenate([sample_q(modes, 0.5, seed=90 + modes), np.zeros(2 * modes)])
        e0 = energy(y)

        def f(y):
            return np.concatenate([y[2 * modes :], arm.acceleration(y[: 2 * modes], y[2 * modes :], GRAVITY)])

        for _ in range(round(duration / dt)):
            k1 = f(y)
            k2 = f(y + 0.5 * dt * k1)
            k3 = f(y + 0.5 * dt * k2)
            k4 = f(y + dt * k3)
            y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return abs(energy(y) - e0) / abs(e0)

    coarse, fine = drift(1e-3), drift(5e-4)
    assert fine < 1e-5
    assert coarse / fine > 10 or coarse < 1e-12  # one mode (2 Hz): at round-off already


def test_damping_is_kelvin_voigt_and_one_mode_is_todays():
    arm = ModalArm(PARAMS, 3)
    # Legendre orthogonality: mode k carries 1/(2k+1) of the one-section damping, in x and y
    expected = PARAMS.arm.bending_damping * np.repeat([1.0, 1 / 3, 1 / 5], 2)
    np.testing.assert_allclose(arm.damping_matrix, np.diag(expected), rtol=1e-12, atol=0)
    assert ModalArm(PARAMS, 1).damping_matrix[0, 0] == PARAMS.arm.bending_damping
