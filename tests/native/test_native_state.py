"""FMU state of the native FMUs: get/set/free/serialize/deserialize of
the whole state; serialized bytes carry a version and the model's identity; corrupt or
foreign bytes give fmi2Error, never a crash."""
from __future__ import annotations

import ctypes as C
import random
import struct

import pytest

from .host import ERROR, OK, Native

STEPS = {"EHA": dict(u=2.0, K_i=1e-11), "QFT_FTC": dict(r=0.1, y=0.02), "QFT_N": dict(r=0.1, y=0.02)}
OUTPUTS = {"EHA": ("x_p", "v_p", "p_a", "p_b", "omega_m"), "QFT_FTC": ("u", "r_f", "e"),
           "QFT_N": ("u", "r_f", "e")}


def _run(fmu, name, t0, n, h=1e-3):
    out = []
    t = t0
    for _ in range(n):
        assert fmu.step(t, h) == OK, fmu.log
        t += h
        out.append(fmu.get(*OUTPUTS[name]))
    return out, t


@pytest.mark.parametrize("name", ["EHA", "QFT_FTC", "QFT_N"])
def test_get_set_and_serialize_restore_everything(unpacked, name):
    fmu = Native(unpacked[name])
    fresh = Native(unpacked[name])
    try:
        assert fmu.init(**STEPS[name]) == OK
        _, t = _run(fmu, name, 0.0, 300)
        status, state = fmu.get_state()
        assert status == OK and state
        first, t_end = _run(fmu, name, t, 300)
        # set the state back in the same instance: the same continuation, bit for bit
        assert fmu.set_state(state) == OK
        again, _ = _run(fmu, name, t, 300)
        assert again == first
        # a second get into the same state object reuses it
        assert fmu.set_state(state) == OK
        status, same = fmu.get_state(state)
        assert status == OK and same == state
        # serialize, deserialize into a fresh instance (never initialized): identical
        status, data = fmu.serialize(state)
        assert status == OK and data[:8] == b"EHAFMU2S"
        assert name.encode() in data and fmu.md.guid.encode() in data
        status, restored = fresh.deserialize(data)
        assert status == OK and restored
        assert fresh.set_state(restored) == OK
        moved, _ = _run(fresh, name, t, 300)
        assert moved == first
        assert fresh.free_state(restored) == OK
        assert fmu.free_state(state) == OK
        assert fmu.free_state(None) == OK
    finally:
        fmu.free()
        fresh.free()


def test_state_saved_before_initialization(unpacked):
    fmu = Native(unpacked["EHA"])
    try:
        status, state = fmu.get_state()
        assert status == OK
        assert fmu.init(u=1.0) == OK and fmu.step(0.0, 1e-3) == OK
        assert fmu.set_state(state) == OK       # back to instantiated
        assert fmu.step(1e-3, 1e-3) == ERROR    # not initialized any more
        assert fmu.init(u=1.0) == OK and fmu.step(0.0, 1e-3) == OK
        fmu.free_state(state)
    finally:
        fmu.free()


def _reseal(data: bytes) -> bytes:
    """Recompute the checksum (FNV-1a 64) so a test can reach the checks behind it."""
    h = 1469598103934665603
    for b in data[:-8]:
        h = ((h ^ b) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return data[:-8] + struct.pack("<Q", h)


def test_corrupt_and_foreign_bytes_are_errors(unpacked):
    eha = Native(unpacked["EHA"])
    ctrl = Native(unpacked["QFT_FTC"])
    other = Native(unpacked["QFT_N"])
    try:
        assert eha.init(u=1.0) == OK and eha.step(0.0, 1e-3) == OK
        _, state = eha.get_state()
        _, data = eha.serialize(state)
        rng = random.Random(3)
        cases = {
            "empty": b"",
            "short": data[:20],
            "truncated": data[:-1],
            "longer": data + b"\0",
            "random": bytes(rng.randrange(256) for _ in range(len(data))),
            "zeros": bytes(len(data)),
        }
        for i in range(40):  # single flipped bytes everywhere, checksum included
            pos = rng.randrange(len(data))
            cases[f"flip{i}@{pos}"] = data[:pos] + bytes([data[pos] ^ 0x5A]) + data[pos + 1:]
        version = bytearray(data)
        version[8] ^= 0x01
        cases["version"] = _reseal(bytes(version))
        bad_values = bytearray(data)
        # the core's first field: the call state, made invalid behind a valid checksum
        core = 8 + 4 + 64 + 64 + 4 + 4 + 4
        bad_values[core:core + 4] = struct.pack("<i", 12345)
        cases["invalid call state"] = _reseal(bytes(bad_values))
        said = {}
        for label, blob in cases.items():
            before = len(eha.messages(ERROR))
            status, s = eha.deserialize(blob)
            assert status == ERROR and not s, label
            assert eha.messages(ERROR)[before:], label  # each refusal comes with its log line
            said[label] = eha.messages(ERROR)[-1]
        ours = struct.unpack_from("<I", data, 8)[0]
        assert said["version"] == (f"fmi2DeSerializeFMUstate: serialized state format version {ours ^ 1}, "
                                   f"this FMU reads {ours}")
        # foreign: an EHA state into a controller, a controller state into another controller
        status, s = ctrl.deserialize(data)
        assert status == ERROR and "belongs to model 'EHA'" in ctrl.messages(ERROR)[-1]
        assert ctrl.init() == OK
        _, cstate = ctrl.get_state()
        _, cdata = ctrl.serialize(cstate)
        status, s = other.deserialize(cdata)
        assert status == ERROR and "QFT_FTC" in other.messages(ERROR)[-1]
        # a state object of another FMU, NULL, garbage pointers of our own kind
        assert eha.set_state(cstate) == ERROR
        assert eha.set_state(None) == ERROR
        assert eha.free_state(cstate) == ERROR
        size = C.c_size_t()
        assert eha("SerializedFMUstateSize", C.c_void_p(cstate), C.byref(size)) == ERROR
        buf = (C.c_char * 4)()
        assert eha("SerializeFMUstate", C.c_void_p(state), buf, C.c_size_t(4)) == ERROR  # too small
        # the instance survives all that
        assert eha.step(1e-3, 1e-3) == OK
        ctrl.free_state(cstate)
        eha.free_state(state)
    finally:
        eha.free()
        ctrl.free()
        other.free()
