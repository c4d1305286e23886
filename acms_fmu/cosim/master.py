"""The co-simulation master: the three FMUs stepped by fmpy's ``FMU2Slave``, or its
``FMU3Slave`` for FMI 3.0 FMUs (``acms build-fmus`` writes them to ``fmus/fmi3``).

Ordering of one communication step from t_k to t_k+1 (``ordering``):

- ``"gauss-seidel"`` (default): inputs are set component by component in the order
  reference -> controller -> plant, each from the outputs its sources have at t_k (the
  controller's outputs are a direct feedthrough, so the thrusts applied over
  [t_k, t_k+1] already see the plant's state at t_k); then every FMU steps. This is the
  ordering of the in-process loop (``acms simulate``), which it reproduces.
- ``"jacobi"``: every connected output is read first, then every input is set, then
  every FMU steps: a feedthrough output reaches its destination one step later. This is
  what libcosim's fixed-step algorithm does.

Values cross with preallocated ctypes arrays: one fmi2GetReal per source and one
fmi2SetReal per destination and step (the controller's inputs from the reference and the
plant are set together; fmi3GetFloat64 / fmi3SetFloat64 of whole array variables for
FMI 3.0). Variables are named as in the FMI 2.0 FMUs (``xi[3]``, the SSP's connectors): of
an FMI 3.0 FMU ``xi[3]`` is the third element of its array variable ``xi``.
"""

from __future__ import annotations

import ctypes
import math
import shutil
import tempfile
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .ports import (
    FMI3_TYPES,
    CosimError,
    Port,
    Port3,
    callback_functions,
    element_variables,
    fmi3_logger,
    is_fmi3,
    release_callbacks,
)
from .system import System

ORDERINGS = ("gauss-seidel", "jacobi")
DEFAULT_ORDER = ("reference", "controller", "plant")


def variable_refs(md) -> dict[str, tuple]:
    """{name: (reference, FMI 2.0 type)} of :func:`~acms_fmu.cosim.ports.element_variables`: for FMI 2.0 the value
    reference, for FMI 3.0 (value reference, element index, size)."""
    if not is_fmi3(md):
        return {v.name: (v.valueReference, v.type) for v in md.modelVariables}
    return {
        name: ((v.valueReference, i, size), FMI3_TYPES[v.type]) for name, (v, i, size) in element_variables(md).items()
    }


def _start_values(v, typ: str) -> list:
    """The start values of an FMI 3.0 variable (fmpy keeps the attribute's text)."""
    words = str(v.start).split()
    if typ == "Boolean":
        return [w in ("true", "1") for w in words]
    return [int(w) for w in words] if typ == "Integer" else [float(w) for w in words]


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


class Link(NamedTuple):
    """One source's connected outputs into its destination's port: the ``n`` values from
    ``offset`` of ``dst``'s buffer; ``last``: the last source of that destination (its set
    follows this source's get)."""

    src: Port
    dst: Port
    offset: int
    n: int
    last: bool


