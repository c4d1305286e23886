"""The Kirchhoff rod reference (tests/rod_reference.py) checked on its own, then set against
the default arm's reference figures and today's single constant-curvature (CC) section.

What the rod is checked against, independently of the package: Euler-Bernoulli's
P l^3 / (3 E I) (small tip force: 0.016 % below it, the elastica's own stiffening); the
elastica of a cantilever under a large transverse tip load, from its first integral by
quadrature (P l^2 / E I = 1 gives the classic tip deflection 0.30172 l, shortening
0.05643 l, tip angle 0.46135 rad of Bisshopp and Drucker 1945); an end moment and a
continuous tendon without gravity (circular arcs of curvature M / (E I) and F r / (E I));
its own convergence (fourth order in the Runge-Kutta step). Routed through the disks, a
tendon's bending converges to the continuous tendon's as the disks get denser, at second
order (8.3, 1.9 and 0.48 % more for 4, 8 and 16 disks, no gravity).

Findings on the default arm (steel backbone l = 0.5 m, E I = 0.03375 N m^2, 8 disks of
2.5 g at s = j l / 8, tendons at r = 15 mm, g = 9.80665 m/s^2): static, base level and
clamped, tip force along +X_q, tendon 1 at +X_q; issue #14's figures in brackets.

    case                                    rod reference            one CC section
    bare backbone, 5 mN, tip deflection     5.867 mm (5.87)          4.474 mm (4.47), x 0.762
    8 disks, 5 mN, tip deflection           4.858 mm (4.86)          3.897 mm (3.90), x 0.802
    2 N on tendon 1, fixed base, bending    0.3853 rad (0.3853)      0.3748 rad (0.3748), -2.7 %
    same, torque-free hover: bending        0.4266 rad (0.4270)      0.4185 rad (0.4185), -1.9 %
                             pitch          0.1478 rad (0.148)       0.1463 rad (0.146)

The issue's figures are reproduced with: gravity on (it stiffens the hanging arm: without
it the backbone deflects 6.172 mm, bare or with disks), the disks as point weights on the
backbone, and the tendon routed through the disks in straight segments (the "disks"
routing). The continuous-tendon idealisation bends the arm less, 0.3789 rad (-1.6 %;
hovering 0.4189), so it is not what the issue measured. Through the disks the bending also
grows with the total tension, not only with the net moment: 2 N on each of tendons 1 and
2 bend the arm 0.3920 rad, against 0.3853 for 2 N on one (the same moment). "Hovering" is
the vehicle exerting no torque: the base pitches until the arm's centre of mass hangs below
it (the issue's 0.4270 is 0.1 % above the rod's 0.4266). The issue's peak (dynamic) values
are outside this static reference.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq, root

from acms_fmu import ACMSModel, ACMSParams
from acms_fmu.model.actuation import tendon_matrix, tip_jacobian
from rod_reference import RodArm, hover_equilibrium, solve_rod

PARAMS = ACMSParams()
GRAVITY = (0.0, 0.0, -PARAMS.environment.gravity)  # level base, F_q
NO_GRAVITY = (0.0, 0.0, 0.0)
TIP_STEP = 5e-3  # N, the tip force
TENDON_PULL = (2.0, 0.0, 0.0)  # N on tendon 1
BARE = RodArm.from_params(PARAMS, disks=False)
ARM = RodArm.from_params(PARAMS)
L = ARM.length
EI = ARM.bending_stiffness


def lateral_tip_angle(shape) -> float:
    """Tip tangent's angle from -Z_q towards +X_q (rad)."""
    t = shape.rotations[-1][:, 2]
    return math.atan2(t[0], -t[2])


def arc(s, theta, phi):
    """Circular arc of total angle theta over l bending towards (cos phi, sin phi) in F_q."""
    rho = L / theta
    a = np.asarray(s) / rho
    radial = rho * (1.0 - np.cos(a))
    return np.column_stack([radial * math.cos(phi), radial * math.sin(phi), -rho * np.sin(a)])


# --- the rod on its own ---------------------------------------------------------------


