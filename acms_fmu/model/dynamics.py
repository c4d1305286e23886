"""The coupled Euler-Lagrange model of the UAV and its continuum arm (paper secs. 2-4).

Generalized coordinates xi = [x, y, z, roll, pitch, yaw, ux, uy] (m, rad); see
``kinematics`` for the arm chart. The equations of motion are eq. 24,

    B(xi) xi_ddot + C(xi, xi_dot) xi_dot + G(xi) + damping(xi_dot) = u,

with damping(xi_dot) = dD/dxi_dot of the Rayleigh damping ``D = mu_b |u_dot|^2 / 2`` (eq. 12
corrected) and u the generalized forces (``actuation.generalized_forces``). The heavy lifting is in
the compiled kernels of ``kernels``; this class holds the parameters and gives the
Pinocchio-style names. It is the one-section model; ``factory.make_model(params)`` builds it or,
with ``arm.modes > 1`` (or ``arm.routing = "disks"``), the
:class:`~acms_fmu.model.modal_dynamics.ModalACMSModel`: the arm in curvature modes, with
``n_coordinates`` = 6 + 2 modes.
"""

from __future__ import annotations

import numpy as np

from .kernels import contact, forces, layout, rigid
from .kinematics import arm_section, rotation_matrix, section_rotation
from ..names import COORDINATE_NAMES
from ..validation import is_finite_number
from .params import SURFACE_KINDS, ACMSParams, ParameterError
from .rotor_geometry import allocation_matrix, rotor_axes, rotor_positions

N_COORDINATES = 8
#: RK4 is stable for ``|lambda h|`` below 2.78 on the negative real axis and 2.83 on the imaginary
#: axis; sub-steps are sized for ``|lambda|max h = 2.5`` (a 10 % margin: B changes with the shape).
RK4_STABILITY = 2.5


def stop_dynamics(arm, B, direction) -> tuple[float, float]:
    """(c_s, rate) of the bending end stop (``arm.stop_stiffness`` k_s) meeting the effective
    inertia m = 1 / (g^T B^-1 g) (kg m^2) that the mass matrix B at the limit shows along the
    stop's direction g (d theta / d xi): the damping c_s = zeta 2 sqrt(k_s m) (N m s/rad,
    zeta = ``arm.stop_damping_ratio``) and the largest rate ``|lambda|`` (1/s) of m d'' + c_s d' +
    k_s d = 0, sqrt(k_s / m) (zeta + sqrt(zeta^2 - 1) when over-damped), which sizes RK4 steps."""
    g = np.asarray(direction, dtype=float)
    m = 1.0 / float(g @ np.linalg.solve(B, g))
    k, zeta = arm.stop_stiffness, arm.stop_damping_ratio
    omega = np.sqrt(k / m)
    return float(2.0 * zeta * np.sqrt(k * m)), float(omega * (zeta + np.sqrt(max(zeta * zeta - 1.0, 0.0))))


