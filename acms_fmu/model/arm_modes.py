"""The arm's curvature as a field along the backbone: modal coordinates (issue #14).

The paper's arm is one constant-curvature (CC) section, two bending coordinates. Here the
bending vector of the CC chart becomes a field along the arc length s in [0, l], expanded in
shifted Legendre polynomials (the Geometric Variable Strain idea)::

    u(s) = sum_{k < modes} q_k P_k(2 s / l - 1),   q_k = (q[2k], q[2k + 1])   (rad)

so that the local curvature (in the base chart's axes) is u(s) / l. With one mode u is
constant and q = (ux, uy) is today's CC coordinate exactly. Generalized coordinates of the
arm are [ux_0, uy_0, ux_1, uy_1, ...] (2 modes of them); the straight arm is q = 0, an
ordinary state (every formula below is regular there).

Kinematics. The backbone is cut into ``pieces`` pieces (the disks always on piece ends);
piece j carries the constant bending vector b_j = (1 / l) int_{piece j} u ds, the exact mean
of the field over the piece (linear in q, b_j = C_j q). A piece is a CC section of length
h_j and bending b_j, whose closed-form position, rotation and Jacobians are today's
``arm_section`` / ``section_rotation`` formulas (``kinematics``; power series, no division by
the bending angle), written out in scalars in ``_piece``.
Chaining the pieces, with F_j = R_{j-1} R0^T the frame the piece's CC chart is taken in:

    R_j = F_j R_s(b_j),  p_j = p_{j-1} + F_j p_s(b_j)
    J_o,j = J_o,j-1 + F_j J_o,s C_j,   J_p,j = J_p,j-1 - skew(F_j p_s) J_o,j-1 + F_j J_p,s C_j

exact Jacobians of every backbone point with respect to q. With one mode the chain is the
CC arc itself (pieces of one curvature compose exactly); with more, the piecewise-constant
field converges to u(s) at second order in the piece length, and the total rotation of a
planar bend is exact at any piece count (the mean curvatures sum to the integral).

Energy and forces (all in the arm's base frame F_q, the base clamped):

- elastic: ``(E I / 2) int |u / l|^2 ds = sum_k k_el |q_k|^2 / (2 (2k + 1))``, k_el = E I / l
  (``ArmParams.bending_stiffness``). Legendre orthogonality makes the stiffness diagonal,
  K = k_el diag(1 / (2k + 1)); at one mode it is today's k_el theta^2 / 2.
- gravity: the backbone by Gauss-Legendre quadrature on every piece, the disks as point
  masses at s = j l / n (as ``ACMSModel``); G = dV/dq = -sum m J_p^T g.
- tendons: tendon i runs through holes at R(s_j) d_i from the backbone of every disk (and
  of the base plate, R0 d_i) and ends at the last disk; ``routing="disks"`` takes its
  length as the sum of the straight segments between successive holes (as built), with
  dL/dq exact from the hole Jacobians J_p - skew(R d) J_o. ``routing="continuous"`` is the
  idealisation L_i = l - (r / l) int (ux cos beta_i + uy sin beta_i) ds = l - r (q_0 . e_i),
  which only the first mode feels (int P_k ds = 0 for k > 0): today's D_ten.
  Tendon generalized force: Q = -(dL/dq)^T F (virtual work).
- a tip force f (F_q): Q = J_p(l)^T f.
- damping: Kelvin-Voigt, D = mu_b diag(1 / (2k + 1)) (at one mode today's mu_b).

Inertia (base fixed): Kane's sums over the bodies (backbone nodes and disks) with the
Jacobians' time derivatives carried through the same chain, B = sum m J_p^T J_p + J_o^T I J_o,
C = sum m J_p^T J_p_dot + J_o^T (I J_o_dot + skew(omega) I J_o) (B_dot - 2 C skew).

Stiffness of the modes: the basis's highest mode is fast and Kelvin-Voigt damping grows with
K (3 modes with disks: 1.9, 10.6 and 46 Hz, and a damped eigenvalue of -1180 1/s); an explicit
step of 0.01 s needs sub-steps, or an implicit treatment of the elastic and damping terms as the
coupled model's ROS2 integrator does (``kernels.modal``; ``benchmarks/bench_arm_modes.py``
prints the eigenvalues).

The compiled chain lives in ``kernels.modal`` with the coupled model that calls it (numba's
cache is invalidated per file).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.polynomial import legendre

from .kernels.modal import arm_terms, arm_chain, routed_tendons
from .params import ROUTINGS, ACMSParams

# pieces of the backbone chain: their own error (second order) in the static tip deflection
# is 0.05 % at 32, 0.17 % at 16, 0.6 % at 8 (benchmarks/bench_arm_modes.py)
DEFAULT_PIECES = 32
GAUSS_PER_PIECE = 2  # backbone quadrature nodes per piece (exact for cubics in s)
STATIC_TOLERANCE = 1e-11  # largest residual of dU/dq = Q accepted, scaled by 1 / k_el (rad)
_R0 = np.diag([1.0, -1.0, -1.0])  # base section frame in F_q: the straight arm hangs along -Z_q


def _legendre_means(bounds: np.ndarray, length: float, modes: int) -> np.ndarray:
    """C (pieces, modes): (1 / l) int_{piece} P_k(2 s / l - 1) ds."""
    x = 2.0 * bounds / length - 1.0
    coef = np.empty((bounds.size - 1, modes))
    for k in range(modes):
        anti = legendre.Legendre.basis(k).integ()  # d s = (l / 2) d x
        coef[:, k] = 0.5 * np.diff(anti(x))
    return coef


class ModalArm:
    """The clamped arm in modal coordinates q (2 modes,), everything in its base frame F_q.

    >>> arm = ModalArm(ACMSParams(), modes=3)
    >>> q = arm.static_equilibrium(tip_force=(5e-3, 0.0, 0.0))
    >>> tip = arm.tip_position(q)
    """

    def __init__(self, params: ACMSParams | None = None, modes: int = 1, pieces: int = DEFAULT_PIECES):
        if not isinstance(modes, int) or isinstance(modes, bool) or modes < 1:
            raise ValueError(f"modes must be an integer >= 1, got {modes!r}")
        if not isinstance(pieces, int) or isinstance(pieces, bool) or pieces < 1:
            raise ValueError(f"pieces must be an integer >= 1, got {pieces!r}")
        self.params = params if params is not None else ACMSParams()
        arm, ten = self.params.arm, self.params.tendons
        self.modes = modes
        self.length = arm.length
        self.offset = arm.base_offset
        self.k_el = arm.bending_stiffness  # N m/rad
        self.line_density = arm.density * arm.area  # kg/m
        self.section_inertia = arm.density * arm.second_moment  # kg m per length, transverse
        nd = arm.disk_count
        self.disk_positions = np.arange(1, nd + 1) * arm.length / nd if nd else np.zeros(0)
        self.disk_mass = arm.disk_mass if nd else 0.0
        self.disk_inertia = 0.25 * arm.disk_mass * arm.disk_radius**2 if nd else 0.0  # thin disk, transverse
        b = np.radians(np.asarray(ten.angles_deg, dtype=float))
        # hole of tendon i from the backbone in the section frame: d_i = R0^T r (cos b, sin b, 0)
        self.hole_offsets = (ten.offset * np.column_stack([np.cos(b), np.sin(b), np.zeros_like(b)])) @ _R0
        self.tendon_offset = ten.offset
        self.tendon_angles = b
        # pieces: equal ones, refined so that every disk sits on a piece end
        bounds = (
            np.unique(
                np.round(
                    np.concatenate([np.linspace(0.0, arm.length, pieces + 1), self.disk_positions]) / arm.length, 12
                )
            )
            * arm.length
        )
        self.bounds = bounds
        self.piece_lengths = np.diff(bounds)
        self.coef = _legendre_means(bounds, arm.length, modes)
        x, w = legendre.leggauss(GAUSS_PER_PIECE)
        self._quad_seg = np.repeat(np.arange(self.piece_lengths.size), GAUSS_PER_PIECE)
        self._quad_sigma = np.tile(0.5 * (x + 1.0), self.piece_lengths.size)
        self.quadrature_weights = np.repeat(0.5 * self.piece_lengths, GAUSS_PER_PIECE) * np.tile(
            w, self.piece_lengths.size
        )
        # disks: at the end of their piece
        d_seg = np.searchsorted(bounds, self.disk_positions - 1e-12 * arm.length) - 1
        self._disk_seg, self._disk_sigma = d_seg.astype(np.int64), np.ones(nd)
        # gravity bodies: quadrature nodes then disks, sorted once by piece
        seg = np.concatenate([self._quad_seg, self._disk_seg])
        sig = np.concatenate([self._quad_sigma, self._disk_sigma])
        order = np.lexsort((sig, seg))
        self._body_seg, self._body_sigma = seg[order].astype(np.int64), sig[order]
        mass = np.concatenate([self.line_density * self.quadrature_weights, np.full(nd, self.disk_mass)])
        self.body_mass = mass[order]
        inertia = np.concatenate([self.section_inertia * self.quadrature_weights, np.full(nd, self.disk_inertia)])
        self.body_inertia = inertia[order]  # transverse, kg m^2 (axial twice that)
        weights = np.repeat(1.0 / (2.0 * np.arange(modes) + 1.0), 2)  # (1 / l) int P_k^2 ds
        self.stiffness_matrix = np.diag(self.k_el * weights)  # N m/rad
        # Kelvin-Voigt bending damping (c / 2) int |u_dot / l|^2 ds with c = mu_b l, as the CC
        # model's mu_b |u_dot|^2 / 2 at one mode: proportional to K (N m s/rad)
        self.damping_matrix = np.diag(arm.bending_damping * weights)

    @property
    def base_holes(self) -> np.ndarray:
        """The tendons' holes in the base plate (tendons, 3), F_q (m)."""
        return np.ascontiguousarray((_R0 @ self.hole_offsets.T).T + np.array([0.0, 0.0, -self.offset]))

    @property
    def n_coordinates(self) -> int:
        return 2 * self.modes

    def _q(self, q) -> np.ndarray:
        a = np.ascontiguousarray(q, dtype=np.float64)
        if a.shape != (self.n_coordinates,):
            raise ValueError(f"q must hold {self.n_coordinates} modal coordinates (2 per mode), got shape {a.shape}")
        return a

    # --- kinematics ------------------------------------------------------------------
    def curvature(self, q, s) -> np.ndarray:
        """The bending field u(s) (len(s), 2), rad; the curvature is u / l (1/m)."""
        q = self._q(q).reshape(self.modes, 2)
        x = 2.0 * np.atleast_1d(np.asarray(s, dtype=float)) / self.length - 1.0
        return legendre.legvander(x, self.modes - 1) @ q

    def _locate(self, s):
        s = np.atleast_1d(np.asarray(s, dtype=float))
        if s.ndim != 1 or np.any(s < 0.0) or np.any(s > self.length * (1 + 1e-12)) or not np.isfinite(s).all():
            raise ValueError(f"s must be arc lengths in [0, {self.length}] m, got {s!r}")
        seg = np.clip(np.searchsorted(self.bounds, s, side="right") - 1, 0, self.piece_lengths.size - 1)
        sigma = (s - self.bounds[seg]) / self.piece_lengths[seg]
        return seg.astype(np.int64), sigma

    def frames(self, q, s):
        """(positions (P, 3) m, rotations (P, 3, 3) columns (n, b, t), J_p (P, 3, 2 modes) m/rad,
        J_o (P, 3, 2 modes) 1) of the backbone at arc lengths s (m), in F_q."""
        return self._frames(q, np.zeros(self.n_coordinates), s)[0:4]

    def jacobian_rates(self, q, q_dot, s):
        """(J_p_dot, J_o_dot) (P, 3, 2 modes) at arc lengths s for the rates q_dot (rad/s)."""
        return self._frames(q, q_dot, s)[4:6]

    def _frames(self, q, q_dot, s):
        seg, sigma = self._locate(s)
        order = np.lexsort((sigma, seg))
        out = arm_chain(
            self._q(q), self._q(q_dot), self.coef, self.piece_lengths, seg[order], sigma[order], self.offset
        )
        back = np.empty_like(order)
        back[order] = np.arange(order.size)
        return tuple(a[back] for a in out)

    def tip_position(self, q) -> np.ndarray:
        """p(l) in F_q (m)."""
        return self.frames(q, [self.length])[0][0]

    def tip_jacobian(self, q) -> np.ndarray:
        """d p(l) / dq (3, 2 modes), m/rad."""
        return self.frames(q, [self.length])[2][0]

    def bending_angle(self, q) -> float:
        """Angle between the base and tip tangents (rad): theta of the CC model."""
        t = self.frames(q, [self.length])[1][0][:, 2]
        return math.atan2(float(np.linalg.norm(np.cross(_R0[:, 2], t))), float(t @ _R0[:, 2]))

    # --- energy and generalized forces ---------------------------------------------------
    def elastic_energy(self, q) -> float:
        """``(E I / 2) int |u / l|^2 ds = q^T K q / 2`` (J)."""
        q = self._q(q)
        return 0.5 * float(q @ self.stiffness_matrix @ q)

    def bodies(self, q, q_dot=None):
        """(positions, rotations, J_p, J_o, J_p_dot, J_o_dot) as ``frames`` and
        ``jacobian_rates`` of the gravity and inertia bodies: two Gauss nodes per piece (masses
        rho A w, transverse inertias rho I_s w) and the disks (``body_mass`` kg, ``body_inertia``
        kg m^2 transverse; axial twice that). The rates are zero without q_dot."""
        q_dot = np.zeros(self.n_coordinates) if q_dot is None else q_dot
        return arm_chain(
            self._q(q), self._q(q_dot), self.coef, self.piece_lengths, self._body_seg, self._body_sigma, self.offset
        )

    def _terms(self, q, q_dot, gravity):
        q_dot = np.zeros(self.n_coordinates) if q_dot is None else q_dot
        g = np.zeros(3) if gravity is None else np.ascontiguousarray(gravity, dtype=np.float64)
        return arm_terms(
            self._q(q),
            self._q(q_dot),
            self.coef,
            self.piece_lengths,
            self._body_seg,
            self._body_sigma,
            self.offset,
            self.body_mass,
            self.body_inertia,
            g,
        )

    def potential_energy(self, q, gravity) -> float:
        """Elastic plus gravitational energy (J) for the gravity vector in F_q (m/s^2)."""
        return self.elastic_energy(q) + float(self._terms(q, None, gravity)[3])

    def gravity_vector(self, q, gravity) -> np.ndarray:
        """dU/dq (2 modes,) of elasticity and weight, for the gravity vector in F_q (m/s^2)."""
        return self.stiffness_matrix @ self._q(q) + self._terms(q, None, gravity)[2]

    def tip_force(self, q, force) -> np.ndarray:
        """Generalized force (2 modes,) of a force (N, F_q) at the tip: J_p(l)^T f."""
        return self.tip_jacobian(q).T @ np.asarray(force, dtype=float)

    def tendon_lengths(self, q, routing: str = "disks"):
        """(L (3,) m, dL/dq (3, 2 modes) m/rad) of the tendons, routed as ``routing`` says."""
        q = self._q(q)
        if routing == "continuous":
            end = self.disk_positions[-1] if self.disk_positions.size else self.length
            e = np.column_stack([np.cos(self.tendon_angles), np.sin(self.tendon_angles)])
            # (1 / l) int_0^end u ds: the piece means up to the termination
            mean = self.coef[self.bounds[1:] <= end * (1 + 1e-12)].sum(axis=0)  # (modes,)
            dl = -self.tendon_offset * np.einsum("ti,m->tmi", e, mean).reshape(e.shape[0], -1)
            return end + dl @ q, dl
        if routing != "disks":
            raise ValueError(f"routing must be one of {ROUTINGS}, got {routing!r}")
        if not self.disk_positions.size:
            raise ValueError("routing='disks' needs disks to route the tendons through")
        pos, rot, jp, jo = self.frames(q, self.disk_positions)
        return routed_tendons(pos, rot, jp, jo, self.hole_offsets, self.base_holes)

    def tendon_forces(self, q, tensions, routing: str = "disks") -> np.ndarray:
        """Generalized force (2 modes,) of tendon tensions (N): -(dL/dq)^T F."""
        t = np.asarray(tensions, dtype=float)
        if t.shape != (self.hole_offsets.shape[0],) or not np.isfinite(t).all():
            raise ValueError(f"tensions must be {self.hole_offsets.shape[0]} finite numbers, got {tensions!r}")
        return -self.tendon_lengths(q, routing)[1].T @ t

    # --- statics ---------------------------------------------------------------------
    def static_equilibrium(
        self, gravity=None, tip_force=(0.0, 0.0, 0.0), tensions=None, routing: str = "disks", guess=None
    ) -> np.ndarray:
        """q of the clamped arm at rest: dU/dq = Q_tip + Q_tendons. gravity in F_q (m/s^2;
        default (0, 0, -g), a level base), tip_force (N, F_q), tensions (N)."""
        from scipy.optimize import root

        g = np.array([0.0, 0.0, -self.params.environment.gravity]) if gravity is None else np.asarray(gravity, float)
        f = np.asarray(tip_force, dtype=float)
        pulled = tensions is not None and np.any(np.asarray(tensions, dtype=float) != 0.0)

        def residual(q):
            r = self.gravity_vector(q, g) - self.tip_force(q, f)
            if pulled:
                r -= self.tendon_forces(q, tensions, routing)
            return r / self.k_el

        x0 = np.zeros(self.n_coordinates) if guess is None else self._q(guess)
        sol = root(residual, x0, tol=1e-13)
        # judged by the residual (rad of bending-moment equivalent): hybr reports "no further
        # improvement" once at round-off, which is success here
        if np.abs(residual(sol.x)).max() > STATIC_TOLERANCE:
            raise RuntimeError(f"static equilibrium not found: {sol.message}")
        return sol.x

    # --- inertia ---------------------------------------------------------------------
    def mass_matrix(self, q) -> np.ndarray:
        """The arm's mass matrix (2 modes)^2 with the base fixed (kg m^2): Kane's sum over the
        bodies, sum m J_p^T J_p + J_o^T I J_o, I = I_t (1 + t t^T) in F_q (axial 2 I_t)."""
        return self._terms(q, None, None)[0]

    def coriolis_matrix(self, q, q_dot) -> np.ndarray:
        """C (2 modes)^2 with the base fixed: Kane's sum m J_p^T J_p_dot + J_o^T (I J_o_dot +
        skew(omega) I J_o), so that C q_dot is the Christoffel form and B_dot - 2 C is skew."""
        return self._terms(q, q_dot, None)[1]

    def acceleration(self, q, q_dot, gravity, force=None) -> np.ndarray:
        """q_ddot of the arm on a fixed base: B q_ddot + C q_dot + dU/dq + D q_dot = force
        (generalized, 2 modes; gravity in F_q, m/s^2)."""
        q, q_dot = self._q(q), self._q(q_dot)
        B, C, weight, _ = self._terms(q, q_dot, gravity)
        rhs = -(C + self.damping_matrix) @ q_dot - self.stiffness_matrix @ q - weight
        if force is not None:
            rhs = rhs + force
        return np.linalg.solve(B, rhs)
