"""The coupled model with the arm in curvature modes (acms_fmu/model/modal_dynamics.py and
kernels/modal.py): the model-check list for 1, 2 and 3 modes, one mode against today's
constant-curvature kernels, the hovering vehicle against the Kirchhoff rod reference, the
plant stepping it.

Independent parts: body velocities and momenta by finite differences of the chain's poses
(the chain itself is checked against finite differences in test_arm_modes.py), the
Christoffel form from finite differences of B, the rod of tests/rod_reference.py.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import root

from acms_fmu import ACMSModel, ACMSParams, Actuation, IntegratorSettings, Plant, make_model
from acms_fmu.model.kernels import modal as MK
from acms_fmu.model.dynamics import model_constants
from acms_fmu.model.kinematics import euler_rate_matrix, rotation_matrix
from acms_fmu.model.modal_dynamics import ModalACMSModel, ModalActuation
from acms_fmu.names import coordinate_names
from acms_fmu.model.params import ParameterError
import reference as ref
from rod_reference import RodArm, hover_equilibrium

MODES = (1, 2, 3)
PARAMS = ACMSParams()
DISKS = PARAMS.replace(**{"arm.routing": "disks"})


def modal_params(modes: int, **changes) -> ACMSParams:
    return DISKS.replace(**{"arm.modes": modes, **changes})


@pytest.fixture(scope="module", params=MODES, ids=lambda m: f"{m}modes")
def model(request):
    return ModalACMSModel(modal_params(request.param))


def random_state(model, seed: int, bend: float = 0.4):
    rng = np.random.default_rng(seed)
    n = model.n_coordinates
    xi = np.concatenate([rng.normal(size=3), rng.uniform(-0.8, 0.8, 3), bend * rng.normal(size=n - 6)])
    return xi, rng.normal(size=n)


def fd(f, h=1e-5):
    """Central difference of f at 0 (4th order)."""
    return (-f(2 * h) + 8 * f(h) - 8 * f(-h) + f(-2 * h)) / (12 * h)


def body_poses(model, xi):
    """World positions, rotations, masses and transverse inertias of the arm's bodies."""
    R = rotation_matrix(*xi[3:6])
    pos, rot, _, _ = model.arm.frames(xi[6:], model.body_sigma * model.arm.length)
    return (
        xi[0:3] + pos @ R.T,
        np.einsum("ij,bjk->bik", R, rot),
        model.body_mass,
        model.constants[MK.MODAL_BODY_INERTIA],
    )


def momenta(model, xi, xi_dot):
    """World linear momentum and angular momentum about the world origin, from the bodies'
    poses differentiated along xi_dot (the UAV as a rigid body of its own)."""

    def poses(t):
        return body_poses(model, xi + t * xi_dot)

    r, Rb, m, it = poses(0.0)
    v = fd(lambda t: poses(t)[0])
    Rd = fd(lambda t: poses(t)[1])
    P = m @ v
    H = np.einsum("b,bi->i", m, np.cross(r, v))
    for k in range(m.size):
        w = Rd[k] @ Rb[k].T
        omega = np.array([w[2, 1], w[0, 2], w[1, 0]])
        t = Rb[k][:, 2]
        H += it[k] * (omega + t * (t @ omega))
    uav = model.params.uav
    Ru = rotation_matrix(*xi[3:6])
    omega_q = euler_rate_matrix(xi[3], xi[4]) @ xi_dot[3:6]
    P += uav.mass * xi_dot[0:3]
    H += uav.mass * np.cross(xi[0:3], xi_dot[0:3]) + Ru @ (np.diag(uav.inertia) @ omega_q)
    return P, H


def kinetic_energy(model, xi, xi_dot):
    def poses(t):
        return body_poses(model, xi + t * xi_dot)

    r, Rb, m, it = poses(0.0)
    v = fd(lambda t: poses(t)[0])
    Rd = fd(lambda t: poses(t)[1])
    k = 0.5 * m @ (v * v).sum(axis=1)
    for j in range(m.size):
        w = Rd[j] @ Rb[j].T
        omega = np.array([w[2, 1], w[0, 2], w[1, 0]])
        k += 0.5 * it[j] * (omega @ omega + (Rb[j][:, 2] @ omega) ** 2)
    omega_q = euler_rate_matrix(xi[3], xi[4]) @ xi_dot[3:6]
    return (
        k
        + 0.5 * model.params.uav.mass * xi_dot[0:3] @ xi_dot[0:3]
        + 0.5 * omega_q @ np.diag(model.params.uav.inertia) @ omega_q
    )


