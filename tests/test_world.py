"""The world to fly in (issue 21): the rotors' speed lag, the air's drag and the wind, each
against an independent computation: the analytic first-order response, the closed-form
terminal velocity, the power of the drag forces at the points they act at (finite differences
of this project's Python kinematics), MIL-HDBK-1797's Dryden spectra (scipy's Welch), and
rotorpy's equations (tests/rotorpy_reference.py)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from scipy.signal import welch

import rotorpy_reference as rp
from acms_fmu.model.actuation import Actuation
from acms_fmu.model.rotor_geometry import rotor_positions
from acms_fmu.model.dynamics import ACMSModel
from acms_fmu.model.kernels import aero, forces, step
from acms_fmu.model.kinematics import rotation_matrix
from acms_fmu.model.params import ACMSParams, ParameterError
from acms_fmu.model.plant import IntegratorSettings, Plant
from acms_fmu.model.wind import WindField, WindSettings, dryden_psd, dryden_scales, gust_shape

TAU = 0.02
LAGGED = ACMSParams().replace(**{"rotors.time_constant": TAU})
#: every drag on (the docs' recommended values for this octarotor)
DRAG = {
    "uav.frontal_area": [0.04, 0.05, 0.12],
    "arm.drag_coefficient": 1.2,
    "rotors.drag_coefficient": 1.2e-4,
    "rotors.inflow_coefficient": 2.3e-4,
}


def hover_thrust(model):
    p = model.params
    return model.total_mass * model.gravity / (p.rotors.count * math.cos(math.radians(p.rotors.cant_deg)))


# --- rotors ------------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["rk4", "dopri5"])
def test_rotor_step_response_is_first_order(method):
    """Speeds start at their first command, then follow a step of the command as
    w_c + (w_0 - w_c) exp(-t / tau) (to rounding), limited to [w_min, w_max]."""
    params = LAGGED.replace(**{"rotors.min_speed": 300.0})
    plant = Plant(ACMSModel(params), integrator=IntegratorSettings(method))
    k_f = params.rotors.thrust_coefficient
    T0 = hover_thrust(plant.model)
    T1 = np.full(8, 1.3 * T0)
    T1[0], T1[1] = 20.0, 0.0  # above max_thrust (the Python API does not refuse it) and below idle
    plant.step(0.01, thrusts=np.full(8, T0))
    w0 = math.sqrt(T0 / k_f)
    assert np.allclose(plant.rotor_speeds, w0, rtol=1e-14)
    w_c = np.sqrt(T1 / k_f)
    w_c[0], w_c[1] = params.rotors.max_speed, params.rotors.min_speed
    for k in range(1, 11):
        plant.step(0.01, thrusts=T1)
        expected = w_c + (w0 - w_c) * math.exp(-0.01 * k / TAU)
        assert np.abs(plant.rotor_speeds - expected).max() < 1e-11 * w0


#: a free-floating vehicle whose rotors spin one way and push with a negligible thrust: no
#: external torque on it but the thrusts' 1e-9 N, so its total angular momentum is conserved
SPINNING = {
    "rotors.inertia": 1e-4,
    "rotors.spin_signs": [1] * 8,
    "rotors.torque_ratio": 0.0,
    "rotors.max_thrust": 1e-9,
    "environment.gravity": 0.0,
}


def total_angular_momentum(model, plant, thrusts):
    """The world angular momentum about the origin (kg m^2/s) of the UAV, the arm and the
    rotors' spin, from the generalized momentum B xi_dot: its position rows are the linear
    momentum P (world), its Euler-angle rows Q^T L_c (L_c about the UAV's centre, F_q), so
    L = p x P + R_q (L_c + J_r sum_i w_i s_i) with s_i = -Gamma_i n_i (an independent sum
    of this project's rotor geometry; the speeds the state's, or the commanded ones of ideal
    rotors)."""
    from acms_fmu.model.kinematics import euler_rate_matrix
    from acms_fmu.model.rotor_geometry import rotor_axes

    xi, xi_dot = plant.xi, plant.xi_dot
    momentum = model.mass_matrix(xi) @ xi_dot
    R = rotation_matrix(*xi[3:6])
    L_c = np.linalg.solve(euler_rate_matrix(*xi[3:5]).T, momentum[3:6])
    rotors = model.params.rotors
    spin = -np.asarray(rotors.gamma, dtype=float)[:, None] * rotor_axes(rotors)
    speeds = plant.rotor_speeds if plant.rotor_speeds.size else np.sqrt(thrusts / rotors.thrust_coefficient)
    h = rotors.inertia * (speeds[:, None] * spin).sum(axis=0)
    return np.cross(xi[0:3], momentum[0:3]) + R @ (L_c + h), R @ h


def angular_momentum_drift(lag, max_step):
    """(|L(2 s) - L(0)|, |h(2 s) - h(0)|) / |h(0)| of a tumbling SPINNING vehicle, with rotors
    ideal (lag 0) or spinning down to half speed with the lag (s)."""
    params = ACMSParams().replace(**SPINNING, **{"rotors.time_constant": lag})
    model = ACMSModel(params)
    xi_dot0 = np.zeros(8)
    xi_dot0[3:6] = (0.6, -0.4, 0.3)  # rad/s
    plant = Plant(model, xi_dot0=xi_dot0, integrator=IntegratorSettings("rk4", max_step=max_step))
    full = np.full(8, params.rotors.max_thrust)
    plant.step(0.01, thrusts=full)  # the rotors start at their first command
    L0, h0 = total_angular_momentum(model, plant, full)
    command = 0.25 * full if lag else full
    for _ in range(200):
        plant.step(0.01, thrusts=command)
    L1, h1 = total_angular_momentum(model, plant, command)
    size = np.linalg.norm(h0)  # J_r w_max 8 cos(cant) = 0.75 kg m^2/s
    return np.linalg.norm(L1 - L0) / size, np.linalg.norm(h1 - h0) / size


def test_rotor_spin_momentum_conserves_angular_momentum():
    """Rotors with spin inertia on a tumbling vehicle: the gyroscopic torque, and with a lag the
    spin-down's reaction, keep the total angular momentum of vehicle and rotors constant while
    the rotors' own momentum turns with the UAV (ideal rotors: by 2.4 %) or halves (the lag):
    without either torque nothing would take the difference. Ideal rotors conserve it to the
    thrusts' own 1e-9 N torques (3e-9); with the lag the body's share of the reaction is RK4's
    (4th order: the speeds themselves are exact), 7e-6 at 0.01 s, 16x less at half the step."""
    drift, turned = angular_momentum_drift(0.0, 0.01)
    assert turned > 0.01 and drift < 1e-7
    drift, turned = angular_momentum_drift(0.05, 0.01)
    assert turned > 0.4 and drift < 3e-5
    assert angular_momentum_drift(0.05, 0.005)[0] < drift / 8.0


def test_lagged_thrust_is_kf_w2_and_ideal_rotors_have_no_state():
    """After many time constants the lagged rotors' force equals the ideal rotors' (thrust
    k_f w^2, torque k k_f w^2); ideal rotors keep the paper's 16-entry state."""
    ideal, lagged = Plant(), Plant(ACMSModel(LAGGED))
    assert ideal.state.size == 16 and lagged.state.size == 24
    T = np.linspace(4.0, 6.0, 8)
    lagged.step(0.01, thrusts=T)
    lagged.step(0.5, thrusts=T * 1.1)  # 25 tau: settled
    y = lagged.state
    u_lag = step.applied_forces(
        y, lagged.actuation.input_vector(thrusts=T * 1.1), lagged.model.constants, np.empty(24), True
    )
    u_ideal = Actuation().forces(y[:8], Actuation().input_vector(thrusts=T * 1.1))
    assert np.allclose(u_lag, u_ideal, rtol=1e-9, atol=1e-9)


# --- drag -------------------------------------------------------------------------------
def test_terminal_velocity_under_body_drag():
    """A vehicle falling level with no thrust: v(t) = v_t tanh(g t / v_t), v_t = sqrt(m g / c_z),
    c_z = rho C_d A_z / 2 (the arm hangs straight and falls with it)."""
    params = ACMSParams().replace(**{"uav.frontal_area": [0.04, 0.04, 0.12], "arm.bending_damping": 0.0})
    plant = Plant(ACMSModel(params))
    m, g = plant.model.total_mass, plant.model.gravity
    c = 0.5 * params.environment.air_density * params.uav.drag_coefficient * 0.12
    v_t = math.sqrt(m * g / c)
    for k in range(1, 2001):
        plant.step(0.01)
        v = -plant.xi_dot[2]
        assert v == pytest.approx(v_t * math.tanh(g * 0.01 * k / v_t), rel=1e-8)
    assert v == pytest.approx(v_t, rel=1e-6)  # 20 s: tanh(9.3)


def _point_velocity(fn, xi, xi_dot, eps=1e-6):
    return (fn(xi + eps * xi_dot) - fn(xi - eps * xi_dot)) / (2 * eps)


def drag_power(params, xi, xi_dot, wind, speeds):
    """sum F . v of every drag force at the point it acts at, from this project's Python
    kinematics (rotation_matrix, ACMSModel.arm_points) differentiated numerically."""
    model = ACMSModel(params)
    rho = params.environment.air_density
    R = rotation_matrix(*xi[3:6])
    v = xi_dot[:3]
    va = R.T @ (v - wind)
    c = 0.5 * rho * params.uav.drag_coefficient * np.asarray(params.uav.frontal_area)
    power = (R @ (-np.linalg.norm(va) * c * va)) @ v
    rot = params.rotors
    from acms_fmu.model.rotor_geometry import rotor_axes

    for r, n, w in zip(rotor_positions(rot), rotor_axes(rot), speeds):
        hub_v = _point_velocity(lambda x: x[:3] + rotation_matrix(*x[3:6]) @ r, xi, xi_dot)
        vb = R.T @ (hub_v - wind)
        axial = vb @ n
        H = -w * (rot.drag_coefficient * (vb - axial * n) + rot.inflow_coefficient * axial * n)
        power += (R @ H) @ hub_v
    arm = params.arm
    s, wts = np.polynomial.legendre.leggauss(arm.quadrature_nodes)
    s = 0.5 * arm.length * (s + 1.0)
    for si, wi in zip(s, 0.5 * arm.length * wts):
        pv = _point_velocity(lambda x: model.arm_points(x, [si])[0], xi, xi_dot)
        h = 1e-6
        t = (model.arm_points(xi, [si + h])[0] - model.arm_points(xi, [si - h])[0]) / (2 * h)
        t /= np.linalg.norm(t)
        rel = pv - wind
        vn = rel - (rel @ t) * t
        power += (-0.5 * rho * arm.drag_coefficient * 2 * arm.backbone_radius * wi * np.linalg.norm(vn) * vn) @ pv
    return power


def test_drag_power_is_sum_of_force_dot_velocity(model):
    """u_aero . xi_dot equals sum F . v over the body, the rotor hubs and the backbone nodes
    (their velocities from finite differences of the Python kinematics), in wind; and the
    plant's step, which adds the backbone's drag inside the body sums, accelerates as these
    forces say (without the backbone's share it would not)."""
    params = ACMSParams().replace(**DRAG)
    m = ACMSModel(params)
    act = Actuation(params)
    rng = np.random.default_rng(3)
    for _ in range(5):
        xi = np.concatenate([rng.uniform(-1, 1, 3), rng.uniform(-0.6, 0.6, 3), rng.uniform(-1.5, 1.5, 2)])
        xi_dot = rng.uniform(-3, 3, 8)
        wind = rng.uniform(-5, 5, 3)
        T = rng.uniform(1, 10, 8)
        inp = act.input_vector(thrusts=T, wind=wind)
        speeds = inp[forces.INPUT_ROTOR_SPEED : forces.INPUT_ROTOR_SPEED + 8]
        u = aero.aero_forces(xi, xi_dot, inp, speeds, m.constants, True)
        expected = drag_power(params, xi, xi_dot, wind, speeds)
        assert u @ xi_dot == pytest.approx(expected, rel=1e-6, abs=1e-9)
        # the plant's step takes the backbone's drag in the body sums: the same acceleration
        # (to the rounding of a solve with B, whose condition number is about 1e4)
        y = np.concatenate([xi, xi_dot])
        fused = step.state_derivative(y, inp, m.constants)[8:16]
        apart = m.acceleration(xi, xi_dot, step.applied_forces(y, inp, m.constants, np.empty(16), True))
        np.testing.assert_allclose(fused, apart, rtol=0, atol=1e-10 * np.abs(apart).max())
        assert (
            np.abs(
                fused - m.acceleration(xi, xi_dot, step.applied_forces(y, inp, m.constants, np.empty(16), False))
            ).max()
            > 1e-6
        )


def test_energy_lost_is_drag_work():
    """A tumbling, falling vehicle in still air without damping: E(t) - E(0) = int u_aero .
    xi_dot dt = -int sum c |v|^3 (trapezoid over fine steps), the drag being all that works."""
    params = ACMSParams().replace(**{**DRAG, "arm.bending_damping": 0.0})
    plant = Plant(
        ACMSModel(params),
        np.array([0, 0, 0, 0.2, -0.1, 0, 0.3, -0.2]),
        np.array([1.0, -2.0, 0.5, 1.0, -0.5, 2.0, 3.0, -1.0]),
        IntegratorSettings(max_step=1e-3),
    )
    inp = plant.actuation.input_vector(thrusts=np.full(8, 3.0))
    c = plant.model.constants
    speeds = inp[forces.INPUT_ROTOR_SPEED : forces.INPUT_ROTOR_SPEED + 8]
    drag, thrust, energy = [], [], []
    for _ in range(500):
        y = plant.state
        drag.append(aero.aero_forces(y[:8], y[8:], inp, speeds, c, True) @ y[8:])
        thrust.append(plant.actuation.forces(y[:8], inp) @ y[8:])
        energy.append(sum(plant.model.energy(y[:8], y[8:])))
        plant.step_inputs(1e-3, inp)
    y = plant.state
    drag.append(aero.aero_forces(y[:8], y[8:], inp, speeds, c, True) @ y[8:])
    thrust.append(plant.actuation.forces(y[:8], inp) @ y[8:])
    energy.append(sum(plant.model.energy(y[:8], y[8:])))
    work = np.trapezoid(np.add(drag, thrust), dx=1e-3)
    assert energy[-1] - energy[0] == pytest.approx(work, rel=1e-5)
    assert max(drag) < 0.0  # still air: the drag only takes energy
    assert -np.trapezoid(drag, dx=1e-3) > 0.05 * abs(energy[-1] - energy[0])  # and takes a fair share


def test_drag_off_changes_nothing():
    """Zero drag coefficients (the defaults) and any wind: the paper's plant to the bit."""
    a, b = Plant(), Plant()
    T = np.linspace(4.0, 6.0, 8)
    for _ in range(5):
        a.step(0.01, thrusts=T)
        b.step(0.01, thrusts=T, wind=[5.0, -3.0, 1.0])
    assert np.array_equal(a.state, b.state)


# --- inputs ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "key, value, name",
    [
        ("force", [0, 1e308, 0], "force[2]"),
        ("wind", [0, 0, np.nan], "wind[3]"),
        ("wind", [300.0, 0, 0], "wind[1]"),
        ("thrusts", [-1.0] + [1.0] * 7, "thrust[1]"),
        ("tip_force", [0, 0, -2e6], "tip_force[3]"),
    ],
)
def test_input_packing_refuses_absurd_inputs_by_name(key, value, name):
    with pytest.raises(ValueError, match=rf"input {re.escape(name)} =|{name.split('[')[0]} must be"):
        Actuation().input_vector(**{key: value})


