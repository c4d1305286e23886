"""The issue's tip step (5 mN at the tip of the hanging arm, base clamped, from rest): the
modal arm (acms_fmu/model/arm_modes.py) against the linear FE beam of tests/beam_reference.py,
and that beam against the Kirchhoff rod (tests/rod_reference.py) and the issue's numbers.

Findings (``python benchmarks/bench_model.py --modes-only``; peak = the first maximum, within
the beam's fundamental period; undamped as the issue's reference, and with the default
Kelvin-Voigt damping mu_b = 1e-3 N m s/rad):

    bare backbone      peak undamped   peak damped   static
    beam (80 el.)      11.443 mm       9.130         5.868   (rod: 5.867)
    1 mode (CC)         8.947           6.650        4.474
    2 modes            11.651           9.148        5.864
    3 modes            11.498           9.125        5.865
    4 modes            11.492           9.124        5.865
    8 disks
    beam                9.599           8.688        4.858   (rod: 4.858)
    1 mode (CC)         7.794           6.854        3.897
    2 modes             9.572           8.709        4.855
    3 modes             9.569           8.683        4.855
    4 modes             9.581           8.683        4.856

The issue's bare peaks (11.44, CC 8.95) are these first peaks. Its disk "peaks" (8.07, CC 7.58)
are not: they are the undamped deflection at 0.2 s, the end of the window it simulated,
before the first peak (at 0.26 s with the disks' 1.86 Hz fundamental); the beam gives
8.068 there and the one-section model 7.578.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from acms_fmu import ACMSParams
from acms_fmu.model.arm_modes import ModalArm
from beam_reference import HangingBeam
from rod_reference import RodArm, solve_rod

PARAMS = ACMSParams()
UNDAMPED = PARAMS.replace(**{"arm.bending_damping": 0.0})
BARE_UNDAMPED = UNDAMPED.replace(**{"arm.disk_count": 0})
TIP_STEP = 5e-3  # N along +X_q, the issue's tip force
ELEMENTS = 80  # beam elements in the tests: peaks within 1e-5 of 160 (test_beam_is_converged)
ISSUE_WINDOW = 0.2  # s: the issue's disk "peaks" are the deflection at the end of this window
STEP_RTOL = 1e-6  # Radau: peaks agree with rtol 1e-8 to 1e-6 relative


def modal_tip_step(
    params: ACMSParams, modes: int, duration: float, force: float = TIP_STEP, samples: int = 2001
) -> tuple[np.ndarray, np.ndarray]:
    """(times (s), tip deflection along X_q (m)) of the modal arm on a fixed base, gravity on,
    from rest hanging straight, under a horizontal tip force (N) from t = 0.

    B q_ddot + C q_dot + dU/dq + D q_dot = J_p(l)^T f (``ModalArm.acceleration``), integrated
    with Radau: the Kelvin-Voigt damping of the higher modes is stiff."""
    arm = ModalArm(params, modes)
    g = np.array([0.0, 0.0, -params.environment.gravity])
    f = np.array([force, 0.0, 0.0])
    n = arm.n_coordinates

    def rhs(_t, x):
        q, q_dot = x[:n], x[n:]
        return np.concatenate([q_dot, arm.acceleration(q, q_dot, g, arm.tip_force(q, f))])

    sol = solve_ivp(
        rhs, (0.0, duration), np.zeros(2 * n), method="Radau", rtol=STEP_RTOL, atol=STEP_RTOL * 1e-4, dense_output=True
    )
    if not sol.success:
        raise RuntimeError(f"tip step integration failed: {sol.message}")
    t = np.linspace(0.0, duration, samples)
    return t, np.array([arm.tip_position(sol.sol(ti)[:n])[0] for ti in t])


def modal_static(params: ACMSParams, modes: int, force: float = TIP_STEP) -> float:
    """Static tip deflection (m) of the modal arm under the tip force."""
    arm = ModalArm(params, modes)
    return float(arm.tip_position(arm.static_equilibrium(tip_force=(force, 0.0, 0.0)))[0])


def first_period(params: ACMSParams) -> float:
    """The beam's fundamental period (s): the window in which the first peak is sought."""
    beam = HangingBeam.from_params(params, disks=params.arm.disk_count > 0)
    return 1.0 / beam.step_response(TIP_STEP, ELEMENTS).frequencies[0]


@pytest.fixture(scope="module")
def beams():
    """Step responses of the beam: (disks, damped) -> StepResponse."""
    return {
        (disks, damped): HangingBeam.from_params(disks=disks, damped=damped).step_response(TIP_STEP, ELEMENTS)
        for disks in (False, True)
        for damped in (False, True)
    }


def test_beam_static_matches_rod(beams):
    """Small deflections: the linear beam about the hanging arm is the Kirchhoff rod's tangent."""
    g = (0.0, 0.0, -PARAMS.environment.gravity)
    for disks in (False, True):
        rod = solve_rod(RodArm.from_params(disks=disks), gravity=g, tip_force=(TIP_STEP, 0.0, 0.0))
        ref = rod.tip_displacement[0]
        for damped in (False, True):
            assert beams[disks, damped].static == pytest.approx(ref, rel=2e-3)  # measured 1.6e-4 bare, 1.7e-4 disks


def test_beam_step_settles_to_its_static(beams):
    """The exact step response's limit is K^-1 f (checks the eigen-decomposition)."""
    for disks in (False, True):
        r = beams[disks, True]
        assert r(60.0)[0] == pytest.approx(r.static, rel=1e-6)
        assert abs(r(0.0)[0]) < 1e-12


