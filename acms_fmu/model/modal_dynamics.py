"""The coupled model with the arm in curvature modes (``arm.modes``, issue #14).

:class:`ModalACMSModel` is what ``make_model(params)`` (``factory``) builds when ``params.arm.modes > 1`` or
``params.arm.routing == "disks"``: the same Pinocchio-style interface over
n = 6 + 2 modes generalized coordinates [x, y, z, roll, pitch, yaw, ux, uy, ux1, uy1, ...]
(mode 0 keeps today's names), computed by the compiled ``kernels.modal`` over the chain of
``arm_modes``. With one mode and continuous routing it is today's model (tests compare them);
``make_model`` keeps ``ACMSModel`` and today's kernels for that case, and this module is not imported (nor its
kernels compiled) by a process that never asks for modes.
"""

from __future__ import annotations

import numpy as np

from .kernels import modal as MK
from ..names import coordinate_names
from ..validation import finite_vector as _finite
from .actuation import Actuation
from .arm_modes import ModalArm
from .dynamics import RK4_STABILITY, ACMSModel, model_constants, stop_dynamics
from .kinematics import rotation_matrix
from .params import ACMSParams

#: Pieces of the plant's backbone chain. Their own (second-order) error in the static tip
#: deflection is 0.17 % at 16 (arm_modes), a tenth of issue #14's 2 % bound, at half the cost
#: of 32 per evaluation.
PLANT_PIECES = 16


def modal_constants(params: ACMSParams, pieces: int = PLANT_PIECES, bodies=None) -> tuple:
    """The modal kernels' constants (``kernels.modal.MODAL_*`` layout) for ``params``.

    ``bodies``: (s (m), mass (kg), transverse inertia (kg m^2)) of point bodies along the
    backbone (axial inertia twice the transverse); None for :func:`lumped_bodies`. Other sets
    serve comparisons: ModalArm's Gauss nodes, or the constant-curvature model's bodies to
    compare the two models body for body. The disks (tendon routing) and the tip (tip force)
    are found among the bodies, or added without mass.
    """
    arm_p, env, uav = params.arm, params.environment, params.uav
    arm = ModalArm(params, arm_p.modes, pieces)
    s, mass, inertia = (np.asarray(b, dtype=float) for b in (bodies if bodies is not None else lumped_bodies(arm)))
    seg, sigma = arm._locate(s)
    s_of = arm.bounds[seg] + sigma * arm.piece_lengths[seg]
    wanted = np.concatenate([arm.disk_positions, [arm.length]])  # disks, then the tip
    found = [np.flatnonzero(np.abs(s_of - w) < 1e-12 * arm.length) for w in wanted]
    missing = np.array([w for w, f in zip(wanted, found) if f.size == 0])
    if missing.size:
        m_seg, m_sigma = arm._locate(missing)
        seg, sigma = np.concatenate([seg, m_seg]), np.concatenate([sigma, m_sigma])
        mass, inertia = (
            np.concatenate([mass, np.zeros(missing.size)]),
            np.concatenate([inertia, np.zeros(missing.size)]),
        )
        s_of = arm.bounds[seg] + sigma * arm.piece_lengths[seg]
    order = np.lexsort((sigma, seg))
    seg, sigma, mass, inertia, s_of = seg[order], sigma[order], mass[order], inertia[order], s_of[order]
    index = [int(np.flatnonzero(np.abs(s_of - w) < 1e-12 * arm.length)[0]) for w in wanted]
    continuous = -arm.tendon_lengths(np.zeros(arm.n_coordinates), "continuous")[1].T  # (2 modes, tendons)
    scalars = np.zeros(MK.MODAL_SCALAR_COUNT)
    scalars[MK.MODAL_SCALAR_UAV_MASS] = uav.mass
    scalars[MK.MODAL_SCALAR_GRAVITY] = env.gravity
    scalars[MK.MODAL_SCALAR_BASE_OFFSET] = arm_p.base_offset
    scalars[MK.MODAL_SCALAR_ROUTING] = MK.ROUTING_DISKS if arm_p.routing == "disks" else MK.ROUTING_CONTINUOUS
    scalars[MK.MODAL_SCALAR_TIP_BODY] = index[-1]
    scalars[MK.MODAL_SCALAR_STOP_ANGLE] = arm_p.max_bending
    scalars[MK.MODAL_SCALAR_STOP_STIFFNESS] = arm_p.stop_stiffness
    floats = (
        arm.coef,
        arm.piece_lengths,
        None,
        sigma,
        mass,
        inertia,
        None,
        arm.hole_offsets,
        arm.base_holes,
        continuous,
        np.diag(arm.stiffness_matrix),
        np.diag(arm.damping_matrix),
        np.diag(np.asarray(uav.inertia, float)),
        scalars,
    )
    c = [None if a is None else np.ascontiguousarray(a, dtype=np.float64) for a in floats]
    c[MK.MODAL_BODY_SEG] = np.ascontiguousarray(seg, dtype=np.int64)
    c[MK.MODAL_DISK_BODY] = np.array(index[:-1], dtype=np.int64)
    c.append(model_constants(params))  # MODAL_GROUND
    c = tuple(c)
    c[MK.MODAL_SCALARS][MK.MODAL_SCALAR_STOP_DAMPING] = stop_dynamics(arm_p, *_stop_inertia(c))[0]
    return c


