"""The modal plant's generalized-alpha integrator (acms_fmu/model/kernels/genalpha.py) at the
plant's 0.01 s step, 3 modes: the shipped Plant (its default integrator, sub-steps and Newton
tolerance), not a fixed-base stand-in, against references written in the tests.

The tip and tendon steps need a clamped base (the references have one): the vehicle is the
shipped plant with a UAV of 1e9 kg and 1e9 kg m^2, held against the weight by a constant
force, so that the arm's reaction moves it by about 1e-13 m. Measured (this file's runs):

    case (3 modes, 0.01 s)           reference            genalpha   ros2
    bare tip step, first peak        beam 11.443 mm       -0.22 %    -5.12 %
    disks tip step, first peak       beam  9.599 mm       -0.30 %    -0.81 %
    1 N tendon step, peak (damped)   MuJoCo 0.28153 rad   +0.05 %    -0.55 %
    undamped energy over 10 s        conserved            0.16 %     76 %   (genalpha: rho_inf = 1)

The peaks are the largest of the 0.01 s samples (the beam's peak is its continuous maximum).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from acms_fmu import ACMSParams, IntegratorSettings, Plant, make_model
from acms_fmu.model.kernels import genalpha as GA
from acms_fmu.model.kernels import modal as MK
from acms_fmu.model.params import ParameterError
from beam_reference import HangingBeam

STEP = 0.01  # s, the paper's control step
TIP_STEP = 5e-3  # N along +X, the tip force
ELEMENTS = 80  # beam elements: peaks within 1e-5 of 160 (test_tip_step.test_beam_is_converged)
THREE = ACMSParams().replace(**{"arm.modes": 3})
UNDAMPED = THREE.replace(**{"arm.bending_damping": 0.0})
CLAMPED = {"uav.mass": 1e9, "uav.inertia": [1e9, 1e9, 1e9]}  # the base of the references
#: The damped 1 N step on tendon 1 (disks), peak bending angle: MuJoCo 3.17's elastic cable, 40
#: links, half-link clamp, tendon through sites at the disks, joint damping mu_b l / link (issue
#: #23; MuJoCo is not among the test dependencies). The plant's model itself, integrated with
#: fine rk4 steps, is within 0.05 % of it (``test_damped_tendon_step``).
MUJOCO_TENDON_PEAK = 0.28153


def clamped_plant(params: ACMSParams, **integrator) -> Plant:
    model = make_model(params.replace(**CLAMPED))
    settings = IntegratorSettings(**integrator) if integrator else None
    return Plant(model, integrator=settings)


def hold(plant: Plant) -> tuple[float, float, float]:
    """The world force (N) that carries the vehicle's weight."""
    return 0.0, 0.0, plant.model.total_mass * plant.model.gravity


def tip_step_peak(params: ACMSParams, duration: float, **integrator) -> float:
    """Largest tip deflection (m, along X, from the base) of the 0.01 s samples of the tip step."""
    plant = clamped_plant(params, **integrator)
    peak = 0.0
    for _ in range(int(math.ceil(duration / STEP))):
        y = plant.step(STEP, force=hold(plant), tip_force=(TIP_STEP, 0.0, 0.0))
        peak = max(peak, MK.modal_tip(y, plant.model.constants)[0][0] - y[0])
    return peak


def test_genalpha_is_the_modal_default_with_its_sub_steps():
    plant = Plant(make_model(THREE.replace(**{"arm.routing": "disks"})))
    assert plant.integrator.method == "genalpha" and plant.integrator.rho_inf == 0.5
    omega = plant.model.arm_frequencies()
    assert omega.shape == (6,)
    # the modes in pairs (two planes); the disks' 1.86 / 10.5 Hz of the beam (test_tip_step)
    assert omega[0] / (2 * math.pi) == pytest.approx(1.86, rel=0.01)
    assert omega[2] / (2 * math.pi) == pytest.approx(10.5, rel=0.02)
    assert plant.max_step == pytest.approx(GA.RESOLVED_PHASE / omega[2])  # all but the top mode resolved
    assert Plant(make_model(ACMSParams())).integrator.method == "rk4"  # the paper's plant: unchanged
    for bad in (-0.1, 0.0, 0.04, 1.5, math.nan, "0.5", True):
        with pytest.raises(ParameterError, match="integrator.rho_inf"):
            IntegratorSettings("genalpha", rho_inf=bad)
    with pytest.raises(ParameterError, match="integrator.newton_tol"):
        IntegratorSettings("genalpha", newton_tol=0.0)
    with pytest.raises(ParameterError, match="'genalpha' is for the modal arm"):
        Plant(make_model(ACMSParams()), integrator=IntegratorSettings("genalpha"))


