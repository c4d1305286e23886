"""A static Kirchhoff rod model of the arm: the independent reference for arm fidelity.

Nothing here calls the package's kinematics or dynamics; only the parameter dataclasses
are read (``RodArm.from_params``). The arm is an inextensible, unshearable elastic rod
(Kirchhoff), clamped at the base, under its distributed weight, the disks' weights,
a tip force and moment, and tendon tensions.

Frames and conventions (as in the model): everything is written in the base frame F_q
(the arm's base at its origin, the straight arm hanging along -Z_q). The section frame
R(s) has columns (n, b, t), t the unit tangent; at the base R(0) = R0 = diag(1, -1, -1).
Tendon i passes through the disks at radius r and angle beta_i from X_q, so its hole
lies at ``R(s) d_i`` from the backbone, d_i = R0^T r (cos beta_i, sin beta_i, 0).

Equations (arc length s in [0, l]; ' = d/ds; n, m the internal force and moment that
the distal part s+ exerts on the proximal part s-, in F_q)::

    p' = R e3                      (inextensible, unshearable)
    R' = R skew(u),  u = K^-1 R^T m,  K = diag(E I, E I, G J)   (linear elastic, body frame)
    n' = -rho A g                  (backbone weight per length; g the gravity vector in F_q)
    m' = -p' x n

    at a disk s_j:   n(s_j-) = n(s_j+) + F_j,   m(s_j-) = m(s_j+) + M_j   (point loads)
    base:            p(0) = 0,  R(0) = R0
    tip:             n(l+) = 0,  m(l+) = 0   (the tip force and moment are point loads at l)

Point loads: a disk's weight m_d g (at the backbone, no moment); a tip force and moment
(F_q); and the tendons, either

- ``routing="disks"`` (as the disks feel them): tendon i runs in straight segments between
  its holes h_j = p(s_j) + R(s_j) d_i (h_0 = R0 d_i in the base plate) and ends at the
  last disk. With e_j the unit vector from h_{j-1} to h_j, a tension F pulls disk j
  with F (e_{j+1} - e_j) at h_j (the last disk with -F e_n), so each disk feels a force
  and a moment (h_j - p_j) x F_j. The hole positions follow the deformed disk frames, so
  these loads depend on the shape and are solved with it.
- ``routing="continuous"``: the idealisation of a tendon at constant offset, whose pull on
  the backbone is, all along, a compression along the tangent (which does no work in an
  inextensible rod and leaves m' unchanged) plus a moment. That is exactly a follower
  moment at the termination, M = (R d_i) x (-F t), of magnitude F r: without gravity the
  rod bends into a circular arc of curvature F r / (E I).

Solution: multiple shooting. The rod is cut at the disks, and between them into
intervals of at most l / 16; the unknowns are the 18 states (p, R, n, m) at the start of
every interval. Each interval is integrated with the classical Runge-Kutta method in
``steps`` equal steps (error of order steps^-4), all intervals at once. Newton's method
(Jacobian by finite differences, interval by interval, with backtracking) solves the
clamp, the continuity of p and R and the jumps of n and m at the nodes, and the free tip;
the shape-dependent tendon loads are part of that same solve. The rotation is carried as
9 components; its departure from orthogonality measures the integration error
(``RodShape.orthogonality_error``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.optimize import root
from scipy.sparse import csc_matrix
from scipy.sparse.linalg import spsolve
from scipy.spatial.transform import Rotation

from acms_fmu.model.params import ACMSParams, EnvironmentParams

R0 = np.diag([1.0, -1.0, -1.0])  # base section frame in F_q: the straight arm hangs along -Z_q
STANDARD_GRAVITY = EnvironmentParams().gravity  # m/s^2
E3 = np.array([0.0, 0.0, 1.0])
STATE = 18  # p (3), R (9, row major), n (3), m (3)
BASE_STATE = np.concatenate([np.zeros(3), R0.ravel()])  # clamped: p(0) = 0, R(0) = R0
MAX_INTERVAL = 1.0 / 16  # longest shooting interval, in arm lengths (Newton's reach)
DEFAULT_STEPS = 16  # RK4 steps per interval, h = l / 256: relative error 1e-10 on the elastica at P l^2 / E I = 5
FINITE_DIFFERENCE = 1e-7  # Jacobian columns: relative perturbation of each state
NEWTON_ITERATIONS = 40
NEWTON_TOLERANCE = 1e-11  # max scaled residual (positions / l, forces / (E I / l^2), ...)
ROUTINGS = ("disks", "continuous")
# spring steel: G J = E (2 I) / (2 (1 + nu)); only matters when the arm twists
STEEL_POISSON_RATIO = 0.3


@dataclass(frozen=True)
class RodArm:
    """The arm as an elastic rod (SI units)."""

    length: float  # m
    bending_stiffness: float  # E I, N m^2
    torsional_stiffness: float  # G J, N m^2
    line_density: float  # backbone mass per length rho A, kg/m
    disk_positions: tuple[float, ...]  # arc lengths of the disks, m, increasing, in (0, l]
    disk_mass: float  # kg per disk (point masses on the backbone)
    tendon_offset: float  # r, m
    tendon_angles: tuple[float, ...]  # beta_i from X_q, rad

    @classmethod
    def from_params(cls, params: ACMSParams | None = None, *, disks: bool = True) -> "RodArm":
        """The default (or given) arm; ``disks=False`` for the bare backbone (no disk weights;
        tendons can then be routed only as ``continuous``)."""
        p = params if params is not None else ACMSParams()
        arm, ten = p.arm, p.tendons
        n = arm.disk_count if disks else 0
        second_moment = math.pi * arm.backbone_radius**4 / 4.0
        e_i = arm.youngs_modulus * second_moment
        return cls(
            length=arm.length,
            bending_stiffness=e_i,
            torsional_stiffness=e_i / (1.0 + STEEL_POISSON_RATIO),
            line_density=arm.density * math.pi * arm.backbone_radius**2,
            disk_positions=tuple(j * arm.length / n for j in range(1, n + 1)),  # s = j l / n
            disk_mass=arm.disk_mass if n else 0.0,
            tendon_offset=ten.offset,
            tendon_angles=tuple(math.radians(a) for a in ten.angles_deg),
        )

    def hole_offsets(self) -> np.ndarray:
        """d_i (n_tendons, 3): hole of tendon i from the backbone, in the section frame."""
        b = np.asarray(self.tendon_angles)
        in_base_frame = self.tendon_offset * np.column_stack([np.cos(b), np.sin(b), np.zeros_like(b)])
        return in_base_frame @ R0  # rows R0^T h


@dataclass
class RodShape:
    """A solved rod: sampled backbone and the continuous solution."""

    arm: RodArm
    s: np.ndarray  # (N,) arc lengths, m
    positions: np.ndarray  # (N, 3) p(s) in F_q, m
    rotations: np.ndarray  # (N, 3, 3) R(s), columns (n, b, t)
    forces: np.ndarray  # (N, 3) internal force n(s), N
    moments: np.ndarray  # (N, 3) internal moment m(s), N m
    evaluate: Callable[..., np.ndarray]  # s -> (len(s), 18) states

    @property
    def tip_position(self) -> np.ndarray:
        """p(l) in F_q, m."""
        return self.positions[-1]

    @property
    def tip_displacement(self) -> np.ndarray:
        """Tip position minus the straight arm's tip (0, 0, -l), m."""
        return self.tip_position - np.array([0.0, 0.0, -self.arm.length])

    @property
    def bending_angle(self) -> float:
        """Angle between the base and tip tangents (rad), as theta of the CC model."""
        c = float(self.rotations[0][:, 2] @ self.rotations[-1][:, 2])
        return math.acos(max(-1.0, min(1.0, c)))

    @property
    def orthogonality_error(self) -> float:
        """max |R^T R - I| over the samples."""
        return float(np.abs(np.einsum("nji,njk->nik", self.rotations, self.rotations) - np.eye(3)).max())

    def center_of_mass(self) -> np.ndarray:
        """Of the backbone and the disks, in F_q (m)."""
        arm = self.arm
        x, w = np.polynomial.legendre.leggauss(64)
        # Gauss nodes per segment, so that the quadrature never straddles a disk (a kink in p'')
        edges = _breakpoints(arm)
        moment = np.zeros(3)
        for a, b in zip(edges[:-1], edges[1:]):
            s = a + 0.5 * (b - a) * (x + 1.0)
            moment += arm.line_density * 0.5 * (b - a) * (w @ self.evaluate(s)[:, 0:3])
        disks = np.asarray(arm.disk_positions)
        if disks.size:
            moment += arm.disk_mass * self.evaluate(disks)[:, 0:3].sum(axis=0)
        return moment / (arm.line_density * arm.length + arm.disk_mass * disks.size)