def _stop_inertia(constants) -> tuple[np.ndarray, np.ndarray]:
    """(B, g): the mass matrix with the arm at its end stop (mode 0 bent in x to the stop's
    total turning, the higher modes straight, the UAV level) and the stop's direction there,
    the gradient of the total turning (``kernels.modal.modal_total_turning_gradient``)."""
    n = 6 + constants[MK.MODAL_STIFFNESS].size
    xi = np.zeros(n)
    xi[6] = constants[MK.MODAL_SCALARS][MK.MODAL_SCALAR_STOP_ANGLE]
    g = np.zeros(n)
    g[6:] = MK.modal_total_turning_gradient(xi[6:], constants[MK.MODAL_COEF])[1]
    return MK.modal_dynamics_terms(xi, np.zeros(n), constants)[0], g


def lumped_bodies(arm: ModalArm):
    """(s, mass, transverse inertia) of the plant's bodies: the backbone lumped at the chain's
    piece ends by the trapezoidal rule (second order, as the pieces themselves; the base end
    rides rigidly with the UAV), each disk added to the end it sits on. One body per piece
    end: the chain evaluates each piece once, a third of the points of two Gauss nodes per
    piece (``ModalArm.bodies``)."""
    h = arm.piece_lengths
    weights = np.concatenate([[0.5 * h[0]], 0.5 * (h[:-1] + h[1:]), [0.5 * h[-1]]])  # m of backbone per end
    mass = arm.line_density * weights
    inertia = arm.section_inertia * weights
    at = np.searchsorted(arm.bounds, arm.disk_positions - 1e-12 * arm.length)  # the disks' ends
    np.add.at(mass, at, arm.disk_mass)
    np.add.at(inertia, at, arm.disk_inertia)
    return arm.bounds, mass, inertia


