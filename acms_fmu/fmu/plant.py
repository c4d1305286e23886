"""ACMSPlant: the coupled ACMS model as an FMI 2.0 co-simulation slave.

Inputs (held over a communication step): rotor thrusts, tendon tensions, a world force
and torque on the UAV, a world force at the arm tip, the wind velocity, the payload at the tip (kg) (world: an
environment FMU or tool drives it; the air's forces need drag coefficients, ``kernels.aero``). Outputs: pose (Euler angles and
quaternion), velocities, generalized coordinates, the arm's q1/q2 and tip, IMU
quantities, energy, the higher curvature modes and the backbone's shape. Parameters:
every physical parameter (``arm.modes`` and ``arm.routing`` among them), the initial
state and the integrator.

With ``arm.modes > 1`` or disk routing the slave steps the modal model
(:mod:`~acms_fmu.model.modal_dynamics`, imported only then: a one-section plant's cold start
never compiles it). ``xi`` and ``xi_dot`` stay the pose and mode 0 (what the controller
reads), the higher modes are ``arm.modes_u`` / ``arm.modes_u_dot``, and the tip outputs
come from the modal backbone.
"""

from __future__ import annotations

import time

_IMPORTS_STARTED = time.perf_counter()

import itertools  # noqa: E402 - the imports below are timed (IMPORT_SECONDS)

import numpy as np

from ..model.kernels.attitude import rotation_quaternion
from ..model.kernels.forces import INPUT_SIZE, MAX_EXTERNAL_LOAD, MAX_WIND_SPEED, pack_inputs
from ..model.kernels.outputs import OUTPUT_BLOCK, OUTPUT_BLOCK_DYNAMIC, plant_output_block
from ..model.factory import make_model
from ..model.integrators import IntegrationError, default_method
from ..model.kinematics import rotation_matrix
from ..model.params import MAX_INITIAL_DISTANCE_M, MAX_INITIAL_RATE, MAX_MODES, MAX_ROTORS, ACMSParams, ParameterError
from ..model.plant import IntegratorSettings, Plant
from .base import DIRECT_NO, DIRECT_YES, VectorSlave
from .parameters import read_parameters, register_parameters
from .variables import (
    BACKBONE_FRACTIONS,
    CONTACT_OUTPUTS,
    OUTPUT_BLOCK_VARIABLES,
    plant_variables,
    surface_variables,
    surfaces_of,
)

#: s this module's imports took (numpy, numba and the model's modules, unless the host had
#: imported them): the first instance of a process logs it with its start-up (base.load_compiled)
IMPORT_SECONDS = time.perf_counter() - _IMPORTS_STARTED

#: Longest plant state and held-input vector an FMU state holds: the modal arm's 2 n
#: (n = 6 + 2 MAX_MODES) or the one section's 16 and its rotors' speeds (MAX_ROTORS); the
#: modal arm's ``kernels.modal.modal_input_size(n)`` = 15 + n (not imported here: a
#: one-section plant loads nothing modal; the slave checks the size it gets) or INPUT_SIZE.
STATE_MAX = max(2 * (6 + 2 * MAX_MODES), 16 + MAX_ROTORS)
HELD_INPUTS_MAX = max(15 + 6 + 2 * MAX_MODES, INPUT_SIZE)
#: Each quantity's slice of the compiled output block (``kernels.outputs.OUTPUT_BLOCK``).
BLOCK = {
    quantity: slice(start, start + size)
    for (quantity, size), start in zip(
        OUTPUT_BLOCK, itertools.accumulate((size for _, size in OUTPUT_BLOCK), initial=0)
    )
}


