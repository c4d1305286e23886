"""Compiled allocation of the controller's command (see ``allocation``): bounded rotor
thrusts, the inverse of eq. 30 (least norm in the box, else NNLS / BVLS), and tendon
tensions >= 0, the inverse of eq. 35 (force-sector or Table 2)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..model.kernels.linalg import abs_max, vector_clip, in_box, matvec, vector_min, all_finite


#: Positions in the rotor-allocation tuple of :func:`allocate_thrusts` (``RotorAllocator.constants``):
#: A (6 x n, eq. 30), its pseudo-inverse, its null space (n x (n - 6), orthonormal columns), the
#: row-weighted A, the row weights (6,) and the largest thrust t_max (N).
ROTOR_A, ROTOR_PINV, ROTOR_NULL, ROTOR_WEIGHTED_A, ROTOR_WEIGHTS, ROTOR_T_MAX = range(6)
#: Positions in the tendon-allocation tuple of :func:`tendon_tensions` (``TendonAllocator.constants``):
#: the rule (0 force-sector, 1 Table 2), D_ten (2 x 3, eq. 35), the tendons in counter-clockwise
#: order, their directions (rad, in [0, 2 pi)) and the largest tension f_max (N).
TENDON_RULE, TENDON_D_TEN, TENDON_ORDER, TENDON_ANGLES, TENDON_F_MAX = range(5)


@njit(cache=True)
def _gradient(A, b, x):
    """A^T (b - A x): minus the gradient of |A x - b|^2 / 2 (loops, as in :func:`matvec`:
    no array arithmetic, no transposed layout to compile)."""
    m, n = A.shape
    r = matvec(A, x)
    g = np.zeros(n)
    for i in range(m):
        r[i] = b[i] - r[i]
        for j in range(n):
            g[j] += A[i, j] * r[i]
    return g


@njit(cache=True)
def tendon_tensions(ux, uy, q2, tendons):
    """Tensions >= 0 for the arm force (ux, uy), inverting eq. 35 (D_ten F = u_arm): rule 0 =
    force-sector, 1 = Table 2 by q2.

    ``tendons`` is laid out as the ``TENDON_*`` positions say. Returns (tensions (3,), clipped).
    """
    rule, D_ten, order = tendons[TENDON_RULE], tendons[TENDON_D_TEN], tendons[TENDON_ORDER]
    angles, f_max = tendons[TENDON_ANGLES], tendons[TENDON_F_MAX]
    f = np.zeros(3)
    if rule == 0:
        if ux == 0.0 and uy == 0.0:
            return f, False
        a = math.atan2(uy, ux) % (2.0 * math.pi)
        i, j = order[0], order[1]
        for k in range(3):
            lo, hi = angles[order[k]], angles[order[(k + 1) % 3]]
            if (a - lo) % (2.0 * math.pi) <= (hi - lo) % (2.0 * math.pi):
                i, j = order[k], order[(k + 1) % 3]
                break
    else:
        deg = math.degrees(q2) % 360.0
        if deg < 120.0:
            i, j = 0, 1
        elif deg < 240.0:
            i, j = 1, 2
        else:
            i, j = 0, 2
    a0, b0, c0, d0 = D_ten[0, i], D_ten[1, i], D_ten[0, j], D_ten[1, j]
    det = a0 * d0 - b0 * c0
    fi = (d0 * ux - c0 * uy) / det
    fj = (a0 * uy - b0 * ux) / det
    clipped = fi < -1e-12 or fj < -1e-12 or fi > f_max or fj > f_max
    f[i] = min(max(fi, 0.0), f_max)
    f[j] = min(max(fj, 0.0), f_max)
    return f, clipped


_EPS = 2.220446049250313e-16
#: Sweeps of the Jacobi SVD in _lstsq_columns: it converges quadratically, in under 10 for these sizes.
_JACOBI_SWEEPS = 60


@njit(cache=True)
def _lstsq_columns(A, b, cols, k):
    """Least-squares solution (least-norm if rank deficient) over the columns cols[:k] of A.

    x = V S^+ U^T b from a one-sided Jacobi SVD (Hestenes 1958; Demmel & Veselic, SIAM J.
    Matrix Anal. Appl. 13, 1992) of those columns: plane rotations V orthogonalize the
    columns in place, their norms are the singular values, and those below 1e-12 of the
    largest count as zero (LAPACK gelsd's rcond). For the small problems here (6 or fewer
    rows, 16 or fewer columns) it is as accurate as np.linalg.lstsq and compiles in a
    fraction of its time (the FMUs compile the kernels on first use).
    """
    if k == 0:
        return np.zeros(0)
    m = A.shape[0]
    U = np.empty((m, k))
    for i in range(m):
        for j in range(k):
            U[i, j] = A[i, cols[j]]
    V = np.eye(k)
    tol = m * _EPS
    for _ in range(_JACOBI_SWEEPS):
        rotated = False
        for p in range(k - 1):
            for q in range(p + 1, k):
                alpha, beta, gamma = 0.0, 0.0, 0.0
                for i in range(m):
                    alpha += U[i, p] * U[i, p]
                    beta += U[i, q] * U[i, q]
                    gamma += U[i, p] * U[i, q]
                if abs(gamma) <= tol * math.sqrt(alpha * beta):
                    continue  # already orthogonal to working precision (or a zero column)
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for i in range(m):
                    up, uq = U[i, p], U[i, q]
                    U[i, p], U[i, q] = c * up - s * uq, s * up + c * uq
                for i in range(k):
                    vp, vq = V[i, p], V[i, q]
                    V[i, p], V[i, q] = c * vp - s * vq, s * vp + c * vq
        if not rotated:
            break
    norms = np.empty(k)
    for j in range(k):
        sq = 0.0
        for i in range(m):
            sq += U[i, j] * U[i, j]
        norms[j] = math.sqrt(sq)
    cut = 1e-12 * abs_max(norms)
    x = np.zeros(k)
    for j in range(k):
        if norms[j] > cut:
            # column j of U is s_j u_j: its share of x is V_j (u_j . b) / s_j = V_j (U_j . b) / s_j^2
            ub = 0.0
            for i in range(m):
                ub += U[i, j] * b[i]
            f = ub / (norms[j] * norms[j])
            for i in range(k):
                x[i] += f * V[i, j]
    return x


@njit(cache=True)
def _index(cols, k, j):
    for i in range(k):
        if cols[i] == j:
            return i
    return -1


@njit(cache=True)
def nnls(A, b):
    """min |A x - b| subject to x >= 0 (Lawson & Hanson, "Solving Least Squares Problems",
    1974, ch. 23, algorithm NNLS). The columns of A should be of comparable scale (rank
    decisions use a relative 1e-12 cut-off). Returns x."""
    m, n = A.shape
    x = np.zeros(n)
    passive = np.zeros(n, dtype=np.bool_)
    blocked = np.zeros(n, dtype=np.bool_)
    cols = np.empty(n, dtype=np.int64)
    # round-off level of the gradient A^T (b - A x), in its own units (scale-free)
    tol = 10.0 * _EPS * max(m, n) * abs_max(A) * abs_max(b)
    for _ in range(3 * n):
        w = _gradient(A, b, x)
        j_new, w_max = -1, tol
        for j in range(n):
            if not passive[j] and not blocked[j] and w[j] > w_max:
                j_new, w_max = j, w[j]
        if j_new < 0:
            break
        passive[j_new] = True
        for it in range(n + 1):
            k = np.int64(0)  # not a literal: one compiled _lstsq_columns, not two
            for j in range(n):
                if passive[j]:
                    cols[k] = j
                    k += 1
            if k == 0:
                break
            z = _lstsq_columns(A, b, cols, k)
            if it == 0 and z[_index(cols, k, j_new)] <= 0.0:
                passive[j_new] = False  # round-off: the new variable would not grow; skip it
                blocked[j_new] = True
                break
            if vector_min(z) > 0.0:
                for i in range(k):
                    x[cols[i]] = z[i]
                blocked[:] = False
                break
            # step from x towards z until the first passive variable reaches 0; it leaves
            alpha, hit = 2.0, -1
            for i in range(k):
                if z[i] <= 0.0:
                    xj = x[cols[i]]
                    a = xj / (xj - z[i])
                    if a < alpha:
                        alpha, hit = a, cols[i]
            for i in range(k):
                j = cols[i]
                x[j] += alpha * (z[i] - x[j])
                if j == hit or x[j] <= 0.0:
                    x[j] = 0.0
                    passive[j] = False
    return x


@njit(cache=True)
def bvls(A, b, lo, hi):
    """min |A x - b| subject to lo <= x <= hi (Stark & Parker, "Bounded-variable least
    squares: an algorithm and applications", Computational Statistics 10, 1995).

    Starts with every variable at its lower bound. Each pass frees the bound variable whose
    gradient most wants it inside, solves the free set exactly and, where that solution
    crosses bounds, steps back to the first bound crossed and binds that variable. Ends
    when the Kuhn-Tucker conditions hold. The bounds must be finite (it starts on them) and
    the columns of A of comparable scale (rank decisions use a relative 1e-12 cut-off).
    Returns x.
    """
    m, n = A.shape
    x = lo.copy()
    state = np.full(n, -1, dtype=np.int64)  # -1 at lo, +1 at hi, 0 free
    blocked = np.zeros(n, dtype=np.bool_)
    cols = np.empty(n, dtype=np.int64)
    # round-off level of the gradient A^T (b - A x) over the box, in its own units
    a_max = abs_max(A)
    x_max = max(abs_max(lo), abs_max(hi))
    tol = 10.0 * _EPS * max(m, n) * a_max * (abs_max(b) + a_max * x_max)
    for _ in range(4 * n + 10):
        w = _gradient(A, b, x)
        j_new, w_max = -1, tol
        for j in range(n):
            if not blocked[j] and ((state[j] == -1 and w[j] > w_max) or (state[j] == 1 and -w[j] > w_max)):
                j_new, w_max = j, abs(w[j])
        if j_new < 0:
            break
        came_from = state[j_new]
        state[j_new] = 0
        for it in range(n + 1):
            k = np.int64(0)  # not a literal: one compiled _lstsq_columns, not two
            rhs = b.copy()
            for j in range(n):
                if state[j] == 0:
                    cols[k] = j
                    k += 1
                else:
                    for i in range(m):
                        rhs[i] -= A[i, j] * x[j]
            z = _lstsq_columns(A, rhs, cols, k)
            if it == 0:
                zj = z[_index(cols, k, j_new)]
                if (came_from == -1 and zj <= lo[j_new]) or (came_from == 1 and zj >= hi[j_new]):
                    state[j_new] = came_from  # round-off: it would not move inwards; skip it
                    blocked[j_new] = True
                    break
            alpha, hit, side = 1.0, -1, 0
            for i in range(k):
                j = cols[i]
                # a free variable that a rounding error left on or past its bound gives
                # a = 0 (no step backwards, no division by z - x = 0)
                if z[i] < lo[j]:
                    a = (lo[j] - x[j]) / (z[i] - x[j]) if x[j] > lo[j] else 0.0
                    if a < alpha:
                        alpha, hit, side = a, j, -1
                elif z[i] > hi[j]:
                    a = (hi[j] - x[j]) / (z[i] - x[j]) if x[j] < hi[j] else 0.0
                    if a < alpha:
                        alpha, hit, side = a, j, 1
            if hit < 0:  # the free set's solution is inside the bounds: take it as it is
                for i in range(k):
                    x[cols[i]] = z[i]
                blocked[:] = False
                break
            for i in range(k):
                j = cols[i]
                x[j] += alpha * (z[i] - x[j])
            x[hit], state[hit] = (lo[hit], -1) if side == -1 else (hi[hit], 1)
            for i in range(k):  # others that landed on a bound (ties)
                j = cols[i]
                if state[j] == 0:
                    if x[j] <= lo[j]:
                        x[j], state[j] = lo[j], -1
                    elif x[j] >= hi[j]:
                        x[j], state[j] = hi[j], 1
    for j in range(n):  # steps land on bounds up to round-off
        x[j] = min(max(x[j], lo[j]), hi[j])
    return x


@njit(cache=True)
def _least_norm_in_box(t, null, t_max):
    """min |T| over T = t + N z with 0 <= T <= t_max, for t orthogonal to the null space
    N of A (so every such T has A T = A t). Returns (T, found)."""
    n, k = null.shape
    tol = 1e-9 * t_max
    if k == 0:
        if in_box(t, -tol, t_max + tol):
            return vector_clip(t, 0.0, t_max), True
        return t, False
    # |T|^2 = |t|^2 + |z|^2: least-distance programming min |z| s.t. G z >= h with
    # G = [N; -N], h = [-t; t - t_max], solved by NNLS on E = [G^T; h^T], f = e_{k+1}
    # (Lawson & Hanson ch. 23)
    E = np.zeros((k + 1, 2 * n))
    for j in range(n):
        for i in range(k):
            E[i, j] = null[j, i]
            E[i, n + j] = -null[j, i]
        E[k, j] = -t[j]
        E[k, n + j] = t[j] - t_max
    f = np.zeros(k + 1)
    f[k] = 1.0
    r = matvec(E, nnls(E, f)) - f
    if abs(r[k]) >= 1e-12:
        T = t - matvec(null, r[:k] / r[k])
        if in_box(T, -1e-6 * t_max, t_max * (1.0 + 1e-6)):
            return vector_clip(T, 0.0, t_max), True
    return t, False


@njit(cache=True)
def allocate_thrusts(w, rotors):
    """Thrusts 0 <= T <= t_max for the body wrench w, A T = w (eq. 30; see allocation.py).

    ``rotors`` is laid out as the ``ROTOR_*`` positions say.

    Returns (T, feasible, shortfall): the least-norm exact solution when one exists within
    the bounds; else the least-norm one among the weighted bounded least-squares optima
    (they all deliver the same wrench, the projection of w on the reachable set, so the
    second stage makes the split unique and continuous in w) and its residual.
    A non-finite wrench gives NaN thrusts (which the plant refuses).
    """
    A, pinv, null, WA = rotors[ROTOR_A], rotors[ROTOR_PINV], rotors[ROTOR_NULL], rotors[ROTOR_WEIGHTED_A]
    weights, t_max = rotors[ROTOR_WEIGHTS], rotors[ROTOR_T_MAX]
    n = A.shape[1]
    if not all_finite(w):
        return np.full(n, np.nan), False, np.inf
    t = matvec(pinv, w)
    if in_box(t, 0.0, t_max):  # the common case: the least-norm solution is inside
        return t, True, 0.0
    T, found = _least_norm_in_box(t, null, t_max)
    if found:
        return T, True, 0.0
    # infeasible: min |W (A T - w)| over the box, then the least-norm T delivering the same
    ww = np.empty(6)
    for i in range(6):
        ww[i] = weights[i] * w[i]
    T = vector_clip(bvls(WA, ww, np.zeros(n), np.full(n, t_max)), 0.0, t_max)
    unique, found = _least_norm_in_box(matvec(pinv, matvec(A, T)), null, t_max)
    if found:
        T = unique
    delivered = matvec(WA, T)
    square = 0.0
    for i in range(6):
        square += (delivered[i] - ww[i]) ** 2
    return T, False, math.sqrt(square)


def _flush_stale_cache() -> None:
    """These kernels link in compiled code of the model kernels' small dense helpers (``compiled_cache``)."""
    import sys

    from ..model import kernels
    from ..model.compiled_cache import compiled, flush_when_changed

    flush_when_changed(compiled(sys.modules[__name__]), [*kernels.MODULES], "allocation_kernels")


_flush_stale_cache()
