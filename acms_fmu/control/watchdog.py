"""A user's code (a controller class's constructor, ``update``, ``warm_up`` and copy) run
under a time limit, with the user's exception kept.

Why a worker thread: a Python thread cannot be stopped from outside, so the caller's
thread (the run's loop, or the host's thread of a controller FMU: pythonfmu calls the
slave in it) never runs user code itself. A worker thread runs it, and the caller waits
at most the time limit, in slices of :data:`POLL_S`, asking ``stop()`` between slices
(the run's loop sets it to its :class:`~acms_fmu.sim.output.RunEnd`'s ``stop``: SIGINT and
SIGTERM only set a flag, and their handlers run during the wait). A call that does not
return in time, or is stopped, is given up: its worker is left to return or block (a
daemon thread, which does not keep the process alive), the next call gets a new worker,
and the caller ends the run at the last good step, writing its outputs; a controller
FMU refuses the step with the reason instead of blocking its host. A call that raises
is reported with the user's exception type, message and traceback.

Time spent in numba's compiler (compiling, or loading its cache) does not count against
the limit: a controller built on this package's kernels compiles them on their first use
on a machine (minutes), in its constructor or first update, and that is not blocking.

What no watchdog in the process can stop: user code that blocks while holding the GIL
(a C extension that does not release it) stops every Python thread; only a signal the
process does not handle (SIGKILL) ends it then. The user's code runs in another thread
than the caller's: per-thread state it sets (``signal.signal``, thread-locals) is the
worker's.
"""

from __future__ import annotations

import queue
import sys
import threading
import time
import traceback
from typing import Any, Callable

from ..validation import check_seconds

#: The default per-call limit (s): generous, as an update takes microseconds to milliseconds;
#: the scenario key controller.time_limit changes it.
DEFAULT_TIME_LIMIT_S = 10.0
#: How often a waiting caller asks whether the run is to stop (s).
POLL_S = 0.05


class UserCodeError(RuntimeError):
    """The user's code failed; the message names the call, ``traceback`` is the user's
    traceback text ("" for a call that did not return)."""

    def __init__(self, message: str, traceback_text: str = ""):
        super().__init__(message)
        self.traceback = traceback_text


class UserCodeRaised(UserCodeError):
    """The user's code raised (the exception is the ``__cause__``)."""


class UserCodeTimedOut(UserCodeError):
    """The user's code did not return within the time limit; ``traceback``: where it was
    then (its worker's stack)."""


class StopRequested(KeyboardInterrupt):
    """The run was asked to stop (SIGINT, SIGTERM) while the user's code ran."""


_compile_clock = None  # the listener, registered at the first compile_seconds()


def compile_seconds() -> float:
    """Seconds any thread has spent in numba's compiler lock (compiling, or loading a
    cached function) since the first call of this function."""
    global _compile_clock
    if _compile_clock is None:
        from numba.core import event  # (here: registering the commands imports no numba)

        class CompileClock(event.Listener):
            def __init__(self):
                self.depth, self.since, self.total = 0, 0.0, 0.0

            def on_start(self, ev) -> None:
                if self.depth == 0:
                    self.since = time.monotonic()
                self.depth += 1

            def on_end(self, ev) -> None:
                self.depth -= 1
                if self.depth == 0:
                    self.total += time.monotonic() - self.since

        _compile_clock = CompileClock()
        event.register("numba:compiler_lock", _compile_clock)
    c = _compile_clock
    return c.total + (time.monotonic() - c.since if c.depth else 0.0)


class _Call:
    __slots__ = ("fn", "args", "kwargs", "done", "ok", "value", "traceback")

    def __init__(self, fn, args, kwargs):
        self.fn, self.args, self.kwargs = fn, args, kwargs
        self.done = threading.Lock()  # held until the call has returned (lighter than an Event)
        self.done.acquire()
        self.ok, self.value, self.traceback = False, None, ""


def _serve(calls: queue.SimpleQueue) -> None:
    """A worker: runs calls until it gets None."""
    while (call := calls.get()) is not None:
        try:
            call.value, call.ok = call.fn(*call.args, **call.kwargs), True
        except BaseException as exc:  # noqa: BLE001 - the user's: reported to the caller, whatever it is
            call.value = exc
            # the user's frames only (this function's frame is the first)
            call.traceback = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__.tb_next))
        call.done.release()


class Watchdog:
    """Runs calls of user code in a worker thread, each under ``time_limit`` (s; refused,
    naming ``key``, unless a finite number > 0). ``stop``: a callable the waiting caller
    asks every :data:`POLL_S`; when it says True the call is given up (StopRequested)."""

    def __init__(self, time_limit: float = DEFAULT_TIME_LIMIT_S, key: str = "controller.time_limit"):
        if time_limit is None:
            raise ValueError(f"{key} must be given")
        check_seconds(key, time_limit)
        self.time_limit, self.key = float(time_limit), key
        self.stop: Callable[[], bool] = lambda: False
        self._calls: queue.SimpleQueue | None = None
        self._worker: threading.Thread | None = None

    def call(self, what: str, fn, *args, **kwargs) -> Any:
        """``fn(*args, **kwargs)`` in the worker: its result, or UserCodeRaised ("WHAT raised
        TYPE: MESSAGE", the traceback kept), UserCodeTimedOut ("WHAT did not return within
        KEY = LIMIT s", numba's compile time not counted) or StopRequested."""
        if self._calls is None:
            self._calls = queue.SimpleQueue()
            self._worker = threading.Thread(target=_serve, args=(self._calls,), name="acms-user-code", daemon=True)
            self._worker.start()
        call = _Call(fn, args, kwargs)
        compiled = compile_seconds()  # (before the call starts: its first call imports numba)
        started = time.monotonic()
        self._calls.put(call)
        used = lambda: time.monotonic() - started - (compile_seconds() - compiled)  # s, not in numba's compiler
        while not call.done.acquire(timeout=min(POLL_S, max(self.time_limit - used(), 0.0))):
            if self.stop():
                self._give_up()
                raise StopRequested(f"stopped while {what} ran")
            if used() >= self.time_limit:
                where = self._give_up()
                raise UserCodeTimedOut(f"{what} did not return within {self.key} = {self.time_limit:g} s", where)
        if not call.ok:
            exc = call.value
            raise UserCodeRaised(f"{what} raised {type(exc).__name__}: {exc}", call.traceback) from exc
        return call.value

    def _give_up(self) -> str:
        """Leave the worker to its call (it ends after it, if it ever returns); returns
        where the call is, as a traceback of the user's frames."""
        frame = sys._current_frames().get(self._worker.ident)
        stack = traceback.extract_stack(frame) if frame is not None else []
        ours = [i for i, f in enumerate(stack) if f.name == _serve.__name__ and f.filename == __file__]
        stack = stack[ours[-1] + 1 :] if ours else stack  # the user's frames, below _serve's
        self._calls.put(None)
        self._calls = None
        if not stack:
            return ""
        return "Where it was when given up (most recent call last):\n" + "".join(traceback.format_list(stack))

    def __del__(self) -> None:
        if self._calls is not None:  # an idle worker ends with its watchdog (a campaign makes many)
            self._calls.put(None)
