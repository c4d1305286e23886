"""The one plant step of the modal plant (``step.plant_step``'s counterpart): the integrator
chosen by its index in ``integrators.INTEGRATORS``, rk4 and ros2 from ``modal``, generalized-alpha
from ``genalpha`` (its own module, which builds on ``modal``)."""

from __future__ import annotations

from numba import njit

from .genalpha import modal_genalpha_step
from .modal import modal_ros2_step, modal_rk4_step


@njit(cache=True)
def modal_plant_step(y, inp, dt, max_step, method, rho_inf, newton_tol, h, max_substeps, bending_limit, model):
    """``step.plant_step`` of the modal plant (the same checks, its bending the backbone's total
    turning): method is ``integrators.INTEGRATORS.index``'s (0 rk4, 2 ros2, 3 genalpha;
    max_step already within rk4's stability limit, or genalpha's resolution); rho_inf and
    newton_tol (in the places of the one-section step's rtol and atol) are genalpha's
    (``genalpha``); h is returned as it came. Returns (stops.Stop, the new or refused y, h).
    ``Plant`` calls the method's own step (``MODAL_STEPS``)."""
    if method == 0:
        return modal_rk4_step(y, inp, dt, max_step, rho_inf, newton_tol, h, max_substeps, bending_limit, model)
    if method == 2:
        return modal_ros2_step(y, inp, dt, max_step, rho_inf, newton_tol, h, max_substeps, bending_limit, model)
    return modal_genalpha_step(y, inp, dt, max_step, rho_inf, newton_tol, h, max_substeps, bending_limit, model)


#: The modal plant step of each integrator, by ``INTEGRATORS.index`` (dopri5 is refused).
MODAL_STEPS = {0: modal_rk4_step, 2: modal_ros2_step, 3: modal_genalpha_step}


def _flush_stale_cache() -> None:
    """The step links in the compiled code of ``modal`` and ``genalpha`` (and through them the
    one-section kernels' and the stop codes')."""
    import sys

    from .. import stops
    from ..compiled_cache import compiled, flush_when_changed
    from . import MODULES, genalpha, modal

    flush_when_changed(
        compiled(sys.modules[__name__]), [*MODULES, stops, modal, genalpha, sys.modules[__name__]], "modal_step"
    )


_flush_stale_cache()
