"""A pythonfmu slave base class that keeps every value in one flat array.

pythonfmu calls Python getters per variable; the ACMS FMUs have up to a hundred
variables, so :class:`VectorSlave` overrides ``get_*`` / ``set_*`` to index a value list
directly. It also

- records a unit, a declared type and a description per variable (``build`` writes
  them into modelDescription.xml, which pythonfmu does not);
- checks every call against the model (value references, their types and causality,
  the FMI 2.0 state machine) and never lets an exception reach pythonfmu (see below);
- validates parameters at ``exit_initialization_mode``; invalid ones are logged by name
  and the instance refuses every step;
- saves, restores and serializes its state (arrays copied, no JSON of numpy); a state
  that does not fit is refused and the instance left as it was.

What pythonfmu 0.7 can report (its ``PySlaveInstance.cpp`` and ``fmi2.cpp``): ``do_step``
returning False is fmi2Discard; every other callback returns fmi2OK unless it raises, and
a raised exception becomes fmi2Fatal after pythonfmu has released the instance, its class
and its log queue, references it still uses (a few such calls later the host segfaults).
So a refused get, set or state call logs an fmi2Error line naming the call and the
reason, returns safe values (NaN, 0, False), and puts the instance in FMI's error state:
every ``doStep`` is then refused with that reason until ``setFMUstate`` restores a valid
state or the host resets the instance. The one deliberate exception is a refused
initialization: ``exitInitializationMode`` must not return fmi2OK then, and fmi2Fatal is
the only other status pythonfmu gives it; the three references pythonfmu releases are
taken first (:func:`_raise_to_host`), so the instance stays valid for the host's
terminate and free. An FMU built with the FMI 2.0 layer (``fmi_status_layer``,
acms_fmu/packaging/fmi2_shim.c) returns every logged fmi2Error as the call's status, so
there the refused initialization is only logged: fmi2Error with the parameter's message.
"""

from __future__ import annotations

import ctypes
import functools
import io
import math
import os
import sys
import time
import traceback
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real

from .. import __version__

CAUSALITY = {
    "parameter": Fmi2Causality.parameter,
    "input": Fmi2Causality.input,
    "output": Fmi2Causality.output,
    "local": Fmi2Causality.local,
}
VARIABILITY = {
    "fixed": Fmi2Variability.fixed,
    "tunable": Fmi2Variability.tunable,
    "continuous": Fmi2Variability.continuous,
    "discrete": Fmi2Variability.discrete,
}

# FMI 2.0 co-simulation states (standard, sec. 4.2.4) this base class tells apart
INSTANTIATED, INITIALIZATION, STEPPING, TERMINATED = "instantiated", "initialization mode", "stepping", "terminated"

#: The largest serialized FMU state read, in bytes (as given, and inflated): an ACMS
#: state is a few kB; anything larger is refused before it is inflated.
MAX_STATE_BYTES = 1 << 20
_STATE_DTYPES = (np.dtype(np.float64), np.dtype(np.uint8))
#: fmi2Integer is a C int (FMI 2.0, fmi2TypesPlatform.h)
FMI2_INTEGER_MIN, FMI2_INTEGER_MAX = -(2**31), 2**31 - 1

#: Relative tolerance on a doStep's currentCommunicationPoint against the FMU's time: the
#: master's t + h and the FMU's may differ by a rounding of the sum, nothing more.
TIME_TOLERANCE = 1e-9


# How the FMI 2.0 layer may serve a value reference's fmi2GetReal from ``VectorSlave.r``
# (fmi2_shim.c, DirectValues): not (Python answers), directly, or once the outputs are fresh.
DIRECT_NO, DIRECT_YES, DIRECT_FRESH = 0, 1, 2
#: logged (fmi2OK) when the layer took the values
DIRECT_NOTICE = (
    "the FMI 2.0 layer serves fmi2GetReal and fmi2SetReal from the slave's values while stepping "
    "and calls its do_step without pythonfmu"
)
_DIRECT_MAGIC = 0x44495232  # fmi2_shim.c's DIRECT_MAGIC: the layout below
_REFRESH = ctypes.CFUNCTYPE(ctypes.c_int32)
_STEP = ctypes.CFUNCTYPE(ctypes.c_int32, ctypes.c_double, ctypes.c_double)
# the step callback's answer (fmi2_shim.c): stepped or refused, or'ed with "messages queued"
_DIRECT_STEPPED, _DIRECT_REFUSED, _DIRECT_LOGGED = 0, 1, 4


