"""The master's guard against an FMU call that does not return: on a stop signal or past a
deadline the run's outputs are written all the same, and the process ends.

Why it takes three layers. The master calls its FMUs in its own thread, through ctypes;
pythonfmu runs an FMU's Python in that same thread. A thread blocked in a call cannot be
interrupted from Python, and a blocked Python thread cannot be killed, so:

1. The FMU of a user's controller class runs the user's code under a time limit itself
   (:mod:`acms_fmu.control.watchdog`, the parameter ``time_limit`` set from the
   scenario's ``controller.time_limit``): an update that blocks refuses the step once the
   limit has passed, and the run ends as diverged at the last good step with its outputs,
   as for any refused step (the reason names the limit).
2. SIGINT and SIGTERM only set a flag that the stepping loop polls at every step
   boundary (:class:`~acms_fmu.sim.output.RunEnd`): the run ends as interrupted with its
   outputs once the call in progress returns.
3. For a call that does not return soon enough (a watchdog waiting out a long limit, an
   FMU of another make without one), :class:`CallGuard`: a monitor thread that knows
   when the main thread entered its current FMU call, and learns of the signals even
   while that thread is inside the call (``signal.set_wakeup_fd``: the interpreter's
   C-level handler writes the signal's number to a socket whatever the main thread
   does). After a signal the main thread has :data:`GRACE_S` to leave its call; a call
   that lasts longer than the deadline (not counting time in numba's compiler: an FMU may
   compile its kernels in its first step) is given up. Then the monitor writes the outputs
   of the rows recorded so far and ends the process with ``os._exit`` (the instances
   cannot be freed while a thread is inside one of them). The rows are not changing
   meanwhile: the main thread holds a lock at all times but inside its FMU calls, and the
   monitor takes that lock before it writes (a main thread that comes back from its call
   then waits for the exit).

What is left: FMU code that holds the GIL while it blocks stops the monitor thread too;
only SIGKILL ends such a process.
"""

from __future__ import annotations

import os
import select
import signal
import socket
import sys
import threading
import time
from typing import Callable

from ..control.watchdog import compile_seconds

#: How long the main thread has, after SIGINT or SIGTERM, to leave the FMU call it is in (s).
GRACE_S = 2.0
#: The deadline of one FMU call beyond the controller's time limit (s): a controller FMU
#: with a watchdog refuses the step at its limit, well before this.
DEADLINE_MARGIN_S = 10.0
#: How often the monitor looks at the call in progress (s).
MONITOR_POLL_S = 0.1


class CallGuard:
    """A monitor of the main thread's FMU calls (use: ``with CallGuard(...) as guard``,
    then ``guard.calling(what, t)`` before and ``guard.returned()`` after each call).

    ``rescue(status, reason)`` is called from the monitor thread when a call is given up
    ("interrupted" after a signal and :data:`GRACE_S`, "diverged" past ``deadline_s``);
    it writes the run's outputs and returns the process's exit status, with which the
    process then ends (``os._exit``)."""

    def __init__(self, deadline_s: float, rescue: Callable[[str, str], int]):
        self.deadline_s, self.rescue = float(deadline_s), rescue
        self._lock = threading.Lock()  # held by the main thread but inside its FMU calls
        # (what, at t in s, since: monotonic s, numba's compile seconds then)
        self._call: tuple[str, float, float, float] | None = None
        self._done = threading.Event()
        self._signal: tuple[int, float] | None = None  # (signal number, when: monotonic s)

    def calling(self, what: str, t: float) -> None:
        """The main thread enters an FMU call (``what`` at simulated time t, s)."""
        compiling = compile_seconds()
        self._call = (what, t, time.monotonic(), compiling)
        self._lock.release()

    def returned(self) -> None:
        """The main thread is back from its FMU call (it waits here if the call was given up)."""
        self._lock.acquire()
        self._call = None

    def __enter__(self) -> "CallGuard":
        compile_seconds()  # its first call imports numba: not inside a call's time
        self._lock.acquire()
        self._wake, wake_w = socket.socketpair()
        wake_w.setblocking(False)
        self._wake_w = wake_w
        try:
            self._previous_fd = signal.set_wakeup_fd(wake_w.fileno(), warn_on_full_buffer=False)
        except ValueError:  # not the main thread: no signals to learn of, the deadline still holds
            self._previous_fd = None
        self._thread = threading.Thread(target=self._watch, name="acms-call-guard", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._done.set()
        if self._previous_fd is not None:
            signal.set_wakeup_fd(self._previous_fd)
        self._lock.release()
        self._thread.join(timeout=2 * MONITOR_POLL_S + 1.0)
        self._wake.close()
        self._wake_w.close()

    def _watch(self) -> None:
        while not self._done.is_set():
            if select.select([self._wake], [], [], MONITOR_POLL_S)[0]:
                data = self._wake.recv(64)
                if data and self._signal is None:
                    self._signal = (data[-1], time.monotonic())
            call, now = self._call, time.monotonic()
            if call is None:
                continue
            what, t, since, compiling = call
            if self._signal is not None and now - max(self._signal[1], since) >= GRACE_S:
                name = "SIGTERM" if self._signal[0] == signal.SIGTERM else "SIGINT (Ctrl-C)"
                self._give_up("interrupted", f"{name}; {what} from t = {t:g} s had not returned {GRACE_S:g} s after it")
            elif now - since - (compile_seconds() - compiling) >= self.deadline_s:
                self._give_up("diverged", f"{what} from t = {t:g} s did not return within {self.deadline_s:g} s")

    def _give_up(self, status: str, reason: str) -> None:
        if not self._lock.acquire(timeout=MONITOR_POLL_S):
            return  # the main thread came back meanwhile
        if self._done.is_set() or self._call is None:
            self._lock.release()
            return
        code = 1
        try:
            code = self.rescue(status, reason)
        except BaseException as exc:  # noqa: BLE001 - the process ends either way: say why the outputs may lack
            print(f"acms: writing the outputs failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)


class _NoGuard:
    """A CallGuard's interface doing nothing (a run without a rescue: a library call, a campaign)."""

    def calling(self, what: str, t: float) -> None:
        pass

    def returned(self) -> None:
        pass


NO_GUARD = _NoGuard()
