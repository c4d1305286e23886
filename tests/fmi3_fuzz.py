"""Drive an FMU's FMI 3.0 C API with bad arguments through ctypes (tests/test_fmi3.py).

usage: python fmi3_fuzz.py REFERENCE_DIR   (the unzipped FMI 3.0 FMU)

Runs every case on the FMI 3.0 ACMSReference FMU's binary and prints one JSON object
{"status": {case: status returned}, "values": {...}, "log": [...]}; a crash ends the process
without it. The cases are those of what the FMI 3.0 layer adds (fmi3_shim.c: instantiation,
array variables and nValues, the independent variable, fmi3DoStep's out-arguments, states
with their time, what the FMU does not offer); the FMI 2.0 layer behind it has its own
fuzz (fmi2_fuzz.py). No Python FMU tooling: ctypes on binaries/x86_64-linux/<model>.so.
"""

from __future__ import annotations

import ctypes as C
import json
import struct
import sys
from pathlib import Path

from fuzz_binary import LOG, BinaryFMU, record

LOG_MESSAGE = C.CFUNCTYPE(None, C.c_void_p, C.c_int, C.c_char_p, C.c_char_p)


@LOG_MESSAGE
def _log(env, status, category, message):
    record(status, message)


VR = C.c_uint32
B = C.c_bool


class FMU(BinaryFMU):
    def __init__(self, root: Path):
        super().__init__(root, "x86_64-linux")
        self.vr, self.size = {}, {}
        for v in self.md.find("ModelVariables"):
            self.vr[v.get("name")] = int(v.get("valueReference"))
            dim = v.find("Dimension")
            self.size[v.get("name")] = int(dim.get("start")) if dim is not None else 1
        f = self.lib
        f.fmi3InstantiateCoSimulation.restype = C.c_void_p
        f.fmi3InstantiateCoSimulation.argtypes = [
            C.c_char_p,
            C.c_char_p,
            C.c_char_p,
            B,
            B,
            B,
            B,
            C.c_void_p,
            C.c_size_t,
            C.c_void_p,
            LOG_MESSAGE,
            C.c_void_p,
        ]
        for kind in ("ModelExchange", "ScheduledExecution"):
            getattr(f, f"fmi3Instantiate{kind}").restype = C.c_void_p
        f.fmi3InstantiateModelExchange.argtypes = [C.c_char_p, C.c_char_p, C.c_char_p, B, B, C.c_void_p, LOG_MESSAGE]
        f.fmi3FreeInstance.argtypes = [C.c_void_p]
        f.fmi3FreeInstance.restype = None
        f.fmi3EnterInitializationMode.argtypes = [C.c_void_p, B, C.c_double, C.c_double, B, C.c_double]
        for name in ("ExitInitializationMode", "Terminate", "EnterEventMode", "EnterStepMode"):
            getattr(f, "fmi3" + name).argtypes = [C.c_void_p]
        for name in ("GetFloat64", "SetFloat64", "GetInt32", "SetInt32", "GetFloat32", "GetString", "SetBoolean"):
            getattr(f, "fmi3" + name).argtypes = [C.c_void_p, C.c_void_p, C.c_size_t, C.c_void_p, C.c_size_t]
        f.fmi3DoStep.argtypes = [C.c_void_p, C.c_double, C.c_double, B, C.c_void_p, C.c_void_p, C.c_void_p, C.c_void_p]
        f.fmi3SetTime.argtypes = [C.c_void_p, C.c_double]
        f.fmi3GetFMUState.argtypes = [C.c_void_p, C.c_void_p]
        f.fmi3SetFMUState.argtypes = [C.c_void_p, C.c_void_p]
        f.fmi3FreeFMUState.argtypes = [C.c_void_p, C.c_void_p]
        f.fmi3SerializedFMUStateSize.argtypes = [C.c_void_p, C.c_void_p, C.POINTER(C.c_size_t)]
        f.fmi3SerializeFMUState.argtypes = [C.c_void_p, C.c_void_p, C.c_char_p, C.c_size_t]
        f.fmi3DeserializeFMUState.argtypes = [C.c_void_p, C.c_char_p, C.c_size_t, C.c_void_p]

    @property
    def resources(self) -> bytes:
        return str(self.root / "resources").encode() + b"/"

    def instantiate(self, name=b"fuzz", token=None, path=None, event_mode=False, required=0, log=True):
        needed = (VR * max(required, 1))(0)
        return self.lib.fmi3InstantiateCoSimulation(
            name,
            self.token if token is None else token,
            self.resources if path is None else path,
            False,
            True,
            event_mode,
            False,
            needed if required else None,
            required,
            None,
            _log if log else LOG_MESSAGE(),
            None,
        )

    def stepping(self, sets: dict | None = None) -> tuple[int, int]:
        """An instance in Step Mode at t = 0, and the status of its exitInitializationMode."""
        c = self.instantiate()
        assert c, LOG[-3:]
        assert self.lib.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == 0
        for name, value in (sets or {}).items():
            assert self.set(c, name, [value]) == 0
        return c, self.lib.fmi3ExitInitializationMode(c)

    def refs(self, *names):
        return (VR * len(names))(*(self.vr[n] for n in names))

    def get(self, c, *names, n_values=None) -> tuple[int, list[float]]:
        n = sum(self.size[x] for x in names) if n_values is None else n_values
        out = (C.c_double * max(n, 1))()
        return self.lib.fmi3GetFloat64(c, self.refs(*names), len(names), out, n), list(out)[:n]

    def set(self, c, name, values) -> int:
        buf = (C.c_double * len(values))(*values)
        return self.lib.fmi3SetFloat64(c, self.refs(name), 1, buf, len(values))

    def step(self, c, t, h=0.01) -> tuple[int, float]:
        flags = [B(), B(), B()]
        last = C.c_double(-1.0)
        status = self.lib.fmi3DoStep(c, t, h, True, *(C.byref(x) for x in flags), C.byref(last))
        return status, last.value

    def serialize(self, c, state) -> tuple[int, bytes]:
        size = C.c_size_t()
        s = self.lib.fmi3SerializedFMUStateSize(c, state, C.byref(size))
        buf = C.create_string_buffer(size.value)
        return max(s, self.lib.fmi3SerializeFMUState(c, state, buf, size)), buf.raw

    def deserialize_and_set(self, c, data: bytes) -> int:
        state = C.c_void_p()
        d = self.lib.fmi3DeserializeFMUState(c, data, len(data), C.byref(state))
        s = self.lib.fmi3SetFMUState(c, state) if d == 0 else d
        self.lib.fmi3FreeFMUState(c, C.byref(state))
        return max(d, s)


