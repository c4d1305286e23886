"""The checks a correct model passes (docs/results.md, "Verification").

Numbers in comments are the check numbers of that table.
"""

import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

import reference as ref
from conftest import states
from acms_fmu import ACMSModel, ACMSParams, Actuation, IntegratorSettings, Plant
from acms_fmu.model.rotor_geometry import allocation_matrix
from acms_fmu.model.kinematics import euler_rate_matrix

G0 = 9.80665


def rel(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(np.max(np.abs(b)), 1e-300)


def mass_matrix_rate(model, xi, xi_dot, h=1e-4):
    return ref.fd4(lambda t: model.mass_matrix(xi + t * xi_dot), h)


# 1 -------------------------------------------------------------------------------
@given(states())
def test_mass_matrix_symmetric_positive_definite(model, state):
    xi, _ = state
    B = model.mass_matrix(xi)
    assert np.max(np.abs(B - B.T)) <= 1e-12 * np.max(np.abs(B))
    assert np.linalg.eigvalsh(B)[0] > 0


def test_mass_matrix_stays_regular_at_straight_arm(model):
    """In the paper's (q1, q2) chart the q2 row scales with q1^2; in (ux, uy) it must not."""

    def lam_min(theta):
        return np.linalg.eigvalsh(model.mass_matrix([0, 0, 0, 0.2, -0.1, 0.3, theta, 0]))[0]

    base = lam_min(0.3)
    for theta in (1e-2, 1e-5, 1e-9, 0.0):
        assert lam_min(theta) > 0.5 * base
    # and it has the size of the arm's generalized inertia, not of round-off
    assert lam_min(0.0) > 1e-4


# 2 -------------------------------------------------------------------------------
@given(states())
def test_kinetic_energy_equals_direct_sum(model, state):
    xi, xi_dot = state
    k_model = 0.5 * xi_dot @ model.mass_matrix(xi) @ xi_dot
    k_direct = ref.kinetic_energy(model.params, xi, xi_dot)
    assert k_model == pytest.approx(k_direct, rel=1e-9, abs=1e-12)
    assert model.energy(xi, xi_dot)[0] == pytest.approx(k_model, rel=1e-13)


# 3 -------------------------------------------------------------------------------
@given(states())
def test_coriolis_skew_symmetry_and_christoffel_vector(model, state):
    xi, xi_dot = state
    C = model.coriolis_matrix(xi, xi_dot)
    Bd = mass_matrix_rate(model, xi, xi_dot)
    N = Bd - 2 * C
    # finite-difference round-off is about eps |B| / h = 1e-12 |B|
    floor = 1e-10 * np.max(np.abs(model.mass_matrix(xi)))
    assert np.max(np.abs(N + N.T)) <= 1e-7 * np.max(np.abs(Bd)) + floor
    # C xi_dot = B_dot xi_dot - 1/2 grad(xi_dot^T B xi_dot)
    h = 1e-4
    grad = np.array([ref.fd4(lambda t: xi_dot @ model.mass_matrix(xi + t * e) @ xi_dot, h) for e in np.eye(8)])
    expected = Bd @ xi_dot - 0.5 * grad
    tol = 1e-7 * np.max(np.abs(expected)) + floor * (1 + np.max(np.abs(xi_dot))) ** 2
    assert np.max(np.abs(C @ xi_dot - expected)) <= tol
    assert np.max(np.abs(model.coriolis_vector(xi, xi_dot) - C @ xi_dot)) <= 1e-12 * (1 + np.max(np.abs(expected)))


# 4 -------------------------------------------------------------------------------
@given(states())
def test_gravity_vector(model, state):
    xi, _ = state
    G = model.gravity_vector(xi)
    np.testing.assert_allclose(G[0:3], [0, 0, model.total_mass * G0], rtol=1e-13)
    assert abs(G[5]) <= 1e-12 * np.max(np.abs(G))  # dU/dyaw = 0
    # G is the gradient of the potential energy
    U = lambda x: model.energy(x, np.zeros(8))[1]
    grad = np.array([ref.fd4(lambda t: U(xi + t * e), 1e-4) for e in np.eye(8)])
    np.testing.assert_allclose(G, grad, atol=1e-8 * max(1.0, np.max(np.abs(G))))
    # B does not depend on the position
    B = model.mass_matrix(xi)
    moved = xi.copy()
    moved[0:3] += [3.0, -7.0, 11.0]
    np.testing.assert_array_equal(model.mass_matrix(moved), B)


def test_potential_energy_independently(model):
    xi = np.array([0.3, -0.2, 1.5, 0.4, -0.3, 0.7, 0.9, -0.4])
    U = sum(m * G0 * r[2] for r, _, m, _ in ref.body_poses(model.params, xi))
    U += 0.5 * model.params.arm.bending_stiffness * (xi[6] ** 2 + xi[7] ** 2)
    assert model.energy(xi, np.zeros(8))[1] == pytest.approx(U, rel=1e-12)


# 5 -------------------------------------------------------------------------------
def conservative_model():
    return ACMSModel(ACMSParams().replace(**{"arm.bending_damping": 0.0}))


def energy_trace(model, xi0, xi_dot0, settings, duration, dt=0.01):
    plant = Plant(model, xi0, xi_dot0, integrator=settings)
    energies = [sum(model.energy(xi0, xi_dot0))]
    for _ in range(int(round(duration / dt))):
        plant.step(dt, np.zeros(8))
        energies.append(sum(model.energy(plant.xi, plant.xi_dot)))
    return np.array(energies)


XI0 = np.array([0.0, 0.0, 0.0, 0.5, -0.4, 0.2, 0.8, 0.3])
XI_DOT0 = np.array([0.5, -0.3, 0.2, 1.0, -0.8, 0.6, 2.0, -1.5])


def test_energy_conserved_with_tight_adaptive_integrator():
    model = conservative_model()
    e = energy_trace(model, XI0, XI_DOT0, IntegratorSettings("dopri5", max_step=0.01, rtol=1e-12, atol=1e-13), 5.0)
    k0, u0 = model.energy(XI0, XI_DOT0)
    drift = np.max(np.abs(e - e[0])) / (abs(k0) + abs(u0))
    assert drift < 1e-8


def test_rk4_energy_error_is_fourth_order():
    model = conservative_model()
    drifts = []
    for dt in (0.01, 0.005):
        e = energy_trace(model, XI0, XI_DOT0, IntegratorSettings("rk4", max_step=dt), 2.0)
        drifts.append(np.max(np.abs(e - e[0])))
    ratio = drifts[0] / drifts[1]
    assert 10 < ratio < 24, ratio


# 6 -------------------------------------------------------------------------------
def test_momentum_conserved_without_gravity():
    model = ACMSModel(ACMSParams().replace(**{"environment.gravity": 0.0, "arm.bending_damping": 0.0}))
    plant = Plant(model, XI0, XI_DOT0, integrator=IntegratorSettings("dopri5", rtol=1e-12, atol=1e-13))
    P0, H0 = ref.momenta(model.params, XI0, XI_DOT0)
    for _ in range(200):
        plant.step(0.01, np.zeros(8))
    P1, H1 = ref.momenta(model.params, plant.xi, plant.xi_dot)
    np.testing.assert_allclose(P1, P0, atol=1e-9 * np.linalg.norm(P0))
    np.testing.assert_allclose(H1, H0, atol=1e-8 * np.linalg.norm(H0))
    # the generalized momentum conjugate to position is the linear momentum
    np.testing.assert_allclose(model.mass_matrix(plant.xi)[0:3] @ plant.xi_dot, P1, atol=1e-9 * np.linalg.norm(P0))


def test_centre_of_mass_falls_freely(model):
    plant = Plant(model, XI0, XI_DOT0, integrator=IntegratorSettings("dopri5", rtol=1e-12, atol=1e-13))
    c0 = ref.center_of_mass(model.params, XI0)
    P0, _ = ref.momenta(model.params, XI0, XI_DOT0)
    v0 = P0 / model.total_mass
    for _ in range(150):
        plant.step(0.01, np.zeros(8))
    t = plant.time
    expected = c0 + v0 * t - 0.5 * G0 * t**2 * np.array([0, 0, 1])
    np.testing.assert_allclose(ref.center_of_mass(model.params, plant.xi), expected, atol=1e-9)
    np.testing.assert_allclose(model.center_of_mass(plant.xi), expected, atol=1e-9)


# 7 -------------------------------------------------------------------------------
def energy_rate(model, xi, xi_dot, xi_ddot):
    """dE/dt = xi_dot^T B xi_ddot + 1/2 xi_dot^T B_dot xi_dot + dU/dt, U differentiated numerically."""
    Bd = mass_matrix_rate(model, xi, xi_dot)
    U = lambda t: model.energy(xi + t * xi_dot, np.zeros(8))[1]
    return xi_dot @ model.mass_matrix(xi) @ xi_ddot + 0.5 * xi_dot @ Bd @ xi_dot + ref.fd4(U, 1e-4)


@given(states(), st.lists(st.floats(0, 15), min_size=8, max_size=8), st.lists(st.floats(0, 20), min_size=3, max_size=3))
def test_power_balance_with_q_transpose(model, state, thrusts, tensions):
    xi, xi_dot = state
    act = Actuation(model.params)
    u = act.generalized_forces(xi, thrusts, tensions)
    acc = model.acceleration(xi, xi_dot, u)
    # physical power: rotor wrench on the UAV body plus tendons, minus bending damping
    F, tau = np.split(act.body_wrench(thrusts), 2)
    v = xi_dot[0:3]
    omega_body = ref.body_rates(xi, xi_dot)
    tendon_power = np.asarray(tensions) @ act.D_ten.T @ xi_dot[6:8]
    damping = model.params.arm.bending_damping * xi_dot[6:8] @ xi_dot[6:8]
    power = (ref.uav_rotation(xi) @ F) @ v + tau @ omega_body + tendon_power - damping
    assert energy_rate(model, xi, xi_dot, acc) == pytest.approx(power, rel=1e-6, abs=1e-7)


def test_power_balance_fails_with_paper_q_inverse(model):
    xi = np.array([0, 0, 0, 0.6, -0.5, 0.3, 0.4, 0.2])
    xi_dot = np.array([0.2, 0.1, -0.3, 0.8, 0.5, -0.4, 0.3, 0.1])
    act = Actuation(model.params)
    thrusts = np.array([3.0, 7.0, 2.0, 9.0, 4.0, 6.0, 1.0, 8.0])
    u = act.generalized_forces(xi, thrusts, [0, 0, 0])
    tau = act.body_wrench(thrusts)[3:6]
    power = (ref.uav_rotation(xi) @ act.body_wrench(thrusts)[0:3]) @ xi_dot[0:3] + tau @ ref.body_rates(xi, xi_dot)
    power -= model.params.arm.bending_damping * xi_dot[6:8] @ xi_dot[6:8]
    assert energy_rate(model, xi, xi_dot, model.acceleration(xi, xi_dot, u)) == pytest.approx(power, rel=1e-7)
    u_paper = u.copy()
    u_paper[3:6] = np.linalg.solve(euler_rate_matrix(xi[3], xi[4]), tau)  # eq. 28 as printed
    wrong = energy_rate(model, xi, xi_dot, model.acceleration(xi, xi_dot, u_paper))
    assert abs(wrong - power) > 0.05 * abs(power)


# 8 -------------------------------------------------------------------------------
def test_massless_arm_reduces_to_newton_euler():
    params = ACMSParams().replace(**{"arm.density": 1e-12, "arm.disk_count": 0, "arm.disk_mass": 0.0})
    model = ACMSModel(params)
    m = params.uav.mass
    I = np.diag(params.uav.inertia)
    rng = np.random.default_rng(8)
    act = Actuation(params)
    for _ in range(10):
        xi = np.concatenate([rng.normal(size=3), rng.uniform(-1.2, 1.2, 3), rng.normal(size=2)])
        xi_dot = rng.normal(size=8)
        thrusts = rng.uniform(0, 15, 8)
        u = act.generalized_forces(xi, thrusts, [0, 0, 0])
        B = model.mass_matrix(xi)
        h = model.coriolis_vector(xi, xi_dot) + model.gravity_vector(xi)
        acc_uav = np.linalg.solve(B[:6, :6], u[:6] - h[:6])  # arm coupling is O(1e-12)
        # Newton-Euler written independently
        R = ref.uav_rotation(xi)
        F, tau = np.split(act.body_wrench(thrusts), 2)
        p_dd = R @ F / m - np.array([0, 0, G0])
        w = ref.body_rates(xi, xi_dot)
        w_dot = np.linalg.solve(I, tau - np.cross(w, I @ w))
        # omega = Q phi_dot  =>  phi_ddot = Q^-1 (omega_dot - Q_dot phi_dot)
        Q = np.column_stack([ref.body_rates(xi, e) for e in np.eye(8)[3:6]])
        Qd_phid = (
            ref.fd4(lambda t: np.column_stack([ref.body_rates(xi + t * xi_dot, e) for e in np.eye(8)[3:6]]), 1e-3)
            @ xi_dot[3:6]
        )
        phi_dd = np.linalg.solve(Q, w_dot - Qd_phid)
        np.testing.assert_allclose(acc_uav[0:3], p_dd, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(acc_uav[3:6], phi_dd, rtol=1e-6, atol=1e-6)


# 9 -------------------------------------------------------------------------------
@given(states())
def test_locked_arm_is_composite_rigid_body(model, state):
    xi, _ = state
    poses = ref.body_poses(model.params, xi)
    pq, R = xi[0:3], ref.uav_rotation(xi)
    M = sum(m for _, _, m, _ in poses)
    S = sum(m * (r - pq) for r, _, m, _ in poses)  # first moment about the UAV origin, world
    Ic = sum(
        m * ((r - pq) @ (r - pq) * np.eye(3) - np.outer(r - pq, r - pq)) + Rb @ np.diag(I) @ Rb.T
        for r, Rb, m, I in poses
    )
    T = np.column_stack([R @ ref.body_rates(xi, e) for e in np.eye(8)[3:6]])  # world rates per phi_dot
    skew = np.array([[0, -S[2], S[1]], [S[2], 0, -S[0]], [-S[1], S[0], 0]])
    B = model.mass_matrix(xi)
    np.testing.assert_allclose(B[0:3, 0:3], M * np.eye(3), rtol=1e-13)
    np.testing.assert_allclose(B[0:3, 3:6], -skew @ T, atol=1e-9 * M)
    np.testing.assert_allclose(B[3:6, 3:6], T.T @ Ic @ T, atol=1e-8 * np.max(np.abs(Ic)))


# 10 ------------------------------------------------------------------------------
@pytest.mark.parametrize("factor", [1.0, 4.0])
def test_static_tendon_pull(factor):
    params = ACMSParams().replace(
        **{"environment.gravity": 0.0, "arm.elastic_factor": factor, "arm.bending_damping": 0.013}
    )  # about critical
    model = ACMSModel(params)
    act = Actuation(params)
    F = 2.0
    arm = params.arm
    expected = F * params.tendons.offset * arm.length / (factor * arm.youngs_modulus * arm.second_moment)
    # UAV held: integrate the arm's two coordinates only, until rest
    xi = np.zeros(8)
    xi_dot = np.zeros(8)
    u = act.generalized_forces(xi, np.zeros(8), [F, 0, 0])
    dt = 0.002
    for _ in range(4000):

        def arm_acc(q, qd):
            x = xi.copy()
            x[6:8] = q
            v = np.zeros(8)
            v[6:8] = qd
            B = model.mass_matrix(x)
            rhs = u - model.coriolis_vector(x, v) - model.gravity_vector(x) - model.damping_force(v)
            return np.linalg.solve(B[6:8, 6:8], rhs[6:8])

        q, qd = xi[6:8].copy(), xi_dot[6:8].copy()
        k1 = arm_acc(q, qd)
        l1 = qd
        k2 = arm_acc(q + dt / 2 * l1, qd + dt / 2 * k1)
        l2 = qd + dt / 2 * k1
        k3 = arm_acc(q + dt / 2 * l2, qd + dt / 2 * k2)
        l3 = qd + dt / 2 * k2
        k4 = arm_acc(q + dt * l3, qd + dt * k3)
        l4 = qd + dt * k3
        xi[6:8] = q + dt / 6 * (l1 + 2 * l2 + 2 * l3 + l4)
        xi_dot[6:8] = qd + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.linalg.norm(xi_dot[6:8]) < 1e-6
    assert xi[6] == pytest.approx(expected, rel=1e-6)
    assert abs(xi[7]) < 1e-12  # tendon 1 bends toward +X_q


# 11 ------------------------------------------------------------------------------
def test_allocation_columns_and_rank():
    rotors = ACMSParams().rotors
    A = allocation_matrix(rotors)
    n, c, d, k = rotors.count, math.radians(rotors.cant_deg), rotors.radius, rotors.torque_ratio
    for i in range(1, n + 1):
        th = 2 * math.pi * i / n
        gam = 1 if i % 2 == 0 else -1
        f = np.array([-gam * math.sin(th) * math.sin(c), gam * math.cos(th) * math.sin(c), math.cos(c)])
        r = d * np.array([math.cos(th), math.sin(th), 0])
        np.testing.assert_allclose(A[0:3, i - 1], f, atol=1e-15)
        np.testing.assert_allclose(A[3:6, i - 1], np.cross(r, f) + gam * k * f, atol=1e-15)
        # eq. 30 with the lost d restored
        tau30 = np.array(
            [
                math.sin(th) * (d * math.cos(c) - k * math.sin(c)),
                math.cos(th) * (-d * math.cos(c) + k * math.sin(c)),
                gam * (d * math.sin(c) + k * math.cos(c)),
            ]
        )
        np.testing.assert_allclose(A[3:6, i - 1], tau30, atol=1e-15)
    w = A @ np.full(n, 5.0)
    np.testing.assert_allclose(w[[0, 1, 3, 4, 5]], 0, atol=1e-12)
    assert w[2] == pytest.approx(40 * math.cos(c))
    assert np.linalg.matrix_rank(A) == 6
    assert np.linalg.cond(A) == pytest.approx(5.6, abs=0.1)


def test_hover_is_an_equilibrium(model):
    """Equal thrusts carrying the total weight hold the level UAV with a straight arm still."""
    act = Actuation(model.params)
    c = math.radians(model.params.rotors.cant_deg)
    T = model.total_mass * G0 / (8 * math.cos(c))
    assert 4.5 < T < 5.5  # the paper's Fig. 7: about 5 N per rotor
    u = act.generalized_forces(np.zeros(8), np.full(8, T), [0, 0, 0])
    np.testing.assert_allclose(model.acceleration(np.zeros(8), np.zeros(8), u), 0, atol=1e-12)
