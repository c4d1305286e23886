"""Allocation: from generalized forces to bounded actuator commands.

Rotors. The body wrench w = [F; tau] comes from (u_pos, u_att) by inverting eqs. 27-28
(F = R_q^T u_pos, tau = Q^-T u_att). Thrusts solve A T = w with 0 <= T <= T_max:

- feasible wrench: the exact solution of least 2-norm (least total thrust squared).
  With A of rank 6 the solutions are T = A^+ w + N z (N spans the null space of A); the
  bounds cut a polytope in z, and the least-norm point of it is a least-distance
  problem solved exactly by NNLS (Lawson & Hanson, "Solving Least Squares Problems",
  ch. 23). Deterministic, no iteration count to tune.
- infeasible wrench: the bounded least-squares compromise min |W (A T - w)| (scipy's
  BVLS), with torques weighted by 1/d so that a newton and a newton-metre at the rotor
  radius count alike. The shortfall is reported.

Tendons. Tensions F >= 0 with D_ten F = u_arm. The default force-sector rule picks the
two tendons whose directions enclose the direction of u_arm, so both tensions come out
non-negative; the paper's Table 2 rule picks the pair by the arm's bending direction q2
and clips negative tensions. Tensions above the maximum are clipped and reported.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear, nnls

from .actuation import allocation_matrix, tendon_matrix
from ._kernels import body_wrench, tendon_tensions
from .params import ACMSParams, ParameterError

TENDON_RULES = ("force-sector", "table2")


@dataclass(frozen=True)
class RotorAllocationResult:
    thrusts: np.ndarray  # N, (n,)
    wrench: np.ndarray  # delivered [F; tau] (6,)
    feasible: bool  # True when A T = w exactly within the bounds
    shortfall: float  # |W (A T - w)|, 0 when feasible


@dataclass(frozen=True)
class TendonAllocationResult:
    tensions: np.ndarray  # N, (3,)
    generalized_force: np.ndarray  # delivered u_arm (2,)
    clipped: bool  # True when a tension was clipped (negative or above the maximum)


class RotorAllocator:
    """Exact-when-feasible bounded thrust allocation for a rotor layout."""

    def __init__(self, params: ACMSParams):
        self.A = allocation_matrix(params.rotors)
        self.n = self.A.shape[1]
        self.t_max = params.rotors.max_thrust
        if np.linalg.matrix_rank(self.A) < 6:
            raise ParameterError(f"rotors: the {self.n}-rotor layout (cant_deg = {params.rotors.cant_deg}) "
                                 "is not fully actuated (allocation matrix rank < 6)")
        vt = np.linalg.svd(self.A)[2]
        self.pinv = np.linalg.pinv(self.A)
        self.null = vt[6:].T  # (n, n - 6), orthonormal columns
        self.weights = np.array([1, 1, 1, *(3 * [1.0 / params.rotors.radius])])

    def solve(self, wrench) -> RotorAllocationResult:
        w = np.asarray(wrench, dtype=float)
        t_part = self.pinv @ w
        if t_part.min() >= 0.0 and t_part.max() <= self.t_max:  # the common case: least norm is inside
            return RotorAllocationResult(t_part, self.A @ t_part, True, 0.0)
        t = self._least_norm_in_bounds(t_part)
        if t is not None:
            return RotorAllocationResult(t, self.A @ t, True, 0.0)
        W = self.weights[:, None]
        sol = lsq_linear(W * self.A, self.weights * w, bounds=(0.0, self.t_max), method="bvls")
        t = np.clip(sol.x, 0.0, self.t_max)
        delivered = self.A @ t
        return RotorAllocationResult(t, delivered, False, float(np.linalg.norm(self.weights * (delivered - w))))

    def _least_norm_in_bounds(self, t_part: np.ndarray):
        """min |T| over T = t_part + N z, 0 <= T <= t_max; None if there is no such T."""
        tol = 1e-9 * self.t_max
        if self.null.shape[1] == 0:
            inside = np.all(t_part >= -tol) and np.all(t_part <= self.t_max + tol)
            return np.clip(t_part, 0.0, self.t_max) if inside else None
        # t_part is already orthogonal to the null space, so |T|^2 = |t_part|^2 + |z|^2:
        # least-distance programming min |z| s.t. G z >= h
        N = self.null
        G = np.vstack([N, -N])
        h = np.concatenate([-t_part, t_part - self.t_max])
        if np.all(h <= tol):
            return np.clip(t_part, 0.0, self.t_max)
        # Lawson-Hanson: NNLS on E = [G^T; h^T], f = e_{k+1}
        k = N.shape[1]
        E = np.vstack([G.T, h[None, :]])
        f = np.zeros(k + 1)
        f[-1] = 1.0
        y, _ = nnls(E, f)
        r = E @ y - f
        if abs(r[-1]) < 1e-12:
            return None
        z = -r[:k] / r[-1]
        t = t_part + N @ z
        if np.any(t < -1e-6 * self.t_max) or np.any(t > self.t_max * (1 + 1e-6)):
            return None
        return np.clip(t, 0.0, self.t_max)


class TendonAllocator:
    """Non-negative tendon tensions for a wanted arm generalized force."""

    def __init__(self, params: ACMSParams, rule: str = "force-sector"):
        if rule not in TENDON_RULES:
            raise ParameterError(f"controller.tendon_rule = {rule!r} is invalid: must be one of {TENDON_RULES}")
        self.rule_index = TENDON_RULES.index(rule)
        self.D = tendon_matrix(params.tendons)
        self.f_max = params.tendons.max_tension
        self.angles = np.radians(np.asarray(params.tendons.angles_deg, dtype=float)) % (2 * math.pi)
        self.order = np.argsort(self.angles)  # tendons counter-clockwise from X_q

    def solve(self, u_arm, q2: float = 0.0) -> TendonAllocationResult:
        """Tensions for u_arm (2,); q2 (rad) is the arm's bending direction (Table 2 rule)."""
        f, clipped = tendon_tensions(float(u_arm[0]), float(u_arm[1]), float(q2), self.rule_index, self.D,
                                     self.order, self.angles, self.f_max)
        return TendonAllocationResult(f, self.D @ f, bool(clipped))


def body_wrench_from_generalized(xi, u) -> np.ndarray:
    """Invert eqs. 27-28: F = R_q^T u_pos, tau = Q^-T u_att (Q singular only at pitch = +-90 deg)."""
    return body_wrench(np.ascontiguousarray(xi, dtype=np.float64), np.ascontiguousarray(u, dtype=np.float64))