class _DirectValues(ctypes.Structure):
    """fmi2_shim.c's DirectValues: the slave's values as the FMI 2.0 layer reads and writes them."""

    _fields_ = [
        ("magic", ctypes.c_uint32),
        ("n", ctypes.c_uint32),
        ("values", ctypes.POINTER(ctypes.c_double)),
        ("get", ctypes.POINTER(ctypes.c_uint8)),
        ("set", ctypes.POINTER(ctypes.c_uint8)),
        ("flags", ctypes.POINTER(ctypes.c_int32)),
        ("refresh", _REFRESH),
        ("step", _STEP),
    ]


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


_IMPORTS_LOGGED: dict[str, bool] = {}  # slave module -> its import time was logged (once per process)


def numba_cache() -> Path:
    """Where numba caches this package's compiled code: ``NUMBA_CACHE_DIR`` when set, else the
    package's own folders (``__pycache__`` beside each module)."""
    import os

    custom = os.environ.get("NUMBA_CACHE_DIR")
    return Path(custom) if custom else Path(__file__).resolve().parents[1]


def compiled_since(wall: float) -> int:
    """How many compiled-code files (``*.nbc``) numba wrote into :func:`~acms_fmu.fmu.base.numba_cache` since the
    time.time() ``wall``: functions compiled rather than loaded (a few ms for a few hundred files)."""
    count = 0
    for path in numba_cache().rglob("*.nbc"):
        try:
            count += path.stat().st_mtime >= wall
        except OSError:  # removed meanwhile (a flush)
            pass
    return count


class CallRefused(Exception):
    """A host call the FMU refuses; the message says why (logged, never raised to the host)."""


def _guarded(fallback):
    """Make a callback safe for pythonfmu: an exception is logged at fmi2Error by call name,
    puts the instance in the error state and the callback returns ``fallback(*args)``."""

    def wrap(fn):
        @functools.wraps(fn)
        def call(self, *args):
            if self.startup_pending:
                self.log(self.startup_pending, Fmi2Status.ok)
                self.startup_pending = None
            try:
                return fn(self, *args)
            except Exception as exc:  # noqa: BLE001 - nothing may reach pythonfmu (module docstring)
                self.refuse_call(FMI_NAMES[fn.__name__], exc)
                return fallback(*args)

        return call

    return wrap


FMI_NAMES = {
    "get_real": "fmi2GetReal",
    "set_real": "fmi2SetReal",
    "get_integer": "fmi2GetInteger",
    "set_integer": "fmi2SetInteger",
    "get_boolean": "fmi2GetBoolean",
    "set_boolean": "fmi2SetBoolean",
    "get_string": "fmi2GetString",
    "set_string": "fmi2SetString",
    "setup_experiment": "fmi2SetupExperiment",
    "enter_initialization_mode": "fmi2EnterInitializationMode",
    "exit_initialization_mode": "fmi2ExitInitializationMode",
    "terminate": "fmi2Terminate",
    "_get_fmu_state": "fmi2GetFMUstate",
    "_set_fmu_state": "fmi2SetFMUstate",
}
_none = lambda *args: None
_nan_list = lambda vrs, *rest: [math.nan] * len(vrs)
_zero_list = lambda vrs, *rest: [0] * len(vrs)
_false_list = lambda vrs, *rest: [False] * len(vrs)
_empty_list = lambda vrs, *rest: [""] * len(vrs)


def _is_integer_value(v) -> bool:
    """An FMI Integer a host may set: a Python or numpy integer, not a bool."""
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_boolean_value(v) -> bool:
    """An FMI Boolean a host may set: a Python or numpy bool."""
    return isinstance(v, (bool, np.bool_))


