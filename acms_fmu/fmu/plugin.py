"""A user's controller class (acms_fmu.control.interfaces) as an FMI 2.0 co-simulation slave.

``acms build-controller-fmu package.module:Class --out my.fmu`` bundles the class's module
file into the FMU's resources and makes a slave of this class around it. The FMU has the
controller interface (``variables.CONTROLLER_INPUTS``, ``CONTROLLER_OUTPUTS`` and the
optional outputs, declared as ACMSController's, so that either FMU can take the other's
place in a system) and the nominal physical parameters ``nominal.<section>.<name>`` the
class is built from.

Timing, as ACMSController's: the outputs are a direct feedthrough of the inputs. The
first read after inputs are set calls ``update`` with them (dt = the last communication
step, 0.01 s before the first); ``doStep`` keeps that update as the step's (calling it
again from the state before the step if the inputs changed since, or the step is not the
dt assumed), so the controller's state advances exactly once per step, with the inputs
the step was given. The controller's state is a Python object: this FMU cannot get, set
or serialize its FMU state.

A class that takes measurements (its ``measures``, :data:`~acms_fmu.control.interfaces.MEASUREMENTS`)
has them as inputs after the interface's, named as the plant's outputs (``contact.force[1..3]``:
the master connects them, ``cosim.system.use_controller_fmu``).

The class's code runs under a watchdog (:mod:`acms_fmu.control.watchdog`; the parameter
``time_limit``, s, which the master sets from the scenario's ``controller.time_limit``):
pythonfmu calls the slave in the host's thread, and a host blocked in fmi2DoStep cannot
do anything, so the user's code runs in a worker thread and an update that raises or
does not return in time refuses the step (fmi2Discard, the outputs NaN). The refusal is
logged through the FMI logger with the user's exception type and message on its first
line and the traceback on the lines after: the master (acms_fmu.cosim.master) puts the
first line in the run's reason and the rest in its metrics.
"""

from __future__ import annotations

import copy
import importlib
import importlib.util
import math
import os
import sys

import numpy as np
from pythonfmu.enums import Fmi2Status

from ..control.interfaces import make_controller, measurements
from ..control.watchdog import DEFAULT_TIME_LIMIT_S, UserCodeError, Watchdog
from ..model.kernels.linalg import all_finite
from ..model.params import ACMSParams
from .base import FeedthroughSlave
from .parameters import read_parameters, register_parameters
from .variables import (
    CONTROLLER_INPUTS,
    CONTROLLER_OPTIONAL_OUTPUTS,
    CONTROLLER_OUTPUTS,
    controller_variables,
    measurement_variables,
    plugin_controller_variables,
)

#: The communication step assumed for the first update, before any doStep (s).
FIRST_STEP = 0.01


