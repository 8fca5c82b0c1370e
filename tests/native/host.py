"""The hosts of the native FMUs' tests: ``cosim.fmi.Instance`` with raw statuses and the
instance's own log of (status, category, message). ``Host`` holds what both versions
share; ``Native`` is the FMI 2.0 one, ``tests.compliance.fmi3_host.Native3`` the FMI 3.0.

fmpy raises on any status above Warning; the status tests need the status itself,
the instantiation tests a NULL answer (a wrong GUID, fmuType or name), and the
differential tests calls cheap enough for 200 cases x 5000 steps: ``Instance.call``
passes prepared ctypes arguments to the exported function, converting nothing.
"""
from __future__ import annotations

import copy
import ctypes as C
import zipfile
from pathlib import Path

from fmpy import read_model_description

from cosim.fmi import Instance, ListLog, call_type

__all__ = ["OK", "WARNING", "DISCARD", "ERROR", "CO_SIMULATION", "MODEL_EXCHANGE", "Host", "Native", "unpack"]

OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
CO_SIMULATION, MODEL_EXCHANGE = 1, 0
_TRUE = C.c_int(1)


def unpack(fmu: Path, dest: Path) -> Path:
    """Extract ``fmu`` into ``dest`` (once) and return the folder."""
    dest = Path(dest)
    if not (dest / "modelDescription.xml").is_file():
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(dest)
    return dest


class Host(Instance):
    """One instance of an unpacked native FMU (either version), not instantiated yet.

    ``self(name, *args)`` calls an FMI function by its name without the prefix (FMI 2.0
    spelling, or the FMI 3.0 one) and returns the status; ``c`` is the component's
    address (None before instantiation or when it returned NULL); ``log`` a
    ``cosim.fmi.ListLog`` of its own: (status, category, message) of every logger call;
    ``guid`` replaces the model description's GUID or instantiation token.
    """

    def __init__(self, folder: Path, name: str, guid: str | None, interface: str):
        folder = Path(folder)
        md = read_model_description(str(folder))
        if guid is not None:
            md = copy.copy(md)
            md.guid = guid
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.types = {v.name: v.type for v in md.modelVariables}
        super().__init__(name, folder, md, ListLog(), 0.0, interface=interface, instantiate=False)
        self.c = None

    def __call__(self, fn, *args):
        return self.call(self.fn(fn), *args)

    def free(self):
        if self.c:
            super().free()
            self.c = None

    def init(self, t0=0.0, **values):
        for s in (self.setup_experiment(t0, None), self.enter_initialization_mode()):
            assert s == OK, self.log
        s = self.set(**values) if values else OK
        assert s == OK, self.log
        return self.exit_initialization_mode()

    # -- values --------------------------------------------------------------------
    def set(self, **values) -> int:
        """Set variables by name with the setter of their type; the worst status."""
        worst = OK
        for name, value in values.items():
            worst = max(worst, self.set_typed(self.types[name], [name], [value]))
        return worst

    def set_typed(self, kind, names, values) -> int:
        """Set variables of a type (FMI 2.0 or 3.0 name) by name or value reference."""
        return self.set_values(call_type(kind), [self.vr[n] if isinstance(n, str) else n for n in names], values)

    def get_typed(self, kind, names):
        return self.get_values(call_type(kind), [self.vr[n] if isinstance(n, str) else n for n in names])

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


class Native(Host):
    """One instance of an unpacked native FMI 2.0 FMU, driven through its C API;
    ``instantiate=False`` leaves the instantiation to ``instantiate``."""

    def __init__(self, folder: Path, name: str = "inst", logging_on: bool = False,
                 guid: str | None = None, fmu_type: int = CO_SIMULATION, instantiate: bool = True):
        super().__init__(folder, name, guid, "modelExchange" if fmu_type == MODEL_EXCHANGE else "coSimulation")
        if instantiate:
            self.instantiate(name=name, logging=logging_on, fmu_type=fmu_type)

    def instantiate(self, logging=False, fmu_type=None, name="inst"):
        """fmi2Instantiate as ``name`` (None: NULL); the component's address or None."""
        self.name = name
        self.c = super().instantiate(logging, fmu_type)
        return self.c

    def setup(self, t0=0.0):
        return self.setup_experiment(t0, None)

    def step(self, t, h):
        return self.call("fmi2DoStep", C.c_double(t), C.c_double(h), _TRUE)
