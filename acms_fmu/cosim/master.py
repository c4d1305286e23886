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

import contextlib
import ctypes
import functools
import itertools
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..sim.output import COMPLETED, Progress, RunEnd, run_status
from ..model.params import ACMSParams, ParameterError
from ..sim.report import Recorder, compute_metrics, write_outputs
from ..sim.scenario import Scenario
from .ssp import COMPONENTS, System, closed_loop_connections, read_ssp, write_ssp

ORDERINGS = ("gauss-seidel", "jacobi")
DEFAULT_ORDER = ("reference", "controller", "plant")
KIND = {"hover": 0, "helix": 1, "infinity": 2}


# fmi2 callback structures handed to FMUs. pythonfmu's library keeps using the logger of an
# instance after fmi2FreeInstance (seen as crashes in the next fmi2Instantiate), so they
# live as long as the process: one per Master (a reset reuses it), each naming its Master's
# message list by a number in componentEnvironment, and one logger function for all that
# holds no Master (a bound method would keep every Master and its FMUs alive for ever).
_CALLBACKS: list = []
_SINKS: dict[int, list] = {}  # componentEnvironment -> messages, until the Master closes
_SINK_KEYS = itertools.count(1)  # 0 would be a NULL componentEnvironment


class CosimError(RuntimeError):
    """An FMU refused a call; the message names the component, the call and the time."""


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


def scenario_parameters(scenario: Scenario, builtin_controller: bool = True) -> dict[str, dict]:
    """FMU parameter values {component: {variable: value}} for a scenario. The controller's
    gains are ACMSController's (bandwidths only); ``builtin_controller=False`` does not
    check them, for a controller FMU of one's own (which takes those it declares)."""
    def physical(params, prefix=""):
        out = {}
        for section, values in params.to_dict().items():
            for name, v in values.items():
                key = f"{section}.{name}"
                if key in ("rotors.count", "rotors.spin_signs"):
                    continue
                if isinstance(v, list):
                    out.update({f"{prefix}{key}[{i + 1}]": float(x) for i, x in enumerate(v)})
                else:
                    out[prefix + key] = v if isinstance(v, (bool, int)) else float(v)
        return out

    s = scenario.integrator
    plant = physical(scenario.plant)
    plant.update({f"initial.xi[{i + 1}]": float(x) for i, x in enumerate(scenario.initial_xi)})
    plant.update({"integrator.method": 0 if s.method == "rk4" else 1, "integrator.max_step": s.max_step,
                  "integrator.rtol": s.rtol, "integrator.atol": s.atol})
    ctrl = physical(scenario.nominal_params(), "nominal.")
    g = scenario.gains
    if builtin_controller and (g.lam or g.kp or g.kv or g.k_pi):
        raise ValueError("the controller FMU takes gains as bandwidths: explicit lam/kp/kv/k_pi are in-process only")
    ctrl.update({f"gains.bandwidth[{i + 1}]": float(x) for i, x in enumerate(g.bandwidth)})
    ctrl.update({f"gains.delta_max[{i + 1}]": float(x) for i, x in enumerate(g.delta_max)})
    ctrl["gains.adaptation"] = bool(g.adaptation)
    ctrl["tendon_rule"] = 0 if scenario.tendon_rule == "force-sector" else 1
    traj = dict(scenario.trajectory)
    kind = traj.pop("kind")
    ref = {"kind": KIND[kind]}
    for k, v in traj.items():
        if isinstance(v, (list, tuple)):
            ref.update({f"{kind}.{k}[{i + 1}]": float(x) for i, x in enumerate(v)})
        else:
            ref[f"{kind}.{k}"] = float(v)
    return {"reference": ref, "controller": ctrl, "plant": plant}


