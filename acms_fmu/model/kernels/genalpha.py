"""Compiled (numba) generalized-alpha integrator of the modal plant (issue #23).

The modal model (``modal``) is the second-order system B(xi) xi_ddot = F(xi, xi_dot) of eq. 24
with the arm's curvature modes among xi: F holds the held inputs, the ground, the bias
C xi_dot, the weight, the modes' elastic K q and Kelvin-Voigt D q_dot and the bending end stop.
The modes make it stiff (3 modes bare: 2.6, 24 and 123 Hz; Kelvin-Voigt over-damps the top one
into a real eigenvalue near -1180 1/s). The generalized-alpha method of Chung and Hulbert
(J. Appl. Mech. 60, 1993), in the form of Arnold and Bruls (Multibody Syst. Dyn. 18, 2007) that
satisfies the equation of motion at the step's end, integrates it in second order with
controlled high-frequency dissipation: over a step h from (q_n, v_n, a_n, acc_n), with acc the
true acceleration and a the scheme's acceleration-like variable,

    (1 - alpha_m) a_{n+1} + alpha_m a_n = (1 - alpha_f) acc_{n+1} + alpha_f acc_n,
    q_{n+1} = q_n + h v_n + h^2 ((1/2 - beta) a_n + beta a_{n+1}),
    v_{n+1} = v_n + h ((1 - gamma) a_n + gamma a_{n+1}),
    B(q_{n+1}) acc_{n+1} = F(q_{n+1}, v_{n+1}),

    alpha_m = (2 rho_inf - 1) / (rho_inf + 1),  alpha_f = rho_inf / (rho_inf + 1),
    gamma = 1/2 + alpha_f - alpha_m,  beta = (gamma + 1/2)^2 / 4,

rho_inf in [0, 1] the spectral radius at infinite frequency (Chung-Hulbert's optimal choice:
second order, unconditionally stable, high-frequency dissipation maximal for the low-frequency
one it costs). rho_inf = 1 is the trapezoidal rule (Newmark's average acceleration: no numerical
dissipation, a linear system's energy kept exactly); rho_inf = 0 annihilates the highest
frequencies in one step.

The last equation is solved for acc_{n+1} by Newton iterations on its residual
r = B acc - F. The iteration matrix is dr/dacc with the stiff part of the Jacobian, which the
model knows analytically: S = B + c_v D + c_q K (+ the end stop's spring and damper along its
direction when it is, or could be, engaged), c_v = gamma' h and c_q = beta' h^2 the sensitivities
of v and q to acc (gamma' = gamma (1 - alpha_f) / (1 - alpha_m), beta' likewise). The rest of
dF/d(q, v) (the weight's geometric stiffness, Coriolis, the coupling with the UAV) is left out
(a modified Newton iteration: it converges linearly with a factor of order c_q times those
stiffnesses over B, 1e-3 at the plant's steps), and so is dB/dq acc.

Starting values. The inputs are held over a communication step and jump between steps, so
each communication step starts the scheme afresh from the state (its own memory, a_n, is not
carried over a jump of the forces). Arnold and Bruls show that a_n approximates
acc(t_n + (alpha_m - alpha_f) h) to second order; starting from a_0 = acc_0 instead makes an
O(h) error in a_0 and, restarted at every step, a first-order method. The start is therefore
a_0 = acc_0 + (alpha_m - alpha_f) h jerk_0, the jerk d(acc)/dt at the start by a directional
difference of the acceleration along the motion (one model evaluation more per communication
step; none at rho_inf = 1, where alpha_m = alpha_f).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..stops import Stop
from . import modal as MK
from .contact import approach_speed
from .layout import MODEL_SURFACES
from .linalg import all_finite, cholesky_solve

#: Relative size of the time increment of the jerk's directional difference (s per s of the
#: sub-step); its truncation error is O(this h), its round-off eps / (this h) relative.
JERK_FRACTION = 1e-4
#: Growth of a carried Newton contraction theta at each update accepted on it alone
#: (theta -> theta^0.8: Hairer and Wanner's eta_0 = max(eta_old, uround)^0.8, ``genalpha_substeps``)
THETA_GROWTH = 0.8
#: Newton iterations per sub-step before the sub-steps are halved (the modified iteration
#: converges by about three orders of magnitude per iteration at the plant's sub-steps)
NEWTON_MAX_ITERATIONS = 8
#: m or rad: the Newton tolerance is relative to a sub-step's position increment plus this
#: (a coordinate at rest converges to newton_tol times it)
NEWTON_POSITION_SCALE = 1e-6
#: rad: the phase per sub-step of the fastest resolved mode (``ModalACMSModel.genalpha_step``);
#: the top mode of the truncated modal basis is left to the numerical dissipation
RESOLVED_PHASE = 0.5
#: m: the most the tip may close on a surface it touches (or can reach) in one sub-step: the
#: trapezoidal average of the stiff, nonlinear contact force over a sub-step is its work only
#: while the penetration changes little in it (about a tenth of the 0.3 mm under 1 N of the
#: default Hertz contact, ``params.ContactParams``); a tip pressed at rest keeps the arm's sub-steps
CONTACT_TRAVEL = 3e-5


@njit(cache=True)
def genalpha_parameters(rho_inf):
    """(alpha_m, alpha_f, gamma, beta) of Chung and Hulbert's scheme for the spectral radius
    rho_inf in [0, 1] at infinite frequency (module docstring)."""
    alpha_m = (2.0 * rho_inf - 1.0) / (rho_inf + 1.0)
    alpha_f = rho_inf / (rho_inf + 1.0)
    gamma = 0.5 + alpha_f - alpha_m
    beta = 0.25 * (gamma + 0.5) ** 2
    return alpha_m, alpha_f, gamma, beta


@njit(cache=True)
def _iteration_matrix(B, y, d, g, K_c, D_c, c_v, c_q, model):
    """S = B + c_v (D + the stop's damper + the contact's) + c_q (K + the stop's spring + the
    contact's): the Newton matrix at the state y, (d, g) the end stop's ``stop_penetration``
    there. The stop's rank-one terms k_s g g^T, c_s g g^T enter when the arm is past the stop
    or could reach it within the step (its total turning plus c_v / c_q times its rate); the
    tip contact's generalized stiffness K_c and damping D_c at y (``modal.modal_forces_stop``;
    0 x 0 without surfaces) while the tip is in contact (issue #22: the contact is implicit,
    no shorter step)."""
    n = y.size // 2
    K, D = model[MK.MODAL_STIFFNESS], model[MK.MODAL_DAMPING]
    S = B.copy()
    for c in range(n - 6):
        S[6 + c, 6 + c] += c_v * D[c] + c_q * K[c]
    rate = 0.0
    for c in range(n - 6):
        rate += g[c] * y[n + 6 + c]
    if d + 2.0 * (c_q / c_v) * max(rate, 0.0) > 0.0:
        scalars = model[MK.MODAL_SCALARS]
        w = c_v * scalars[MK.MODAL_SCALAR_STOP_DAMPING] + c_q * scalars[MK.MODAL_SCALAR_STOP_STIFFNESS]
        for a in range(n - 6):
            for b in range(n - 6):
                S[6 + a, 6 + b] += w * g[a] * g[b]
    if K_c.shape[0] == n:  # the tip's contact (0 x 0 without surfaces)
        for r in range(n):
            for c in range(n):
                S[r, c] += c_v * D_c[r, c] + c_q * K_c[r, c]
    return S


@njit(cache=True)
def _start(y, inp, h, alpha_m, alpha_f, model):
    """(acc_0, a_0) at the start y of a run of sub-steps of h (s) under the held inputs: the
    acceleration, and the scheme's variable a_0 = acc_0 + (alpha_m - alpha_f) h z, z the jerk
    acc_dot = d/dt acc along the motion (a directional difference of the model) filtered by
    one implicit Euler step of h of the stiff modes (module docstring): z solves
    (B + h D + h^2 K) z = B jerk - h K acc (the second row of (I - h A)^-1 [acc, jerk], A the
    modes' linear first-order system; K and D with the tip contact's, ``_iteration_matrix``),
    which is jerk for the slow motion and bounded where h |lambda| >> 1."""
    n = y.size // 2
    B, F, d, g, K_c, D_c = MK.modal_forces_stop(y, inp, model)
    acc = cholesky_solve(B, F)
    a = acc.copy()
    delta = alpha_m - alpha_f
    if delta == 0.0:  # rho_inf = 1: a is acc
        return acc, a
    eps = JERK_FRACTION * h
    y_e = np.empty(2 * n)
    for i in range(n):
        y_e[i] = y[i] + eps * y[n + i]
        y_e[n + i] = y[n + i] + eps * acc[i]
    B_e, F_e = MK.modal_forces(y_e, inp, model)
    acc_e = cholesky_solve(B_e, F_e)
    rhs = np.zeros(n)
    for i in range(n):
        for j in range(n):
            rhs[i] += B[i, j] * (acc_e[j] - acc[j]) / eps
    K = model[MK.MODAL_STIFFNESS]
    for c in range(n - 6):
        rhs[6 + c] -= h * K[c] * acc[6 + c]
    if K_c.shape[0] == n:  # the contact's stiffness, filtered as the modes' (issue #22)
        for i in range(n):
            for j in range(n):
                rhs[i] -= h * K_c[i, j] * acc[j]
    z = cholesky_solve(_iteration_matrix(B, y, d, g, K_c, D_c, h, h * h, model), rhs)
    for i in range(n):
        a[i] = acc[i] + delta * h * z[i]
    return acc, a


@njit(cache=True)
def genalpha_substeps(y, inp, steps, h, rho_inf, newton_tol, max_iterations, theta, model):
    """(iterations, y after ``steps`` generalized-alpha steps of h (s) from y, theta),
    iterations the model evaluations of the Newton iterations, or -1 when one of them did not
    converge within max_iterations: converged when the position error left after an update,
    estimated from the update and the iteration's contraction theta, is within newton_tol
    times the sub-step's position increment (plus NEWTON_POSITION_SCALE), component by
    component. theta (in [0, 1); 0: unknown) is the contraction observed last, carried from
    sub-step to sub-step and, by the caller, from step to step: with it the first update
    can already be accepted (Hairer and Wanner, Solving ODEs II, IV.8: eta = max(eta_old,
    uround)^0.8, our ``THETA_GROWTH``, so that a run of first-update acceptances is checked
    again). The predictor of each sub-step's acceleration is its linear extrapolation from
    the last two (the first sub-step: acc_0 + h z, z the start's jerk, or acc_0 at rho_inf =
    1)."""
    n = y.size // 2
    alpha_m, alpha_f, gamma, beta = genalpha_parameters(rho_inf)
    w = (1.0 - alpha_f) / (1.0 - alpha_m)  # d a_{n+1} / d acc_{n+1}
    c_v, c_q = gamma * h * w, beta * h * h * w
    q = y[:n].copy()
    v = y[n:].copy()
    acc, a = _start(y, inp, h, alpha_m, alpha_f, model)
    x = np.empty(n)
    delta = alpha_m - alpha_f
    for i in range(n):  # the first predictor: acc_0 + h z (a_0 = acc_0 + delta h z)
        x[i] = acc[i] + (a[i] - acc[i]) / delta if delta != 0.0 else acc[i]
    y1 = np.empty(2 * n)
    a1 = np.empty(n)
    iterations = 0
    for s in range(steps):
        converged = False
        previous = 0.0
        for k in range(max_iterations):
            iterations += 1
            for i in range(n):
                a1[i] = w * x[i] + (alpha_f * acc[i] - alpha_m * a[i]) / (1.0 - alpha_m)
                y1[i] = q[i] + h * v[i] + h * h * ((0.5 - beta) * a[i] + beta * a1[i])
                y1[n + i] = v[i] + h * ((1.0 - gamma) * a[i] + gamma * a1[i])
            B, F, d, g, K_c, D_c = MK.modal_forces_stop(y1, inp, model)
            for i in range(n):  # F becomes the residual's negative, F - B x
                for j in range(n):
                    F[i] -= B[i, j] * x[j]
            try:
                dx = cholesky_solve(_iteration_matrix(B, y1, d, g, K_c, D_c, c_v, c_q, model), F)
            except Exception:  # an iterate where B is not positive definite: diverging
                break
            # the position change of this update over its tolerance (RMS), and the
            # iteration's contraction from the last one: the error left after this update is
            # about theta / (1 - theta) times it (Hairer and Wanner, Solving ODEs II, IV.8)
            ratio = 0.0
            for i in range(n):
                x[i] += dx[i]
                ratio += (c_q * dx[i] / (newton_tol * (abs(y1[i] - q[i]) + NEWTON_POSITION_SCALE))) ** 2
            ratio = math.sqrt(ratio / n)
            if not ratio == ratio:  # NaN
                break
            if k == 0:
                if ratio <= 1.0:
                    converged = True
                elif 0.0 < theta < 1.0 and theta / (1.0 - theta) * ratio <= 1.0:
                    converged = True
                    theta = theta**THETA_GROWTH  # accepted on the carried contraction alone
            else:
                theta = ratio / previous
                if theta >= 1.0:  # diverging: the sub-steps are halved (Hairer and Wanner)
                    break
                converged = theta / (1.0 - theta) * ratio <= 1.0
            if converged:
                break
            previous = ratio
        if not converged:
            return -1, y.copy(), 0.0
        for i in range(n):  # the step's end with the converged acceleration
            a_new = w * x[i] + (alpha_f * acc[i] - alpha_m * a[i]) / (1.0 - alpha_m)
            q[i] += h * v[i] + h * h * ((0.5 - beta) * a[i] + beta * a_new)
            v[i] += h * ((1.0 - gamma) * a[i] + gamma * a_new)
            a[i] = a_new
            extrapolated = 2.0 * x[i] - acc[i]  # the next sub-step's predictor
            acc[i] = x[i]
            x[i] = extrapolated
    out = np.empty(2 * n)
    out[:n] = q
    out[n:] = v
    return iterations, out, theta if 0.0 < theta < 1.0 else 0.0


@njit(cache=True)
def genalpha_advance(y, inp, dt, max_step, rho_inf, newton_tol, max_substeps, theta, model):
    """(converged, y advanced by dt with generalized-alpha sub-steps no longer than max_step,
    the Newton contraction to carry on), the sub-steps halved while a Newton iteration does
    not converge or the state turns non-finite, up to max_substeps of them; theta: the
    contraction carried in (0: unknown, ``genalpha_substeps``)."""
    steps = max(1, int(math.ceil(dt / max_step - 1e-9)))
    surfaces = model[MK.MODAL_GROUND][MODEL_SURFACES]
    if surfaces.shape[0] > 0:  # the tip closing on a surface: CONTACT_TRAVEL a sub-step at most
        p, v = MK.modal_tip(y, model)
        travel = dt * approach_speed(p, v, dt, surfaces)
        steps = max(steps, min(int(math.ceil(travel / CONTACT_TRAVEL)), max_substeps))
    if not 0.0 <= theta < 1.0:
        theta = 0.0
    while True:
        iterations, y_new, theta_new = genalpha_substeps(
            y, inp, steps, dt / steps, rho_inf, newton_tol, NEWTON_MAX_ITERATIONS, theta, model
        )
        if iterations >= 0 and all_finite(y_new):
            return True, y_new, theta_new
        theta = 0.0  # checked again from the first update on
        steps *= 2
        if steps > max_substeps:
            return False, y_new, 0.0


@njit(cache=True)
def modal_genalpha_advance(y, inp, dt, max_step, rho_inf, newton_tol, max_substeps, model):
    """(converged, y advanced by dt): :func:`genalpha_advance` from an unknown contraction."""
    converged, y_new, _ = genalpha_advance(y, inp, dt, max_step, rho_inf, newton_tol, max_substeps, 0.0, model)
    return converged, y_new


@njit(cache=True)
def modal_genalpha_step(y, inp, dt, max_step, rho_inf, newton_tol, h, max_substeps, bending_limit, model):
    """``modal_step.modal_plant_step`` by generalized-alpha (rho_inf and newton_tol in the places
    of the one-section step's rtol and atol). In the place of dopri5's step suggestion h, the
    Newton iteration's last contraction is carried from step to step (in [0, 1), 0 unknown:
    ``genalpha_substeps``). A step whose Newton iterations do not converge within
    max_substeps sub-steps is refused as non-finite."""
    if dt / max_step > max_substeps:
        return Stop.TOO_MANY_SUBSTEPS, y.copy(), h
    converged, y_new, theta = genalpha_advance(y, inp, dt, max_step, rho_inf, newton_tol, max_substeps, h, model)
    if not converged:
        y_new[0] = math.nan  # refused as non-finite, with the state it reached
    return MK.modal_checked(y_new, theta, bending_limit, model)


def _flush_stale_cache() -> None:
    """These kernels call the modal model's (and through it the one-section kernels' and the
    stop codes')."""
    import sys

    from .. import stops
    from ..compiled_cache import compiled, flush_when_changed
    from . import MODULES

    flush_when_changed(compiled(sys.modules[__name__]), [*MODULES, stops, MK, sys.modules[__name__]], "genalpha")


_flush_stale_cache()