def model_constants(params: ACMSParams) -> tuple:
    """The model constants every kernel takes, laid out as ``kernels.layout.MODEL_*`` say.

    The arm's bodies: the backbone at Gauss-Legendre nodes on [0, l] (the backbone integrals
    of eq. 19), mass rho A w_i and section inertia rho I_s w_i diag(1, 1, 2), then the disks,
    thin disks at s = j l / n (eq. 17); the scalars at their ``kernels.layout.SCALAR_*`` positions.
    Then the rotors (``rotor_table``) and the backbone nodes' drag factors rho/2 C_d d w_i
    (``kernels.aero``; the disks' 0), and the contact surfaces (``surface_table``). Nine C-contiguous float64 arrays, so that the kernels
    are compiled for one tuple type.
    """
    arm, env, uav = params.arm, params.environment, params.uav
    x, wts = np.polynomial.legendre.leggauss(arm.quadrature_nodes)
    seg = 0.5 * arm.length * wts  # m of backbone per node
    lin_density = arm.density * arm.area  # kg/m
    rot_density = arm.density * arm.second_moment  # section inertia per length, kg m
    nd = arm.disk_count
    disk_t = 0.25 * arm.disk_mass * arm.disk_radius**2
    scalars = np.zeros(layout.SCALAR_COUNT)
    for index, value in (
        (layout.SCALAR_ARM_LENGTH, arm.length),
        (layout.SCALAR_BASE_OFFSET, arm.base_offset),
        (layout.SCALAR_UAV_MASS, uav.mass),
        (layout.SCALAR_GRAVITY, env.gravity),
        (layout.SCALAR_BENDING_STIFFNESS, arm.bending_stiffness),
        (layout.SCALAR_BENDING_DAMPING, arm.bending_damping),
        (layout.SCALAR_GROUND_ON, 1.0 if env.ground else 0.0),
        (layout.SCALAR_GROUND_HEIGHT, env.ground_height),
        (layout.SCALAR_GROUND_STIFFNESS, env.ground_stiffness),
        (layout.SCALAR_GROUND_DAMPING, env.ground_damping),
        (layout.SCALAR_GROUND_FRICTION, env.ground_friction),
        (layout.SCALAR_GROUND_SLIP_SPEED, env.ground_slip_speed),
        (layout.SCALAR_GEAR_HEIGHT, uav.gear_height),
        (layout.SCALAR_GEAR_RADIUS, uav.gear_radius),
        (layout.SCALAR_STOP_ANGLE, arm.max_bending),
        (layout.SCALAR_STOP_STIFFNESS, arm.stop_stiffness),
    ):
        scalars[index] = value
    half_rho = 0.5 * env.air_density
    body_drag = half_rho * uav.drag_coefficient * np.asarray(uav.frontal_area, dtype=float)
    backbone_drag = half_rho * arm.drag_coefficient * 2.0 * arm.backbone_radius * seg  # per node, kg/m
    rotors = params.rotors
    for index, value in (
        (layout.SCALAR_ROTOR_TIME_CONSTANT, rotors.time_constant),
        (layout.SCALAR_THRUST_COEFFICIENT, rotors.thrust_coefficient),
        (layout.SCALAR_ROTOR_MIN_SPEED, rotors.min_speed),
        (layout.SCALAR_ROTOR_MAX_SPEED, rotors.max_speed),
        (layout.SCALAR_MAX_THRUST, rotors.max_thrust),
        (layout.SCALAR_ROTOR_DRAG, rotors.drag_coefficient),
        (layout.SCALAR_ROTOR_INFLOW, rotors.inflow_coefficient),
        (layout.SCALAR_AERO_ON, 1.0 if params.aerodynamic else 0.0),
        (layout.SCALAR_ROTOR_INERTIA, rotors.inertia),
    ):
        scalars[index] = value
    scalars[layout.SCALAR_BODY_DRAG : layout.SCALAR_BODY_DRAG + 3] = body_drag
    c = (
        np.concatenate([0.5 * (x + 1.0), np.arange(1, nd + 1) / nd if nd else np.zeros(0)]),  # MODEL_* order
        np.concatenate([lin_density * seg, np.full(nd, arm.disk_mass)]),
        np.concatenate([rot_density * seg, np.full(nd, disk_t)]),
        np.concatenate([2.0 * rot_density * seg, np.full(nd, 2.0 * disk_t)]),
        np.diag(np.asarray(uav.inertia, dtype=float)),
        scalars,
        rotor_table(rotors),
        np.concatenate([backbone_drag, np.zeros(nd)]),
        surface_table(params.contact),
    )
    constants = tuple(np.ascontiguousarray(a, dtype=np.float64) for a in c)
    scalars = constants[layout.MODEL_SCALARS]
    scalars[layout.SCALAR_STOP_DAMPING] = stop_dynamics(arm, *_stop_inertia(constants))[0]
    return constants


def surface_table(contact) -> np.ndarray:
    """The contact surfaces as ``kernels.layout.SURFACE_*`` rows (0 rows: no contact)."""
    table = np.zeros((len(contact.surfaces), layout.SURFACE_COLUMNS))
    for row, s in zip(table, contact.surfaces):
        row[layout.SURFACE_KIND] = SURFACE_KINDS.index(s.kind)
        row[layout.SURFACE_CENTER : layout.SURFACE_CENTER + 3] = s.center
        direction = np.asarray(s.normal if s.kind == "plane" else s.axis, dtype=float)
        row[layout.SURFACE_DIRECTION : layout.SURFACE_DIRECTION + 3] = direction / np.linalg.norm(direction)
        row[layout.SURFACE_HALF_SIZE : layout.SURFACE_HALF_SIZE + 3] = 0.5 * np.asarray(s.size, dtype=float)
        row[layout.SURFACE_RADIUS], row[layout.SURFACE_HALF_LENGTH] = s.radius, 0.5 * s.length
        for column, value in (
            (layout.SURFACE_STIFFNESS, contact.stiffness),
            (layout.SURFACE_EXPONENT, contact.exponent),
            (layout.SURFACE_DISSIPATION, contact.dissipation),
            (layout.SURFACE_FRICTION, contact.friction),
            (layout.SURFACE_SLIP_SPEED, contact.slip_speed),
        ):
            row[column] = value
    return table


