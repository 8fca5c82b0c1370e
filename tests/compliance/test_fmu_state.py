"""fmi2Get/SetFMUstate and (de)serialization keep the whole internal state: a run
resumed from a saved state, in the same or a fresh instance, is bit-identical."""
from __future__ import annotations

import ctypes
import json
from ctypes import byref

import pytest

from .fmi_host import OK, Slave, run, uniform
from .test_calling_sequence import _case


def _serialize(s: Slave, state) -> bytes:
    size = ctypes.c_size_t()
    assert s.status("fmi2SerializedFMUstateSize", state, byref(size)) == OK
    buf = (ctypes.c_char * size.value)()
    assert s.status("fmi2SerializeFMUstate", state, buf, size) == OK
    return bytes(buf)


def _deserialize(s: Slave, data: bytes):
    state = ctypes.c_void_p()
    buf = (ctypes.c_char * len(data)).from_buffer_copy(data)
    assert s.status("fmi2DeSerializeFMUstate", buf, ctypes.c_size_t(len(data)), byref(state)) == OK
    return state


@pytest.mark.parametrize("name", ["EHA", "QFT_N", "QFT_FTC"])
def test_state_roundtrip(fmus, name):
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
    # The serialized state is plain JSON and holds the internal state, not only variables.
    blob = json.loads(data)
    own = blob["own"]
    if name == "EHA":
        assert own["params"]["makeup"] == "ratio" and "side" in own["plant"]
    else:
        assert own["Ts"] == 2e-3 and "n_next" in own["ctrl"]


def test_bad_state_bytes_discard(fmus):
    """Garbage bytes or another model's state: SetFMUstate records it, doStep discards."""
    eha = Slave(fmus["EHA"])
    assert eha.init() == OK
    ctrl = Slave(fmus["QFT_N"])
    assert ctrl.init() == OK
    other = _serialize(ctrl, ctrl.get_state())
    for data in (b"\x00not json", other):
        st = _deserialize(eha, data)
        assert eha.set_state(st) == OK
        assert eha.step(0.0, 1e-3) == 2
        assert "fmi2SetFMUstate" in eha.messages()[-1]
        eha.status("fmi2Reset")
        assert eha.init() == OK and eha.step(0.0, 1e-3) == OK
    eha.free(), ctrl.free()
