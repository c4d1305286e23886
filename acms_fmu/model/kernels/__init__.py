"""The compiled (numba) core of the coupled Euler-Lagrange model, one module per concept.
May import numpy, numba and, of model, only stops (the stop codes), compiled_cache, angles and params' limits.

- ``layout``: the model constants' layout (``MODEL_*``, ``SCALAR_*``)
- ``linalg``: small dense helpers, the Cholesky solve of eq. 24
- ``attitude``: R_q, Q, Q_dot of the Euler angles (eqs. 1-3), angle wrapping
- ``section``: the constant-curvature arm section (eqs. 6-8) and its bending end stop
- ``rigid``: the body sums B, C, G (eqs. 19-26) and eq. 24's acceleration
- ``forces``: the held inputs' layout and generalized forces (eqs. 27-29), the ground, input packing
- ``rotors``: the rotors' speed lag and the wrench of their speeds
- ``aero``: body, rotor and backbone drag relative to the air (the wind)
- ``contact``: the arm tip's contact with the world's surfaces (Hunt-Crossley, regularized Coulomb)
- ``step``: the integrators (rk4, dopri5) and the one plant step with its checks
- ``outputs``: what the plant reports, and the plant FMU's output block
- ``modal``: the arm in curvature modes (``arm.modes > 1`` or disk routing), imported only for it
- ``genalpha``: the modal plant's generalized-alpha integrator (over ``modal``)
- ``modal_step``: the modal plant's one step (rk4, ros2 or generalized-alpha)

The controller's law and allocation are compiled in ``acms_fmu.control.asmc_kernels`` and
``acms_fmu.control.allocation_kernels``.

numba keys its on-disk cache on each function's own file, and these modules call each
other's compiled code: the cache of all of them (``MODULES``) is flushed when any of their
sources, or the stop codes compiled into ``step``, changed (``compiled_cache``). A module
elsewhere whose compiled code calls these lists ``MODULES`` among its dependencies.
"""

from __future__ import annotations

from .. import stops
from ..compiled_cache import compiled, flush_when_changed
from . import aero, attitude, contact, forces, layout, linalg, outputs, rigid, rotors, section, step

#: the one-section model's kernel modules (``modal`` is not among them: it is imported on demand)
MODULES = (layout, linalg, attitude, section, rigid, forces, rotors, aero, contact, step, outputs)

flush_when_changed([fn for m in MODULES for fn in compiled(m)], [*MODULES, stops], "kernels")