class ModalACMSModel(ACMSModel):
    """Dynamics of the ACMS with the arm in ``params.arm.modes`` curvature modes.

    >>> model = ModalACMSModel(ACMSParams().replace(**{"arm.modes": 3}))
    >>> xi = np.zeros(model.n_coordinates)
    >>> acc = model.acceleration(xi, xi, model.gravity_vector(xi))  # hover: xi_ddot = 0
    """

    modal = True

    def __init__(self, params: ACMSParams | None = None, pieces: int = PLANT_PIECES, bodies=None):
        self.params = params if params is not None else ACMSParams()
        self.modes = self.params.arm.modes
        self.arm = ModalArm(self.params, self.modes, pieces)
        self.constants = modal_constants(self.params, pieces, bodies)
        self.n_coordinates = 6 + 2 * self.modes
        self.coordinate_names = coordinate_names(self.modes)
        s = (
            self.arm.bounds[self.constants[MK.MODAL_BODY_SEG]]
            + self.constants[MK.MODAL_BODY_SIGMA] * self.arm.piece_lengths[self.constants[MK.MODAL_BODY_SEG]]
        )
        self.body_sigma = s / self.arm.length
        self.body_mass = self.constants[MK.MODAL_BODY_MASS]
        self.tip_body = int(self.constants[MK.MODAL_SCALARS][MK.MODAL_SCALAR_TIP_BODY])  # a payload's (ACMSModel.grasp)
        self._hold_payload()

    def _vec(self, v) -> np.ndarray:
        a = np.asarray(v, dtype=np.float64)
        if a.shape != (self.n_coordinates,):
            raise ValueError(
                f"expected a vector of {self.n_coordinates} generalized coordinates "
                f"(arm.modes = {self.modes}), got shape {a.shape}"
            )
        return np.ascontiguousarray(a)

    # --- dynamics -------------------------------------------------------------------
    def mass_matrix(self, xi) -> np.ndarray:
        """B(xi) (n x n, symmetric positive definite), eq. 19 over the modal chain's bodies."""
        return MK.modal_dynamics_terms(self._vec(xi), np.zeros(self.n_coordinates), self.constants)[0]

    def coriolis_matrix(self, xi, xi_dot) -> np.ndarray:
        """C(xi, xi_dot), Kane's factorization (B_dot - 2C skew-symmetric)."""
        return MK.modal_coriolis_matrix(self._vec(xi), self._vec(xi_dot), self.constants)

    def coriolis_vector(self, xi, xi_dot) -> np.ndarray:
        """C(xi, xi_dot) xi_dot, computed without forming C."""
        return MK.modal_dynamics_terms(self._vec(xi), self._vec(xi_dot), self.constants)[1]

    def gravity_vector(self, xi) -> np.ndarray:
        """G(xi) = dU/dxi: the weight and the modes' elastic K q."""
        return MK.modal_dynamics_terms(self._vec(xi), np.zeros(self.n_coordinates), self.constants)[2]

    def damping_force(self, xi_dot) -> np.ndarray:
        """D q_dot, Kelvin-Voigt: mode k carries mu_b / (2k + 1) (``ModalArm.damping_matrix``)."""
        out = np.zeros(self.n_coordinates)
        out[6:] = self.constants[MK.MODAL_DAMPING] * self._vec(xi_dot)[6:]
        return out

    def ground_force(self, xi, xi_dot) -> np.ndarray:
        """Generalized force of the ground on the landing gear (zero when the ground is off)."""
        return MK.modal_ground_forces(self._vec(xi), self._vec(xi_dot), self.constants)

    def contact(self, xi, xi_dot) -> tuple[np.ndarray, np.ndarray]:
        """(generalized force (n,), ``contact.CONTACT_*`` array: world force, penetration,
        slip speed) of the tip's contact with the surfaces (``params.contact``)."""
        xi, xi_dot = self._vec(xi), self._vec(xi_dot)
        u = np.zeros(self.n_coordinates)
        state = MK.modal_tip_contact(xi, xi_dot, self.constants, MK.body_chain(xi, xi_dot, self.constants, False), u)
        return u, state

    def acceleration(self, xi, xi_dot, u) -> np.ndarray:
        """xi_ddot for the generalized forces u (n,): B xi_ddot = u - C xi_dot - G - D q_dot."""
        return MK.modal_acceleration(self._vec(xi), self._vec(xi_dot), self._vec(u), self.constants)

    def energy(self, xi, xi_dot) -> tuple[float, float]:
        """(kinetic, potential) energy in J; potential includes gravity and bending."""
        xi, xi_dot = self._vec(xi), self._vec(xi_dot)
        B, _, _, U = MK.modal_dynamics_terms(xi, xi_dot, self.constants)
        return 0.5 * float(xi_dot @ B @ xi_dot), float(U)

    def arm_frequencies(self) -> np.ndarray:
        """Undamped natural frequencies (rad/s, ascending) of the arm's modes about the hanging
        straight arm, base held: the arm blocks of B and of the Hessian of U (elastic K and the
        weight's geometric stiffness, by central differences of G)."""
        n = self.n_coordinates
        xi = np.zeros(n)
        eps = 1e-6
        stiffness = np.array(
            [
                (self.gravity_vector(xi + eps * e) - self.gravity_vector(xi - eps * e))[6:] / (2 * eps)
                for e in np.eye(n)[6:]
            ]
        ).T
        stiffness = 0.5 * (stiffness + stiffness.T)
        mass = self.mass_matrix(xi)[6:, 6:]
        return np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(mass, stiffness)).real))

    def genalpha_step(self) -> float:
        """Longest generalized-alpha sub-step (s) that resolves the arm's modes but the top one
        of the modal basis, ``genalpha.RESOLVED_PHASE`` rad of its fastest resolved one
        (:meth:`arm_frequencies`; each mode comes in two planes). The top mode is the basis'
        least accurate (3 modes, bare: 123 Hz against the beam's third at 68 Hz) and is left
        to the scheme's dissipation; with one mode, that mode is resolved."""
        from .kernels.genalpha import RESOLVED_PHASE

        omega = self.arm_frequencies()
        resolved = omega[-3] if omega.size > 2 else omega[-1]
        return RESOLVED_PHASE / resolved

    def stable_rk4_step(self) -> float:
        """Longest RK4 step (s) stable for the arm's modes, from the linearisation about the
        hovering straight arm (B, the Hessian of U and the damping; ``RK4_STABILITY``), and for
        the end stop at its limit (``dynamics.stop_dynamics``)."""
        n = self.n_coordinates
        xi = np.zeros(n)
        B = self.mass_matrix(xi)
        eps = 1e-6
        stiffness = np.array(
            [(self.gravity_vector(xi + eps * e) - self.gravity_vector(xi - eps * e)) / (2 * eps) for e in np.eye(n)]
        ).T
        damping = np.diag(np.concatenate([np.zeros(6), self.constants[MK.MODAL_DAMPING]]))
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(B, stiffness), -np.linalg.solve(B, damping)]])
        stop_rate = stop_dynamics(self.params.arm, *_stop_inertia(self.constants))[1]
        fastest = max(float(np.abs(np.linalg.eigvals(A)).max()), stop_rate)
        return RK4_STABILITY / fastest

    # --- geometry -------------------------------------------------------------------
    def bending_angle(self, xi) -> float:
        """Angle between the arm's base and tip tangents (rad): theta of the CC model."""
        return float(MK.modal_bending_angle(self._vec(xi)[6:], self.constants[MK.MODAL_COEF]))

    def arm_points(self, xi, s) -> np.ndarray:
        """World positions of the backbone at arc lengths s (m), shape (len(s), 3)."""
        xi = self._vec(xi)
        return xi[0:3] + self.arm.frames(xi[6:], s)[0] @ rotation_matrix(*xi[3:6]).T

    def tip_frame(self, xi) -> np.ndarray:
        """World orientation of the tip section (columns n, b, t)."""
        xi = self._vec(xi)
        return rotation_matrix(*xi[3:6]) @ self.arm.frames(xi[6:], [self.arm.length])[1][0]