# --- wind --------------------------------------------------------------------------------
def test_dryden_spectrum_and_variance():
    """Seeded Dryden turbulence against MIL-HDBK-1797: the Welch PSD within 10 % in each decade
    band below a tenth of Nyquist, and the variance of each axis within 5 %."""
    settings = WindSettings(mean=(6.0, 0.0, 0.0), turbulence_intensity=1.5, turbulence_height=20.0, seed=7)
    scales, sigmas = dryden_scales(settings.turbulence_height, settings.turbulence_intensity)
    dt = 0.05
    w = WindField(settings, dt).steps(0, 1_000_000) - np.asarray(settings.mean)
    for axis in range(3):
        x = w[:, axis]
        assert x.var() == pytest.approx(sigmas[axis] ** 2, rel=0.05)
        f, P = welch(x, fs=1.0 / dt, nperseg=2**15)
        omega, psd = 2 * np.pi * f, P / (2 * np.pi)  # per rad/s, one-sided
        for lo in (0.01, 0.1, 1.0):
            band = (omega >= lo) & (omega < 10 * lo)
            measured = np.trapezoid(psd[band], omega[band])
            spec = np.trapezoid(dryden_psd(omega[band], axis, scales[axis], sigmas[axis], 6.0), omega[band])
            assert measured == pytest.approx(spec, rel=0.10), (axis, lo)


