"""Hybrid force/position control of the arm tip in contact (issue 22; an addition to the paper).

The vehicle hovers under the adaptive sliding mode controller (``asmc``, eqs. 36-40); the arm
tip pushes a surface of known outward normal n (world, the task's constraint frame: Raibert &
Craig, J. Dyn. Sys. Meas. Control 103, 1981) with a normal force setpoint F_d(t), using the
measured contact force f_c (world, N: the plant's ``contact.force`` output) as the feedback.
docs/model.md 6.4 argues the design; in short, with J_n = n^T J_tip (1 x 8, the tip's normal
velocity per generalized velocity, from the controller's one-section model) and its arm part
j = J_n[6:8]:

    lambda   = n . f_c                                           measured normal force (N)
    F_I_dot  = k_F (F_d - lambda)       (only in contact)        force integral, |F_I| <= F_I,max
    lambda_c = max(F_d + F_I, 0)                                 commanded push (N)
    u        = u_ASMC - P_n (u_ASMC - G)[arm] - lambda_c J_n^T   the push, through the exact Jacobian

u_ASMC is eq. 39 for the reference (vehicle pose, arm bending); on the arm axes its part beyond
the model's statics G (the elastic and gravity force at the measured state) is projected onto
the arm direction that does not move the tip along n: P_n = j^T j / |j|^2 removes the arm's
position feedback, inertia and damping along the constrained direction, so that, at rest,
u_arm - G_arm + lambda J_n,arm^T = 0 leaves lambda = lambda_c (the soft arm is a series
elastic element: its torque sets the force, the vehicle's position hardly does). The vehicle
rows get the feed-forward -lambda_c J_n,veh^T of the reaction the wall passes to it. The
adaptation (eq. 40) reads S with the same projection on the arm axes (it learns no
disturbance along the constrained direction, and its estimate there is cleared, so that the
position control after the push starts without one). Without contact, or while F_d = 0, the law is
the ASMC's (position control: approach and retract follow the reference).

Force mode starts the first step lambda exceeds ``touch_force`` while F_d > 0 (latched until
F_d returns to 0): the tip is brought to the surface under position control, gently, by the
reference. The schedule F_d(t) is piecewise linear in the controller's own time (the sum of
its steps dt). The controller runs at the control step and never acts on the contact's own
fast mode (a 100 Hz loop could not damp it): the normal channel has no velocity feedback;
the contact's damping and the arm's are physical.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

# absolute imports: ``acms build-controller-fmu`` bundles this file alone, beside the FMU's runtime
from acms_fmu.control.allocation_kernels import allocate_thrusts, tendon_tensions
from acms_fmu.control.asmc import AdaptiveSlidingModeController, ControlOutput, ControllerGains
from acms_fmu.control.asmc_kernels import adapt_estimate, sliding_mode_force
from acms_fmu.model.kernels.forces import INPUT_SIZE, INPUT_TIP_FORCE, body_wrench, input_forces
from acms_fmu.model.kernels.section import STRAIGHT_ARM
from acms_fmu.model.params import ACMSParams, ParameterError

#: 1/s, the force integral's rate k_F: with the model's statics exact lambda follows lambda_c
#: at once, so the integral's loop is first order, dlambda/dt = k_F (F_d - lambda): a time
#: constant of 0.2 s, twenty control steps of 10 ms, a tenth of the sampled loop's limit 2 / dt
DEFAULT_FORCE_RATE = 5.0
#: N, the measured normal force that starts force mode (a tenth of the 1 N push of wall-push)
DEFAULT_TOUCH_FORCE = 0.1
#: N, the bound of the force integral (what the model's statics may be wrong by)
DEFAULT_INTEGRAL_LIMIT = 1.0


def _vector3(name: str, v) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(-1) if isinstance(v, (list, tuple)) else np.array([])
    if a.size != 3 or not np.all(np.isfinite(a)) or np.linalg.norm(a) == 0.0:
        raise ParameterError(f"controller.options.{name} = {v!r} is invalid: must be three finite numbers, not all 0")
    return a / np.linalg.norm(a)


def _schedule(v) -> tuple[np.ndarray, np.ndarray]:
    """(times s, forces N) of ``[[t, F], ...]``: times increasing, forces >= 0."""
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        a = np.array([])
    if (
        a.ndim != 2
        or a.shape[1] != 2
        or a.shape[0] < 1
        or not np.all(np.isfinite(a))
        or np.any(np.diff(a[:, 0]) <= 0)
        or np.any(a[:, 1] < 0)
    ):
        raise ParameterError(
            f"controller.options.setpoint = {v!r} is invalid: must be [[t, F], ...] pairs, times "
            "(s) increasing, forces (N) >= 0"
        )
    return a[:, 0].copy(), a[:, 1].copy()


def _positive(name: str, v, allow_zero: bool = False) -> float:
    if (
        isinstance(v, bool)
        or not isinstance(v, (int, float))
        or not math.isfinite(v)
        or v < 0
        or (v == 0 and not allow_zero)
    ):
        raise ParameterError(
            f"controller.options.{name} = {v!r} is invalid: must be a finite number "
            + (">= 0" if allow_zero else "> 0")
        )
    return float(v)


class ContactForceController:
    """Hybrid force/position control of the tip on a surface of outward normal ``normal``
    (world) following ``setpoint`` = [[t, F_d], ...] (s, N; piecewise linear, held beyond its
    ends), on the ASMC (``gains``: :class:`~acms_fmu.control.asmc.ControllerGains` fields) for
    the vehicle and the arm. Reads the measured contact force (``contact_force``, world N)."""

    #: the measurements update() takes beyond the state (acms_fmu.control.interfaces)
    measures = ("contact_force",)

    def __init__(
        self,
        nominal: ACMSParams | None = None,
        normal=(-1.0, 0.0, 0.0),
        setpoint=((0.0, 0.0),),
        force_rate: float = DEFAULT_FORCE_RATE,
        touch_force: float = DEFAULT_TOUCH_FORCE,
        integral_limit: float = DEFAULT_INTEGRAL_LIMIT,
        gains: dict | None = None,
        tendon_rule: str = "force-sector",
    ):
        if gains is not None and not isinstance(gains, dict):
            raise ParameterError(
                f"controller.options.gains = {gains!r} is invalid: must be a table of "
                "ControllerGains fields (bandwidth, delta_max, adaptation, ...)"
            )
        try:
            g = ControllerGains(**{k: tuple(v) if isinstance(v, list) else v for k, v in (gains or {}).items()})
        except TypeError as exc:
            raise ParameterError(f"controller.options.gains = {gains!r} is invalid: {exc}") from None
        self.asmc = AdaptiveSlidingModeController(nominal, g, tendon_rule)
        self.normal = _vector3("normal", normal)
        self.times, self.forces = _schedule(setpoint)
        self.force_rate = _positive("force_rate", force_rate, allow_zero=True)
        self.touch_force = _positive("touch_force", touch_force)
        self.integral_limit = _positive("integral_limit", integral_limit, allow_zero=True)
        self._tip_normal = np.zeros(INPUT_SIZE)
        self._tip_normal[INPUT_TIP_FORCE : INPUT_TIP_FORCE + 3] = self.normal
        self.reset()

    def reset(self) -> None:
        """Back to the start: time 0, no contact seen, no integral, no adaptation."""
        self.asmc.reset()
        self.time = 0.0  # s, the sum of the steps so far
        self.in_contact = False  # force mode (latched)
        self.integral = 0.0  # N, F_I
        self.last = (0.0, 0.0, 0.0)  # (F_d, lambda, lambda_c) of the last update, N

    def setpoint_at(self, t: float) -> float:
        """F_d (N) at time t (s): the schedule interpolated, held beyond its ends."""
        return float(np.interp(t, self.times, self.forces))

    def warm_up(self) -> None:
        """Load the compiled kernels (the state is left as it was)."""
        z = np.zeros(8)
        state = (self.time, self.in_contact, self.integral, self.last, self.asmc.delta.copy())
        self.update(z, z, z, z, z, 0.0, contact_force=np.zeros(3))
        self.time, self.in_contact, self.integral, self.last, self.asmc.delta = state

    def update(self, xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt: float, contact_force=None) -> ControlOutput:
        """Commands held over the next dt (s) for the state, the reference and the measured
        contact force at this step (world, N; None: no contact)."""
        c = self.asmc
        xi, xi_dot = np.ascontiguousarray(xi, dtype=np.float64), np.ascontiguousarray(xi_dot, dtype=np.float64)
        args = [np.ascontiguousarray(a, dtype=np.float64) for a in (xi_d, xi_d_dot, xi_d_ddot)]
        f_c = np.zeros(3) if contact_force is None else np.asarray(contact_force, dtype=float).reshape(3)
        lam = float(self.normal @ f_c)
        f_d = self.setpoint_at(self.time)
        if f_d <= 0.0:
            self.in_contact, self.integral = False, 0.0
        elif lam > self.touch_force:
            self.in_contact = True
        u, _, e, S = sliding_mode_force(xi, xi_dot, *args, c._gains, c.delta, c.model.constants)
        push = 0.0
        along_arm = None  # the unit arm direction j / |j| that moves the tip along n, in force mode
        if self.in_contact:
            push = max(f_d + self.integral, 0.0)
            j_n = input_forces(xi, self._tip_normal, c.model.constants)  # J_tip^T n = J_n^T (8,)
            arm = j_n[6:8]
            norm2 = float(arm @ arm)
            if norm2 > 0.0:
                statics = c.model.gravity_vector(xi)[6:8]
                along = float(arm @ (u[6:8] - statics)) / norm2
                u[6:8] -= along * arm  # P_n (u - G) removed on the arm
                S = S.copy()
                S[6:8] -= float(arm @ S[6:8]) / norm2 * arm
                along_arm = arm / math.sqrt(norm2)
            u = u - push * j_n
        thrusts, feasible, shortfall = allocate_thrusts(body_wrench(xi, u), c.rotors.constants)
        q1 = math.hypot(xi[6], xi[7])
        q2 = math.atan2(xi[7], xi[6]) if q1 >= STRAIGHT_ARM else 0.0
        tensions, clipped = tendon_tensions(u[6], u[7], q2, c.tendons.constants)
        # u_delivered is u as asked (not re-evaluated from the allocation: the loops read the
        # thrusts, tensions, delta and flags)
        out = ControlOutput(thrusts, tensions, u, u, c.delta.copy(), e, S, not feasible, clipped, shortfall)
        if c.gains.adaptation:
            c.delta = adapt_estimate(c.delta, c.k_pi, S, float(dt), not feasible, clipped, c.delta_max)
        if along_arm is not None:  # no estimate along the constrained direction: none is applied there
            c.delta[6:8] -= float(along_arm @ c.delta[6:8]) * along_arm
        if self.in_contact and lam > 0.0 and not clipped:  # anti-windup: in contact, tensions not clipped
            self.integral = min(
                max(self.integral + self.force_rate * (f_d - lam) * float(dt), -self.integral_limit),
                self.integral_limit,
            )
        self.last = (f_d, lam, push)
        self.time += float(dt)
        return out


#: the scenario's controller.class of this controller
SPEC = "acms_fmu.control.force:ContactForceController"


class ForceTask(NamedTuple):
    """What a run's force metrics and figure compare with (``force_task``)."""

    normal: np.ndarray  # the surface's outward unit normal, world
    times: np.ndarray  # s, the setpoint's breakpoints
    forces: np.ndarray  # N, the setpoint there
    touch_force: float  # N, the normal force the controller takes for contact


def force_task(options: dict) -> ForceTask:
    """The task of a ContactForceController's options (its defaults where not given)."""
    import inspect

    defaults = inspect.signature(ContactForceController).parameters
    get = lambda key: options.get(key, defaults[key].default)
    times, forces = _schedule(get("setpoint"))
    return ForceTask(_vector3("normal", get("normal")), times, forces, _positive("touch_force", get("touch_force")))