def main(reference_dir: str) -> tuple[dict[str, int], dict[str, object]]:
    ref = FMU(Path(reference_dir))
    f = ref.lib
    out: dict[str, int] = {}
    values: dict[str, object] = {}
    bad_utf8 = b"\xff\xfe bad"
    # --- fmi3Instantiate*: NULL (0) for each refused argument
    c = ref.instantiate()
    out["instantiate ok"] = int(bool(c))
    f.fmi3FreeInstance(c)
    c = ref.instantiate(log=False)
    out["instantiate without a log callback"] = int(bool(c))
    f.fmi3FreeInstance(c)
    out["instantiate NULL name"] = int(bool(ref.instantiate(name=None)))
    out["instantiate wrong token"] = int(bool(ref.instantiate(token=b"{00000000-0000-0000-0000-000000000000}")))
    out["instantiate NULL resources"] = int(
        bool(
            f.fmi3InstantiateCoSimulation(
                b"fuzz", ref.token, None, False, False, False, False, None, 0, None, _log, None
            )
        )
    )
    out["instantiate relative resources"] = int(bool(ref.instantiate(path=b"resources/")))
    out["instantiate missing resources"] = int(bool(ref.instantiate(path=b"/nonexistent/resources/")))
    out["instantiate non-UTF-8 resources"] = int(bool(ref.instantiate(path=b"/" + bad_utf8 + b"/")))
    out["instantiate event mode"] = int(bool(ref.instantiate(event_mode=True)))
    out["instantiate intermediate variables"] = int(bool(ref.instantiate(required=1)))
    out["instantiate Model Exchange"] = int(
        bool(f.fmi3InstantiateModelExchange(b"fuzz", ref.token, ref.resources, False, False, None, _log))
    )
    # --- array variables, nValues, the independent variable
    c, status = ref.stepping()
    out["exit initialization"] = status
    out["get time"], values["time at start"] = ref.get(c, "time")
    out["get array"], xi_d = ref.get(c, "xi_d")
    out["get array and time"], both = ref.get(c, "time", "xi_d")
    values["array and time agree"] = both == values["time at start"] + xi_d
    out["get array short nValues"] = ref.get(c, "xi_d", n_values=7)[0]
    out["get array long nValues"] = ref.get(c, "xi_d", n_values=9)[0]
    out["get array and time short nValues"] = ref.get(c, "time", "xi_d", n_values=8)[0]
    out["get unknown value reference"] = f.fmi3GetFloat64(c, C.byref(VR(99999)), 1, (C.c_double * 1)(), 1)
    out["get Int32 variable as Float64"] = f.fmi3GetFloat64(c, ref.refs("kind"), 1, (C.c_double * 1)(), 1)
    out["get NULL arrays"] = f.fmi3GetFloat64(c, None, 2, None, 2)
    out["get Int32"] = f.fmi3GetInt32(c, ref.refs("kind"), 1, (C.c_int32 * 1)(), 1)
    out["get Float32 of a variable"] = f.fmi3GetFloat32(c, ref.refs("xi_d"), 1, (C.c_float * 8)(), 8)
    out["get String none"] = f.fmi3GetString(c, None, 0, None, 0)
    out["get Float64 none"] = f.fmi3GetFloat64(c, None, 0, None, 0)
    out["set Boolean none"] = f.fmi3SetBoolean(c, None, 0, None, 0)
    out["NULL instance get"] = f.fmi3GetFloat64(None, ref.refs("time"), 1, (C.c_double * 1)(), 1)
    # --- fmi3DoStep
    flags = [B(), B(), B()]
    out["doStep NULL out-arguments"] = f.fmi3DoStep(c, 0.0, 0.01, True, None, None, None, None)
    out["doStep"], values["lastSuccessfulTime"] = ref.step(c, 0.0)
    values["time after a step"] = ref.get(c, "time")[1]
    out["doStep wrong time"], values["lastSuccessfulTime of a discarded step"] = ref.step(c, 5.0)
    out["NULL instance doStep"] = f.fmi3DoStep(
        None, 0.0, 0.01, True, *(C.byref(x) for x in flags), C.byref(C.c_double())
    )
    # --- what this FMU does not offer
    out["enterEventMode"] = f.fmi3EnterEventMode(c)
    out["enterStepMode"] = f.fmi3EnterStepMode(c)
    out["setTime (Model Exchange)"] = f.fmi3SetTime(c, 0.0)
    # --- FMU states carry the time; bad ones refused
    state = C.c_void_p()
    out["getFMUState"] = f.fmi3GetFMUState(c, C.byref(state))  # at t = 0.01
    out["serialize"], good = ref.serialize(c, state)
    values["serialized time"] = struct.unpack("<d", good[:8])[0]
    ref.step(c, 0.01)
    out["setFMUState own"] = f.fmi3SetFMUState(c, state)
    values["time after setFMUState"] = ref.get(c, "time")[1]
    out["doStep after setFMUState"], _ = ref.step(c, 0.01)
    out["deserialize+set own"] = ref.deserialize_and_set(c, good)
    values["time after deserialize"] = ref.get(c, "time")[1]
    out["freeFMUState"] = f.fmi3FreeFMUState(c, C.byref(state))
    out["setFMUState NULL"] = f.fmi3SetFMUState(c, None)
    out["setFMUState garbage pointer"] = f.fmi3SetFMUState(c, C.c_void_p(0xDEADBEEF))
    out["serialize into 4 bytes"] = f.fmi3SerializeFMUState(c, None, C.create_string_buffer(4), 4)
    out["deserialize 4 bytes"] = ref.deserialize_and_set(c, b"\x00" * 4)
    out["deserialize NaN time"] = ref.deserialize_and_set(c, struct.pack("<d", float("nan")) + good[8:])
    out["deserialize+set garbage after the time"] = ref.deserialize_and_set(c, good[:8] + b"\x00garbage" * 8)
    out["deserialize+set own after crafted"] = ref.deserialize_and_set(c, good)
    # --- refused sets, and FMI's error state
    out["set the independent variable"] = ref.set(c, "time", [1.0])
    out["set an output"] = ref.set(c, "xi_d", [0.0] * 8)
    out["set array short"] = ref.set(c, "helix.radius", [])
    out["set fixed parameter after initialization"] = ref.set(c, "helix.radius", [2.0])
    out["doStep in the error state"], _ = ref.step(c, 0.01)
    out["terminate"] = f.fmi3Terminate(c)
    f.fmi3FreeInstance(c)
    f.fmi3FreeInstance(None)
    # --- a refused initialization: fmi3Error with the parameter's message
    c, status = ref.stepping({"helix.period": -1.0})
    out["exit initialization bad parameter"] = status
    out["doStep after bad parameter"], _ = ref.step(c, 0.0)
    out["terminate after bad parameter"] = f.fmi3Terminate(c)
    f.fmi3FreeInstance(c)
    return out, values


if __name__ == "__main__":
    status, values = main(sys.argv[1])
    print(json.dumps({"status": status, "values": values, "log": LOG}))
