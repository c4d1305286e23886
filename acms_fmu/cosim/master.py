"""The co-simulation master: the three FMUs stepped by fmpy's ``FMU2Slave``.

Ordering of one communication step from t_k to t_k+1 (``ordering``):

- ``"gauss-seidel"`` (default): inputs are set component by component in the order
  reference -> controller -> plant, each from the outputs its sources have at t_k (the
  controller's outputs are a direct feedthrough, so the thrusts applied over
  [t_k, t_k+1] already see the plant's state at t_k); then every FMU steps. This is the
  ordering of the in-process loop (``acms simulate``), which it reproduces.
- ``"jacobi"``: every connected output is read first, then every input is set, then
  every FMU steps: a feedthrough output reaches its destination one step later. This is
  what libcosim's fixed-step algorithm does.

Values cross with preallocated ctypes arrays (one fmi2GetReal / fmi2SetReal per
component pair and step).
"""
from __future__ import annotations

import ctypes
import math
import shutil
import tempfile
from pathlib import Path

import numpy as np

from .ports import CosimError, Port, callback_functions, release_callbacks
from .system import System

ORDERINGS = ("gauss-seidel", "jacobi")
DEFAULT_ORDER = ("reference", "controller", "plant")


def forget_import_paths(root: Path, modules: list[str] = ()) -> None:
    """Drop sys.path entries under root (pythonfmu's builder and FMU instances add their
    folders and leave them), the named entry modules, and stale import caches: a later
    FMU instance must import its entry script from its own resources, not a deleted folder."""
    import importlib
    import sys

    root = str(Path(root).resolve())
    sys.path[:] = [p for p in sys.path if not str(Path(p).resolve()).startswith(root)]
    for key in [k for k in sys.path_importer_cache if k and str(Path(k).resolve()).startswith(root)]:
        del sys.path_importer_cache[key]
    for m in modules:
        sys.modules.pop(m, None)
    importlib.invalidate_caches()