# --- parameters, names, dispatch ----------------------------------------------------------


def test_modes_and_routing_parameters():
    assert PARAMS.arm.modes == 1 and PARAMS.arm.routing == "continuous"
    assert type(make_model(PARAMS)) is ACMSModel  # one section: today's kernels
    assert make_model(PARAMS).n_coordinates == 8
    for changes in ({"arm.modes": 3}, {"arm.routing": "disks"}):
        model = make_model(PARAMS.replace(**changes))
        assert isinstance(model, ModalACMSModel)
        with pytest.raises(ValueError, match="make_model"):
            ACMSModel(PARAMS.replace(**changes))  # the one-section model refuses a modal arm
    model = make_model(PARAMS.replace(**{"arm.modes": 3}))
    assert model.n_coordinates == 12
    assert model.coordinate_names == ("x", "y", "z", "roll", "pitch", "yaw", "ux", "uy", "ux1", "uy1", "ux2", "uy2")
    assert coordinate_names(1) == ACMSModel(PARAMS).coordinate_names
    for bad in (0, 5, 2.0, True):
        with pytest.raises(ParameterError, match="arm.modes"):
            PARAMS.replace(**{"arm.modes": bad})
    with pytest.raises(ParameterError, match="arm.routing"):
        PARAMS.replace(**{"arm.routing": "pulley"})
    with pytest.raises(ParameterError, match="arm.routing"):
        PARAMS.replace(**{"arm.routing": "disks", "arm.disk_count": 0})
    with pytest.raises(ValueError, match="12 generalized coordinates"):
        model.mass_matrix(np.zeros(8))


def test_a_one_section_process_never_loads_the_modal_kernels():
    """Issue #10's cold start: ACMSModel and Plant at arm.modes = 1 import nothing modal."""
    code = (
        "import sys, numpy as np; from acms_fmu import ACMSModel, Plant; Plant(ACMSModel()).step(0.01); "
        "print(sorted(m for m in sys.modules if 'modal' in m or 'arm_modes' in m))"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, timeout=300)
    assert out.stdout.strip() == "[]"