def test_small_tip_force_gives_euler_bernoulli():
    shape = solve_rod(BARE, gravity=NO_GRAVITY, tip_force=(TIP_STEP, 0.0, 0.0))
    assert shape.tip_displacement[0] == pytest.approx(TIP_STEP * L**3 / (3 * EI), rel=5e-3)
    assert lateral_tip_angle(shape) == pytest.approx(TIP_STEP * L**2 / (2 * EI), rel=5e-3)
    assert abs(shape.tip_displacement[1]) < 1e-12


def elastica(alpha: float):
    """Cantilever under a transverse tip load, alpha = P l^2 / (E I): (tip deflection / l,
    shortening / l, tip angle). From E I theta'^2 / 2 = P (sin theta_0 - sin theta):

        sqrt(2 alpha) = I0 = int_0^theta_0 d theta / sqrt(sin theta_0 - sin theta),
        y / l = I1 / I0 with sin theta in the numerator,  x / l = 2 sqrt(sin theta_0) / I0.
    """

    def integral(theta0, numerator):
        # 1 / sqrt(sin t0 - sin t) = (t0 - t)^-1/2 / sqrt(cos((t0 + t) / 2) sinc((t0 - t) / 2))
        def smooth(t):
            return numerator(t) / math.sqrt(math.cos(0.5 * (theta0 + t)) * np.sinc((theta0 - t) / (2 * math.pi)))

        return quad(smooth, 0.0, theta0, weight="alg", wvar=(0.0, -0.5), epsabs=1e-13, epsrel=1e-12)[0]

    def one(t):
        return 1.0

    theta0 = brentq(lambda t0: integral(t0, one) - math.sqrt(2 * alpha), 1e-6, math.pi / 2 - 1e-3, xtol=1e-14)
    i0 = integral(theta0, one)
    return integral(theta0, math.sin) / i0, 1.0 - 2.0 * math.sqrt(math.sin(theta0)) / i0, theta0


def test_elastica_quadrature_gives_the_classic_table():
    # Bisshopp and Drucker (1945), P l^2 / (E I) = 1
    assert elastica(1.0) == pytest.approx((0.30172, 0.05643, 0.46135), abs=1e-5)


@pytest.mark.parametrize("alpha", [1.0, 5.0])
def test_large_tip_force_gives_the_elastica(alpha):
    shape = solve_rod(BARE, gravity=NO_GRAVITY, tip_force=(alpha * EI / L**2, 0.0, 0.0))
    deflection, shortening, tip_angle = elastica(alpha)
    assert shape.tip_displacement[0] / L == pytest.approx(deflection, rel=1e-6)
    assert shape.tip_displacement[2] / L == pytest.approx(shortening, rel=1e-6)
    assert lateral_tip_angle(shape) == pytest.approx(tip_angle, rel=1e-6)
    # nonlinear indeed: far from Euler-Bernoulli's alpha / 3
    assert deflection < 0.95 * alpha / 3


def test_end_moment_gives_a_circular_arc():
    theta, phi = 2.0, math.radians(30.0)  # large, and out of the X-Z plane
    moment = EI * theta / L * np.array([math.sin(phi), -math.cos(phi), 0.0])  # about the bending axis
    shape = solve_rod(BARE, gravity=NO_GRAVITY, tip_moment=moment)
    assert shape.bending_angle == pytest.approx(theta, rel=1e-7)
    assert np.abs(shape.positions - arc(shape.s, theta, phi)).max() < 1e-7 * L
    assert np.abs(shape.moments - moment).max() < 1e-9  # no other load: m is constant


def test_continuous_tendon_without_gravity_gives_curvature_f_r_over_ei():
    tension = 5.0  # N on tendon 2 (at 120 deg): the arm bends towards it
    shape = solve_rod(BARE, gravity=NO_GRAVITY, tensions=(0.0, tension, 0.0), routing="continuous")
    theta = tension * PARAMS.tendons.offset * L / EI
    assert shape.bending_angle == pytest.approx(theta, rel=1e-7)
    assert np.abs(shape.positions - arc(shape.s, theta, math.radians(120.0))).max() < 1e-7 * L