def scenario_system(scenario: Scenario, fmu_dir: Path, controller_fmu: Path | None = None) -> System:
    """The closed loop of the scenario from the FMUs in fmu_dir; ``controller_fmu`` (an FMU
    with the controller interface, see cosim/controller_fmu.py) replaces ACMSController."""
    if scenario.trajectory_class:
        raise ParameterError(f"trajectory.class = {scenario.trajectory_class!r} runs in process only (acms simulate): "
                             "the reference FMU flies trajectory.kind")
    if scenario.controller_class and controller_fmu is None:
        raise ParameterError(f"controller.class = {scenario.controller_class!r} runs in process only (acms simulate); "
                             f"through the FMUs: acms build-controller-fmu {scenario.controller_class} --out c.fmu, "
                             "then --controller-fmu c.fmu")
    fmu_dir = Path(fmu_dir)
    comps = {name: fmu_dir / f"{cls}.fmu" for name, cls in COMPONENTS.items()
             if controller_fmu is None or name != "controller"}
    missing = [str(p) for p in comps.values() if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"FMUs not built: {', '.join(missing)} (run: acms build-fmus --out {fmu_dir})")
    for p in comps.values():
        check_fmu(p)
    system = System(comps, closed_loop_connections(scenario.plant.rotors.count),
                    scenario_parameters(scenario, builtin_controller=controller_fmu is None), 0.0, scenario.duration,
                    scenario.name)
    if controller_fmu is not None:
        use_controller_fmu(system, controller_fmu)
    return system


def use_controller_fmu(system: System, controller_fmu: Path) -> None:
    """Make ``controller_fmu`` the system's controller, checked for the controller interface
    (refused naming a missing variable); of the controller's parameter values it keeps
    those the FMU declares."""
    from .controller_fmu import check_controller_fmu, declared_parameters

    path = Path(controller_fmu)
    if not path.is_file():
        raise FileNotFoundError(f"--controller-fmu {path}: no such FMU")
    check_fmu(path, f"--controller-fmu {path}")
    variables = check_controller_fmu(path, rotor_count(system))
    system.components["controller"] = path
    system.parameters["controller"] = declared_parameters(system.parameters.get("controller", {}), variables)


def check_fmu(path: Path, label: str | None = None) -> None:
    """Refuse, in one line naming it, a file that is not a readable FMU (corrupt, truncated,
    not a zip, no modelDescription.xml, or a description fmpy cannot read)."""
    import zipfile

    from fmpy import read_model_description

    label = label or str(path)
    if not zipfile.is_zipfile(path):
        raise CosimError(f"{label}: not an FMU (not a zip archive: corrupt or truncated?)")
    try:
        with zipfile.ZipFile(path) as z:
            if "modelDescription.xml" not in z.namelist():
                raise CosimError(f"{label}: not an FMU (no modelDescription.xml)")
            bad = z.testzip()
        if bad is not None:
            raise CosimError(f"{label}: corrupt FMU ({bad} fails its checksum)")
        read_model_description(str(path))
    except CosimError:
        raise
    except Exception as exc:  # zlib errors, XML errors, fmpy's validation
        raise CosimError(f"{label}: unreadable FMU: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") \
            from None


def build_fmus(dest: Path) -> list[Path]:
    """The three FMUs and ACMS.ssp (the helix scenario's parameters) in dest."""
    from ..fmu.build import build_all
    from ..sim.scenario import load_scenario

    dest = Path(dest)
    paths = build_all(dest)
    system = scenario_system(load_scenario("helix"), dest)
    paths.append(write_ssp(dest / "ACMS.ssp", system))
    return paths


class _Port:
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

    def copy_from(self, src: "_Port") -> None:
        ctypes.memmove(self.buf, src.buf, 8 * self.n)

    def array(self) -> np.ndarray:
        return np.frombuffer(self.get(), dtype=np.float64).copy()