def test_modes_load_from_toml(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text('[arm]\nmodes = 3\nrouting = "disks"\n')
    p = ACMSParams.from_toml(path)
    assert (p.arm.modes, p.arm.routing) == (3, "disks")
    assert ACMSParams.from_toml(tmp_path / "p.toml").to_dict()["arm"]["modes"] == 3
    path.write_text("[arm]\nrouting = 1\n")
    with pytest.raises(ParameterError, match="arm.routing"):
        ACMSParams.from_toml(path)


# --- the model-check list, 1, 2 and 3 modes -------------------------------------------------


def test_mass_matrix_is_the_kinetic_energy_and_regular_when_straight(model):
    for seed, bend in ((1, 0.4), (2, 0.0)):
        xi, xi_dot = random_state(model, seed, bend)
        B = model.mass_matrix(xi)
        assert np.abs(B - B.T).max() == 0.0 and np.linalg.eigvalsh(B).min() > 1e-7
        assert 0.5 * xi_dot @ B @ xi_dot == pytest.approx(kinetic_energy(model, xi, xi_dot), rel=1e-8)
    straight = np.zeros(model.n_coordinates)
    for tiny in (0.0, 1e-9):
        xi = straight.copy()
        xi[6:] = tiny
        terms = [model.mass_matrix(xi), model.coriolis_matrix(xi, np.ones_like(xi)), model.gravity_vector(xi)]
        assert all(np.isfinite(t).all() for t in terms)
        assert (
            np.linalg.eigvalsh(terms[0]).min()
            > 0.5 * np.linalg.eigvalsh(model.mass_matrix(random_state(model, 3)[0])).min()
        )
        assert model.bending_angle(xi) == pytest.approx(model.arm.bending_angle(xi[6:]), abs=1e-15)
    xi, _ = random_state(model, 3, bend=1.0)
    assert model.bending_angle(xi) == pytest.approx(model.arm.bending_angle(xi[6:]), rel=1e-13)


def test_kane_coriolis_is_the_christoffel_form_and_skew(model):
    xi, xi_dot = random_state(model, 4)
    n = model.n_coordinates
    dB = np.array([fd(lambda t: model.mass_matrix(xi + t * e), 1e-4) for e in np.eye(n)])  # dB[k] = dB/dxi_k
    christoffel = np.einsum("kij,j,k->i", dB, xi_dot, xi_dot) - 0.5 * np.einsum("ijk,j,k->i", dB, xi_dot, xi_dot)
    C = model.coriolis_matrix(xi, xi_dot)
    scale = np.abs(christoffel).max()
    assert np.abs(C @ xi_dot - christoffel).max() < 1e-7 * scale
    assert np.abs(model.coriolis_vector(xi, xi_dot) - C @ xi_dot).max() < 1e-12 * scale
    N = np.einsum("kij,k->ij", dB, xi_dot) - 2 * C
    assert np.abs(N + N.T).max() < 1e-7 * np.abs(C).max()


def test_gravity_vector_is_the_gradient_of_the_potential(model):
    xi, _ = random_state(model, 5)
    n = model.n_coordinates
    grad = np.array([fd(lambda t: model.energy(xi + t * e, np.zeros(n))[1], 1e-4) for e in np.eye(n)])
    G = model.gravity_vector(xi)
    assert np.abs(G - grad).max() < 1e-8 * np.abs(G).max()
    # the potential independently: weight of the bodies at their world heights plus q^T K q / 2
    r, _, m, _ = body_poses(model, xi)
    g = model.params.environment.gravity
    U = g * (m @ r[:, 2] + model.params.uav.mass * xi[2]) + 0.5 * xi[6:] @ model.arm.stiffness_matrix @ xi[6:]
    assert model.energy(xi, np.zeros(n))[1] == pytest.approx(U, rel=1e-12)


def test_power_balance_with_every_input(model):
    """dE/dt = xi_dot . (Q of thrusts, tensions routed through the disks, a world torque and
    a world tip force) minus the Kelvin-Voigt dissipation q_dot D q_dot."""
    xi, xi_dot = random_state(model, 6)
    act = ModalActuation(model)
    rng = np.random.default_rng(7)
    inp = act.input_vector(
        thrusts=rng.uniform(0, 15, 8), tensions=(2.0, 0.5, 1.0), torque=(0.1, -0.2, 0.05), tip_force=(0.3, -0.1, 0.2)
    )
    u = act.forces(xi, inp)
    acc = model.acceleration(xi, xi_dot, u)

    def energy(t):
        k, p = model.energy(xi + t * xi_dot + 0.5 * t * t * acc, xi_dot + t * acc)
        return k + p

    dissipation = xi_dot[6:] @ model.damping_force(xi_dot)[6:]
    power = xi_dot @ u - dissipation
    assert fd(energy, 1e-4) == pytest.approx(power, rel=1e-7, abs=1e-9)
    # the inputs' power independently: the tip's world velocity against the tip force, the
    # tendon lengths' rate against the tensions
    tip_v = fd(lambda t: model.tip_position(xi + t * xi_dot))
    tendon_rate = fd(lambda t: model.arm.tendon_lengths(xi[6:] + t * xi_dot[6:], "disks")[0])
    only = act.forces(xi, act.input_vector(tensions=(2.0, 0.5, 1.0), tip_force=(0.3, -0.1, 0.2)))
    assert xi_dot @ only == pytest.approx(
        np.array([0.3, -0.1, 0.2]) @ tip_v - np.array([2.0, 0.5, 1.0]) @ tendon_rate, rel=1e-8
    )
    # the state derivative is the same equation
    y = np.concatenate([xi, xi_dot])
    d = MK.modal_state_derivative(y, inp, model.constants)
    assert np.abs(d[model.n_coordinates :] - acc).max() < 1e-10 * np.abs(acc).max()


@pytest.mark.parametrize("modes", MODES)
def test_energy_is_conserved_without_damping_or_inputs(modes):
    """Released bent and spinning, under gravity, undamped: RK4 conserves the energy to its
    order (fourth: 16 times less drift per halved step)."""
    model = ModalACMSModel(modal_params(modes, **{"arm.bending_damping": 0.0}))
    xi, xi_dot = random_state(model, 8, bend=0.3)
    xi_dot[6:] *= 0.3
    inp = ModalActuation(model).input_vector()
    y0 = np.concatenate([xi, xi_dot])
    e0 = sum(model.energy(xi, xi_dot))

    def drift(h):
        y = MK.modal_rk4_advance(y0, inp, 0.04, h, model.constants)
        n = model.n_coordinates
        return abs(sum(model.energy(y[:n], y[n:])) - e0) / abs(e0)

    coarse, fine = drift(2e-3), drift(1e-3)
    print(f"\nenergy drift over 0.04 s: {coarse:.3g} (h = 2 ms), {fine:.3g} (1 ms)")
    assert fine < 1e-7
    # fourth order at least (RK4's amplitude error on an oscillation is of fifth order: 32),
    # or at round-off already (one mode: 6e-14)
    assert coarse / fine > 12 or coarse < 1e-12


def test_momentum_is_conserved_without_gravity(model):
    params = model.params.replace(**{"environment.gravity": 0.0})
    free = ModalACMSModel(params)
    xi, xi_dot = random_state(free, 9, bend=0.3)
    xi_dot[6:] *= 0.3
    P0, H0 = momenta(free, xi, xi_dot)
    np.testing.assert_allclose(free.mass_matrix(xi)[0:3] @ xi_dot, P0, rtol=1e-9)  # conjugate to position
    n = free.n_coordinates
    y = MK.modal_rk4_advance(
        np.concatenate([xi, xi_dot]), ModalActuation(free).input_vector(), 0.02, 2.5e-4, free.constants
    )
    P1, H1 = momenta(free, y[:n], y[n:])
    np.testing.assert_allclose(P1, P0, atol=1e-9 * np.linalg.norm(P0))
    np.testing.assert_allclose(H1, H0, atol=1e-7 * np.linalg.norm(H0))


@pytest.mark.parametrize("modes", MODES)
def test_massless_arm_leaves_the_rigid_uav(modes):
    params = modal_params(modes, **{"arm.density": 1e-12, "arm.disk_mass": 0.0})
    model = ModalACMSModel(params)
    xi, xi_dot = random_state(model, 10)
    act = ModalActuation(model)
    thrusts = np.random.default_rng(11).uniform(0, 15, 8)
    u = act.forces(xi, act.input_vector(thrusts=thrusts))
    B = model.mass_matrix(xi)
    h = model.coriolis_vector(xi, xi_dot) + model.gravity_vector(xi)
    acc = np.linalg.solve(B[:6, :6], u[:6] - h[:6])  # the arm's coupling is O(1e-12)
    # Newton-Euler of the rigid UAV, written independently
    R = ref.uav_rotation(xi)
    F, tau = np.split(act.body_wrench(thrusts), 2)
    I = np.diag(params.uav.inertia)
    Q = euler_rate_matrix(xi[3], xi[4])
    w = Q @ xi_dot[3:6]
    w_dot = np.linalg.solve(I, tau - np.cross(w, I @ w))
    Qd = fd(lambda t: euler_rate_matrix(xi[3] + t * xi_dot[3], xi[4] + t * xi_dot[4]))
    np.testing.assert_allclose(acc[0:3], R @ F / params.uav.mass - [0, 0, params.environment.gravity], atol=1e-9)
    np.testing.assert_allclose(acc[3:6], np.linalg.solve(Q, w_dot - Qd @ xi_dot[3:6]), atol=1e-6)


def test_locked_arm_is_a_composite_rigid_body(model):
    xi, _ = random_state(model, 12)
    r, Rb, m, it = body_poses(model, xi)
    pq, R = xi[0:3], rotation_matrix(*xi[3:6])
    M = m.sum() + model.params.uav.mass
    S = m @ (r - pq)
    d = r - pq
    Ic = R @ np.diag(model.params.uav.inertia) @ R.T + sum(
        m[k] * (d[k] @ d[k] * np.eye(3) - np.outer(d[k], d[k]))
        + it[k] * (np.eye(3) + np.outer(Rb[k][:, 2], Rb[k][:, 2]))
        for k in range(m.size)
    )
    T = R @ euler_rate_matrix(xi[3], xi[4])
    skew = np.array([[0, -S[2], S[1]], [S[2], 0, -S[0]], [-S[1], S[0], 0]])
    B = model.mass_matrix(xi)
    np.testing.assert_allclose(B[0:3, 0:3], M * np.eye(3), rtol=1e-13)
    np.testing.assert_allclose(B[0:3, 3:6], -skew @ T, atol=1e-12 * M)
    np.testing.assert_allclose(B[3:6, 3:6], T.T @ Ic @ T, atol=1e-12 * np.abs(Ic).max())
    np.testing.assert_allclose(model.center_of_mass(xi), pq + S / M, atol=1e-15)


def test_landing_gear_on_the_ground_as_today(model):
    """The feet are on the UAV: the ground's generalized force is today's on the pose, none on the modes."""
    params = model.params.replace(**{"environment.ground": True})
    grounded, cc = ModalACMSModel(params), ACMSModel(params.replace(**{"arm.modes": 1, "arm.routing": "continuous"}))
    xi, xi_dot = random_state(grounded, 14)
    xi[2], xi[3:6] = 0.59, (0.05, -0.03, 0.4)  # feet 0.6 m below the centre: some touch
    xi_dot[0:6] *= 0.1  # slow enough that they press
    u = grounded.ground_force(xi, xi_dot)
    expected = cc.ground_force(np.concatenate([xi[0:6], [0.0, 0.0]]), np.concatenate([xi_dot[0:6], [0.0, 0.0]]))
    assert np.abs(u[0:3]).max() > 1.0
    np.testing.assert_array_equal(u[0:6], expected[0:6])
    assert not u[6:].any()


# --- one mode is today's model ------------------------------------------------------------


def test_one_mode_with_continuous_tendons_is_todays_model():
    """Given the constant-curvature model's own bodies, the modal kernels at one mode give its
    B, C, G, U, input forces and accelerations."""
    s, mass, inertia = zip(*ref.bodies(PARAMS))
    modal = ModalACMSModel(PARAMS, bodies=(s, mass, [i[0] for i in inertia]))
    cc = ACMSModel(PARAMS)
    rng = np.random.default_rng(13)
    act, modal_act = Actuation(PARAMS), ModalActuation(modal)
    for bend in (0.0, 1e-9, 0.7, 2.0):
        xi = np.concatenate([rng.normal(size=3), rng.uniform(-1, 1, 3), bend * rng.normal(size=2)])
        xi_dot = rng.normal(size=8)
        for name in ("mass_matrix", "gravity_vector"):
            a, b = getattr(modal, name)(xi), getattr(cc, name)(xi)
            assert np.abs(a - b).max() < 1e-10 * np.abs(b).max(), name
        for name in ("coriolis_matrix", "coriolis_vector"):
            a, b = getattr(modal, name)(xi, xi_dot), getattr(cc, name)(xi, xi_dot)
            assert np.abs(a - b).max() < 1e-10 * np.abs(b).max(), name
        assert modal.energy(xi, xi_dot) == pytest.approx(cc.energy(xi, xi_dot), rel=1e-12)
        loads = dict(
            thrusts=rng.uniform(0, 15, 8),
            tensions=(2.0, 0.0, 1.5),
            torque=(0.1, 0.2, -0.1),
            tip_force=(0.2, -0.3, 0.1),
            force=(1.0, 0.0, -2.0),
        )
        u = act.forces(xi, act.input_vector(**loads))
        assert np.abs(modal_act.forces(xi, modal_act.input_vector(**loads)) - u).max() < 1e-12 * np.abs(u).max()
        a, b = modal.acceleration(xi, xi_dot, u), cc.acceleration(xi, xi_dot, u)
        assert np.abs(a - b).max() < 1e-10 * np.abs(b).max()
        assert modal.tip_position(xi) == pytest.approx(cc.tip_position(xi), abs=1e-13)
        np.testing.assert_allclose(modal.tip_frame(xi), cc.tip_frame(xi), atol=1e-13)
    assert model_constants(PARAMS)[5].size == cc.constants[5].size  # the CC model rides along for the ground


# --- against the rod: the hovering vehicle --------------------------------------------------


def test_hovering_vehicle_with_a_pulled_tendon_meets_the_rod():
    """Torque-free hover with 2 N on tendon 1 routed through the disks (issue #14: the rod's
    0.4266 rad bending (issue 0.4270) and 0.1478 rad pitch (0.148); one CC section: 0.4185,
    0.146). The attitude and the modes solve G(xi)[roll, pitch, modes] = Q_tendons."""
    model = ModalACMSModel(modal_params(3))
    act = ModalActuation(model)
    inp = act.input_vector(tensions=(2.0, 0.0, 0.0))
    n = model.n_coordinates

    def state(z):
        xi = np.zeros(n)
        xi[3:5], xi[6:] = z[0:2], z[2:]
        return xi

    def residual(z):
        xi = state(z)
        r = model.gravity_vector(xi) - act.forces(xi, inp)
        return np.concatenate([r[3:5], r[6:]])

    guess = np.zeros(n - 4)
    guess[1], guess[2] = 0.1, 0.4
    sol = root(residual, guess, tol=1e-13)
    assert sol.success, sol.message
    roll, pitch = sol.x[0:2]
    bending = model.bending_angle(state(sol.x))
    rod_roll, rod_pitch, rod_shape = hover_equilibrium(RodArm.from_params(PARAMS), tensions=(2.0, 0.0, 0.0))
    print(
        f"\nhover, 3 modes: bending {bending:.5f} rad (rod {rod_shape.bending_angle:.5f}), "
        f"pitch {pitch:.5f} rad (rod {rod_pitch:.5f})"
    )
    assert bending == pytest.approx(rod_shape.bending_angle, rel=1e-3)  # found: -0.03 %
    assert pitch == pytest.approx(rod_pitch, rel=1e-3)  # found: -0.01 %
    assert abs(roll) < 1e-9


# --- the plant -----------------------------------------------------------------------------


def test_plant_refusals_name_what_is_wrong():
    """A modal Plant: genalpha unless told otherwise; the bending limit on the total turning (a
    curl past pi reads more, not less: the angle between the tangents would wrap); states
    and input vectors of another size refused by name; the controller's model one section."""
    from acms_fmu.control.asmc import AdaptiveSlidingModeController

    model = make_model(modal_params(2))
    plant = Plant(model)
    assert plant.integrator.method == "genalpha" and Plant(ACMSModel(PARAMS)).integrator.method == "rk4"
    xi = np.zeros(model.n_coordinates)
    xi[6] = 3.0
    assert plant.bending(np.r_[xi, xi * 0]) == pytest.approx(3.0, rel=1e-12)  # pure mode 0: theta
    xi[6] = 3.5  # past the end stop (pushed back from there), within the guard
    assert Plant(model, xi).bending(np.r_[xi, xi * 0]) == pytest.approx(3.5, rel=1e-12)
    for theta in (4.5, 6.0):  # the tangents' angle reads 1.78, 0.28 rad here
        xi[6] = theta
        with pytest.raises(ValueError, match="past arm.max_bending"):
            Plant(model, xi)
    with pytest.raises(ValueError, match="xi0 has 8 values; this plant has n = 10"):
        Plant(model, np.zeros(8))
    with pytest.raises(ValueError, match="input vector has 20 values"):
        plant.step_inputs(0.01, np.zeros(20))
    with pytest.raises(ParameterError, match="one section"):
        AdaptiveSlidingModeController(modal_params(2))


def test_plant_steps_the_modal_model():
    """Hovering thrusts and 2 N on tendon 1 for 0.3 s: RK4 on sub-steps within the stiffest
    mode's limit, and ROS2 at the plant's 0.01 s, converging to it at second order."""
    model = make_model(modal_params(3))
    hover = model.total_mass * model.gravity / (8 * math.cos(math.radians(PARAMS.rotors.cant_deg)))

    def run(method, max_step=0.01):
        plant = Plant(model, integrator=IntegratorSettings(method, max_step=max_step))
        assert plant.state.shape == (24,) and plant.xi.shape == (12,)
        for _ in range(30):
            plant.step(0.01, thrusts=np.full(8, hover), tensions=(2.0, 0.0, 0.0))
        return plant

    rk4 = run("rk4")
    assert rk4.max_step == pytest.approx(model.stable_rk4_step()) and rk4.max_step < 3e-3
    coarse, fine = (np.abs(run("ros2", h).xi - rk4.xi).max() for h in (0.01, 0.005))
    bending = model.bending_angle(rk4.xi)
    print(f"\nafter 0.3 s: bending {bending:.4f} rad; ROS2 against RK4: {coarse:.2e} (0.01 s), {fine:.2e} (5 ms)")
    assert 0.3 < bending < 0.8  # the arm swings past its static 0.43 rad
    assert coarse < 1e-2 and 3.0 < coarse / fine < 6.0
    with pytest.raises(ParameterError, match="dopri5"):
        Plant(model, integrator=IntegratorSettings("dopri5"))
    with pytest.raises(ParameterError, match="ros2"):
        Plant(ACMSModel(PARAMS), integrator=IntegratorSettings("ros2"))
    with pytest.raises(ValueError, match="24 finite numbers"):
        rk4.state = np.zeros(16)