class Master:
    """Loads a :class:`~acms_fmu.cosim.system.System`, initializes its FMUs and steps them at a fixed step."""

    def __init__(self, system: System, step: float, ordering: str = "gauss-seidel",
                 order: tuple[str, ...] = DEFAULT_ORDER):
        from fmpy import extract, read_model_description

        if ordering not in ORDERINGS:
            raise ValueError(f"ordering = {ordering!r} is invalid: must be one of {ORDERINGS}")
        if not (step > 0 and math.isfinite(step)):
            raise ValueError(f"step = {step!r} must be a finite number > 0")
        self.system, self.step, self.ordering = system, float(step), ordering
        self.order = [c for c in order if c in system.components] + \
            [c for c in system.components if c not in order]
        self._tmp = tempfile.mkdtemp(prefix="acms_cosim_")
        self.md, self.fmus, self.vr, self._unzipped = {}, {}, {}, {}
        self._live: dict = {}  # instantiated and not yet freed: what close() frees, once
        self.messages: list[str] = []
        self._cb = None
        try:
            for name, path in system.components.items():
                md = read_model_description(str(path))
                self._unzipped[name] = extract(str(path), unzipdir=str(Path(self._tmp) / name))
                self.md[name] = md
                self.vr[name] = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
            self._start()
        except BaseException:
            self.close()  # a half-made Master frees what it instantiated and its extraction
            raise

    def _start(self) -> None:
        """Instantiate and initialize every FMU from its extracted directory at the start time."""
        from fmpy.fmi2 import FMU2Slave

        for name, md in self.md.items():
            self.fmus[name] = FMU2Slave(guid=md.guid, unzipDirectory=self._unzipped[name],
                                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.time = self.system.start_time
        # batched transfers: for each destination, per source the connected (from, to) pairs
        self.links: dict[str, list[tuple[Port, Port]]] = {name: [] for name in self.order}
        by_pair: dict[tuple[str, str], list[tuple[int, int]]] = {}
        for a, ca, b, cb in self.system.connections:
            by_pair.setdefault((a, b), []).append((self._ref(a, ca), self._ref(b, cb)))
        self._pairs = by_pair
        self._initialize()
        self._steppers = [(n, self.fmus[n].dll.fmi2DoStep, self.fmus[n].component) for n in self.order]

    def _ref(self, comp: str, var: str) -> int:
        try:
            return self.vr[comp][var][0]
        except KeyError:
            raise ValueError(f"{comp} has no variable {var!r}") from None

    def _callbacks(self):
        return callback_functions(self.messages)

    def _initialize(self) -> None:
        if self._cb is None:  # one per Master: a reset reuses it
            self._cb = self._callbacks()
        for name in self.order:
            fmu = self.fmus[name]
            self._call(name, "instantiate", fmu.instantiate, loggingOn=True, callbacks=self._cb)
            self._live[name] = fmu
            self._call(name, "setupExperiment", fmu.setupExperiment, startTime=self.time)
            for var, value in self.system.parameters.get(name, {}).items():
                vr, typ = self.vr[name].get(var, (None, None))
                if vr is None:
                    raise ValueError(f"{name} has no parameter {var!r}")
                setter = {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean}[typ]
                self._call(name, f"set {var}", setter, [vr], [value])
            self._call(name, "enterInitializationMode", fmu.enterInitializationMode)
        # the components exist now: wire the ports, then propagate initial values in
        # Initialization Mode (reference -> controller -> plant, twice for chains)
        for (a, b), pairs in self._pairs.items():
            src = Port(a, self.fmus[a], [p[0] for p in pairs])
            dst = Port(b, self.fmus[b], [p[1] for p in pairs])
            self.links[b].append((src, dst))
        self._link_list = [link for dest in self.order for link in self.links[dest]]
        self._watch_only: list[Port] = []
        self._watched: set[str] = set()
        self._plan()
        for _ in range(2):
            for src, dst in self._link_list:
                src.get()
                dst.copy_from(src)
                dst.push()
        for name in self.order:
            self._call(name, "exitInitializationMode", self.fmus[name].exitInitializationMode)
        refused = [m for m in self.messages if "initialization refused" in m]
        if refused:
            raise CosimError("\n".join(refused))

    def _call(self, comp, what, fn, *args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except Exception as exc:
            raise CosimError(f"{comp}: {what} failed at t = {self.time:g} s: {exc}{self._last_messages(comp)}") from exc

    def _last_messages(self, comp: str) -> str:
        mine = [m for m in self.messages if m.startswith(f"[{comp}]")][-3:]
        return "".join(f"\n  {m}" for m in mine)

    def port(self, comp: str, names: list[str]) -> Port:
        """A batched reader/writer of named real variables of one component."""
        return Port(comp, self.fmus[comp], [self._ref(comp, n) for n in names])

    def watch(self, comp: str, names: list[str]) -> np.ndarray:
        """A view of named real variables of ``comp`` as :meth:`exchange` leaves them.

        The variables ride along with the first transfer that reads ``comp``'s outputs (one
        fmi2GetReal for both, at the moment the ordering reads them); a component that feeds
        nobody gets a read of its own at the end of the exchange. The view's contents change
        in place at every exchange.
        """
        if comp in self._watched:  # a second call would leave the first view unrefreshed
            raise ValueError(f"{comp} is already watched: watch all its variables in one call")
        self._watched.add(comp)
        vrs = [self._ref(comp, n) for n in names]
        for i, (src, dst) in enumerate(self._link_list):
            if src.name == comp:
                start = src.n
                grown = Port(comp, self.fmus[comp], list(src.vrs) + vrs)
                self._link_list[i] = (grown, dst)
                self._plan()
                return np.frombuffer(grown.buf, dtype=np.float64)[start:]
        port = Port(comp, self.fmus[comp], vrs)
        self._watch_only.append(port)
        return np.frombuffer(port.buf, dtype=np.float64)

    def _plan(self) -> None:
        """The exchange as flat tuples: one step of the loop touches no attribute."""
        self._transfers = [(s._get, s.component, s.vrs, s.n, s.buf, d._set, d.component, d.vrs, d.n, d.buf, 8 * d.n,
                            s.name, d.name) for s, d in self._link_list]

    def _failed(self, call: str, comp: str) -> CosimError:
        """comp's call refused (an FMU that computes its outputs when they are read refuses
        the read: its reason and the user's traceback, as for doStep)."""
        why, traceback = self._refusal(comp)
        return CosimError(f"{comp}: {call} failed at t = {self.time:g} s{why}{self._last_messages(comp)}", traceback)

    def exchange(self) -> None:
        """Propagate connected values at the current communication point."""
        memmove = ctypes.memmove
        if self.ordering == "gauss-seidel":
            for get, sc, svr, sn, sbuf, put, dc, dvr, dn, dbuf, nbytes, sname, dname in self._transfers:
                if get(sc, svr, sn, sbuf) > 1:
                    raise self._failed("fmi2GetReal", sname)
                memmove(dbuf, sbuf, nbytes)
                if put(dc, dvr, dn, dbuf) > 1:
                    raise self._failed("fmi2SetReal", dname)
        else:  # every source is read before any destination is written
            for get, sc, svr, sn, sbuf, put, dc, dvr, dn, dbuf, nbytes, sname, dname in self._transfers:
                if get(sc, svr, sn, sbuf) > 1:
                    raise self._failed("fmi2GetReal", sname)
            for get, sc, svr, sn, sbuf, put, dc, dvr, dn, dbuf, nbytes, sname, dname in self._transfers:
                memmove(dbuf, sbuf, nbytes)
                if put(dc, dvr, dn, dbuf) > 1:
                    raise self._failed("fmi2SetReal", dname)
        for port in self._watch_only:
            port.get()

    def do_step(self) -> None:
        t, h = self.time, self.step
        for name, do_step, component in self._steppers:
            status = do_step(component, t, h, 1)
            if status != 0:
                why, traceback = self._refusal(name)
                raise CosimError(f"{name}: doStep from t = {t:g} s refused (status {status}){why}"
                                 f"{self._last_messages(name)}", traceback)
        self.time = t + h

    def _refusal(self, comp: str) -> tuple[str, str]:
        """Why comp refused: ": " and the first line of its last log message (a run's reason
        is one line), and the lines after it (the FMU of a user's class logs the user's
        traceback there: fmu.plugin)."""
        tag = f"[{comp}] "
        mine = [m for m in self.messages if m.startswith(tag)]
        if not mine:
            return "", ""
        first, _, rest = mine[-1][len(tag):].partition("\n")
        return f": {first}", rest

    def _free(self) -> None:
        """Terminate and free every live instance, each once (a second fmi2FreeInstance of
        one instance is a use after free: a segfault)."""
        if not self._live:
            return
        while self._live:
            _, fmu = self._live.popitem()
            try:
                fmu.terminate()
            except Exception:
                pass  # an instance that never initialized, or refused a step, is freed all the same
            fmu.freeInstance()
        forget_import_paths(Path(self._tmp))

    def reset(self) -> None:
        """Fresh instances at the start time, from the FMUs extracted at construction: an
        FMU binary stays mapped for the process's life (the bootstrap pins it), so
        extracting again would map one more copy per reset. Ports and watches made before
        belong to the freed instances: make them again."""
        if self._tmp is None:
            raise CosimError("reset of a closed Master: its FMUs' extraction is gone")
        self._free()
        self.messages.clear()
        self._start()

    def remove_extraction(self) -> None:
        """Delete the FMUs' extraction without freeing the instances: for a process about to
        end (os._exit) while a thread is inside an FMU call (cosim.deadline); the loaded
        binaries stay mapped. The Master is unusable after it."""
        if self._tmp:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def close(self) -> None:
        """Free the instances and the extraction; idempotent, and safe on a Master whose
        construction failed half-way."""
        self._free()
        if self._cb is not None:
            release_callbacks(self._cb)
        if self._tmp:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
