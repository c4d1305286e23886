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

Solution: the rod is cut at the disks into segments, each mapped onto [0, 1] and all
stacked into one boundary value problem for ``scipy.integrate.solve_bvp`` (4th-order
collocation with mesh refinement). Continuity of p and R and the jumps of n and m at the
disks are its boundary conditions, so the shape-dependent tendon loads are part of the
same Newton solve. The rotation is carried as 9 components; its departure from
orthogonality is a measure of the solution's error (``RodShape.orthogonality_error``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.integrate import solve_bvp
from scipy.optimize import root
from scipy.spatial.transform import Rotation

from acms_fmu.model.params import ACMSParams

R0 = np.diag([1.0, -1.0, -1.0])  # base section frame in F_q: the straight arm hangs along -Z_q
E3 = np.array([0.0, 0.0, 1.0])
STATE = 18  # per segment: p (3), R (9, row major), n (3), m (3)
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
        return (R0.T @ np.column_stack([np.cos(b), np.sin(b), np.zeros_like(b)]).T).T * self.tendon_offset


@dataclass
class RodShape:
    """A solved rod: sampled backbone and the continuous solution."""

    arm: RodArm
    s: np.ndarray  # (N,) arc lengths, m
    positions: np.ndarray  # (N, 3) p(s) in F_q, m
    rotations: np.ndarray  # (N, 3, 3) R(s), columns (n, b, t)
    forces: np.ndarray  # (N, 3) internal force n(s), N
    moments: np.ndarray  # (N, 3) internal moment m(s), N m
    evaluate: Callable[[np.ndarray], np.ndarray]  # s -> (len(s), 18) states
    mesh_nodes: int

    @property
    def tip_position(self) -> np.ndarray:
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


def _check_inputs(arm: RodArm, tensions, routing: str) -> np.ndarray:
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


def solve_rod(arm: RodArm, *, gravity=(0.0, 0.0, -9.80665), tip_force=(0.0, 0.0, 0.0),
              tip_moment=(0.0, 0.0, 0.0), tensions=None, routing: str = "disks",
              samples: int = 101, tol: float = 1e-6, initial: RodShape | None = None,
              mesh: int = 9) -> RodShape:
    """Static equilibrium of the clamped rod.

    gravity: the gravity vector in F_q (m/s^2; (0, 0, -g) for a level base);
    tip_force (N) and tip_moment (N m) in F_q at s = l; tensions (N, one per tendon) routed
    as ``routing`` says (module docstring); samples: number of equally spaced output points;
    tol: solve_bvp's relative collocation residual; initial: a solved shape to start from
    (continuation); mesh: initial nodes per segment.
    """
    tensions = _check_inputs(arm, tensions, routing)
    g = np.asarray(gravity, dtype=float)
    f_tip, m_tip = np.asarray(tip_force, dtype=float), np.asarray(tip_moment, dtype=float)
    edges = _breakpoints(arm)
    lengths = np.diff(edges)
    nseg = lengths.size
    disk_at = np.searchsorted(edges, arm.disk_positions)  # breakpoint index of each disk
    holes = arm.hole_offsets()
    stiff = np.array([arm.bending_stiffness, arm.bending_stiffness, arm.torsional_stiffness])
    weight = arm.line_density * g  # N/m
    last_disk = int(disk_at[-1]) if disk_at.size else nseg

    def fun(tau, y):
        Y = y.reshape(nseg, STATE, -1)
        R = Y[:, 3:12].reshape(nseg, 3, 3, -1)
        n, m = Y[:, 12:15], Y[:, 15:18]
        u = np.einsum("kjin,kjn->kin", R, m) / stiff[None, :, None]  # K^-1 R^T m
        c0, c1, c2 = R[:, :, 0], R[:, :, 1], R[:, :, 2]
        u1, u2, u3 = u[:, 0:1], u[:, 1:2], u[:, 2:3]
        dR = np.stack([u3 * c1 - u2 * c2, u1 * c2 - u3 * c0, u2 * c0 - u1 * c1], axis=2)  # R skew(u)
        dp = c2
        dn = np.broadcast_to(-weight[None, :, None], n.shape)
        dm = -np.cross(dp, n, axis=1)
        out = np.concatenate([dp, dR.reshape(nseg, 9, -1), dn, dm], axis=1)
        return (out * lengths[:, None, None]).reshape(y.shape)

    def point_loads(frames_p, frames_R):
        """Force and moment (about the backbone) at every breakpoint 0..nseg, F_q."""
        F = np.zeros((nseg + 1, 3))
        M = np.zeros((nseg + 1, 3))
        F[disk_at] += arm.disk_mass * g
        F[nseg] += f_tip
        M[nseg] += m_tip
        for d, tension in zip(holes, tensions):
            if tension == 0.0:
                continue
            if routing == "continuous":
                arm_d = frames_R[last_disk] @ d
                M[last_disk] += _cross(arm_d, -tension * frames_R[last_disk][:, 2])
                continue
            arm_d = frames_R[disk_at] @ d  # (n_disks, 3): hole minus backbone
            h = np.vstack([R0 @ d, frames_p[disk_at] + arm_d])
            e = np.diff(h, axis=0)
            e /= np.sqrt((e * e).sum(axis=1))[:, None]
            fj = tension * (np.vstack([e[1:], np.zeros(3)]) - e)
            F[disk_at] += fj
            M[disk_at] += _cross(arm_d, fj)
        return F, M

    def bc(ya, yb):
        A = ya.reshape(nseg, STATE)
        B = yb.reshape(nseg, STATE)
        # breakpoint k (1..nseg) is the end of segment k-1
        frames_p = np.vstack([np.zeros(3), B[:, 0:3]])
        frames_R = np.concatenate([R0[None], B[:, 3:12].reshape(nseg, 3, 3)])
        F, M = point_loads(frames_p, frames_R)
        res = [A[0, 0:3], A[0, 3:12] - R0.ravel()]
        for k in range(1, nseg):
            res += [A[k, 0:12] - B[k - 1, 0:12], B[k - 1, 12:15] - A[k, 12:15] - F[k],
                    B[k - 1, 15:18] - A[k, 15:18] - M[k]]
        res += [B[-1, 12:15] - F[nseg], B[-1, 15:18] - M[nseg]]
        return np.concatenate(res)

    tau = np.linspace(0.0, 1.0, mesh)
    s_grid = edges[:-1, None] + lengths[:, None] * tau[None, :]  # (nseg, mesh)
    if initial is not None:
        guess = initial.evaluate(s_grid.ravel()).reshape(nseg, mesh, STATE)
        # the value at a disk belongs to the segment it ends or starts
        guess[:, 0] = initial.evaluate(edges[:-1], side="right")
        guess[:, -1] = initial.evaluate(edges[1:], side="left")
    else:
        guess = _initial_guess(arm, s_grid, g, f_tip, m_tip, tensions, holes, stiff)
    y0 = guess.transpose(0, 2, 1).reshape(nseg * STATE, mesh)
    sol = solve_bvp(fun, bc, tau, y0, tol=tol, bc_tol=tol * 1e-2, max_nodes=100000)
    if sol.status != 0:
        raise RuntimeError(f"rod solve did not converge: {sol.message}")

    def evaluate(s, side="right"):
        s = np.atleast_1d(np.asarray(s, dtype=float))
        k = np.clip(np.searchsorted(edges, s, side=side) - 1, 0, nseg - 1)
        t = (s - edges[k]) / lengths[k]
        Y = sol.sol(t).reshape(nseg, STATE, -1)
        return Y[k, :, np.arange(s.size)]

    s = np.linspace(0.0, arm.length, samples)
    Y = evaluate(s)
    return RodShape(arm=arm, s=s, positions=Y[:, 0:3], rotations=Y[:, 3:12].reshape(-1, 3, 3),
                    forces=Y[:, 12:15], moments=Y[:, 15:18], evaluate=evaluate, mesh_nodes=sol.x.size)


