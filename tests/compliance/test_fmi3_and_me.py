"""The compliance checks of the FMI 2.0 co-simulation suite, for the other native forms:
the FMI 3.0 co-simulation FMU and the plant as Model Exchange in FMI 2.0 and 3.0.

Each test runs on all three: ``fmi3-cs`` (``fmi3_host.Native3``, fmi3DoStep), ``fmi2-me``
and ``fmi3-me`` (instantiated for Model Exchange, integrated here by classical RK4 on
10 us steps with the FMU's event indicators watched and its event iteration run where
one changes sign). Bad calls are answered with Error (3) and a log line, never a crash.
"""
from __future__ import annotations

import ctypes as C

import numpy as np
import pytest
from fmpy.fmi2 import fmi2EventInfo

from fmu_build import native
from fmu_build.builtin import fmu_path
from tests.native.host import MODEL_EXCHANGE, Native, unpack

from .conftest import SANITIZED, is_native, selected_backends
from .fmi3_host import Native3

OK, ERROR = 0, 3
H = 1e-3  # communication step [s]
SUB = 100  # RK4 steps per communication step (Model Exchange)


class _ModelExchange:
    """``step`` of a Model Exchange instance as a co-simulation unit would do it: RK4
    with event handling. The subclasses name the version's calls."""

    DERIVATIVES = "GetDerivatives"

    def _arrays(self):
        self.x, self.dx = (C.c_double * 5)(), (C.c_double * 5)()
        self.z, self.z0 = (C.c_double * 4)(), (C.c_double * 4)()

    def init(self, t0=0.0, **values):
        status = super().init(t0, **values)
        if status == OK:
            self.event_iteration()
            assert self("EnterContinuousTimeMode") == OK, self.log
        return status

    def _rhs(self, t, y):
        self("SetTime", C.c_double(t))
        self.x[:] = y
        assert self("SetContinuousStates", self.x, C.c_size_t(5)) == OK, self.log
        assert self(self.DERIVATIVES, self.dx, C.c_size_t(5)) == OK, self.log
        return np.array(list(self.dx))

    def step(self, t, h):
        if self("GetContinuousStates", self.x, C.c_size_t(5)) != OK:
            return ERROR
        y, dt = np.array(list(self.x)), h / SUB
        self("GetEventIndicators", self.z0, C.c_size_t(4))
        for k in range(SUB):
            tk = t + k * dt
            k1 = self._rhs(tk, y)
            k2 = self._rhs(tk + dt / 2, y + dt / 2 * k1)
            k3 = self._rhs(tk + dt / 2, y + dt / 2 * k2)
            k4 = self._rhs(tk + dt, y + dt * k3)
            y = y + dt / 6 * (k1 + 2 * (k2 + k3) + k4)
            self._rhs(tk + dt, y)
            self("GetEventIndicators", self.z, C.c_size_t(4))
            if any((a > 0) != (b > 0) for a, b in zip(self.z0, self.z)):
                assert self("EnterEventMode") == OK, self.log
                self.event_iteration()
                assert self("EnterContinuousTimeMode") == OK, self.log
                self("GetContinuousStates", self.x, C.c_size_t(5))
                y = np.array(list(self.x))
                self("GetEventIndicators", self.z, C.c_size_t(4))
            self.z0[:] = list(self.z)
        return OK


class MEHost(_ModelExchange, Native):
    """The FMI 2.0 plant as Model Exchange."""

    def __init__(self, folder, name="inst"):
        Native.__init__(self, folder, name=name, logging_on=True, fmu_type=MODEL_EXCHANGE)
        self._arrays()

    def event_iteration(self):
        info = fmi2EventInfo()
        assert self("NewDiscreteStates", C.byref(info)) == OK, self.log


class ME3Host(_ModelExchange, Native3):
    """The FMI 3.0 plant as Model Exchange."""

    DERIVATIVES = "GetContinuousStateDerivatives"

    def __init__(self, folder, name="inst"):
        Native3.__init__(self, folder, name=name, model_exchange=True)
        self._arrays()

    def event_iteration(self):
        flags = [C.c_bool() for _ in range(5)]
        next_time = C.c_double()
        assert self("UpdateDiscreteStates", *map(C.byref, flags), C.byref(next_time)) == OK, self.log


