"""The built-in closed loop compiled: reference, controller and plant stepped inside one
numba function that records into a preallocated array.

It is the loop of :func:`acms_fmu.sim.simulate.run_python_loop` (same ordering: at t_k the
reference is evaluated, the controller reads the state at t_k, the plant integrates to
t_k+1 with the commands held) without the Python between the kernels, so ``acms
simulate`` and every campaign run use it for the built-in controller and trajectories;
the Python loop stays for controllers and trajectories it does not know.

The loop runs in chunks of steps (state, adaptation estimate and integrator memory carried
in arrays between chunks), so a long run shows progress and stops on Ctrl-C between two
chunks; the chunk length does not change the result.

Numba's on-disk cache is checked per source file: a cached loop compiled against an older
``kernels.py`` or ``trajectories.py`` would be stale. :func:`_flush_stale_cache` keeps
a hash of their sources beside the cache and clears this module's cache when it changes.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..control.trajectories import COMPILED_CODES, reference_rows
from ..model import kernels
from ..model.compiled_cache import flush_when_changed
from ..model.plant import bent_too_far
from .report import raw_columns, raw_layout
from ..model.kernels import adapt_estimate, all_finite, arm_section, asmc_command, dopri5_advance, pack_inputs, \
    rk4_advance

METHOD_CODES = {"rk4": 0, "dopri5": 1}

#: what a chunk returns besides the rows: still running (or done), or why it stopped
RUNNING, NON_FINITE, BENT_TOO_FAR, TOO_MANY_SUBSTEPS, NON_FINITE_COMMAND = 0, 1, 2, 3, 4

#: steps per compiled call: about 50 ms of wall time for the helix (progress, Ctrl-C)
CHUNK_STEPS = 2000


@njit(cache=True)
def control_step(k, k0, dt, y, delta, rows, count, kind, prm, gains, adaptation, controller, layout, ref):
    """Step k's reference, ASMC command and record (every column of the row but the tip's),
    then the adaptation of delta (in place). The controller's model has one section: it reads
    xi = y[0:8], xi_dot = y[n:n+8] of the state y (2 n; a modal plant's pose and mode 0).
    Returns (thrusts, tensions, row)."""
    o_t, o_xi, o_xi_dot, o_tip, o_xi_d, o_thrust, o_tension, o_delta, o_saturated, o_clipped = layout
    sliding_gains, k_pi, delta_max = gains
    model, rotors, tendons = controller
    n = y.size // 2
    t = k * dt
    reference_rows(kind, prm, t, ref)
    xi = y[0:8].copy()
    xi_dot = y[n:n + 8].copy()
    # eqs. 36-39 and the allocation (kernels.asmc_command, its argument order)
    u, delivered, e, S, thrusts, feasible, shortfall, tensions, clipped = asmc_command(
        xi, xi_dot, ref[0], ref[1], ref[2], sliding_gains, delta, model, rotors, tendons)
    row = rows[k - k0]
    row[o_t] = t
    row[o_xi:o_xi + 8] = xi
    row[o_xi_dot:o_xi_dot + 8] = xi_dot
    row[o_xi_d:o_xi_d + 8] = ref[0]
    row[o_thrust:o_thrust + thrusts.size] = thrusts
    row[o_tension:o_tension + 3] = tensions
    row[o_delta:o_delta + 8] = delta
    row[o_saturated] = 0.0 if feasible else 1.0
    row[o_clipped] = 1.0 if clipped else 0.0
    count[0] += 1
    if adaptation:
        delta[:] = adapt_estimate(delta, k_pi, S, dt, not feasible, clipped, delta_max)
    return thrusts, tensions, row


@njit(cache=True)
def run_chunk(k0, k1, steps, dt, y, delta, h, rejected, rows, count, kind, prm, gains, adaptation, controller, plant_model,
              A, D_ten, method, max_step, rtol, atol, max_substeps, bending_limit, arm, layout):
    """Steps k0 .. k1-1 of the closed loop (k = steps is the last, recorded and not
    integrated). Records each step's raw row (report.raw_columns) into rows[k - k0] and
    counts it in count[0]; y (16,), delta (8,) and h (1,: dopri5's step suggestion) are
    updated in place. Returns RUNNING, or the code of the check that stopped the run (the
    state is then the last one accepted, the refused one in rejected (16,)). A failing integrator (dopri5's ValueError)
    propagates with count[0] telling the rows recorded.

    gains = ((lam, kp, kv), k_pi, delta_max); controller = asmc_command's (model, rotors,
    tendons) constants; arm = (length, base_offset) in m; layout = the row's offsets
    (tuple(report.raw_layout(n)): t, xi, xi_dot, tip, xi_d, thrust, tension, delta, flags).
    """
    o_tip = layout[3]
    n = A.shape[1]
    ref = np.empty((3, 8))
    block = np.zeros(n + 12)  # thrusts, tensions, world force, torque, tip force
    for k in range(k0, k1):
        thrusts, tensions, row = control_step(k, k0, dt, y, delta, rows, count, kind, prm, gains, adaptation,
                                              controller, layout, ref)
        p = arm_section(y[6], y[7], 1.0, arm[0], arm[1])[0]
        R = kernels._euler(y, y[8:16])[0]
        for i in range(3):
            row[o_tip + i] = y[i] + R[i, 0] * p[0] + R[i, 1] * p[1] + R[i, 2] * p[2]
        if k == steps:
            break
        # the held inputs (as the plant FMU packs its input block; no external loads)
        block[0:n] = thrusts
        block[n:n + 3] = tensions
        inp, bad = pack_inputs(block, A, D_ten, math.inf, math.inf)
        if bad:
            return NON_FINITE_COMMAND
        if dt / max_step > max_substeps:
            return TOO_MANY_SUBSTEPS
        if method == 0:
            y_new = rk4_advance(y, inp, dt, max_step, plant_model)
            h_new = h[0]
        else:
            y_new, h_new, _ = dopri5_advance(y, inp, dt, max_step, rtol, atol, h[0], max_substeps, plant_model)
        if not all_finite(y_new):
            rejected[:] = y_new
            return NON_FINITE
        if math.hypot(y_new[6], y_new[7]) > bending_limit:  # Plant.bending_limit: far past the end stop
            rejected[:] = y_new
            return BENT_TOO_FAR
        y[:] = y_new
        h[0] = h_new
    return RUNNING


def supports(scenario) -> bool:
    """Whether the compiled loop runs this scenario: the built-in controller and a trajectory
    kind it knows (a user's controller or trajectory class runs in the Python loop)."""
    return (not scenario.controller_class and not scenario.trajectory_class
            and scenario.make_trajectory().code in COMPILED_CODES)


def trajectory_parameters(scenario) -> tuple[int, np.ndarray]:
    """(code, flattened fields) of the scenario's trajectory, defaults filled in."""
    traj = scenario.make_trajectory()
    return traj.code, traj.flat


class CompiledLoop:
    """One scenario's closed loop, ready to step in chunks (:meth:`advance`)."""

    def __init__(self, scenario, plant, controller):
        """plant: a :class:`~acms_fmu.model.plant.Plant` at the initial state; controller:
        the :class:`~acms_fmu.control.asmc.AdaptiveSlidingModeController` (its gains, model
        and allocation are used; its state is not)."""
        from ..model.actuation import Actuation

        self.dt, self.steps = float(scenario.step), int(scenario.steps)
        self.kind, self.prm = trajectory_parameters(scenario)
        c = controller
        self.gains = ((c.lam, c.kp, c.kv), c.k_pi, c.delta_max)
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
        self._bending = plant.bending  # of a refused state, for the failure's message
        common = (self.steps, self.dt, self.y, self.delta)
        controls = (self.kind, self.prm, self.gains, self.adaptation, self.controller_args, self.plant_model, self.A)
        if plant.model.modal:  # its own compiled loop, imported only for it (issue #10's cold start)
            from . import modal_loop

            tail = (modal_loop.METHOD_CODES[s.method], self.max_step, self.max_substeps, self.bending_limit,
                    self.layout, len(raw_columns(self.A.shape[1])))
            self._run = lambda k0, k1, rows: modal_loop.run_modal_chunk(
                k0, k1, *common, self.rejected, rows, self.count, *controls, *tail)
        else:
            arm = plant.model.params.arm
            h = np.zeros(1)  # dopri5's step suggestion, carried between chunks
            tail = (np.ascontiguousarray(act.D_ten), METHOD_CODES[s.method], self.max_step, float(s.rtol),
                    float(s.atol), self.max_substeps, self.bending_limit, (float(arm.length), float(arm.base_offset)),
                    self.layout)
            self._run = lambda k0, k1, rows: run_chunk(k0, k1, *common, h, self.rejected, rows, self.count,
                                                       *controls, *tail)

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

    def failure(self, code: int) -> str:
        """The reason of a stop code, worded as the Plant's IntegrationError."""
        t = self.time()
        if code == TOO_MANY_SUBSTEPS:
            return (f"a step of {self.dt!r} s at internal steps of at most {self.max_step!r} s needs more than "
                    f"integrator.max_substeps = {self.max_substeps} of them: shorten the step or lengthen "
                    f"integrator.max_step")
        if code == BENT_TOO_FAR:
            return bent_too_far(self._bending(self.rejected), t + self.dt, self.max_bending)
        if code == NON_FINITE_COMMAND:
            return f"the controller commanded a non-finite thrust or tension at t = {t:.6f} s"
        return f"state became non-finite at t = {t:.6f} s"


def _flush_stale_cache() -> None:
    """The compiled loop links in the kernels and the trajectories' formulas."""
    from ..control import trajectories

    flush_when_changed([control_step, run_chunk], [kernels, trajectories], "closed_loop")


_flush_stale_cache()
