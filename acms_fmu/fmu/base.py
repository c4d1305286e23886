"""A pythonfmu slave base class that keeps every value in one flat array.

pythonfmu calls Python getters per variable; the ACMS FMUs have up to a hundred
variables, so :class:`VectorSlave` overrides ``get_*`` / ``set_*`` to index a value list
directly. It also

- records a unit, a declared type and a description per variable (``build`` writes
  them into modelDescription.xml, which pythonfmu does not);
- turns every exception in a callback into a logged error: ``do_step`` then returns
  False (fmi2Discard) and nothing escapes into the host;
- validates parameters at ``exit_initialization_mode``; invalid ones are logged by name
  and the instance refuses every step;
- saves, restores and serializes its state (arrays copied, no JSON of numpy).
"""
from __future__ import annotations

import io
import math
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real

CAUSALITY = {"parameter": Fmi2Causality.parameter, "input": Fmi2Causality.input, "output": Fmi2Causality.output,
             "local": Fmi2Causality.local}
VARIABILITY = {"fixed": Fmi2Variability.fixed, "tunable": Fmi2Variability.tunable,
               "continuous": Fmi2Variability.continuous, "discrete": Fmi2Variability.discrete}


def _run(vrs) -> slice | None:
    """A slice if the value references are consecutive and increasing (the usual request,
    served faster than fancy indexing), else None."""
    n = len(vrs)
    if n == 0:
        return None
    first = vrs[0]
    return slice(first, first + n) if list(vrs) == list(range(first, first + n)) else None


# References to the FMU entry modules' dicts: pythonfmu 0.7's findClass drops one reference
# it does not own per instantiation, so every instance adds one (see build.ENTRY).
_ENTRY_DICT_PINS: list = []


