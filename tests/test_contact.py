"""Tip contact with the world's surfaces (issue #22): statics against the rod, the friction law,
energy, the surfaces' geometry and their parameters."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from scipy.optimize import fsolve

from acms_fmu.model.factory import make_model
from acms_fmu.model.kernels import contact as CK
from acms_fmu.model.params import ACMSParams, ParameterError
from acms_fmu.model.plant import IntegratorSettings, Plant
from rod_reference import RodArm, solve_rod

GRAVITY = (0.0, 0.0, -9.80665)
HOVER = [0.0, 0.0, 2.0, 0.0, 0.0, 0.0]
WALL = 0.02  # m: the wall's face beyond the straight hanging tip (x = 0)


def params_with(surfaces, modes=1, **contact):
    return ACMSParams.from_dict({"arm": {"modes": modes}, "contact": {"surfaces": surfaces, **contact}})


def wall_model(modes):
    """A wall whose face is at x = WALL, the half-space x < WALL solid: it pushes the hanging tip to +x."""
    return make_model(params_with([{"kind": "plane", "center": [WALL, 0.0, 0.0], "normal": [1.0, 0.0, 0.0]}], modes))


def static_arm(model):
    """The arm's coordinates at rest with the UAV held at HOVER: G_arm(q) = J_p^T f_contact."""
    n = model.n_coordinates

    def residual(q):
        xi = np.r_[HOVER, q]
        return (model.gravity_vector(xi) - model.contact(xi, np.zeros(n))[0])[6:]

    return np.r_[HOVER, fsolve(residual, np.zeros(n - 6), xtol=1e-13)]


def test_static_tip_on_a_wall_meets_the_rod_at_three_modes():
    """The wall's normal force bends the 3-mode arm as the Kirchhoff rod bends under that tip force (2 %)."""
    model = wall_model(3)
    xi = static_arm(model)
    _, state = model.contact(xi, np.zeros(model.n_coordinates))
    force, depth = state[CK.CONTACT_FORCE : CK.CONTACT_FORCE + 3], state[CK.CONTACT_PENETRATION]
    tip = model.tip_position(xi)
    c = model.params.contact
    assert depth == pytest.approx(WALL - tip[0], abs=1e-12)
    assert force[0] == pytest.approx(c.stiffness * depth**c.exponent, rel=1e-12)  # Hunt-Crossley at rest
    assert abs(force[1]) + abs(force[2]) == 0.0  # no friction at rest
    rod = solve_rod(RodArm.from_params(model.params), gravity=GRAVITY, tip_force=tuple(force))
    assert tip[0] == pytest.approx(rod.tip_displacement[0], rel=0.02)
    assert 0.01 < force[0] < 0.1  # N: the arm is soft against the rubber tip (0.02 N here)


def test_genalpha_presses_the_tip_at_the_arms_sub_steps():
    """The 3-mode plant's generalized-alpha takes the contact into its Newton iterations (issue
    #22): with the tip on the wall it keeps the arm's sub-steps (no 1 ms cap), with the default
    1 mm/s friction slip speed. Released 0.01 rad off its statics the arm swings into the wall
    and the vehicle, held against its weight only, is pushed off it slowly: from 0.3 s on the
    contact force is that of the same plant at 1 ms sub-steps (measured 4e-4 of the peak; the
    first touch, an impact the arm's sub-steps do not resolve, differs)."""
    model = wall_model(3)
    xi0 = static_arm(model)
    xi0[6] += 0.01  # rad: the tip off the wall
    forces = []
    for max_step in (0.01, 1e-3):
        plant = Plant(model, xi0=xi0, integrator=IntegratorSettings(method="genalpha", max_step=max_step))
        inp = plant.actuation.input_vector(force=(0.0, 0.0, model.total_mass * model.gravity))
        force = []
        for _ in range(100):
            plant.step_inputs(0.01, inp)
            force.append(model.contact(plant.xi, plant.xi_dot)[1][CK.CONTACT_FORCE])
        forces.append(np.array(force[30:]))
        if max_step == 0.01:
            assert plant.max_step == pytest.approx(model.genalpha_step())  # the arm's, not 1 ms
    assert forces[0].min() > 0.0  # in contact throughout
    assert np.abs(forces[0] - forces[1]).max() < 0.01 * forces[1].max()


