"""Adaptive sliding mode control of the coupled ACMS (paper sec. 5, eqs. 36-40).

    e = xi - xi_d                                         (36)
    xi_r_dot = xi_d_dot - Lambda e                        (37, corrected)
    S = xi_dot - xi_r_dot = e_dot + Lambda e              (38)
    u = B^ xi_r_ddot + C^ xi_r_dot + G^ + damping^(xi_r_dot) - k_v e_dot - k_p e + Delta^   (39)
    Delta^_dot = -k_Pi S                                  (40)

B^, C^, G^ and the damping (eq. 12's dD/dxi_dot) come from an ``ACMSModel`` built with
the controller's own (nominal) parameters. The nominal damping term is an addition to eq. 39: it is part of
the known model, and it keeps the Lyapunov argument of eqs. 42-45 intact.

Gains. With a perfect model each axis i of the closed loop, adaptation included, is
b_i s^3 + (b_i Lambda + k_v) s^2 + (k_p + k_Pi) s + k_Pi Lambda = 0, b_i the axis'
generalized inertia. Placing a triple pole at -omega_i gives

    Lambda = omega,  k_v = 2 b omega,  k_p = 2 b omega^2,  k_Pi = b omega^2

with b_i the diagonal of the nominal B at the level UAV with a straight arm. The default
bandwidths omega are 4 rad/s for position (well inside the thrust margin), 12 rad/s for
attitude and 6 rad/s for the arm (below its 10 rad/s bending mode, far below the
100 Hz control rate).

The arm's stiffness at the reference (``ControllerGains.arm_stiffness_at_reference``, for a
plant arm the one-section model does not match, such as the arm in curvature modes). Eq. 39
cancels the arm's elastic force k_el xi at the measured state, so the arm axis is held only by
k_p = 2 b omega^2 (b = 4e-4 kg m^2: 0.03 N m/rad, against k_el = 0.068): a plant whose arm is
softer than the nominal one by more than k_p (the modal arm bent by tendons through the
disks) then runs away to its end stop with the tensions at their limit. With k_el xi_d
instead, the arm's own stiffness stays in the loop, b e_ddot + (b Lambda + k_v) e_dot +
(k_el + k_p) e = Delta^ - mismatch, and the adaptation needs k_Pi of order k_el to remove a
mismatch in the time 2 / omega: k_Pi = b omega^2 + k_el places the slow pole at about
-omega / 2 and the arm's pair at sqrt(2 k_el / b), damping ratio 3 omega / (2 sqrt(2 k_el / b)).
docs/model.md argues the bandwidth (the velocity gain b Lambda + k_v is bounded by the control
step).

Adaptation is bounded: Delta^ is clamped to +-``delta_max`` and is frozen on the UAV
axes while the thrust allocation saturates and on the arm axes while a tension is
clipped (no wind-up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.dynamics import ACMSModel
from ..model.kernels.layout import MODEL_SCALARS, SCALAR_GRAVITY
from ..model.params import ACMSParams, ParameterError
from .allocation import RotorAllocator, TendonAllocator
from .asmc_kernels import adapt_estimate, asmc_command, model_force

#: Default closed-loop bandwidths (rad/s) per generalized coordinate.
DEFAULT_BANDWIDTH = (4.0, 4.0, 4.0, 12.0, 12.0, 12.0, 6.0, 6.0)
#: Default adaptation bounds: about half the weight (N), 2 N m, 0.1 N m on the arm.
DEFAULT_DELTA_MAX = (17.0, 17.0, 17.0, 2.0, 2.0, 2.0, 0.1, 0.1)
#: The gains a scenario gives the controller of a modal plant unless told otherwise (issue #23,
#: docs/model.md): the arm's stiffness kept in the loop, and the arm's bandwidth halved to
#: 3 rad/s, which bounds its velocity gain b Lambda + k_v = 3 b omega (at 6 rad/s and the
#: 0.01 s step the arm's faster modes make that loop oscillate at the sampling rate; 4 rad/s
#: still tracks).
MODAL_PLANT_GAINS = {"arm_stiffness_at_reference": True, "bandwidth": (4.0, 4.0, 4.0, 12.0, 12.0, 12.0, 3.0, 3.0)}


def _eight(name: str, v) -> tuple[float, ...]:
    t = tuple(float(x) for x in v)
    if len(t) != 8 or not all(math.isfinite(x) and x > 0 for x in t):
        raise ParameterError(f"controller.{name} = {v!r} is invalid: must be 8 finite numbers > 0")
    return t


@dataclass(frozen=True)
class ControllerGains:
    """Per-axis gains; the empty ones are derived from ``bandwidth`` (see the module doc)."""

    bandwidth: tuple[float, ...] = DEFAULT_BANDWIDTH  # rad/s
    lam: tuple[float, ...] = ()  # 1/s, Lambda of eq. 37
    kp: tuple[float, ...] = ()  # N/m, N m/rad
    kv: tuple[float, ...] = ()  # N s/m, N m s/rad
    k_pi: tuple[float, ...] = ()  # adaptation gain of eq. 40
    delta_max: tuple[float, ...] = DEFAULT_DELTA_MAX  # N, N m
    adaptation: bool = True
    # the arm's elastic term of eq. 39's G at the reference (k_el xi_d) rather than at the
    # measured state (the paper's k_el xi), and, unless k_pi is given, the arm's k_Pi raised by
    # k_el: for a plant whose arm the one-section model does not match (the modal arm, issue
    # #23): the module docstring
    arm_stiffness_at_reference: bool = False

    def __post_init__(self):
        _eight("bandwidth", self.bandwidth)
        _eight("delta_max", self.delta_max)
        for name in ("lam", "kp", "kv", "k_pi"):
            if getattr(self, name):
                _eight(name, getattr(self, name))

    def resolve(self, model: ACMSModel) -> dict[str, np.ndarray]:
        """Numeric gain vectors for a nominal model."""
        b = rest_inertia(model)
        w = np.asarray(self.bandwidth)
        derived = {"lam": w, "kv": 2 * b * w, "kp": 2 * b * w**2, "k_pi": b * w**2}
        if self.arm_stiffness_at_reference:
            derived["k_pi"][6:] += model.params.arm.bending_stiffness
        out = {k: np.asarray(getattr(self, k)) if getattr(self, k) else v for k, v in derived.items()}
        out["delta_max"] = np.asarray(self.delta_max)
        return out


def rest_inertia(model: ACMSModel) -> np.ndarray:
    """The diagonal of B (eq. 19) at xi = 0, the level UAV with a straight arm (kg, kg m^2).

    Taken from the controller's own kernel: at rest and with gravity off, eq. 39's model
    force for xr_ddot = e_i is B e_i, bit for bit the mass matrix's column (at xi = 0 every
    rotation is the identity). So the controller compiles no second model kernel for it
    (seconds on a cold cache).
    """
    weightless = list(model.constants)
    weightless[MODEL_SCALARS] = weightless[MODEL_SCALARS].copy()
    weightless[MODEL_SCALARS][SCALAR_GRAVITY] = 0.0
    weightless = tuple(weightless)
    rest = np.zeros(8)
    b = np.empty(8)
    for i in range(8):
        unit = np.zeros(8)
        unit[i] = 1.0
        b[i] = model_force(rest, rest, rest, unit, weightless)[i]
    return b


@dataclass(slots=True)
class ControlOutput:
    """What the controller commands, and what it could not deliver."""

    thrusts: np.ndarray  # N (n,)
    tensions: np.ndarray  # N (3,)
    u_command: np.ndarray  # generalized force asked by eq. 39 (8,)
    u_delivered: np.ndarray  # generalized force the allocated actuators produce (8,)
    delta: np.ndarray  # adaptation estimate used in this step (8,)
    error: np.ndarray  # e = xi - xi_d, angles wrapped (8,)
    sliding: np.ndarray  # S (8,)
    thrust_saturated: bool = False
    tension_clipped: bool = False
    thrust_shortfall: float = 0.0  # weighted wrench residual when saturated


class AdaptiveSlidingModeController:
    """Eqs. 36-40 with allocation to rotor thrusts and tendon tensions."""

    def __init__(
        self, nominal: ACMSParams | None = None, gains: ControllerGains | None = None, tendon_rule: str = "force-sector"
    ):
        self.params = nominal if nominal is not None else ACMSParams()
        if self.params.arm.modal:
            raise ParameterError(
                f"the controller's nominal model has arm.modes = {self.params.arm.modes}, "
                f"arm.routing = {self.params.arm.routing!r}: its model is the paper's one section "
                '(arm.modes = 1, arm.routing = "continuous"; the plant may have more)'
            )
        self.model = ACMSModel(self.params)
        self.gains = gains if gains is not None else ControllerGains()
        g = self.gains.resolve(self.model)
        self.lam, self.kp, self.kv, self.k_pi, self.delta_max = (g[k] for k in ("lam", "kp", "kv", "k_pi", "delta_max"))
        self.rotors = RotorAllocator(self.params)
        self.tendons = TendonAllocator(self.params, tendon_rule)
        self.delta = np.zeros(8)
        # asmc_command's gains tuple
        self._gains = (self.lam, self.kp, self.kv, bool(self.gains.arm_stiffness_at_reference))

    def reset(self) -> None:
        self.delta = np.zeros(8)

    def warm_up(self) -> None:
        """Load the compiled command and adaptation now rather than in the first control
        step. Changes nothing: the adaptation runs over dt = 0."""
        z = np.zeros(8)
        self.adapt(self.command(z, z, z, z, z), 0.0)

    def update(self, xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot, dt: float) -> ControlOutput:
        """One control step at the sampled state: :meth:`command`, then :meth:`adapt` by dt (s)."""
        out = self.command(xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot)
        self.adapt(out, dt)
        return out

    def command(self, xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot) -> ControlOutput:
        """Actuator commands for the sampled state with the current adaptation estimate.

        Pure in the controller's state: calling it again with the same inputs gives the
        same output (a direct-feedthrough FMU output).
        """
        c = np.ascontiguousarray
        u, delivered, e, S, thrusts, feasible, shortfall, tensions, clipped = asmc_command(
            c(xi, dtype=np.float64),
            c(xi_dot, dtype=np.float64),
            c(xi_d, dtype=np.float64),
            c(xi_d_dot, dtype=np.float64),
            c(xi_d_ddot, dtype=np.float64),
            self._gains,
            self.delta,
            self.model.constants,
            self.rotors.constants,
            self.tendons.constants,
        )
        return ControlOutput(thrusts, tensions, u, delivered, self.delta.copy(), e, S, not feasible, clipped, shortfall)

    def adapt(self, out: ControlOutput, dt: float) -> None:
        """Eq. 40 over dt (forward Euler), bounded and frozen on saturated axes."""
        if not self.gains.adaptation:
            return
        self.delta = adapt_estimate(
            self.delta, self.k_pi, out.sliding, float(dt), out.thrust_saturated, out.tension_clipped, self.delta_max
        )