KINDS = ("fmi3-cs", "fmi2-me", "fmi3-me")


def _eha(cache, backend, fmi_version):
    if backend == SANITIZED:
        return native.build_builtin("EHA", cache / f"fmi{fmi_version}", sanitize=True, fmi_version=fmi_version)
    return fmu_path("EHA", cache_dir=cache, backend=backend, fmi_version=fmi_version)


@pytest.fixture(scope="module", params=[b for b in selected_backends() if is_native(b)])
def folders(request, tmp_path_factory):
    """The plant of the native backend under test ("native", or the ASan+UBSan build
    when the memory-safety test selects "sanitized"), FMI 3.0 and 2.0, unpacked."""
    root = tmp_path_factory.mktemp("fmi3_me")
    cache = root / "cache"
    eha3 = unpack(_eha(cache, request.param, 3), root / "eha3")
    return {"fmi3-cs": eha3, "fmi2-me": unpack(_eha(cache, request.param, 2), root / "eha2"), "fmi3-me": eha3}


@pytest.fixture(params=KINDS)
def make(request, folders):
    kind = request.param
    made = []

    def new(name="inst"):
        host = {"fmi3-cs": Native3, "fmi2-me": MEHost, "fmi3-me": ME3Host}[kind]
        unit = host(folders[kind], name=name)
        assert unit.c, unit.log
        made.append(unit)
        return unit

    yield new
    for unit in made:
        unit.free()


def _run(unit, n, t0=0.0):
    for i in range(n):
        assert unit.step(t0 + i * H, H) == OK, unit.log
    return unit.get("x_p", "p_a", "p_b", "v_p")


def test_bad_values_are_refused_with_a_log_line(make):
    unit = make()
    assert unit.step(0.0, H) == ERROR  # before initialization
    assert "illegal call sequence" in unit.messages()[-1]
    assert unit.init(u=1.0) == OK
    for value, says in ((float("nan"), "not finite"), (float("inf"), "not finite")):
        assert unit.set(u=value) == ERROR
        assert "u" in unit.messages()[-1] and says in unit.messages()[-1]
    assert unit.set(K_i=-1e-12) == ERROR and "K_i" in unit.messages()[-1]
    assert unit.set(m_L=10.0) == ERROR and "fixed" in unit.messages()[-1]
    kind = "Float64" if isinstance(unit, Native3) else "Real"
    assert unit.set_typed(kind, [9999], [0.0]) == ERROR
    assert "unknown value reference 9999" in unit.messages()[-1]
    assert unit.set(u=1.0) == OK
    _run(unit, 2)


def test_bad_parameter_is_refused_at_exit_from_initialization(make):
    unit = make()
    assert unit.init(C=0.0) == ERROR
    assert "C" in unit.messages()[-1] and "must be > 0" in unit.messages()[-1]


def test_state_serialized_into_a_fresh_instance_and_corrupt_bytes(make):
    a = make("a")
    assert a.init(u=1.0) == OK
    _run(a, 20)
    status, state = a.get_state()
    assert status == OK
    status, blob = a.serialize(state)
    assert status == OK
    want = _run(a, 20, 20 * H)
    b = make("b")
    assert b.init() == OK
    status, restored = b.deserialize(blob)
    assert status == OK and b.set_state(restored) == OK
    assert _run(b, 20, 20 * H) == want
    bad = bytearray(blob)
    bad[len(bad) // 2] ^= 1
    assert b.deserialize(bytes(bad))[0] == ERROR
    assert "corrupt" in b.messages()[-1]


def test_reset_and_rerun_give_the_same_run(make):
    unit = make()
    assert unit.init(u=-1.0) == OK
    first = _run(unit, 30)
    assert unit("Reset") == OK
    assert unit.init(u=-1.0) == OK
    assert _run(unit, 30) == first


def test_instances_are_independent(make):
    alone = make("alone")
    assert alone.init(u=2.0) == OK
    want = _run(alone, 20)
    a, b = make("a"), make("b")
    assert a.init(u=2.0) == OK and b.init(u=-2.0, K_i=2.4e-11) == OK
    for i in range(20):
        assert a.step(i * H, H) == OK and b.step(i * H, H) == OK
    assert a.get("x_p", "p_a", "p_b", "v_p") == want
    assert b.get("x_p") < 0.0 < a.get("x_p")