def _breakpoints(arm: RodArm) -> np.ndarray:
    """0, the disks and l: the segment ends."""
    return np.unique(np.concatenate([[0.0], arm.disk_positions, [arm.length]]))


def _check_inputs(arm: RodArm, tensions, routing: str, steps, samples) -> np.ndarray:
    for name, value, minimum in (("steps", steps, 1), ("samples", samples, 2)):
        if not isinstance(value, int) or value < minimum:
            raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if routing not in ROUTINGS:
        raise ValueError(f"routing must be one of {ROUTINGS}, got {routing!r}")
    d = np.asarray(arm.disk_positions, dtype=float)
    if d.size and (np.any(np.diff(d) <= 0) or d[0] <= 0 or d[-1] > arm.length):
        raise ValueError(f"disk_positions must increase within (0, l], got {arm.disk_positions}")
    tensions = np.zeros(len(arm.tendon_angles)) if tensions is None else np.asarray(tensions, dtype=float)
    if tensions.shape != (len(arm.tendon_angles),) or not np.isfinite(tensions).all() or (tensions < 0).any():
        raise ValueError(f"tensions must be {len(arm.tendon_angles)} finite numbers >= 0, got {tensions!r}")
    if routing == "disks" and tensions.any() and not d.size:
        raise ValueError("routing='disks' needs disks to route the tendons through")
    return tensions


