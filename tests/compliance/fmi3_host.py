"""The FMI 3.0 host of the compliance tests: ``cosim.fmi.Instance`` with raw statuses
and the instance's own log.

The counterpart of ``tests/native/host.py`` (FMI 2.0): the same method names, so one
test body drives either. fmpy's ``FMU3Slave`` raises above Warning; these tests need
the status itself and the FMU's log line, which the project's one ctypes host gives.
"""
from __future__ import annotations

import copy
import ctypes as C
from pathlib import Path

from fmpy import read_model_description

from cosim.fmi import Instance, ListLog

__all__ = ["Native3"]

OK = 0


class Native3(Instance):
    """One instance of an unpacked native FMI 3.0 FMU: co-simulation, or Model Exchange
    with ``model_exchange=True``; ``c`` is its handle (None when the instantiation
    returned NULL), ``log`` a ``cosim.fmi.ListLog`` of its own: (status, category,
    message) of every message."""

    def __init__(self, folder: Path, name: str = "inst", token: str | None = None, model_exchange: bool = False):
        md = read_model_description(str(folder))
        if token is not None:
            md = copy.copy(md)
            md.guid = token
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.types = {v.name: v.type for v in md.modelVariables}
        super().__init__(name, Path(folder), md, ListLog(), 0.0,
                         interface="modelExchange" if model_exchange else "coSimulation", instantiate=False)
        self.c = self.instantiate()

    def __call__(self, fn, *args):
        return self.call("fmi3" + fn, *args)

    def free(self):
        if self.c:
            super().free()
            self.c = None

    def init(self, t0=0.0, **values):
        self.setup_experiment(t0, None)
        status = self.enter_initialization_mode()
        assert status == OK, self.log
        s = self.set(**values) if values else OK
        assert s == OK, self.log
        return self.exit_initialization_mode()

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
        status, out = self.get_values("Real", [self.vr[k] for k in names])
        assert status == OK, self.log
        return out if len(names) > 1 else out[0]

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
        return [text for _, _, text in self.log]