def test_wind_does_not_depend_on_how_it_is_asked():
    """Chunks of any size (the compiled loop's) or one step at a time (the Python loop's), or
    out of order: the same seeded wind."""
    settings = WindSettings(mean=(3.0, 1.0, 0.0), gust_amplitude=(0, 2, 0), turbulence_intensity=1.0, seed=5)
    whole = WindField(settings, 0.01).steps(0, 500)
    field = WindField(settings, 0.01)
    parts = [
        field.steps(0, 1),
        field.steps(1, 38),
        *(field.steps(k, k + 1) for k in range(38, 100)),
        field.steps(100, 500),
    ]
    np.testing.assert_array_equal(np.vstack(parts), whole)
    np.testing.assert_array_equal(WindField(settings, 0.01).steps(250, 260), whole[250:260])


def test_dryden_scales_follow_the_handbook():
    """L_w = h, L_u = 2 L_v = h / (0.177 + 0.000823 h)^1.2, sigma_w / sigma_u = (0.177 + 0.000823 h)^0.4
    (h in ft): at 100 ft, L_u = 100 / 0.2593^1.2 = 505 ft."""
    (L_u, L_v, L_w), (s_u, s_v, s_w) = dryden_scales(100 * 0.3048, 2.0)
    assert L_u / 0.3048 == pytest.approx(100 / 0.2593**1.2, rel=1e-12)
    assert L_v == L_u / 2 and L_w == pytest.approx(30.48)
    assert s_w / s_u == pytest.approx(0.2593**0.4)