def test_two_tendons_bend_the_arm_between_them():
    """3-D: 2 N on tendons 1 (0 deg) and 2 (120 deg) make the moment of 2 N at 60 deg."""
    pair = (2.0, 2.0, 0.0)
    for routing in ("continuous", "disks"):
        shape = solve_rod(ARM, gravity=GRAVITY, tensions=pair, routing=routing)
        tip = shape.tip_position
        assert math.atan2(tip[1], tip[0]) == pytest.approx(math.radians(60.0), abs=1e-9)
    single = solve_rod(ARM, gravity=GRAVITY, tensions=TENDON_PULL, routing="continuous")
    pair_continuous = solve_rod(ARM, gravity=GRAVITY, tensions=pair, routing="continuous")
    assert pair_continuous.bending_angle == pytest.approx(single.bending_angle, rel=1e-9)
    # through the disks the bending also grows with the total tension (4 N against 2 N)
    assert shape.bending_angle > 1.01 * solve_rod(ARM, gravity=GRAVITY, tensions=TENDON_PULL).bending_angle


def test_discretisation_converges_at_fourth_order():
    alpha = 5.0
    exact = np.array(elastica(alpha))

    def error(steps):
        shape = solve_rod(BARE, gravity=NO_GRAVITY, tip_force=(alpha * EI / L**2, 0.0, 0.0), steps=steps)
        found = [shape.tip_displacement[0] / L, shape.tip_displacement[2] / L, lateral_tip_angle(shape)]
        return np.abs(np.array(found) - exact).max()

    coarse, medium, fine = error(4), error(8), error(16)
    assert coarse / medium > 13 and medium / fine > 13  # RK4: 16 per halving of the step
    assert fine < 1e-10  # the default (16 steps per interval)
    # the default arm under a tendon: half the default steps changes nothing visible
    coarse = solve_rod(ARM, gravity=GRAVITY, tensions=TENDON_PULL, steps=8)
    fine = solve_rod(ARM, gravity=GRAVITY, tensions=TENDON_PULL)
    assert coarse.bending_angle == pytest.approx(fine.bending_angle, rel=1e-8)
    assert np.abs(coarse.positions - fine.positions).max() < 1e-8 * L
    assert fine.orthogonality_error < 1e-10


def test_disk_routing_converges_to_the_continuous_tendon_as_disks_get_denser():
    continuous = TENDON_PULL[0] * PARAMS.tendons.offset * L / EI
    excess = []
    for count in (4, 8, 16):
        arm = dataclasses.replace(BARE, disk_positions=tuple(j * L / count for j in range(1, count + 1)))
        shape = solve_rod(arm, gravity=NO_GRAVITY, tensions=TENDON_PULL)
        excess.append(shape.bending_angle / continuous - 1.0)
    # straight segments inside the arc: more bending, second order in the disk spacing
    assert 0.0 < excess[2] < excess[1] < excess[0]
    assert excess[0] / excess[1] > 3.5 and excess[1] / excess[2] > 3.5
    assert excess[2] < 5e-3


