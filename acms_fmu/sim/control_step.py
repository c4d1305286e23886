"""The compiled loops' control step (:mod:`closed_loop` over the one-section plant,
:mod:`modal_loop` over the modal one): step k's reference, ASMC command and recorded row, and
what a loop keeps of its plant step (``kept_step``).

Numba's on-disk cache is checked per source file: the loops list this module among their
``compiled_cache.flush_when_changed`` dependencies, and this one flushes its own cache when
the kernels (the model's, the controller's) or the trajectories' formulas it links in change.
"""

from __future__ import annotations

from numba import njit

from ..control.asmc_kernels import adapt_estimate, asmc_command
from ..control.trajectories import reference_rows
from ..model import kernels
from ..model import stops
from ..model.compiled_cache import flush_when_changed
from ..model.stops import Stop


@njit(cache=True)
def control_step(k, k0, dt, y, delta, rows, count, kind, prm, gains, adaptation, controller, layout, ref):
    """Step k's reference, ASMC command and record (every column of the row but the tip's),
    then the adaptation of delta (in place). The controller's model has one section: it reads
    xi = y[0:8], xi_dot = y[n:n+8] of the state y (2 n; a modal plant's pose and mode 0).
    Returns (thrusts, tensions, row)."""
    o_t, o_xi, o_xi_dot, o_tip, o_xi_d, o_thrust, o_tension, o_delta, o_saturated, o_clipped = layout
    sliding_gains, k_pi, delta_max = gains
    model, rotors, tendons = controller
    n = y.size // 2
    t = k * dt
    reference_rows(kind, prm, t, ref)
    xi = y[0:8].copy()
    xi_dot = y[n : n + 8].copy()
    # eqs. 36-39 and the allocation (asmc_kernels.asmc_command, its argument order)
    u, delivered, e, S, thrusts, feasible, shortfall, tensions, clipped = asmc_command(
        xi, xi_dot, ref[0], ref[1], ref[2], sliding_gains, delta, model, rotors, tendons
    )
    row = rows[k - k0]
    row[o_t] = t
    row[o_xi : o_xi + 8] = xi
    row[o_xi_dot : o_xi_dot + 8] = xi_dot
    row[o_xi_d : o_xi_d + 8] = ref[0]
    row[o_thrust : o_thrust + thrusts.size] = thrusts
    row[o_tension : o_tension + 3] = tensions
    row[o_delta : o_delta + 8] = delta
    row[o_saturated] = 0.0 if feasible else 1.0
    row[o_clipped] = 1.0 if clipped else 0.0
    count[0] += 1
    if adaptation:
        delta[:] = adapt_estimate(delta, k_pi, S, dt, not feasible, clipped, delta_max)
    return thrusts, tensions, row


@njit(cache=True)
def kept_step(code, y_new, h_new, y, h, rejected):
    """Keep a plant step's result (``stops.Stop`` code, new state, next step suggestion): y and
    h[0] take it when the step was taken (True), else rejected takes the refused state (False)."""
    if code != Stop.STEPPED:
        rejected[:] = y_new
        return False
    y[:] = y_new
    h[0] = h_new
    return True


def _flush_stale_cache() -> None:
    from ..control import allocation_kernels, asmc_kernels, trajectories

    flush_when_changed(
        [control_step, kept_step],
        [*kernels.MODULES, stops, asmc_kernels, allocation_kernels, trajectories],
        "control_step",
    )


_flush_stale_cache()