def test_gust_is_one_minus_cosine():
    t = np.array([0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 5.0])
    shape = gust_shape(t, 1.0, 1.0, 0.5)  # up 1..2 s, held to 2.5 s, down to 3.5 s
    assert np.allclose(shape, [0, 0, 0.5, 1.0, 1.0, 0.5, 0.0, 0.0])
    field = WindField(WindSettings(mean=(1.0, 0, 0), gust_amplitude=(0, 2.0, 0), gust_start=1.0), 0.5)
    assert np.allclose(field.steps(0, 6)[:, 1], 2.0 * gust_shape(np.arange(6) * 0.5, 1.0, 1.0, 0.0))
    with pytest.raises(ParameterError, match="wind.turbulence"):
        WindSettings(turbulence_intensity=1.0)  # no airspeed to carry it


# --- rotorpy ------------------------------------------------------------------------------
def hummingbird() -> ACMSParams:
    """rotorpy's Hummingbird as this model's 4-rotor, uncanted vehicle (its 0.5 m arm kept: the
    wrench of the rotors and the air on the UAV does not depend on it)."""
    p = rp.HUMMINGBIRD
    return ACMSParams().replace(**rp.plant_overrides(p, p["arm_length"], ACMSParams().environment.air_density))


def test_rotorpy_anchor():
    """The Hummingbird's rotor speeds under a step of commands, its thrust and its body and
    rotor drag agree with rotorpy's equations to 1e-9 (the same equations: far within the
    issue's 1 %); rotorpy's rotor i is this model's (positions and spins passed to it)."""
    params = hummingbird()
    p = rp.HUMMINGBIRD
    plant = Plant(ACMSModel(params), integrator=IntegratorSettings(max_step=1e-3))
    k_f = params.rotors.thrust_coefficient
    assert k_f == pytest.approx(p["k_eta"], rel=1e-12)
    w_start = np.array([900.0, 950.0, 1000.0, 1050.0])
    w_cmd = np.array([1200.0, 800.0, 1600.0, 0.0])
    wind = np.array([3.0, -2.0, 0.5])
    plant.step(0.01, thrusts=k_f * w_start**2, wind=wind)
    times = np.arange(1, 21) * 0.002
    expected = rp.rotor_speeds(p, w_start, w_cmd, times)
    for k in range(20):
        plant.step(0.002, thrusts=k_f * w_cmd**2, wind=wind)
        assert np.allclose(plant.rotor_speeds, expected[k], rtol=1e-9)
    # the wrench on the UAV at a moving state: this model's u, back to F_q
    xi = np.array([0.0, 0.0, 1.0, 0.1, -0.2, 0.3, 0.0, 0.0])
    xi_dot = np.array([2.0, -1.0, 0.5, 0.4, -0.3, 0.2, 0.0, 0.0])
    y = np.concatenate([xi, xi_dot, plant.rotor_speeds])
    inp = plant.actuation.input_vector(thrusts=k_f * w_cmd**2, wind=wind)
    u = step.applied_forces(y, inp, plant.model.constants, np.empty(y.size), True)
    wrench = forces.body_wrench(xi, u)
    R = rotation_matrix(*xi[3:6])
    from acms_fmu.model.kinematics import euler_rate_matrix

    rates = euler_rate_matrix(xi[3], xi[4]) @ xi_dot[3:6]
    gamma = np.asarray(params.rotors.gamma, dtype=float)
    F, M, D = rp.body_wrench(
        p, rotor_positions(params.rotors), gamma, rates, plant.rotor_speeds, R.T @ (xi_dot[:3] - wind)
    )
    assert np.allclose(wrench[:3], F, rtol=1e-9, atol=1e-12)
    assert np.allclose(wrench[3:], M, rtol=1e-9, atol=1e-12)
    body_only = aero.aero_forces(xi, xi_dot, inp, np.zeros(4), plant.model.constants, True)  # rotors at rest: no H
    assert np.allclose(forces.body_wrench(xi, body_only)[:3], D, rtol=1e-9)


