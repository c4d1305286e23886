"""ACMSPlant: the coupled ACMS model as an FMI 2.0 co-simulation slave.

Inputs (held over a communication step): rotor thrusts, tendon tensions, a world force
and torque on the UAV, a world force at the arm tip. Outputs: pose (Euler angles and
quaternion), velocities, generalized coordinates, the arm's q1/q2 and tip, IMU
quantities, energy. Parameters: every physical parameter, the initial state and the
integrator.
"""
from __future__ import annotations

import numpy as np

from ..model.kernels import INPUT_SIZE, OUTPUT_BLOCK, OUTPUT_BLOCK_DYNAMIC, pack_inputs, plant_output_block
from ..model.dynamics import ACMSModel
from ..model.integrators import IntegrationError
from ..model.params import ACMSParams, ParameterError
from ..model.plant import IntegratorSettings, Plant
from .base import VectorSlave
from .parameters import read_parameters, register_parameters
from .variables import OUTPUT_BLOCK_VARIABLES, plant_variables


class ACMSPlant(VectorSlave):
    description = ("Aerial continuum manipulation system: tilted-rotor multirotor with a tendon-driven "
                   "continuum arm, coupled Euler-Lagrange model (Samadikhoshkho et al. 2021, corrected)")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        p = ACMSParams()
        self.built = p
        n = p.rotors.count
        self.n_rotors = n
        table = {v.name: v for v in plant_variables(p)}
        self.p_refs = register_parameters(self, p)
        self.vr_xi0 = self.register(table["initial.xi"])
        self.vr_xi_dot0 = self.register(table["initial.xi_dot"])
        self.method = table["integrator.method"]
        self.vr_method = self.register(self.method)
        self.vr_max_step, self.vr_rtol, self.vr_atol = (self.register(table[f"integrator.{k}"])
                                                        for k in ("max_step", "rtol", "atol"))
        # inputs, registered back to back: one vectorized check covers them all
        inputs = [table[k] for k in ("thrust", "tension", "force", "torque", "tip_force")]
        self.vr_thrust, self.vr_tension, self.vr_force, self.vr_torque, self.vr_tip_force = map(self.register, inputs)
        # outputs, registered in the order of the compiled output block (one assignment per step)
        first = self.n_values
        for quantity, size in OUTPUT_BLOCK:  # the table's sizes must be the block's
            name = OUTPUT_BLOCK_VARIABLES.get(quantity, quantity)
            if len(table[name].names) != size:
                raise RuntimeError(f"output {name}: {len(table[name].names)} variables in the table, "
                                   f"{size} in the block")
            self.register(table[name])
        self.check_registered(table.values())
        self.outputs = slice(first, self.n_values)
        # outputs that need a model evaluation: computed when first read after a step
        self.dynamic_outputs = (first + OUTPUT_BLOCK_DYNAMIC[0], first + OUTPUT_BLOCK_DYNAMIC[1])
        self.dynamic_stale = False
        self._wants: dict[int, tuple] = {}  # id(index) -> (index, whether it reads dynamic outputs)
        self.inputs = slice(self.vr_thrust.start, self.vr_tip_force.stop)
        self.input_names = [name for v in inputs for name in v.names]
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
        r = self.r
        settings = IntegratorSettings(self.method.label(int(r[self.vr_method])), float(r[self.vr_max_step]),
                                      float(r[self.vr_rtol]), float(r[self.vr_atol]))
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
