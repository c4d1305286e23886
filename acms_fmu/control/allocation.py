"""Allocation: from generalized forces to bounded actuator commands.

Rotors. The body wrench w = [F; tau] comes from (u_pos, u_att) by inverting eqs. 27-28
(F = R_q^T u_pos, tau = Q^-T u_att). Thrusts solve A T = w with 0 <= T <= T_max:

- feasible wrench: the exact solution of least 2-norm (least total thrust squared).
  With A of rank 6 the solutions are T = A^+ w + N z (N spans the null space of A); the
  bounds cut a polytope in z, and the least-norm point of it is a least-distance
  problem solved exactly by NNLS (Lawson & Hanson, "Solving Least Squares Problems",
  ch. 23).
- infeasible wrench: the bounded least-squares compromise ``min |W (A T - w)|`` (BVLS,
  Stark & Parker 1995), with torques weighted by 1/d so that a newton and a newton-metre
  at the rotor radius count alike. With more rotors than six the optimum is a set, all
  delivering the same wrench; of those the least-norm one is taken (the feasible
  problem again), so the split is unique and does not jump with round-off. The
  shortfall is reported.

Both are finite active-set methods that end on the Kuhn-Tucker conditions: exact to
round-off, deterministic, compiled (``allocation_kernels.allocate_thrusts``, a few to tens of
microseconds). Their pass limits (3n and 4n + 10) are far above what these problems
take; a limit reached returns the feasible point reached so far.

Tendons. Tensions F >= 0 with D_ten F = u_arm. The default force-sector rule picks the
two tendons whose directions enclose the direction of u_arm, so both tensions come out
non-negative; the paper's Table 2 rule picks the pair by the arm's bending direction q2
and clips negative tensions. Tensions above the maximum are clipped and reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.actuation import tendon_matrix
from ..model.rotor_geometry import allocation_matrix
from ..model.kernels.forces import body_wrench
from ..model.params import ACMSParams, ParameterError
from .allocation_kernels import allocate_thrusts, tendon_tensions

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
            raise ParameterError(
                f"rotors: the {self.n}-rotor layout (cant_deg = {params.rotors.cant_deg}) "
                "is not fully actuated (allocation matrix rank < 6)"
            )
        vt = np.linalg.svd(self.A)[2]
        # every matrix C-contiguous: the compiled allocator is then compiled for one layout
        self.A = np.ascontiguousarray(self.A)
        self.pinv = np.ascontiguousarray(np.linalg.pinv(self.A))
        self.null = np.ascontiguousarray(vt[6:].T)  # (n, n - 6), orthonormal columns
        self.weights = np.array([1, 1, 1, *(3 * [1.0 / params.rotors.radius])])
        self.weighted_A = np.ascontiguousarray(self.weights[:, None] * self.A)
        #: What ``allocation_kernels.allocate_thrusts`` takes, in the order of its ``ROTOR_*``.
        self.constants = (self.A, self.pinv, self.null, self.weighted_A, self.weights, float(self.t_max))

    def solve(self, wrench) -> RotorAllocationResult:
        w = np.ascontiguousarray(wrench, dtype=np.float64)
        t, feasible, shortfall = allocate_thrusts(w, self.constants)
        return RotorAllocationResult(t, self.A @ t, bool(feasible), float(shortfall))


class TendonAllocator:
    """Non-negative tendon tensions for a wanted arm generalized force."""

    def __init__(self, params: ACMSParams, rule: str = "force-sector"):
        if rule not in TENDON_RULES:
            raise ParameterError(f"controller.tendon_rule = {rule!r} is invalid: must be one of {TENDON_RULES}")
        self.rule_index = TENDON_RULES.index(rule)
        self.D_ten = tendon_matrix(params.tendons)
        self.f_max = params.tendons.max_tension
        self.angles = np.radians(np.asarray(params.tendons.angles_deg, dtype=float)) % (2 * math.pi)
        self.order = np.argsort(self.angles)  # tendons counter-clockwise from X_q
        #: What ``allocation_kernels.tendon_tensions`` takes, in the order of its ``TENDON_*``.
        self.constants = (self.rule_index, self.D_ten, self.order, self.angles, float(self.f_max))

    def solve(self, u_arm, q2: float = 0.0) -> TendonAllocationResult:
        """Tensions for u_arm (2,); q2 (rad) is the arm's bending direction (Table 2 rule)."""
        f, clipped = tendon_tensions(float(u_arm[0]), float(u_arm[1]), float(q2), self.constants)
        return TendonAllocationResult(f, self.D_ten @ f, bool(clipped))


def body_wrench_from_generalized(xi, u) -> np.ndarray:
    """Invert eqs. 27-28: F = R_q^T u_pos, tau = Q^-T u_att (Q singular only at pitch = +-90 deg)."""
    return body_wrench(np.ascontiguousarray(xi, dtype=np.float64), np.ascontiguousarray(u, dtype=np.float64))
