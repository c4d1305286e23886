"""The arm's bending end stop at arm.max_bending (docs/model.md, "The bending end stop"): a
stiff, critically damped, one-sided spring on the bending past the limit, in the compiled
kernels of both arm models. Short of the limit it adds exactly nothing; past it it pushes
back, conserves energy in its spring and dissipates in its damper; a full tendon pull from
rest ends at (or, pulled harder than the default 14 N, just past) the limit and the run goes
on; only a state a whole radian past the stop is refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

from acms_fmu import ACMSParams, Actuation, Plant, make_model
from acms_fmu.model.kernels import layout, outputs
from acms_fmu.model.kernels import modal as MK
from acms_fmu.model.integrators import IntegrationError
from acms_fmu.model.modal_dynamics import ModalActuation

PARAMS = ACMSParams()
LIMIT = PARAMS.arm.max_bending
K_STOP = PARAMS.arm.stop_stiffness
MODES = (1, 3)


def params(modes: int, **changes) -> ACMSParams:
    return PARAMS.replace(**{"arm.modes": modes, **changes})


def bent(model, theta: float, direction: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """A random pose and rates with mode 0 bent to theta towards direction (rad), the higher
    modes straight (so that the bending, |u| or the total turning, is theta)."""
    n = model.n_coordinates
    xi = np.zeros(n)
    xi[0:3] = rng.uniform(-1, 1, 3)
    xi[3:6] = rng.uniform(-0.5, 0.5, 3)
    xi[6:8] = theta * math.cos(direction), theta * math.sin(direction)
    return xi, rng.uniform(-0.5, 0.5, n)


def stop_scalars(model) -> tuple[float, float]:
    """(k_s, c_s) as the model's kernels hold them."""
    if model.modal:
        s = model.constants[MK.MODAL_SCALARS]
        return s[MK.MODAL_SCALAR_STOP_STIFFNESS], s[MK.MODAL_SCALAR_STOP_DAMPING]
    s = model.constants[layout.MODEL_SCALARS]
    return s[layout.SCALAR_STOP_STIFFNESS], s[layout.SCALAR_STOP_DAMPING]


def generalized_forces(model, xi, thrusts, tensions) -> np.ndarray:
    if model.modal:
        act = ModalActuation(model)
        return act.forces(xi, act.input_vector(thrusts=thrusts, tensions=tensions))
    return Actuation(model.params).generalized_forces(xi, thrusts, tensions)


@pytest.mark.parametrize("modes", MODES)
def test_short_of_the_limit_the_stop_changes_nothing_bit_for_bit(modes):
    """Bent up to 1e-9 rad short of the limit, every kernel result is the one of a model
    without a stop (stiffness 0), to the last bit: the paper's runs are unchanged."""
    with_stop, without = make_model(params(modes)), make_model(params(modes, **{"arm.stop_stiffness": 0.0}))
    assert stop_scalars(with_stop)[0] == K_STOP and stop_scalars(without) == (0.0, 0.0)
    rng = np.random.default_rng(3)
    thrusts, tensions = rng.uniform(0, 15, 8), (14.0, 3.0, 0.0)
    for theta in (0.0, 1.0, 3.0, LIMIT - 1e-9):
        xi, xi_dot = bent(with_stop, theta, rng.uniform(0, 2 * math.pi), rng)
        u = generalized_forces(with_stop, xi, thrusts, tensions)
        for a, b in (
            (with_stop.acceleration(xi, xi_dot, u), without.acceleration(xi, xi_dot, u)),
            (with_stop.gravity_vector(xi), without.gravity_vector(xi)),
            (with_stop.energy(xi, xi_dot), without.energy(xi, xi_dot)),
        ):
            assert np.array_equal(a, b)
    if modes == 1:  # and the plant's outputs (the FMU's and the bridge's sensors)
        inp = Actuation(PARAMS).input_vector(thrusts=thrusts, tensions=tensions)
        y = np.concatenate(bent(with_stop, LIMIT - 1e-9, 0.3, rng))
        assert np.array_equal(
            outputs.plant_outputs(y, inp, with_stop.constants), outputs.plant_outputs(y, inp, without.constants)
        )


