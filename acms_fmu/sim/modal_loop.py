"""The compiled closed loop (:mod:`acms_fmu.sim.closed_loop`) over a modal plant (the arm in
curvature modes: ``plant.arm.modes > 1`` or tendons through the disks).

The reference and the controller are the one-section loop's (``control_step``:
the controller's model has one section and reads the pose and mode 0 of the modal state);
the plant is the modal model's (``kernels.modal``: the tensions themselves held, genalpha,
ros2 or rk4), the arm tip is the modal chain's, and the higher modes are recorded. It is a module of
its own so that a one-section run neither imports nor compiles the modal kernels (the
plant's cold start, issue #10).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..model import kernels, stops
from ..model.kernels import modal as MK
from ..model.kernels import genalpha, modal_step
from ..model.kernels.modal_step import modal_plant_step
from ..model.kernels.linalg import all_finite
from ..model.compiled_cache import flush_when_changed
from ..model.stops import Stop
from .control_step import control_step, kept_step


@njit(cache=True)
def run_modal_chunk(
    k0,
    k1,
    steps,
    dt,
    y,
    delta,
    h,
    rejected,
    rows,
    count,
    kind,
    prm,
    gains,
    adaptation,
    controller,
    plant_model,
    A,
    method,
    scheme,
    max_step,
    max_substeps,
    bending_limit,
    layout,
    higher_modes,
):
    """``closed_loop.run_chunk`` for the modal plant: y (2 n, n = 6 + 2 modes), h (1: the
    integrator's memory, genalpha's Newton contraction, carried from step to step as
    ``Plant`` carries it) and rejected (2 n) in place, each step ``kernels.modal_step.modal_plant_step`` (method:
    ``INTEGRATORS.index``, rk4's max_step already within its stability limit, or genalpha's
    resolution; scheme: genalpha's (rho_inf, newton_tol)); the higher
    modes ux1, uy1, ... and their rates recorded from column
    higher_modes of each row (report.raw_columns(n_rotors, modes))."""
    o_tip = layout[3]
    n = y.size // 2
    extra = n - 8
    inp = np.zeros(MK.MODAL_INPUT_U + n)  # MK.modal_input_size(n)
    ref = np.empty((3, 8))
    for k in range(k0, k1):
        thrusts, tensions, row = control_step(
            k, k0, dt, y, delta, rows, count, kind, prm, gains, adaptation, controller, layout, ref
        )
        row[o_tip : o_tip + 3] = MK.modal_tip(y, plant_model)[0]
        row[higher_modes : higher_modes + extra] = y[8:n]
        row[higher_modes + extra : higher_modes + 2 * extra] = y[n + 8 :]
        if k == steps:
            break
        # the held inputs (ModalActuation.input_vector: the rotors' body wrench, the tensions)
        if not (all_finite(thrusts) and all_finite(tensions)):
            return Stop.NON_FINITE_COMMAND
        for r in range(6):
            s = 0.0
            for j in range(thrusts.size):
                s += A[r, j] * thrusts[j]
            inp[MK.MODAL_INPUT_BODY_FORCE + r] = s  # the body torque follows the body force
        inp[MK.MODAL_INPUT_TENSIONS : MK.MODAL_INPUT_TENSIONS + 3] = tensions
        code, y_new, h_new = modal_plant_step(
            y, inp, dt, max_step, method, scheme[0], scheme[1], h[0], max_substeps, bending_limit, plant_model
        )
        if not kept_step(code, y_new, h_new, y, h, rejected):
            return code
    return Stop.STEPPED


def _flush_stale_cache() -> None:
    """The modal loop links in the kernels, the modal kernels (with the stop codes), the
    trajectories' formulas and the control step."""
    from ..control import allocation_kernels, asmc_kernels, trajectories
    from . import control_step as control

    flush_when_changed(
        [run_modal_chunk],
        [*kernels.MODULES, MK, genalpha, modal_step, stops, asmc_kernels, allocation_kernels, trajectories, control],
        "modal_loop",
    )


_flush_stale_cache()
