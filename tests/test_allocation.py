import math

import numpy as np
import pytest
from hypothesis import given, strategies as st
from scipy.optimize import lsq_linear, minimize

from acms_fmu import ACMSParams
from acms_fmu.model.actuation import tendon_matrix
from acms_fmu.model.rotor_geometry import allocation_matrix
from acms_fmu.control.allocation import RotorAllocator, TendonAllocator, body_wrench_from_generalized

PARAMS = ACMSParams()
ALLOC = RotorAllocator(PARAMS)
A = allocation_matrix(PARAMS.rotors)
TMAX = PARAMS.rotors.max_thrust


@given(st.lists(st.floats(0.0, TMAX), min_size=8, max_size=8))
def test_feasible_wrench_is_met_exactly_within_bounds(thrusts):
    w = A @ np.asarray(thrusts)
    r = ALLOC.solve(w)
    assert r.feasible and r.shortfall == 0.0
    assert np.all(r.thrusts >= 0) and np.all(r.thrusts <= TMAX)
    np.testing.assert_allclose(A @ r.thrusts, w, atol=1e-9 * max(1, np.abs(w).max()))
    # least 2-norm among the feasible solutions: no better one exists
    assert r.thrusts @ r.thrusts <= np.dot(thrusts, thrusts) + 1e-9