class VectorSlave(Fmi2Slave):
    """Base of the ACMS FMUs. Subclasses register the variables of their table
    (:mod:`~acms_fmu.fmu.variables`) in ``__init__`` with :meth:`register` (built on
    :meth:`real` / :meth:`integer` / :meth:`boolean`) and implement :meth:`initialize`,
    :meth:`step`, :meth:`state_arrays` and :meth:`restore_arrays`."""

    author = "acms-fmu"
    version = __version__
    license = "MIT"
    stop_time = 10.0  # s, the DefaultExperiment's; a 0.01 s communication step
    #: set by the FMU's entry script when its binary is the FMI 2.0 layer
    #: (acms_fmu/packaging/fmi2_shim.c), which returns a call's logged fmi2Error as its status
    fmi_status_layer = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        from pythonfmu import DefaultExperiment

        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=self.stop_time, step_size=0.01)
        entry = sys.modules.get(getattr(type(self), "entry_module", ""))  # the FMU's entry script (build.ENTRY)
        if entry is not None:
            _ENTRY_DICT_PINS.append(vars(entry))
        self.r = np.zeros(64)  # every value by value reference (integers and booleans too)
        self.n_values = 0
        self.units: dict[str, str] = {}  # variable name -> unit
        self.vr: dict[str, int] = {}  # variable name -> value reference
        self.kinds: list[type] = []  # per value reference: Real, Integer or Boolean
        self.names: list[str] = []  # per value reference
        self.settable: list[str | None] = []  # per value reference: None, "input" or "fixed" (before init only)
        self._indices: dict[tuple, tuple[list, Any, bool]] = {}  # see _index
        self.failed: str | None = None  # reason the instance refuses to step (its parameters)
        self.error: str | None = None  # an earlier call was refused: FMI's error state
        # shared with the FMI 2.0 layer (DirectValues.flags): [0] stepping, [1] outputs fresh
        self.direct_flags = np.zeros(2, dtype=np.int32)
        self._direct: tuple | None = None  # what the layer points into, kept alive (hand_values)
        self.mode = INSTANTIATED
        self.time = 0.0
        self.stale = True  # parameters changed since the last initialize()
        # which Python and which sources run this FMU (set by the FMU's entry script), logged
        # at the first call: pythonfmu flushes messages queued in the constructor only at
        # fmi2FreeInstance, after it has deleted the logger (Fmi2Component's member order)
        self.startup_pending = getattr(type(self), "startup_report", None)
        # where a start-up's time goes (:meth:`startup_phase`), logged in one line by load_compiled
        self.startup_phases: list[tuple[str, float, int]] = []
        imported = getattr(sys.modules.get(type(self).__module__), "IMPORT_SECONDS", None)
        if imported is not None and not _IMPORTS_LOGGED.get(type(self).__module__):
            _IMPORTS_LOGGED[type(self).__module__] = True  # once per process: later instances import nothing
            self.startup_phases.append(("imports", imported, 0))
        self._phase_mark = (time.perf_counter(), time.time())

    def startup_phase(self, what: str) -> None:
        """Close a phase of the start-up begun at the last mark (the instance's construction,
        or the previous phase): its wall time (time.perf_counter) and how many functions numba
        compiled in it (cache files written, :func:`~acms_fmu.fmu.base.compiled_since`) rather than loaded."""
        started, wall = self._phase_mark
        self.startup_phases.append((what, time.perf_counter() - started, compiled_since(wall)))
        self._phase_mark = (time.perf_counter(), time.time())

    @property
    def mode(self) -> str:
        """The FMI 2.0 state (INSTANTIATED, ...); the layer serves values directly only while stepping."""
        return self._mode

    @mode.setter
    def mode(self, value: str) -> None:
        self._mode = value
        self.direct_flags[0] = value == STEPPING

    # --- values served by the FMI 2.0 layer ----------------------------------------------
    def direct_gets(self) -> np.ndarray | None:
        """Per value reference, how the layer may serve its fmi2GetReal (DIRECT_*); None:
        never (a subclass whose reads compute something it does not describe here)."""
        if type(self).before_get is not VectorSlave.before_get:
            return None
        return self.direct_reals(DIRECT_YES)

    def direct_reals(self, how: int) -> np.ndarray:
        """``how`` for every Real variable, DIRECT_NO for the others (the layer's fmi2GetReal
        of an Integer or Boolean is Python's refusal)."""
        return np.array([how if kind is Real else DIRECT_NO for kind in self.kinds], dtype=np.uint8)

    def direct_refresh(self) -> int:
        """The layer's call before it reads DIRECT_FRESH outputs: 0 when they are fresh."""
        return 1

    def hand_values(self) -> bool:
        """Hand ``self.r`` to the FMI 2.0 layer (fmi2_shim.c, ``acms_fmu_direct_values``):
        its fmi2GetReal and fmi2SetReal then read and write the array without calling
        Python while stepping (Real inputs set; outputs as :meth:`direct_gets` says), and
        its fmi2DoStep calls :meth:`do_step` through ctypes, not pythonfmu. Only
        from inside a call of the layer (it takes the array for the instance whose call is
        running); True when it took them. ``self.r`` is never replaced afterwards (states
        are copied into it)."""
        gets = self.direct_gets()
        if not self.fmi_status_layer or gets is None or not self.resources:
            return False
        sets = np.array(
            [kind is Real and settable == "input" for kind, settable in zip(self.kinds, self.settable)], dtype=np.uint8
        )
        if type(self).after_set not in (VectorSlave.after_set, FeedthroughSlave.after_set):
            sets[:] = 0  # a set must reach a hook this layer does not know
        refresh, step = _REFRESH(self._direct_refresh), _STEP(self._direct_step)
        direct = _DirectValues(
            _DIRECT_MAGIC,
            self.n_values,
            self.r.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
            gets.ctypes.data_as(ctypes.POINTER(ctypes.c_uint8)),
            sets.ctypes.data_as(ctypes.POINTER(ctypes.c_uint8)),
            self.direct_flags.ctypes.data_as(ctypes.POINTER(ctypes.c_int32)),
            refresh,
            step,
        )
        for binary in sorted(Path(self.resources).parent.glob("binaries/*/*.so")):
            try:  # the layer the host loaded, never a second copy of it
                take = ctypes.CDLL(str(binary), mode=os.RTLD_NOLOAD | os.RTLD_NOW).acms_fmu_direct_values
            except (OSError, AttributeError):
                continue
            take.argtypes, take.restype = [ctypes.POINTER(_DirectValues)], ctypes.c_int
            if take(ctypes.byref(direct)) == 0:
                self._direct = (self.r, gets, sets, refresh, step)
                return True
        return False

    def _direct_step(self, t: float, h: float) -> int:
        """fmi2DoStep through the layer: :meth:`do_step` and whether it logged."""
        try:
            answer = _DIRECT_STEPPED if self.do_step(t, h) else _DIRECT_REFUSED
        except BaseException:  # noqa: BLE001 - nothing may reach ctypes (do_step logs its own failures)
            answer = _DIRECT_REFUSED
        return answer | _DIRECT_LOGGED if self.log_queue else answer

    def _direct_refresh(self) -> int:
        try:
            return self.direct_refresh()
        except BaseException:  # noqa: BLE001 - nothing may reach ctypes: Python answers the read instead
            return 1

    # --- registration ----------------------------------------------------------------
    def _register(
        self,
        cls,
        name: str,
        start,
        causality: str,
        variability: str | None,
        unit: str | None,
        description: str,
        initial: str | None = None,
    ) -> int:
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
        self.kinds.append(cls)
        self.names.append(name)
        self.settable.append({"input": "input", "parameter": "fixed"}.get(causality))
        if unit:
            self.units[name] = unit
        return vr

    def real(
        self, name, start=0.0, causality="local", variability=None, unit=None, description="", initial=None
    ) -> int:
        if causality == "output" and initial is None:
            initial = "exact"  # outputs are set at initialization (no InitialUnknowns needed)
        return self._register(Real, name, float(start), causality, variability, unit, description, initial)

    def reals(
        self,
        name,
        starts,
        causality="local",
        variability=None,
        unit=None,
        description="",
        units=None,
        descriptions=None,
    ) -> slice:
        """Array-style variables name[1] .. name[n] (structured naming); returns their slice
        of ``self.r``. ``units`` / ``descriptions`` give one per element."""
        first = self.n_values
        for i, s in enumerate(starts):
            self.real(
                f"{name}[{i + 1}]",
                s,
                causality,
                variability,
                units[i] if units else unit,
                descriptions[i] if descriptions else f"{description} ({i + 1})",
            )
        return slice(first, self.n_values)

    def register(self, var) -> int | slice:
        """Declare a variable of the table (:class:`~acms_fmu.fmu.variables.Variable`);
        returns its value reference, or the slice of ``self.r`` of an array."""
        if var.type == "Integer":
            return self.integer(var.name, var.start, var.causality, var.variability, var.description)
        if var.type == "Boolean":
            return self.boolean(var.name, var.start, var.causality, var.variability, var.description)
        if var.size:
            return self.reals(
                var.name, var.starts, var.causality, var.variability, units=var.units, descriptions=var.descriptions
            )
        return self.real(var.name, var.start, var.causality, var.variability, var.unit or None, var.description)

    def check_registered(self, table) -> None:
        """Every variable of the table declared, and nothing else (a slave that leaves one
        out, or adds one, would differ from its documented interface)."""
        declared = {n for v in table for n in v.names}
        if declared != set(self.names):
            raise RuntimeError(
                f"{type(self).__name__}: variables differ from the table: missing "
                f"{sorted(declared - set(self.names))}, extra {sorted(set(self.names) - declared)}"
            )

    def integer(self, name, start=0, causality="parameter", variability="fixed", description="") -> int:
        return self._register(Integer, name, int(start), causality, variability, None, description)

    def boolean(self, name, start=False, causality="parameter", variability="fixed", description="") -> int:
        return self._register(Boolean, name, bool(start), causality, variability, None, description)

    # --- checked, fast access ----------------------------------------------------------
    def _index(self, vrs, kind: type, setting: bool):
        """(index of ``self.r``, whether it sets fixed parameters) for a list of value
        references of type ``kind``, read or set: a slice for a consecutive run. Raises
        CallRefused for a reference outside the model, of another type, or (setting) not an
        input or parameter. A master asks for the same few lists every step, so checked
        lists are remembered."""
        key = (kind, setting, vrs[0] if vrs else -1, len(vrs))
        known = self._indices.get(key)
        if known is not None and known[0] == vrs:
            return known[1], known[2]
        vrs = list(vrs)
        for vr in vrs:
            if not (isinstance(vr, int) and 0 <= vr < self.n_values):
                raise CallRefused(f"value reference {vr!r} is not a variable of {type(self).__name__}")
            if self.kinds[vr] is not kind:
                raise CallRefused(
                    f"value reference {vr} ({self.names[vr]}) is {self.kinds[vr].__name__}, not {kind.__name__}"
                )
            if setting and self.settable[vr] is None:
                raise CallRefused(f"{self.names[vr]} (value reference {vr}) is not an input or a parameter")
        fixed = setting and any(self.settable[vr] == "fixed" for vr in vrs)
        sl = _run(vrs)
        index = sl if sl is not None else np.array(vrs, dtype=np.intp)
        if len(self._indices) < 256:
            self._indices[key] = (vrs, index, fixed)
        return index, fixed

    def _set_index(self, vrs, kind: type, values):
        index, fixed = self._index(vrs, kind, True)
        if fixed and self.mode not in (INSTANTIATED, INITIALIZATION):
            raise CallRefused(f"fixed parameters cannot change after initialization ({self.mode})")
        if len(values) != len(vrs):
            raise CallRefused(f"{len(vrs)} value references but {len(values)} values")
        return index

    @_guarded(_nan_list)
    def get_real(self, vrs):
        index, _ = self._index(vrs, Real, False)
        self._before_get(index)
        return self.r[index].tolist()

    @_guarded(_none)
    def set_real(self, vrs, values):
        self.r[self._set_index(vrs, Real, values)] = values
        self._after_set()

    def _get_index(self, vrs, kind: type):
        """The index of ``self.r`` of value references of type ``kind`` to read (the outputs
        brought up to date first in Initialization Mode)."""
        index, _ = self._index(vrs, kind, False)
        self._before_get(index)
        return index

    def _checked_set_index(self, vrs, kind: type, values, accepts, what: str):
        """:meth:`_set_index`, and CallRefused naming the first of ``values`` that ``accepts``
        refuses (``what`` says what it must be)."""
        index = self._set_index(vrs, kind, values)
        bad = [v for v in values if not accepts(v)]
        if bad:
            raise CallRefused(f"{bad[0]!r} is not {what}")
        return index

    @_guarded(_zero_list)
    def get_integer(self, vrs):
        return [int(v) for v in self.r[self._get_index(vrs, Integer)]]

    @_guarded(_none)
    def set_integer(self, vrs, values):
        self.r[self._checked_set_index(vrs, Integer, values, _is_integer_value, "an integer")] = values
        self._after_set()

    @_guarded(_false_list)
    def get_boolean(self, vrs):
        return [bool(v) for v in self.r[self._get_index(vrs, Boolean)]]

    @_guarded(_none)
    def set_boolean(self, vrs, values):
        index = self._checked_set_index(vrs, Boolean, values, _is_boolean_value, "a boolean")
        self.r[index] = [1.0 if v else 0.0 for v in values]
        self._after_set()

    @_guarded(_empty_list)
    def get_string(self, vrs):
        if vrs:
            raise CallRefused(f"{type(self).__name__} has no String variables")
        return []

    @_guarded(_none)
    def set_string(self, vrs, values):
        if vrs:
            raise CallRefused(f"{type(self).__name__} has no String variables")

    def refuse_call(self, call: str, exc: Exception) -> None:
        """Log a refused call at fmi2Error and enter the error state (see the module docstring)."""
        detail = str(exc) if isinstance(exc, CallRefused) else f"{exc!r}\n{traceback.format_exc(limit=3)}"
        self.error = f"{self.instance_name}: {call} refused: {detail}"
        self.log(self.error, Fmi2Status.error)

    def _after_set(self) -> None:
        if self.mode == INITIALIZATION:
            self.stale = True
        self.after_set()

    def _before_get(self, index) -> None:
        # in Initialization Mode outputs follow the parameters set so far (an importer
        # such as libcosim propagates initial values before exitInitializationMode)
        if self.stale and self.mode == INITIALIZATION:
            self._initialize_safely()
        self.before_get(index)

    def before_get(self, index) -> None:
        """Hook: refresh the outputs about to be read, ``self.r[index]`` (a slice or an
        array of value references, see :meth:`_index`), that depend on inputs or are
        computed on demand."""

    def after_set(self) -> None:
        """Hook: inputs or parameters changed."""

    # --- lifecycle ---------------------------------------------------------------------
    def _expect(self, *modes: str) -> None:
        if self.mode not in modes:
            raise CallRefused(f"not allowed in {self.mode}")

    @_guarded(_none)
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._expect(INSTANTIATED)
        start = float(start_time or 0.0)
        if not math.isfinite(start):
            raise CallRefused(f"start time {start_time!r} is not finite")
        self.time = start

    @_guarded(_none)
    def enter_initialization_mode(self):
        self._expect(INSTANTIATED)
        self.mode = INITIALIZATION
        self.stale = True

    def exit_initialization_mode(self):
        try:
            self._expect(INITIALIZATION)
            self.mode = STEPPING
            if self.stale or self.failed:
                self._initialize_safely()
        except Exception as exc:  # noqa: BLE001 - nothing but a refused initialization reaches pythonfmu
            self.refuse_call(FMI_NAMES["exit_initialization_mode"], exc)
            return
        if self.failed:
            self.log(self.failed, Fmi2Status.error)
            if not self.fmi_status_layer:
                _raise_to_host(self, self.failed)
        if self._direct is None and self.hand_values():
            self.log(f"{self.instance_name}: {DIRECT_NOTICE}", Fmi2Status.ok)

    @_guarded(_none)
    def terminate(self):
        self.mode = TERMINATED

    def _initialize_safely(self) -> None:
        try:
            self._phase_mark = (time.perf_counter(), time.time())  # the start-up's next phase (load_compiled)
            self.initialize()
            self.failed = None
        except Exception as exc:  # invalid parameters: refuse, do not raise into the host
            self.failed = f"{self.instance_name}: initialization refused: {exc}"
        self.stale = False

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            return self._do_step(current_time, step_size)
        except Exception as exc:  # noqa: BLE001 - never into the host: log and discard the step
            self.log(
                f"{self.instance_name}: step at t = {current_time} failed: {exc!r}\n{traceback.format_exc(limit=3)}",
                Fmi2Status.discard,
            )
            return False

    def _do_step(self, current_time: float, step_size: float) -> bool:
        refuse = None
        if self.mode != STEPPING:
            refuse = f"not allowed in {self.mode}", Fmi2Status.error
        elif self.failed is not None:
            refuse = self.failed, Fmi2Status.error
        elif self.error is not None:
            refuse = f"the instance is in the error state after: {self.error}", Fmi2Status.error
        elif not (math.isfinite(step_size) and step_size > 0):
            refuse = f"step size {step_size!r} refused", Fmi2Status.discard
        elif not math.isclose(current_time, self.time, rel_tol=TIME_TOLERANCE, abs_tol=TIME_TOLERANCE):
            refuse = (
                (
                    f"currentCommunicationPoint {current_time!r} s is not the FMU's time {self.time!r} s "
                    f"(the previous step's end, or the time of the state set last)"
                ),
                Fmi2Status.discard,
            )
        if refuse is not None:
            self.log(f"{self.instance_name}: step at t = {current_time} refused: {refuse[0]}", refuse[1])
            return False
        problem = self.step(current_time, step_size)
        if problem:
            self.log(f"{self.instance_name}: step at t = {current_time} refused: {problem}", Fmi2Status.discard)
            return False
        self.time = current_time + step_size
        return True

    def load_compiled(self, warm_up, what: str) -> None:
        """Run ``warm_up`` (which loads compiled code) and log, in one line, where the
        start-up's time went: the imports (the first instance of a process), the model's
        build at fmi2Instantiate and the initialization (parameters read, the model rebuilt of
        them, this warm-up), each with how many functions numba compiled
        in it. On the first use of these sources on a machine numba compiles (seconds to
        minutes), afterwards it loads them from its cache (``__pycache__`` of the staged
        bundle, or ``NUMBA_CACHE_DIR``)."""
        warm_up()
        self.startup_phase(f"initialization with {what}")  # from fmi2ExitInitializationMode's start
        phases, self.startup_phases = self.startup_phases, []
        compiled = sum(n for _, _, n in phases)
        parts = ", ".join(f"{name} {seconds:.1f} s" + (f" (compiled {n})" if n else "") for name, seconds, n in phases)
        where = numba_cache()
        how = (
            f"numba compiled {compiled} function(s) for this machine, once per source version (cached in {where})"
            if compiled
            else f"compiled code loaded from numba's cache ({where})"
        )
        self.log(f"{self.instance_name}: start-up {sum(s for _, s, _ in phases):.1f} s: {parts}; {how}", Fmi2Status.ok)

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
    @property
    def identity(self) -> str:
        """Which FMU a state belongs to: the model name and a checksum of its variables."""
        return f"{type(self).__name__}:{zlib.crc32(chr(0).join(self.names).encode()):08x}"

    @_guarded(_none)
    def _get_fmu_state(self):
        return self._state()

    def _state(self):
        return {
            "model": self.identity,
            "mode": self.mode,
            "values": self.r.copy(),
            "time": self.time,
            "failed": self.failed,
            "arrays": {k: np.array(v, copy=True) for k, v in self.state_arrays().items()},
        }

    @_guarded(_none)
    def _set_fmu_state(self, state):
        """Restore a state from getFMUstate or deserializeFMUstate, all or nothing: a state
        that does not fit this model or whose parameters are refused leaves the instance
        as it was (and in the error state)."""
        self._check_state(state)
        before = self._state()
        try:
            self._apply_state(state)
        except Exception as exc:
            self._apply_state(before)
            raise CallRefused(f"the state's parameters are refused: {exc}") from exc
        self.error = None  # a valid state is the way out of the error state (FMI 2.0)

    def _check_state(self, state) -> None:
        if not isinstance(state, dict) or not {"model", "mode", "values", "time", "failed", "arrays"} <= set(state):
            reason = state.get("invalid") if isinstance(state, dict) else None
            raise CallRefused(reason or f"not a state of {type(self).__name__}")
        if state["model"] != self.identity:
            raise CallRefused(f"a state of {state['model']}, not of this {self.identity}")
        if state["mode"] not in (INSTANTIATED, INITIALIZATION, STEPPING, TERMINATED):
            raise CallRefused(f"unknown mode {state['mode']!r}")
        values, arrays = state["values"], state["arrays"]
        mine = self.state_arrays()
        if not (isinstance(values, np.ndarray) and values.shape == self.r.shape):
            raise CallRefused(f"the variable values are not {self.r.size} numbers")
        # parameters must be finite; inputs are checked at each step, outputs are rebuilt
        bad = [self.names[vr] for vr, k in enumerate(self.settable) if k == "fixed" and not math.isfinite(values[vr])]
        if bad:
            raise CallRefused(f"parameter {bad[0]} = {float(values[self.vr[bad[0]]])!r} is not finite")
        # an Integer must fit FMI's 32-bit fmi2Integer (3e9 would wrap), a Boolean be 0 or 1
        bad = [
            vr
            for vr, kind in enumerate(self.kinds)
            if (
                kind is Integer
                and not (
                    math.isfinite(values[vr])
                    and values[vr] == math.floor(values[vr])
                    and FMI2_INTEGER_MIN <= values[vr] <= FMI2_INTEGER_MAX
                )
            )
            or (kind is Boolean and values[vr] not in (0.0, 1.0))
        ]
        if bad:
            raise CallRefused(
                f"{self.names[bad[0]]} = {float(values[bad[0]])!r} is not a {self.kinds[bad[0]].__name__}"
                " FMI 2.0 can hold"
            )
        if not (isinstance(state["time"], float) and math.isfinite(state["time"])):
            raise CallRefused(f"time {state['time']!r} is not finite")
        if not (state["failed"] is None or isinstance(state["failed"], str)):
            raise CallRefused("its refusal reason is not a string")
        if not isinstance(arrays, dict) or set(arrays) != set(mine):
            raise CallRefused(f"its internal arrays are not {sorted(mine)}")
        for k, v in arrays.items():
            if not (isinstance(v, np.ndarray) and v.shape == mine[k].shape and np.isfinite(v).all()):
                raise CallRefused(f"internal array {k} is not {mine[k].size} finite numbers")

    def _apply_state(self, state) -> None:
        self.r[:] = state["values"]  # in place: the FMI 2.0 layer may hold the array (hand_values)
        self.time = state["time"]
        self.mode = state["mode"]
        failed = state["failed"]
        if failed is None and self.mode in (STEPPING, TERMINATED):
            # the parameters are part of the state: rebuild from them (an instance may
            # receive a state serialized by another), then restore the internals
            self._phase_mark = (time.perf_counter(), time.time())
            self.initialize()
            self.restore_arrays({k: np.array(v, copy=True) for k, v in state["arrays"].items()})
        self.stale = self.mode in (INSTANTIATED, INITIALIZATION)
        self.failed = failed

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        """Plain numeric arrays in an .npz container: no pickle, exact float64. Anything but
        a state of :meth:`_get_fmu_state` serializes to a state setFMUstate refuses."""
        buf = io.BytesIO()
        text = lambda s: np.frombuffer(s.encode(), dtype=np.uint8)
        try:
            arrays = {
                "model": text(state["model"]),
                "mode": text(state["mode"]),
                "values": state["values"],
                "time": np.array([state["time"]]),
                "failed": text(state["failed"] or ""),
            }
            arrays.update({f"a_{k}": v for k, v in state["arrays"].items()})
            np.savez(buf, **arrays)
        except Exception:  # noqa: BLE001 - a static callback: no instance to log to (see setFMUstate)
            buf = io.BytesIO()
            np.savez(buf, invalid=text("serialized from something that is not an FMU state"))
        return buf.getvalue()

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        """The state in ``data``, or a marker that setFMUstate refuses with the reason."""
        try:
            z = _read_state_arrays(bytes(data))
            text = lambda k: bytes(z[k]).decode()
            if "invalid" in z:
                return {"invalid": text("invalid")}
            return {
                "model": text("model"),
                "mode": text("mode"),
                "values": z["values"],
                "time": float(z["time"][0]),
                "failed": text("failed") or None,
                "arrays": {k[2:]: v for k, v in z.items() if k.startswith("a_")},
            }
        except Exception as exc:  # noqa: BLE001 - a static callback: refused at setFMUstate
            return {"invalid": f"the serialized state cannot be read: {exc!r}"}