def test_beam_gravity_stiffens_the_hanging_arm():
    """Without the tension's geometric stiffness the beam is the plain cantilever f l^3 / (3 E I)."""
    beam = dataclasses.replace(HangingBeam.from_params(disks=False), gravity=0.0)
    arm = PARAMS.arm
    cantilever = TIP_STEP * arm.length**3 / (3 * arm.youngs_modulus * arm.second_moment)
    # cubic Hermite elements are exact for a tip-loaded cantilever, so what separates the two
    # is the solve's round-off: its norm-wise bound is eps cond(K), 1.2e-5 at 160 elements
    # (cond 5e10; the measured error is 1e-9 and depends on the CPU's BLAS kernels)
    _, K, G = beam.matrices(ELEMENTS)
    round_off = np.finfo(float).eps * np.linalg.cond(K + G)
    assert beam.static_tip_deflection(TIP_STEP, ELEMENTS) == pytest.approx(cantilever, rel=round_off)
    hanging = HangingBeam.from_params(disks=False).static_tip_deflection(TIP_STEP, ELEMENTS)
    assert 0.93 * cantilever < hanging < 0.97 * cantilever  # measured 0.951


def test_beam_is_converged():
    coarse = HangingBeam.from_params(disks=True, damped=False).step_response(TIP_STEP, 40)
    fine = HangingBeam.from_params(disks=True, damped=False).step_response(TIP_STEP, ELEMENTS)
    period = 1.0 / fine.frequencies[0]
    assert coarse.peak(period)[0] == pytest.approx(fine.peak(period)[0], rel=1e-5)
    assert coarse.static == pytest.approx(fine.static, rel=1e-6)


def test_beam_reproduces_the_issue_reference(beams):
    """Bare: the first peak, undamped, is the issue's 11.44 mm. With the disks the issue's 8.07 mm
    is the undamped deflection at 0.2 s; the first peak comes later and is higher."""
    bare = beams[False, False]
    peak = bare.peak(1.0 / bare.frequencies[0])[0]
    assert peak == pytest.approx(11.44e-3, abs=0.01e-3)  # measured 11.4426
    assert bare.static == pytest.approx(5.87e-3, abs=0.01e-3)
    disks = beams[True, False]
    assert disks.peak(ISSUE_WINDOW)[0] == pytest.approx(8.07e-3, abs=0.01e-3)  # measured 8.0677
    assert disks.peak(ISSUE_WINDOW)[1] == pytest.approx(ISSUE_WINDOW)  # still rising at the window's end
    first, when = disks.peak(1.0 / disks.frequencies[0])
    assert first == pytest.approx(9.599e-3, abs=0.005e-3) and when > ISSUE_WINDOW  # 0.258 s
    assert disks.static == pytest.approx(4.86e-3, abs=0.01e-3)


def test_damping_lowers_the_peak_only(beams):
    """Stiffness-proportional damping (the model's Kelvin-Voigt ratio) leaves the static value."""
    for disks in (False, True):
        period = 1.0 / beams[disks, False].frequencies[0]
        undamped, damped = beams[disks, False].peak(period)[0], beams[disks, True].peak(period)[0]
        assert 0.7 * undamped < damped < 0.95 * undamped  # measured 0.80 bare, 0.91 disks
        assert beams[disks, True].static == pytest.approx(beams[disks, False].static, rel=1e-12)


def test_one_section_reproduces_the_issue_cc_column():
    """One mode is the paper's CC section: bare 8.95 / 4.47 mm; disks 7.58 (at 0.2 s) / 3.90 mm."""
    t, tip = modal_tip_step(BARE_UNDAMPED, 1, first_period(BARE_UNDAMPED))
    assert tip.max() == pytest.approx(8.95e-3, abs=0.01e-3)  # measured 8.9472
    assert modal_static(BARE_UNDAMPED, 1) == pytest.approx(4.47e-3, abs=0.01e-3)
    t, tip = modal_tip_step(UNDAMPED, 1, ISSUE_WINDOW)
    assert tip[-1] == pytest.approx(7.58e-3, abs=0.01e-3)  # measured 7.5779
    assert modal_static(UNDAMPED, 1) == pytest.approx(3.90e-3, abs=0.01e-3)


def test_modes_converge_to_the_beam_bare_undamped(beams):
    """Bare backbone, undamped: peak error +1.8 % at 2 modes, +0.48 % at 3 (-22 % at 1)."""
    ref = beams[False, False]
    period = 1.0 / ref.frequencies[0]
    peak_ref = ref.peak(period)[0]
    errors = []
    for modes in (1, 2, 3):
        errors.append(abs(modal_tip_step(BARE_UNDAMPED, modes, period)[1].max() / peak_ref - 1.0))
    assert errors[0] > 0.2 and errors[1] < 0.025 and errors[2] < 0.01  # measured 0.218, 0.018, 0.0048
    assert errors[0] > errors[1] > errors[2]
    assert modal_static(BARE_UNDAMPED, 3) == pytest.approx(ref.static, rel=0.002)  # measured -6e-4


def test_three_modes_match_the_beam_with_disks_and_damping(beams):
    """The default arm (8 disks, its Kelvin-Voigt damping): 3 modes within 0.5 % of the beam's
    peak (measured -0.05 %; 1 mode -21 %) and 0.2 % of its static deflection (-0.07 %)."""
    ref = beams[True, True]
    period = 1.0 / ref.frequencies[0]
    peak_ref = ref.peak(period)[0]
    assert modal_tip_step(PARAMS, 3, period)[1].max() == pytest.approx(peak_ref, rel=0.005)
    assert modal_static(PARAMS, 3) == pytest.approx(ref.static, rel=0.002)
    assert modal_tip_step(PARAMS, 1, period)[1].max() < 0.82 * peak_ref  # measured 0.789