def _cross(a, b):
    """a x b along the last axis (numpy's cross is slow for the small arrays of the boundary conditions)."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1], a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _initial_guess(arm, s_grid, g, f_tip, m_tip, tensions, holes, stiff):
    """A circular arc bent by the tip moment and the continuous-tendon moments (gravity
    and the tip force ignored), with the straight arm's internal force: (nseg, mesh, 18)."""
    moment_body = R0.T @ m_tip - sum(t * np.cross(d, E3) for d, t in zip(holes, tensions))
    u0 = moment_body / stiff
    s = s_grid.ravel()
    fine = np.linspace(0.0, arm.length, 2001)
    R_fine = R0 @ Rotation.from_rotvec(np.outer(fine, u0)).as_matrix()
    t_fine = R_fine[:, :, 2]
    p_fine = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (t_fine[1:] + t_fine[:-1]) * np.diff(fine)[:, None],
                                                         axis=0)])
    p = np.column_stack([np.interp(s, fine, p_fine[:, i]) for i in range(3)])
    R = R0 @ Rotation.from_rotvec(np.outer(s, u0)).as_matrix()
    disks = np.asarray(arm.disk_positions)
    distal_disks = (disks[None, :] > s[:, None] + 1e-12).sum(axis=1)
    n = f_tip + arm.line_density * np.outer(arm.length - s, g) + np.outer(distal_disks * arm.disk_mass, g)
    m = np.einsum("nij,j->ni", R, stiff * u0)
    y = np.concatenate([p, R.reshape(-1, 9), n, m], axis=1)
    return y.reshape(s_grid.shape + (STATE,))


def hover_equilibrium(arm: RodArm, *, tensions, routing: str = "disks", gravity: float = 9.80665,
                      tol: float = 1e-8):
    """Base attitude of a hovering vehicle that exerts no torque (the arm's centre of mass
    hangs straight below the base): returns (roll, pitch, shape), the shape in F_q.

    The thrust balances the total weight; with zero torque about the base, the arm's weight
    must have no moment about it. The base frame is R_q = Ry(pitch) Rx(roll) (yaw is free).
    """
    state = {"shape": solve_rod(arm, tensions=tensions, routing=routing, tol=tol)}

    def residual(angles):
        Rq = Rotation.from_euler("ZYX", [0.0, angles[1], angles[0]]).as_matrix()
        shape = solve_rod(arm, gravity=Rq.T @ np.array([0.0, 0.0, -gravity]), tensions=tensions,
                          routing=routing, tol=tol, initial=state["shape"])
        state["shape"] = shape
        return (Rq @ shape.center_of_mass())[0:2]

    sol = root(residual, [0.0, 0.0], tol=1e-12)
    if not sol.success:
        raise RuntimeError(f"hover equilibrium not found: {sol.message}")
    residual(sol.x)
    return float(sol.x[0]), float(sol.x[1]), state["shape"]
