"""Small dense helpers of the compiled model: 3-vector sums and products, matrix-vector
products, the Cholesky solve of eq. 24 (B xi_ddot = rhs) and a finiteness test."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


# The small 3-vector helpers are plain compiled functions: LLVM inlines them into every
# caller anyway, while numba's own inlining (inline="always") typed and lowered them again
# at every call site, about a third of the plant's compile time. Only the large per-body
# pieces that LLVM would leave as calls (euler_frames, section_kinematics, _arm_body, ...) are inlined by
# numba: as calls returning many tuples they made a model evaluation about 40 % slower.


@njit(cache=True)
def cross(a, b):
    """a x b for 3-tuples (or 3-vectors), as a tuple."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True)
def dot(a, b):
    """a . b for 3-tuples (or 3-vectors)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True)
def axpy(alpha, x, y):
    """alpha x + y for 3-tuples."""
    return (alpha * x[0] + y[0], alpha * x[1] + y[1], alpha * x[2] + y[2])


@njit(cache=True)
def add(x, y):
    """x + y for 3-tuples."""
    return (x[0] + y[0], x[1] + y[1], x[2] + y[2])


@njit(cache=True)
def comb(a, x, b, y):
    """a x + b y for 2-column combinations such as J u_dot."""
    return (a * x[0] + b * y[0], a * x[1] + b * y[1], a * x[2] + b * y[2])


@njit(cache=True)
def inertia_mul(it, di, t, x):
    """(it I + di t t^T) x: the inertia of an axisymmetric body about its axis t."""
    return axpy(di * dot(t, x), t, (it * x[0], it * x[1], it * x[2]))


@njit(cache=True)
def matvec3(A, x):
    """A x for a 3x3 matrix and a 3-tuple, as a tuple."""
    return (
        A[0, 0] * x[0] + A[0, 1] * x[1] + A[0, 2] * x[2],
        A[1, 0] * x[0] + A[1, 1] * x[1] + A[1, 2] * x[2],
        A[2, 0] * x[0] + A[2, 1] * x[1] + A[2, 2] * x[2],
    )


@njit(cache=True)
def matvec(A, x):
    """A x for a small dense matrix. Loops rather than numba's BLAS-backed ``@``, which costs
    far more to compile (per operand layout) and, at these sizes, more per call."""
    m, n = A.shape
    y = np.empty(m)
    for i in range(m):
        s = 0.0
        for j in range(n):
            s += A[i, j] * x[j]
        y[i] = s
    return y


@njit(cache=True)
def matvec_transposed(A, x):
    """A^T x for a small dense matrix (:func:`matvec` of the transposed view)."""
    return matvec(A.T, x)


@njit(cache=True)
def put(dst, at, src, start, n):
    """dst[at:at + n] = src[start:start + n] as a loop: numba's slice assignment links in the
    string formatting of its shape-mismatch error, seconds of compiling per caller."""
    for i in range(n):
        dst[at + i] = src[start + i]


# The allocation's array helpers are loops: numpy's reductions and ufuncs (abs, min, max,
# minimum, maximum) each compile their own machinery into every kernel that uses them,
# seconds in all on a cold cache.


@njit(cache=True)
def abs_max(a):
    """max |a| over the elements of a (a non-empty array); NaN if any is NaN (as numpy's)."""
    m = 0.0
    for v in a.flat:
        if v != v:
            return v
        m = max(m, abs(v))
    return m


@njit(cache=True)
def in_box(x, lo, hi):
    """True if lo <= x_i <= hi for every element (False for NaN)."""
    for v in x:
        if not (v >= lo and v <= hi):
            return False
    return True


@njit(cache=True)
def vector_min(x):
    """The smallest element of a non-empty vector (NaN if one is NaN, as x.min())."""
    m = x[0]
    for v in x:
        if v < m or v != v:
            m = v
    return m


@njit(cache=True)
def vector_clip(x, lo, hi):
    """x clipped to [lo, hi] elementwise, a new array (as np.minimum(np.maximum(x, lo), hi))."""
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        v = x[i]
        if v < lo:
            v = lo
        if v > hi:
            v = hi
        out[i] = v
    return out


@njit(cache=True)
def cholesky_solve(B, rhs):
    """Solve B x = rhs for symmetric positive definite B (small, dense)."""
    n = B.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = B[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            raise np.linalg.LinAlgError("mass matrix is not positive definite")
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = B[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    y = np.empty(n)
    for i in range(n):
        s = rhs[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    return x


@njit(cache=True)
def all_finite(v):
    """True if no element of v is NaN or infinite (numpy's isfinite + all costs ~4 us here)."""
    for x in v.flat:
        if not math.isfinite(x):
            return False
    return True