def _read_state_arrays(data: bytes) -> dict[str, np.ndarray]:
    """The arrays of a serialized state (an .npz of :meth:`VectorSlave._fmu_state_to_bytes`),
    bounded before anything is inflated or allocated: at most MAX_STATE_BYTES in, at most
    MAX_STATE_BYTES declared by its entries together (an entry inflates no further than it
    declares), each a float64 or uint8 array whose header's shape matches its bytes."""
    if len(data) > MAX_STATE_BYTES:
        raise ValueError(f"{len(data)} bytes, more than the {MAX_STATE_BYTES} of a state")
    out: dict[str, np.ndarray] = {}
    with zipfile.ZipFile(io.BytesIO(data)) as container:
        entries = container.infolist()
        declared = sum(e.file_size for e in entries)
        if declared > MAX_STATE_BYTES:
            raise ValueError(f"its arrays declare {declared} bytes, more than the {MAX_STATE_BYTES} of a state")
        for entry in entries:
            if not entry.filename.endswith(".npy"):
                raise ValueError(f"entry {entry.filename!r} is not an array")
            with container.open(entry) as f:
                raw = f.read(entry.file_size + 1)
            buf = io.BytesIO(raw)
            version = np.lib.format.read_magic(buf)
            read_header = {
                (1, 0): np.lib.format.read_array_header_1_0,
                (2, 0): np.lib.format.read_array_header_2_0,
            }.get(version)
            if read_header is None:
                raise ValueError(f"array {entry.filename!r}: .npy version {version}")
            shape, fortran, dtype = read_header(buf)
            count = math.prod(shape)
            if dtype not in _STATE_DTYPES or count * dtype.itemsize != len(raw) - buf.tell():
                raise ValueError(f"array {entry.filename!r}: {dtype} {shape} does not match its {len(raw)} bytes")
            out[entry.filename[:-4]] = (
                np.frombuffer(raw, dtype, count, buf.tell()).reshape(shape, order="F" if fortran else "C").copy()
            )
    return out


