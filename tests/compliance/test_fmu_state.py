"""fmi2Get/SetFMUstate and (de)serialization keep the whole internal state: a run
resumed from a saved state, in the same or a fresh instance, is bit-identical."""
from __future__ import annotations

import ctypes
import json
from ctypes import byref

import pytest

from .conftest import is_native
from .fmi_host import DISCARD, ERROR, OK, Slave, run, uniform
from .test_calling_sequence import _case


def _serialize(s: Slave, state) -> bytes:
    size = ctypes.c_size_t()
    assert s.status("fmi2SerializedFMUstateSize", state, byref(size)) == OK
    buf = (ctypes.c_char * size.value)()
    assert s.status("fmi2SerializeFMUstate", state, buf, size) == OK
    return bytes(buf)


def _deserialize_status(s: Slave, data: bytes):
    """(status, state) of fmi2DeSerializeFMUstate."""
    state = ctypes.c_void_p()
    buf = (ctypes.c_char * max(len(data), 1)).from_buffer_copy(data.ljust(1, b"\0"))
    st = s.status("fmi2DeSerializeFMUstate", buf, ctypes.c_size_t(len(data)), byref(state))
    return st, state


def _deserialize(s: Slave, data: bytes):
    st, state = _deserialize_status(s, data)
    assert st == OK
    return state


@pytest.mark.parametrize("name", ["EHA", "QFT_N", "QFT_FTC"])
def test_state_roundtrip(fmus, backend, name):
    outputs, inputs = _case(name)
    params = {"makeup": 1, "K_i": 2e-11} if name == "EHA" else {"Ts": 2e-3}
    head, tail = uniform(0.25, 1e-3), uniform(0.6, 1e-3, t0=0.25)
    s = Slave(fmus[name])
    assert s.init(**params) == OK
    run(s, head, outputs, inputs)
    saved = s.get_state()
    data = _serialize(s, saved)
    reference = run(s, tail, outputs, inputs)
    assert s.set_state(saved) == OK  # restore, step again: identical
    assert run(s, tail, outputs, inputs) == reference
    assert s.free_state(saved) == OK

    fresh = Slave(fmus[name], "fresh")  # never initialized, default parameters
    state = _deserialize(fresh, data)
    assert fresh.set_state(state) == OK
    assert run(fresh, tail, outputs, inputs) == reference
    assert fresh.messages() == []
    fresh.free_state(state)
    fresh.free()
    s.free()
    if is_native(backend):
        return
    # pythonfmu: the serialized state is plain JSON and holds the internal state, not only
    # variables.
    blob = json.loads(data)
    own = blob["own"]
    if name == "EHA":
        assert own["params"]["makeup"] == "ratio" and "side" in own["plant"]
    else:
        assert own["Ts"] == 2e-3 and "n_next" in own["ctrl"]


def test_bad_state_bytes(fmus, backend):
    """Garbage bytes, another model's state, a truncated, extended or bit-flipped state:
    native FMUs refuse them with fmi2Error and a log line; pythonfmu ones accept them at fmi2SetFMUstate and doStep
    discards. Either way fmi2Reset brings the instance back, and nothing crashes."""
    eha = Slave(fmus["EHA"])
    assert eha.init() == OK
    ctrl = Slave(fmus["QFT_N"])
    assert ctrl.init() == OK
    other = _serialize(ctrl, ctrl.get_state())
    own = _serialize(eha, eha.get_state())
    cases = [b"\x00not json", other]
    if is_native(backend):
        flipped = bytearray(own)
        flipped[len(own) // 2] ^= 0x01  # one bit of the payload: the checksum catches it
        cases += [b"", own[: len(own) // 2], own[:-1], own + b"\x00", bytes(flipped)]
    for data in cases:
        n = len(eha.log)
        st, state = _deserialize_status(eha, data)
        if is_native(backend):
            if st == OK:  # the bytes parse as a state: fmi2SetFMUstate must refuse it
                st = eha.set_state(state)
                eha.free_state(state)
            assert st == ERROR, data[:40]
            assert [m for level, _, m in eha.log[n:] if level >= ERROR], data[:40]
        else:
            assert st == OK
            assert eha.set_state(state) == OK
            assert eha.step(0.0, 1e-3) == DISCARD
            assert "fmi2SetFMUstate" in eha.messages()[-1]
        assert eha.status("fmi2Reset") == OK
        assert eha.init() == OK and eha.step(0.0, 1e-3) == OK
    if is_native(backend):  # the same C code with other coefficients is another model
        ftc = Slave(fmus["QFT_FTC"])
        assert ftc.init() == OK
        st, state = _deserialize_status(ftc, other)
        if st == OK:
            st = ftc.set_state(state)
            ftc.free_state(state)
        assert st == ERROR
        ftc.free()
    eha.free(), ctrl.free()
