"""The built-in closed loop compiled: reference, controller and plant stepped inside one
numba function that records into a preallocated array.

It is the loop of ``acms_fmu.sim.simulate._python_loop`` (same ordering: at t_k the
reference is evaluated, the controller reads the state at t_k, the plant integrates to
t_k+1 with the commands held) without the Python between the kernels, so ``acms
simulate`` and every campaign run use it for the built-in controller and trajectories;
the Python loop stays for controllers and trajectories it does not know.

The loop runs in chunks of steps (state, adaptation estimate and integrator memory carried
in arrays between chunks), so a long run shows progress and stops on Ctrl-C between two
chunks; the chunk length does not change the result.

Numba's on-disk cache is checked per source file: a cached loop compiled against an older
kernels, ``stops.py``, ``control_step.py`` or ``trajectories.py`` would be stale. ``_flush_stale_cache`` keeps
a hash of their sources beside the cache and clears this module's cache when it changes.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..control.trajectories import COMPILED_CODES
from ..model import kernels, stops
from ..model.compiled_cache import flush_when_changed
from ..model.integrators import INTEGRATORS
from ..model.kernels.attitude import euler_frames
from ..model.kernels.forces import pack_inputs
from ..model.kernels.section import arm_section
from ..model.kernels.step import plant_step
from ..model.stops import Stop, refusal
from .control_step import control_step, kept_step
from .report import raw_columns, raw_layout

#: a chunk's code while the run goes on (simulate.py's name for Stop.STEPPED)
RUNNING = Stop.STEPPED

#: steps per compiled call: about 50 ms of wall time for the helix (progress, Ctrl-C)
CHUNK_STEPS = 2000


@njit(cache=True)
def run_chunk(
    k0,
    k1,
    steps,
    dt,
    y,
    delta,
    h,
    rejected,
    rows,
    count,
    kind,
    prm,
    gains,
    adaptation,
    controller,
    plant_model,
    A,
    D_ten,
    method,
    max_step,
    rtol,
    atol,
    max_substeps,
    bending_limit,
    arm,
    layout,
    wind,
):
    """Steps k0 .. k1-1 of the closed loop (k = steps is the last, recorded and not
    integrated). Records each step's raw row (report.raw_columns) into rows[k - k0] and
    counts it in count[0]; y (16,), delta (8,) and h (1,: dopri5's step suggestion) are
    updated in place. Each step is ``kernels.step.plant_step`` (method: ``INTEGRATORS.index``).
    Returns Stop.STEPPED, or the stops.Stop that ended the run (the state is then the last
    one accepted, the refused one in rejected (16,)). A failing integrator (dopri5's
    ValueError) propagates with count[0] telling the rows recorded.

    gains = ((lam, kp, kv, stiffness_at_reference), k_pi, delta_max); controller = asmc_command's (model, rotors,
    tendons) constants; arm = (length, base_offset) in m; layout = the row's offsets
    (tuple(report.raw_layout(n)): t, xi, xi_dot, tip, xi_d, thrust, tension, delta, flags);
    wind[k - k0] the wind velocity (m/s, world) held over step k.
    """
    o_tip = layout[3]
    n = A.shape[1]
    ref = np.empty((3, 8))
    block = np.zeros(n + 15)  # thrusts, tensions, world force, torque, tip force, wind
    for k in range(k0, k1):
        # the controller reads [xi, xi_dot] (the rotors' speeds, with a lag, follow them)
        thrusts, tensions, row = control_step(
            k, k0, dt, y[0:16], delta, rows, count, kind, prm, gains, adaptation, controller, layout, ref
        )
        p = arm_section(y[6], y[7], 1.0, arm[0], arm[1])[0]
        R = euler_frames(y, y[8:16])[0]
        for i in range(3):
            row[o_tip + i] = y[i] + R[i, 0] * p[0] + R[i, 1] * p[1] + R[i, 2] * p[2]
        if k == steps:
            break
        # the held inputs (as the plant FMU packs its input block; no external loads)
        block[0:n] = thrusts
        block[n : n + 3] = tensions
        block[n + 12 : n + 15] = wind[k - k0]
        inp, bad = pack_inputs(block, D_ten, math.inf, math.inf, plant_model)
        if bad:
            return Stop.NON_FINITE_COMMAND
        code, y_new, h_new = plant_step(
            y, inp, dt, max_step, method, rtol, atol, h[0], max_substeps, bending_limit, plant_model
        )
        if not kept_step(code, y_new, h_new, y, h, rejected):
            return code
    return Stop.STEPPED


def supports(scenario) -> bool:
    """Whether the compiled loop runs this scenario: the built-in controller and a trajectory
    kind it knows (a user's controller or trajectory class runs in the Python loop)."""
    return (
        not scenario.controller_class
        and not scenario.trajectory_class
        and scenario.make_trajectory().code in COMPILED_CODES
    )


def trajectory_parameters(scenario) -> tuple[int, np.ndarray]:
    """(code, flattened fields) of the scenario's trajectory, defaults filled in."""
    traj = scenario.make_trajectory()
    return traj.code, traj.flat


class CompiledLoop:
    """One scenario's closed loop, ready to step in chunks (:meth:`advance`)."""

    def __init__(self, scenario, plant, controller):
        """plant: a :class:`~acms_fmu.model.plant.Plant` at the initial state; controller:
        the :class:`~acms_fmu.control.asmc.AdaptiveSlidingModeController` (its gains, model
        and allocation are used; its state is not). The wind of the scenario's ``wind``
        (``acms_fmu.model.wind``) is held over each step."""
        from ..model.actuation import Actuation

        self.dt, self.steps = float(scenario.step), int(scenario.steps)
        self.kind, self.prm = trajectory_parameters(scenario)
        c = controller
        self.gains = (c._gains, c.k_pi, c.delta_max)
        self.adaptation = bool(c.gains.adaptation)
        self.controller_args = (c.model.constants, c.rotors.constants, c.tendons.constants)
        act = Actuation(plant.model.params)
        self.A = np.ascontiguousarray(act.A)
        s = plant.integrator
        self.max_step, self.max_substeps = float(plant.max_step), int(s.max_substeps)
        self.max_bending = float(plant.model.params.arm.max_bending)
        self.bending_limit = float(plant.bending_limit)
        self.plant_model = plant.model.constants
        self.y = plant.state
        self.delta = c.delta.copy()
        self.rejected = np.zeros_like(self.y)
        self.count = np.zeros(1, dtype=np.int64)
        self.layout = tuple(raw_layout(self.A.shape[1]))
        self.k = 0  # next step
        self.wind = scenario.wind_field(self.dt).steps  # wind(k0, k1): (k1 - k0, 3) m/s
        self._bending = plant.bending  # of a refused state, for the failure's message
        common = (self.steps, self.dt, self.y, self.delta)
        method = INTEGRATORS.index(s.method)
        controls = (self.kind, self.prm, self.gains, self.adaptation, self.controller_args, self.plant_model, self.A)
        h = np.zeros(1)  # carried between chunks: dopri5's step suggestion, genalpha's Newton contraction
        if plant.model.modal:  # its own compiled loop, imported only for it (issue #10's cold start)
            from . import modal_loop

            tail = (
                method,
                (float(s.rho_inf), float(s.newton_tol)),
                self.max_step,
                self.max_substeps,
                self.bending_limit,
                self.layout,
                len(raw_columns(self.A.shape[1])),
            )
            self._run = lambda k0, k1, rows: modal_loop.run_modal_chunk(
                k0, k1, *common, h, self.rejected, rows, self.count, *controls, *tail
            )
        else:
            arm = plant.model.params.arm
            tail = (
                np.ascontiguousarray(act.D_ten),
                method,
                self.max_step,
                float(s.rtol),
                float(s.atol),
                self.max_substeps,
                self.bending_limit,
                (float(arm.length), float(arm.base_offset)),
                self.layout,
            )
            self._run = lambda k0, k1, rows: run_chunk(
                k0, k1, *common, h, self.rejected, rows, self.count, *controls, *tail, self.wind(k0, k1)
            )

    @property
    def done(self) -> bool:
        return self.k > self.steps

    def advance(self, rows: np.ndarray, max_steps: int) -> int:
        """Run up to max_steps steps into rows (at least that many rows of raw_columns);
        returns a stop code (RUNNING or why the run stopped). Rows recorded: ``self.count``
        grows by them (also when the integrator raises)."""
        k1 = min(self.k + max_steps, self.steps + 1)
        code = self._run(self.k, k1, rows)
        self.k = k1
        return code

    def time(self) -> float:
        return (self.count[0] - 1) * self.dt if self.count[0] else 0.0

    def failure(self, code: Stop) -> str:
        """The reason of a stop code, worded as the Plant's IntegrationError."""
        return refusal(
            code, self.time(), self.dt, self.max_step, self.max_substeps, self._bending(self.rejected), self.max_bending
        )


def _flush_stale_cache() -> None:
    """The compiled loop links in the kernels (with the stop codes), the control step (with
    the controller's kernels) and the trajectories' formulas."""
    from ..control import allocation_kernels, asmc_kernels, trajectories
    from . import control_step as control

    flush_when_changed(
        [run_chunk], [*kernels.MODULES, stops, asmc_kernels, allocation_kernels, control, trajectories], "closed_loop"
    )


_flush_stale_cache()