class Master:
    """Loads a :class:`System`, initializes its FMUs and steps them at a fixed step."""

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
        self.links: dict[str, list[tuple[_Port, _Port]]] = {name: [] for name in self.order}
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
        from fmpy.fmi2 import fmi2CallbackFunctions
        cb = fmi2CallbackFunctions()
        cb.logger, cb.allocateMemory, cb.freeMemory = _functions()
        cb.componentEnvironment = next(_SINK_KEYS)
        _SINKS[cb.componentEnvironment] = self.messages
        _CALLBACKS.append(cb)
        return cb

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
            src = _Port(a, self.fmus[a], [p[0] for p in pairs])
            dst = _Port(b, self.fmus[b], [p[1] for p in pairs])
            self.links[b].append((src, dst))
        self._link_list = [link for dest in self.order for link in self.links[dest]]
        self._watch_only: list[_Port] = []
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

    def port(self, comp: str, names: list[str]) -> _Port:
        """A batched reader/writer of named real variables of one component."""
        return _Port(comp, self.fmus[comp], [self._ref(comp, n) for n in names])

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
                grown = _Port(comp, self.fmus[comp], list(src.vrs) + vrs)
                self._link_list[i] = (grown, dst)
                self._plan()
                return np.frombuffer(grown.buf, dtype=np.float64)[start:]
        port = _Port(comp, self.fmus[comp], vrs)
        self._watch_only.append(port)
        return np.frombuffer(port.buf, dtype=np.float64)

    def _plan(self) -> None:
        """The exchange as flat tuples: one step of the loop touches no attribute."""
        self._transfers = [(s._get, s.component, s.vrs, s.n, s.buf, d._set, d.component, d.vrs, d.n, d.buf, 8 * d.n,
                            s.name, d.name) for s, d in self._link_list]

    def _failed(self, call: str, comp: str) -> CosimError:
        return CosimError(f"{comp}: {call} failed at t = {self.time:g} s{self._last_messages(comp)}")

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
                raise CosimError(f"{name}: doStep from t = {t:g} s refused (status {status}){self._last_messages(name)}")
        self.time = t + h

    def _free(self) -> None:
        """Terminate and free every live instance, each once (a second fmi2FreeInstance of
        one instance is a use after free: a segfault)."""
        from ..fmu.build import forget_import_paths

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

    def close(self) -> None:
        """Free the instances and the extraction; idempotent, and safe on a Master whose
        construction failed half-way."""
        self._free()
        if self._cb is not None:
            _SINKS.pop(self._cb.componentEnvironment, None)
        if self._tmp:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def rotor_count(system: System) -> int:
    """The number of thrusts the controller sends the plant."""
    return sum(1 for c in system.connections if c[0] == "controller" and c[1].startswith("thrust["))


def run_cosim(system: System, step: float, transient: float, ordering: str = "gauss-seidel",
              progress: bool | None = None, duration: float | None = None, started=None,
              master: Master | None = None) -> tuple[Recorder, dict]:
    """Run the closed loop of FMUs; returns the recorded rows and metrics (as ``acms simulate``).

    ``master``: a Master of the same FMUs to reuse (campaigns: no extraction per run); it is
    reset with this system's parameters and left open.

    Each row holds the values the exchange at t_k transferred: under Jacobi the thrusts
    and tensions are those the plant integrates over [t_k, t_k+1], computed from the
    controller's inputs of t_k-1.
    """
    stop = system.start_time + (duration if duration is not None else system.stop_time - system.start_time)
    steps = int(round((stop - system.start_time) / step))
    n_rotors = rotor_count(system)
    names8 = range(1, 9)
    if master is not None:
        master.system, master.step, master.ordering = system, float(step), ordering
        master.reset()
    with contextlib.nullcontext(master) if master is not None else Master(system, step, ordering) as m:
        rec = Recorder(n_rotors, steps)
        plant = m.watch("plant", [f"xi[{i}]" for i in names8] + [f"xi_dot[{i}]" for i in names8]
                        + [f"arm.tip_position[{i}]" for i in (1, 2, 3)])
        ref = m.watch("reference", [f"xi_d[{i}]" for i in names8])
        recorded = ([f"thrust[{i}]" for i in range(1, n_rotors + 1)] + [f"tension[{i}]" for i in (1, 2, 3)]
                    + [f"delta[{i}]" for i in names8] + ["thrust_saturated", "tension_clipped"])
        present = [k for k, name in enumerate(recorded) if name in m.vr["controller"]]
        ctrl = m.watch("controller", [recorded[k] for k in present])
        fill = None
        if len(present) < len(recorded):  # a controller FMU without the optional outputs: zeros
            watched, ctrl = ctrl, np.zeros(len(recorded))

            def fill():
                ctrl[present] = watched
        for line in m.messages:  # a cold start: the FMUs compiled their kernels (once)
            if " compiled in " in line:
                print(f"acms: {line}", file=sys.stderr)
        if started:
            started()
        bar = Progress(stop - system.start_time, f"cosim {system.name}", enabled=progress)
        wall = time.perf_counter()
        with RunEnd(bar, diverge=(CosimError,)) as end:  # an FMU refused a step: the run diverged
            for k in range(steps + 1):
                if end.stop:
                    break
                m.exchange()
                if fill:
                    fill()
                rec.add_blocks(system.start_time + k * step, plant, ref, ctrl)
                if k == steps:
                    break
                m.do_step()
                bar.update(m.time - system.start_time)
        status, reason = end.status, end.reason
        wall = time.perf_counter() - wall
    # the plant's limit: as the system sets it, else the FMU's default (the parameters' own)
    t_max = float(system.parameters.get("plant", {}).get("rotors.max_thrust", ACMSParams().rotors.max_thrust))
    reached = float(rec.raw[-1, 0]) - system.start_time if rec.k else 0.0
    metrics = {"scenario": system.name, "mode": f"fmu-{ordering}", **run_status(status, reached, reason),
               "duration_s": stop - system.start_time, "controller": Path(system.components["controller"]).name}
    if rec.k:
        metrics.update(compute_metrics(rec.table(), transient, step, t_max, wall,
                                       stop - system.start_time if status == COMPLETED else reached))
    return rec, metrics


