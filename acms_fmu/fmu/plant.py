"""ACMSPlant: the coupled ACMS model as an FMI 2.0 co-simulation slave.

Inputs (held over a communication step): rotor thrusts, tendon tensions, a world force
and torque on the UAV, a world force at the arm tip. Outputs: pose (Euler angles and
quaternion), velocities, generalized coordinates, the arm's q1/q2 and tip, IMU
quantities, energy. Parameters: every physical parameter, the initial state and the
integrator.
"""
from __future__ import annotations

import math

import numpy as np

from ..model.kernels import INPUT_SIZE, OUTPUT_BLOCK, OUTPUT_BLOCK_DYNAMIC, pack_inputs, plant_output_block
from ..model.dynamics import ACMSModel
from ..model.integrators import INTEGRATORS, IntegrationError
from ..model.params import ACMSParams, ParameterError
from ..model.plant import IntegratorSettings, Plant
from .base import VectorSlave
from .parameters import read_parameters, register_parameters

XI_UNITS = ("m", "m", "m", "rad", "rad", "rad", "rad", "rad")
XI_DOT_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s", "rad/s", "rad/s")
XI_NAMES = ("x", "y", "z", "roll", "pitch", "yaw", "ux", "uy")
#: FMU variable of each quantity of the kernels' output block that is not named alike.
OUTPUT_VARIABLES = {"q1": "arm.q1", "q2": "arm.q2", "tip_position": "arm.tip_position",
                    "tip_velocity": "arm.tip_velocity", "specific_force": "imu.specific_force"}


