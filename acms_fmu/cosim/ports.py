"""The ctypes layer between the master and its FMUs: the fmi2 callbacks (logger,
allocator) handed to every instance, and :class:`Port`, a batch of real variables read
or written with one fmi2GetReal / fmi2SetReal into a preallocated ctypes array."""
from __future__ import annotations

import ctypes
import functools
import itertools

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
    return (fmi2CallbackLoggerTYPE(_log), fmi2CallbackAllocateMemoryTYPE(calloc),
            fmi2CallbackFreeMemoryTYPE(free))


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


class Port:
    """A batch of real variables of one FMU, read or written with one call.

    Calls the FMU's fmi2GetReal / fmi2SetReal directly (fmpy's checked wrappers cost
    about 5 us a call, as much as the transfer) and checks the status itself.
    """

    def __init__(self, name: str, fmu, vrs):
        n = len(vrs)
        self.name, self.n = name, n
        self.component = fmu.component
        self._get, self._set = fmu.dll.fmi2GetReal, fmu.dll.fmi2SetReal
        self.vrs = (ctypes.c_uint * n)(*vrs)
        self.buf = (ctypes.c_double * n)()

    def get(self) -> ctypes.Array:
        status = self._get(self.component, self.vrs, self.n, self.buf)
        if status > 1:
            raise CosimError(f"{self.name}: fmi2GetReal returned status {status}")
        return self.buf

    def set(self, values) -> None:
        self.buf[:] = values
        self.push()

    def push(self) -> None:
        """fmi2SetReal of the buffer as it is."""
        status = self._set(self.component, self.vrs, self.n, self.buf)
        if status > 1:
            raise CosimError(f"{self.name}: fmi2SetReal returned status {status}")

    def copy_from(self, src: "Port") -> None:
        ctypes.memmove(self.buf, src.buf, 8 * self.n)

    def array(self) -> np.ndarray:
        return np.frombuffer(self.get(), dtype=np.float64).copy()
