"""The simulated vehicle: state, clock and an integrator over the coupled model.

A :class:`Plant` advances (xi, xi_dot) by a communication step under generalized forces
held over that step (zero-order hold, as an FMU's inputs are). It is the one object the
scenario runner, the FMUs and the MAVLink bridge step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .actuation import Actuation
from .dynamics import ACMSModel
from .integrators import INTEGRATORS, MIN_RHO_INF, IntegrationError, check_method, default_method
from .kernels.forces import GROUND_MAX_STEP
from .kernels.rotors import initial_rotor_speeds
from .kernels.step import STEPS
from .params import ParameterError
from ..validation import is_finite_number, is_integer, is_number
from .stops import BENDING_GUARD, Stop, indefinite_mass_matrix, refusal


@dataclass(frozen=True)
class IntegratorSettings:
    """How the plant integrates one communication step."""

    method: str = "rk4"  # "rk4", "dopri5" or (the modal model only) "ros2", "genalpha"
    max_step: float = 0.01  # s, longest internal step (RK4 sub-step length)
    rtol: float = 1e-8  # dopri5 only
    atol: float = 1e-10  # dopri5 only
    # genalpha only (kernels.genalpha): the spectral radius at infinite frequency, 1 for no
    # numerical dissipation, 0 for the most; 0.5 damps the modal basis' top mode within a few
    # sub-steps while the resolved modes lose below 1 % of their amplitude per period
    # (Chung & Hulbert 1993, fig. 2)
    rho_inf: float = 0.5
    # genalpha only: Newton's tolerance on a sub-step's position increment, relative; the
    # time step's own error is far larger (the iteration gains about three digits per pass)
    newton_tol: float = 1e-6
    # internal steps one call may take: the plant FMU's doStep of one RK4 sub-step takes
    # about 20 us (benchmarks/bench_cosim.py), so a call is refused rather than run past
    # about two seconds
    max_substeps: int = 100_000

    def __post_init__(self) -> None:
        if self.method not in INTEGRATORS:
            raise ParameterError(f"integrator.method = {self.method!r} is invalid: must be one of {INTEGRATORS}")
        for name in ("max_step", "rtol", "atol", "newton_tol"):
            v = getattr(self, name)
            if not (is_finite_number(v) and v > 0):
                raise ParameterError(f"integrator.{name} = {v!r} is invalid: must be a finite number > 0")
        v = self.rho_inf
        if not (is_number(v) and MIN_RHO_INF <= v <= 1.0):
            raise ParameterError(
                f"integrator.rho_inf = {v!r} is invalid: must be a number in [{MIN_RHO_INF:g}, 1] (the "
                "generalized-alpha spectral radius at infinite frequency; 1: no numerical dissipation; "
                "below, the restart at every step can amplify an undamped mode)"
            )
        n = self.max_substeps
        if not (is_integer(n) and n >= 1):
            raise ParameterError(f"integrator.max_substeps = {n!r} is invalid: must be an integer >= 1")


#: Longest internal step (s) with contact surfaces: the tip's contact is resolved explicitly
#: (rk4, ros2; the modal genalpha takes it into its Newton iterations, ``kernels.genalpha``).
CONTACT_MAX_STEP = 1e-3


class Plant:
    """State (xi, xi_dot) of the ACMS and its time, advanced by :meth:`step`.

    With the arm in curvature modes (a ``ModalACMSModel``: ``arm.modes > 1`` or disk routing)
    the state has 2 n = 2 (6 + 2 modes) entries, the held inputs are ``ModalActuation``'s, and
    the integrator is ``genalpha`` (sub-steps also capped at ``model.genalpha_step()``),
    ``ros2`` (linearly implicit in the stiff modes, stable at 0.01 s) or ``rk4`` on sub-steps
    also capped at ``model.stable_rk4_step()``; ``dopri5`` is refused.

    With the ground plane on, the internal step is capped at ``GROUND_MAX_STEP`` (the
    one-section rk4 step only while a foot is within reach of it, ``rk4_advance``); with
    ``rk4`` also at ``model.stable_rk4_step()`` (the one section's end stop). At
    ``arm.max_bending`` the arm meets its end stop (a force in the model, ``kernels``). A step
    is one compiled call (``kernels.step.plant_step``, ``kernels.modal_step.modal_plant_step``, the
    compiled loops' too; here its method's own, ``STEPS``, ``MODAL_STEPS``); a step that would need more than ``max_substeps`` internal
    steps, that ends non-finite, or that would bend the arm ``BENDING_GUARD`` past
    ``arm.max_bending`` (``bending_limit``) is refused (IntegrationError with the wording of
    ``stops.refusal``, state kept).
    """

    def __init__(
        self, model: ACMSModel | None = None, xi0=None, xi_dot0=None, integrator: IntegratorSettings | None = None
    ):
        self.model = model if model is not None else ACMSModel()
        self.integrator = integrator if integrator is not None else IntegratorSettings(default_method(self.model.modal))
        self.max_step = self.integrator.max_step
        if self.model.params.environment.ground and (self.model.modal or self.integrator.method != "rk4"):
            self.max_step = min(self.max_step, GROUND_MAX_STEP)  # one-section rk4: near the ground only
        if self.model.params.contact.surfaces and not (self.model.modal and self.integrator.method == "genalpha"):
            self.max_step = min(self.max_step, CONTACT_MAX_STEP)  # genalpha: contact in its Newton matrix
        self._n = self.model.n_coordinates
        self._modal = self.model.modal
        check_method(self.integrator.method, self._modal)
        # the step's 5th and 6th arguments: dopri5's tolerances, or the modal genalpha's scheme
        self._scheme = (float(self.integrator.rtol), float(self.integrator.atol))
        if self._modal:
            self._setup_modal()
        else:
            self.actuation = Actuation(self.model.params)
            self._step = STEPS[INTEGRATORS.index(self.integrator.method)]
            if self.integrator.method == "rk4":  # sub-steps within the end stop's and the rotors' stability limits
                self.max_step = min(self.max_step, self.model.stable_rk4_step())
        #: the rotors' speeds in the state after [xi, xi_dot] (rotors.time_constant > 0), else none
        self.n_rotor_states = self.model.params.rotors.count if self.model.params.rotors.time_constant > 0 else 0
        #: rad, the bending a step may not pass (the model is not trusted there: ``BENDING_GUARD``)
        self.bending_limit = self.model.params.arm.max_bending + BENDING_GUARD
        self._input_size = self.actuation.input_vector().size
        self.time = 0.0
        self._y = np.zeros(2 * self._n)
        self._h = (
            0.0  # integrator memory carried between calls: dopri5's step suggestion, genalpha's Newton contraction
        )
        self.reset(xi0, xi_dot0)

    def _setup_modal(self) -> None:
        """The modal model's actuation and step (imported only for it: issue #10's cold start)."""
        from .kernels import modal, modal_step
        from .modal_dynamics import ModalActuation

        self.actuation = ModalActuation(self.model)
        self._bending_angle, self._coef = modal.modal_total_turning, self.model.constants[modal.MODAL_COEF]
        self._step = modal_step.MODAL_STEPS[INTEGRATORS.index(self.integrator.method)]
        self._scheme = (float(self.integrator.rho_inf), float(self.integrator.newton_tol))
        if self.integrator.method == "rk4":  # sub-steps within the stiffest mode's stability limit
            self.max_step = min(self.max_step, self.model.stable_rk4_step())
        elif self.integrator.method == "genalpha":  # sub-steps that resolve all modes but the top one
            self.max_step = min(self.max_step, self.model.genalpha_step())

    def grasp(self, mass: float) -> None:
        """The arm tip carries a payload of mass kg from the next step on (0 releases it):
        ``ACMSModel.grasp``."""
        self.model.grasp(mass)

    def bending(self, y) -> float:
        """The arm's bending (rad) in the state y, as the end stop at ``arm.max_bending`` measures
        it: ``|u|`` of the one section, else the backbone's total turning
        (``kernels.modal.modal_total_turning``)."""
        if self._modal:
            return self._bending_angle(y[6 : self._n], self._coef)
        return math.hypot(y[6], y[7])

    def reset(self, xi0=None, xi_dot0=None, time: float = 0.0) -> None:
        """Start at xi0, xi_dot0 (zeros if None) and time; rotors with a speed lag start at
        their first command (``kernels.rotors``)."""
        n = self._n
        y = np.concatenate([np.zeros(2 * n), initial_rotor_speeds(self.n_rotor_states)])
        for name, value, part in (("xi0", xi0, slice(0, n)), ("xi_dot0", xi_dot0, slice(n, 2 * n))):
            if value is None:
                continue
            value = np.asarray(value, dtype=float)
            if value.shape != (n,):
                raise ValueError(
                    f"{name} has {value.size} values; this plant has n = {n} coordinates "
                    f"(6 + 2 arm.modes, arm.modes = {self.model.params.arm.modes})"
                )
            y[part] = value
        if not np.all(np.isfinite(y)):
            raise ValueError("initial state must be finite")
        bending = self.bending(y)
        if bending > self.bending_limit:
            raise ValueError(
                f"initial arm bending {bending:.6g} rad is more than {BENDING_GUARD:g} rad past "
                f"arm.max_bending = {self.model.params.arm.max_bending:.6g} rad"
            )
        self._y = y
        self._h = 0.0
        self.time = float(time)

    @property
    def xi(self) -> np.ndarray:
        return self._y[0 : self._n].copy()

    @property
    def xi_dot(self) -> np.ndarray:
        return self._y[self._n : 2 * self._n].copy()

    @property
    def rotor_speeds(self) -> np.ndarray:
        """The rotors' speeds in the state (rad/s; empty for ideal rotors, < 0 before the first step)."""
        return self._y[2 * self._n :].copy()

    @property
    def state(self) -> np.ndarray:
        """[xi, xi_dot] (2 n: 16 for the one-section arm), then the rotors' speeds with a
        speed lag (``n_rotor_states``), a copy."""
        return self._y.copy()

    @state.setter
    def state(self, y) -> None:
        y = np.array(y, dtype=float)
        size = 2 * self._n + self.n_rotor_states
        if y.shape != (size,) or not np.all(np.isfinite(y)):
            raise ValueError(
                f"state must be {size} finite numbers [xi, xi_dot{', rotor speeds' if size > 2 * self._n else ''}]"
            )
        self._y = y

    def snapshot(self) -> tuple[np.ndarray, float, float]:
        """Everything that determines the rest of a run: state, time, integrator memory."""
        return self._y.copy(), self.time, self._h

    def restore(self, snap: tuple[np.ndarray, float, float]) -> None:
        y, t, h = snap
        self.state = y
        self.time, self._h = float(t), float(h)

    def warm_up(self) -> None:
        """Load the compiled integrator now (on a cold cache: compile it, seconds) rather
        than in the first step; the state, time and integrator memory are left as they were."""
        snap = self.snapshot()
        try:
            self.step_inputs(1e-3, self.actuation.input_vector())
        except IntegrationError:
            pass
        finally:
            self.restore(snap)

    def step(self, dt: float, u=None, **actuators) -> np.ndarray:
        """Advance by dt (s) with inputs held (zero-order hold); returns the new state.

        Takes the arguments of ``Actuation.input_vector``: generalized forces u and/or
        thrusts, tensions, force, torque, tip_force. On failure (non-finite result, integrator
        underflow) raises IntegrationError and leaves the state and time as they were.
        """
        return self.step_inputs(dt, self.actuation.input_vector(u, **actuators))

    def step_inputs(self, dt: float, inp: np.ndarray) -> np.ndarray:
        """:meth:`step` for a prepared input vector (``actuation.input_vector``'s layout)."""
        if not (isinstance(dt, (int, float)) and dt > 0 and math.isfinite(dt)):
            raise ValueError(f"step size dt = {dt!r} must be a finite number > 0")
        if len(inp) != self._input_size:  # the kernels do not check bounds
            raise ValueError(
                f"the input vector has {len(inp)} values; this plant's layout has {self._input_size} "
                f"(arm.modes = {self.model.params.arm.modes})"
            )
        s = self.integrator
        try:  # step.plant_step / modal_step.modal_plant_step: its checks, the messages of stops.refusal
            code, y, h = self._step(
                self._y,
                inp,
                float(dt),
                float(self.max_step),
                *self._scheme,
                self._h,
                s.max_substeps,
                self.bending_limit,
                self.model.constants,
            )
        except np.linalg.LinAlgError as exc:  # B(xi) not positive definite: say which limit the state reached
            raise IntegrationError(
                indefinite_mass_matrix(
                    self.time, float(self._y[4]), self.bending(self._y), self.model.params.arm.max_bending
                )
            ) from exc
        except (ValueError, ZeroDivisionError) as exc:
            raise IntegrationError(f"integration failed at t = {self.time:.6f} s: {exc}") from exc
        if code != Stop.STEPPED:
            raise IntegrationError(
                refusal(
                    code,
                    self.time,
                    dt,
                    self.max_step,
                    s.max_substeps,
                    self.bending(y),
                    self.model.params.arm.max_bending,
                )
            )
        self._y = y
        self._h = h
        self.time += dt
        return y.copy()
