"""Why a plant step is refused: the stop codes of the compiled plant steps
(``kernels.step.plant_step``, ``kernels.modal_step.modal_plant_step``, the compiled loops) and the one
wording of each (``Plant``'s IntegrationError, ``CompiledLoop.failure``).

The compiled code returns these codes (numba compiles an IntEnum member to its integer);
a module whose compiled code uses them lists this one among its
``compiled_cache.flush_when_changed`` dependencies.
"""

from __future__ import annotations

import math
from enum import IntEnum

#: How far (rad) past arm.max_bending a step is still computed: the end stop holds the arm
#: within hundredths of a radian of its limit, so a state a whole radian past it means that
#: something drives the arm harder than any tendon can (the stop then holds 2.6 N m, 12 times
#: the 14 N tendon's torque), and the backbone there (pi + 1 rad: 1.2 GPa) is past spring
#: steel's yield, outside the elastic model. Such a step is refused.
BENDING_GUARD = 1.0

#: ``|cos(pitch)|`` below which a pitch counts as near +-pi/2 (within about 11.5 deg), where the
#: roll-pitch-yaw angles' rate map, and so the mass matrix in these coordinates, is singular
NEAR_GIMBAL_LOCK_COS = 0.2


class Stop(IntEnum):
    """The outcome of a plant step (or of a compiled loop's chunk of steps)."""

    STEPPED = 0  # the step was taken (a loop: still running, or done)
    NON_FINITE = 1  # the integrated state has a NaN or an infinity
    BENT_TOO_FAR = 2  # the arm would bend past Plant.bending_limit
    TOO_MANY_SUBSTEPS = 3  # dt / max_step > integrator.max_substeps
    NON_FINITE_COMMAND = 4  # a compiled loop's controller commanded a non-finite thrust or tension


def refusal(
    code: Stop, t: float, dt: float, max_step: float, max_substeps: int, bending: float, max_bending: float
) -> str:
    """The reason of a refused step from time ``t`` (s) by ``dt`` (s) at internal steps of at
    most ``max_step`` (s); ``bending`` (rad) is that of the refused state."""
    if code == Stop.TOO_MANY_SUBSTEPS:
        return (
            f"a step of {dt!r} s at internal steps of at most {max_step!r} s needs more than "
            f"integrator.max_substeps = {max_substeps} of them: shorten the step or lengthen "
            f"integrator.max_step"
        )
    if code == Stop.BENT_TOO_FAR:
        return (
            f"the arm would bend to {bending:.4g} rad by t = {t + dt:.6f} s, more than {BENDING_GUARD:g} rad "
            f"past its end stop at arm.max_bending = {max_bending:.4g} rad: its drive overpowers the stop, and "
            f"the model does not hold there (the step is refused)"
        )
    if code == Stop.NON_FINITE_COMMAND:
        return f"the controller commanded a non-finite thrust or tension at t = {t:.6f} s"
    return f"state became non-finite at t = {t:.6f} s"


def indefinite_mass_matrix(t: float, pitch: float, bending: float, max_bending: float) -> str:
    """The reason of a step in which the mass matrix B(xi) stopped being positive definite (its
    Cholesky factorization failed), named by the limit of the model that the state at the
    step's start, ``pitch`` and ``bending`` (rad), had reached."""
    where = (
        f"the mass matrix B(xi) stopped being positive definite in the step from t = {t:.6f} s "
        f"(pitch {pitch:.4g} rad, arm bending {bending:.4g} rad)"
    )
    if abs(math.cos(pitch)) < NEAR_GIMBAL_LOCK_COS:
        cause = (
            "the pitch is near +-pi/2, where the roll-pitch-yaw angles' rates are singular (gimbal lock): "
            "the vehicle tipped onto its side, its controller or thrust did not hold the attitude"
        )
    elif bending > max_bending:
        cause = (
            f"the arm is bent past its end stop (arm.max_bending = {max_bending:.4g} rad): its drive "
            f"overpowers the stop"
        )
    else:
        cause = (
            "the state left the model's range within the step (a divergence): a shorter step "
            "(integrator.max_step) or gains the vehicle can follow"
        )
    return f"{where}: {cause}"
