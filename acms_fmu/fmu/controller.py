"""ACMSController: the adaptive sliding mode controller (eqs. 36-40) with thrust and tendon
allocation as an FMI 2.0 co-simulation slave.

Outputs are a direct feedthrough of the inputs: whenever inputs are set, the next read of
an output recomputes the commands with the current adaptation estimate. ``doStep``
advances the adaptation (eq. 40) over the communication step with the commands of the
inputs it was given.
"""

from __future__ import annotations

import time

_IMPORTS_STARTED = time.perf_counter()

import math  # noqa: E402 - the imports below are timed (IMPORT_SECONDS)

import numpy as np

from ..model.kernels.linalg import all_finite
from ..control.asmc import AdaptiveSlidingModeController, ControllerGains
from ..model.params import ACMSParams
from .base import FeedthroughSlave
from .parameters import read_parameters, register_parameters
from .variables import controller_variables

#: s this module's imports took (the first instance of a process logs it: base.load_compiled)
IMPORT_SECONDS = time.perf_counter() - _IMPORTS_STARTED


class ACMSController(FeedthroughSlave):
    description = "Adaptive sliding mode controller of the ACMS with rotor and tendon allocation (paper sec. 5)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        p = ACMSParams()
        self.built = p
        table = {v.name: v for v in controller_variables(p)}
        self.p_refs = register_parameters(self, p, prefix="nominal.", arm_shape=False)
        self.vr_bw, self.vr_dmax, self.vr_adapt, self.vr_stiff = (
            self.register(table[f"gains.{k}"])
            for k in ("bandwidth", "delta_max", "adaptation", "arm_stiffness_at_reference")
        )
        self.rule = table["tendon_rule"]
        self.vr_rule = self.register(self.rule)
        # inputs back to back: [xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot]
        self.input_vars = [table[k] for k in ("xi", "xi_dot", "xi_d", "xi_d_dot", "xi_d_ddot")]
        self.vr_xi, self.vr_xi_dot, self.vr_ref, self.vr_refd, self.vr_refdd = map(self.register, self.input_vars)
        self.inputs = slice(self.vr_xi.start, self.vr_refdd.stop)
        self.vr_thrust, self.vr_tension, self.vr_u, self.vr_delta, self.vr_sat, self.vr_clip = (
            self.register(table[k]) for k in ("thrust", "tension", "u", "delta", "thrust_saturated", "tension_clipped")
        )
        self.outputs = slice(self.vr_thrust.start, self.vr_clip + 1)
        self.check_registered(table.values())
        self.ctrl = AdaptiveSlidingModeController(p)
        self.last = None
        self.dirty = True
        self.problem: str | None = None  # why the current inputs give no commands
        self._refresh()
        self.startup_phase("controller build at fmi2Instantiate")  # logged with the warm-up (load_compiled)

    def initialize(self) -> None:
        nominal = read_parameters(self, self.p_refs, self.built)
        rule = self.rule.label(int(self.r[self.vr_rule]))
        gains = ControllerGains(
            bandwidth=tuple(self.r[self.vr_bw].tolist()),
            delta_max=tuple(self.r[self.vr_dmax].tolist()),
            adaptation=bool(self.r[self.vr_adapt]),
            arm_stiffness_at_reference=bool(self.r[self.vr_stiff]),
        )
        self.ctrl = AdaptiveSlidingModeController(nominal, gains, rule)
        self.load_compiled(self.ctrl.warm_up, "the controller's kernels")  # here, not in the first step
        self.dirty = True
        self._refresh()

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
        problem = self.input_problem(v, [var.name for var in self.input_vars])
        if problem:
            return problem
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