class ACMSPlant(VectorSlave):
    description = ("Aerial continuum manipulation system: tilted-rotor multirotor with a tendon-driven "
                   "continuum arm, coupled Euler-Lagrange model (Samadikhoshkho et al. 2021, corrected)")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        p = ACMSParams()
        self.built = p
        n = p.rotors.count
        self.n_rotors = n
        self.p_refs = register_parameters(self, p)
        self.vr_xi0 = self.reals("initial.xi", [0.0] * 8, "parameter", "fixed", units=XI_UNITS,
                                 descriptions=[f"initial {n}" for n in XI_NAMES])
        self.vr_xi_dot0 = self.reals("initial.xi_dot", [0.0] * 8, "parameter", "fixed", units=XI_DOT_UNITS,
                                  descriptions=[f"initial rate of {n}" for n in XI_NAMES])
        self.vr_method = self.integer("integrator.method", 0, description="0 = RK4 (fixed step), 1 = Dormand-Prince 5(4)")
        s = IntegratorSettings()
        self.vr_max_step = self.real("integrator.max_step", s.max_step, "parameter", "fixed", "s",
                                     "longest internal step (RK4 sub-step)")
        self.vr_rtol = self.real("integrator.rtol", s.rtol, "parameter", "fixed", "1", "dopri5 relative tolerance")
        self.vr_atol = self.real("integrator.atol", s.atol, "parameter", "fixed", "1", "dopri5 absolute tolerance")
        hover = p.total_mass * p.environment.gravity / (n * math.cos(math.radians(p.rotors.cant_deg)))
        # inputs, registered back to back: one vectorized check covers them all
        self.vr_thrust = self.reals("thrust", [hover] * n, "input", "continuous", "N",
                                    "rotor thrust (start: level hover)")
        self.vr_tension = self.reals("tension", [0.0] * 3, "input", "continuous", "N", "tendon tension")
        self.vr_force = self.reals("force", [0.0] * 3, "input", "continuous", "N", "external force on the UAV, world")
        self.vr_torque = self.reals("torque", [0.0] * 3, "input", "continuous", "N.m",
                                    "external torque on the UAV, world")
        self.vr_tip_force = self.reals("tip_force", [0.0] * 3, "input", "continuous", "N",
                                       "external force at the arm tip, world")
        # outputs, registered in the order of the compiled output block (one assignment per step)
        first = self.n_values
        descriptions = {
            "position": ("m", "UAV position, world ENU"), "euler": ("rad", "roll, pitch, yaw (R = Rz Ry Rx)"),
            "quaternion": ("1", "attitude quaternion w, x, y, z (body FLU to world ENU)"),
            "velocity": ("m/s", "UAV velocity, world"), "body_rate": ("rad/s", "UAV angular rate, body FLU (gyroscope)"),
            "arm.q1": ("rad", "arm bending angle theta"),
            "arm.q2": ("rad", "arm bending direction phi from X_q (0 when straight)"),
            "arm.tip_position": ("m", "arm tip position, world"), "arm.tip_velocity": ("m/s", "arm tip velocity, world"),
            "imu.specific_force": ("m/s2", "specific force at the UAV centre of mass, body FLU"),
            "energy": ("J", "total energy (kinetic + gravity + bending)"), "kinetic_energy": ("J", "kinetic energy"),
            "potential_energy": ("J", "potential energy")}
        for quantity, size in OUTPUT_BLOCK:
            name = OUTPUT_VARIABLES.get(quantity, quantity)
            if name == "xi":
                self.reals("xi", [0.0] * 8, "output", units=XI_UNITS,
                           descriptions=[f"generalized coordinate {n}" for n in XI_NAMES])
            elif name == "xi_dot":
                self.reals("xi_dot", [0.0] * 8, "output", units=XI_DOT_UNITS,
                           descriptions=[f"generalized velocity {n}_dot" for n in XI_NAMES])
            elif size > 1:
                self.reals(name, [0.0] * size, "output", None, *descriptions[name])
            else:
                self.real(name, 0.0, "output", None, *descriptions[name])
        self.outputs = slice(first, self.n_values)
        # outputs that need a model evaluation: computed when first read after a step
        self.dynamic_outputs = (first + OUTPUT_BLOCK_DYNAMIC[0], first + OUTPUT_BLOCK_DYNAMIC[1])
        self.dynamic_stale = False
        self._wants: dict[int, tuple] = {}  # id(index) -> (index, whether it reads dynamic outputs)
        self.inputs = slice(self.vr_thrust.start, self.vr_tip_force.stop)
        self.input_names = ([f"thrust[{i + 1}]" for i in range(n)] + [f"tension[{i + 1}]" for i in range(3)]
                            + [f"{k}[{i + 1}]" for k in ("force", "torque", "tip_force") for i in range(3)])
        self.plant: Plant | None = None
        self.inp = np.zeros(INPUT_SIZE)
        self._build(p, np.zeros(8), np.zeros(8), IntegratorSettings())
        self._publish()

    # --- setup --------------------------------------------------------------------------
    def _build(self, params, xi0, xi_dot0, settings):
        self.model = ACMSModel(params)
        self.plant = Plant(self.model, xi0, xi_dot0, settings)
        self.limits = (params.rotors.max_thrust, params.tendons.max_tension)
        self.inp, _ = self._inputs()

    def initialize(self) -> None:
        params = read_parameters(self, self.p_refs, self.built)
        method = int(self.r[self.vr_method])
        if method not in (0, 1):
            raise ParameterError(f"integrator.method = {method} is invalid: must be 0 (rk4) or 1 (dopri5)")
        r = self.r
        settings = IntegratorSettings(INTEGRATORS[method], float(r[self.vr_max_step]), float(r[self.vr_rtol]),
                                      float(r[self.vr_atol]))
        xi0, xi_dot0 = r[self.vr_xi0].copy(), r[self.vr_xi_dot0].copy()
        for name, v in (("initial.xi", xi0), ("initial.xi_dot", xi_dot0)):
            if not np.isfinite(v).all():
                raise ParameterError(f"{name} = {v.tolist()} is invalid: must be finite")
        self._build(params, xi0, xi_dot0, settings)
        self.load_compiled(self.plant.warm_up, "the model's kernels")  # here, not in the first doStep
        problem = self._check_inputs()
        if problem:
            raise ParameterError(f"start values of the inputs: {problem}")
        self.plant.time = self.time
        self._publish()

    # --- stepping -----------------------------------------------------------------------
    def _inputs(self):
        """(held input vector, problem or None) from the input block, checked in one pass."""
        act = self.plant.actuation
        inp, bad = pack_inputs(self.r[self.inputs], act.A, act.D_ten, *self.limits)
        if bad:
            name, value = self.input_names[bad - 1], self.r[self.inputs][bad - 1]
            limit = {"thrust": f"[0, {self.limits[0]}]", "tension": f"[0, {self.limits[1]}]"}.get(
                name.split("[")[0], "finite")
            return inp, f"input {name} = {value!r} is outside {limit}"
        return inp, None

    def _check_inputs(self) -> str | None:
        return self._inputs()[1]

    def step(self, t: float, dt: float) -> str | None:
        inp, problem = self._inputs()
        if problem:
            return problem
        try:
            self.plant.step_inputs(dt, inp)
        except IntegrationError as exc:
            return str(exc)
        self.inp = inp
        self._publish()
        return None

    def _publish(self) -> None:
        """The outputs from the plant's state: one compiled call, one assignment. The IMU's
        specific force and the energies wait until they are read (:meth:`before_get`)."""
        self.r[self.outputs] = plant_output_block(self.plant.state, self.inp, self.model.constants, False)
        self.dynamic_stale = True

    def before_get(self, index) -> None:
        if not self.dynamic_stale:
            return
        lo, hi = self.dynamic_outputs
        if isinstance(index, slice):
            wanted = index.start < hi and index.stop > lo
        else:  # an array of references (see VectorSlave._index); the same few every step
            known = self._wants.get(id(index))
            if known is not None and known[0] is index:
                wanted = known[1]
            else:
                wanted = any(lo <= v < hi for v in index)
                if len(self._wants) < 256:
                    self._wants[id(index)] = (index, wanted)  # keeps index alive: its id stays unique
        if wanted:
            self.r[self.outputs] = plant_output_block(self.plant.state, self.inp, self.model.constants, True)
            self.dynamic_stale = False

    # --- state --------------------------------------------------------------------------
    def state_arrays(self):
        y, t, h = self.plant.snapshot()
        return {"y": y, "t": np.array([t, h]), "inp": self.inp.copy()}

    def restore_arrays(self, a):
        self.plant.restore((a["y"], a["t"][0], a["t"][1]))
        self.inp = a["inp"].copy()
        self._publish()
