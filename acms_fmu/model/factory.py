"""``make_model(params)``: the dynamics a parameter set asks for.

One section (``arm.modes = 1``, continuous routing) is :class:`~acms_fmu.model.dynamics.ACMSModel`
over the compiled ``kernels.rigid``; more curvature modes or tendons through the disks is
:class:`~acms_fmu.model.modal_dynamics.ModalACMSModel` (``n_coordinates`` = 6 + 2 modes), imported
only then, so that a one-section process never loads (or compiles) the modal kernels.
"""

from __future__ import annotations

from .dynamics import ACMSModel
from .params import ACMSParams


def make_model(params: ACMSParams | None = None) -> ACMSModel:
    """The model of params (default parameters when None): one section or the modal arm."""
    if params is not None and params.arm.modal:
        from .modal_dynamics import ModalACMSModel

        return ModalACMSModel(params)
    return ACMSModel(params)