@pytest.mark.parametrize("modes", MODES)
def test_past_the_limit_the_stop_pushes_back_from_its_potential(modes):
    """At rest 0.05 rad past the limit, in any direction: the stop's generalized force is
    k_s d along the bending direction (for the modal arm along the gradient of the total
    turning, which for a pure mode 0 is mode 0's direction) and its energy k_s d^2 / 2."""
    with_stop, without = make_model(params(modes)), make_model(params(modes, **{"arm.stop_stiffness": 0.0}))
    rng = np.random.default_rng(5)
    d = 0.05
    for direction in (0.0, 2.0, -2.5):
        xi, _ = bent(with_stop, LIMIT + d, direction, rng)
        push = with_stop.gravity_vector(xi) - without.gravity_vector(xi)
        expected = np.zeros(with_stop.n_coordinates)
        expected[6:8] = K_STOP * d * math.cos(direction), K_STOP * d * math.sin(direction)
        np.testing.assert_allclose(push, expected, rtol=1e-9, atol=1e-12)
        energy = with_stop.energy(xi, 0 * xi)[1] - without.energy(xi, 0 * xi)[1]
        assert energy == pytest.approx(0.5 * K_STOP * d * d, rel=1e-9)
        # at rest the damper adds nothing: the acceleration differs by B^-1 of the push
        zero = np.zeros(with_stop.n_coordinates)
        difference = with_stop.acceleration(xi, zero, zero) - without.acceleration(xi, zero, zero)
        np.testing.assert_allclose(with_stop.mass_matrix(xi) @ difference, -push, atol=1e-9)


def energy_rate(model, xi, xi_dot, acc, h=1e-6):
    """dE/dt along the motion, by central differences of E = K + U (the stop's spring in U); their
    error falls as h^2 (5e-5 W at 1e-5 s for the 3-mode arm moving out at 20 rad/s, 6e-7 at 1e-6)."""

    def energy(t):
        return sum(model.energy(xi + t * xi_dot + 0.5 * t * t * acc, xi_dot + t * acc))

    return (energy(h) - energy(-h)) / (2 * h)


@pytest.mark.parametrize("modes", MODES)
@pytest.mark.parametrize("rate", [2.0, -1.0, -20.0])
def test_power_balance_past_the_limit_with_the_stops_dissipation(modes, rate):
    """0.05 rad past the limit and moving into the stop (rate > 0) or out of it: dE/dt is the
    inputs' power minus the arm's damping minus the stop's damper c_s rate^2; moving out
    faster than the spring returns (k_s d + c_s rate < 0) the stop lets go, as a stop that
    cannot pull: its damper then takes exactly what the spring gives back, -k_s d rate."""
    model = make_model(params(modes))
    k_s, c_s = stop_scalars(model)
    assert c_s > 0
    rng = np.random.default_rng(11)
    d = 0.05
    xi, xi_dot = bent(model, LIMIT + d, 0.7, rng)
    xi_dot[6:] = 0.0
    xi_dot[6:8] = rate * math.cos(0.7), rate * math.sin(0.7)  # the bending's rate is `rate`
    u = generalized_forces(model, xi, rng.uniform(0, 15, 8), (6.0, 1.0, 0.0))
    acc = model.acceleration(xi, xi_dot, u)
    force = max(k_s * d + c_s * rate, 0.0)  # the stop pushes, never pulls
    stop_dissipation = (force - k_s * d) * rate
    assert stop_dissipation >= 0
    power = xi_dot @ u - xi_dot @ model.damping_force(xi_dot) - stop_dissipation
    assert energy_rate(model, xi, xi_dot, acc) == pytest.approx(power, rel=1e-6, abs=1e-8)


def pull(modes: int, tension: float, seconds: float, **changes):
    """Tendon 1 held at `tension` (N) from rest (no thrust: the vehicle falls freely, so the
    arm bends as if weightless): (plant, bending each 0.01 s step, E - W each step) with
    E - W = K + U - tau . q the energy less the tendon's (constant) generalized force's work."""
    plant = Plant(make_model(params(modes, **changes)))
    model = plant.model
    zero = np.zeros(model.n_coordinates)
    tau = generalized_forces(model, zero, np.zeros(8), (tension, 0.0, 0.0))  # constant with continuous routing
    bending, budget = [], []
    for _ in range(int(round(seconds / 0.01))):
        plant.step(0.01, thrusts=np.zeros(8), tensions=[tension, 0.0, 0.0])
        bending.append(plant.bending(plant.state))
        budget.append(sum(model.energy(plant.xi, plant.xi_dot)) - tau[6:] @ plant.xi[6:])
    return plant, np.array(bending), np.array(budget)