def cosim(target: str, out_dir: Path, fmu_dir: Path = Path("fmus"), assignments: list[str] | None = None,
          ordering: str = "gauss-seidel", step: float | None = None, transient: float | None = None,
          duration: float | None = None, progress: bool | None = None, params: str | Path | None = None,
          title: str | None = None, started=None, controller_fmu: Path | None = None) -> tuple[dict, list[Path]]:
    """``acms cosim``: a scenario name or file (FMUs from fmu_dir), or an SSP file. An
    interrupted or diverged run writes what it reached (``metrics["status"]``).

    ``controller_fmu`` replaces the controller FMU (of the scenario's system or of the
    SSP's); the system as run is then written to out_dir/ACMS.ssp (a copy for SSP tools)."""
    from ..sim.scenario import load_scenario

    tmp = None
    scenario = None
    for name, v, positive in (("--step", step, True), ("--duration", duration, True),
                              ("--transient", transient, False)):
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and (v > 0 if positive else v >= 0)):
            raise ParameterError(f"{name} {v!r} is invalid: must be a finite number {'> 0' if positive else '>= 0'} (s)")
    if ordering not in ORDERINGS:
        raise ParameterError(f"--ordering {ordering!r} is invalid: must be one of {', '.join(ORDERINGS)}")
    try:
        if str(target).endswith(".ssp"):
            if assignments or params:
                raise ParameterError("--set and --params apply to scenarios; an SSP carries its own parameter values")
            tmp = tempfile.mkdtemp(prefix="acms_ssp_")
            system = read_ssp(Path(target), Path(tmp))
            for comp, fmu in system.components.items():
                check_fmu(fmu, f"{target}: component {comp!r} ({Path(fmu).relative_to(tmp)})")
            if controller_fmu is not None:
                use_controller_fmu(system, controller_fmu)
            step = 0.01 if step is None else step
            transient = 5.0 if transient is None else transient
        else:
            scenario = load_scenario(target, assignments, params)
            system = scenario_system(scenario, fmu_dir, controller_fmu)
            step = scenario.step if step is None else step
            transient = scenario.transient if transient is None else transient
        length = duration if duration is not None else system.stop_time - system.start_time
        if not (math.isfinite(length) and length > 0):
            raise ParameterError(f"{target}: stopTime - startTime = {length!r} is invalid: must be > 0 (s)")
        if step > length:
            raise ParameterError(f"--step {step:g} is invalid: must not exceed the duration {length:g} s")
        rec, metrics = run_cosim(system, step, transient, ordering, progress, duration, started)
        paths = write_outputs(Path(out_dir), rec, metrics, title or f"{system.name} (FMUs)", transient=transient,
                              scenario=scenario)
        if controller_fmu is not None:
            paths.append(write_ssp(Path(out_dir) / "ACMS.ssp", system))
        return metrics, paths
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)