class ACMSPlant(VectorSlave):
    description = (
        "Aerial continuum manipulation system: tilted-rotor multirotor with a tendon-driven "
        "continuum arm, coupled Euler-Lagrange model (Samadikhoshkho et al. 2021, corrected)"
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        p = ACMSParams()
        self.built = p
        n = p.rotors.count
        self.n_rotors = n
        table = {v.name: v for v in plant_variables(p)}
        self.p_refs = register_parameters(self, p)
        self.surface_vars = surface_variables(p)  # contact.surface<i>.*
        for v in self.surface_vars:
            self.register(v)
        self.vr_xi0 = self.register(table["initial.xi"])
        self.vr_xi_dot0 = self.register(table["initial.xi_dot"])
        self.method = table["integrator.method"]
        self.vr_method = self.register(self.method)
        self.vr_max_step, self.vr_rtol, self.vr_atol = (
            self.register(table[f"integrator.{k}"]) for k in ("max_step", "rtol", "atol")
        )
        # inputs, registered back to back: one vectorized check covers them all
        inputs = [table[k] for k in ("thrust", "tension", "force", "torque", "tip_force", "wind")]
        (self.vr_thrust, self.vr_tension, self.vr_force, self.vr_torque, self.vr_tip_force, self.vr_wind) = map(
            self.register, inputs
        )
        # outputs, registered in the order of the compiled output block (one assignment per step)
        first = self.n_values
        for quantity, size in OUTPUT_BLOCK:  # the table's sizes must be the block's
            name = OUTPUT_BLOCK_VARIABLES.get(quantity, quantity)
            if len(table[name].names) != size:
                raise RuntimeError(
                    f"output {name}: {len(table[name].names)} variables in the table, {size} in the block"
                )
            self.register(table[name])
        self.outputs = slice(first, self.n_values)
        self.vr_modes_u, self.vr_modes_u_dot = (self.register(table[k]) for k in ("arm.modes_u", "arm.modes_u_dot"))
        self.vr_tip_quaternion, self.vr_backbone = (
            self.register(table[k]) for k in ("arm.tip_quaternion", "arm.backbone")
        )
        # the tip's contact (kernels.contact.CONTACT_*: force, penetration, slip), back to back
        first_contact = self.n_values
        for name in CONTACT_OUTPUTS:
            self.register(table[name])
        self.vr_contact = slice(first_contact, self.n_values)
        self.vr_payload = self.register(table["payload"])  # not in the packed input block: the tip body's mass
        self.check_registered(table.values())
        # outputs computed when first read after a step: those that need a model evaluation
        # (specific force, energies) and the backbone's shape
        self.lazy_outputs = (
            (first + OUTPUT_BLOCK_DYNAMIC[0], first + OUTPUT_BLOCK_DYNAMIC[1], self._publish_dynamic),
            (self.vr_tip_quaternion.start, self.vr_backbone.stop, self._publish_shape),
        )
        self.lazy_stale = [False] * len(self.lazy_outputs)
        self._wants: dict[int, tuple] = {}  # id(index) -> (index, which lazy outputs it reads)
        self.inputs = slice(self.vr_thrust.start, self.vr_wind.stop)
        self.input_names = [name for v in inputs for name in v.names]
        self.plant: Plant | None = None
        self.inp = np.zeros(INPUT_SIZE)
        self._build(p, np.zeros(8), np.zeros(8), "auto", ())
        self._publish()
        self.startup_phase("model build at fmi2Instantiate")  # logged with the warm-up (load_compiled)

    # --- setup --------------------------------------------------------------------------
    def _build(self, params, xi0, xi_dot0, method, settings):
        """The model and plant of ``params``; xi0, xi_dot0: pose and mode 0 (8 each), the
        higher modes start at 0; ``method`` a label of integrator.method (auto resolved here)."""
        self.model = make_model(params)
        modal = self.model.modal
        settings = IntegratorSettings(default_method(modal) if method == "auto" else method, *settings)
        n = self.model.n_coordinates
        start, start_dot = np.zeros(n), np.zeros(n)
        start[:8], start_dot[:8] = xi0, xi_dot0
        self.plant = Plant(self.model, start, start_dot, settings)
        self.limits = (params.rotors.max_thrust, params.tendons.max_tension)
        self.n_coordinates = n
        self.state_size = self.plant.state.size
        if modal:  # the modal arm only (module docstring)
            from ..model.kernels.modal import MODAL_GROUND, modal_state_derivative, modal_tip

            self._modal_derivative, self._modal_tip = modal_state_derivative, modal_tip
            self._pose_constants = self.model.constants[MODAL_GROUND]  # one-section constants, same parameters
        #: the constants the input packing reads (the rotors'): the one-section model's
        self._pack_constants = self._pose_constants if modal else self.model.constants
        self.r[self.vr_modes_u] = 0.0
        self.r[self.vr_modes_u_dot] = 0.0
        self.r[self.vr_contact] = 0.0
        self.inp, _ = self._inputs()
        if self.inp.size > HELD_INPUTS_MAX:  # a layout change the FMU state would truncate
            raise RuntimeError(f"{self.inp.size} held inputs exceed HELD_INPUTS_MAX = {HELD_INPUTS_MAX}")

    def _surfaces(self) -> list[dict]:
        """The contact surfaces as set on the slots (``variables.surfaces_of``)."""
        return surfaces_of({n: self.r[self.vr[n]] for v in self.surface_vars for n in v.names})

    def initialize(self) -> None:
        params = read_parameters(self, self.p_refs, self.built)
        surfaces = self._surfaces()
        if surfaces:
            data = params.to_dict()
            data["contact"]["surfaces"] = surfaces
            params = ACMSParams.from_dict(data)
        r = self.r
        method = self.method.label(int(r[self.vr_method]))
        settings = tuple(float(r[vr]) for vr in (self.vr_max_step, self.vr_rtol, self.vr_atol))
        xi0, xi_dot0 = r[self.vr_xi0].copy(), r[self.vr_xi_dot0].copy()
        for name, v in (("initial.xi", xi0), ("initial.xi_dot", xi_dot0)):
            if not np.isfinite(v).all():
                raise ParameterError(f"{name} = {v.tolist()} is invalid: must be finite")
        if np.max(np.abs(xi0[:3])) > MAX_INITIAL_DISTANCE_M:
            raise ParameterError(
                f"initial.xi[1..3] = {xi0[:3].tolist()} is invalid: each coordinate must be within "
                f"+-{MAX_INITIAL_DISTANCE_M:.0e} m"
            )
        if np.max(np.abs(xi_dot0)) > MAX_INITIAL_RATE:
            raise ParameterError(
                f"initial.xi_dot = {xi_dot0.tolist()} is invalid: each rate must be within "
                f"+-{MAX_INITIAL_RATE:.0e} (m/s, rad/s)"
            )
        self._build(params, xi0, xi_dot0, method, settings)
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
        block = self.r[self.inputs]
        inp, bad = pack_inputs(block, act.D_ten, *self.limits, self._pack_constants)
        if bad:
            name, value = self.input_names[bad - 1], block[bad - 1]
            limit = {
                "thrust": f"[0, {self.limits[0]}]",
                "tension": f"[0, {self.limits[1]}]",
                "wind": f"finite and within +-{MAX_WIND_SPEED:g} m/s",
            }.get(name.split("[")[0], f"finite and within +-{MAX_EXTERNAL_LOAD:g}")
            return inp, f"input {name} = {value!r} is outside {limit}"
        if self.model.modal:  # the modal layout holds the tensions themselves
            n = self.n_rotors
            inp = act.input_vector(
                thrusts=block[:n],
                tensions=block[n : n + 3],
                force=block[n + 3 : n + 6],
                torque=block[n + 6 : n + 9],
                tip_force=block[n + 9 : n + 12],
            )
        return inp, None

    def _check_inputs(self) -> str | None:
        return self._inputs()[1]

    def _grasp(self) -> str | None:
        """The payload input applied to the model when it changed (``ACMSModel.grasp``); why
        not, if it cannot be."""
        mass = float(self.r[self.vr_payload])
        if mass == self.model.payload:
            return None
        try:
            self.plant.grasp(mass)
        except ParameterError as exc:
            return f"input payload: {exc}"
        return None

    def step(self, t: float, dt: float) -> str | None:
        inp, problem = self._inputs()
        problem = problem or self._grasp()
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
        specific force, the energies and the backbone's shape wait until they are read
        (:meth:`before_get`)."""
        y = self.plant.state
        if self.model.modal:
            self._publish_modal(y)
        else:
            self.r[self.outputs] = plant_output_block(y, self.inp, self.model.constants, False)
        if self.model.params.contact.surfaces:  # the contact at this state (zeros without surfaces, from _build)
            n = self.n_coordinates
            self.r[self.vr_contact] = self.model.contact(y[:n], y[n : 2 * n])[1]
        self.lazy_stale = [True] * len(self.lazy_outputs)

    def _publish_modal(self, y) -> None:
        """The modal arm's outputs: the pose's from the block of its pose and mode 0 (the
        kinematic part reads only those), the tip from the modal backbone, the higher modes."""
        n, model = self.n_coordinates, self.model
        xi, xi_dot = y[:n], y[n:]
        block = plant_output_block(
            np.concatenate([xi[:8], xi_dot[:8]]), np.zeros(INPUT_SIZE), self._pose_constants, False
        )
        block[BLOCK["tip_position"]], block[BLOCK["tip_velocity"]] = self._modal_tip(y, model.constants)
        self.r[self.outputs] = block
        self.r[self.vr_modes_u.start : self.vr_modes_u.start + n - 8] = xi[8:]  # the rest stays 0 (_build)
        self.r[self.vr_modes_u_dot.start : self.vr_modes_u_dot.start + n - 8] = xi_dot[8:]

    def _publish_dynamic(self) -> None:
        """Specific force and energies (a model evaluation)."""
        y = self.plant.state
        if not self.model.modal:
            self.r[self.outputs] = plant_output_block(y, self.inp, self.model.constants, True)
            return
        n = self.n_coordinates
        xi, xi_dot = y[:n], y[n:]
        acc = self._modal_derivative(y, self.inp, self.model.constants)[n : n + 3]
        gravity = self.model.params.environment.gravity
        R = rotation_matrix(*xi[3:6])
        kinetic, potential = self.model.energy(xi, xi_dot)
        out = self.r[self.outputs]
        out[BLOCK["specific_force"]] = R.T @ (acc + np.array([0.0, 0.0, gravity]))  # R^T (a + g e3)
        out[BLOCK["energy"]] = kinetic + potential
        out[BLOCK["kinetic_energy"]] = kinetic
        out[BLOCK["potential_energy"]] = potential

    def _publish_shape(self) -> None:
        """Tip orientation and backbone points (world) from the model's arm geometry."""
        xi = self.plant.xi
        length = self.model.params.arm.length
        self.r[self.vr_tip_quaternion] = rotation_quaternion(np.ascontiguousarray(self.model.tip_frame(xi)))
        self.r[self.vr_backbone] = self.model.arm_points(xi, [f * length for f in BACKBONE_FRACTIONS]).ravel()

    def before_get(self, index) -> None:
        if not any(self.lazy_stale):
            return
        if isinstance(index, slice):
            wanted = tuple(index.start < hi and index.stop > lo for lo, hi, _ in self.lazy_outputs)
        else:  # an array of references (see VectorSlave._index); the same few every step
            known = self._wants.get(id(index))
            if known is not None and known[0] is index:
                wanted = known[1]
            else:
                wanted = tuple(any(lo <= v < hi for v in index) for lo, hi, _ in self.lazy_outputs)
                if len(self._wants) < 256:
                    self._wants[id(index)] = (index, wanted)  # keeps index alive: its id stays unique
        for i, (_, _, publish) in enumerate(self.lazy_outputs):
            if wanted[i] and self.lazy_stale[i]:
                publish()
                self.lazy_stale[i] = False

    def direct_gets(self) -> np.ndarray:
        """The FMI 2.0 layer reads every Real output itself but those computed when read."""
        gets = self.direct_reals(DIRECT_YES)
        for lo, hi, _ in self.lazy_outputs:
            gets[lo:hi] = DIRECT_NO
        return gets

    # --- state --------------------------------------------------------------------------
    def state_arrays(self):
        """The plant's state and held inputs, zero-padded to the longest (MAX_MODES): an
        instance takes a state of any mode count (restoring rebuilds the model from the
        state's parameters first, VectorSlave._apply_state)."""
        y, t, h = self.plant.snapshot()
        held = np.zeros(HELD_INPUTS_MAX)
        held[: self.inp.size] = self.inp
        state = np.zeros(STATE_MAX)
        state[: y.size] = y
        return {"y": state, "t": np.array([t, h]), "inp": held, "payload": np.array([self.model.payload])}

    def restore_arrays(self, a):
        self.plant.restore((a["y"][: self.state_size], a["t"][0], a["t"][1]))
        self.inp = a["inp"][: self.inp.size].copy()
        if "payload" in a and float(a["payload"][0]) != self.model.payload:  # (checked when it was grasped)
            self.plant.grasp(float(a["payload"][0]))
        self._publish()