def test_bad_input_is_refused_by_name():
    with pytest.raises(ValueError, match="routing"):
        solve_rod(ARM, routing="pulley")
    with pytest.raises(ValueError, match="tensions"):
        solve_rod(ARM, tensions=(-1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="disks"):
        solve_rod(BARE, tensions=TENDON_PULL, routing="disks")
    with pytest.raises(ValueError, match="steps"):
        solve_rod(ARM, steps=0)


# --- the default arm: the reference figures -------------------------------------


def rod_tip_deflection(arm: RodArm) -> float:
    return float(solve_rod(arm, gravity=GRAVITY, tip_force=(TIP_STEP, 0.0, 0.0)).tip_displacement[0])


def test_rod_reproduces_the_reference_tip_deflections():
    assert rod_tip_deflection(BARE) == pytest.approx(5.87e-3, rel=2e-3)
    assert rod_tip_deflection(ARM) == pytest.approx(4.86e-3, rel=2e-3)
    # gravity stiffens the hanging arm: without it the bare backbone follows Euler-Bernoulli
    free = solve_rod(BARE, gravity=NO_GRAVITY, tip_force=(TIP_STEP, 0.0, 0.0)).tip_displacement[0]
    assert free == pytest.approx(6.17e-3, rel=2e-3)


def test_rod_reproduces_the_reference_tendon_bending_with_disk_routing():
    disks = solve_rod(ARM, gravity=GRAVITY, tensions=TENDON_PULL, routing="disks")
    assert disks.bending_angle == pytest.approx(0.3853, rel=1e-3)
    # the continuous idealisation is not what the reference measured: 1.6 % less
    continuous = solve_rod(ARM, gravity=GRAVITY, tensions=TENDON_PULL, routing="continuous")
    assert continuous.bending_angle == pytest.approx(0.3789, rel=1e-3)


def test_rod_reproduces_the_reference_hover_equilibrium():
    roll, pitch, shape = hover_equilibrium(ARM, tensions=TENDON_PULL, gravity=PARAMS.environment.gravity)
    assert shape.bending_angle == pytest.approx(0.4270, rel=3e-3)
    assert pitch == pytest.approx(0.148, rel=3e-3)
    assert abs(roll) < 1e-9


# --- today's single CC section against the reference: the baseline to beat -------------


def cc_static_arm(params: ACMSParams, arm_force, guess) -> np.ndarray:
    """xi of the CC model's static equilibrium with the UAV level and held at the origin:
    G(xi)[arm] = arm_force(xi) (generalized arm forces)."""
    model = ACMSModel(params)

    def residual(u):
        xi = np.zeros(8)
        xi[6:8] = u
        return model.gravity_vector(xi)[6:8] - arm_force(xi)

    sol = root(residual, guess, tol=1e-13)
    assert sol.success, sol.message
    xi = np.zeros(8)
    xi[6:8] = sol.x
    return xi


def cc_tip_deflection(params: ACMSParams) -> float:
    force = np.array([TIP_STEP, 0.0, 0.0])
    xi = cc_static_arm(params, lambda xi: (tip_jacobian(params, xi).T @ force)[6:8], [0.01, 0.0])
    return float(ACMSModel(params).tip_position(xi)[0])


def test_cc_section_is_stiffer_than_the_reference_under_a_tip_force():
    bare_params = PARAMS.replace(**{"arm.disk_count": 0})
    cc_bare, cc_disks = cc_tip_deflection(bare_params), cc_tip_deflection(PARAMS)
    assert cc_bare == pytest.approx(4.47e-3, rel=3e-3)
    assert cc_disks == pytest.approx(3.90e-3, rel=3e-3)
    # the bias to beat: one CC section deflects 24 % (bare) and 20 % (disks) too little
    assert cc_bare / rod_tip_deflection(BARE) == pytest.approx(0.7625, abs=0.005)
    assert cc_disks / rod_tip_deflection(ARM) == pytest.approx(0.802, abs=0.005)


def test_cc_section_bends_less_than_the_reference_under_a_tendon():
    d_ten = tendon_matrix(PARAMS.tendons)
    xi = cc_static_arm(PARAMS, lambda xi: d_ten @ np.asarray(TENDON_PULL), [0.3, 0.0])
    cc = math.hypot(xi[6], xi[7])
    assert cc == pytest.approx(0.3748, rel=1e-3)
    reference = solve_rod(ARM, gravity=GRAVITY, tensions=TENDON_PULL).bending_angle
    assert cc / reference - 1.0 == pytest.approx(-0.027, abs=0.002)


def test_cc_section_hover_equilibrium():
    """Torque-free hover: G(xi)[roll, pitch] = 0 and G(xi)[arm] = D_ten F."""
    model = ACMSModel(PARAMS)
    arm_force = tendon_matrix(PARAMS.tendons) @ np.asarray(TENDON_PULL)

    def residual(z):
        xi = np.zeros(8)
        xi[3:5], xi[6:8] = z[0:2], z[2:4]
        g = model.gravity_vector(xi)
        return np.concatenate([g[3:5], g[6:8] - arm_force])

    sol = root(residual, [0.0, 0.1, 0.4, 0.0], tol=1e-13)
    assert sol.success, sol.message
    roll, pitch, ux, uy = sol.x
    assert math.hypot(ux, uy) == pytest.approx(0.4185, rel=1e-3)
    assert pitch == pytest.approx(0.146, rel=3e-3)
    assert abs(roll) < 1e-9
