"""Drive an FMU's FMI 2.0 C API with bad arguments through ctypes (tests/test_fmi2_layer.py).

usage: python fmi2_fuzz.py REFERENCE_DIR   (the unzipped FMU)
       python fmi2_fuzz.py --direct CONTROLLER_DIR

Runs every case on the ACMSReference FMU's binary (the cheapest to instantiate) and prints one JSON object {case: status returned}; a crash ends the process without it.
With --direct: the values the layer serves from the slave's array (fmi2_shim.c, DirectValues) on
the ACMSController, whose outputs follow its inputs: statuses and the values read.
No Python FMU tooling: ctypes on binaries/linux64/<model>.so, as a C host calls it.
"""

from __future__ import annotations

import ctypes as C
import io
import json
import math
import sys
import zipfile
from pathlib import Path

import numpy as np

from fuzz_binary import LOG, BinaryFMU, record

LOGGER = C.CFUNCTYPE(None, C.c_void_p, C.c_char_p, C.c_int, C.c_char_p, C.c_char_p)


class Callbacks(C.Structure):
    _fields_ = [
        ("logger", LOGGER),
        ("allocateMemory", C.c_void_p),
        ("freeMemory", C.c_void_p),
        ("stepFinished", C.c_void_p),
        ("componentEnvironment", C.c_void_p),
    ]


@LOGGER
def _logger(env, instance, status, category, message):
    record(status, message)


CALLBACKS = Callbacks(_logger, None, None, None, None)
VR = C.c_uint


class FMU(BinaryFMU):
    def __init__(self, root: Path):
        super().__init__(root, "linux64")
        variables = list(self.md.iter("ScalarVariable"))
        self.vr = {v.get("name"): int(v.get("valueReference")) for v in variables}
        self.causality = {v.get("name"): v.get("causality") for v in variables}
        f = self.lib
        f.fmi2Instantiate.restype = C.c_void_p
        f.fmi2Instantiate.argtypes = [C.c_char_p, C.c_int, C.c_char_p, C.c_char_p, C.c_void_p, C.c_int, C.c_int]
        f.fmi2FreeInstance.argtypes = [C.c_void_p]
        f.fmi2FreeInstance.restype = None
        for name in ("fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset"):
            getattr(f, name).argtypes = [C.c_void_p]
        f.fmi2SetupExperiment.argtypes = [C.c_void_p, C.c_int, C.c_double, C.c_double, C.c_int, C.c_double]
        for name in (
            "GetReal",
            "SetReal",
            "GetInteger",
            "SetInteger",
            "GetBoolean",
            "SetBoolean",
            "GetString",
            "SetString",
        ):
            getattr(f, "fmi2" + name).argtypes = [C.c_void_p, C.c_void_p, C.c_size_t, C.c_void_p]
        f.fmi2DoStep.argtypes = [C.c_void_p, C.c_double, C.c_double, C.c_int]
        f.fmi2GetFMUstate.argtypes = [C.c_void_p, C.c_void_p]
        f.fmi2SetFMUstate.argtypes = [C.c_void_p, C.c_void_p]
        f.fmi2FreeFMUstate.argtypes = [C.c_void_p, C.c_void_p]
        f.fmi2SerializedFMUstateSize.argtypes = [C.c_void_p, C.c_void_p, C.POINTER(C.c_size_t)]
        f.fmi2SerializeFMUstate.argtypes = [C.c_void_p, C.c_void_p, C.c_char_p, C.c_size_t]
        f.fmi2DeSerializeFMUstate.argtypes = [C.c_void_p, C.c_char_p, C.c_size_t, C.c_void_p]
        f.fmi2SetDebugLogging.argtypes = [C.c_void_p, C.c_int, C.c_size_t, C.c_void_p]
        f.fmi2GetStatus.argtypes = [C.c_void_p, C.c_int, C.c_void_p]
        f.fmi2SetTime.argtypes = [C.c_void_p, C.c_double]

    @property
    def uri(self) -> bytes:
        return (self.root / "resources").as_uri().encode()

    def instantiate(self, name=b"fuzz", kind=1, guid=None, uri=None, callbacks=True, logging=0):
        return self.lib.fmi2Instantiate(
            name,
            kind,
            self.token if guid is None else guid,
            self.uri if uri is None else uri,
            C.byref(CALLBACKS) if callbacks else None,
            0,
            logging,
        )

    def stepping(self, sets: dict | None = None, c=None) -> tuple[int, int]:
        """An instance in Step Mode (or the exitInitializationMode status with ``sets``);
        ``c``: an instance just reset."""
        c = c or self.instantiate()
        assert c, LOG[-3:]
        f = self.lib
        assert f.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == 0
        assert f.fmi2EnterInitializationMode(c) == 0
        for name, value in (sets or {}).items():
            assert self.set_real(c, name, value) == 0
        return c, f.fmi2ExitInitializationMode(c)

    def set_real(self, c, name, value) -> int:
        return self.lib.fmi2SetReal(c, C.byref(VR(self.vr[name])), 1, C.byref(C.c_double(value)))

    def get_real(self, c, name) -> tuple[int, float]:
        out = C.c_double()
        return self.lib.fmi2GetReal(c, C.byref(VR(self.vr[name])), 1, C.byref(out)), out.value

    def set_reals(self, c, names, values) -> int:
        vrs = (VR * len(names))(*[self.vr[n] for n in names])
        return self.lib.fmi2SetReal(c, vrs, len(names), (C.c_double * len(names))(*values))

    def get_reals(self, c, names) -> tuple[int, list[float]]:
        vrs, out = (VR * len(names))(*[self.vr[n] for n in names]), (C.c_double * len(names))()
        return self.lib.fmi2GetReal(c, vrs, len(names), out), list(out)

    def serialize(self, c, state) -> bytes:
        size = C.c_size_t()
        assert self.lib.fmi2SerializedFMUstateSize(c, state, C.byref(size)) == 0
        buf = C.create_string_buffer(size.value)
        assert self.lib.fmi2SerializeFMUstate(c, state, buf, size) == 0
        return buf.raw

    def deserialize_and_set(self, c, data: bytes) -> tuple[int, int]:
        state = C.c_void_p()
        d = self.lib.fmi2DeSerializeFMUstate(c, data, len(data), C.byref(state))
        s = self.lib.fmi2SetFMUstate(c, state) if d == 0 else d
        self.lib.fmi2FreeFMUstate(c, C.byref(state))
        return d, s


