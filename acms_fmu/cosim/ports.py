"""The ctypes layer between the master and its FMUs: the fmi2 callbacks (logger,
allocator) handed to every instance, and :class:`Port`, a batch of real variables read
or written with one fmi2GetReal / fmi2SetReal into a preallocated ctypes array; for an
FMI 3.0 FMU the logger of :func:`fmi3_logger` and :class:`Port3`, the same batch of array
elements read or written with one fmi3GetFloat64 / fmi3SetFloat64 of their variables."""

from __future__ import annotations

import ctypes
import functools
import itertools
import math

import numpy as np

# fmi2 callback structures handed to FMUs. pythonfmu's library keeps using the logger of an
# instance after fmi2FreeInstance (seen as crashes in the next fmi2Instantiate), so they
# live as long as the process: one per Master (a reset reuses it), each naming its Master's
# message list by a number in componentEnvironment, and one logger function for all that
# holds no Master (a bound method would keep every Master and its FMUs alive for ever).
_CALLBACKS: list = []
_SINKS: dict[int, list] = {}  # componentEnvironment -> messages, until the Master closes
_SINK_KEYS = itertools.count(1)  # 0 would be a NULL componentEnvironment


class CosimError(RuntimeError):
    """An FMU refused a call; the message names the component, the call and the time, and
    its first line why; ``traceback``: the lines the FMU logged after that (a user's code's
    traceback), or ""."""

    def __init__(self, message: str, traceback: str = ""):
        super().__init__(message)
        self.traceback = traceback


def _log(env, instance, status, category, message) -> None:
    """The fmi2 logger of every Master: appends to the messages registered under ``env``; a
    message from an instance whose Master is closed is dropped."""
    sink = _SINKS.get(env)
    if sink is not None:
        text = lambda b: b.decode(errors="replace") if isinstance(b, bytes) else str(b)
        sink.append(f"[{text(instance)}] {text(message)}")


@functools.lru_cache(maxsize=None)
def _functions() -> tuple:
    """The logger, allocator and deallocator as C function pointers, made once."""
    from fmpy import calloc, free
    from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackLoggerTYPE

    return (fmi2CallbackLoggerTYPE(_log), fmi2CallbackAllocateMemoryTYPE(calloc), fmi2CallbackFreeMemoryTYPE(free))


def callback_functions(messages: list) -> object:
    """An fmi2CallbackFunctions whose logger appends to ``messages`` (until
    :func:`release_callbacks`); it lives as long as the process (see above)."""
    from fmpy.fmi2 import fmi2CallbackFunctions

    cb = fmi2CallbackFunctions()
    cb.logger, cb.allocateMemory, cb.freeMemory = _functions()
    cb.componentEnvironment = next(_SINK_KEYS)
    _SINKS[cb.componentEnvironment] = messages
    _CALLBACKS.append(cb)
    return cb


def release_callbacks(cb) -> None:
    """Stop collecting messages for ``cb`` (the structure itself stays alive)."""
    _SINKS.pop(cb.componentEnvironment, None)


#: the FMI 3.0 types of the FMUs' variables, as the FMI 2.0 types the master names them by
FMI3_TYPES = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean"}


def is_fmi3(md) -> bool:
    """Whether fmpy's model description is of an FMI 3.0 FMU."""
    return md.fmiVersion.startswith("3.")


def element_variables(md) -> dict[str, tuple]:
    """{name: (fmpy's variable, element index, size)} of a model description, named as the
    FMI 2.0 FMUs name them: of FMI 3.0, each scalar and each element ``name[i]`` of an array
    (the independent variable and types the FMUs do not use left out)."""
    if not is_fmi3(md):
        return {v.name: (v, 0, 1) for v in md.modelVariables}
    out = {}
    for v in md.modelVariables:
        if v.type not in FMI3_TYPES or v.causality == "independent":
            continue
        if not v.dimensions:
            out[v.name] = (v, 0, 1)
            continue
        size = math.prod(int(d.start) for d in v.dimensions)
        for i in range(size):
            out[f"{v.name}[{i + 1}]"] = (v, i, size)
    return out


_FMI3_LOGGERS: list = []  # FMI 3.0 log callbacks, alive as long as the process (as _CALLBACKS)


