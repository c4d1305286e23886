"""The layout of the model constants every compiled kernel of the one-section model takes.

The constants are one argument ``model``: a plain tuple of six arrays laid out as the
``MODEL_*`` and ``SCALAR_*`` index constants below say, built once per parameter set by
:func:`acms_fmu.model.dynamics.model_constants`. (Not a ``typing.NamedTuple``: numba types a
NamedTuple argument in Python at every call from Python, about 3 us, a plain tuple in C.)
The held inputs (``forces.INPUT_*``), the outputs (``outputs.OUT_*``) and the plant's output
block (``outputs.BLOCK_*``) are laid out by index constants too; numba compiles module-level
integers in as constants.
"""
from __future__ import annotations


#: Positions in the model-constants tuple (see :func:`acms_fmu.model.dynamics.model_constants`).
#: Per arm body (backbone quadrature nodes, then disks): its s / l, mass (kg), transverse
#: and axial inertia (kg m^2) about its own axes; then the UAV's 3x3 inertia (kg m^2, F_q)
#: and the scalars (one float64 array: numba passes six arrays in a tuple faster than 19 items).
(MODEL_BODY_SIGMA, MODEL_BODY_MASS, MODEL_BODY_INERTIA_TRANSVERSE, MODEL_BODY_INERTIA_AXIAL, MODEL_UAV_INERTIA,
 MODEL_SCALARS) = range(6)
#: Positions in model[MODEL_SCALARS]: arm length l (m), arm base below the UAV centre (m), UAV
#: mass (kg), gravity (m/s^2), bending stiffness k_el (N m/rad, eq. 22 corrected), bending
#: damping mu_b (N m s/rad, eq. 12 corrected), ground plane on (1) or off (0), its height (m),
#: stiffness (N/m), damping (N s/m), friction coefficient (-), slip speed (m/s), landing-gear
#: height and radius (m), the bending end stop's angle (rad), stiffness (N m/rad) and damping
#: (N m s/rad: critical times arm.stop_damping_ratio, see ``dynamics.stop_damping``).
(SCALAR_ARM_LENGTH, SCALAR_BASE_OFFSET, SCALAR_UAV_MASS, SCALAR_GRAVITY, SCALAR_BENDING_STIFFNESS,
 SCALAR_BENDING_DAMPING, SCALAR_GROUND_ON, SCALAR_GROUND_HEIGHT, SCALAR_GROUND_STIFFNESS, SCALAR_GROUND_DAMPING,
 SCALAR_GROUND_FRICTION, SCALAR_GROUND_SLIP_SPEED, SCALAR_GEAR_HEIGHT, SCALAR_GEAR_RADIUS, SCALAR_STOP_ANGLE,
 SCALAR_STOP_STIFFNESS, SCALAR_STOP_DAMPING) = range(17)
SCALAR_COUNT = SCALAR_STOP_DAMPING + 1