class VectorSlave(Fmi2Slave):
    """Base of the ACMS FMUs. Subclasses register variables in ``__init__`` with
    :meth:`real` / :meth:`integer` / :meth:`boolean` and implement :meth:`initialize`,
    :meth:`step`, :meth:`state_arrays` and :meth:`restore_arrays`."""

    author = "acms-fmu"
    version = "0.1.0"
    license = "MIT"
    stop_time = 10.0  # s, the DefaultExperiment's; a 0.01 s communication step

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        from pythonfmu import DefaultExperiment
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=self.stop_time, step_size=0.01)
        entry = sys.modules.get(type(self).__name__)  # the FMU's entry script, named as the model
        if entry is not None:
            _ENTRY_DICT_PINS.append(vars(entry))
        self.r = np.zeros(64)  # every value by value reference (integers and booleans too)
        self.n_values = 0
        self.units: dict[str, str] = {}  # variable name -> unit
        self.vr: dict[str, int] = {}  # variable name -> value reference
        self._indices: dict[tuple[int, int], tuple[list, Any]] = {}  # see _index
        self.failed: str | None = None  # reason the instance refuses to step
        self.time = 0.0
        self.in_init = False  # in Initialization Mode
        self.stale = True  # parameters changed since the last initialize()
        # which Python and which sources run this FMU (set by the FMU's entry script)
        report = getattr(type(self), "startup_report", None)
        if report:
            self.log(report, Fmi2Status.ok)

    # --- registration ----------------------------------------------------------------
    def _register(self, cls, name: str, start, causality: str, variability: str | None, unit: str | None,
                  description: str, initial: str | None = None) -> int:
        vr = self.n_values
        if vr >= self.r.size:
            self.r = np.concatenate([self.r, np.zeros(self.r.size)])
        self.r[vr] = start
        self.n_values += 1
        kw: dict[str, Any] = {"causality": CAUSALITY[causality], "description": description}
        if variability is not None:
            kw["variability"] = VARIABILITY[variability]
        if initial is not None:
            kw["initial"] = Fmi2Initial[initial]
        conv = {Real: float, Integer: int, Boolean: bool}[cls]
        var = cls(name, getter=lambda: conv(self.r[vr]), setter=lambda v: self.r.__setitem__(vr, v), **kw)
        self.register_variable(var, nested=False)
        assert var.value_reference == vr
        self.vr[name] = vr
        if unit:
            self.units[name] = unit
        return vr

    def real(self, name, start=0.0, causality="local", variability=None, unit=None, description="",
             initial=None) -> int:
        if causality == "output" and initial is None:
            initial = "exact"  # outputs are set at initialization (no InitialUnknowns needed)
        return self._register(Real, name, float(start), causality, variability, unit, description, initial)

    def reals(self, name, starts, causality="local", variability=None, unit=None, description="",
              units=None, descriptions=None) -> slice:
        """Array-style variables name[1] .. name[n] (structured naming); returns their slice
        of ``self.r``. ``units`` / ``descriptions`` give one per element."""
        first = self.n_values
        for i, s in enumerate(starts):
            self.real(f"{name}[{i + 1}]", s, causality, variability, units[i] if units else unit,
                      descriptions[i] if descriptions else f"{description} ({i + 1})")
        return slice(first, self.n_values)

    def integer(self, name, start=0, causality="parameter", variability="fixed", description="") -> int:
        return self._register(Integer, name, int(start), causality, variability, None, description)

    def boolean(self, name, start=False, causality="parameter", variability="fixed", description="") -> int:
        return self._register(Boolean, name, bool(start), causality, variability, None, description)

    # --- fast access -----------------------------------------------------------------
    def _index(self, vrs):
        """An index of ``self.r`` for a list of value references: a slice for a consecutive
        run. A master asks for the same few lists every step, so they are remembered."""
        if not vrs:
            return slice(0, 0)
        key = (vrs[0], len(vrs))
        known = self._indices.get(key)
        if known is not None and known[0] == vrs:
            return known[1]
        sl = _run(vrs)
        index = sl if sl is not None else np.array(vrs, dtype=np.intp)
        if len(self._indices) < 256:
            self._indices[key] = (list(vrs), index)
        return index

    def get_real(self, vrs):
        index = self._index(vrs)
        self._before_get(index)
        return self.r[index].tolist()

    def set_real(self, vrs, values):
        self.r[self._index(vrs)] = values
        self._after_set()

    def get_integer(self, vrs):
        index = self._index(vrs)
        self._before_get(index)
        return [int(v) for v in self.r[index]]

    def set_integer(self, vrs, values):
        self.r[vrs] = values
        self._after_set()

    def get_boolean(self, vrs):
        index = self._index(vrs)
        self._before_get(index)
        return [bool(v) for v in self.r[index]]

    def set_boolean(self, vrs, values):
        self.r[vrs] = [1.0 if v else 0.0 for v in values]
        self._after_set()

    def _after_set(self) -> None:
        if self.in_init:
            self.stale = True
        self.after_set()

    def _before_get(self, index) -> None:
        # in Initialization Mode outputs follow the parameters set so far (an importer
        # such as libcosim propagates initial values before exitInitializationMode)
        if self.in_init and self.stale:
            self._initialize_safely()
        self.before_get(index)

    def before_get(self, index) -> None:
        """Hook: refresh the outputs about to be read, ``self.r[index]`` (a slice or an
        array of value references, see :meth:`_index`), that depend on inputs or are
        computed on demand."""

    def after_set(self) -> None:
        """Hook: inputs or parameters changed."""

    # --- lifecycle ---------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.time = float(start_time or 0.0)

    def enter_initialization_mode(self):
        self.in_init = True
        self.stale = True

    def exit_initialization_mode(self):
        self.in_init = False
        if self.stale or self.failed:
            self._initialize_safely()
        if self.failed:
            self.log(self.failed, Fmi2Status.error)

    def _initialize_safely(self) -> None:
        try:
            self.initialize()
            self.failed = None
        except Exception as exc:  # invalid parameters: refuse, do not raise into the host
            self.failed = f"{self.instance_name}: initialization refused: {exc}"
        self.stale = False

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.failed is not None:
            self.log(f"{self.failed} (step at t = {current_time} refused)", Fmi2Status.error)
            return False
        if not (math.isfinite(step_size) and step_size > 0):
            self.log(f"{self.instance_name}: step size {step_size!r} refused", Fmi2Status.discard)
            return False
        try:
            problem = self.step(current_time, step_size)
        except Exception as exc:  # never into the host: log and discard the step
            self.log(f"{self.instance_name}: step at t = {current_time} failed: {exc!r}\n"
                     f"{traceback.format_exc(limit=3)}", Fmi2Status.discard)
            return False
        if problem:
            self.log(f"{self.instance_name}: step at t = {current_time} refused: {problem}", Fmi2Status.discard)
            return False
        self.time = current_time + step_size
        return True

    def load_compiled(self, warm_up, what: str) -> None:
        """Run ``warm_up`` (which loads compiled code) and log how long it took: on the
        first use of these sources on a machine numba compiles the kernels (seconds),
        afterwards it loads them from its cache (``__pycache__`` of the staged bundle)."""
        from .. import _kernels

        cache = Path(_kernels.__file__).parent / "__pycache__"
        cold = not any(cache.glob("_kernels.*.nbi"))
        if cold:
            self.log(f"{self.instance_name}: compiling {what} for this machine (once per source version; "
                     f"cached in {cache})", Fmi2Status.ok)
        t0 = time.perf_counter()
        warm_up()
        elapsed = time.perf_counter() - t0
        verb = "compiled" if cold or elapsed > 1.0 else "loaded"
        self.log(f"{self.instance_name}: {what} {verb} in {elapsed:.1f} s", Fmi2Status.ok)

    # subclasses
    def initialize(self) -> None:
        raise NotImplementedError

    def step(self, t: float, dt: float) -> str | None:
        """Advance; return None on success or a reason to refuse the step (state untouched)."""
        raise NotImplementedError

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Internal state beyond the variable values (copied)."""
        return {}

    def restore_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        pass

    # --- FMU state -----------------------------------------------------------------------
    def _get_fmu_state(self):
        return {"values": self.r.copy(), "time": self.time, "failed": self.failed,
                "arrays": {k: np.array(v, copy=True) for k, v in self.state_arrays().items()}}

    def _set_fmu_state(self, state):
        self.r = np.array(state["values"], dtype=np.float64)
        self.time = state["time"]
        failed = state["failed"]
        if failed is None:
            # the parameters are part of the state: rebuild from them (an instance may
            # receive a state serialized by another), then restore the internals
            self.initialize()
            self.stale = False
            self.restore_arrays({k: np.array(v, copy=True) for k, v in state["arrays"].items()})
        self.failed = failed

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        """Plain numeric arrays in an .npz container: no pickle, exact float64."""
        buf = io.BytesIO()
        arrays = {"values": state["values"], "time": np.array([state["time"]]),
                  "failed": np.frombuffer((state["failed"] or "").encode(), dtype=np.uint8)}
        arrays.update({f"a_{k}": v for k, v in state["arrays"].items()})
        np.savez(buf, **arrays)
        return buf.getvalue()

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        with np.load(io.BytesIO(bytes(data)), allow_pickle=False) as z:
            vals = np.array(z["values"])
            failed = bytes(z["failed"]).decode() or None
            arrays = {k[2:]: np.array(z[k]) for k in z.files if k.startswith("a_")}
            return {"values": vals, "time": float(z["time"][0]), "failed": failed, "arrays": arrays}