def fmi3_logger(messages: list, instance: str):
    """An FMI 3.0 log callback (fmpy's FMU3Slave.instantiate wraps it) that appends to
    ``messages`` as the fmi2 logger does, ``[instance] message``: FMI 3.0's callback is not
    told the instance, so there is one per instance."""

    def log(env, status, category, message) -> None:
        text = message.decode(errors="replace") if isinstance(message, bytes) else str(message)
        messages.append(f"[{instance}] {text}")

    _FMI3_LOGGERS.append(log)
    return log


class Port:
    """A batch of real variables of one FMU, read or written with one call.

    Calls the FMU's fmi2GetReal / fmi2SetReal directly (fmpy's checked wrappers cost
    about 5 us a call, as much as the transfer) and checks the status itself. ``refs``:
    the value references; ``read`` / ``write``: (C function, its arguments) of the call
    that fills or sends ``buf`` (the master's exchange calls them as they are).
    """

    get_call, set_call = "fmi2GetReal", "fmi2SetReal"

    def __init__(self, name: str, fmu, vrs):
        n = len(vrs)
        self.name, self.n, self.refs = name, n, list(vrs)
        self.component = fmu.component
        self.vrs = (ctypes.c_uint * n)(*vrs)
        self.buf = (ctypes.c_double * n)()
        self.read = (fmu.dll.fmi2GetReal, (self.component, self.vrs, n, self.buf))
        self.write = (fmu.dll.fmi2SetReal, (self.component, self.vrs, n, self.buf))

    def get(self) -> ctypes.Array:
        fn, args = self.read
        status = fn(*args)
        if status > 1:
            raise CosimError(f"{self.name}: {self.get_call} returned status {status}")
        return self.buf

    def set(self, values) -> None:
        self.buf[:] = values
        self.push()

    def push(self) -> None:
        """The set of the buffer as it is."""
        fn, args = self.write
        status = fn(*args)
        if status > 1:
            raise CosimError(f"{self.name}: {self.set_call} returned status {status}")

    def array(self) -> np.ndarray:
        return np.frombuffer(self.get(), dtype=np.float64).copy()


class Port3(Port):
    """:class:`Port` of an FMI 3.0 FMU: ``refs`` are array elements (value reference of the
    variable, index of the element, the variable's size), read or written with one
    fmi3GetFloat64 / fmi3SetFloat64 of the variables they belong to. When the elements are
    whole variables, each in its order (the closed loop's ports, and those a watch grows,
    which may name a variable twice), the call fills ``buf`` itself; otherwise the variables
    pass through a buffer of their own, gathered into ``buf`` after a read and, for a write,
    read first and scattered into (the other elements kept)."""

    get_call, set_call = "fmi3GetFloat64", "fmi3SetFloat64"

    def __init__(self, name: str, fmu, refs):
        self.name, self.n, self.refs = name, len(refs), list(refs)
        self.component = fmu.component
        self.buf = (ctypes.c_double * self.n)()
        get, put = fmu.dll.fmi3GetFloat64, fmu.dll.fmi3SetFloat64
        runs = _whole_variables(self.refs)
        if runs is not None:
            self.vrs = (ctypes.c_uint * len(runs))(*runs)
            self.read = (get, (self.component, self.vrs, len(runs), self.buf, self.n))
            self.write = (put, (self.component, self.vrs, len(runs), self.buf, self.n))
            return
        sizes: dict[int, int] = {}
        for vr, _, size in self.refs:
            sizes.setdefault(vr, size)
        offsets = dict(zip(sizes, itertools.accumulate([0, *sizes.values()])))
        n_values = sum(sizes.values())
        self.vrs = (ctypes.c_uint * len(sizes))(*sizes)
        values = (ctypes.c_double * n_values)()
        whole = np.frombuffer(values, dtype=np.float64)
        mine = np.frombuffer(self.buf, dtype=np.float64)
        index = np.array([offsets[vr] + i for vr, i, _ in self.refs], dtype=np.intp)
        args = (self.component, self.vrs, len(sizes), values, n_values)

        def read() -> int:
            status = get(*args)
            mine[:] = whole[index]
            return status

        def write() -> int:
            status = get(*args)
            if status > 1:
                return status
            whole[index] = mine
            return put(*args)

        self.read, self.write = (read, ()), (write, ())


def _whole_variables(refs: list) -> list[int] | None:
    """The value references of ``refs`` when they are whole variables one after the other
    (each element of a variable, in order; a variable may come again), else None."""
    runs, k = [], 0
    while k < len(refs):
        vr, i, size = refs[k]
        if i != 0 or refs[k : k + size] != [(vr, j, size) for j in range(size)]:
            return None
        runs.append(vr)
        k += size
    return runs
