"""Runs a list of raw FMI calls on the ACMS FMUs in this process and prints what came back.

    python tests/fmu_calls.py FMU_DIR 'JSON list of calls'

Used by tests/test_fmu_calls.py in a subprocess, so a call that crashes the host shows
as the process's exit code instead of killing pytest. Each call is a list
``[instance, function, *arguments]``; ``[name, "new", model, {parameter: value}]``
instantiates, sets up and initializes (``"init": false`` among the parameters leaves the
instance instantiated, ``"setup": false`` makes no call at all). Prints one JSON object: per call its fmi2Status (and values read),
and every log message; then frees every instance and exits 0.
"""

from __future__ import annotations

import ctypes
import io
import json
import sys
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2FMUstate

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from acms_fmu.cosim.master import Master  # noqa: E402 - the master's logger callbacks


class Instance:
    def __init__(self, fmu_dir: Path, model: str, name: str, messages: list, callbacks):
        md = read_model_description(str(fmu_dir / f"{model}.fmu"))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(
            guid=md.guid,
            unzipDirectory=extract(str(fmu_dir / f"{model}.fmu")),
            modelIdentifier=model,
            instanceName=name,
        )
        self.fmu.instantiate(loggingOn=True, callbacks=callbacks)
        self.dll, self.c = self.fmu.dll, self.fmu.component
        self.states: list = []

    def ref(self, v) -> int:
        return self.vr[v] if isinstance(v, str) else int(v)


def refs(inst, vrs):
    return (ctypes.c_uint * len(vrs))(*[inst.ref(v) for v in vrs])


def call(inst: Instance, fn: str, *args):
    """(status, value or None) of one raw FMI call."""
    d, c = inst.dll, inst.c
    if fn in ("getReal", "getInteger", "getBoolean"):
        vrs = args[0]
        buf = ((ctypes.c_double if fn == "getReal" else ctypes.c_int) * len(vrs))()
        status = getattr(d, f"fmi2{fn[0].upper()}{fn[1:]}")(c, refs(inst, vrs), len(vrs), buf)
        return status, list(buf)
    if fn in ("setReal", "setInteger", "setBoolean"):
        vrs, values = args
        buf = ((ctypes.c_double if fn == "setReal" else ctypes.c_int) * len(vrs))(*values)
        return getattr(d, f"fmi2{fn[0].upper()}{fn[1:]}")(c, refs(inst, vrs), len(vrs), buf), None
    if fn == "setupExperiment":
        return d.fmi2SetupExperiment(c, 0, 0.0, args[0], 0, 0.0), None
    if fn in ("enterInitializationMode", "exitInitializationMode", "terminate", "reset"):
        return getattr(d, f"fmi2{fn[0].upper()}{fn[1:]}")(c), None
    if fn == "doStep":
        return d.fmi2DoStep(c, float(args[0]), float(args[1]), 1), None
    if fn == "getFMUstate":  # the state is kept as number len(states) - 1
        state = fmi2FMUstate()
        status = d.fmi2GetFMUstate(c, ctypes.byref(state))
        inst.states.append(state)
        return status, len(inst.states) - 1
    if fn == "setFMUstate":  # [owner instance, state number]
        return d.fmi2SetFMUstate(c, INSTANCES[args[0]].states[args[1]]), None
    if fn == "roundTrip":  # serialize state [owner, number] and deserialize it here (as a new state)
        owner = INSTANCES[args[0]]
        return deserialize(inst, serialize(owner, owner.states[args[1]])), len(inst.states) - 1
    if fn == "deserialize":  # bytes given as a latin-1 string
        return deserialize(inst, args[0].encode("latin-1")), len(inst.states) - 1
    if fn == "serialize":  # state number -> the bytes as a latin-1 string
        return 0, serialize(inst, inst.states[args[0]]).decode("latin-1")
    if fn == "tamper":  # state number, npz entry, element (number or variable name), new value
        number, entry, element, value = args
        with np.load(io.BytesIO(serialize(inst, inst.states[number]))) as z:
            arrays = {k: np.array(z[k]) for k in z.files}
        arrays[entry][inst.ref(element)] = value
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        return deserialize(inst, buf.getvalue()), len(inst.states) - 1
    raise ValueError(fn)


def serialize(inst: Instance, state) -> bytes:
    size = ctypes.c_size_t()
    assert inst.dll.fmi2SerializedFMUstateSize(inst.c, state, ctypes.byref(size)) == 0
    blob = ctypes.create_string_buffer(size.value)
    assert inst.dll.fmi2SerializeFMUstate(inst.c, state, blob, size) == 0
    return blob.raw


def deserialize(inst: Instance, data: bytes) -> int:
    state = fmi2FMUstate()
    buf = ctypes.create_string_buffer(data, size=len(data))
    status = inst.dll.fmi2DeSerializeFMUstate(inst.c, buf, len(data), ctypes.byref(state))
    inst.states.append(state)
    return status


INSTANCES: dict[str, Instance] = {}


def main() -> None:
    fmu_dir, calls = Path(sys.argv[1]), json.loads(sys.argv[2])
    messages: list[str] = []
    master = Master.__new__(Master)
    master.messages = messages
    callbacks = master._callbacks()
    results = []
    for name, fn, *args in calls:
        if fn == "new":
            model, params = args[0], dict(args[1]) if len(args) > 1 else {}
            init, setup = params.pop("init", True), params.pop("setup", True)
            inst = INSTANCES[name] = Instance(fmu_dir, model, name, messages, callbacks)
            if setup:
                inst.dll.fmi2SetupExperiment(inst.c, 0, 0.0, 0.0, 0, 0.0)
            for k, v in params.items():
                kind = "setBoolean" if isinstance(v, bool) else "setInteger" if isinstance(v, int) else "setReal"
                call(inst, kind, [k], [v])
            if init:
                results.append(
                    [inst.dll.fmi2EnterInitializationMode(inst.c), inst.dll.fmi2ExitInitializationMode(inst.c)]
                )
            else:
                results.append([])
            continue
        status, value = call(INSTANCES[name], fn, *args)
        results.append([status, value])
    for inst in INSTANCES.values():
        inst.dll.fmi2FreeInstance(inst.c)
    print(json.dumps({"results": results, "messages": messages}))


if __name__ == "__main__":
    main()