def rotor_table(rotors) -> np.ndarray:
    """model[MODEL_ROTORS]: per rotor its column of eq. 30's A, its hub, its thrust axis and
    its spin axis (F_q), as the ``kernels.layout.ROTOR_*`` columns say."""
    table = np.zeros((rotors.count, layout.ROTOR_COLUMNS))
    table[:, layout.ROTOR_WRENCH : layout.ROTOR_WRENCH + 6] = allocation_matrix(rotors).T
    table[:, layout.ROTOR_POSITION : layout.ROTOR_POSITION + 3] = rotor_positions(rotors)
    axes = rotor_axes(rotors)
    table[:, layout.ROTOR_AXIS : layout.ROTOR_AXIS + 3] = axes
    table[:, layout.ROTOR_SPIN : layout.ROTOR_SPIN + 3] = -np.asarray(rotors.gamma, dtype=float)[:, None] * axes
    return table


def _stop_inertia(constants) -> tuple[np.ndarray, np.ndarray]:
    """(B, g): the mass matrix with the arm at its end stop (bent in x, the UAV level) and the
    stop's direction there, e_ux."""
    xi = np.zeros(N_COORDINATES)
    xi[6] = constants[layout.MODEL_SCALARS][layout.SCALAR_STOP_ANGLE]
    return rigid.dynamics_terms(xi, np.zeros(N_COORDINATES), constants)[0], np.eye(N_COORDINATES)[6]