@pytest.mark.parametrize("disks", [False, True], ids=["bare", "disks"])
def test_tip_step_first_peak_within_one_percent_of_the_beam(disks):
    """Undamped, as the issue's reference; ros2 at the same step misses the bare one by 5 %
    (it damps the 24 Hz mode)."""
    params = UNDAMPED if disks else UNDAMPED.replace(**{"arm.disk_count": 0})
    beam = HangingBeam.from_params(params, disks=disks, damped=False).step_response(TIP_STEP, ELEMENTS)
    period = 1.0 / beam.frequencies[0]
    reference = beam.peak(period)[0]
    peak = tip_step_peak(params, period)
    print(
        f"\n{'disks' if disks else 'bare'}: genalpha {peak / reference - 1:+.2%} of the beam's {reference * 1e3:.3f} mm"
    )
    assert peak == pytest.approx(reference, rel=0.01)  # measured -0.22 % bare, -0.30 % disks
    if not disks:
        assert tip_step_peak(params, period, method="ros2") < 0.96 * reference  # measured -5.1 %


def test_damped_tendon_step_within_one_percent_of_mujoco():
    """1 N on tendon 1 through the disks from rest, the default Kelvin-Voigt damping: the peak
    bending angle against MuJoCo's (MUJOCO_TENDON_PEAK), and against the same model integrated
    by rk4 at 0.1 ms (what the time integration alone costs: measured 3e-5)."""
    params = THREE.replace(**{"arm.routing": "disks"})

    def peak(**integrator):
        plant = clamped_plant(params, **integrator)
        return max(
            plant.model.bending_angle(plant.step(STEP, force=hold(plant), tensions=(1.0, 0.0, 0.0))[:12])
            for _ in range(35)
        )  # the peak is at 0.27 s

    ours, fine = peak(), peak(method="rk4", max_step=1e-4)
    print(f"\ntendon step: genalpha {ours:.5f} rad, rk4 at 0.1 ms {fine:.5f}, MuJoCo {MUJOCO_TENDON_PEAK}")
    assert ours == pytest.approx(MUJOCO_TENDON_PEAK, rel=0.01)  # measured +0.05 %
    assert ours == pytest.approx(fine, rel=1e-3)


def mechanical_energy(plant: Plant, force: float) -> float:
    """Kinetic + potential energy (J) with the constant hold force's potential -f z."""
    kinetic, potential = plant.model.energy(plant.xi, plant.xi_dot)
    return kinetic + potential - force * plant.xi[2]


def test_undamped_energy_drift_below_half_a_percent_over_ten_seconds():
    """rho_inf = 1 (no numerical dissipation): released bent in all three modes and swinging
    out of plane, the undamped hanging arm keeps its energy above the hanging equilibrium to
    0.5 % over 10 s (measured 0.16 %); ros2 at the same step loses 76 %."""
    params = UNDAMPED.replace(**{"arm.routing": "disks"})
    xi0 = np.zeros(12)
    xi0[6:] = (0.3, 0.0, 0.05, 0.02, -0.02, 0.01)
    xi_dot0 = np.zeros(12)
    xi_dot0[7] = 0.5

    def drift(**integrator):
        plant = clamped_plant(params, **integrator)
        f = hold(plant)[2]
        equilibrium = mechanical_energy(plant, f)  # straight and at rest
        plant.reset(xi0, xi_dot0)
        e0 = mechanical_energy(plant, f)
        worst = 0.0
        for _ in range(1000):
            plant.step(STEP, force=(0.0, 0.0, f))
            worst = max(worst, abs(mechanical_energy(plant, f) - e0))
        return worst / (e0 - equilibrium)

    ours = drift(method="genalpha", rho_inf=1.0)
    ros2 = drift(method="ros2")
    print(f"\nenergy drift over 10 s: genalpha (rho_inf 1) {ours:.2e}, ros2 {ros2:.2e}")
    assert ours <= 5e-3
    assert ros2 > 0.02