class PluginController(FeedthroughSlave):
    """Base of the slaves :func:`controller_slave` makes; ``controller_class``, ``spec``
    and ``options`` (the class's keyword options) are set on the subclass."""

    description = "A user's controller of the ACMS (acms_fmu.control.interfaces), built by acms build-controller-fmu"
    controller_class = None
    spec = ""
    options: dict = {}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        p = ACMSParams()
        self.built = p
        self.p_refs = register_parameters(self, p, prefix="nominal.", arm_shape=False)
        table = {v.name: v for v in controller_variables(p)}
        first = self.n_values
        for name in CONTROLLER_INPUTS:  # back to back: [xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot]
            self.register(table[name])
        # then the measurements the class takes (interfaces.MEASUREMENTS: contact.force[1..3])
        self.measured = []  # (update() keyword, slice of the input block, FMU variable)
        variables = measurement_variables()
        for keyword in measurements(type(self).controller_class):
            start = self.n_values - first
            var = variables[keyword]
            self.register(var)
            self.measured.append((keyword, slice(start, self.n_values - first), var))
        self.inputs = slice(first, self.n_values)
        first = self.n_values
        for name in CONTROLLER_OUTPUTS + CONTROLLER_OPTIONAL_OUTPUTS:  # thrust, tension, delta, flags
            self.register(table[name])
        self.outputs = slice(first, self.n_values)
        (time_limit,) = plugin_controller_variables()
        self.vr_time_limit = self.register(time_limit)
        self.h = FIRST_STEP
        self._build(p, DEFAULT_TIME_LIMIT_S)

    def _build(self, nominal: ACMSParams, time_limit: float) -> None:
        watchdog = Watchdog(time_limit, "time_limit (controller.time_limit)")
        self.ctrl = make_controller(type(self).controller_class, nominal, dict(type(self).options), self.spec, watchdog)
        self.before = None  # the controller before this step's update (None: not updated yet)
        self.used = None  # (inputs, dt) of that update
        self.problem: str | None = None
        self.dirty = True

    def initialize(self) -> None:
        self._build(read_parameters(self, self.p_refs, self.built), float(self.r[self.vr_time_limit]))
        cls = type(self).controller_class
        runtime = sys.modules.get("acms_fmu")
        self.log(
            f"{self.instance_name}: {self.spec} from {sys.modules[cls.__module__].__file__} (its acms_fmu: "
            f"{os.path.dirname(runtime.__file__) if runtime else 'not imported'})",
            Fmi2Status.ok,
        )
        self.load_compiled(self.ctrl.warm_up, f"{self.spec}'s compiled code")

    def _refresh(self) -> str | None:
        """This step's update for the current inputs and dt (from the state before the step
        when it was updated already); outputs NaN and ``self.problem`` set when refused."""
        self.dirty = False
        v = self.r[self.inputs].copy()
        if self.used is not None and self.used[1] == self.h and np.array_equal(self.used[0], v):
            return self.problem
        if self.before is None:
            self.before = copy.deepcopy(self.ctrl)
        else:
            self.ctrl = copy.deepcopy(self.before)
        self.used = (v, self.h)
        self.problem = self._command(v)
        if self.problem:
            self.r[self.outputs] = math.nan
        return self.problem

    def _command(self, v) -> str | None:
        problem = self.input_problem(v[:40], CONTROLLER_INPUTS)
        if problem:
            return problem
        measured = {}
        for keyword, part, var in self.measured:
            if not np.isfinite(v[part]).all():
                return f"input {var.name} has a non-finite value {v[part].tolist()}"
            measured[keyword] = v[part].copy()
        try:
            out = self.ctrl.update(v[0:8], v[8:16], v[16:24], v[24:32], v[32:40], self.h, **measured)
        except UserCodeError as exc:  # raised or did not return in time: the reason, then the user's traceback
            return f"{exc}\n{exc.traceback}".rstrip()
        except Exception as exc:  # noqa: BLE001 - a result refused (interfaces.CheckedController names it)
            return str(exc)
        values = np.concatenate(
            [out.thrusts, out.tensions, out.delta, [float(out.thrust_saturated), float(out.tension_clipped)]]
        )
        if not all_finite(values):
            return f"{self.spec}: the commands for these inputs are not finite"
        self.r[self.outputs] = values
        return None

    def step(self, t: float, dt: float) -> str | None:
        self.h = dt
        if self.dirty or self.used is None or self.used[1] != dt:
            self._refresh()
        if self.problem:
            return self.problem
        self.before, self.used = None, None  # the update stands: the next step starts from here
        self.dirty = True
        return None


def controller_slave(
    name: str, entry_file: str, module_file: str, qualname: str, spec: str, options: dict | None = None
) -> type:
    """The slave class ``name`` around ``qualname`` of the bundled module ``module_file``
    (relative to the FMU's resources, where the entry script ``entry_file`` is), built with
    the keyword ``options``."""
    _runtime_as_acms_fmu()
    path = os.path.join(os.path.dirname(os.path.realpath(entry_file)), module_file)
    # keyed by the entry script's name (model and build key): stable over extractions of one
    # FMU, distinct between FMUs of one class built with other sources or options
    entry = os.path.splitext(os.path.basename(entry_file))[0]
    module_name = f"{entry}_{os.path.splitext(os.path.basename(module_file))[0]}"
    module = sys.modules.get(module_name)
    if module is None or getattr(module, "__file__", None) != path:
        loader_spec = importlib.util.spec_from_file_location(module_name, path)
        module = importlib.util.module_from_spec(loader_spec)
        sys.modules[module_name] = module
        loader_spec.loader.exec_module(module)
    cls = module
    for part in qualname.split("."):
        cls = getattr(cls, part)
    return type(
        name,
        (PluginController,),
        {"controller_class": cls, "spec": spec, "options": dict(options or {}), "__module__": name},
    )


def _runtime_as_acms_fmu() -> None:
    """The user's module imports ``acms_fmu``: where the host has no such package (a C host,
    a Python without it), that name is given to this FMU's bundled runtime, module by module."""
    root = __package__.split(".")[0]
    if root == "acms_fmu" or "acms_fmu" in sys.modules or importlib.util.find_spec("acms_fmu") is not None:
        return
    for key, module in list(sys.modules.items()):
        if key == root or key.startswith(root + "."):
            sys.modules["acms_fmu" + key[len(root) :]] = module