class ACMSModel:
    """Dynamics of the ACMS for one set of parameters.

    >>> model = ACMSModel()
    >>> xi, xi_dot = np.zeros(8), np.zeros(8)
    >>> acc = model.acceleration(xi, xi_dot, model.gravity_vector(xi))  # hover: xi_ddot = 0
    """

    #: Generalized coordinates (6 + 2 arm.modes; the modal model sets its own).
    n_coordinates = N_COORDINATES
    coordinate_names = COORDINATE_NAMES
    #: True for the modal model (its kernels, input layout and integrators are ``kernels.modal``').
    modal = False

    def __init__(self, params: ACMSParams | None = None):
        self.params = params if params is not None else ACMSParams()
        if self.params.arm.modal:
            raise ValueError(
                f"ACMSModel is the one-section model; arm.modes = {self.params.arm.modes}, "
                f"arm.routing = {self.params.arm.routing!r} is the modal model: make_model(params)"
            )
        #: What the kernels take (see :func:`model_constants`); Pinocchio's "Model" part:
        #: constant, while the kernels' workspace is their own.
        self.constants = model_constants(self.params)
        self.body_sigma = self.constants[layout.MODEL_BODY_SIGMA]
        self.body_mass = self.constants[layout.MODEL_BODY_MASS]
        #: the body at the tip (the last disk, at s = l; None without disks): a payload's
        self.tip_body = self.body_mass.size - 1 if self.params.arm.disk_count else None
        self._hold_payload()

    def _vec(self, v) -> np.ndarray:
        return _vec(v)

    def _hold_payload(self) -> None:
        """No payload yet; the tip body's own mass, to which a grasped one is added."""
        self.payload = 0.0  # kg
        self._tip_mass = None if self.tip_body is None else float(self.body_mass[self.tip_body])

    def grasp(self, mass: float) -> None:
        """Carry a point mass (kg) at the arm tip from now on; 0 releases it. Its weight and
        inertia enter eq. 19-25 as the tip body's: the kernels read the constants' body
        masses, changed here in place (so the plant, its compiled loop and outputs see it)."""
        if not (is_finite_number(mass) and mass >= 0):
            raise ParameterError(f"grasp = {mass!r} is invalid: must be a payload mass >= 0 (kg)")
        if self.tip_body is None:
            raise ParameterError("grasp: arm.disk_count = 0 leaves no body at the tip to carry a payload")
        self.body_mass[self.tip_body] = self._tip_mass + mass
        self.payload = float(mass)

    # --- scalar facts ---------------------------------------------------------------
    @property
    def total_mass(self) -> float:
        """UAV plus backbone (as integrated) plus disks (kg)."""
        return float(self.params.uav.mass + self.body_mass.sum())

    @property
    def gravity(self) -> float:
        return self.params.environment.gravity

    # --- dynamics -------------------------------------------------------------------
    def mass_matrix(self, xi) -> np.ndarray:
        """B(xi), eq. 19 (8x8, symmetric positive definite)."""
        return rigid.dynamics_terms(_vec(xi), np.zeros(8), self.constants)[0]

    def coriolis_matrix(self, xi, xi_dot) -> np.ndarray:
        """C(xi, xi_dot), eq. 26 up to a factorization with B_dot - 2C skew-symmetric."""
        return rigid.coriolis_matrix(_vec(xi), _vec(xi_dot), self.constants)

    def coriolis_vector(self, xi, xi_dot) -> np.ndarray:
        """C(xi, xi_dot) xi_dot, computed without forming C."""
        return rigid.dynamics_terms(_vec(xi), _vec(xi_dot), self.constants)[1]

    def gravity_vector(self, xi) -> np.ndarray:
        """G(xi) = dU/dxi, eqs. 20-25 with the corrected elastic term."""
        return rigid.dynamics_terms(_vec(xi), np.zeros(8), self.constants)[2]

    def contact(self, xi, xi_dot) -> tuple[np.ndarray, np.ndarray]:
        """(generalized force (8,), ``contact.CONTACT_*`` array: world force, penetration,
        slip speed) of the tip's contact with the surfaces (``params.contact``)."""
        u = np.zeros(8)
        return u, contact.section_tip_contact(_vec(xi), _vec(xi_dot), self.constants, u)

    def damping_force(self, xi_dot) -> np.ndarray:
        """dD/dxi_dot for ``D = mu_b |u_dot|^2 / 2`` (eq. 12 corrected)."""
        out = np.zeros(8)
        out[6:8] = self.params.arm.bending_damping * _vec(xi_dot)[6:8]
        return out

    def ground_force(self, xi, xi_dot) -> np.ndarray:
        """Generalized force of the ground on the landing gear (zero when the ground is off)."""
        return forces.ground_forces(_vec(xi), _vec(xi_dot), self.constants)

    def acceleration(self, xi, xi_dot, u) -> np.ndarray:
        """xi_ddot solving eq. 24 for the generalized forces u (8,)."""
        return rigid.acceleration(_vec(xi), _vec(xi_dot), _vec(u), self.constants)

    def energy(self, xi, xi_dot) -> tuple[float, float]:
        """(kinetic, potential) energy in J; potential includes gravity, bending and the end
        stop's spring past arm.max_bending."""
        xi, xi_dot = _vec(xi), _vec(xi_dot)
        B, _, _, U = rigid.dynamics_terms(xi, xi_dot, self.constants)
        return 0.5 * float(xi_dot @ B @ xi_dot), float(U)

    def stable_rk4_step(self) -> float:
        """Longest RK4 step (s) stable for the bending end stop (its rate at the limit,
        :func:`stop_dynamics`; ``RK4_STABILITY``) and for the rotors' speed lag (rate 1 / tau);
        infinite without either. The rigid-body and elastic rates of the one section are far slower."""
        rate = stop_dynamics(self.params.arm, *_stop_inertia(self.constants))[1]
        tau = self.params.rotors.time_constant
        if tau > 0.0:
            rate = max(rate, 1.0 / tau)
        return RK4_STABILITY / rate if rate > 0.0 else np.inf

    # --- geometry -------------------------------------------------------------------
    def arm_points(self, xi, s) -> np.ndarray:
        """World positions of the backbone at arc lengths s (m), shape (len(s), 3)."""
        xi = _vec(xi)
        arm = self.params.arm
        R = rotation_matrix(*xi[3:6])
        s = np.atleast_1d(np.asarray(s, dtype=float))
        pts = np.empty((s.size, 3))
        for i, si in enumerate(s):
            p = arm_section(xi[6], xi[7], si / arm.length, arm.length, arm.base_offset)[0]
            pts[i] = xi[0:3] + R @ p
        return pts

    def tip_position(self, xi) -> np.ndarray:
        """World position of the arm tip (m)."""
        return self.arm_points(xi, [self.params.arm.length])[0]

    def tip_frame(self, xi) -> np.ndarray:
        """World orientation of the tip section, R_q R_s^q (columns n, b, t)."""
        xi = _vec(xi)
        return rotation_matrix(*xi[3:6]) @ section_rotation(xi[6], xi[7], 1.0)

    def center_of_mass(self, xi) -> np.ndarray:
        """World position of the whole system's centre of mass (m)."""
        xi = self._vec(xi)
        pts = self.arm_points(xi, self.body_sigma * self.params.arm.length)
        return (self.params.uav.mass * xi[0:3] + self.body_mass @ pts) / self.total_mass


def _vec(v) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (N_COORDINATES,):
        raise ValueError(f"expected a vector of {N_COORDINATES} generalized coordinates, got shape {a.shape}")
    return np.ascontiguousarray(a)