@pytest.mark.parametrize("modes", [1, 3])
def test_the_contact_force_acts_through_the_exact_tip_jacobian(modes):
    """Its generalized force is the one of a held tip-force input equal to the contact's world force."""
    model = wall_model(modes)
    n = model.n_coordinates
    rng = np.random.default_rng(modes)
    xi = np.r_[0.01, -0.02, 2.0, 0.1, -0.05, 0.3, rng.normal(0.0, 0.05, n - 6)]
    xi[6] = -0.05  # bent away from the wall face (x = WALL): the tip is in it
    xi_dot = rng.normal(0.0, 0.1, n)
    u, state = model.contact(xi, xi_dot)
    assert state[CK.CONTACT_PENETRATION] > 0.0
    plant = Plant(model)
    force = state[CK.CONTACT_FORCE : CK.CONTACT_FORCE + 3]
    expected = (
        plant.actuation.forces(xi, plant.actuation.input_vector(tip_force=force))
        if modes > 1
        else model_input_forces(model, xi, plant.actuation.input_vector(tip_force=force))
    )
    assert np.allclose(u, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def model_input_forces(model, xi, inp):
    from acms_fmu.model.kernels.forces import input_forces

    return input_forces(np.asarray(xi, float), inp, model.constants)


def test_no_surfaces_no_contact():
    model = make_model(ACMSParams())
    u, state = model.contact(np.r_[HOVER, 0.3, 0.0], np.zeros(8))
    assert not u.any() and not state.any()


@pytest.mark.parametrize("ratio", [0.5, 0.9])
def test_friction_holds_a_tangential_load_below_mu_n(ratio):
    """Below mu N the tip creeps at the regularized law's speed v_s r / sqrt(1 - r^2), no faster."""
    surfaces = surfaces_of(params_with([{"kind": "plane", "center": [0, 0, 0], "normal": [0, 0, 1]}], dissipation=0.0))
    c = ACMSParams().contact
    normal = 2.0
    speed = slide(surfaces, normal, ratio * c.friction * normal, 1.0)
    assert speed == pytest.approx(c.slip_speed * ratio / math.sqrt(1.0 - ratio * ratio), rel=1e-3)


def test_friction_slips_above_mu_n():
    """Above mu N the tip slides, accelerating at (T - mu N) / m."""
    surfaces = surfaces_of(params_with([{"kind": "plane", "center": [0, 0, 0], "normal": [0, 0, 1]}], dissipation=0.0))
    c = ACMSParams().contact
    normal, mass, duration = 2.0, 0.1, 0.5
    tangential = 1.2 * c.friction * normal
    speed = slide(surfaces, normal, tangential, duration, mass)
    assert speed == pytest.approx((tangential - c.friction * normal) / mass * duration, rel=0.01)


def surfaces_of(params):
    return make_model(params).constants[-1]


def slide(surfaces, normal, tangential, duration, mass=0.1, dt=1e-4):
    """Tangential speed (m/s) after duration (s) of a point mass pressed on the floor z = 0 by
    ``normal`` (N) and pulled along x by ``tangential`` (N), from rest at its static depth
    (semi-implicit Euler on the contact law)."""
    c = ACMSParams().contact
    p = np.array([0.0, 0.0, -((normal / c.stiffness) ** (1.0 / c.exponent))])
    v = np.zeros(3)
    load = np.array([tangential, 0.0, -normal])
    for _ in range(int(round(duration / dt))):
        f = CK.point_contact(p, v, surfaces)[CK.CONTACT_FORCE : CK.CONTACT_FORCE + 3]
        v = v + dt * (f + load) / mass
        p = p + dt * v
    return float(v[0])


def swing(dissipation, friction, modes=1, duration=0.5, dt=2.5e-4):
    """The arm released bent away from a wall (face x = 0.03, solid beyond) swings its tip into
    it, the UAV held up by a constant world force equal to the weight (no bending damping): the
    mechanical energy E = K + U - F z, the contact's potential k d^(n+1) / (n+1), and the work
    of the contact force (Simpson's rule on u_contact . xi_dot)."""
    params = ACMSParams.from_dict(
        {
            "arm": {"modes": modes, "bending_damping": 0.0},
            "contact": {
                "surfaces": [{"kind": "plane", "center": [0.03, 0, 0.0], "normal": [-1, 0, 0]}],
                "dissipation": dissipation,
                "friction": friction,
            },
        }
    )
    model = make_model(params)
    n = model.n_coordinates
    xi0 = np.r_[HOVER, np.zeros(n - 6)]
    xi0[6], xi0[7] = -0.3, 0.05
    plant = Plant(model, xi0=xi0, integrator=IntegratorSettings(method="rk4", max_step=dt))
    lift = np.zeros(n)
    lift[2] = model.total_mass * model.gravity
    inp = plant.actuation.input_vector(lift)
    energy, power, times, deepest = [], [], [], 0.0
    c = params.contact
    for k in range(int(round(duration / dt)) + 1):
        if k:
            plant.step_inputs(dt, inp)
        xi, xi_dot = plant.xi, plant.xi_dot
        u, state = model.contact(xi, xi_dot)
        kinetic, potential = model.energy(xi, xi_dot)
        depth = state[CK.CONTACT_PENETRATION]
        deepest = max(deepest, depth)
        energy.append(
            (kinetic + potential - lift[2] * xi[2], c.stiffness * depth ** (c.exponent + 1) / (c.exponent + 1))
        )
        power.append(float(u @ xi_dot))
        times.append(plant.time)
    energy, power = np.array(energy), np.array(power)
    work = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(times))])
    return energy, work, deepest