class Master:
    """Loads a :class:`~acms_fmu.cosim.system.System`, initializes its FMUs and steps them at a fixed step."""

    def __init__(
        self, system: System, step: float, ordering: str = "gauss-seidel", order: tuple[str, ...] = DEFAULT_ORDER
    ):
        from fmpy import extract, read_model_description

        if ordering not in ORDERINGS:
            raise ValueError(f"ordering = {ordering!r} is invalid: must be one of {ORDERINGS}")
        if not (step > 0 and math.isfinite(step)):
            raise ValueError(f"step = {step!r} must be a finite number > 0")
        self.system, self.step, self.ordering = system, float(step), ordering
        self.order = [c for c in order if c in system.components] + [c for c in system.components if c not in order]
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
                self.vr[name] = variable_refs(md)
            self._start()
        except BaseException:
            self.close()  # a half-made Master frees what it instantiated and its extraction
            raise

    def _start(self) -> None:
        """Instantiate and initialize every FMU from its extracted directory at the start time."""
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        for name, md in self.md.items():
            slave = FMU3Slave if is_fmi3(md) else FMU2Slave
            self.fmus[name] = slave(
                guid=md.guid,
                unzipDirectory=self._unzipped[name],
                modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName=name,
            )
        self.time = self.system.start_time
        # batched transfers: for each destination, per source the connected (from, to) pairs
        by_pair: dict[tuple[str, str], list[tuple[int, int]]] = {}
        for a, ca, b, cb in self.system.connections:
            by_pair.setdefault((a, b), []).append((self._ref(a, ca), self._ref(b, cb)))
        self._pairs = by_pair
        self._initialize()
        self._steppers = [(n, *self._stepper(n)) for n in self.order]

    def _stepper(self, name: str) -> tuple:
        """(doStep C function, its arguments after the step's three): fmi3DoStep's
        out-arguments are preallocated."""
        fmu = self.fmus[name]
        if not is_fmi3(self.md[name]):
            return fmu.dll.fmi2DoStep, fmu.component, ()
        from fmpy.fmi3 import fmi3Boolean, fmi3Float64

        outs = (fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64())  # (a byref keeps its object)
        return fmu.dll.fmi3DoStep, fmu.component, tuple(ctypes.byref(x) for x in outs)

    def _port(self, comp: str, refs: list) -> Port:
        return (Port3 if is_fmi3(self.md[comp]) else Port)(comp, self.fmus[comp], refs)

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
            if is_fmi3(self.md[name]):
                self._initialize_fmi3(name, fmu)
                continue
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
        self._link_list = self._links()
        self._watch_only: list[Port] = []
        self._watched: set[str] = set()
        self._plan()
        for _ in range(2):
            self._gauss_seidel()
        for name in self.order:
            self._call(name, "exitInitializationMode", self.fmus[name].exitInitializationMode)
        refused = [m for m in self.messages if "initialization refused" in m]
        if refused:
            raise CosimError("\n".join(refused))

    def _links(self) -> list[Link]:
        """The transfers in the ordering's order of destinations: each destination's sources
        into one port of its own (one set per destination), ordered by the references they
        set (the controller's xi .. xi_dot then xi_d ..: one run of value references)."""
        feeds: dict[str, list[tuple[str, list]]] = {}
        for (a, b), pairs in self._pairs.items():
            feeds.setdefault(b, []).append((a, pairs))
        links = []
        for b in self.order:
            sources = sorted(feeds.get(b, []), key=lambda f: min(p[1] for p in f[1]))
            if not sources:
                continue
            dst = self._port(b, [p[1] for _, pairs in sources for p in pairs])
            offset = 0
            for k, (a, pairs) in enumerate(sources):
                links.append(Link(self._port(a, [p[0] for p in pairs]), dst, offset, len(pairs), k == len(sources) - 1))
                offset += len(pairs)
        return links

    def _initialize_fmi3(self, name: str, fmu) -> None:
        """Instantiate an FMI 3.0 FMU, set its parameters (an array's elements given set on
        its start values, one set per variable) and enter Initialization Mode at the start."""
        self._call(name, "instantiate", fmu.instantiate, loggingOn=True, logMessage=fmi3_logger(self.messages, name))
        self._live[name] = fmu
        by_var: dict[int, tuple[str, str, list]] = {}
        starts = {v.valueReference: v for v in self.md[name].modelVariables}
        for var, value in self.system.parameters.get(name, {}).items():
            ref, typ = self.vr[name].get(var, (None, None))
            if ref is None:
                raise ValueError(f"{name} has no parameter {var!r}")
            vr, i, _ = ref
            if vr not in by_var:
                by_var[vr] = (starts[vr].name, typ, _start_values(starts[vr], typ))
            by_var[vr][2][i] = value
        for vr, (var, typ, values) in by_var.items():
            setter = {"Real": fmu.setFloat64, "Integer": fmu.setInt32, "Boolean": fmu.setBoolean}[typ]
            self._call(name, f"set {var}", setter, [vr], values)
        self._call(name, "enterInitializationMode", fmu.enterInitializationMode, startTime=self.time)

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
        return self._port(comp, [self._ref(comp, n) for n in names])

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
        for i, link in enumerate(self._link_list):
            if link.src.name == comp:
                start = link.src.n
                grown = self._port(comp, link.src.refs + vrs)
                self._link_list[i] = link._replace(src=grown)
                self._plan()
                return np.frombuffer(grown.buf, dtype=np.float64)[start:]
        port = self._port(comp, vrs)
        self._watch_only.append(port)
        return np.frombuffer(port.buf, dtype=np.float64)

    def _plan(self) -> None:
        """The exchange as flat tuples: one step of the loop touches no attribute."""
        self._transfers = [
            (
                *link.src.read,
                link.src.buf,
                *(link.dst.write if link.last else (None, ())),
                ctypes.addressof(link.dst.buf) + 8 * link.offset,
                8 * link.n,
                link.src,
                link.dst,
            )
            for link in self._link_list
        ]

    def _failed(self, call: str, comp: str) -> CosimError:
        """comp's call refused (an FMU that computes its outputs when they are read refuses
        the read: its reason and the user's traceback, as for doStep)."""
        why, traceback = self._refusal(comp)
        return CosimError(f"{comp}: {call} failed at t = {self.time:g} s{why}{self._last_messages(comp)}", traceback)

    def exchange(self) -> None:
        """Propagate connected values at the current communication point."""
        if self.ordering == "gauss-seidel":
            self._gauss_seidel()
        else:  # every source is read before any destination is written
            memmove = ctypes.memmove
            for get, gargs, sbuf, put, pargs, daddr, nbytes, src, dst in self._transfers:
                if get(*gargs) > 1:
                    raise self._failed(src.get_call, src.name)
            for get, gargs, sbuf, put, pargs, daddr, nbytes, src, dst in self._transfers:
                memmove(daddr, sbuf, nbytes)
                if put is not None and put(*pargs) > 1:
                    raise self._failed(dst.set_call, dst.name)
        for port in self._watch_only:
            port.get()

    def _gauss_seidel(self) -> None:
        """Each destination's sources read, then the destination set, in the ordering's order."""
        memmove = ctypes.memmove
        for get, gargs, sbuf, put, pargs, daddr, nbytes, src, dst in self._transfers:
            if get(*gargs) > 1:
                raise self._failed(src.get_call, src.name)
            memmove(daddr, sbuf, nbytes)
            if put is not None and put(*pargs) > 1:
                raise self._failed(dst.set_call, dst.name)

    def do_step(self) -> None:
        t, h = self.time, self.step
        for name, do_step, component, outs in self._steppers:
            status = do_step(component, t, h, 1, *outs)
            if status != 0:
                why, traceback = self._refusal(name)
                raise CosimError(
                    f"{name}: doStep from t = {t:g} s refused (status {status}){why}{self._last_messages(name)}",
                    traceback,
                )
        self.time = t + h

    def _refusal(self, comp: str) -> tuple[str, str]:
        """Why comp refused: ": " and the first line of its last log message (a run's reason
        is one line), and the lines after it (the FMU of a user's class logs the user's
        traceback there: fmu.plugin)."""
        tag = f"[{comp}] "
        mine = [m for m in self.messages if m.startswith(tag)]
        if not mine:
            return "", ""
        first, _, rest = mine[-1][len(tag) :].partition("\n")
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