class ModalActuation(Actuation):
    """:class:`~acms_fmu.model.actuation.Actuation` for the modal model: the held inputs in the ``MODAL_INPUT_*`` layout,
    with the tendon tensions themselves held (through the disks their generalized force
    depends on the shape)."""

    def __init__(self, model: ModalACMSModel):
        super().__init__(model.params)
        self.n_coordinates = model.n_coordinates
        self._model = model.constants

    def input_vector(
        self, u=None, *, thrusts=None, tensions=None, force=None, torque=None, tip_force=None, wind=None
    ) -> np.ndarray:
        """Held inputs in the layout of ``kernels.modal.modal_input_forces``: as
        ``Actuation.input_vector`` with u of n = 6 + 2 modes generalized forces. The modal arm
        has no drag: a wind other than still air is refused (None or zeros: still air)."""
        if wind is not None and np.any(_finite("wind", wind, 3)):
            raise ValueError(
                f"wind {list(wind)!r}: the modal arm (arm.modes > 1 or disk routing) has no drag "
                "model; wind acts on the one-section plant only"
            )
        n = self.n_coordinates
        inp = np.zeros(MK.modal_input_size(n))
        if u is not None:
            inp[MK.MODAL_INPUT_U : MK.MODAL_INPUT_U + n] = _finite("u", u, n)
        if thrusts is not None:  # the body force, then the body torque
            inp[MK.MODAL_INPUT_BODY_FORCE : MK.MODAL_INPUT_BODY_FORCE + 6] = self.A @ _finite(
                "thrusts", thrusts, self.n_rotors
            )
        if tensions is not None:
            inp[MK.MODAL_INPUT_TENSIONS : MK.MODAL_INPUT_TENSIONS + 3] = _finite("tensions", tensions, 3)
        if force is not None:  # a world force on the UAV is its generalized force u_pos
            inp[MK.MODAL_INPUT_U : MK.MODAL_INPUT_U + 3] += _finite("force", force, 3)
        if torque is not None:
            inp[MK.MODAL_INPUT_WORLD_TORQUE : MK.MODAL_INPUT_WORLD_TORQUE + 3] = _finite("torque", torque, 3)
        if tip_force is not None:
            inp[MK.MODAL_INPUT_TIP_FORCE : MK.MODAL_INPUT_TIP_FORCE + 3] = _finite("tip_force", tip_force, 3)
        return inp

    def forces(self, xi, inp) -> np.ndarray:
        """Generalized forces (n,) of the held inputs at the state xi."""
        return MK.modal_input_forces(np.ascontiguousarray(xi, dtype=np.float64), inp, self._model)
