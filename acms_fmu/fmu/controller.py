"""ACMSController: the adaptive sliding mode controller (eqs. 36-40) with thrust and tendon
allocation as an FMI 2.0 co-simulation slave.

Outputs are a direct feedthrough of the inputs: whenever inputs are set, the next read of
an output recomputes the commands with the current adaptation estimate. ``doStep``
advances the adaptation (eq. 40) over the communication step with the commands of the
inputs it was given.
"""
from __future__ import annotations

import math

import numpy as np
from pythonfmu.enums import Fmi2Status

from ..model.kernels import all_finite
from ..control.asmc import DEFAULT_BANDWIDTH, DEFAULT_DELTA_MAX, AdaptiveSlidingModeController, ControllerGains
from ..model.params import ACMSParams, ParameterError
from ..control.allocation import TENDON_RULES
from .base import VectorSlave
from .parameters import read_parameters, register_parameters
from .plant import XI_DOT_UNITS, XI_NAMES, XI_UNITS

XI_DDOT_UNITS = ("m/s2", "m/s2", "m/s2", "rad/s2", "rad/s2", "rad/s2", "rad/s2", "rad/s2")
U_UNITS = ("N", "N", "N", "N.m", "N.m", "N.m", "N.m", "N.m")


class ACMSController(VectorSlave):
    description = "Adaptive sliding mode controller of the ACMS with rotor and tendon allocation (paper sec. 5)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        p = ACMSParams()
        self.built = p
        self.p_refs = register_parameters(self, p, prefix="nominal.")
        axes = [f"{n} axis" for n in XI_NAMES]
        self.vr_bw = self.reals("gains.bandwidth", DEFAULT_BANDWIDTH, "parameter", "fixed", "rad/s",
                                descriptions=[f"closed-loop bandwidth, {a}" for a in axes])
        self.vr_dmax = self.reals("gains.delta_max", DEFAULT_DELTA_MAX, "parameter", "fixed", units=U_UNITS,
                                  descriptions=[f"adaptation bound, {a}" for a in axes])
        self.vr_adapt = self.boolean("gains.adaptation", True, description="adaptation law eq. 40 on")
        self.vr_rule = self.integer("tendon_rule", 0, description="0 = force-sector rule, 1 = the paper's Table 2")
        mk = lambda name, units, desc: self.reals(name, [0.0] * 8, "input", "continuous", units=units,
                                                  descriptions=[f"{desc} {n}" for n in XI_NAMES])
        # inputs back to back: [xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot]
        self.vr_xi = mk("xi", XI_UNITS, "measured")
        self.vr_xi_dot = mk("xi_dot", XI_DOT_UNITS, "measured rate of")
        self.vr_ref = mk("xi_d", XI_UNITS, "reference")
        self.vr_refd = mk("xi_d_dot", XI_DOT_UNITS, "reference rate of")
        self.vr_refdd = mk("xi_d_ddot", XI_DDOT_UNITS, "reference acceleration of")
        self.inputs = slice(self.vr_xi.start, self.vr_refdd.stop)
        n = p.rotors.count
        self.vr_thrust = self.reals("thrust", [0.0] * n, "output", None, "N", "rotor thrust command")
        self.vr_tension = self.reals("tension", [0.0] * 3, "output", None, "N", "tendon tension command")
        self.vr_u = self.reals("u", [0.0] * 8, "output", units=U_UNITS,
                               descriptions=[f"generalized force asked, {a}" for a in axes])
        self.vr_delta = self.reals("delta", [0.0] * 8, "output", units=U_UNITS,
                                   descriptions=[f"adaptation estimate, {a}" for a in axes])
        self.vr_sat = self.real("thrust_saturated", 0.0, "output", None, "1", "1 when the thrust allocation saturates")
        self.vr_clip = self.real("tension_clipped", 0.0, "output", None, "1", "1 when a tension was clipped")
        self.outputs = slice(self.vr_thrust.start, self.vr_clip + 1)
        self.ctrl = AdaptiveSlidingModeController(p)
        self.last = None
        self.dirty = True
        self.problem: str | None = None  # why the current inputs give no commands
        self._refresh()

    def initialize(self) -> None:
        nominal = read_parameters(self, self.p_refs, self.built)
        rule = int(self.r[self.vr_rule])
        if rule not in (0, 1):
            raise ParameterError(f"tendon_rule = {rule} is invalid: must be 0 (force-sector) or 1 (table2)")
        gains = ControllerGains(bandwidth=tuple(self.r[self.vr_bw].tolist()),
                                delta_max=tuple(self.r[self.vr_dmax].tolist()), adaptation=bool(self.r[self.vr_adapt]))
        self.ctrl = AdaptiveSlidingModeController(nominal, gains, TENDON_RULES[rule])
        self.load_compiled(self.ctrl.warm_up, "the controller's kernels")  # here, not in the first step
        self.dirty = True
        self._refresh()

    def after_set(self) -> None:
        self.dirty = True

    def before_get(self, index) -> None:
        if self.dirty and self._refresh():
            self.log(f"{self.instance_name}: outputs are NaN: {self.problem}", Fmi2Status.error)

    def _refresh(self) -> str | None:
        """Recompute the commands from the current inputs; refuse non-finite inputs by name
        and commands that come out non-finite (``self.problem``, also returned)."""
        self.dirty = False
        self.problem = self._command()
        if self.problem:
            # pythonfmu 0.7's getReal can only say fmi2OK (fmu/base.py): the outputs
            # read NaN rather than stale numbers, the log says why, doStep refuses
            self.r[self.outputs] = math.nan
        return self.problem

    def _command(self) -> str | None:
        v = self.r[self.inputs]
        if not all_finite(v):
            for name, sl in (("xi", self.vr_xi), ("xi_dot", self.vr_xi_dot), ("xi_d", self.vr_ref),
                             ("xi_d_dot", self.vr_refd), ("xi_d_ddot", self.vr_refdd)):
                if not np.isfinite(self.r[sl]).all():
                    return f"input {name} has a non-finite value {self.r[sl].tolist()}"
        out = self.ctrl.command(v[0:8], v[8:16], v[16:24], v[24:32], v[32:40])
        if not all_finite(np.concatenate([out.thrusts, out.tensions, out.u_command, out.delta])):
            return "the commands for these inputs are not finite"
        self.last = out
        r = self.r
        r[self.vr_thrust] = out.thrusts
        r[self.vr_tension] = out.tensions
        r[self.vr_u] = out.u_command
        r[self.vr_delta] = out.delta
        r[self.vr_sat] = float(out.thrust_saturated)
        r[self.vr_clip] = float(out.tension_clipped)
        return None

    def step(self, t: float, dt: float) -> str | None:
        if self.dirty:
            self._refresh()
        if self.problem:
            return self.problem
        self.ctrl.adapt(self.last, dt)
        self.dirty = True  # outputs now reflect the new adaptation estimate on next read
        return None

    def state_arrays(self):
        return {"delta": self.ctrl.delta.copy()}

    def restore_arrays(self, a):
        self.ctrl.delta = a["delta"].copy()
        self.dirty = True
