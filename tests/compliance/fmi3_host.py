"""A ctypes FMI 3.0 co-simulation host for the compliance tests: raw statuses, captured log.

The counterpart of ``tests/native/host.py`` (FMI 2.0): the same method names, so one
test body drives either. fmpy's ``FMU3Slave`` raises above Warning; these tests need
the status itself and the FMU's log line.
"""
from __future__ import annotations

import ctypes as C
from pathlib import Path

from fmpy import read_model_description
from fmpy.fmi3 import fmi3LogMessageCallback

__all__ = ["Native3"]

OK = 0


class Native3:
    """One instance of an unpacked native FMI 3.0 FMU: co-simulation, or Model Exchange
    with ``model_exchange=True``."""

    def __init__(self, folder: Path, name: str = "inst", token: str | None = None, model_exchange: bool = False):
        folder = Path(folder)
        self.md = read_model_description(str(folder))
        ident = self.md.coSimulation.modelIdentifier
        self.lib = C.CDLL(str(folder / "binaries" / "x86_64-linux" / f"{ident}.so"))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.log: list[tuple[int, str, str]] = []
        L = self.lib
        L.fmi3InstantiateCoSimulation.restype = C.c_void_p
        L.fmi3InstantiateCoSimulation.argtypes = [C.c_char_p, C.c_char_p, C.c_char_p, C.c_bool, C.c_bool, C.c_bool,
                                                  C.c_bool, C.c_void_p, C.c_size_t, C.c_void_p,
                                                  fmi3LogMessageCallback, C.c_void_p]
        L.fmi3InstantiateModelExchange.restype = C.c_void_p
        L.fmi3InstantiateModelExchange.argtypes = [C.c_char_p, C.c_char_p, C.c_char_p, C.c_bool, C.c_bool,
                                                   C.c_void_p, fmi3LogMessageCallback]
        L.fmi3FreeInstance.restype = None

        def logger(env, status, category, message):
            self.log.append((status, category.decode(errors="replace"), message.decode(errors="replace")))

        self._cb = fmi3LogMessageCallback(logger)
        self.token = self.md.guid if token is None else token
        if model_exchange:
            self.c = L.fmi3InstantiateModelExchange(name.encode(), self.token.encode(), b"", False, True, None,
                                                    self._cb)
        else:
            self.c = L.fmi3InstantiateCoSimulation(name.encode(), self.token.encode(), b"", False, True, False,
                                                   False, None, 0, None, self._cb, None)

    def __call__(self, fn, *args):
        return getattr(self.lib, "fmi3" + fn)(C.c_void_p(self.c), *args)

    def free(self):
        if self.c:
            self.lib.fmi3FreeInstance(C.c_void_p(self.c))
            self.c = None

    def init(self, t0=0.0, **values):
        status = self("EnterInitializationMode", C.c_bool(False), C.c_double(0.0), C.c_double(t0), C.c_bool(False),
                      C.c_double(0.0))
        assert status == OK, self.log
        s = self.set(**values) if values else OK
        assert s == OK, self.log
        return self("ExitInitializationMode")

    def step(self, t, h):
        flags = [C.c_bool() for _ in range(3)]
        last = C.c_double()
        return self("DoStep", C.c_double(t), C.c_double(h), C.c_bool(True), *map(C.byref, flags), C.byref(last))

    def set(self, **values) -> int:
        worst = OK
        for name, value in values.items():
            worst = max(worst, self.set_typed(self.types[name], [self.vr[name]], [value]))
        return worst

    def set_typed(self, kind, refs, values) -> int:
        ctype = {"Float64": C.c_double, "Int32": C.c_int32, "Boolean": C.c_bool}[kind]
        n = C.c_size_t(len(refs))
        return self("Set" + kind, (C.c_uint32 * len(refs))(*refs), n, (ctype * len(values))(*values), n)

    def get(self, *names):
        out = (C.c_double * len(names))()
        n = C.c_size_t(len(names))
        status = self("GetFloat64", (C.c_uint32 * len(names))(*[self.vr[k] for k in names]), n, out, n)
        assert status == OK, self.log
        return list(out) if len(names) > 1 else out[0]

    def get_state(self, state=None):
        s = C.c_void_p(state)
        return self("GetFMUState", C.byref(s)), s.value

    def set_state(self, state) -> int:
        return self("SetFMUState", C.c_void_p(state))

    def serialize(self, state) -> tuple[int, bytes]:
        size = C.c_size_t()
        status = self("SerializedFMUStateSize", C.c_void_p(state), C.byref(size))
        if status != OK:
            return status, b""
        buf = (C.c_uint8 * size.value)()
        status = self("SerializeFMUState", C.c_void_p(state), buf, size)
        return status, bytes(buf)

    def deserialize(self, data: bytes) -> tuple[int, int | None]:
        buf = (C.c_uint8 * max(len(data), 1)).from_buffer_copy(data or b"\0")
        s = C.c_void_p()
        status = self("DeserializeFMUState", buf, C.c_size_t(len(data)), C.byref(s))
        return status, s.value

    def messages(self) -> list[str]:
        return [m for _, _, m in self.log]