def solve_rod(
    arm: RodArm,
    *,
    gravity=(0.0, 0.0, -STANDARD_GRAVITY),
    tip_force=(0.0, 0.0, 0.0),
    tip_moment=(0.0, 0.0, 0.0),
    tensions=None,
    routing: str = "disks",
    samples: int = 101,
    steps: int = DEFAULT_STEPS,
    initial: RodShape | None = None,
) -> RodShape:
    """Static equilibrium of the clamped rod.

    gravity: the gravity vector in F_q (m/s^2; (0, 0, -g) for a level base);
    tip_force (N) and tip_moment (N m) in F_q at s = l; tensions (N, one per tendon) routed
    as ``routing`` says (module docstring); samples: number of equally spaced output points;
    steps: RK4 steps per shooting interval (the discretisation; error of order steps^-4);
    initial: a solved shape to start Newton from (continuation).
    """
    tensions = _check_inputs(arm, tensions, routing, steps, samples)
    g = np.asarray(gravity, dtype=float)
    f_tip, m_tip = np.asarray(tip_force, dtype=float), np.asarray(tip_moment, dtype=float)
    nodes = _shooting_nodes(arm)
    spans = np.diff(nodes)
    count = spans.size  # shooting intervals; node i (0..count) sits at nodes[i]
    disk_at = np.searchsorted(nodes, arm.disk_positions)  # node index of each disk
    last_disk = int(disk_at[-1]) if disk_at.size else count
    holes = arm.hole_offsets()
    stiff = np.array([arm.bending_stiffness, arm.bending_stiffness, arm.torsional_stiffness])
    rhs = _rod_equations(stiff, arm.line_density * g)
    # residual scales: position l, rotation 1, force E I / l^2, moment E I / l
    force_scale, moment_scale = arm.bending_stiffness / arm.length**2, arm.bending_stiffness / arm.length
    scale = np.concatenate([np.full(3, arm.length), np.ones(9), np.full(3, force_scale), np.full(3, moment_scale)])

    def point_loads(ends):
        """Force and moment (about the backbone) at every node 0..count, F_q; node i > 0
        takes its frame from the end of interval i - 1."""
        frame_p, frame_R = ends[:, 0:3], ends[:, 3:12].reshape(-1, 3, 3)
        at = disk_at - 1  # interval ending at each disk
        F = np.zeros((count + 1, 3))
        M = np.zeros((count + 1, 3))
        F[disk_at] += arm.disk_mass * g
        F[count] += f_tip
        M[count] += m_tip
        for d, tension in zip(holes, tensions):
            if tension == 0.0:
                continue
            if routing == "continuous":
                R = frame_R[last_disk - 1]
                M[last_disk] += _cross(R @ d, -tension * R[:, 2])
                continue
            arm_d = frame_R[at] @ d  # (n_disks, 3): hole minus backbone
            h = np.vstack([R0 @ d, frame_p[at] + arm_d])
            e = np.diff(h, axis=0)
            e /= np.sqrt((e * e).sum(axis=1))[:, None]
            fj = tension * (np.vstack([e[1:], np.zeros(3)]) - e)
            F[disk_at] += fj
            M[disk_at] += _cross(arm_d, fj)
        return F, M

    def residual(z, ends):
        """Base clamp, continuity of p and R, jumps of n and m, free tip; scaled, (count * 18,)."""
        F, M = point_loads(ends)
        jump = np.hstack([F[1:], M[1:]])
        r = np.empty((count, STATE))
        r[0, 0:12] = z[0, 0:12] - BASE_STATE
        r[1:, 0:12] = z[1:, 0:12] - ends[:-1, 0:12]
        r[:-1, 12:18] = ends[:-1, 12:18] - z[1:, 12:18] - jump[:-1]
        r[-1, 12:18] = ends[-1, 12:18] - jump[-1]
        return (r / scale).ravel()

    if initial is not None:
        z = initial.evaluate(nodes[:-1])
    else:
        z = _initial_guess(arm, nodes[:-1], g, f_tip, m_tip, tensions, holes, stiff)
    delta = FINITE_DIFFERENCE * scale
    # intervals whose end frame the loads depend on: when a tendon pulls, those ending at the
    # disks it runs through, or at its termination
    routed = disk_at if routing == "disks" else np.array([last_disk])
    loaded = routed - 1 if tensions.any() else np.zeros(0, dtype=int)

    def sweep(z):
        """Every interval from its start and from its start perturbed in each state, at once."""
        starts = np.concatenate([z[:, None, :], z[:, None, :] + np.diag(delta)[None]], axis=1)
        swept = _integrate(rhs, starts, spans[:, None, None], steps)
        return swept, residual(z, swept[:, 0])

    swept, r = sweep(z)
    for _ in range(NEWTON_ITERATIONS):
        if np.abs(r).max() < NEWTON_TOLERANCE:
            break
        jac = _newton_jacobian(lambda e: residual(z, e), r, swept[:, 0], swept, delta, scale, loaded)
        # sparse (each interval touches its own and its neighbours' conditions): SuperLU is
        # quicker than dense LAPACK here and spawns no threads
        step = spsolve(csc_matrix(jac), -r).reshape(count, STATE)
        damping = 1.0
        while True:  # backtracking: the first step that lowers |r|
            trial = z + damping * step
            swept_trial, r_trial = sweep(trial)
            if np.linalg.norm(r_trial) < np.linalg.norm(r) or damping < 1e-6:
                break
            damping *= 0.5
        z, swept, r = trial, swept_trial, r_trial
    else:
        raise RuntimeError(
            f"rod solve did not converge in {NEWTON_ITERATIONS} Newton steps (scaled residual {np.abs(r).max():.2e})"
        )

    def evaluate(s, side="right"):
        """States (len(s), 18) at arc lengths s; at a disk, just beyond it (side="right") or
        just before it ("left")."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        k = np.clip(np.searchsorted(nodes, s, side=side) - 1, 0, count - 1)
        return _integrate(rhs, z[k], (s - nodes[k])[:, None], steps)

    s = np.linspace(0.0, arm.length, samples)
    Y = evaluate(s)
    return RodShape(
        arm=arm,
        s=s,
        positions=Y[:, 0:3],
        rotations=Y[:, 3:12].reshape(-1, 3, 3),
        forces=Y[:, 12:15],
        moments=Y[:, 15:18],
        evaluate=evaluate,
    )


def _newton_jacobian(residual_of_ends, r, ends, swept, delta, scale, loaded):
    """d residual / d z (dense, (count 18)^2) for r = residual(z, ends(z)).

    The residual is linear in z and in the ends' continuity and jump terms (coefficients
    +-1 / scale); only the point loads depend nonlinearly on the frames (p, R) at the end of
    the ``loaded`` intervals, whose columns are taken by finite differences. Chained with
    each interval's d ends / d start from the perturbed sweep.
    """
    count = ends.shape[0]
    size = count * STATE
    idx = np.arange(size).reshape(count, STATE)
    d_start = np.zeros((size, size))  # d r / d z at fixed ends
    d_end = np.zeros((size, size))  # d r / d ends at fixed z
    pose, wrench = slice(0, 12), slice(12, 18)
    d_start[idx[:, pose], idx[:, pose]] = 1.0 / scale[pose]  # clamp and continuity
    d_end[idx[1:, pose], idx[:-1, pose]] = -1.0 / scale[pose]
    d_start[idx[:-1, wrench], idx[1:, wrench]] = -1.0 / scale[wrench]  # jumps and free tip
    d_end[idx[:, wrench], idx[:, wrench]] = 1.0 / scale[wrench]
    for i in loaded:
        for c in range(12):
            shifted = ends.copy()
            shifted[i, c] += delta[c]
            d_end[:, idx[i, c]] = (residual_of_ends(shifted) - r) / delta[c]
    flow = (swept[:, 1:] - swept[:, :1]) / delta[None, :, None]  # (count, c, 18): d end / d start_c
    jac = d_start
    for i in range(count):
        jac[:, idx[i]] += d_end[:, idx[i]] @ flow[i].T
    return jac


def _shooting_nodes(arm: RodArm) -> np.ndarray:
    """0, the disks, l, and enough nodes between them that no interval exceeds l / 16."""
    edges = _breakpoints(arm)
    parts = [
        np.linspace(a, b, max(1, math.ceil((b - a) / (arm.length * MAX_INTERVAL) - 1e-9)) + 1)[:-1]
        for a, b in zip(edges[:-1], edges[1:])
    ]
    return np.concatenate(parts + [[arm.length]])


def _rod_equations(stiff, weight):
    """d/ds of the states (..., 18): the Kirchhoff rod of the module docstring."""

    def rhs(y):
        R = y[..., 3:12].reshape(y.shape[:-1] + (3, 3))
        n, m = y[..., 12:15], y[..., 15:18]
        u = np.einsum("...ji,...j->...i", R, m) / stiff  # K^-1 R^T m
        c0, c1, c2 = R[..., 0], R[..., 1], R[..., 2]
        u1, u2, u3 = u[..., 0:1], u[..., 1:2], u[..., 2:3]
        dR = np.stack([u3 * c1 - u2 * c2, u1 * c2 - u3 * c0, u2 * c0 - u1 * c1], axis=-1)  # R skew(u)
        return np.concatenate(
            [c2, dR.reshape(y.shape[:-1] + (9,)), np.broadcast_to(-weight, n.shape), -_cross(c2, n)], axis=-1
        )

    return rhs


def _integrate(rhs, y, span, steps):
    """Classical Runge-Kutta, ``steps`` equal steps over ``span`` (broadcast against y[..., :1])."""
    h = np.asarray(span, dtype=float) / steps
    for _ in range(steps):
        k1 = rhs(y)
        k2 = rhs(y + 0.5 * h * k1)
        k3 = rhs(y + 0.5 * h * k2)
        k4 = rhs(y + h * k3)
        y = y + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return y


def _cross(a, b):
    """a x b along the last axis (numpy's cross is slow for the small arrays of the boundary conditions)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _initial_guess(arm, s, g, f_tip, m_tip, tensions, holes, stiff):
    """States (len(s), 18): a circular arc bent by the tip moment and the continuous-tendon
    moments (gravity and the tip force ignored), with the straight arm's internal force."""
    moment_body = R0.T @ m_tip - sum(t * _cross(d, E3) for d, t in zip(holes, tensions))
    u0 = moment_body / stiff
    fine = np.linspace(0.0, arm.length, 2001)
    t_fine = (R0 @ Rotation.from_rotvec(np.outer(fine, u0)).as_matrix())[:, :, 2]
    p_fine = np.concatenate(
        [np.zeros((1, 3)), np.cumsum(0.5 * (t_fine[1:] + t_fine[:-1]) * np.diff(fine)[:, None], axis=0)]
    )
    p = np.column_stack([np.interp(s, fine, p_fine[:, i]) for i in range(3)])
    R = R0 @ Rotation.from_rotvec(np.outer(s, u0)).as_matrix()
    disks = np.asarray(arm.disk_positions)
    distal_disks = (disks[None, :] > s[:, None] + 1e-12).sum(axis=1)
    n = f_tip + arm.line_density * np.outer(arm.length - s, g) + np.outer(distal_disks * arm.disk_mass, g)
    m = np.einsum("nij,j->ni", R, stiff * u0)
    return np.concatenate([p, R.reshape(-1, 9), n, m], axis=1)


def hover_equilibrium(
    arm: RodArm, *, tensions, routing: str = "disks", gravity: float = STANDARD_GRAVITY, steps: int = DEFAULT_STEPS
):
    """Attitude of a hovering vehicle that exerts no torque: returns (roll, pitch, shape),
    the shape in F_q.

    The thrust balances the total weight and passes through the vehicle's centre of mass,
    where the arm's base is (the model's default base_offset = 0); the tendons pull between
    the vehicle and the arm. So the arm's weight must have no moment about the base: its
    centre of mass hangs straight below. R_q = Ry(pitch) Rx(roll) (yaw is free).
    """
    state = {"shape": solve_rod(arm, tensions=tensions, routing=routing, steps=steps)}

    def residual(angles):
        Rq = Rotation.from_euler("ZYX", [0.0, angles[1], angles[0]]).as_matrix()
        shape = solve_rod(
            arm,
            gravity=Rq.T @ np.array([0.0, 0.0, -gravity]),
            tensions=tensions,
            routing=routing,
            steps=steps,
            initial=state["shape"],
        )
        state["shape"] = shape
        return (Rq @ shape.center_of_mass())[0:2]

    sol = root(residual, [0.0, 0.0], tol=1e-12)
    if not sol.success:
        raise RuntimeError(f"hover equilibrium not found: {sol.message}")
    residual(sol.x)
    return float(sol.x[0]), float(sol.x[1]), state["shape"]
