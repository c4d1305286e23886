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

from .._kernels import plant_outputs
from ..dynamics import ACMSModel
from ..integrators import INTEGRATORS, IntegrationError
from ..kinematics import angles_from_bending
from ..params import ACMSParams, ParameterError
from ..plant import IntegratorSettings, Plant
from .base import InputCheck, VectorSlave
from .parameters import read_parameters, register_parameters

XI_UNITS = ("m", "m", "m", "rad", "rad", "rad", "rad", "rad")
XI_DOT_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s", "rad/s", "rad/s")
XI_NAMES = ("x", "y", "z", "roll", "pitch", "yaw", "ux", "uy")


class ACMSPlant(VectorSlave):
    author = "acms-fmu"
    description = ("Aerial continuum manipulation system: tilted-rotor multirotor with a tendon-driven "
                   "continuum arm, coupled Euler-Lagrange model (Samadikhoshkho et al. 2021, corrected)")
    version = "0.1.0"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        from pythonfmu import DefaultExperiment
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.01)
        p = ACMSParams()
        self.built = p
        n = p.rotors.count
        self.n_rotors = n
        self.p_refs = register_parameters(self, p)
        self.vr_xi0 = self.reals("initial.xi", [0.0] * 8, "parameter", "fixed", units=XI_UNITS,
                                 descriptions=[f"initial {n}" for n in XI_NAMES])
        self.vr_xid0 = self.reals("initial.xi_dot", [0.0] * 8, "parameter", "fixed", units=XI_DOT_UNITS,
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
        out = lambda name, unit, desc, n=1: (self.reals(name, [0.0] * n, "output", None, unit, desc) if n > 1
                                             else self.real(name, 0.0, "output", None, unit, desc))
        self.vr_pos = out("position", "m", "UAV position, world ENU", 3)
        self.vr_euler = out("euler", "rad", "roll, pitch, yaw (R = Rz Ry Rx)", 3)
        self.vr_quat = out("quaternion", "1", "attitude quaternion w, x, y, z (body FLU to world ENU)", 4)
        self.vr_vel = out("velocity", "m/s", "UAV velocity, world", 3)
        self.vr_rate = out("body_rate", "rad/s", "UAV angular rate, body FLU (gyroscope)", 3)
        self.vr_xi = self.reals("xi", [0.0] * 8, "output", units=XI_UNITS,
                                descriptions=[f"generalized coordinate {n}" for n in XI_NAMES])
        self.vr_xid = self.reals("xi_dot", [0.0] * 8, "output", units=XI_DOT_UNITS,
                                 descriptions=[f"generalized velocity {n}_dot" for n in XI_NAMES])
        self.vr_q1 = out("arm.q1", "rad", "arm bending angle theta")
        self.vr_q2 = out("arm.q2", "rad", "arm bending direction phi from X_q (0 when straight)")
        self.vr_tip = out("arm.tip_position", "m", "arm tip position, world", 3)
        self.vr_tipv = out("arm.tip_velocity", "m/s", "arm tip velocity, world", 3)
        self.vr_sf = out("imu.specific_force", "m/s2", "specific force at the UAV centre of mass, body FLU", 3)
        self.vr_energy = out("energy", "J", "total energy (kinetic + gravity + bending)")
        self.vr_kinetic = out("kinetic_energy", "J", "kinetic energy")
        self.vr_potential = out("potential_energy", "J", "potential energy")
        self.plant: Plant | None = None
        self.inp = np.zeros(20)
        self._build(p, np.zeros(8), np.zeros(8), IntegratorSettings())
        self._publish()

    # --- setup --------------------------------------------------------------------------
    def _build(self, params, xi0, xid0, settings):
        self.model = ACMSModel(params)
        self.plant = Plant(self.model, xi0, xid0, settings)
        inf = math.inf
        self.check = InputCheck([("thrust", self.vr_thrust, 0.0, params.rotors.max_thrust),
                                 ("tension", self.vr_tension, 0.0, params.tendons.max_tension),
                                 ("force", self.vr_force, -inf, inf), ("torque", self.vr_torque, -inf, inf),
                                 ("tip_force", self.vr_tip_force, -inf, inf)])
        self.inp = self._inputs()

    def initialize(self) -> None:
        params = read_parameters(self, self.p_refs, self.built)
        method = int(self.r[self.vr_method])
        if method not in (0, 1):
            raise ParameterError(f"integrator.method = {method} is invalid: must be 0 (rk4) or 1 (dopri5)")
        r = self.r
        settings = IntegratorSettings(INTEGRATORS[method], float(r[self.vr_max_step]), float(r[self.vr_rtol]),
                                      float(r[self.vr_atol]))
        xi0, xid0 = r[self.vr_xi0].copy(), r[self.vr_xid0].copy()
        for name, v in (("initial.xi", xi0), ("initial.xi_dot", xid0)):
            if not np.isfinite(v).all():
                raise ParameterError(f"{name} = {v.tolist()} is invalid: must be finite")
        self._build(params, xi0, xid0, settings)
        problem = self._check_inputs()
        if problem:
            raise ParameterError(f"start values of the inputs: {problem}")
        self.plant.time = self.time
        self._publish()

    # --- stepping -----------------------------------------------------------------------
    def _check_inputs(self) -> str | None:
        return self.check(self.r)

    def _inputs(self) -> np.ndarray:
        """The held input vector (layout of ``_kernels.input_forces``) from the input values."""
        r, act = self.r, self.plant.actuation
        inp = np.zeros(20)
        inp[0:3] = r[self.vr_force]
        inp[6:8] = act.D_ten @ r[self.vr_tension]
        inp[8:14] = act.A @ r[self.vr_thrust]
        inp[14:17] = r[self.vr_torque]
        inp[17:20] = r[self.vr_tip_force]
        return inp

    def step(self, t: float, dt: float) -> str | None:
        problem = self._check_inputs()
        if problem:
            return problem
        inp = self._inputs()
        try:
            self.plant.step_inputs(dt, inp)
        except IntegrationError as exc:
            return str(exc)
        self.inp = inp
        self._publish()
        return None

    def _publish(self) -> None:
        """Write every output from the plant's state (one compiled call)."""
        y = self.plant.state
        o = plant_outputs(y, self.inp, *self.model.data)
        r = self.r
        xi, xid = y[0:8], y[8:16]
        r[self.vr_xi] = xi
        r[self.vr_xid] = xid
        r[self.vr_pos] = xi[0:3]
        r[self.vr_euler] = xi[3:6]
        r[self.vr_vel] = xid[0:3]
        r[self.vr_rate] = o[10:13]
        r[self.vr_quat] = o[13:17]
        r[self.vr_tip] = o[17:20]
        r[self.vr_tipv] = o[20:23]
        r[self.vr_sf] = o[23:26]
        q1, q2, _, _ = angles_from_bending(xi[6], xi[7])
        r[self.vr_q1], r[self.vr_q2] = q1, q2
        r[self.vr_kinetic], r[self.vr_potential], r[self.vr_energy] = o[8], o[9], o[8] + o[9]

    # --- state --------------------------------------------------------------------------
    def state_arrays(self):
        y, t, h = self.plant.snapshot()
        return {"y": y, "t": np.array([t, h]), "inp": self.inp.copy()}

    def restore_arrays(self, a):
        self.plant.restore((a["y"], a["t"][0], a["t"][1]))
        self.inp = a["inp"].copy()