@pytest.mark.parametrize("modes, seconds", [(1, 5.0), (3, 3.0)])
def test_a_full_pull_from_rest_meets_the_stop_and_the_run_goes_on(modes, seconds):
    """The issue's case (tendon command (0.5, -1, -1) or docs/px4.md's (1, -1, -1): tendon 1 at
    the full 14 N, the others slack): the arm overshoots into the stop (no step refused), the
    critically damped stop does not throw it back past its rest, and it settles where 14 N
    holds it, F r / k_el = 3.11 rad, just short of the limit; the energy budget only falls."""
    plant, bending, budget = pull(modes, PARAMS.tendons.max_tension, seconds)
    k_el = PARAMS.arm.bending_stiffness
    rest = PARAMS.tendons.max_tension * PARAMS.tendons.offset / k_el
    assert bending.max() > LIMIT  # it did hit the stop
    assert bending.max() < LIMIT + 0.2
    assert bending[-1] == pytest.approx(rest, abs=0.01 if modes == 1 else 0.03)
    assert plant.time == pytest.approx(seconds)
    # dissipative: E - W falls (to the integrators' error, far below the 0.3 J it loses)
    assert np.all(np.diff(budget) < 1e-4) and budget[-1] < budget[0] - 0.1


@pytest.mark.parametrize("modes", MODES)
def test_a_full_pull_in_hover_meets_the_stop_and_the_run_goes_on(modes):
    """From hover (every rotor at the hover thrust, open loop) tendon 1 at the full 14 N for
    2 s: the arm swings into the stop (gravity on it now), no step is refused, and it never
    goes 0.2 rad past the limit while the uncontrolled vehicle tilts under it."""
    plant = Plant(make_model(params(modes)))
    hover = plant.model.total_mass * PARAMS.environment.gravity / (8 * math.cos(math.radians(PARAMS.rotors.cant_deg)))
    peak = 0.0
    for _ in range(200):
        plant.step(0.01, thrusts=[hover] * 8, tensions=[PARAMS.tendons.max_tension, 0.0, 0.0])
        peak = max(peak, plant.bending(plant.state))
    assert LIMIT < peak < LIMIT + 0.2
    assert plant.time == pytest.approx(2.0)


def test_a_pull_stronger_than_the_stop_holds_rests_just_past_it():
    """20 N (0.3 N m, more than the 0.212 N m that hold pi): the arm rests where the elastic
    moment and the stop's spring together balance it, pi + (F r - k_el pi) / (k_el + k_s) =
    pi + 0.033 rad: a few hundredths past the limit."""
    plant, bending, _ = pull(1, 20.0, 4.0, **{"tendons.max_tension": 20.0})
    k_el, r = PARAMS.arm.bending_stiffness, PARAMS.tendons.offset
    expected = LIMIT + (20.0 * r - k_el * LIMIT) / (k_el + K_STOP)
    assert expected - LIMIT == pytest.approx(0.033, abs=1e-3)
    assert bending[-1] == pytest.approx(expected, abs=1e-4)


def test_a_step_a_radian_past_the_stop_is_refused_with_the_state_kept():
    """With the stop off (stiffness 0) a 40 N pull winds the arm on past pi + 1 rad, where the
    model is not trusted (Plant.bending_limit): that step is refused by name, the state kept."""
    plant = Plant(make_model(params(1, **{"arm.stop_stiffness": 0.0, "tendons.max_tension": 40.0})))
    assert plant.bending_limit == LIMIT + 1.0
    with pytest.raises(IntegrationError, match="more than 1 rad past its end stop at arm.max_bending") as refused:
        for _ in range(300):
            before = plant.snapshot()
            plant.step(0.01, tensions=[40.0, 0.0, 0.0])
    assert "the step is refused" in str(refused.value)
    np.testing.assert_array_equal(plant.snapshot()[0], before[0])
    assert plant.bending(plant.state) <= plant.bending_limit


def test_the_stop_parameters_are_validated_by_name():
    from acms_fmu.model.params import ParameterError

    for name in ("stop_stiffness", "stop_damping_ratio"):
        for bad in (-1.0, math.nan, math.inf):
            with pytest.raises(ParameterError, match=f"arm.{name}"):
                ACMSParams.from_dict({"arm": {name: bad}})
