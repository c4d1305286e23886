"""Time integration of the ACMS state y = [xi, xi_dot] under held inputs.

The inputs ``inp`` are held over a step; their layout is that of
``kernels.forces.input_forces`` (generalized forces, body-fixed rotor wrench, world torque,
tip force), so rotor thrusts turn with the UAV within a step.

Two compiled integrators:

- ``rk4``: classical fixed-step Runge-Kutta 4; a communication step dt is split into
  ceil(dt / max_step) equal sub-steps.
- ``dopri5``: embedded Dormand-Prince 5(4) (the paper used a 5th-order Runge-Kutta at
  0.01 s) with per-component error control ``atol + rtol |y|``, first-same-as-last, and
  a maximum internal step. It lands exactly on the end of the communication step.

- ``ros2``: the linearly implicit Rosenbrock W-method of ``kernels.modal`` (second order,
  implicit in the stiff elastic and damping forces of the curvature modes), for the modal
  model (``arm.modes > 1`` or disk routing) only; there ``rk4`` runs too, with its sub-steps
  also capped at the stable step of the stiffest mode.
- ``genalpha``: the generalized-alpha method of Chung and Hulbert (``kernels.genalpha``:
  second order, Newton iterations on the model's residual, high-frequency dissipation set by
  ``rho_inf``), the modal model's default: its sub-steps resolve every mode but the top one
  of the modal basis (``ModalACMSModel.genalpha_step``), which it damps numerically.

The first two are compiled in ``kernels.step``, ros2 in ``kernels.modal``, genalpha in
``kernels.genalpha``; a step of the
plant (its checks and stop codes, ``stops``) is ``kernels.step.plant_step`` or
``kernels.modal_step.modal_plant_step`` (numba keys its on-disk cache on each function's own
file: compiled code calling another file's compiled code needs
``compiled_cache.flush_when_changed``, as the ``kernels`` package does).
"""

from __future__ import annotations

from .params import ParameterError

#: the methods; a method's index here is its code in the compiled plant steps
INTEGRATORS = ("rk4", "dopri5", "ros2", "genalpha")
#: The least generalized-alpha rho_inf a plant takes: restarted at every communication step from
#: the filtered jerk (``kernels.genalpha``'s ``_start``), two sub-steps of rho_inf = 0 amplify an
#: undamped mode near omega h = 5.8 by 1.5 % a step (the restart's linear map,
#: tests/test_genalpha.py); from rho_inf = 0.03 on, with any sub-steps and damping, none grows
MIN_RHO_INF = 0.05


def default_method(modal: bool) -> str:
    """The integrator a plant gets unless told otherwise: rk4 for the one-section arm (the
    paper's results), genalpha for the modal arm (its modes resolved at the plant's step, the
    top one damped: ``kernels.genalpha``)."""
    return "genalpha" if modal else "rk4"


def check_method(method: str, modal: bool) -> None:
    """Refuse an integrator the arm cannot take: ros2 and genalpha are the modal arm's, dopri5
    the one-section arm's (``arm.modal``)."""
    if method in ("ros2", "genalpha") and not modal:
        raise ParameterError(
            f"integrator.method = {method!r} is for the modal arm (arm.modes > 1 or "
            'arm.routing = "disks"); this arm has one section: use rk4 or dopri5'
        )
    if method == "dopri5" and modal:
        raise ParameterError(
            "integrator.method = 'dopri5' is not available for the modal arm (arm.modes > 1 or "
            'arm.routing = "disks"): use genalpha or ros2 (implicit in the stiff modes) or rk4'
        )


class IntegrationError(RuntimeError):
    """The integrator could not advance the state (non-finite state or step underflow)."""