def test_undamped_frictionless_contact_conserves_energy():
    energy, work, deepest = swing(0.0, 0.0)
    assert deepest > 1e-4  # the tip hit the floor
    total = energy.sum(axis=1)
    scale = energy[:, 1].max()
    assert np.abs(total - total[0]).max() < 3e-3 * scale  # measured 1.4e-3 (rk4 at 0.25 ms)
    assert np.abs(energy[:, 0] - energy[0, 0] - work).max() < 3e-2 * scale  # the spring's work, returned


def test_damping_dissipates_what_the_power_balance_says():
    energy, work, deepest = swing(0.2, 0.6)
    assert deepest > 1e-4
    mechanical = energy[:, 0] - energy[0, 0]
    scale = energy[:, 1].max()
    assert np.abs(mechanical - work).max() < 3e-2 * scale  # measured 2.3e-2
    lost = energy[0].sum() - energy[-1].sum()
    assert lost > 0.3 * scale  # the impact lost energy to damping and friction


@pytest.mark.parametrize(
    "surface, point, depth, normal",
    [
        ({"kind": "plane", "center": [0, 0, 1], "normal": [0, 0, 2]}, [0.3, 0.2, 0.99], 0.01, [0, 0, 1]),
        ({"kind": "box", "center": [1, 0, 0], "size": [0.2, 0.4, 0.6]}, [0.91, 0.05, 0.0], 0.01, [-1, 0, 0]),
        ({"kind": "box", "center": [1, 0, 0], "size": [0.2, 0.4, 0.6]}, [1.0, 0.05, 0.28], 0.02, [0, 0, 1]),
        (
            {"kind": "cylinder", "center": [0, 0, 0], "axis": [0, 1, 0], "radius": 0.1, "length": 2.0},
            [0.06, 0.3, 0.0],
            0.04,
            [1, 0, 0],
        ),
        (
            {"kind": "cylinder", "center": [0, 0, 0], "axis": [0, 1, 0], "radius": 0.1, "length": 2.0},
            [0.0, -0.995, 0.01],
            0.005,
            [0, -1, 0],
        ),
    ],
)
def test_surface_geometry(surface, point, depth, normal):
    row = surfaces_of(params_with([surface]))[0]
    phi, n = CK.surface_gap(np.array(point, float), row)
    assert phi == pytest.approx(-depth, abs=1e-12)
    assert np.allclose(n, normal)