@pytest.mark.parametrize("seed", range(6))
def test_least_norm_matches_a_general_solver(seed):
    rng = np.random.default_rng(seed)
    w = A @ rng.uniform(0, TMAX, 8)
    r = ALLOC.solve(w)
    ref = minimize(
        lambda t: t @ t,
        np.full(8, TMAX / 2),
        jac=lambda t: 2 * t,
        method="SLSQP",
        bounds=[(0, TMAX)] * 8,
        constraints=[{"type": "eq", "fun": lambda t: A @ t - w}],
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert ref.success
    np.testing.assert_allclose(r.thrusts, ref.x, atol=1e-5)


def test_hover_wrench_gives_equal_thrusts():
    w = np.array([0, 0, 3.5 * 9.80665, 0, 0, 0])
    r = ALLOC.solve(w)
    np.testing.assert_allclose(r.thrusts, r.thrusts[0], rtol=1e-12)
    assert r.thrusts[0] == pytest.approx(w[2] / (8 * math.cos(math.radians(25))))


@pytest.mark.parametrize(
    "w",
    [
        [0, 0, 200.0, 0, 0, 0],  # more than 8 x 15 N can lift
        [0, 0, -10.0, 0, 0, 0],  # pulling down: thrust is one-sided
        [30.0, 0, 35.0, 0, 0, 0],  # too much side force
        [0, 0, 35.0, 0, 0, 8.0],  # too much yaw torque
    ],
)
def test_infeasible_wrench_degrades_gracefully(w):
    w = np.asarray(w)
    r = ALLOC.solve(w)
    assert not r.feasible and r.shortfall > 0
    assert np.all(r.thrusts >= 0) and np.all(r.thrusts <= TMAX)
    # the weighted bounded least-squares optimum, checked against an independent solve
    W = np.array([1, 1, 1, *(3 * [1 / PARAMS.rotors.radius])])
    ref = lsq_linear(W[:, None] * A, W * w, bounds=(0, TMAX), method="trf", tol=1e-12)
    assert r.shortfall <= np.linalg.norm(W * (A @ ref.x - w)) + 1e-6
    again = ALLOC.solve(w)
    np.testing.assert_array_equal(again.thrusts, r.thrusts)  # deterministic


# the most a tendon carries for |u| is |u| / (r sin 120 deg), midway in a pair's sector
LARGEST_UNCLIPPED = 0.99 * PARAMS.tendons.max_tension * PARAMS.tendons.offset * math.sin(2 * math.pi / 3)  # N m


@given(st.floats(-math.pi, math.pi), st.floats(1e-3, LARGEST_UNCLIPPED))
def test_force_sector_rule_is_exact_and_non_negative(direction, size):
    tend = TendonAllocator(PARAMS)
    u_arm = size * np.array([math.cos(direction), math.sin(direction)])
    r = tend.solve(u_arm)
    assert np.all(r.tensions >= 0) and not r.clipped
    np.testing.assert_allclose(tendon_matrix(PARAMS.tendons) @ r.tensions, u_arm, atol=1e-12)
    assert np.count_nonzero(r.tensions) <= 2


def test_force_sector_picks_the_enclosing_pair():
    tend = TendonAllocator(PARAMS)
    for deg, active in [(45, {0, 1}), (170, {1, 2}), (-60, {0, 2}), (0, {0}), (120, {1})]:
        u = np.array([math.cos(math.radians(deg)), math.sin(math.radians(deg))]) * 0.1
        r = tend.solve(u)
        assert set(np.flatnonzero(r.tensions > 1e-12)) == active, deg


def test_table2_rule_follows_q2_and_clips():
    tend = TendonAllocator(PARAMS, "table2")
    u = 0.1 * np.array([math.cos(math.radians(45)), math.sin(math.radians(45))])
    r = tend.solve(u, q2=math.radians(60))
    assert set(np.flatnonzero(r.tensions > 0)) == {0, 1} and not r.clipped
    np.testing.assert_allclose(tendon_matrix(PARAMS.tendons) @ r.tensions, u, atol=1e-12)
    # a force pointing away from the pair's sector needs a negative tension: clipped, reported
    r = tend.solve(-u, q2=math.radians(60))
    assert r.clipped and np.all(r.tensions >= 0) and r.tensions[2] == 0
    # the pair follows q2 alone: [0, 120) -> I, II; [120, 240) -> II, III; [240, 360) -> I, III
    small = 1e-3 * np.array([1.0, 0.0])
    for deg, pair in ((10, {0, 1}), (130, {1, 2}), (250, {0, 2})):
        r = tend.solve(u if deg == 10 else small, q2=math.radians(deg))
        assert set(np.flatnonzero(r.tensions > 0)) <= pair


def test_tension_above_maximum_is_clipped():
    tend = TendonAllocator(PARAMS)
    r = tend.solve(np.array([10.0, 0.0]))  # needs 667 N on tendon 1
    assert r.clipped and r.tensions[0] == PARAMS.tendons.max_tension


def test_body_wrench_inverts_generalized_forces():
    from acms_fmu import Actuation

    rng = np.random.default_rng(3)
    act = Actuation(PARAMS)
    for _ in range(10):
        xi = np.concatenate([rng.normal(size=3), rng.uniform(-1.2, 1.2, 3), rng.normal(size=2)])
        T = rng.uniform(0, TMAX, 8)
        u = act.generalized_forces(xi, T, [0, 0, 0])
        np.testing.assert_allclose(body_wrench_from_generalized(xi, u), A @ T, atol=1e-10)


def _kkt_violation(A, b, x, lo, hi):
    """Largest violation of the bounded least-squares optimality conditions at x: the
    negative gradient g = A^T (b - A x) must vanish on free variables, be <= 0 at lower
    and >= 0 at upper bounds."""
    g = A.T @ (b - A @ x)
    tol = 1e-12 * max(1.0, np.abs(x).max())
    at_lo, at_hi = x <= lo + tol, x >= hi - tol
    v = np.where(at_lo, np.maximum(g, 0), np.where(at_hi, np.maximum(-g, 0), np.abs(g)))
    return v.max() / max(1.0, np.abs(A.T @ b).max())


@given(st.integers(0, 2**32 - 1))
def test_bounded_least_squares_kernels_match_scipy(seed):
    # the compiled active-set solvers against scipy's, on random (also rank-deficient) problems
    from scipy.optimize import nnls as scipy_nnls
    from acms_fmu.control.allocation_kernels import bvls, nnls

    rng = np.random.default_rng(seed)
    m, n = int(rng.integers(2, 9)), int(rng.integers(2, 12))
    M = rng.normal(size=(m, n))
    if seed % 3 == 0:
        M[:, -1] = M[:, 0]
    b = 3 * rng.normal(size=m)
    lo, hi = -rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    x = bvls(M, b, lo, hi)
    ref = lsq_linear(M, b, bounds=(lo, hi), method="bvls", tol=1e-14).x
    assert np.all(x >= lo) and np.all(x <= hi)
    cost = lambda v: np.sum((M @ v - b) ** 2)
    assert cost(x) <= cost(ref) * (1 + 1e-12) + 1e-12
    assert _kkt_violation(M, b, x, lo, hi) < 1e-9
    y = nnls(M, b)
    assert np.all(y >= 0) and cost(y) <= cost(scipy_nnls(M, b)[0]) * (1 + 1e-12) + 1e-12
    assert _kkt_violation(M, b, y, np.zeros(n), np.full(n, np.inf)) < 1e-9


@given(st.lists(st.floats(-60.0, 60.0), min_size=6, max_size=6))
def test_any_wrench_gets_the_bounded_optimum(wrench):
    w = np.asarray(wrench)
    r = ALLOC.solve(w)
    assert np.all(r.thrusts >= 0) and np.all(r.thrusts <= TMAX)
    W = np.array([1, 1, 1, *(3 * [1 / PARAMS.rotors.radius])])
    ref = lsq_linear(W[:, None] * A, W * w, bounds=(0, TMAX), method="bvls", tol=1e-14).x
    best = np.linalg.norm(W * (A @ ref - w))
    if r.feasible:
        np.testing.assert_allclose(A @ r.thrusts, w, atol=1e-8 * max(1, np.abs(w).max()))
        assert best < 1e-6
    else:
        assert r.shortfall <= best + 1e-9 and r.shortfall > 0
        assert _kkt_violation(W[:, None] * A, W * w, r.thrusts, np.zeros(8), np.full(8, TMAX)) < 1e-9


@pytest.mark.parametrize("seed", range(4))
def test_saturated_split_is_the_least_norm_optimum_and_continuous(seed):
    # with 8 rotors the bounded least-squares optima form a set, all delivering one wrench;
    # the allocator takes the least-norm one, so the split is unique and does not jump
    rng = np.random.default_rng(seed)
    W = np.array([1, 1, 1, *(3 * [1 / PARAMS.rotors.radius])])
    for _ in range(10):
        w = rng.normal(size=6) * 20
        w[2] += 40
        r = ALLOC.solve(w)
        if r.feasible:
            continue
        best = lsq_linear(W[:, None] * A, W * w, bounds=(0, TMAX), method="bvls", tol=1e-14).x
        target = A @ best  # the wrench every optimum delivers
        np.testing.assert_allclose(A @ r.thrusts, target, atol=1e-8)
        ref = minimize(
            lambda t: t @ t,
            best,
            jac=lambda t: 2 * t,
            method="SLSQP",
            bounds=[(0, TMAX)] * 8,
            constraints=[{"type": "eq", "fun": lambda t: A @ t - target}],
            options={"ftol": 1e-15, "maxiter": 500},
        )
        assert r.thrusts @ r.thrusts <= ref.x @ ref.x + 1e-6
        nudged = ALLOC.solve(w * (1 + 1e-12 * rng.normal(size=6)))
        assert np.abs(nudged.thrusts - r.thrusts).max() < 1e-8


def test_bounded_solvers_are_scale_free_and_handle_degenerate_boxes():
    from scipy.optimize import nnls as scipy_nnls
    from acms_fmu.control.allocation_kernels import bvls, nnls

    # a variable that starts on its bound with z - x = 0 (once a division by zero)
    M = 0.1 * np.eye(2)
    b = np.array([0.3 / 7, -0.1 / 7])
    lo, hi = np.array([-0.3, -0.3]), np.array([3 / 7, -1 / 7])
    np.testing.assert_allclose(bvls(M, b, lo, hi), lsq_linear(M, b, bounds=(lo, hi), method="bvls").x, atol=1e-15)
    rng = np.random.default_rng(5)
    for scale_a in (1e-8, 1.0, 1e8):
        for scale_b in (1e-6, 1e6):
            M = rng.normal(size=(5, 7)) * scale_a
            b = rng.normal(size=5) * scale_b
            cost = lambda v: np.linalg.norm(M @ v - b)
            assert cost(nnls(M, b)) <= cost(scipy_nnls(M, b)[0]) + 1e-9 * np.linalg.norm(b)
            lo, hi = np.zeros(7), np.full(7, 15.0 * scale_b / scale_a)
            ref = lsq_linear(M, b, bounds=(lo, hi), method="bvls", tol=1e-15).x
            assert cost(bvls(M, b, lo, hi)) <= cost(ref) + 1e-9 * np.linalg.norm(b)


def test_non_finite_wrench_gives_non_finite_thrusts():
    r = ALLOC.solve(np.array([0, 0, np.nan, 0, 0, 0]))
    assert not r.feasible and np.all(np.isnan(r.thrusts))
