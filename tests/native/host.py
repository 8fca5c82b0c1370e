"""A minimal ctypes FMI 2.0 host for the native FMUs' tests: raw statuses, captured log.

fmpy raises on any status above Warning; the status tests need the status itself,
and the differential tests need calls cheap enough for 200 cases x 5000 steps.
"""
from __future__ import annotations

import ctypes as C
import zipfile
from pathlib import Path

from fmpy import calloc, free, read_model_description
from fmpy.fmi2 import (
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2StepFinishedTYPE,
)

__all__ = ["OK", "WARNING", "DISCARD", "ERROR", "Native", "unpack"]

OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
CO_SIMULATION, MODEL_EXCHANGE = 1, 0


def unpack(fmu: Path, dest: Path) -> Path:
    """Extract ``fmu`` into ``dest`` (once) and return the folder."""
    dest = Path(dest)
    if not (dest / "modelDescription.xml").is_file():
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(dest)
    return dest


class Native:
    """One instance of an unpacked native FMU, driven through its C API.

    ``log`` collects (status, category, message) of every logger call.
    """

    def __init__(self, folder: Path, name: str = "inst", logging_on: bool = False,
                 guid: str | None = None, fmu_type: int = CO_SIMULATION, instantiate: bool = True):
        folder = Path(folder)
        self.md = read_model_description(str(folder))
        ident = self.md.coSimulation.modelIdentifier
        self.lib = C.CDLL(str(folder / "binaries" / "linux64" / f"{ident}.so"))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log: list[tuple[int, str, str]] = []
        L = self.lib
        L.fmi2Instantiate.restype = C.c_void_p
        L.fmi2Instantiate.argtypes = [C.c_char_p, C.c_int, C.c_char_p, C.c_char_p,
                                      C.POINTER(fmi2CallbackFunctions), C.c_int, C.c_int]
        for fn in ("SetupExperiment", "EnterInitializationMode", "ExitInitializationMode", "Terminate",
                   "Reset", "DoStep", "GetReal", "SetReal", "GetInteger", "SetInteger", "GetBoolean",
                   "SetBoolean", "GetString", "SetString", "SetDebugLogging", "GetFMUstate",
                   "SetFMUstate", "FreeFMUstate", "SerializedFMUstateSize", "SerializeFMUstate",
                   "DeSerializeFMUstate", "GetRealStatus", "GetBooleanStatus", "GetStatus",
                   "CancelStep", "GetDirectionalDerivative", "SetRealInputDerivatives",
                   "GetRealOutputDerivatives", "GetIntegerStatus", "GetStringStatus"):
            getattr(L, "fmi2" + fn).restype = C.c_int
        L.fmi2FreeInstance.restype = None
        L.fmi2DoStep.argtypes = [C.c_void_p, C.c_double, C.c_double, C.c_int]
        L.fmi2SetupExperiment.argtypes = [C.c_void_p, C.c_int, C.c_double, C.c_double, C.c_int,
                                          C.c_double]
        for fn in ("SetFMUstate",):
            getattr(L, "fmi2" + fn).argtypes = [C.c_void_p, C.c_void_p]

        def logger(env, inst, status, category, message):
            self.log.append((status, category.decode(errors="replace"), message.decode(errors="replace")))

        self._cb_logger = fmi2CallbackLoggerTYPE(logger)
        self._cb_alloc = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._cb_free = fmi2CallbackFreeMemoryTYPE(free)
        self.callbacks = fmi2CallbackFunctions(self._cb_logger, self._cb_alloc, self._cb_free,
                                               fmi2StepFinishedTYPE(), None)
        self.guid = self.md.guid if guid is None else guid
        self.resources = (folder / "resources").absolute().as_uri().encode()
        self.c = None
        if instantiate:
            self.instantiate(name, logging_on, fmu_type)

    # -- life cycle --------------------------------------------------------------
    def instantiate(self, name="inst", logging_on=False, fmu_type=CO_SIMULATION):
        self.c = self.lib.fmi2Instantiate(name.encode() if name is not None else None, fmu_type,
                                          self.guid.encode(), self.resources, C.byref(self.callbacks),
                                          0, int(logging_on))
        return self.c

    def free(self):
        if self.c:
            self.lib.fmi2FreeInstance(C.c_void_p(self.c))
            self.c = None

    def __call__(self, fn, *args):
        return getattr(self.lib, "fmi2" + fn)(C.c_void_p(self.c), *args)

    def setup(self, t0=0.0):
        return self("SetupExperiment", 0, 0.0, t0, 0, 0.0)

    def init(self, t0=0.0, **values):
        for s in (self.setup(t0), self("EnterInitializationMode")):
            assert s == OK, self.log
        s = self.set(**values) if values else OK
        assert s == OK, self.log
        return self("ExitInitializationMode")

    def step(self, t, h):
        return self.lib.fmi2DoStep(C.c_void_p(self.c), t, h, 1)

    # -- values --------------------------------------------------------------------
    def _refs(self, names):
        return (C.c_uint * len(names))(*[self.vr[n] if isinstance(n, str) else n for n in names])

    def set(self, **values) -> int:
        """Set variables by name with the setter of their type; the worst status."""
        worst = OK
        for name, value in values.items():
            var = next(v for v in self.md.modelVariables if v.name == name)
            worst = max(worst, self.set_typed(var.type, [name], [value]))
        return worst

    def set_typed(self, kind, names, values) -> int:
        ctype = {"Real": C.c_double, "Integer": C.c_int, "Boolean": C.c_int}[kind]
        vals = (ctype * len(values))(*values)
        return self("Set" + kind, self._refs(names), C.c_size_t(len(names)), vals)

    def get_typed(self, kind, names):
        ctype = {"Real": C.c_double, "Integer": C.c_int, "Boolean": C.c_int}[kind]
        out = (ctype * len(names))()
        status = self("Get" + kind, self._refs(names), C.c_size_t(len(names)), out)
        return status, list(out)

    def get(self, *names):
        status, values = self.get_typed("Real", list(names))
        assert status == OK, self.log
        return values if len(values) > 1 else values[0]

    # -- FMU state -----------------------------------------------------------------
    def get_state(self, state=None):
        s = C.c_void_p(state)
        status = self("GetFMUstate", C.byref(s))
        return status, s.value

    def set_state(self, state) -> int:
        return self("SetFMUstate", C.c_void_p(state))

    def free_state(self, state) -> int:
        s = C.c_void_p(state)
        return self("FreeFMUstate", C.byref(s))

    def serialize(self, state) -> tuple[int, bytes]:
        size = C.c_size_t()
        status = self("SerializedFMUstateSize", C.c_void_p(state), C.byref(size))
        if status != OK:
            return status, b""
        buf = (C.c_char * size.value)()
        status = self("SerializeFMUstate", C.c_void_p(state), buf, size)
        return status, bytes(buf)

    def deserialize(self, data: bytes) -> tuple[int, int | None]:
        buf = (C.c_char * max(len(data), 1)).from_buffer_copy(data or b"\0")
        s = C.c_void_p()
        status = self("DeSerializeFMUstate", buf, C.c_size_t(len(data)), C.byref(s))
        return status, s.value

    def messages(self, status=None) -> list[str]:
        return [m for st, _, m in self.log if status is None or st == status]