def npz(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def state_arrays(data: bytes) -> dict:
    with np.load(io.BytesIO(data)) as z:
        return {k: z[k] for k in z.files}


def inflating_state(inflated: int) -> bytes:
    """An .npz of one uint8 array of ``inflated`` zero bytes, deflated (a few kB per MB)."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "|u1", "fortran_order": False, "shape": (inflated,)})
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z, z.open("values.npy", "w", force_zip64=True) as f:
        f.write(header.getvalue())
        block = bytes(1 << 20)
        for _ in range(inflated >> 20):
            f.write(block)
    return out.getvalue()


def main(reference_dir: str) -> dict[str, int]:
    ref = FMU(Path(reference_dir))
    f = ref.lib
    out: dict[str, int] = {}
    output = next(n for n, c in ref.causality.items() if c == "output")
    # --- fmi2Instantiate: NULL (0) for each refused argument
    bad_utf8 = b"\xff\xfe bad"
    out["instantiate ok"] = int(bool(ref.instantiate()))
    out["instantiate NULL callbacks"] = int(bool(ref.instantiate(callbacks=False)))
    out["instantiate NULL name"] = int(bool(ref.instantiate(name=None)))
    out["instantiate non-UTF-8 name"] = int(bool(ref.instantiate(name=bad_utf8)))
    out["instantiate wrong GUID"] = int(bool(ref.instantiate(guid=b"{00000000-0000-0000-0000-000000000000}")))
    out["instantiate empty GUID"] = int(bool(ref.instantiate(guid=b"")))
    out["instantiate Model Exchange"] = int(bool(ref.instantiate(kind=0)))
    out["instantiate NULL resources"] = int(
        bool(f.fmi2Instantiate(b"fuzz", 1, ref.token, None, C.byref(CALLBACKS), 0, 0))
    )
    out["instantiate http resources"] = int(bool(ref.instantiate(uri=b"http://example.com/resources")))
    out["instantiate missing resources"] = int(bool(ref.instantiate(uri=b"file:///nonexistent/resources")))
    out["instantiate non-UTF-8 resources"] = int(bool(ref.instantiate(uri=b"file:///" + bad_utf8)))

    # --- doStep that cannot complete (an instance not in the error state)
    c, status = ref.stepping()
    out["exit initialization"] = status
    out["doStep negative step"] = f.fmi2DoStep(c, 0.0, -1.0, 1)
    out["doStep wrong time"] = f.fmi2DoStep(c, 5.0, 0.01, 1)
    out["doStep"] = f.fmi2DoStep(c, 0.0, 0.01, 1)
    # --- NULL instance and NULL arrays
    out["NULL instance doStep"] = f.fmi2DoStep(None, 0.0, 0.01, 1)
    out["NULL instance getReal"] = f.fmi2GetReal(None, None, 0, None)
    out["getReal NULL arrays"] = f.fmi2GetReal(c, None, 3, None)
    out["setReal NULL arrays"] = f.fmi2SetReal(c, None, 3, None)
    out["getInteger NULL arrays"] = f.fmi2GetInteger(c, None, 1, None)
    out["setBoolean NULL arrays"] = f.fmi2SetBoolean(c, None, 1, None)
    out["getStatus NULL value"] = f.fmi2GetStatus(c, 0, None)
    out["setDebugLogging NULL categories"] = f.fmi2SetDebugLogging(c, 1, 2, None)
    out["getReal empty"] = f.fmi2GetReal(c, None, 0, None)
    # --- strings: non-UTF-8 and NULL
    strings = (C.c_char_p * 1)(bad_utf8)
    out["setString non-UTF-8"] = f.fmi2SetString(c, C.byref(VR(0)), 1, strings)
    out["setString non-UTF-8 again"] = f.fmi2SetString(c, C.byref(VR(0)), 1, strings)
    out["setString NULL value"] = f.fmi2SetString(c, C.byref(VR(0)), 1, (C.c_char_p * 1)(None))
    # --- calls the Python side refuses (pythonfmu alone returns fmi2OK for them)
    out["setReal on an output"] = ref.set_real(c, output, 1.0)
    out["getReal unknown value reference"] = f.fmi2GetReal(c, C.byref(VR(99999)), 1, C.byref(C.c_double()))
    out["setReal fixed parameter after initialization"] = ref.set_real(c, "helix.radius", 2.0)
    out["getReal after refusals"] = ref.get_real(c, output)[0]
    out["doStep in the error state"] = f.fmi2DoStep(c, 0.01, 0.01, 1)
    # --- FMU states
    out["setFMUstate NULL"] = f.fmi2SetFMUstate(c, None)
    out["setFMUstate NULL again"] = f.fmi2SetFMUstate(c, None)
    out["getFMUstate NULL pointer"] = f.fmi2GetFMUstate(c, None)
    state = C.c_void_p()
    out["getFMUstate"] = f.fmi2GetFMUstate(c, C.byref(state))
    out["setFMUstate own"] = f.fmi2SetFMUstate(c, state)
    good = ref.serialize(c, state)
    freed = state.value
    out["freeFMUstate"] = f.fmi2FreeFMUstate(c, C.byref(state))
    out["setFMUstate freed"] = f.fmi2SetFMUstate(c, freed)
    out["setFMUstate garbage pointer"] = f.fmi2SetFMUstate(c, C.c_void_p(0xDEADBEEF))
    out["serialize NULL state"] = f.fmi2SerializedFMUstateSize(c, None, C.byref(C.c_size_t()))
    out["deserialize NULL bytes"] = f.fmi2DeSerializeFMUstate(c, None, 16, C.byref(C.c_void_p()))
    out["deserialize+set own"] = max(ref.deserialize_and_set(c, good))
    out["deserialize+set garbage bytes"] = max(ref.deserialize_and_set(c, b"\x00garbage" * 8))
    # a foreign state: another instance's, and one serialized by another model
    c2, status2 = ref.stepping()
    out["second instance exit initialization"] = status2
    foreign = C.c_void_p()
    assert f.fmi2GetFMUstate(c2, C.byref(foreign)) == 0
    out["setFMUstate foreign instance"] = f.fmi2SetFMUstate(c, foreign)
    f.fmi2FreeFMUstate(c2, C.byref(foreign))
    f.fmi2FreeInstance(c2)
    arrays = state_arrays(good)
    other = np.frombuffer(b"ACMSController:00000000", dtype=np.uint8)
    out["deserialize+set foreign model"] = max(ref.deserialize_and_set(c, npz({**arrays, "model": other})))
    # crafted states: an Integer of 3e9, a float array where text belongs, too large inflated
    values = arrays["values"].copy()
    values[ref.vr["kind"]] = 3e9
    out["state Integer 3e9"] = max(ref.deserialize_and_set(c, npz({**arrays, "values": values})))
    out["state wrong values length"] = max(ref.deserialize_and_set(c, npz({**arrays, "values": values[:3]})))
    out["state object array"] = max(ref.deserialize_and_set(c, npz({**arrays, "mode": np.array([1.5, 2.5])})))
    out["state inflating to 64 MB"] = max(ref.deserialize_and_set(c, inflating_state(64 << 20)))
    out["deserialize+set own after crafted"] = max(ref.deserialize_and_set(c, good))
    out["doStep after restore"] = f.fmi2DoStep(c, 0.01, 0.01, 1)  # the state is at t = 0.01 s
    # --- Model Exchange functions on a co-simulation instance
    out["setTime (Model Exchange)"] = f.fmi2SetTime(c, 0.0)
    out["terminate"] = f.fmi2Terminate(c)
    f.fmi2FreeInstance(c)
    f.fmi2FreeInstance(None)
    # --- a refused initialization: fmi2Error with the parameter's message, the instance usable
    c, status = ref.stepping({"helix.period": -1.0})
    out["exit initialization bad parameter"] = status
    out["doStep after bad parameter"] = f.fmi2DoStep(c, 0.0, 0.01, 1)
    out["terminate after bad parameter"] = f.fmi2Terminate(c)
    f.fmi2FreeInstance(c)
    return out


def direct(controller_dir: str) -> dict:
    """The controller's values through the layer's direct path: {case: status or values}."""
    ctl = FMU(Path(controller_dir))
    f = ctl.lib
    out: dict = {}
    c = ctl.instantiate(logging=1)
    c, out["exit initialization"] = ctl.stepping(c=c)
    inputs = [f"{k}[{i}]" for k in ("xi", "xi_dot", "xi_d", "xi_d_dot", "xi_d_ddot") for i in range(1, 9)]
    thrust = [f"thrust[{i}]" for i in range(1, 9)]
    hover = [0.0] * 40
    hover[2] = hover[18] = 1.0  # at 1 m, asked to stay there
    out["set inputs"] = ctl.set_reals(c, inputs, hover)
    out["get thrust"], out["thrust"] = ctl.get_reals(c, thrust)
    out["get thrust again"], out["thrust again"] = ctl.get_reals(c, thrust)
    out["set a NaN input"] = ctl.set_reals(c, ["xi[1]"], [math.nan])
    out["get thrust of a NaN input"], out["thrust of a NaN input"] = ctl.get_reals(c, thrust)
    out["set inputs again"] = ctl.set_reals(c, inputs, hover)
    out["get thrust after the NaN"], out["thrust after the NaN"] = ctl.get_reals(c, thrust)
    out["setReal on an output"] = ctl.set_reals(c, thrust[:1], [1.0])
    out["setReal inputs and an output"] = ctl.set_reals(c, inputs[:1] + thrust[:1], [0.0, 1.0])
    out["getReal unknown value reference"] = f.fmi2GetReal(c, C.byref(VR(99999)), 1, C.byref(C.c_double()))
    out["doStep in the error state"] = f.fmi2DoStep(c, 0.0, 0.01, 1)
    out["reset"] = f.fmi2Reset(c)
    c, out["exit initialization after reset"] = ctl.stepping(c=c)
    out["set inputs after reset"] = ctl.set_reals(c, inputs, hover)
    out["get thrust after reset"], out["thrust after reset"] = ctl.get_reals(c, thrust)
    out["doStep"] = f.fmi2DoStep(c, 0.0, 0.01, 1)
    out["terminate"] = f.fmi2Terminate(c)
    out["set inputs after terminate"] = ctl.set_reals(c, inputs, hover)
    f.fmi2FreeInstance(c)
    return out


if __name__ == "__main__":
    result = direct(sys.argv[2]) if sys.argv[1] == "--direct" else main(sys.argv[1])
    print(json.dumps({"status": result, "log": [m for m in LOG]}))