@pytest.mark.parametrize("rho_inf", [1.0, 0.5, 0.05])
def test_second_order_under_restarts(rho_inf):
    """Hovering thrusts, a tendon and a tip force on the bent, moving arm for 0.2 s, one
    sub-step per step restarted at every step (as at every communication step): the error
    against rk4 at 20 us falls four-fold per halved step (order >= 1.9 measured at 2.0)."""
    params = THREE.replace(**{"arm.routing": "disks"})
    model = make_model(params)
    act = Plant(model).actuation
    hover = model.total_mass * model.gravity / (8 * math.cos(math.radians(params.rotors.cant_deg)))
    inp = act.input_vector(thrusts=np.full(8, hover), tensions=(1.0, 0.0, 0.0), tip_force=(5e-3, 0.0, 0.0))
    y0 = np.zeros(24)
    y0[6], y0[8], y0[18] = 0.2, 0.02, 0.5
    duration = 0.2
    reference = MK.modal_rk4_advance(y0, inp, duration, 2e-5, model.constants)
    errors = []
    for dt in (0.01, 0.005, 0.0025):
        y = y0.copy()
        for _ in range(int(round(duration / dt))):
            converged, y = GA.modal_genalpha_advance(y, inp, dt, dt, rho_inf, 1e-8, 1, model.constants)
            assert converged
        errors.append(np.abs(y - reference).max())
    order = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    print(f"\nrho_inf {rho_inf}: errors {np.array(errors)}, order {order}")
    assert order.min() >= 1.9


def restarted_step_map(rho_inf, omega_h, substeps, zeta):
    """The 2x2 map (q, v) -> (q, v) of one communication step of the plant's generalized-alpha
    scheme on q'' = -q - 2 zeta q' (omega = 1, sub-step h = omega_h): restarted from
    a_0 = acc_0 + (alpha_m - alpha_f) h z with the jerk filtered as ``genalpha._start`` does,
    (1 + h c + h^2 k) z = jerk - h k acc, then ``substeps`` steps of the scheme (the module
    docstring's equations, written out here for the linear case)."""
    am, af, g, b = GA.genalpha_parameters(rho_inf)
    h, k, c = omega_h, 1.0, 2.0 * zeta
    out = np.empty((2, 2))
    for col, (q, v) in enumerate(((1.0, 0.0), (0.0, 1.0))):
        acc = -k * q - c * v
        z = (-k * v - c * acc - h * k * acc) / (1.0 + h * c + h * h * k)
        a = acc + (am - af) * h * z
        for _ in range(substeps):
            q_p, v_p = q + h * v + h * h * (0.5 - b) * a, v + h * (1.0 - g) * a
            a1 = ((1 - af) * (-k * q_p - c * v_p) + af * acc - am * a) / (
                (1 - am) + (1 - af) * (k * h * h * b + c * h * g)
            )
            q, v = q_p + h * h * b * a1, v_p + h * g * a1
            a, acc = a1, -k * q - c * v
        out[:, col] = q, v
    return out


def test_restarted_scheme_is_stable():
    """Restarted at every communication step, the scheme amplifies nothing for the rho_inf the
    plant takes (integrators.MIN_RHO_INF and up), 1 to 8 sub-steps, damping ratios 0 to 3 and
    omega h up to 1000; at rho_inf = 0 two sub-steps grow an undamped mode near omega h = 5.8 by
    1.5 % a step, which is why the plant refuses it."""
    from acms_fmu.model.integrators import MIN_RHO_INF

    omega_h = np.logspace(-1, 3, 400)

    def radius(rho_inf, substeps, zeta):
        return max(np.abs(np.linalg.eigvals(restarted_step_map(rho_inf, w, substeps, zeta))).max() for w in omega_h)

    for rho_inf in (MIN_RHO_INF, 0.1, 0.5, 0.9, 1.0):
        for substeps in range(1, 9):
            for zeta in (0.0, 0.02, 0.2, 1.0, 3.0):
                assert radius(rho_inf, substeps, zeta) <= 1.0 + 1e-9
    assert radius(0.0, 2, 0.0) > 1.01