# --- the closed loop ----------------------------------------------------------------------
def test_hover_in_wind_balances_the_drag():
    """The ASMC hovering in a steady 4 m/s wind with body drag only: the rotors' world force
    along the wind cancels the drag c_x |W| W (the octarotor stays level: its canted rotors
    push sideways), once settled (measured: to 2e-16, level to 2e-16 rad)."""
    from acms_fmu.sim.scenario import build_scenario
    from acms_fmu.sim.simulate import run_closed_loop

    scenario = build_scenario(
        {
            "name": "hover-wind",
            "duration": 12.0,
            "step": 0.01,
            "plant": {"uav": {"frontal_area": [0.05, 0.05, 0.12]}},
            "wind": {"mean": [4.0, 0.0, 0.0]},
        }
    )
    rec, metrics = run_closed_loop(scenario, False)
    assert metrics["status"] == "completed"
    tab = rec.table()
    params = scenario.plant
    A = Actuation(params).A
    c_x = 0.5 * params.environment.air_density * params.uav.drag_coefficient * 0.05
    last = -1
    T = np.array([tab[f"thrust_{i}"][last] for i in range(1, 9)])
    xi = np.array([tab[n][last] for n in ("x", "y", "z", "roll", "pitch", "yaw", "ux", "uy")])
    force_world = rotation_matrix(*xi[3:6]) @ (A @ T)[:3]
    assert force_world[0] == pytest.approx(-c_x * 4.0**2, rel=1e-6)
    assert max(abs(xi[3]), abs(xi[4])) < 1e-9


def test_helix_in_turbulence_flies_every_seed():
    """The shipped helix-turbulence (20 ms rotor lag, drag, 3 m/s Dryden turbulence on a
    2 m/s wind) over five turbulence seeds: every flight completes and tracks to a few mm
    (measured 1.5-3.6 mm rms per axis over seeds 0-9). With the paper's 12 rad/s attitude
    bandwidth, seed 0 is lost at t = 25.2 s (the scenario's comment): that flight is the
    control that shows the test can fail."""
    from acms_fmu.sim.scenario import load_scenario
    from acms_fmu.sim.simulate import run_closed_loop

    for seed in range(5):
        _, m = run_closed_loop(load_scenario("helix-turbulence", [f"wind.turbulence.seed={seed}"]), progress=False)
        assert m["status"] == "completed", (seed, m.get("reason"))
        assert max(m["position_rms_m"]) < 0.01 and max(m["arm_rms_rad"]) < 0.02, seed
    _, paper = run_closed_loop(
        load_scenario("helix-turbulence", ["controller.bandwidth=[4, 4, 4, 12, 12, 12, 6, 6]"]), progress=False
    )
    assert paper["status"] == "diverged"