def test_outside_a_box_or_cylinder_no_contact():
    rows = surfaces_of(
        params_with(
            [
                {"kind": "box", "center": [1, 0, 0], "size": [0.2, 0.4, 0.6]},
                {"kind": "cylinder", "center": [0, 0, 0], "axis": [0, 0, 1], "radius": 0.1},
            ]
        )
    )
    state = CK.point_contact(np.array([0.5, 0.5, 0.0]), np.ones(3), rows)
    assert not state.any()
    assert CK.surface_gap(np.array([1.3, 0.0, 0.0]), rows[0])[0] == pytest.approx(0.2)


@pytest.mark.parametrize(
    "surface, message",
    [
        ({"kind": "sphere"}, "contact.surfaces[1].kind"),
        ({"kind": "plane", "normal": [0, 0, 0]}, "contact.surfaces[1].normal"),
        ({"kind": "box", "size": [1, -1, 1]}, "contact.surfaces[1].size"),
        ({"kind": "cylinder", "radius": 0.0}, "contact.surfaces[1].radius"),
        ({"kind": "plane", "color": "red"}, "contact.surfaces[1].color"),
        ({"kind": "plane", "center": [0, "a", 0]}, "contact.surfaces[1].center"),
    ],
)
def test_bad_surfaces_are_refused_by_name(surface, message):
    with pytest.raises(ParameterError, match=message.replace("[", r"\[").replace("]", r"\]")):
        params_with([surface])


def test_bad_contact_law_refused_by_name():
    with pytest.raises(ParameterError, match="contact.modulus"):
        params_with([], modulus=-1.0)
    with pytest.raises(ParameterError, match="contact.tip_radius"):
        params_with([], tip_radius=0.0)
    with pytest.raises(ParameterError, match="contact.friction"):
        params_with([], friction=-0.1)


def test_surfaces_round_trip_through_toml():
    params = params_with([{"kind": "box", "center": [1, 0, 0.5], "size": [0.2, 0.4, 0.6]}])
    again = ACMSParams.from_dict(tomllib.loads(params.to_toml()))
    assert again == params


def test_world_surfaces_in_a_scenario_are_recorded():
    """[[world.surfaces]]: a table 0.3 mm into the hovering arm's tip; the recorded contact
    columns are the model's contact of the recorded state (in process, compiled loop)."""
    from acms_fmu.sim.scenario import build_scenario
    from acms_fmu.sim.simulate import run_closed_loop

    tip_z = make_model(ACMSParams()).tip_position(np.r_[HOVER, 0.0, 0.0])[2]
    data = {
        "name": "table",
        "duration": 0.3,
        "step": 0.01,
        "trajectory": {"kind": "hover", "position": HOVER[:3]},
        "initial": {"position": HOVER[:3]},
        "world": {"surfaces": [{"kind": "box", "center": [0.0, 0.0, tip_z - 0.5 + 3e-4], "size": [1.0, 1.0, 1.0]}]},
    }
    scenario = build_scenario(data)
    assert scenario.plant.contact.surfaces[0].kind == "box"
    rec, metrics = run_closed_loop(scenario, progress=False)
    assert metrics["status"] == "completed"
    tab = rec.table()
    assert tab["contact_fz"][0] > 0.5 and tab["contact_penetration"][0] == pytest.approx(3e-4, rel=1e-6)
    model = make_model(scenario.plant)
    k = len(tab["t"]) // 2
    xi = np.array([tab[n][k] for n in ("x", "y", "z", "roll", "pitch", "yaw", "ux", "uy")])
    xi_dot = np.array([tab[f"{n}_dot"][k] for n in ("x", "y", "z", "roll", "pitch", "yaw", "ux", "uy")])
    expected = model.contact(xi, xi_dot)[1]
    assert [
        tab[c][k] for c in ("contact_fx", "contact_fy", "contact_fz", "contact_penetration", "contact_slip")
    ] == list(expected)
    with pytest.raises(ParameterError, match="world.colour"):
        build_scenario({**data, "world": {"colour": 1}})
    with pytest.raises(ParameterError, match=r"plant.contact.surfaces\[1\].kind"):
        build_scenario({**data, "world": {"surfaces": [{"kind": "torus"}]}})
