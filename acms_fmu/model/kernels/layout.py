"""The layout of the model constants every compiled kernel of the one-section model takes.

The constants are one argument ``model``: a plain tuple of eight arrays laid out as the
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
#: and axial inertia (kg m^2) about its own axes; then the UAV's 3x3 inertia (kg m^2, F_q),
#: the scalars (one float64 array: numba passes a few arrays in a tuple faster than 30 items),
#: the rotors (n x ROTOR_COLUMNS, see ``ROTOR_*``) and per arm body its cross-flow drag
#: factor rho/2 C_d d w (kg/m^2 times m: the backbone's length it stands for; 0 for disks);
#: the contact surfaces (one row each, ``SURFACE_*`` columns; none: no contact, ``kernels.contact``).
(
    MODEL_BODY_SIGMA,
    MODEL_BODY_MASS,
    MODEL_BODY_INERTIA_TRANSVERSE,
    MODEL_BODY_INERTIA_AXIAL,
    MODEL_UAV_INERTIA,
    MODEL_SCALARS,
    MODEL_ROTORS,
    MODEL_BODY_DRAG,
    MODEL_SURFACES,
) = range(9)
#: Positions in model[MODEL_SCALARS]: arm length l (m), arm base below the UAV centre (m), UAV
#: mass (kg), gravity (m/s^2), bending stiffness k_el (N m/rad, eq. 22 corrected), bending
#: damping mu_b (N m s/rad, eq. 12 corrected), ground plane on (1) or off (0), its height (m),
#: stiffness (N/m), damping (N s/m), friction coefficient (-), slip speed (m/s), landing-gear
#: height and radius (m), the bending end stop's angle (rad), stiffness (N m/rad) and damping
#: (N m s/rad: critical times arm.stop_damping_ratio, see ``dynamics.stop_damping``); the rotors'
#: speed time constant (s, 0: ideal), thrust coefficient k_f (N s^2), lowest and highest speed
#: (rad/s), the thrust at the highest (N, rotors.max_thrust itself), rotor drag k_d and inflow k_z (kg/rad); the body drag factors rho/2 C_d A along
#: body x, y, z (kg/m); aerodynamics on (1: any drag factor above is not 0) or off (0); the
#: rotors' spin inertia J_r (kg m^2, 0: no gyroscopic torque).
(
    SCALAR_ARM_LENGTH,
    SCALAR_BASE_OFFSET,
    SCALAR_UAV_MASS,
    SCALAR_GRAVITY,
    SCALAR_BENDING_STIFFNESS,
    SCALAR_BENDING_DAMPING,
    SCALAR_GROUND_ON,
    SCALAR_GROUND_HEIGHT,
    SCALAR_GROUND_STIFFNESS,
    SCALAR_GROUND_DAMPING,
    SCALAR_GROUND_FRICTION,
    SCALAR_GROUND_SLIP_SPEED,
    SCALAR_GEAR_HEIGHT,
    SCALAR_GEAR_RADIUS,
    SCALAR_STOP_ANGLE,
    SCALAR_STOP_STIFFNESS,
    SCALAR_STOP_DAMPING,
    SCALAR_ROTOR_TIME_CONSTANT,
    SCALAR_THRUST_COEFFICIENT,
    SCALAR_ROTOR_MIN_SPEED,
    SCALAR_ROTOR_MAX_SPEED,
    SCALAR_MAX_THRUST,
    SCALAR_ROTOR_DRAG,
    SCALAR_ROTOR_INFLOW,
    SCALAR_BODY_DRAG,
    _SCALAR_BODY_DRAG_Y,
    _SCALAR_BODY_DRAG_Z,
    SCALAR_AERO_ON,
    SCALAR_ROTOR_INERTIA,
) = range(29)
SCALAR_COUNT = SCALAR_ROTOR_INERTIA + 1

#: Columns of model[MODEL_ROTORS], one row per rotor: its column of the allocation matrix A
#: (eq. 30: body force and torque per newton of thrust, 6), its hub r_i (m, F_q, 3), its
#: unit thrust axis n_i (F_q, 3) and its spin axis s_i = -Gamma_i n_i (F_q, 3: the rotor's
#: angular velocity relative to the UAV per rad/s of speed; its drag torque Gamma_i k f_i
#: opposes the spin).
ROTOR_WRENCH, ROTOR_POSITION, ROTOR_AXIS, ROTOR_SPIN = 0, 6, 9, 12
ROTOR_COLUMNS = ROTOR_SPIN + 3

#: Columns of model[MODEL_SURFACES], one row per surface: its kind (the index in
#: ``params.SURFACE_KINDS``), centre (m, world, 3), unit direction (a plane's normal, a
#: cylinder's axis; 3), the box's half edges (m, 3), the cylinder's radius and half length (m),
#: then the tip's contact law: Hunt-Crossley stiffness k (N/m^n), exponent n, damping factor
#: alpha (s/m), friction coefficient mu, slip speed (m/s).
(
    SURFACE_KIND,
    SURFACE_CENTER,
    SURFACE_DIRECTION,
    SURFACE_HALF_SIZE,
    SURFACE_RADIUS,
    SURFACE_HALF_LENGTH,
    SURFACE_STIFFNESS,
    SURFACE_EXPONENT,
    SURFACE_DISSIPATION,
    SURFACE_FRICTION,
    SURFACE_SLIP_SPEED,
) = 0, 1, 4, 7, 10, 11, 12, 13, 14, 15, 16
SURFACE_COLUMNS = SURFACE_SLIP_SPEED + 1