def _raise_to_host(slave: VectorSlave, message: str):
    """Raise to pythonfmu, which reports fmi2Fatal: first take one reference to each object
    its error path releases but keeps using (instance, class, log queue; PySlaveInstance.cpp
    ``cleanPyObject``), so they stay alive for the host's later calls."""
    for obj in (slave, type(slave), slave._get_log_queue()):
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
    raise RuntimeError(message)


class FeedthroughSlave(VectorSlave):
    """A slave whose outputs are a direct feedthrough of its inputs (the controllers): a
    set marks the outputs stale, the next read recomputes them by :meth:`_refresh`, which
    returns why they could not be computed (they then read NaN and the log says why)."""

    @property
    def dirty(self) -> bool:
        """The outputs do not follow the inputs yet (the FMI 2.0 layer's flag: its direct
        set of an input clears it, ``direct_flags[1]``)."""
        return not self.direct_flags[1]

    @dirty.setter
    def dirty(self, value: bool) -> None:
        self.direct_flags[1] = not value

    def after_set(self) -> None:
        self.dirty = True

    def direct_gets(self) -> np.ndarray | None:
        if type(self).before_get is not FeedthroughSlave.before_get:
            return None
        return self.direct_reals(DIRECT_FRESH)

    def direct_refresh(self) -> int:
        if self.dirty and self._refresh():
            self.dirty = True  # Python's read recomputes them, logs why and refuses (before_get)
            return 1
        return 0

    def before_get(self, index) -> None:
        if self.dirty and self._refresh():
            self.log(f"{self.instance_name}: outputs are NaN: {self.problem}", Fmi2Status.error)

    def _refresh(self) -> str | None:
        """Recompute the outputs from the current inputs; the reason they are NaN, or None."""
        raise NotImplementedError

    @staticmethod
    def input_problem(v: np.ndarray, names) -> str | None:
        """The first input of ``v`` (blocks of 8 values, one per name) that is not finite, named."""
        if np.isfinite(v).all():
            return None
        for i, name in enumerate(names):
            block = v[8 * i : 8 * i + 8]
            if not np.isfinite(block).all():
                return f"input {name} has a non-finite value {block.tolist()}"
        return None
